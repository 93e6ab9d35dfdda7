"""A node's parameters: declared from core.params.SPECS with a ParameterDescriptor
(description, unit, range, read-only) and checked by the same rule the in-process
simulation uses; a bad value refuses to start with a message naming node, parameter,
value and range. Also the time mode, and the parameter files given on the command line,
checked before rcl reads them."""

from __future__ import annotations

from typing import Any, Sequence

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.node import Node

from coil_deploy.core.params.table import (SPECS, Scenario, ScenarioError, check_consistency,
                                           coerce, specs_for)


def _descriptor(spec) -> ParameterDescriptor:
    unit = f' [{spec.unit}]' if spec.unit else ''
    d = ParameterDescriptor(description=f'{spec.description}{unit}; allowed '
                                        f'{spec.range_text()}', read_only=spec.read_only)
    if spec.kind == 'double' and spec.low is not None and spec.high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                     to_value=float(spec.high), step=0.0)]
    elif spec.kind == 'int' and spec.low is not None and spec.high is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high),
                                        step=1)]
    return d


def declare_scenario_parameters(node: Node, node_name: str) -> dict[str, Any]:
    """Declare this node's parameters and return their validated values.

    Raises ScenarioError (naming node, parameter, value and range) for a wrong type, an
    out-of-range value or an inconsistent combination.
    """
    values: dict[str, Any] = {}
    overrides = getattr(node, '_parameter_overrides', {})
    for spec in specs_for(node_name):
        try:
            value = node.declare_parameter(spec.name, spec.default, _descriptor(spec)).value
        except (InvalidParameterTypeException, InvalidParameterValueException,
                ParameterException) as exc:
            given = overrides.get(spec.name)
            raw = given.value if given is not None else '?'
            coerce(spec, raw, node_name)        # raises the precise message where it can
            raise ScenarioError(f"{node_name}: parameter '{spec.name}' = {raw!r} refused "
                                f'({exc}); allowed {spec.range_text()}') from None
        values[spec.name] = coerce(spec, list(value) if spec.kind == 'double_array' else value,
                                   node_name)
    for spec in SPECS:                          # shared values a node does not declare
        values.setdefault(spec.name, spec.default)
    try:
        check_consistency(Scenario(values=values))
    except ScenarioError as exc:
        raise ScenarioError(f'{node_name}: {exc}') from None
    unknown = [n for n in overrides if n not in values and n not in ('use_sim_time',
                                                                     'realtime')]
    if unknown:
        raise ScenarioError(f"{node_name}: unknown parameter '{unknown[0]}' in the "
                            'parameter file (not one of the declared ones)')
    return values


def declare_mode(node: Node) -> bool:
    """The time mode: realtime (wall clock) or lockstep (the default)."""
    return bool(node.declare_parameter(
        'realtime', False, ParameterDescriptor(
            description='true: wall-clock rates, commands held between arrivals; false: '
                        'lockstep on the plant\'s /clock (deterministic)',
            read_only=True)).value)


def check_parameter_files(argv: Sequence[str]) -> str | None:
    """Every --params-file of the --ros-args sections of ``argv``, read before rcl reads
    it (rcl would raise an RCLError traceback for a missing or unparsable file): None, or
    what is wrong with the first bad one."""
    import yaml
    in_ros, files = False, []
    for i, arg in enumerate(argv):
        if arg == '--ros-args':
            in_ros = True
        elif arg == '--':
            in_ros = False
        elif in_ros and arg == '--params-file' and i + 1 < len(argv):
            files.append(argv[i + 1])
    for path in files:
        problem = None
        try:
            with open(path, encoding='utf-8') as f:
                tree = yaml.safe_load(f)
            if tree is not None and not isinstance(tree, dict):     # empty: rcl takes it
                problem = "cannot be read: expected a mapping of node names to 'ros__parameters'"
        except FileNotFoundError:
            problem = 'does not exist'
        except yaml.YAMLError as exc:
            mark = getattr(exc, 'problem_mark', None)
            where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
            what = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
            problem = f'cannot be read: not valid YAML{where}: {what}'
        except (OSError, UnicodeDecodeError) as exc:
            problem = f'cannot be read: {exc}'
        if problem:
            return f"parameter file '{path}' {problem}"
    return None
