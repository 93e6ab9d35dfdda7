"""Every parameter of every node refused at start-up, table-driven over core.params.SPECS.

The issue: "every parameter of every node: an out-of-range value, a wrong type and a
missing file are refused at start-up with a message naming node, parameter, value and
range (a table-driven test over all declared parameters)".

In-process (one rclpy context for the module): for every node of NODE_NAMES and every
spec of specs_for(node), the node's declarations (ros/parameters.py
declare_scenario_parameters, which each node class calls first in its constructor, on an
rclpy node of the node's name) are made with a parameter override that is out of range
(where the spec has a range: low/high, choices, array length or element range; a bool or
a free string has none, so no such case is made for it) and with one of a wrong type;
ScenarioError must name node, parameter, the value given and spec.range_text(). The real
node classes are built for the first cases of each node (the same message) and with the
defaults (they declare exactly their table entries). (Building the real class, a
lifecycle node with its services, for each of the 1,500 cases took 160 s here, and rclpy
leaks about 120 kB of native memory per node built and destroyed, each one slower than
the one before: 13 ms at first, 69 ms after 600.)

Process-level, per executable (the console scripts of the venv): a --params-file that
does not exist, one that is not valid YAML and one that ROS 2 cannot use must each give
exit code 2 within 20 s and one line naming node and file; one out-of-range value through
a parameter file (``/**: ros__parameters``) gives exit 2 and the same message as
in-process. test_package.py does the -p route (model.link_mass:=-1.0) on the colcon
install; test_params.py the in-process scenario loader.

DDS stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) in a ROS_DOMAIN_ID
held by this process (orchestration.claim_domain_id).
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml

from coil_deploy.core.params.table import NODE_NAMES, SPECS, ParamSpec, ScenarioError, specs_for

VENV_BIN = Path(sys.executable).parent
PROCESS_TIMEOUT_S = 20.0

# Parameters every node declares besides the table's (declare_mode, rclpy's own).
NOT_IN_TABLE = {'use_sim_time', 'realtime', 'start_type_description_service'}

pytestmark = pytest.mark.timeout(300)

_domain: list[int] = []


def domain_id() -> int:
    """One ROS_DOMAIN_ID for this module, locked for this process (claim_domain_id)."""
    if not _domain:
        from coil_deploy.app.orchestration import claim_domain_id
        _domain.append(claim_domain_id())
    return _domain[0]


# -- the table ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    node: str
    spec: ParamSpec
    what: str           # e.g. 'above_high', 'wrong_length', 'string_for_double'
    value: Any
    text: str           # the value as the message must give it

    @property
    def id(self) -> str:
        return f'{self.node}:{self.spec.name}:{self.what}'


def _g(value: float) -> str:
    return f'{value:g}'


def _above(spec: ParamSpec):
    value = spec.high + abs(spec.high) + 1
    return int(value) if spec.kind == 'int' else float(value)


def _below(spec: ParamSpec):
    value = spec.low - abs(spec.low) - 1
    return int(value) if spec.kind == 'int' else float(value)


def _number_text(spec: ParamSpec, value) -> str:
    return str(value) if spec.kind == 'int' else _g(value)


def out_of_range(spec: ParamSpec) -> list[tuple[str, Any, str]]:
    """(what, value, text) outside the spec's range; none for a spec without a range."""
    if spec.kind == 'bool':
        return []                                   # true or false: nothing outside
    if spec.kind == 'string':
        if not spec.choices:
            return []                               # any string is allowed
        value = 'not_' + '_or_'.join(spec.choices)
        return [('not_a_choice', value, repr(value))]
    if spec.kind == 'double_array':
        default = [float(v) for v in spec.default]
        n = spec.length + 1 if spec.length else 4   # polygons: an even number >= 6
        wrong = (default * n)[:n]                   # every element in range
        cases = [('wrong_length', wrong, repr(wrong))]
        if spec.high is not None:
            element = list(default)
            element[0] = _above(spec)
            cases.append(('element_above_high', element, _g(element[0])))
        if spec.low is not None:
            element = list(default)
            element[-1] = _below(spec)
            cases.append(('element_below_low', element, _g(element[-1])))
        return cases
    cases = []
    if spec.high is not None:
        value = _above(spec)
        cases.append(('above_high', value, _number_text(spec, value)))
    if spec.low is not None:
        value = _below(spec)
        cases.append(('below_low', value, _number_text(spec, value)))
    return cases


WRONG_TYPES: dict[str, list[tuple[str, Any]]] = {
    'double': [('string_for_double', 'heavy'), ('bool_for_double', True)],
    'int': [('double_for_int', 2.5), ('string_for_int', 'many')],
    'bool': [('string_for_bool', 'yes'), ('int_for_bool', 1)],
    'string': [('double_for_string', 1.5), ('bool_for_string', False)],
    'double_array': [('string_for_array', '[0.1, 0.2]'), ('double_for_array', 0.5)],
}


def wrong_type(spec: ParamSpec) -> list[tuple[str, Any, str]]:
    return [(what, value, repr(value)) for what, value in WRONG_TYPES[spec.kind]]


def cases(kind) -> list[Case]:
    return [Case(node, spec, what, value, text)
            for node in NODE_NAMES for spec in specs_for(node)
            for what, value, text in kind(spec)]


RANGE_CASES = cases(out_of_range)
TYPE_CASES = cases(wrong_type)
# Specs with nothing outside their range: bools and strings without choices.
NO_RANGE = sorted({s.name for s in SPECS if s.kind == 'bool' or (s.kind == 'string'
                                                                 and not s.choices)})


def test_the_table_covers_every_declared_parameter():
    """Every (node, spec) has wrong-type cases; every one with a range has out-of-range
    cases (the only ones without: bools and strings without choices, NO_RANGE)."""
    pairs = {(n, s.name) for n in NODE_NAMES for s in specs_for(n)}
    assert {(c.node, c.spec.name) for c in TYPE_CASES} == pairs
    ranged = {(c.node, c.spec.name) for c in RANGE_CASES}
    assert ranged == {(n, s) for n, s in pairs if s not in NO_RANGE}
    assert all(specs_for(n) for n in NODE_NAMES)


# -- in-process: the real node classes in one rclpy context ---------------------------------
@pytest.fixture(scope='module')
def ros_context():
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        mp.setenv('ROS_DOMAIN_ID', str(domain_id()))
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain_id(),
                   signal_handler_options=SignalHandlerOptions.NO)
        try:
            yield ctx
        finally:
            ctx.try_shutdown()


def node_class(node: str):
    """The node class, as its executable's main() and the container build it."""
    from coil_deploy.ros.container import NODE_CLASSES
    module, name = NODE_CLASSES[node]
    return getattr(importlib.import_module(f'coil_deploy.ros.nodes.{module}'), name)


def _destroy_partial(exc: BaseException) -> None:
    """Destroy the node a constructor left behind when it raised (found in the frames)."""
    from rclpy.node import Node
    seen = set()
    tb = exc.__traceback__
    while tb is not None:
        obj = tb.tb_frame.f_locals.get('self')
        if isinstance(obj, Node) and id(obj) not in seen:
            seen.add(id(obj))
            obj.destroy_node()
        tb = tb.tb_next


def refusal(ctx, node: str, name: str, value, real: bool = False) -> str | None:
    """Declare ``node``'s parameters with ``name`` = value, on an rclpy node of that name
    (``real``: build the node class); the ScenarioError message, or None if accepted."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from coil_deploy.ros.parameters import declare_scenario_parameters
    overrides = [Parameter(name, value=value)]
    if real:
        try:
            built = node_class(node)(context=ctx, parameter_overrides=overrides)
        except ScenarioError as exc:
            _destroy_partial(exc)
            return str(exc)
        built.destroy_node()
        return None
    bare = Node(node, context=ctx, parameter_overrides=overrides,
                start_parameter_services=False, enable_rosout=False)
    try:
        declare_scenario_parameters(bare, node)
    except ScenarioError as exc:
        return str(exc)
    finally:
        bare.destroy_node()
    return None


def check_message(case: Case, message: str | None) -> None:
    assert message is not None, f'{case.id}: {case.value!r} was accepted'
    assert message.startswith(f'{case.node}: '), message
    assert f"'{case.spec.name}'" in message, message
    assert f"'{case.spec.name}' = {case.text}" in message, (case.text, message)
    assert case.spec.range_text() in message, (case.spec.range_text(), message)
    assert '\n' not in message, message


@pytest.mark.parametrize('case', RANGE_CASES, ids=[c.id for c in RANGE_CASES])
def test_out_of_range_value_is_refused(ros_context, case):
    check_message(case, refusal(ros_context, case.node, case.spec.name, case.value))


@pytest.mark.parametrize('case', TYPE_CASES, ids=[c.id for c in TYPE_CASES])
def test_wrong_type_is_refused(ros_context, case):
    check_message(case, refusal(ros_context, case.node, case.spec.name, case.value))


def _first_cases(cases: list[Case]) -> list[Case]:
    return [next(c for c in cases if c.node == n) for n in NODE_NAMES
            if any(c.node == n for c in cases)]


@pytest.mark.parametrize('case', _first_cases(RANGE_CASES) + _first_cases(TYPE_CASES),
                         ids=lambda c: c.id)
def test_the_node_class_refuses_as_its_declarations_do(ros_context, case):
    message = refusal(ros_context, case.node, case.spec.name, case.value, real=True)
    check_message(case, message)
    assert message == refusal(ros_context, case.node, case.spec.name, case.value)


@pytest.mark.parametrize('node', NODE_NAMES)
def test_a_node_declares_exactly_its_table_entries(ros_context, node):
    """The table is what the node declares: with the defaults it starts, and its
    parameters are specs_for(node) plus the time mode and rclpy's own."""
    built = node_class(node)(context=ros_context)
    try:
        declared = set(built._parameters)
    finally:
        built.destroy_node()
    assert declared - NOT_IN_TABLE == {s.name for s in specs_for(node)}


# -- process-level: the executables ---------------------------------------------------------
def run(executable: str, *ros_args: str, cwd: Path) -> tuple[int, list[str]]:
    """Run a console script with --ros-args; (exit code, non-empty output lines)."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(domain_id()), PYTHONUNBUFFERED='1')
    try:
        proc = subprocess.run([str(VENV_BIN / executable), '--ros-args', *ros_args],
                              cwd=cwd, env=env, capture_output=True, text=True,
                              timeout=PROCESS_TIMEOUT_S)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f'{executable} still running after {PROCESS_TIMEOUT_S} s: {exc.stderr}')
    lines = [line for line in (proc.stdout + proc.stderr).splitlines() if line.strip()]
    return proc.returncode, lines


def refused(name: str, code: int, lines: list[str]) -> str:
    """The one line of a refusal (exit 2, no traceback)."""
    text = '\n'.join(lines)
    assert code == 2, f'{name}: exit {code}\n{text}'
    assert 'Traceback' not in text, text
    assert len(lines) == 1, text
    prefix = f'{name}: refusing to start: '
    assert lines[0].startswith(prefix), text
    return lines[0][len(prefix):]


def nested(dotted: str, value) -> dict:
    *groups, leaf = dotted.split('.')
    tree: dict = {leaf: value}
    for g in reversed(groups):
        tree = {g: tree}
    return tree


@pytest.mark.parametrize('name', NODE_NAMES)
def test_missing_parameter_file_is_refused(name, tmp_path):
    path = '/nonexistent/dir/missing.yaml'
    message = refused(name, *run(name, '--params-file', path, cwd=tmp_path))
    assert message == f"parameter file '{path}' does not exist", message


@pytest.mark.parametrize('name', NODE_NAMES)
def test_unparsable_parameter_file_is_refused(name, tmp_path):
    path = tmp_path / 'broken.yaml'
    path.write_text('/**:\n  ros__parameters:\n    model: {link_mass: [1,\n')
    message = refused(name, *run(name, '--params-file', str(path), cwd=tmp_path))
    assert message.startswith(f"parameter file '{path}' cannot be read: "), message
    assert 'not valid YAML' in message and 'line 4' in message, message


@pytest.mark.parametrize('name', NODE_NAMES)
def test_parameter_file_ros_cannot_use_is_refused(name, tmp_path):
    """Valid YAML, but not a mapping of node names: ROS 2's parser refuses it."""
    path = tmp_path / 'list.yaml'
    path.write_text('- 1\n- 2\n')
    message = refused(name, *run(name, '--params-file', str(path), cwd=tmp_path))
    assert message.startswith(f"parameter file '{path}' cannot be read: "), message
    assert 'mapping' in message, message


@pytest.mark.parametrize('name', NODE_NAMES)
def test_parameter_file_only_rcl_refuses_is_refused_without_traceback(name, tmp_path):
    """A mapping rcl's parser still refuses: its error (after rcl's own log line) in one
    refusal line naming node and file, exit 2, no RCLError traceback."""
    path = tmp_path / 'values_first.yaml'
    path.write_text('/**:\n  ros__parameters: [1, 2]\n')
    code, lines = run(name, '--params-file', str(path), cwd=tmp_path)
    rcl_log = [line for line in lines if line.startswith('[ERROR]') and '[rcl]' in line]
    message = refused(name, code, [line for line in lines if line not in rcl_log])
    assert f'{path}' in message and 'ros__parameters' in message, message


@pytest.mark.parametrize('name', NODE_NAMES)
def test_a_good_file_before_a_missing_one_is_still_refused(name, tmp_path):
    """Every --params-file is checked, not only the first; later --ros-args too."""
    good = tmp_path / 'good.yaml'
    good.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'scenario': {
        'duration': 1.0}}}}))
    missing = tmp_path / 'gone.yaml'
    code, lines = run(name, '--params-file', str(good), '--', '--ros-args',
                      '--params-file', str(missing), cwd=tmp_path)
    assert refused(name, code, lines) == f"parameter file '{missing}' does not exist"


# One out-of-range value per executable through a parameter file (test_package.py gives
# model.link_mass:=-1.0 with -p to all six): a parameter of that node, several kinds.
FILE_VALUES = {
    'plant_simulator': ('sensors.fbg_noise', 2.0, '2'),
    'joint_controller': ('base.centre_line_cuts', 1, '1'),
    'base_controller': ('base.delta_w_method', 'newton', "'newton'"),
    'growth_estimator': ('growth.mesh_resolution', 4, '4'),
    'safety_supervisor': ('supervisor.force_margin', 1.5, '1.5'),
    'operator_console': ('operator.injection_rate', 0.5, '0.5'),
}


@pytest.mark.parametrize('name', NODE_NAMES)
def test_out_of_range_value_in_a_parameter_file_is_refused(name, tmp_path):
    parameter, value, text = FILE_VALUES[name]
    spec = next(s for s in specs_for(name) if s.name == parameter)
    path = tmp_path / 'bad_value.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': nested(parameter, value)}}))
    message = refused(name, *run(name, '--params-file', str(path), cwd=tmp_path))
    assert message.startswith(f'{name}: '), message
    assert f"'{parameter}' = {text}" in message, message
    assert spec.range_text() in message, message
