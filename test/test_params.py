"""Scenario files (core/params.py) and the simulate CLI's handling of them.

Bad files are refused with a ScenarioError naming the problem; later files override
earlier ones; a node section overrides /** for that node only. The CLI turns a refusal
into exit code 2 and one line on stderr, no traceback (design.md "Commands").
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from coil_deploy.core.params.table import (ScenarioError, load_scenario, scenario_for_node)

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'
R3A = CONFIG / 'r3a_force_regulation.yaml'


def _params(text: str, node: str = '/**') -> str:
    """A parameter file with ``text`` (YAML, 2-space indents) under node.ros__parameters."""
    body = '\n'.join('    ' + line for line in text.strip('\n').splitlines())
    return f'{node}:\n  ros__parameters:\n{body}\n'


def _value(dotted: str, value: str, node: str = '/**') -> str:
    """A file setting one dotted parameter (``model.link_mass``) to a YAML value."""
    *groups, leaf = dotted.split('.')
    lines = [('  ' * i) + g + ':' for i, g in enumerate(groups)]
    lines.append('  ' * len(groups) + f'{leaf}: {value}')
    return _params('\n'.join(lines), node)


BAD_LAYOUT = [
    # id,                  file content,                                   message parts
    ('invalid_yaml',       '/**:\n  ros__parameters:\n    model: {a: [1,\n', ['not valid YAML']),
    ('not_a_mapping',      '- 1\n- 2\n',                                    ['expected a mapping']),
    ('unknown_node',       'joint_controler:\n  ros__parameters: {}\n',     ["'joint_controler'"]),
    ('no_ros_parameters',  '/**:\n  parameters: {}\n',                      ["'ros__parameters'"]),
    ('params_not_mapping', '/**:\n  ros__parameters: [1, 2]\n',             ['not a mapping']),
]

# where: parameter under /**, or node:parameter for a node section
BAD_VALUES = [
    # id,                 where,                          value,         message parts
    ('unknown_parameter', 'model.link_mas',               '0.04',        ["unknown parameter"]),
    ('unknown_in_node',   'plant_simulator:sensors.x',    '1.0',         ['plant_simulator']),
    ('negative_mass',     'model.link_mass',              '-1.0',        ['= -1 ', '[1e-06, 100] kg']),
    ('zero_rate',         'control.rate',                 '0.0',         ['= 0 ', '[1, 10000] Hz']),
    ('bend_too_large',    'model.max_bend',               '4.0',         ['= 4 ', '[0.01, 3.14159] rad']),
    ('positive_force',    'joint_controller:force.target', '0.1',        ['= 0.1 ', 'out of range']),
    ('duration_too_long', 'scenario.duration',            '100000.0',    ['= 100000 ', '[0.001, 3600] s']),
    ('not_finite',        'model.gravity',                '.nan',        ['not finite']),
    ('string_for_number', 'model.link_mass',              "'heavy'",     ["'heavy'", 'wrong type']),
    ('bool_for_number',   'model.link_mass',              'true',        ['wrong type']),
    ('number_for_bool',   'base_controller:base.enabled', '1',           ['wrong type', 'true or false']),
    ('string_for_bool',   'base_controller:base.enabled', "'no'",        ['wrong type']),
    ('float_for_int',     'base_controller:base.centre_line_cuts', '200.5', ['wrong type']),
    ('bad_choice',        'growth.source',                'magic',       ["'magic'", 'constant, geometric']),
    ('array_length',      'model.base_position',          '[0, 0, 0]',   ['has 3 values', 'expected 2']),
    ('scalar_for_array',  'model.contact_point',          '0.1',         ['wrong type']),
    ('odd_polygon',       'model.wall_polygon',           '[0, 0, 1, 0, 1, 1, 0]', ['has 7 values']),
    ('array_element',     'model.contact_point',          '[0.1, 20.0]', ['= 20 ', 'out of range']),
    ('rate_not_dividing', 'control.rate',                 '300.0',       ['300', 'does not divide']),
    ('target_beyond_max', 'force.target',                 '-0.3',        ["'force.max' = -0.2"]),
    ('zero_plane',        'model.contact_plane',          '[0.0, 0.0]',  ['zero vector']),
]


@pytest.mark.parametrize('name, where, value, parts', BAD_VALUES, ids=[b[0] for b in BAD_VALUES])
def test_bad_value_is_refused(tmp_path, name, where, value, parts):
    """Refused, and the message names the parameter (and the value and range, if any)."""
    node, _, parameter = where.rpartition(':')
    path = tmp_path / f'{name}.yaml'
    path.write_text(_value(parameter, value, node or '/**'))
    with pytest.raises(ScenarioError) as err:
        load_scenario([path])
    message = str(err.value)
    for part in [f"'{parameter}'", *parts]:
        assert part in message, f'{part!r} not in {message!r}'


def test_injection_stop_before_start_is_refused(tmp_path):
    path = tmp_path / 'schedule.yaml'
    path.write_text(_params('operator:\n  injection_start: 10.0\n  injection_stop: 5.0'))
    with pytest.raises(ScenarioError) as err:
        load_scenario([path])
    assert "'operator.injection_stop'" in str(err.value)
    assert "'operator.injection_start'" in str(err.value)


def test_bad_override_on_top_of_a_good_file_is_refused(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(_value('model.link_mass', '-1.0'))
    with pytest.raises(ScenarioError, match=r"'model\.link_mass'"):
        load_scenario([R3A, bad])


def test_missing_file_is_refused(tmp_path):
    missing = tmp_path / 'nope.yaml'
    with pytest.raises(ScenarioError) as err:
        load_scenario([R3A, missing])
    assert str(missing) in str(err.value) and 'not found' in str(err.value)


def test_no_file_is_refused():
    with pytest.raises(ScenarioError, match='no scenario file'):
        load_scenario([])


@pytest.mark.parametrize('path', sorted(CONFIG.glob('*.yaml')), ids=lambda p: p.name)
def test_every_config_file_loads(path):
    files = [path]
    if path.name == 'r3b_continue_nearest.yaml':
        files = [CONFIG / 'r3b_thesis_ch3_literal.yaml', path]
    scenario = load_scenario(files)
    assert scenario.values['scenario.name']


def test_defaults_are_the_common_model(tmp_path):
    """An empty /** section gives the scenarios.md common model."""
    path = tmp_path / 'empty.yaml'
    path.write_text('/**:\n  ros__parameters: {}\n')
    v = load_scenario([path]).values
    r3a = load_scenario([R3A]).values
    for name in ('model.base_position', 'model.max_indentation', 'model.wall_polygon',
                 'force.target', 'model.joint_stiffness', 'control.rate'):
        assert v[name] == pytest.approx(r3a[name])


# --- Overrides ------------------------------------------------------------------------------

def test_later_file_overrides_earlier(tmp_path):
    second = tmp_path / 'second.yaml'
    second.write_text(_value('force.target', '-0.05'))
    assert load_scenario([R3A]).values['force.target'] == -0.1
    scenario = load_scenario([R3A, second])
    assert scenario.values['force.target'] == -0.05
    for node in ('joint_controller', 'safety_supervisor'):
        assert scenario_for_node(scenario, node)['force.target'] == -0.05
    # and the other values stay as the first file set them
    assert scenario.values['scenario.name'] == 'r3a_force_regulation'


def test_node_section_overrides_shared_value_for_that_node_only(tmp_path):
    mismatch = tmp_path / 'mismatch.yaml'
    mismatch.write_text(_value('model.link_mass', '0.05', node='plant_simulator'))
    scenario = load_scenario([R3A, mismatch])
    assert scenario_for_node(scenario, 'plant_simulator')['model.link_mass'] == 0.05
    for node in ('joint_controller', 'base_controller', 'safety_supervisor',
                 'growth_estimator'):
        assert scenario_for_node(scenario, node)['model.link_mass'] == 0.04
    # a node's own section of an earlier file survives a later /** for other keys
    assert scenario_for_node(scenario, 'plant_simulator')['initial.joint_angles'] == \
        pytest.approx([0.8975979010256552, 1.0471975511965976])


def test_node_section_value_is_validated(tmp_path):
    bad = tmp_path / 'bad_node.yaml'
    bad.write_text(_value('force.target', '-0.5', node='joint_controller'))
    with pytest.raises(ScenarioError, match=r"'force\.target'"):
        load_scenario([R3A, bad])


# --- CLI ------------------------------------------------------------------------------------

def _simulate(*args, cwd):
    return subprocess.run([sys.executable, '-m', 'coil_deploy.simulate', *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=300)


CLI_BAD = [
    # id,             content,                                         named in the message
    ('out_of_range',  _value('model.link_mass', '-1.0'),               "'model.link_mass'"),
    ('wrong_type',    _value('control.rate', "'fast'"),                "'control.rate'"),
    ('bow_tie_wall',  _value('model.wall_polygon', '[0, 0, 1, 1, 1, 0, 0, 1]'),
                                                                       "'model.wall_polygon'"),
    ('invalid_yaml',  BAD_LAYOUT[0][1],                                'invalid_yaml.yaml'),
]


@pytest.mark.parametrize('name, content, names', CLI_BAD, ids=[c[0] for c in CLI_BAD])
def test_cli_refuses_bad_scenario(tmp_path, name, content, names):
    bad = tmp_path / f'{name}.yaml'
    bad.write_text(content)
    proc = _simulate('--scenario', bad, '--out', tmp_path / 'out', '--no-report', cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert 'Traceback' not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert names in lines[0]


@pytest.fixture(scope='module')
def short_r3a(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('cli_r3a')
    short = tmp / 'short.yaml'
    short.write_text(_value('scenario.duration', '0.5'))
    out = tmp / 'out'
    proc = _simulate('--scenario', R3A, '--scenario', short, '--out', out, '--no-report',
                     cwd=tmp)
    return proc, out


def test_cli_good_scenario_exits_0(short_r3a):
    proc, out = short_r3a
    assert proc.returncode == 0, proc.stderr
    assert 'Traceback' not in proc.stderr


def test_cli_writes_bag_and_summary(short_r3a):
    proc, out = short_r3a
    meta = yaml.safe_load((out / 'bag' / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    assert info['message_count'] > 0
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['outcome'] == 'completed' and summary['break'] is None
    assert summary['simulated_time_s'] == pytest.approx(0.5)
    assert summary['messages'] == info['message_count']
    assert not (out / 'report').exists()


def test_cli_break_exits_3(tmp_path):
    out = tmp_path / 'out'
    proc = _simulate('--scenario', CONFIG / 'r3b_thesis_ch3_literal.yaml', '--out', out,
                     '--no-report', cwd=tmp_path)
    assert proc.returncode == 3, proc.stderr
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['outcome'] == 'break'
    assert summary['break']['time'] == 0.0
    assert summary['break']['reason'].startswith('target_unreachable')
    assert '2.10 mm' in summary['break']['reason']


# --- The resolved scenario of a run (DIR/scenario.yaml) --------------------------------------

RESOLVED_CASES = [
    ('r3a', [R3A]),
    ('r3b_nearest', [CONFIG / 'r3b_thesis_ch3_literal.yaml', CONFIG / 'r3b_continue_nearest.yaml']),
    ('mismatch', [CONFIG / 'r4c_mismatch_plant_cylinder.yaml']),
]


@pytest.mark.parametrize('name, files', RESOLVED_CASES, ids=[c[0] for c in RESOLVED_CASES])
def test_resolved_scenario_loads_back_the_same(tmp_path, name, files):
    from coil_deploy.core.params.resolved import write_resolved_scenario
    from coil_deploy.core.params.table import NODE_NAMES
    scenario = load_scenario(files)
    path = write_resolved_scenario(scenario, tmp_path / 'scenario.yaml')
    again = load_scenario([path])
    assert dict(again.values) == dict(scenario.values)
    for node in NODE_NAMES:                 # node sections (model mismatch) survive
        assert scenario_for_node(again, node) == scenario_for_node(scenario, node), node


def test_resolved_scenario_keeps_a_node_override(tmp_path):
    from coil_deploy.core.params.resolved import write_resolved_scenario
    mismatch = tmp_path / 'mismatch.yaml'
    mismatch.write_text(_value('model.link_mass', '0.05', node='plant_simulator'))
    path = write_resolved_scenario(load_scenario([R3A, mismatch]), tmp_path / 'scenario.yaml')
    tree = yaml.safe_load(path.read_text())
    assert tree['plant_simulator']['ros__parameters']['model'] == {'link_mass': 0.05}
    assert tree['/**']['ros__parameters']['model']['link_mass'] == 0.04
    assert scenario_for_node(load_scenario([path]), 'plant_simulator')['model.link_mass'] == 0.05


def test_cli_writes_the_resolved_scenario(short_r3a):
    proc, out = short_r3a
    written = load_scenario([out / 'scenario.yaml'])
    assert dict(written.values) == dict(load_scenario([R3A, out.parent / 'short.yaml']).values)
    assert written.values['scenario.duration'] == 0.5


class _Terminal:
    def __init__(self, tty):
        self.tty, self.text = tty, ''

    def isatty(self):
        return self.tty

    def write(self, text):
        self.text += text

    def flush(self):
        pass


def test_progress_bar_on_a_terminal_only():
    from coil_deploy.app.progress import Progress
    term = _Terminal(True)
    bar = Progress('r4a', 25.0, unit='s', stream=term)
    bar(12.5)
    bar.done()
    assert term.text == '\rr4a [' + '#' * 15 + '.' * 15 + '] t =  12.50 s\n'
    fraction = _Terminal(True)
    Progress('r3a', stream=fraction)(0.25)
    assert fraction.text.endswith(' 25.0%')
    pipe = _Terminal(False)
    bar = Progress('r3a', stream=pipe)
    bar(0.5)
    bar.done()
    assert pipe.text == ''
