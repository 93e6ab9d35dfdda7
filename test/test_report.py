"""Tests of coil_deploy.bag.reader and coil_deploy.analysis.figures on synthetic bags."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from coil_deploy.bag.reader import DESIGN_TOPICS, BagReadError, RunData, TimeSeries, read_bag
from coil_deploy.bag.reader import read_marker_scenes
from coil_deploy.analysis.figures import (
    ReportParameterError,
    main,
    peak_value,
    plot_beta_sweep,
    write_report,
)
from coil_deploy.analysis.metrics import settling_time

try:
    import conftest_report_helpers as helpers
except ImportError:  # test/ collected as a package
    from test import conftest_report_helpers as helpers

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'
ALL_FIGURES = ['contact_force.png', 'tip_position.png', 'joint_bends.png',
               'base_displacement.png', 'base_velocity.png', 'deployment_snapshots.png']


@pytest.fixture(scope='module')
def signals():
    return helpers.synthetic_signals(duration=12.0, rate=100.0, break_time=8.0)


@pytest.fixture(scope='module')
def full_bag(tmp_path_factory, signals):
    return helpers.write_bag(tmp_path_factory.mktemp('full') / 'bag', signals, extra_topic=True)


@pytest.fixture(scope='module')
def full_run(full_bag):
    return read_bag(full_bag)


@pytest.fixture(scope='module')
def force_only_bag(tmp_path_factory, signals):
    return helpers.write_bag(tmp_path_factory.mktemp('force') / 'bag', signals,
                             topics=['/plant/contact_force'])


# ---------------------------------------------------------------------------
# read_bag: what was written comes back.


def test_read_bag_lists_topics(full_run):
    assert full_run.missing_topics == []
    assert full_run.ignored_topics == ['/unknown/extra']
    assert full_run.warnings == []
    assert set(full_run.message_counts) == set(DESIGN_TOPICS)
    assert full_run.message_counts['/plant/contact_force'] == 1201
    assert full_run.message_counts['/visualization/markers'] == 25
    assert full_run.message_counts['/constraints/feasible_region'] == 121


def test_read_bag_time_series_values(full_run, signals):
    sig, run = signals, full_run
    np.testing.assert_allclose(run.contact_force.stamp, sig.t, atol=1e-9)
    np.testing.assert_allclose(run.contact_force.log_time, sig.t, atol=1e-9)
    force = -sig.f_e[:, None] * sig.u
    np.testing.assert_allclose(run.contact_force.force[:, :2], force, atol=1e-15)
    np.testing.assert_allclose(run.contact_force.F_e, sig.f_e, atol=1e-15)
    np.testing.assert_allclose(run.force_estimate.F_e, 1.01 * sig.f_e, atol=1e-15)
    np.testing.assert_array_equal(run.joint_states.position, sig.bends)
    np.testing.assert_array_equal(run.joint_targets.position, sig.bend_targets)
    np.testing.assert_array_equal(run.tendon_torque_cmd.effort, sig.tau)
    np.testing.assert_array_equal(run.base_displacement.w, sig.w)
    np.testing.assert_array_equal(run.base_velocity_cmd.wdot, sig.wdot)
    np.testing.assert_array_equal(run.injection_rate_cmd.tau_in, sig.tau_in)
    np.testing.assert_array_equal(run.centre_line_error.delta_w, sig.delta_w)
    np.testing.assert_array_equal(run.tip_position.xy, sig.tip)
    np.testing.assert_array_equal(run.tip_target.xy, sig.tip_target)
    for name in ('t_c', 'm_c', 'r_t', 'r_m'):
        np.testing.assert_array_equal(run.coil_growth[name], getattr(sig, name))
    np.testing.assert_allclose(run.clock.stamp, sig.t, atol=1e-9)
    assert run.joint_states.position.shape == (1201, 2)
    assert run.contact_force.force.shape == (1201, 3)
    assert run.base_displacement.w.shape == (1201,)


def test_force_sign_convention(full_run):
    f_e = full_run.contact_force.F_e
    no_contact = full_run.contact_force.stamp < 0.25
    assert np.all(f_e <= 0.0)
    # Zero force gives F_e = 0.0 exactly, not -0.0.
    assert np.all(f_e[no_contact] == 0.0) and not np.any(np.signbit(f_e[no_contact]))
    norms = np.linalg.norm(full_run.contact_force.force, axis=1)
    np.testing.assert_allclose(f_e, -norms)


def test_read_bag_polygons_break_diagnostics(full_run, signals):
    region = full_run.feasible_region
    assert len(region) == 121
    np.testing.assert_allclose(region.polygons[50], helpers.feasible_polygon(signals.w[500]),
                               atol=1e-7)  # Point32 is float32
    stamp, polygon = region.nearest(5.04)
    assert stamp == pytest.approx(5.0) and polygon.shape == (4, 2)
    assert full_run.safety_break.as_list() == [(0.0, False), (8.0, True)]
    assert full_run.safety_break.first_true() == pytest.approx(8.0)
    records = full_run.diagnostics
    assert len(records) == 2 * 13
    error = [r for r in records if r.level == 2]
    assert error[0].name == 'safety_supervisor'
    assert error[0].stamp == pytest.approx(8.0)
    assert error[0].values == {'reason': 'target outside C_join'}
    assert error[0].message == 'break issued'


def test_read_marker_scenes(full_run, signals):
    scene_0, scene_mid = read_marker_scenes(full_run, [0.0, 6.1])
    assert scene_0.log_time == pytest.approx(0.0)
    assert scene_mid.log_time == pytest.approx(6.0)
    (wall,) = scene_mid.shapes['wall']
    assert wall.kind == 'line'
    np.testing.assert_allclose(wall.points, helpers.WALL + helpers.WALL[:1])
    (catheter,) = scene_mid.shapes['catheter']
    np.testing.assert_allclose(catheter.points[-1], signals.tip[600], atol=1e-12)
    (coil,) = scene_mid.shapes['coil']
    assert coil.kind == 'circle'
    assert coil.radius == pytest.approx(signals.t_c[600] / 2)


def test_joint_names_order_the_bends(tmp_path):
    ts = helpers
    bag = tmp_path / 'bag'
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/fbg/joint_states', 'sensor_msgs/msg/JointState',
                                     typestore=ts.TYPESTORE)
        msg = ts.joint_state(0.0, ('tip_joint_2', 'tip_joint_1'), [0.6, 0.1])
        writer.write(conn, 0, ts.TYPESTORE.serialize_cdr(msg, msg.__msgtype__))
        bad = writer.add_connection('/plant/contact_force', 'std_msgs/msg/Bool',
                                    typestore=ts.TYPESTORE)
        writer.write(bad, 1, ts.TYPESTORE.serialize_cdr(ts.T['std_msgs/msg/Bool'](data=True),
                                                        'std_msgs/msg/Bool'))
    run = read_bag(bag)
    np.testing.assert_array_equal(run.joint_states.position, [[0.1, 0.6]])
    # A design topic with the wrong type is reported, not read.
    assert run.contact_force is None
    assert '/plant/contact_force' in run.missing_topics
    assert any('/plant/contact_force' in w and 'std_msgs/msg/Bool' in w for w in run.warnings)


# ---------------------------------------------------------------------------
# Bad bags: a BagReadError naming the file; main() returns 2 with one line.


def _truncated_copy(bag: Path, dest: Path, keep) -> Path:
    shutil.copytree(bag, dest)
    mcap = helpers.storage_file(dest)
    data = mcap.read_bytes()
    mcap.write_bytes(keep(data))
    return dest


TRUNCATIONS = {
    'half': lambda b: b[: len(b) // 2],
    'last byte': lambda b: b[:-1],
    'header only': lambda b: b[:10],
    'empty': lambda b: b'',
    # The footer's summary offset (bytes -28..-20 of the 37-byte footer) pointing nowhere.
    'bad summary offset': lambda b: b[:-28] + bytes(x ^ 0xFF for x in b[-28:-20]) + b[-20:],
}
# Scrambled message payloads are not in the table: rosbags writes chunks without a CRC,
# so garbage inside a payload can decode as (wrong) numbers and no reader can tell.


@pytest.mark.parametrize('how', list(TRUNCATIONS))
def test_truncated_or_corrupt_mcap_raises(full_bag, tmp_path, how):
    bag = _truncated_copy(full_bag, tmp_path / 'broken', TRUNCATIONS[how])
    with pytest.raises(BagReadError) as info:
        read_bag(bag)
    assert str(helpers.storage_file(bag)) in str(info.value)
    assert isinstance(info.value, ValueError)
    assert info.value.__cause__ is None  # no rosbags traceback chained


def test_truncated_mcap_file_given_directly(full_bag, tmp_path):
    mcap = tmp_path / 'run.mcap'
    mcap.write_bytes(helpers.storage_file(full_bag).read_bytes()[:5000])
    with pytest.raises(BagReadError, match='run.mcap'):
        read_bag(mcap)


def test_directory_without_metadata(tmp_path):
    (tmp_path / 'empty_dir').mkdir()
    with pytest.raises(BagReadError, match='metadata.yaml') as info:
        read_bag(tmp_path / 'empty_dir')
    assert str(tmp_path / 'empty_dir') in str(info.value)


def test_missing_path(tmp_path):
    with pytest.raises(BagReadError, match='does not exist') as info:
        read_bag(tmp_path / 'nowhere')
    assert str(tmp_path / 'nowhere') in str(info.value)


def test_metadata_listing_a_missing_file(full_bag, tmp_path):
    bag = tmp_path / 'nofile'
    shutil.copytree(full_bag, bag)
    helpers.storage_file(bag).unlink()
    with pytest.raises(BagReadError, match='missing'):
        read_bag(bag)


@pytest.mark.parametrize('case', ['truncated', 'no metadata', 'missing'])
def test_main_returns_2_with_one_line(full_bag, tmp_path, capsys, case):
    if case == 'truncated':
        bag = _truncated_copy(full_bag, tmp_path / 'broken', TRUNCATIONS['half'])
        named = str(helpers.storage_file(bag))
    elif case == 'no metadata':
        bag = tmp_path / 'plain'
        bag.mkdir()
        named = str(bag)
    else:
        bag = tmp_path / 'absent'
        named = str(bag)
    code = main([str(bag), '--out', str(tmp_path / 'out')])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count('\n') == 1 and err.endswith('\n')
    assert named in err
    assert 'Traceback' not in err


def test_main_refuses_positive_f_star(full_bag, tmp_path, capsys):
    assert main([str(full_bag), '--out', str(tmp_path), '--f-star', '0.1']) == 2
    assert 'f_star' in capsys.readouterr().err


# ---------------------------------------------------------------------------
# The report.


def test_force_only_bag_gives_only_the_force_figure(force_only_bag, tmp_path):
    out = tmp_path / 'report'
    summary = write_report(force_only_bag, out)
    assert summary['figures'] == ['contact_force.png']
    assert sorted(p.name for p in out.glob('*.png')) == ['contact_force.png']
    expected_missing = [t for t in DESIGN_TOPICS if t != '/plant/contact_force']
    assert summary['missing_topics'] == expected_missing
    assert set(summary['skipped_figures']) == set(ALL_FIGURES) - {'contact_force.png'}
    assert summary['final_w'] is None and summary['break_issued'] is False
    assert summary['final_F_e'] == pytest.approx(helpers.first_order_force(np.array([12.0]))[0])
    on_disk = json.loads((out / 'report_summary.json').read_text())
    assert on_disk == summary


def test_full_report(full_bag, signals, tmp_path, capsys):
    out = tmp_path / 'report'
    assert main([str(full_bag), '--out', str(out), '--eps', '1e-3']) == 0
    summary = json.loads((out / 'report_summary.json').read_text())
    assert summary['figures'] == ALL_FIGURES
    for name in ALL_FIGURES:
        data = (out / name).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10_000
    assert summary['missing_topics'] == []
    assert summary['eps'] == 1e-3
    assert summary['final_w'] == pytest.approx(signals.w[-1])
    after_6 = signals.t >= 6.0
    assert summary['max_abs_delta_w_after_6s'] == pytest.approx(
        np.max(np.abs(signals.delta_w[after_6])))
    assert summary['max_abs_wdot'] == pytest.approx(np.max(np.abs(signals.wdot)))
    assert summary['break_issued'] is True
    assert summary['break_time'] == pytest.approx(8.0)
    assert summary['break_time_source'] == '/safety/break'
    assert summary['break_reason'] == 'target outside C_join'
    assert summary['growth_start_time'] == pytest.approx(5.0)
    assert summary['growth_stop_time'] == pytest.approx(10.0)
    assert summary['first_contact_time'] == pytest.approx(0.26)
    assert summary['final_tip_error'] == pytest.approx(0.0, abs=1e-12)
    assert summary['exceeded_f_max'] is False
    assert 'wrote 6 figure(s)' in capsys.readouterr().out


def test_summary_settling_and_peak_from_a_bag(tmp_path):
    # First-order F_e: 2 % settling at t_contact + tau ln 50; peak is the last (deepest) sample.
    sig = helpers.synthetic_signals(duration=6.0, rate=1000.0)
    bag = helpers.write_bag(tmp_path / 'bag', sig, topics=['/plant/contact_force'])
    summary = write_report(bag, tmp_path / 'out', f_star=-0.1)
    expected = sig.t_contact + sig.tau_f * math.log(50.0)
    assert summary['settling_time_2pct'] == pytest.approx(expected, abs=2e-3)
    assert summary['peak_F_e'] == pytest.approx(sig.f_e[-1])
    assert summary['peak_F_e_time'] == pytest.approx(6.0)
    assert summary['overshoot_percent'] == 0.0
    # A tighter reference the signal never reaches: no settling time.
    summary = write_report(bag, tmp_path / 'out2', f_star=-0.12)
    assert summary['settling_time_2pct'] is None


def _underdamped(t, f_star=-0.1, a=2.0, b=4.0):
    return f_star * (1.0 - np.exp(-a * t) * (np.cos(b * t) + a / b * np.sin(b * t)))


def test_peak_and_overshoot_of_an_underdamped_response(tmp_path):
    t = np.linspace(0.0, 6.0, 6001)
    f_e = _underdamped(t)
    run = RunData(contact_force=TimeSeries('/plant/contact_force', t, t.copy(),
                                           {'F_e': f_e, 'force': np.zeros((t.size, 3))}))
    run.refresh_missing()
    summary = write_report(run, tmp_path)
    overshoot = math.exp(-2.0 * math.pi / 4.0)  # peak of the step response at t = pi / b
    assert summary['peak_F_e_time'] == pytest.approx(math.pi / 4.0, abs=1e-3)
    assert summary['peak_F_e'] == pytest.approx(-0.1 * (1 + overshoot), rel=1e-6)
    assert summary['overshoot_percent'] == pytest.approx(100 * overshoot, rel=1e-4)
    # Reference settling time by brute force on a much finer grid.
    fine = np.linspace(0.0, 6.0, 600_001)
    outside = np.abs(_underdamped(fine) + 0.1) > 0.002
    expected = fine[np.flatnonzero(outside)[-1]]
    assert summary['settling_time_2pct'] == pytest.approx(expected, abs=1e-4)
    assert summary['figures'] == ['contact_force.png']


@pytest.mark.parametrize('t, y, expected', [
    # Band |y + 0.1| <= 0.002: error 0.01 at t = 1, 0.001 at t = 2, crossing at 1 + 8/9.
    ([0.0, 1.0, 2.0, 3.0], [-0.05, -0.09, -0.099, -0.1], 1.0 + 0.008 / 0.009),
    ([0.0, 1.0, 2.0], [-0.1, -0.1, -0.1], 0.0),                  # always inside
    ([0.0, 1.0, 2.0], [-0.1, -0.1, -0.05], None),                # outside at the end
    ([0.0, 1.0, 2.0], [-0.1, np.nan, -0.1], 0.0),                # NaN samples ignored
    ([], [], None),
])
def test_settling_time_table(t, y, expected):
    result = settling_time(np.array(t), np.array(y), -0.1, 0.02)
    if expected is None:
        assert result is None
    else:
        assert result == pytest.approx(expected)


def test_peak_value_ignores_nan():
    assert peak_value(np.array([0.0, 1.0, 2.0]), np.array([-0.1, np.nan, -0.12])) == (-0.12, 2.0)
    assert peak_value(np.array([]), np.array([])) is None


def test_report_on_a_bag_without_markers_draws_snapshots_from_topics(tmp_path, signals):
    topics = [t for t in helpers.ALL_TOPICS if t != '/visualization/markers']
    bag = helpers.write_bag(tmp_path / 'bag', signals, topics=topics)
    summary = write_report(bag, tmp_path / 'out')
    assert 'deployment_snapshots.png' in summary['figures']
    assert summary['missing_topics'] == ['/visualization/markers']


def test_report_on_partial_run_data_never_crashes(tmp_path, signals):
    t = signals.t
    run = RunData(joint_states=TimeSeries('/fbg/joint_states', t, t, {'position': signals.bends}),
                  centre_line_error=TimeSeries('/constraints/centre_line_error', t, t,
                                               {'delta_w': signals.delta_w}))
    run.refresh_missing()
    summary = write_report(run, tmp_path, eps=1e-3)
    assert summary['figures'] == ['joint_bends.png', 'base_displacement.png',
                                  'deployment_snapshots.png']
    assert summary['final_F_e'] is None and summary['settling_time_2pct'] is None


def test_plot_beta_sweep(tmp_path, full_run, force_only_bag):
    path = plot_beta_sweep([('beta*', full_run), ('no data', read_bag(force_only_bag))],
                           tmp_path / 'sweep.png', eps=1e-3)
    assert path.read_bytes().startswith(PNG_MAGIC)
    with pytest.raises(ReportParameterError, match='centre_line_error'):
        plot_beta_sweep([('no data', read_bag(force_only_bag))], tmp_path / 'none.png')


def test_invalid_parameters_are_refused(full_run, tmp_path):
    with pytest.raises(ReportParameterError, match='f_max'):
        write_report(full_run, tmp_path, f_max=0.2)
    with pytest.raises(ReportParameterError, match='eps'):
        write_report(full_run, tmp_path, eps=-1.0)


def test_break_at_start_without_growth(tmp_path):
    # R3-B-like: the supervisor breaks at t = 0 and nothing grows.
    sig = helpers.synthetic_signals(duration=3.0, rate=100.0, growth=(50.0, 60.0),
                                    break_time=0.0)
    sig.break_reason = 'target unreachable: 2.10 mm beyond reach'
    bag = helpers.write_bag(tmp_path / 'bag', sig)
    summary = write_report(bag, tmp_path / 'out')
    assert summary['break_issued'] is True
    assert summary['break_time'] == 0.0
    assert summary['break_reason'] == 'target unreachable: 2.10 mm beyond reach'
    assert summary['growth_start_time'] is None
    assert 'deployment_snapshots.png' in summary['figures']


def test_break_time_from_diagnostics_when_the_break_topic_is_missing(tmp_path, signals):
    topics = [t for t in helpers.ALL_TOPICS if t != '/safety/break']
    bag = helpers.write_bag(tmp_path / 'bag', signals, topics=topics)
    summary = write_report(bag, tmp_path / 'out')
    assert summary['break_time'] == pytest.approx(8.0)
    assert summary['break_time_source'] == '/diagnostics'
    assert summary['missing_topics'] == ['/safety/break']


# ---------------------------------------------------------------------------
# The topic list is the contract's; the geometry is the run's own.


def test_design_topics_are_the_contracts():
    from coil_deploy.bag.reader import TOPIC_ATTRIBUTES
    from coil_deploy.contract.topics import TOPICS
    assert DESIGN_TOPICS == {t.name: t.type for t in TOPICS}
    assert '/safety/status' in DESIGN_TOPICS
    assert set(TOPIC_ATTRIBUTES) == set(DESIGN_TOPICS)     # every topic has a RunData field


def test_read_bag_safety_status(full_run, signals):
    status = full_run.safety_status
    assert full_run.message_counts['/safety/status'] == len(signals.t)
    assert [r.stamp for r in status] == pytest.approx(list(signals.t))
    errors = [r for r in status if r.level == 2]
    assert errors[0].stamp == pytest.approx(signals.break_time)
    assert errors[0].values == {'reason': signals.break_reason}
    assert all(r.level == 0 for r in status if r.stamp < signals.break_time)


ROOT = Path(__file__).resolve().parents[1]
# A geometry unlike Table 3-1: C_wall moved 4 mm along x, l = 0.11 m, another base point.
SHIFTED_WALL = [float(c) + (0.004 if i % 2 == 0 else 0.0) for i, c in
                enumerate(np.ravel(helpers.WALL))]
OTHER_GEOMETRY = ('/**:\n  ros__parameters:\n    model:\n'
                  f'      wall_polygon: {SHIFTED_WALL}\n'
                  '      catheter_length: 0.33\n'
                  '      base_position: [0.012, 0.010]\n')


def _run_dir(tmp_path, signals, markers=False, scenario=True):
    """DIR/bag (synthetic, markers only if asked) and DIR/scenario.yaml of OTHER_GEOMETRY."""
    from coil_deploy.core.params.resolved import write_resolved_scenario
    from coil_deploy.core.params.table import load_scenario
    run = tmp_path / 'run'
    topics = [t for t in helpers.ALL_TOPICS if markers or t != '/visualization/markers']
    bag = helpers.write_bag(run / 'bag', signals, topics=topics)
    override = tmp_path / 'other_geometry.yaml'
    override.write_text(OTHER_GEOMETRY)
    if scenario:
        write_resolved_scenario(load_scenario([ROOT / 'config' / 'r4a_deployment.yaml',
                                               override]), run / 'scenario.yaml')
    return bag, override


def _drawn(fig, label):
    """The xy data of the line labelled `label` in each axes of `fig`."""
    out = []
    for ax in fig.axes:
        lines = [line for line in ax.get_lines() if line.get_label() == label]
        assert len(lines) == 1, (label, [line.get_label() for line in ax.get_lines()])
        out.append(lines[0].get_xydata())
    return out


def _ring(flat):
    points = np.reshape(flat, (-1, 2))
    return np.vstack([points, points[:1]])


def test_snapshots_without_markers_use_the_runs_scenario(tmp_path, signals, caplog):
    from coil_deploy.analysis.figures import deployment_snapshots
    bag, _ = _run_dir(tmp_path, signals)
    with caplog.at_level('WARNING', logger='coil_deploy.analysis.figures'):
        fig = deployment_snapshots(read_bag(bag))
    assert not caplog.records                   # the scenario was found: no fallback note
    for wall in _drawn(fig, 'wall'):
        np.testing.assert_allclose(wall, _ring(SHIFTED_WALL), rtol=0, atol=1e-12)
        assert not np.allclose(wall, _ring(helpers.WALL), atol=1e-3)
    for catheter in _drawn(fig, 'catheter'):
        # base, joint 1, joint 2, tip: three links of l = L / 3 = 0.11 m (Eq. 3-2)
        lengths = np.linalg.norm(np.diff(catheter, axis=0), axis=1)
        np.testing.assert_allclose(lengths, 0.11, rtol=1e-12)
        # the base lies on the scenario's base axis through (0.012, 0.010) along q0
        offset = catheter[0] - np.array([0.012, 0.010])
        assert abs(offset[0] * math.sin(math.pi / 4) - offset[1] * math.cos(math.pi / 4)) \
            < 1e-12
    for axis in _drawn(fig, r'base axis $q_0$'):
        start = np.array([0.012, 0.010]) - 0.03 * np.array([1.0, 1.0]) / math.sqrt(2.0)
        np.testing.assert_allclose(axis[0], start, rtol=0, atol=1e-12)


def test_snapshots_without_a_scenario_use_the_defaults_and_say_so(tmp_path, signals, caplog):
    from coil_deploy.analysis.figures import deployment_snapshots
    bag, _ = _run_dir(tmp_path, signals, scenario=False)
    with caplog.at_level('WARNING', logger='coil_deploy.analysis.figures'):
        fig = deployment_snapshots(read_bag(bag))
    assert any('Table 3-1 defaults' in r.getMessage() for r in caplog.records)
    for wall in _drawn(fig, 'wall'):
        np.testing.assert_allclose(wall, _ring(helpers.WALL), rtol=0, atol=1e-12)
    for catheter, k in zip(_drawn(fig, 'catheter'), (0, -1)):
        lengths = np.linalg.norm(np.diff(catheter, axis=0), axis=1)
        np.testing.assert_allclose(lengths, helpers.LINK, rtol=1e-12)
    # the base inferred from the tip and the bends is the synthetic run's (0.011, 0.011)
    first = _drawn(fig, 'catheter')[0][0]
    np.testing.assert_allclose(first, helpers.BASE, atol=1e-9)


def test_markers_stay_the_first_source(tmp_path, signals):
    from coil_deploy.analysis.figures import deployment_snapshots
    bag, _ = _run_dir(tmp_path, signals, markers=True)
    fig = deployment_snapshots(read_bag(bag))
    for wall in _drawn(fig, 'wall'):        # the markers' wall, not the scenario's
        np.testing.assert_allclose(wall, _ring(helpers.WALL), rtol=0, atol=1e-6)


def test_report_cli_scenario_option(tmp_path, signals, capsys):
    bag, override = _run_dir(tmp_path, signals, scenario=False)
    out = tmp_path / 'report'
    code = main([str(bag), '--out', str(out), '--scenario',
                 str(ROOT / 'config' / 'r4a_deployment.yaml'), '--scenario', str(override)])
    assert code == 0, capsys.readouterr().err
    summary = json.loads((out / 'report_summary.json').read_text())
    assert summary['geometry_source'].endswith('other_geometry.yaml')
    assert 'deployment_snapshots.png' in summary['figures']
    # the run directory's own scenario.yaml, found without the option
    bag, _ = _run_dir(tmp_path / 'second', signals)
    assert main([str(bag), '--out', str(tmp_path / 'report2')]) == 0
    summary = json.loads((tmp_path / 'report2' / 'report_summary.json').read_text())
    assert summary['geometry_source'] == str(bag.parent / 'scenario.yaml')


def test_report_cli_refuses_a_bad_scenario(tmp_path, full_bag, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    model:\n      catheter_length: -1.0\n')
    assert main([str(full_bag), '--out', str(tmp_path / 'out'), '--scenario', str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'model.catheter_length'" in err[0]
