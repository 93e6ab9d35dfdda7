"""The SROS2 access-control policy of the node graph, generated from the wiring.

    python -m coil_deploy.contract.sros2_policy [--out docker/security/policy.xml] [--check]

Writes an SROS2 policy (format 0.2.0 of sros2's policy.xsd: policy / enclaves / enclave
path / profiles / profile ns node / topics publish|subscribe, services reply|request)
giving each process exactly what it uses: one enclave per node of graph.NODES
(``/coil_deploy/<node>``), one for the orchestrator process (start_plant, bringup.py:
the monitor and the recorder nodes), one for a recorder run alone, and one for an
operator's tool that may call /safety/reset. ``ros2 security generate_artifacts -k KEYSTORE
-p policy.xml`` turns it into the signed permissions of each enclave (docker/README.md).
``--check`` exits 1, with a diff, when the file differs from what would be generated
(test/test_sros2_policy.py checks the committed file the same way).

The edges come from graph.WIRING (what lockstep matches before the plant starts) plus
EDGES_NOT_IN_WIRING, the endpoints the nodes' code (ros/nodes/*.py, ros/control_node.py)
opens that WIRING does not list; what every rclpy node opens anyway (NODE_COMMON) and what
a lifecycle node adds (LIFECYCLE) come on top. ROS-free: plain data and strings.
"""

from __future__ import annotations

import argparse
import difflib
import sys
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr, escape

from coil_deploy.contract.graph import NODE_NAMES, WIRING
from coil_deploy.contract.topics import BY_NAME, RECORDER_PROGRESS, TOPICS

POLICY_VERSION = '0.2.0'          # the only version sros2's policy.xsd accepts (fixed)
ENCLAVE_ROOT = '/coil_deploy'
NAMESPACE = '/'                   # every node runs in the root namespace
ORCHESTRATOR = 'orchestrator'     # enclave of start_plant / bringup.py (one process)
MONITOR_NODE = 'bringup_monitor'  # ros/monitor.py
RECORDER_NODE = 'recorder'        # ros/nodes/recorder.py (in the orchestrator, or alone)
OPERATOR = 'operator'             # enclave and node name of an operator's tool
RESET_SERVICE = '/safety/reset'   # std_srvs/Trigger, the supervisor replies
PLANT_SERVICES = ('/plant/start', '/plant/stop')    # std_srvs/Trigger, the plant replies

_CONTROL = ('safety_supervisor', 'joint_controller', 'base_controller', 'growth_estimator',
            'operator_console')   # the ControlNode subclasses (ros/control_node.py)

# Endpoints the nodes open that graph.WIRING does not list (read from ros/nodes/*.py and
# ros/control_node.py). WIRING holds what lockstep needs matched before the plant starts;
# these are the rest: outputs only the recorder reads, the latched break, the recorder's
# flow control, and the supervisor's subscriptions to its own outputs (ControlNode
# subscribes /safety/status and /safety/break in every control node, the supervisor too).
# topic: (publishers, subscribers), as WIRING.
EDGES_NOT_IN_WIRING: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    '/safety/break': (('safety_supervisor',), _CONTROL + ('plant_simulator',)),
    '/safety/status': ((), ('safety_supervisor',)),
    # the supervisor reads the other nodes' writer-identity findings (ros/writers.py)
    '/diagnostics': (_CONTROL + ('plant_simulator',), ('safety_supervisor',)),
    '/visualization/markers': (('joint_controller', 'plant_simulator'), ()),
    '/controller/joint_targets': (('joint_controller',), ()),
    '/constraints/feasible_region': (('base_controller',), ()),
    '/constraints/centre_line_error': (('base_controller',), ()),
    '/plant/contact_force': (('plant_simulator',), ()),
    '/plant/tip_position': (('plant_simulator',), ()),
    RECORDER_PROGRESS.name: ((RECORDER_NODE,), ('plant_simulator',)),
}

# Services: name -> (the node that replies, the nodes that request)
SERVICES: dict[str, tuple[str, tuple[str, ...]]] = {
    RESET_SERVICE: ('safety_supervisor', (OPERATOR,)),
    '/plant/start': ('plant_simulator', (MONITOR_NODE,)),
    '/plant/stop': ('plant_simulator', (MONITOR_NODE,)),
}

# What every rclpy node opens (measured on rclpy 7.1.5: a plain Node publishes /rosout and
# /parameter_events and serves its parameter services and ~/get_type_description; it
# subscribes nothing; use_sim_time adds /clock, which WIRING lists).
NODE_COMMON_PUBLISH = ('/rosout', '/parameter_events')
NODE_COMMON_REPLY = ('~/describe_parameters', '~/get_parameter_types', '~/get_parameters',
                     '~/get_type_description', '~/list_parameters', '~/set_parameters',
                     '~/set_parameters_atomically')
# What a lifecycle node adds (rclpy.lifecycle.LifecycleNode, measured likewise)
LIFECYCLE_REPLY = ('~/change_state', '~/get_available_states', '~/get_available_transitions',
                   '~/get_state', '~/get_transition_graph')
LIFECYCLE_PUBLISH = ('~/transition_event',)
# What the orchestrator calls on each lifecycle node (a lifecycle manager's two calls, as
# nav2_lifecycle_manager makes them)
LIFECYCLE_CLIENT = ('change_state', 'get_state')

# The orchestrator's monitor (ros/monitor.py): /diagnostics for the outcome, /clock for the
# progress in lockstep, the torque command for latency in realtime.
MONITOR_SUBSCRIBE = ('/diagnostics', '/clock', '/catheter/tendon_torque_cmd')


@dataclass(frozen=True)
class Profile:
    """What one node may do, names as the policy writes them (absolute or ``~/``)."""

    node: str
    publish: tuple[str, ...]
    subscribe: tuple[str, ...]
    reply: tuple[str, ...]
    request: tuple[str, ...]

    def expanded(self, kind: str) -> tuple[str, ...]:
        """``kind`` ('publish', ...) with ``~/`` names expanded as sros2 does."""
        return tuple(expand(n, self.node) for n in getattr(self, kind))


@dataclass(frozen=True)
class Enclave:
    path: str
    profiles: tuple[Profile, ...]


def expand(name: str, node: str, namespace: str = NAMESPACE) -> str:
    """A policy name as sros2's permissions template expands it: ``~/x`` is the node's
    private name, a relative name is put in the namespace."""
    ns = namespace if namespace.endswith('/') else namespace + '/'
    if name.startswith('/'):
        return name
    if name.startswith('~'):
        return ns + node + name[1:]
    return ns + name


def edges() -> dict[str, tuple[tuple[str, ...], tuple[str, ...]]]:
    """WIRING and EDGES_NOT_IN_WIRING merged: topic -> (publishers, subscribers)."""
    out = {t: (tuple(p), tuple(s)) for t, (p, s) in WIRING.items()}
    for topic, (pubs, subs) in EDGES_NOT_IN_WIRING.items():
        p, s = out.get(topic, ((), ()))
        out[topic] = (p + tuple(n for n in pubs if n not in p),
                      s + tuple(n for n in subs if n not in s))
    unknown = sorted(t for t in out if t not in BY_NAME and t != RECORDER_PROGRESS.name)
    if unknown:
        raise ValueError(f'wiring names topics that contract/topics.py does not define: '
                         f'{", ".join(unknown)}')
    return out


def publishers_of(topic: str) -> tuple[str, ...]:
    """The node names that may publish ``topic`` (for writer identity, core.safety.writers)."""
    table = edges()
    if topic not in table:
        raise ValueError(f"unknown topic '{topic}': not in the wiring")
    return table[topic][0]


def node_profile(node: str) -> Profile:
    """Exactly what ``node`` (a node of graph.NODES, the recorder or the monitor, or the
    operator's tool) publishes, subscribes, serves and calls."""
    known = NODE_NAMES + (RECORDER_NODE, MONITOR_NODE, OPERATOR)
    if node not in known:
        raise ValueError(f"unknown node '{node}': expected one of {', '.join(known)}")
    table = edges()
    pub = [t for t, (p, _) in table.items() if node in p]
    sub = [t for t, (_, s) in table.items() if node in s]
    reply = [s for s, (server, _) in SERVICES.items() if server == node]
    request = [s for s, (_, clients) in SERVICES.items() if node in clients]
    pub += NODE_COMMON_PUBLISH
    reply += NODE_COMMON_REPLY
    if node in NODE_NAMES:               # the six graph nodes are lifecycle nodes
        pub += LIFECYCLE_PUBLISH
        reply += LIFECYCLE_REPLY
    if node == RECORDER_NODE:            # it records every design.md topic
        sub += [t.name for t in TOPICS]
    if node == MONITOR_NODE:
        sub += MONITOR_SUBSCRIBE
        request += [f'/{n}/{s}' for n in NODE_NAMES for s in LIFECYCLE_CLIENT]
    return Profile(node, *(tuple(sorted(set(x))) for x in (pub, sub, reply, request)))


def enclaves() -> tuple[Enclave, ...]:
    """One enclave per process: each graph node, the orchestrator (monitor + recorder in
    one process), a recorder run alone, the operator's tool."""
    out = [Enclave(f'{ENCLAVE_ROOT}/{n}', (node_profile(n),)) for n in NODE_NAMES]
    out.append(Enclave(f'{ENCLAVE_ROOT}/{ORCHESTRATOR}',
                       (node_profile(MONITOR_NODE), node_profile(RECORDER_NODE))))
    out.append(Enclave(f'{ENCLAVE_ROOT}/{RECORDER_NODE}', (node_profile(RECORDER_NODE),)))
    out.append(Enclave(f'{ENCLAVE_ROOT}/{OPERATOR}', (node_profile(OPERATOR),)))
    return tuple(out)


def _list(lines: list[str], indent: str, tag: str, attr: str, item: str,
          names: tuple[str, ...]) -> None:
    if not names:
        return                           # the xsd wants at least one name in a list
    lines.append(f'{indent}<{tag} {attr}="ALLOW">')
    lines += [f'{indent}  <{item}>{escape(n)}</{item}>' for n in names]
    lines.append(f'{indent}</{tag}>')


def render() -> str:
    """The policy file's text (deterministic: same wiring, same bytes)."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             '<!-- Generated by `python -m coil_deploy.contract.sros2_policy` from',
             '     contract/graph.py (WIRING, NODES), contract/topics.py and the tables of',
             '     contract/sros2_policy.py. Do not edit: regenerate. -->',
             f'<policy version="{POLICY_VERSION}">',
             '  <enclaves>']
    for enclave in enclaves():
        lines.append(f'    <enclave path={quoteattr(enclave.path)}>')
        lines.append('      <profiles>')
        for p in enclave.profiles:
            lines.append(f'        <profile ns={quoteattr(NAMESPACE)} node={quoteattr(p.node)}>')
            ind = ' ' * 10
            _list(lines, ind, 'topics', 'publish', 'topic', p.publish)
            _list(lines, ind, 'topics', 'subscribe', 'topic', p.subscribe)
            _list(lines, ind, 'services', 'reply', 'service', p.reply)
            _list(lines, ind, 'services', 'request', 'service', p.request)
            lines.append('        </profile>')
        lines.append('      </profiles>')
        lines.append('    </enclave>')
    lines += ['  </enclaves>', '</policy>']
    return '\n'.join(lines) + '\n'


def default_out() -> Path:
    """docker/security/policy.xml of the source tree this module lives in, else of the
    current directory."""
    root = Path(__file__).resolve().parents[4]
    base = root if (root / 'docker' / 'compose.yaml').is_file() else Path.cwd()
    return base / 'docker' / 'security' / 'policy.xml'


def check(path: Path) -> str | None:
    """None when ``path`` holds exactly the generated policy, else what differs."""
    want = render()
    try:
        have = path.read_text(encoding='utf-8')
    except FileNotFoundError:
        return f'{path} does not exist'
    if have == want:
        return None
    diff = difflib.unified_diff(have.splitlines(), want.splitlines(), str(path),
                                'generated', lineterm='')
    return '\n'.join(list(diff)[:60])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='python -m coil_deploy.contract.sros2_policy',
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--out', type=Path, default=None,
                    help='policy file (default: docker/security/policy.xml)')
    ap.add_argument('--check', action='store_true',
                    help='write nothing; exit 1 when the file differs from the generated one')
    args = ap.parse_args(argv)
    out = args.out or default_out()
    if args.check:
        problem = check(out)
        if problem:
            print(f'error: {out} is not the policy the wiring gives; regenerate it with '
                  f'`python -m coil_deploy.contract.sros2_policy --out {out}`:\n{problem}',
                  file=sys.stderr)
            return 1
        print(f'{out}: up to date')
        return 0
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(render(), encoding='utf-8')
    print(f'wrote {out} ({len(enclaves())} enclaves)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
