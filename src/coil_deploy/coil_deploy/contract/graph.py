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
    executable: str          # also the process's log name (logs/<executable>.log)
    argv: tuple[str, ...]
    nodes: tuple[str, ...] = ()     # the nodes it runs (a container: several)

    def runs(self) -> tuple[str, ...]:
        return self.nodes or (self.executable,)


# Composition (ros/container.py): which nodes share a process. 'all': the six in one
# container; 'plant-apart': the controllers, supervisor and operator in one, the plant
# (the 1 kHz loop) in its own process.
CONTAINER = 'container'
COMPOSITIONS: dict[str, tuple[tuple[str, ...], ...]] = {
    'all': (NODE_NAMES,),
    'plant-apart': (tuple(n for n in NODE_NAMES if n != 'plant_simulator'),
                    ('plant_simulator',)),
}


def ros_arguments(scenario_files: Sequence[str | Path], realtime: bool,
                  node: str = '', recorded: bool = False, rt_priority: int = 0) -> list[str]:
    """--ros-args for a node: the scenario files in order and the time mode. Every node
    runs on sim time in lockstep except the plant, which publishes it. ``rt_priority``
    > 0: realtime.priority (SCHED_FIFO, ros/realtime.py)."""
    args = ['--ros-args']
    for f in scenario_files:
        args += ['--params-file', str(Path(f).resolve())]
    sim_time = not realtime and node != 'plant_simulator'
    args += ['-p', f'use_sim_time:={"true" if sim_time else "false"}',
             '-p', f'realtime:={"true" if realtime else "false"}']
    if rt_priority:
        args += ['-p', f'realtime.priority:={int(rt_priority)}']
    if recorded and node == 'plant_simulator' and not realtime:
        args += ['-p', f'sim.recorder_lag:={RECORDER_LAG_S}']     # lose nothing: wait
    if recorded:
        args += ['-p', 'lifecycle.await_recorder:=true']    # activation: ros/managed.py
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
    module = 'ros.container' if name == CONTAINER else f'ros.nodes.{name}'
    return [sys.executable, '-m', f'{PACKAGE}.{module}']


def container_arguments(nodes: Sequence[str], scenario_files: Sequence[str | Path],
                        realtime: bool, recorded: bool = False,
                        rt_priority: int = 0) -> list[str]:
    """The container's arguments for ``nodes``: --nodes, then what differs for one node
    from the shared --ros-args as --param NODE:NAME=VALUE (the same parameters each gets
    as its own process), then the shared --ros-args."""
    shared = ros_arguments(scenario_files, realtime, '', recorded, rt_priority)
    args = ['--nodes', ','.join(nodes)]
    for node in nodes:
        own = ros_arguments(scenario_files, realtime, node, recorded, rt_priority)
        rules = [own[i + 1] for i, a in enumerate(own[:-1]) if a == '-p']
        args += [x for rule in rules if rule not in shared   # NODE:NAME=VALUE
                 for x in ('--param', f'{node}:{rule.replace(":=", "=", 1)}')]
    return args + shared


def launches(scenario_files: Sequence[str | Path], realtime: bool,
             recorded: bool = False, rt_priority: int = 0,
             composed: str | None = None) -> list[NodeLaunch]:
    """The processes of the graph in start order: one per node, or (``composed``, a key
    of COMPOSITIONS) the containers and the nodes left alone."""
    if composed is not None and composed not in COMPOSITIONS:
        raise ValueError(f'composition {composed!r}: one of {", ".join(COMPOSITIONS)}')
    groups = COMPOSITIONS[composed] if composed else tuple((n,) for n in NODE_NAMES)
    out = []
    for i, group in enumerate(groups):
        if len(group) == 1:
            name = group[0]
            out.append(NodeLaunch(name, tuple(executable_command(name) + ros_arguments(
                scenario_files, realtime, name, recorded, rt_priority))))
            continue
        label = CONTAINER if i == 0 else f'{CONTAINER}_{i}'
        out.append(NodeLaunch(label, tuple(executable_command(CONTAINER) + container_arguments(
            group, scenario_files, realtime, recorded, rt_priority)), nodes=tuple(group)))
    return out
