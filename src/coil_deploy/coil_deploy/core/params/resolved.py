"""The resolved scenario of a run as one ROS 2 parameter file (``DIR/scenario.yaml``).

simulate and bringup write it beside the bag, so that what read the bag later (the report
drawing the run's own geometry, a rerun) has every value the run used, defaults included,
whatever the scenario files it came from look like by then. Loading it with
:func:`~coil_deploy.core.params.table.load_scenario` gives the same values, for the
scenario and for every node: ``/**`` holds every parameter of the shared sections,
completed with the defaults; a node's section holds that node's own overrides.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import yaml

from coil_deploy.core.params.table import NODE_NAMES, SPEC_BY_NAME, Scenario, coerce, \
    validate_values

FILE_NAME = 'scenario.yaml'        # DIR/scenario.yaml, beside DIR/bag
HEADER = ('# The resolved scenario of this run (coil_deploy): every parameter, defaults\n'
          '# included. Rerun it with --scenario scenario.yaml.\n')


class _Dumper(yaml.SafeDumper):
    """Block mappings, one parameter a line; arrays on one line, as in config/."""


_Dumper.add_representer(list, lambda dumper, value: dumper.represent_sequence(
    'tag:yaml.org,2002:seq', value, flow_style=True))


def _nested(values: Mapping[str, Any]) -> dict[str, Any]:
    """{'model.base_angle': v} -> {'model': {'base_angle': v}} (the parameter-file form)."""
    tree: dict[str, Any] = {}
    for name in sorted(values):
        *groups, leaf = name.split('.')
        node = tree
        for group in groups:
            node = node.setdefault(group, {})
            if not isinstance(node, dict):
                raise ValueError(f"parameter '{name}': '{group}' is also a parameter")
        if isinstance(node.get(leaf), dict):
            raise ValueError(f"parameter '{name}' is also a group of parameters")
        node[leaf] = values[name]
    return tree


def resolved_parameters(scenario: Scenario) -> dict[str, Any]:
    """The parameter-file tree of `scenario` ({'/**': {'ros__parameters': ...}, ...})."""
    files = getattr(scenario, '_files', None)
    if files is None:                   # built in memory: its values are all there is
        shared = dict(scenario.values)
        own: dict[str, dict[str, Any]] = {}
    else:
        shared = validate_values(files.get('/**', {}), node='/**')
        own = {node: {name: coerce(SPEC_BY_NAME[name], value, node)
                      if name in SPEC_BY_NAME else value
                      for name, value in files[node].items()}
               for node in NODE_NAMES if files.get(node)}
    tree = {'/**': {'ros__parameters': _nested(shared)}}
    for node, values in own.items():
        tree[node] = {'ros__parameters': _nested(values)}
    return tree


def write_resolved_scenario(scenario: Scenario, path: str | Path) -> Path:
    """Write the resolved scenario to `path` (a ROS 2 parameter file); return the path."""
    path = Path(path)
    text = yaml.dump(resolved_parameters(scenario), Dumper=_Dumper, default_flow_style=False,
                     sort_keys=False, width=100)
    path.write_text(HEADER + text)
    return path
