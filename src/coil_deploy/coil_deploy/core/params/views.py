"""Typed, frozen views of a node's parameters, built once from the ParamSpec table.

The table (table.py) is the one definition of every parameter; this module turns it into
one frozen dataclass per group (the first part of the dotted name: ``sim``, ``control``,
``supervisor``, ...) with one typed field per parameter, and ``Params``, the groups of a
node's view. Code reads ``p.supervisor.heartbeat_timeout`` instead of looking up
``values['supervisor.heartbeat_timeout']``: a misspelt name is an AttributeError at once,
the value is of its declared type (arrays are tuples), and nothing can change it.

    p = params(scenario_for_node(scenario, 'joint_controller'))
    p.force.target, p.sim.time_step
"""

from __future__ import annotations

from dataclasses import dataclass, field, make_dataclass
from typing import Any, Mapping

from coil_deploy.core.params.table import SPECS

_TYPES = {'double': float, 'int': int, 'bool': bool, 'string': str,
          'double_array': tuple}


def _group_and_field(name: str) -> tuple[str, str]:
    group, _, rest = name.partition('.')
    return group, rest.replace('.', '_')


def _make_groups() -> dict[str, type]:
    members: dict[str, list[tuple[str, type]]] = {}
    for spec in SPECS:
        group, attr = _group_and_field(spec.name)
        members.setdefault(group, []).append((attr, _TYPES[spec.kind] | None,
                                              field(default=None)))
    return {group: make_dataclass(f'{group.title().replace("_", "")}Params', attrs,
                                  frozen=True)
            for group, attrs in members.items()}


GROUPS: dict[str, type] = _make_groups()


@dataclass(frozen=True)
class Params:
    """A node's parameters by group; groups the node does not declare are None."""

    groups: Mapping[str, Any]

    def __getattr__(self, group: str) -> Any:
        try:
            return self.__dict__['groups'][group]
        except KeyError:
            raise AttributeError(f'no parameter group {group!r} (groups: '
                                 + ', '.join(sorted(GROUPS)) + ')') from None


def params(values: Mapping[str, Any]) -> Params:
    """The typed view of validated ``values`` ({dotted name: value}). A node's values hold
    the parameters it declares; one it does not declare reads None (a group none of whose
    parameters it declares is an AttributeError). A view passed in is returned as it is."""
    if isinstance(values, Params):
        return values
    by_group: dict[str, dict[str, Any]] = {}
    for spec in SPECS:
        if spec.name not in values:
            continue
        group, attr = _group_and_field(spec.name)
        value = values[spec.name]
        by_group.setdefault(group, {})[attr] = (tuple(value) if spec.kind == 'double_array'
                                                else _TYPES[spec.kind](value))
    return Params(groups={group: GROUPS[group](**kw) for group, kw in by_group.items()})
