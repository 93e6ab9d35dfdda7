"""The short scenarios the in-process loops are compared on (test_fused_loop.py,
test_compiled_loop.py), and how simulate.py passes a scenario's growth profiles. Imports
the core only (no rosbags): test_compiled_loop.py runs it under other interpreters too."""

from __future__ import annotations

from pathlib import Path

from coil_deploy.core.growth.source import growth_profiles, profile_for_node
from coil_deploy.core.params.table import load_scenario, scenario_for_node

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'
ALL = '/**:\n  ros__parameters:\n'

# name: (scenario file, overlay); short runs that still reach every path named
CASES = {
    'r4a_growth_base_noise': ('r4a_deployment.yaml', ALL +
                              '    scenario: {duration: 6.0}\n'
                              '    operator: {injection_start: 1.0, injection_stop: 4.0}\n'
                              '    base: {start_time: 1.0}\n'
                              '    sensors: {fbg_noise: 0.0005, fluoro_noise: 0.00001, '
                              'seed: 7}\n'),
    'r4a_fbg_dropout': ('r4a_deployment.yaml', ALL +
                        '    scenario: {duration: 3.0}\n'
                        '    faults: {fbg_dropout_start: 1.0, fbg_dropout_duration: 0.05}\n'),
    'r3a': ('r3a_force_regulation.yaml', ALL + '    scenario: {duration: 2.0}\n'),
    'r3b_break': ('r3b_thesis_ch3_literal.yaml', ''),
    'r4c_geometric': ('r4c_geometric_growth.yaml', ALL + '    scenario: {duration: 2.0}\n'),
    'r4c_mismatch': ('r4c_mismatch_plant_cylinder.yaml',
                     ALL + '    scenario: {duration: 2.0}\n'),
}


def load(tmp_path, name):
    base, overlay = CASES[name]
    files = [CONFIG / base]
    if overlay:
        files.append(tmp_path / f'{name}.yaml')
        files[-1].write_text(overlay)
    return load_scenario(files)


def profiles(scenario):
    """The growth profiles as app/simulate.py passes them (estimator, plant, base)."""
    estimator, plant = growth_profiles(scenario)
    base = profile_for_node(scenario_for_node(scenario, 'base_controller'), 'base_controller')
    return estimator, plant, base
