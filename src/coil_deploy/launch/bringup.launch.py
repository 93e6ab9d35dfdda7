"""Bring up the coil_deploy node graph with ``ros2 launch`` and run a scenario.

    ros2 launch coil_deploy bringup.launch.py scenario:=r4a_deployment
        [overrides:=a.yaml,b.yaml] [realtime:=false] [start:=true] [record:=true]
        [report:=true] [out:=DIR] [rt_priority:=0] [composed:=false]

The same graph as launch_scripts/bringup.py: the node list, the executables and every
``--ros-args`` come from coil_deploy.contract.graph (NODE_NAMES, ros_arguments), the single
definition both use, so the two cannot drift apart. ``scenario`` is a scenario name,
resolved as share/coil_deploy/config/<name>.yaml of the installed package, or a path to
a parameter file; ``overrides`` are more files, later ones win (bringup.py's repeated
--scenario).

With start:=true (the default) the orchestrator ``start_plant`` runs beside the nodes:
it configures every (lifecycle) node, waits until the wiring is matched, activates them
(plant last), calls /plant/start, records OUT/bag, writes OUT/summary.json and
OUT/report/ (out:=DIR, default ./runs/<scenario>_<UTC time>) and, when it exits, the
launch shuts the graph down. start:=false brings up the nodes only, unconfigured: drive
them with ``ros2 lifecycle set /NODE configure`` and ``activate`` and call /plant/start,
or run ``ros2 run coil_deploy start_plant ...`` from anywhere on the DDS domain.

DDS discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) unless the
environment sets ROS_AUTOMATIC_DISCOVERY_RANGE.

The launch and launch_ros packages are imported inside generate_launch_description()
only, so the pure helpers below (node_arguments, orchestrator_arguments,
scenario_files) can be imported and tested where ROS 2 launch is not installed.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

from coil_deploy.contract.graph import NODE_NAMES, PACKAGE, ros_arguments
from coil_deploy.contract.graph import COMPOSITIONS, CONTAINER, container_arguments

ORCHESTRATOR = 'start_plant'
DEFAULT_SCENARIO = 'r4a_deployment'

# name, default, description (the launch arguments)
ARGUMENTS = (
    ('scenario', DEFAULT_SCENARIO,
     'scenario name (share/coil_deploy/config/<name>.yaml) or path to a parameter file'),
    ('overrides', '', 'more parameter files, comma-separated; later files win'),
    ('realtime', 'false', 'true: wall-clock mode; false: lockstep on the plant /clock'),
    ('start', 'true', 'run start_plant: wait for the graph, start the plant, record, '
                      'report, then shut the launch down'),
    ('record', 'true', 'start_plant records every topic into OUT/bag'),
    ('report', 'true', 'start_plant writes the figures into OUT/report'),
    ('out', '', 'output directory of start_plant (default ./runs/<scenario>_<UTC time>)'),
    ('rt_priority', '0', 'SCHED_FIFO priority 1..99 of every node loop thread, memory locked '
                         '(realtime.priority; realtime mode); 0: off'),
    ('composed', 'false', 'true or all: the six nodes in one container process; '
                          'plant-apart: all but the plant in one; false: one process each'),
)


def config_dir() -> Path:
    """share/coil_deploy/config of the installed package (ament index)."""
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory(PACKAGE)) / 'config'


def resolve_scenario(value: str, share_config: Path | None = None) -> Path:
    """A scenario name (config/<name>.yaml of the installed package) or a file path."""
    value = value.strip()
    path = Path(value).expanduser()
    if path.suffix in ('.yaml', '.yml') or os.sep in value:
        if not path.is_file():
            raise FileNotFoundError(f'scenario file {value!r} does not exist')
        return path.resolve()
    share = Path(share_config) if share_config is not None else config_dir()
    found = share / f'{value}.yaml'
    if not found.is_file():
        known = ', '.join(sorted(p.stem for p in share.glob('*.yaml')))
        raise FileNotFoundError(f'no scenario {value!r} in {share} (known: {known})')
    return found.resolve()


def scenario_files(scenario: str, overrides: str = '',
                   share_config: Path | None = None) -> list[Path]:
    """The parameter files in order: the scenario, then each override."""
    files = [resolve_scenario(scenario, share_config)]
    files += [resolve_scenario(o, share_config) for o in overrides.split(',') if o.strip()]
    return files


def node_arguments(files: Sequence[str | Path], realtime: bool,
                   recorded: bool = False, rt_priority: int = 0,
                   composed: str | None = None) -> list[tuple[str, list[str]]]:
    """[(executable, arguments)] of the graph, in start order: what bringup.py runs
    (``recorded``: a recorder runs, the lockstep plant waits for it; ``composed``: a key
    of graph.COMPOSITIONS, the nodes sharing a `container`)."""
    groups = COMPOSITIONS[composed] if composed else tuple((n,) for n in NODE_NAMES)
    return [(group[0], ros_arguments(files, realtime, group[0], recorded, rt_priority))
            if len(group) == 1 else
            (CONTAINER, container_arguments(group, files, realtime, recorded, rt_priority))
            for group in groups]


def composition(text: str) -> str | None:
    """The composed:= argument: false -> None, true -> 'all', or a COMPOSITIONS key."""
    t = str(text).strip().lower()
    if t in ('false', '0', 'no', 'off', ''):
        return None
    if t in ('true', '1', 'yes', 'on'):
        return 'all'
    if t in COMPOSITIONS:
        return t
    raise ValueError(f'composed:={text!r}: true, false or one of {", ".join(COMPOSITIONS)}')


def rt_priority(text: str) -> int:
    try:
        value = int(str(text).strip())
    except ValueError:
        value = -1
    if not 0 <= value <= 99:
        raise ValueError(f'rt_priority:={text!r}: an integer 0 (off) to 99')
    return value


def orchestrator_arguments(files: Sequence[str | Path], realtime: bool, record: bool = True,
                           report: bool = True, out: str = '') -> list[str]:
    """The command line of start_plant for the same scenario files."""
    args: list[str] = []
    for f in files:
        args += ['--scenario', str(Path(f).resolve())]
    args += ['--out', out] if out else ['--out-root', str(Path('runs').resolve())]
    if realtime:
        args.append('--realtime')
    if not record:
        args.append('--no-record')
    if not report:
        args.append('--no-report')
    return args


def as_bool(text: str) -> bool:
    t = str(text).strip().lower()
    if t in ('true', '1', 'yes', 'on'):
        return True
    if t in ('false', '0', 'no', 'off', ''):
        return False
    raise ValueError(f'not a boolean: {text!r} (true or false)')


def launch_setup(context, *args, **kwargs) -> list:
    """The actions, once the launch arguments are known (an OpaqueFunction)."""
    from launch.actions import EmitEvent, RegisterEventHandler, SetEnvironmentVariable
    from launch.event_handlers import OnProcessExit
    from launch.events import Shutdown
    from launch_ros.actions import Node

    cfg = context.launch_configurations
    files = scenario_files(cfg['scenario'], cfg.get('overrides', ''))
    realtime = as_bool(cfg.get('realtime', 'false'))
    start = as_bool(cfg.get('start', 'true'))
    record = as_bool(cfg.get('record', 'true'))
    actions: list = [SetEnvironmentVariable('PYTHONUNBUFFERED', '1')]
    if 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in os.environ:
        actions.append(SetEnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST'))
    # `arguments` carries the whole --ros-args list, so each command line is exactly the
    # one bringup.py runs (no name/parameters/remappings here: launch_ros adds nothing).
    actions += [Node(package=PACKAGE, executable=name, arguments=list(argv), output='screen')
                for name, argv in node_arguments(
                    files, realtime, start and record, rt_priority(cfg.get('rt_priority', '0')),
                    composition(cfg.get('composed', 'false')))]
    if start:
        orchestrator = Node(package=PACKAGE, executable=ORCHESTRATOR, output='screen',
                            arguments=orchestrator_arguments(
                                files, realtime, record, as_bool(cfg.get('report', 'true')),
                                cfg.get('out', '')))
        actions += [orchestrator, RegisterEventHandler(OnProcessExit(
            target_action=orchestrator,
            on_exit=[EmitEvent(event=Shutdown(reason='start_plant finished'))]))]
    return actions


def generate_launch_description():
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, default, text in ARGUMENTS] + [OpaqueFunction(function=launch_setup)])
