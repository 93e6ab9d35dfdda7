"""The SROS2 policy (docker/security/policy.xml) is the one the wiring generates, and it
gives each node exactly its endpoints.

The checks read the committed file, not the generator's tables: it parses, it has the
structure of sros2's policy.xsd (version 0.2.0; the element and attribute names below
are that schema's), every node of graph.NODES has an enclave, every WIRING edge is
allowed at both ends, and no one may publish a topic or serve a service that is not
theirs. A scan of the node sources backs the tables up: every topic or service name a
node's code mentions is allowed for that node.
"""

from __future__ import annotations

import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

import coil_deploy
from coil_deploy.contract import sros2_policy as sp
from coil_deploy.contract.graph import NODE_NAMES, WIRING
from coil_deploy.contract.topics import RECORDER_PROGRESS, TOPICS

ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / 'docker' / 'security' / 'policy.xml'
PACKAGE_DIR = Path(coil_deploy.__file__).parent

# sros2 policy.xsd (0.2.0): element -> (attributes allowed, attributes required, children)
XSD = {
    'policy': ({'version'}, {'version'}, {'enclaves'}),
    'enclaves': (set(), set(), {'enclave'}),
    'enclave': ({'path'}, {'path'}, {'profiles'}),
    'profiles': ({'type'}, set(), {'profile', 'metadata'}),
    'profile': ({'ns', 'node', '{http://www.w3.org/XML/1998/namespace}base'}, {'ns', 'node'},
                {'topics', 'services', 'actions'}),
    'topics': ({'publish', 'subscribe'}, set(), {'topic'}),
    'services': ({'reply', 'request'}, set(), {'service'}),
    'actions': ({'call', 'execute'}, set(), {'action'}),
}
QUALIFIERS = {'ALLOW', 'DENY'}       # RuleQualifier
LEAVES = {'topic', 'service', 'action'}


@pytest.fixture(scope='module')
def tree() -> ET.Element:
    return ET.parse(POLICY).getroot()


def grants(tree) -> dict[tuple[str, str], dict[str, set[str]]]:
    """(enclave path, node) -> {'publish': fully qualified names, 'subscribe', 'reply',
    'request'}, from the file."""
    out = {}
    for enclave in tree.iter('enclave'):
        for profile in enclave.iter('profile'):
            node, ns = profile.get('node'), profile.get('ns')
            rules = {k: set() for k in ('publish', 'subscribe', 'reply', 'request')}
            for group in profile:
                item = {'topics': 'topic', 'services': 'service'}[group.tag]
                for kind, value in group.attrib.items():
                    assert value == 'ALLOW', (enclave.get('path'), node, kind, value)
                    rules[kind] |= {sp.expand(e.text, node, ns) for e in group.iter(item)}
            out[(enclave.get('path'), node)] = rules
    return out


def node_rules(tree, node: str) -> dict[str, set[str]]:
    return grants(tree)[(f'{sp.ENCLAVE_ROOT}/{node}', node)]


def test_the_file_is_the_generated_one_byte_for_byte():
    assert POLICY.read_bytes() == sp.render().encode('utf-8'), (
        'docker/security/policy.xml is stale: python -m coil_deploy.contract.sros2_policy')


def test_check_mode_finds_a_difference_and_write_mode_makes_the_same_file(tmp_path):
    out = tmp_path / 'policy.xml'
    run = [sys.executable, '-m', 'coil_deploy.contract.sros2_policy', '--out', str(out)]
    missing = subprocess.run(run + ['--check'], capture_output=True, text=True, timeout=60)
    assert missing.returncode == 1 and 'does not exist' in missing.stderr
    assert subprocess.run(run, capture_output=True, timeout=60).returncode == 0
    assert out.read_bytes() == POLICY.read_bytes()
    ok = subprocess.run(run + ['--check'], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    out.write_text(out.read_text().replace('<topic>/fbg/joint_states</topic>',
                                           '<topic>/fbg/joint_statez</topic>', 1))
    stale = subprocess.run(run + ['--check'], capture_output=True, text=True, timeout=60)
    assert stale.returncode == 1
    assert '-            <topic>/fbg/joint_statez</topic>' in stale.stderr, stale.stderr


def test_the_xml_has_the_structure_of_the_sros2_policy_schema(tree):
    assert tree.tag == 'policy' and tree.get('version') == '0.2.0'    # fixed in the xsd
    for element in tree.iter():
        if element.tag in LEAVES:
            assert element.text and element.text.strip() == element.text and len(element) == 0
            assert '*' not in element.text, element.text     # exact names, no patterns
            continue
        assert element.tag in XSD, element.tag
        allowed, required, children = XSD[element.tag]
        assert required <= set(element.attrib) <= allowed, (element.tag, element.attrib)
        assert len(element) >= 1 and {c.tag for c in element} <= children, element.tag
        if element.tag in ('topics', 'services', 'actions'):
            assert element.attrib and set(element.attrib.values()) <= QUALIFIERS
    assert [c.tag for c in tree] == ['enclaves']
    for profiles in tree.iter('profiles'):       # profiles first, at most one metadata last
        tags = [c.tag for c in profiles]
        assert tags[0] == 'profile' and tags.count('metadata') <= 1
        assert 'metadata' not in tags[:-1]
    paths = [e.get('path') for e in tree.iter('enclave')]
    assert len(paths) == len(set(paths)), 'one enclave per path'


def test_every_node_has_its_enclave_and_its_lifecycle_and_parameter_services(tree):
    rules = grants(tree)
    for node in NODE_NAMES:
        mine = rules.get((f'/coil_deploy/{node}', node))
        assert mine is not None, f'no enclave /coil_deploy/{node} with a profile of {node}'
        for service in ('change_state', 'get_state', 'get_available_states',
                        'get_available_transitions', 'get_transition_graph',
                        'describe_parameters', 'get_parameters', 'set_parameters',
                        'list_parameters', 'get_type_description'):
            assert f'/{node}/{service}' in mine['reply'], (node, service)
        assert {'/rosout', '/parameter_events', f'/{node}/transition_event'} <= mine['publish']
    orch = rules[('/coil_deploy/orchestrator', 'recorder')]
    assert {t.name for t in TOPICS} <= orch['subscribe'], 'the recorder records every topic'
    assert ('/coil_deploy/orchestrator', 'bringup_monitor') in rules


def test_every_wiring_edge_is_allowed_at_both_ends(tree):
    for topic, (pubs, subs) in WIRING.items():
        for node in pubs:
            assert topic in node_rules(tree, node)['publish'], (node, 'publish', topic)
        for node in subs:
            assert topic in node_rules(tree, node)['subscribe'], (node, 'subscribe', topic)


def test_no_one_may_publish_a_topic_or_serve_a_service_that_is_not_theirs(tree):
    """Each design.md topic's publishers in the file are exactly its wired publishers
    (only the plant may publish /fbg/joint_states); services likewise."""
    table = sp.edges()
    publishers: dict[str, set[str]] = {}
    servers: dict[str, set[str]] = {}
    clients: dict[str, set[str]] = {}
    for (path, node), rules in grants(tree).items():
        for t in rules['publish']:
            publishers.setdefault(t, set()).add(node)
        for s in rules['reply']:
            servers.setdefault(s, set()).add(node)
        for s in rules['request']:
            clients.setdefault(s, set()).add(node)
    for topic in [t.name for t in TOPICS] + [RECORDER_PROGRESS.name]:
        assert publishers.get(topic, set()) == set(table[topic][0]), topic
    assert publishers['/fbg/joint_states'] == {'plant_simulator'}
    assert publishers['/safety/break'] == {'safety_supervisor'}
    assert servers['/safety/reset'] == {'safety_supervisor'}
    assert servers['/plant/start'] == servers['/plant/stop'] == {'plant_simulator'}
    assert clients['/safety/reset'] == {'operator'}
    assert clients['/plant/start'] == clients['/plant/stop'] == {'bringup_monitor'}
    for service, nodes in servers.items():     # private services: the node's own only
        owner = service.split('/')[1]
        if service not in sp.SERVICES:
            assert nodes == {owner}, (service, nodes)
    wired = {n for p, _ in table.values() for n in p}
    for (path, node), rules in grants(tree).items():
        own = {f'/{node}/transition_event'} if node in NODE_NAMES else set()
        extra = rules['publish'] - {t for t, (p, _) in table.items() if node in p} \
            - set(sp.NODE_COMMON_PUBLISH) - own
        assert not extra, (node, extra)
        if node not in wired:
            assert rules['publish'] <= set(sp.NODE_COMMON_PUBLISH), node


def _names_in(path: Path) -> set[str]:
    """Topic and service names a source file names: string literals, and the topic
    constants (FBG, WDOT, ...) it imports from core.loop.steps."""
    import ast
    import importlib
    text = path.read_text()
    names = set(re.findall(r"""['"](/[a-z_]+(?:/[a-z_]+)*)['"]""", text))
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.ImportFrom) and node.module == 'coil_deploy.core.loop.steps':
            module = importlib.import_module(node.module)
            values = [getattr(module, a.name, None) for a in node.names]
            names |= {v for v in values if isinstance(v, str) and v.startswith('/')}
    return names


@pytest.mark.parametrize('node, sources', [
    *[(n, [f'ros/nodes/{n}.py'] + (['ros/control_node.py'] if n != 'plant_simulator' else []))
      for n in NODE_NAMES],
    ('recorder', ['ros/nodes/recorder.py']),
    ('bringup_monitor', ['ros/monitor.py']),
])
def test_every_name_a_node_uses_is_allowed_for_it(tree, node, sources):
    """A node's code may open only what its profile allows (a new publisher or service
    in a node without a policy entry fails here)."""
    rules = grants(tree)
    path = f'{sp.ENCLAVE_ROOT}/{sp.ORCHESTRATOR if node == "bringup_monitor" else node}'
    mine = rules[(path, node)]
    allowed = set().union(*mine.values())
    known = {t.name for t in TOPICS} | {RECORDER_PROGRESS.name} | set(sp.SERVICES)
    for src in sources:
        used = _names_in(PACKAGE_DIR / src) & known
        assert used, f'{src}: no topic name found (the scan is broken)'
        assert used <= allowed, (node, src, sorted(used - allowed))


def test_an_unknown_node_is_refused_by_name():
    with pytest.raises(ValueError, match="unknown node 'nobody'"):
        sp.node_profile('nobody')
    with pytest.raises(ValueError, match="unknown topic '/nope'"):
        sp.publishers_of('/nope')


def test_compose_gives_each_service_its_enclave_and_security_stays_opt_in():
    """docker/compose.yaml: one enclave of the policy per service, the keystore mounted,
    Enforce; security off unless ROS_SECURITY_ENABLE=true (the PyPI Fast DDS has none)."""
    import yaml
    compose = yaml.safe_load((ROOT / 'docker' / 'compose.yaml').read_text())
    paths = {e.path for e in sp.enclaves()}
    enclaves = []
    for name, service in compose['services'].items():
        env = service['environment']
        assert env['ROS_SECURITY_ENABLE'] == '${ROS_SECURITY_ENABLE:-false}', name
        assert env['ROS_SECURITY_STRATEGY'] == '${ROS_SECURITY_STRATEGY:-Enforce}', name
        assert env['ROS_SECURITY_KEYSTORE'] == '/keystore', name
        assert any(v.endswith(':/keystore:ro') for v in service['volumes']), name
        enclave = env['ROS_SECURITY_ENCLAVE_OVERRIDE']
        assert enclave == f'/coil_deploy/{name}' and enclave in paths, (name, enclave)
        enclaves.append(enclave)
    assert len(set(enclaves)) == len(enclaves) == len(NODE_NAMES) + 1
