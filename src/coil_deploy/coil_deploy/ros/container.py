"""container: several coil_deploy nodes in one process on one executor (composition).

    container --nodes joint_controller,base_controller,plant_simulator \\
        [--param plant_simulator:use_sim_time=false ...] --ros-args --params-file a.yaml ...
    python -m coil_deploy.ros.container --nodes ... --ros-args ...

As a ROS 2 component container does: each node is still its own rclpy Node, with its own
name, parameters, topics and lifecycle services, exactly as ``ros2 run coil_deploy
<node>`` builds it, so the graph is the same; only the process is shared (one DDS
participant, one executor: ros/runner.py make_executor). The ``--ros-args`` apply to
every node; ``--param NODE:NAME=VALUE`` (repeatable; no ':=', which rcl would take for a
remap rule) to one node only (its node-local arguments, which win), as a component's own
parameters in a load request do. Start-up, refusal of bad parameters (exit 2), signals,
the published-message counts at stop (one line, per node inside) and exit codes are
run_node's (ros/runner.py run_nodes).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from coil_deploy.contract.exit_codes import EXIT_INVALID

# node executable -> (module under coil_deploy.ros.nodes, Node class)
NODE_CLASSES: dict[str, tuple[str, str]] = {
    'safety_supervisor': ('safety_supervisor', 'SafetySupervisorNode'),
    'joint_controller': ('joint_controller', 'JointControllerNode'),
    'base_controller': ('base_controller', 'BaseControllerNode'),
    'growth_estimator': ('growth_estimator', 'GrowthEstimatorNode'),
    'operator_console': ('operator_console', 'OperatorConsoleNode'),
    'plant_simulator': ('plant_simulator', 'PlantSimulator'),
}


def parse(argv: list[str]) -> tuple[list[str], dict[str, list[str]]]:
    """(node names, node -> its own -p arguments) from the arguments before --ros-args;
    ValueError naming what is wrong."""
    from rclpy.utilities import remove_ros_args
    ap = argparse.ArgumentParser(prog='container', description=__doc__.splitlines()[0])
    ap.add_argument('--nodes', required=True,
                    help='comma-separated node executables: ' + ', '.join(NODE_CLASSES))
    ap.add_argument('--param', action='append', default=[], metavar='NODE:NAME=VALUE',
                    help='a parameter for one node only (repeatable)')
    args = ap.parse_args(remove_ros_args(argv)[1:])
    names = [n.strip() for n in args.nodes.split(',') if n.strip()]
    unknown = [n for n in names if n not in NODE_CLASSES]
    if unknown or not names:
        raise ValueError(f"--nodes {args.nodes!r}: unknown node {unknown[0]!r}" if unknown
                         else '--nodes: no node named')
    if len(set(names)) != len(names):
        raise ValueError(f'--nodes {args.nodes!r}: a node named twice')
    own: dict[str, list[str]] = {n: [] for n in names}
    for item in args.param:
        node, sep, rule = item.partition(':')
        key, eq, value = rule.partition('=')
        if not sep or not eq or not key or node not in own:
            raise ValueError(f'--param {item!r}: expected NODE:NAME=VALUE with NODE one of '
                             f'{", ".join(names)}')
        own[node] += ['-p', f'{key}:={value}']
    return names, own


def factory(name: str, own_args: list[str]):
    module, cls = NODE_CLASSES[name]
    node_class = getattr(importlib.import_module(f'coil_deploy.ros.nodes.{module}'), cls)
    if not own_args:
        return node_class
    return lambda: node_class(cli_args=['--ros-args', *own_args])


def main(args=None) -> int:
    argv = list(sys.argv if args is None else args)
    try:
        names, own = parse(argv)
    except ValueError as exc:
        print(f'container: refusing to start: {exc}', file=sys.stderr, flush=True)
        return EXIT_INVALID
    from coil_deploy.ros.runner import run_nodes
    return run_nodes('container', [factory(n, own[n]) for n in names], argv)


if __name__ == '__main__':
    raise SystemExit(main())
