"""Timeouts in order (README "Timeouts"): a recovery fires before the watchdog that would
break for the same cause; a scenario that orders them otherwise is refused at load."""

from __future__ import annotations

from pathlib import Path

import pytest

from coil_deploy.core.errors import ScenarioError
from coil_deploy.core.params.table import load_scenario

R3A = Path(__file__).resolve().parents[1] / 'config' / 'r3a_force_regulation.yaml'


def _layer(tmp_path: Path, text: str) -> Path:
    p = tmp_path / 'extra.yaml'
    p.write_text('/**:\n  ros__parameters:\n' + text)
    return p


def test_the_reference_scenario_orders_its_timeouts():
    v = load_scenario([R3A]).values
    assert 2 * v['lockstep.stall_recovery'] <= v['supervisor.heartbeat_timeout']


@pytest.mark.parametrize('text, names', [
    ('    lockstep:\n      stall_recovery: 0.6\n', ('lockstep.stall_recovery',
                                                     'supervisor.heartbeat_timeout')),
    ('    supervisor:\n      heartbeat_timeout: 0.1\n', ('lockstep.stall_recovery',
                                                          'supervisor.heartbeat_timeout')),
])
def test_timeouts_out_of_order_are_refused(tmp_path, text, names):
    with pytest.raises(ScenarioError) as err:
        load_scenario([R3A, _layer(tmp_path, text)])
    for name in names:
        assert name in str(err.value)


def test_a_stall_recovery_within_half_the_heartbeat_is_taken(tmp_path):
    v = load_scenario([R3A, _layer(tmp_path, '    lockstep:\n      stall_recovery: 0.5\n')
                       ]).values
    assert v['lockstep.stall_recovery'] == 0.5


def test_the_loaded_machine_overlay_only_lengthens_the_hung_node_watchdog():
    """config/overlays/loaded_machine.yaml (layered by the test suite over its graph runs):
    the hung-node watchdog 3 s, in order with the stall recovery, nothing else changed."""
    overlay = R3A.parent / 'overlays' / 'loaded_machine.yaml'
    base, loaded = load_scenario([R3A]).values, load_scenario([R3A, overlay]).values
    assert loaded['supervisor.heartbeat_timeout'] == 3.0
    assert 2 * loaded['lockstep.stall_recovery'] <= loaded['supervisor.heartbeat_timeout']
    assert {k for k in base if base[k] != loaded[k]} == {'supervisor.heartbeat_timeout'}


def test_a_first_output_timeout_below_the_heartbeat_is_refused(tmp_path):
    text = '    supervisor:\n      first_output_timeout: 0.5\n'
    with pytest.raises(ScenarioError) as err:
        load_scenario([R3A, _layer(tmp_path, text)])
    assert 'supervisor.first_output_timeout' in str(err.value)
    assert 'supervisor.heartbeat_timeout' in str(err.value)
