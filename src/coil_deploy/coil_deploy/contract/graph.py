"""The node graph: which executables run, with which arguments (one definition).

launch_scripts/bringup.py starts these as processes; launch/bringup.launch.py declares
the same nodes for ``ros2 launch``. Every node gets every scenario file (later files
override earlier ones) plus the time mode.
"""

from __future__ import annotations

import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

PACKAGE = 'coil_deploy'
RECORDER_LAG_S = 0.5     # the lockstep plant runs at most this far ahead of the bag

# (executable, what it is) in start order: the plant last, so that every subscriber of
# its /clock exists before lockstep can start.
NODES: tuple[tuple[str, str], ...] = (
    ('safety_supervisor', 'decides and issues the break'),
    ('joint_controller', 'augmented energy-shaping joint control (Eq. 3-18)'),
    ('base_controller', 'constraint-preservation base velocity (Eq. 4-22)'),
    ('growth_estimator', 'coil growth from the injection rate (Eq. 2-34, A-5)'),
    ('operator_console', "the operator's injection schedule"),
    ('plant_simulator', 'patient + robot: dynamics, sensors, /clock'),
)
NODE_NAMES = tuple(n for n, _ in NODES)


# Who publishes and who subscribes what (lockstep needs every pair matched before the
# plant starts; the orchestrator checks it endpoint by endpoint).
_CTRL = ('joint_controller', 'base_controller', 'growth_estimator', 'safety_supervisor',
         'operator_console')
WIRING: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    # topic: (publishers, subscribers)
    '/clock': (('plant_simulator',), _CTRL),
    '/fbg/joint_states': (('plant_simulator',), ('joint_controller', 'safety_supervisor')),
    '/fluoro/base_displacement': (('plant_simulator',), ('joint_controller', 'base_controller',
                                                         'safety_supervisor')),
    '/catheter/tendon_torque_cmd': (('joint_controller',), ('plant_simulator',
                                                            'safety_supervisor')),
    '/catheter/base_velocity_cmd': (('base_controller',), ('plant_simulator',
                                                           'safety_supervisor')),
    '/coil/injection_rate_cmd': (('operator_console',), ('plant_simulator', 'growth_estimator',
                                                         'safety_supervisor')),
    '/coil/growth': (('growth_estimator',), ('joint_controller', 'safety_supervisor')),
    '/controller/tip_target': (('joint_controller',), ('base_controller',)),
    '/contact/force_estimate': (('joint_controller',), ('safety_supervisor',)),
    '/safety/status': (('safety_supervisor',), ('plant_simulator',) + _CTRL[:-2] +
                       ('operator_console',)),
}


@dataclass(frozen=True)
class NodeLaunch:
    executable: str
    argv: tuple[str, ...]


def ros_arguments(scenario_files: Sequence[str | Path], realtime: bool,
                  node: str = '', recorded: bool = False) -> list[str]:
    """--ros-args for a node: the scenario files in order and the time mode. Every node
    runs on sim time in lockstep except the plant, which publishes it."""
    args = ['--ros-args']
    for f in scenario_files:
        args += ['--params-file', str(Path(f).resolve())]
    sim_time = not realtime and node != 'plant_simulator'
    args += ['-p', f'use_sim_time:={"true" if sim_time else "false"}',
             '-p', f'realtime:={"true" if realtime else "false"}']
    if recorded and node == 'plant_simulator' and not realtime:
        args += ['-p', f'sim.recorder_lag:={RECORDER_LAG_S}']     # lose nothing: wait
    return args


def executable_command(name: str) -> list[str]:
    """How to run node ``name``: the colcon install's lib/coil_deploy/<name> (what
    ``ros2 run`` executes) if sourced, else the console script, else python -m."""
    prefix = os.environ.get('AMENT_PREFIX_PATH', '')
    for p in prefix.split(os.pathsep):
        exe = Path(p) / 'lib' / PACKAGE / name
        if p and exe.is_file() and os.access(exe, os.X_OK):
            return [str(exe)]
    script = Path(sys.executable).with_name(name)
    if script.is_file():
        return [str(script)]
    found = shutil.which(name)
    if found:
        return [found]
    return [sys.executable, '-m', f'{PACKAGE}.nodes.{name}']


def launches(scenario_files: Sequence[str | Path], realtime: bool,
             recorded: bool = False) -> list[NodeLaunch]:
    return [NodeLaunch(name, tuple(executable_command(name)
                                   + ros_arguments(scenario_files, realtime, name, recorded)))
            for name in NODE_NAMES]
