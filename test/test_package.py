"""coil_deploy as a ROS 2 Jazzy user gets it: colcon build, ament index, `ros2 run`,
package.xml, the launch file, the Docker image and the compose file.

No ROS 2 install, launch package or Docker engine exists here, so what they would run is
run here instead: the colcon build from a clean copy with the pip-installed ROS 2 wheels,
every installed executable found the way `ros2 run` finds it and started, the compose
services' and the image's commands executed through docker/entrypoint.sh against that
install (with a `ros2 run` stand-in), the launch file's actions built against stand-ins
of launch/launch_ros. Each DDS process runs in its own ROS_DOMAIN_ID (80-99, locked as
orchestration.claim_domain_id does) with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
"""

from __future__ import annotations

import ast
import fcntl
import importlib.util
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import types
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

from coil_deploy.core.params.table import SPECS
from coil_deploy.contract.graph import NODE_NAMES, PACKAGE, ros_arguments
from coil_deploy.contract.topics import TOPICS

ROOT = Path(__file__).resolve().parents[1]
PKG_SRC = ROOT / 'src' / PACKAGE
CONFIG = ROOT / 'config'
DOCKER = ROOT / 'docker'
VENV_BIN = Path(sys.executable).parent
EXECUTABLES = NODE_NAMES + ('recorder', 'start_plant')
R3A = 'r3a_force_regulation.yaml'
SMOKE_S = 0.3                       # simulated seconds of the runs below

pytestmark = [pytest.mark.graph, pytest.mark.timeout(300)]


# -- helpers -------------------------------------------------------------------------------
_locks: dict[int, object] = {}


def claim_domain(preferred: int) -> int:
    """A ROS_DOMAIN_ID from preferred..99 that no other coil_deploy run holds (the lock
    files of orchestration.claim_domain_id), held until this process exits."""
    for domain in list(range(preferred, 100)) + list(range(80, preferred)):
        if domain in _locks:
            continue
        f = open(f'/tmp/coil_deploy_domain_{domain}.lock', 'w')
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _locks[domain] = f
        return domain
    raise RuntimeError('no free ROS_DOMAIN_ID in 80..99')


def base_env(**extra: str) -> dict[str, str]:
    """The venv's environment, as `source .venv/bin/activate` gives it, DDS kept local."""
    env = {k: v for k, v in os.environ.items()
           if k not in ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'ROS_DOMAIN_ID')}
    env.update(PATH=f'{VENV_BIN}{os.pathsep}{env.get("PATH", "")}',
               VIRTUAL_ENV=str(VENV_BIN.parent), PYTHONUNBUFFERED='1',
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.update(extra)
    return env


def sourced(ws: Path, command: str, timeout: float = 60.0, **env: str):
    """Run a bash command after `source install/setup.bash` of workspace ws."""
    script = f'set +u; source {shlex.quote(str(ws / "install" / "setup.bash"))}; {command}'
    return subprocess.run(['bash', '-c', script], cwd=ws, env=base_env(**env), text=True,
                          capture_output=True, timeout=timeout)


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> int | None:
    """SIGINT a process; its exit code, or None if it had to be killed."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return None


def kill_all(procs) -> None:
    for p in procs:
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait()


def wait_visible(expected: dict[int, str], timeout: float = 60.0) -> set[int]:
    """Domains whose ROS graph shows the expected node within timeout (a probe node per
    domain, in its own rclpy context)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    probes = []
    seen: set[int] = set()
    try:
        for domain in expected:
            ctx = rclpy.Context()
            rclpy.init(context=ctx, domain_id=domain,
                       signal_handler_options=SignalHandlerOptions.NO)
            probes.append((domain, ctx, rclpy.create_node(f'probe_{domain}', context=ctx)))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and len(seen) < len(expected):
            for domain, _, node in probes:
                if expected[domain] in node.get_node_names():
                    seen.add(domain)
            time.sleep(0.1)
    finally:
        for _, ctx, node in probes:
            node.destroy_node()
            ctx.try_shutdown()
    return seen


ROS2_SHIM = '''\
"""Stand-in for the ros2 CLI of a ROS 2 install: `ros2 run` as ros2run does it (the
package prefix from the ament index, the executable in <prefix>/lib/<package>), and
`ros2 pkg prefix|executables`."""
import os
import sys

from ament_index_python.packages import PackageNotFoundError, get_package_prefix


def executables(package):
    base = os.path.join(get_package_prefix(package), 'lib', package)
    found = []
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith('.'))
        found += [os.path.join(dirpath, f) for f in sorted(filenames)
                  if os.access(os.path.join(dirpath, f), os.X_OK)]
    return found


def main(argv):
    try:
        if argv[:1] == ['run']:
            package, name, rest = argv[1], argv[2], argv[3:]
            paths = [p for p in executables(package) if os.path.basename(p) == name]
            if len(paths) != 1:
                sys.exit('No executable found' if not paths else 'Multiple executables found')
            os.execv(paths[0], [paths[0]] + rest)
        if argv[:2] == ['pkg', 'prefix']:
            print(get_package_prefix(argv[2]))
            return 0
        if argv[:2] == ['pkg', 'executables']:
            for p in executables(argv[2]):
                print(argv[2], os.path.basename(p))
            return 0
    except PackageNotFoundError:
        sys.exit('Package not found')
    sys.exit('ros2 stand-in: unsupported command ' + ' '.join(argv))


sys.exit(main(sys.argv[1:]))
'''


def ros2_shim(directory: Path) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    shim = directory / 'ros2'
    shim.write_text(f'#!{sys.executable}\n' + ROS2_SHIM)
    shim.chmod(0o755)
    return directory


def smoke_scenario(directory: Path, source: str = 'r4a_deployment.yaml',
                   name: str = 'smoke') -> Path:
    """A copy of a scenario, SMOKE_S simulated seconds long, as one file (the image and
    the compose file take one scenario file)."""
    data = yaml.safe_load((CONFIG / source).read_text())
    data['/**']['ros__parameters']['scenario'].update(duration=SMOKE_S, name=name)
    path = directory / f'{name}.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


# -- the workspace: one colcon build of a clean copy --------------------------------------
@pytest.fixture(scope='module')
def workspace(tmp_path_factory) -> Path:
    colcon = VENV_BIN / 'colcon'
    assert colcon.is_file(), f'{colcon} missing: colcon-common-extensions is in requirements.txt'
    ws = tmp_path_factory.mktemp('colcon_ws')
    skip = shutil.ignore_patterns('__pycache__', '*.pyc', '*.egg-info')
    shutil.copytree(ROOT / 'src', ws / 'src', ignore=skip)
    shutil.copytree(CONFIG, ws / 'config', ignore=skip)
    proc = subprocess.run([str(colcon), 'build', '--base-paths', 'src'], cwd=ws,
                          env=base_env(), capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return ws


def test_colcon_sees_an_ament_python_package(workspace):
    proc = subprocess.run([str(VENV_BIN / 'colcon'), 'list', '--base-paths', 'src'],
                          cwd=workspace, env=base_env(), capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == [PACKAGE, f'src/{PACKAGE}', '(ros.ament_python)'], proc.stdout


def test_ament_index_resolves_the_install(workspace):
    code = textwrap.dedent('''
        import json
        from ament_index_python.packages import get_package_prefix, get_package_share_directory
        print(json.dumps([get_package_prefix('coil_deploy'),
                          get_package_share_directory('coil_deploy')]))
    ''')
    proc = sourced(workspace, f'python -c {shlex.quote(code)}')
    assert proc.returncode == 0, proc.stderr
    prefix, share = map(Path, json.loads(proc.stdout.strip().splitlines()[-1]))
    assert prefix == workspace / 'install' / PACKAGE
    assert share == prefix / 'share' / PACKAGE
    assert (share / 'package.xml').read_text() == (PKG_SRC / 'package.xml').read_text()
    assert sorted(p.name for p in (share / 'config').glob('*.yaml')) == \
        sorted(p.name for p in CONFIG.glob('*.yaml'))
    for p in CONFIG.glob('*.yaml'):
        assert (share / 'config' / p.name).read_text() == p.read_text()
    overlays = sorted(CONFIG.glob('overlays/*.yaml'))
    assert overlays and [(share / 'config' / 'overlays' / p.name).read_text()
                         for p in overlays] == [p.read_text() for p in overlays]
    assert (share / 'launch' / 'bringup.launch.py').read_text() == \
        (PKG_SRC / 'launch' / 'bringup.launch.py').read_text()
    lib = prefix / 'lib' / PACKAGE
    for name in EXECUTABLES:
        assert (lib / name).is_file() and os.access(lib / name, os.X_OK), name


def test_the_install_carries_its_fast_dds_profiles(workspace):
    """ros/fastdds_profiles*.xml are package data: a colcon install's node points Fast DDS
    at its own installed copy (ros/qos.py use_dds_profiles), identical to the source: the
    loopback one for ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, the other for SUBNET."""
    code = textwrap.dedent('''
        import os
        os.environ.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
        from coil_deploy.ros.qos import dds_profiles_file, use_dds_profiles
        print(use_dds_profiles(), dds_profiles_file('SUBNET'))
    ''')
    proc = sourced(workspace, 'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST '
                              f'python -c {shlex.quote(code)}')
    assert proc.returncode == 0, proc.stderr
    paths = [Path(p) for p in proc.stdout.strip().splitlines()[-1].split()]
    assert [p.name for p in paths] == ['fastdds_profiles_localhost.xml', 'fastdds_profiles.xml']
    for path in paths:
        assert workspace / 'install' in path.parents, path
        assert path.read_text() == (PKG_SRC / PACKAGE / 'ros' / path.name).read_text()


def test_ros2_run_lookup_finds_every_executable(workspace, tmp_path):
    """`ros2 run coil_deploy <name>` resolves each to the install's lib/coil_deploy."""
    shim = ros2_shim(tmp_path / 'bin')
    proc = sourced(workspace, f'{shim}/ros2 pkg executables {PACKAGE}')
    assert proc.returncode == 0, proc.stderr
    listed = {line.split()[1] for line in proc.stdout.splitlines()}
    assert set(EXECUTABLES) <= listed, proc.stdout


def test_every_executable_starts_and_stops_cleanly(workspace, tmp_path, monkeypatch):
    """Each installed executable, alone in its own domain, joins the ROS graph, runs
    without an error, and exits 0 on SIGINT; start_plant, with no graph to attach to,
    says what is missing and exits 1."""
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    lib = workspace / 'install' / PACKAGE / 'lib' / PACKAGE
    cfg = workspace / 'config' / R3A
    script = (f'set +u; source {shlex.quote(str(workspace / "install" / "setup.bash"))}; '
              'exec "$@"')
    procs: dict[str, tuple[subprocess.Popen, int, Path]] = {}
    try:
        for i, name in enumerate(NODE_NAMES + ('recorder', 'start_plant')):
            domain = claim_domain(80 + i)
            if name == 'start_plant':
                argv = [str(lib / name), '--scenario', str(cfg), '--out',
                        str(tmp_path / 'attached'), '--connect-timeout', '3']
            else:
                argv = [str(lib / name)] + ros_arguments([cfg], False, name)
                if name == 'recorder':
                    argv += ['-p', f'bag:={tmp_path / "recorder_bag"}']
            log = tmp_path / f'{name}.log'
            with open(log, 'w') as out:
                procs[name] = (subprocess.Popen(
                    ['bash', '-c', script, 'run', *argv], cwd=tmp_path, stdout=out,
                    stderr=subprocess.STDOUT, start_new_session=True,
                    env=base_env(ROS_DOMAIN_ID=str(domain))), domain, log)
        nodes = {d: n for n, (_, d, _) in procs.items() if n != 'start_plant'}
        visible = wait_visible(nodes, timeout=60.0)
        assert visible == set(nodes), 'never joined the graph: ' + ', '.join(
            f'{n} ({procs[n][2].read_text()[-500:]})' for d, n in nodes.items()
            if d not in visible)
        time.sleep(3.0)
        for name in nodes.values():
            proc, _, log = procs[name]
            assert proc.poll() is None, f'{name} exited: {log.read_text()[-2000:]}'
        codes = {name: stop(procs[name][0]) for name in nodes.values()}
        sp = procs['start_plant'][0]
        codes['start_plant'] = sp.wait(timeout=30)
    finally:
        kill_all(p for p, _, _ in procs.values())
    for name, (_, _, log) in procs.items():
        text = log.read_text()
        expected = 1 if name == 'start_plant' else 0
        assert codes[name] == expected, f'{name}: exit {codes[name]}\n{text[-3000:]}'
        for bad in ('[ERROR]', '[FATAL]', 'Traceback'):
            assert bad not in text, f'{name} logged {bad}:\n{text[-3000:]}'
    text = procs['start_plant'][2].read_text()
    assert 'graph not connected' in text and 'plant_simulator' in text, text
    assert (tmp_path / 'recorder_bag' / 'metadata.yaml').is_file()   # closed on SIGINT


def test_a_bad_parameter_refuses_to_start(workspace, tmp_path):
    """-p model.link_mass:=-1.0: exit 2, a message naming node, parameter and range."""
    lib = workspace / 'install' / PACKAGE / 'lib' / PACKAGE
    spec = next(s for s in SPECS if s.name == 'model.link_mass')
    cfg = workspace / 'config' / R3A
    script = (f'set +u; source {shlex.quote(str(workspace / "install" / "setup.bash"))}; '
              'exec "$@"')
    procs = {}
    try:
        for i, name in enumerate(NODE_NAMES):
            argv = [str(lib / name)] + ros_arguments([cfg], False, name) + \
                ['-p', 'model.link_mass:=-1.0']
            procs[name] = subprocess.Popen(
                ['bash', '-c', script, 'run', *argv], cwd=tmp_path, text=True,
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
                env=base_env(ROS_DOMAIN_ID=str(claim_domain(90 + i))))
        outputs = {name: p.communicate(timeout=60)[0] for name, p in procs.items()}
    finally:
        kill_all(procs.values())
    for name, p in procs.items():
        text = outputs[name]
        assert p.returncode == 2, f'{name}: exit {p.returncode}\n{text}'
        assert name in text and "'model.link_mass'" in text and '-1' in text, text
        assert spec.range_text() in text, text
        assert 'Traceback' not in text, text


# -- package.xml: the runtime dependencies and their rosdep keys ----------------------------
# Module -> rosdep key. ROS packages are their own keys; the Python ones are the keys of
# rosdistro's rosdep/python.yaml (checked there: python3-numpy, python3-scipy,
# python3-shapely, python3-yaml, python3-matplotlib, python3-pytest exist with the same
# apt names on Ubuntu; trimesh has only the pip key python3-trimesh-pip; rosbags has no
# key at all, so it is not declared and is installed with pip (docker/Dockerfile)).
ROS_PACKAGES = ('rclpy', 'std_msgs', 'std_srvs', 'sensor_msgs', 'geometry_msgs',
                'diagnostic_msgs', 'visualization_msgs', 'rosgraph_msgs', 'builtin_interfaces',
                'rcl_interfaces', 'lifecycle_msgs', 'ament_index_python', 'launch',
                'launch_ros')
MODULE_KEYS: dict[str, str | None] = {
    **{m: m for m in ROS_PACKAGES},
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'shapely': 'python3-shapely',
    'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'mpl_toolkits': 'python3-matplotlib',
    'trimesh': 'python3-trimesh-pip',
    'rosbags': None,
    # robustness studies (app/study.py, not part of the node graph): PyPI only
    **{m: None for m in ('dask', 'distributed', 'pandas', 'pyarrow', 'SALib')},
    # the bag repair tool (python -m coil_deploy.bag repair): PyPI only
    'mcap': None,
}
STUDY_ONLY = {'dask', 'distributed', 'pandas', 'pyarrow', 'SALib', 'mcap'}
PIP_ONLY = {m for m, k in MODULE_KEYS.items() if k is None or k.endswith('-pip')}
# rosdep key -> the Ubuntu 24.04 apt package it installs (docker/Dockerfile must have them)
APT_OF_KEY = {k: k for k in ('python3-numpy', 'python3-scipy', 'python3-shapely',
                             'python3-yaml', 'python3-matplotlib')}


def package_xml():
    return ET.parse(PKG_SRC / 'package.xml').getroot()


def runtime_imports() -> dict[str, set[str]]:
    """Top-level modules imported by the package's code and its launch file (lazy
    imports inside functions included), plus the message packages of topics.TOPICS
    (imported by name at run time), without the standard library and coil_deploy."""
    found: dict[str, set[str]] = {}
    files = sorted((PKG_SRC / PACKAGE).rglob('*.py')) + sorted((PKG_SRC / 'launch').glob('*.py'))
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for n in names:
                found.setdefault(n.split('.')[0], set()).add(path.name)
    for t in TOPICS:
        found.setdefault(t.type.split('/')[0], set()).add('topics.py (message type)')
    return {m: f for m, f in found.items()
            if m not in sys.stdlib_module_names and m != PACKAGE}


def test_package_xml_is_format_3_ament_python():
    root = package_xml()
    assert root.tag == 'package' and root.get('format') == '3'
    assert root.findtext('name') == PACKAGE
    assert root.findtext('export/build_type') == 'ament_python'
    assert (PKG_SRC / 'resource' / PACKAGE).is_file()
    assert [e.text for e in root.findall('test_depend')] == ['python3-pytest']


def test_package_xml_declares_every_runtime_dependency():
    root = package_xml()
    declared = {e.text.strip() for tag in ('exec_depend', 'depend')
                for e in root.findall(tag)}
    imports = runtime_imports()
    unknown = sorted(set(imports) - set(MODULE_KEYS))
    assert not unknown, ('imports without a known rosdep key (add them to MODULE_KEYS and '
                         f'package.xml): {[(m, sorted(imports[m])) for m in unknown]}')
    # builtin_interfaces: the Time of every message's stamp, imported or not
    needed = {MODULE_KEYS[m] for m in imports if MODULE_KEYS[m]} | {'builtin_interfaces'}
    assert not needed - declared, f'missing from package.xml: {sorted(needed - declared)}'
    assert not declared - needed, f'declared but never imported: {sorted(declared - needed)}'
    assert all(k in ROS_PACKAGES or k.startswith('python3-') for k in declared), declared


def test_dependencies_without_an_apt_rosdep_key_are_explained():
    """rosbags: no key; trimesh: a pip key. package.xml and docker/README.md say so, the
    Dockerfile pip-installs both at the requirements.txt pins."""
    xml = (PKG_SRC / 'package.xml').read_text()
    readme = (DOCKER / 'README.md').read_text()
    assert 'rosbags' not in ' '.join(e.text for e in package_xml().iter()
                                     if isinstance(e.tag, str) and e.text)
    assert re.search(r'<!--[^>]*rosbags[^>]*rosdep', xml, re.S), 'package.xml: no comment'
    assert re.search(r'rosbags.*rosdep', readme, re.S | re.I)
    assert 'python3-trimesh-pip' in readme
    pins = dict(re.findall(r'^(rosbags|trimesh)==(\S+)$',
                           (ROOT / 'requirements.txt').read_text(), re.M))
    assert set(pins) == {'rosbags', 'trimesh'}, 'the Dockerfile installs these pins'
    assert f"rosbags=={pins['rosbags']}" in readme, 'docker/README.md: the native pip pin'
    assert PIP_ONLY - STUDY_ONLY == {'rosbags', 'trimesh'}
    # the study engine's libraries are no run-time dependency of the graph: said so
    assert re.search(r'<!--[^>]*study[^>]*-->', xml, re.S), 'package.xml: no study comment'
    assert re.search(r'python -m coil_deploy\.study', readme), 'docker/README.md: studies'


# -- the launch file --------------------------------------------------------------------
def load_launch_file(path: Path):
    spec = importlib.util.spec_from_file_location('bringup_launch_under_test', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class _Action:
    """Stand-in of a launch action: keeps its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def fake_launch_modules() -> dict[str, types.ModuleType]:
    kinds = {'launch': ['LaunchDescription'],
             'launch.actions': ['DeclareLaunchArgument', 'OpaqueFunction', 'EmitEvent',
                                'RegisterEventHandler', 'SetEnvironmentVariable',
                                'ExecuteProcess', 'GroupAction'],
             'launch.event_handlers': ['OnProcessExit'],
             'launch.events': ['Shutdown'],
             'launch.substitutions': ['LaunchConfiguration'],
             'launch_ros': [],
             'launch_ros.actions': ['Node']}
    modules = {}
    for name, classes in kinds.items():
        mod = types.ModuleType(name)
        for c in classes:
            setattr(mod, c, type(c, (_Action,), {}))
        modules[name] = mod
    return modules


@pytest.fixture(scope='module')
def installed_launch(workspace):
    return workspace / 'install' / PACKAGE / 'share' / PACKAGE / 'launch' / 'bringup.launch.py'


def test_launch_file_imports_without_launch(installed_launch):
    module = load_launch_file(installed_launch)
    files = [CONFIG / 'r4a_deployment.yaml']
    for realtime in (False, True):
        for recorded in (False, True):
            assert module.node_arguments(files, realtime, recorded) == [
                (n, ros_arguments(files, realtime, n, recorded)) for n in NODE_NAMES]
    # the same definition as bringup.py: both take the graph from coil_deploy.contract.graph
    src = installed_launch.read_text()
    assert re.search(r'^from coil_deploy\.contract\.graph import .*\bros_arguments\b', src, re.M)
    orch = (PKG_SRC / PACKAGE / 'app' / 'orchestration.py').read_text()
    assert re.search(r'^from coil_deploy\.contract\.graph import .*\blaunches\b', orch, re.M)
    assert 'GraphRun' in (ROOT / 'launch_scripts' / 'bringup.py').read_text()
    assert 'import launch' not in src.split('def ')[0], 'launch imported at module level'


def test_launch_file_resolves_scenarios(installed_launch, workspace, tmp_path):
    module = load_launch_file(installed_launch)
    share_config = workspace / 'install' / PACKAGE / 'share' / PACKAGE / 'config'
    f = module.resolve_scenario('r4a_deployment', share_config)
    assert f == share_config / 'r4a_deployment.yaml'
    assert module.resolve_scenario(str(CONFIG / R3A), share_config) == CONFIG / R3A
    with pytest.raises(FileNotFoundError, match='r4a_deployment'):
        module.resolve_scenario('no_such_scenario', share_config)
    assert module.scenario_files('r3a_force_regulation', f' {CONFIG / R3A} ,',
                                 share_config) == [share_config / R3A, CONFIG / R3A]


def test_launch_description_builds_the_graph(installed_launch, workspace, monkeypatch):
    """generate_launch_description() against stand-ins of launch/launch_ros: the declared
    arguments, then at launch time one Node per graph node with bringup.py's arguments,
    and start_plant whose exit shuts the launch down."""
    for name, mod in fake_launch_modules().items():
        monkeypatch.setitem(sys.modules, name, mod)
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(workspace / 'install' / PACKAGE))
    monkeypatch.delenv('ROS_AUTOMATIC_DISCOVERY_RANGE', raising=False)
    module = load_launch_file(installed_launch)
    ld = module.generate_launch_description()
    entities = ld.args[0]
    declared = {e.args[0]: e.kwargs['default_value'] for e in entities
                if type(e).__name__ == 'DeclareLaunchArgument'}
    assert declared['scenario'] == 'r4a_deployment' and 'realtime' in declared
    (opaque,) = [e for e in entities if type(e).__name__ == 'OpaqueFunction']
    context = types.SimpleNamespace(launch_configurations=dict(declared))
    actions = opaque.kwargs['function'](context)
    nodes = [a for a in actions if type(a).__name__ == 'Node']
    share = workspace / 'install' / PACKAGE / 'share' / PACKAGE / 'config'
    files = [share / 'r4a_deployment.yaml']
    graph = [(n.kwargs['executable'], n.kwargs['arguments']) for n in nodes
             if n.kwargs['executable'] != 'start_plant']
    assert graph == [(n, ros_arguments(files, False, n, True)) for n in NODE_NAMES]
    assert all(n.kwargs['package'] == PACKAGE and set(n.kwargs) <= {
        'package', 'executable', 'arguments', 'output'} for n in nodes)
    (orch,) = [n for n in nodes if n.kwargs['executable'] == 'start_plant']
    args = orch.kwargs['arguments']
    assert args[:2] == ['--scenario', str(files[0])] and '--out-root' in args
    (handler,) = [a for a in actions if type(a).__name__ == 'RegisterEventHandler']
    on_exit = handler.args[0]
    assert on_exit.kwargs['target_action'] is orch
    assert type(on_exit.kwargs['on_exit'][0].kwargs['event']).__name__ == 'Shutdown'
    env = {a.args[0]: a.args[1] for a in actions
           if type(a).__name__ == 'SetEnvironmentVariable'}
    assert env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST'
    # start:=false: the nodes only, not waiting for a recorder
    context.launch_configurations.update(start='false', realtime='true')
    nodes = [a for a in opaque.kwargs['function'](context) if type(a).__name__ == 'Node']
    assert [(n.kwargs['executable'], n.kwargs['arguments']) for n in nodes] == \
        [(n, ros_arguments(files, True, n, False)) for n in NODE_NAMES]


# -- Dockerfile -----------------------------------------------------------------------------
KNOWN_INSTRUCTIONS = {'FROM', 'RUN', 'CMD', 'LABEL', 'EXPOSE', 'ENV', 'ADD', 'COPY',
                      'ENTRYPOINT', 'VOLUME', 'USER', 'WORKDIR', 'ARG', 'ONBUILD',
                      'STOPSIGNAL', 'HEALTHCHECK', 'SHELL'}


def dockerfile_instructions(text: str) -> list[tuple[int, str, str]]:
    """(line, INSTRUCTION, arguments) with continuations joined; comment lines (also
    inside a continuation) and blank lines skipped, as the Dockerfile parser does."""
    out, buf, start = [], '', 0
    for number, raw in enumerate(text.splitlines(), 1):
        stripped = raw.strip()
        if not stripped or stripped.startswith('#'):
            continue
        if not buf:
            start = number
        if raw.rstrip().endswith('\\'):
            buf += raw.rstrip()[:-1]
            continue
        buf += raw
        word, _, args = buf.strip().partition(' ')
        out.append((start, word, args.strip()))
        buf = ''
    assert not buf, 'the Dockerfile ends inside a continuation'
    return out


def split_stages(instructions):
    stages = []
    for line, word, args in instructions:
        if word.upper() == 'FROM':
            parts = args.split()
            alias = parts[2] if len(parts) >= 3 and parts[1].upper() == 'AS' else None
            stages.append({'image': parts[0], 'alias': alias, 'body': []})
        elif stages:
            stages[-1]['body'].append((line, word.upper(), args))
    return stages


def copy_sources(args: str) -> tuple[dict[str, str], list[str], str]:
    flags = {}
    words = shlex.split(args) if not args.startswith('[') else json.loads(args)
    while words and words[0].startswith('--'):
        key, _, value = words.pop(0)[2:].partition('=')
        flags[key] = value
    return flags, words[:-1], words[-1]


def env_of(stage) -> dict[str, str]:
    env = {}
    for _, word, args in stage['body']:
        if word == 'ENV':
            for item in shlex.split(args):
                key, _, value = item.partition('=')
                env[key] = value
    return env


def ignore_patterns(path: Path) -> list[tuple[bool, re.Pattern]]:
    """(negated, regex) of a .dockerignore file (moby patternmatcher semantics)."""
    out = []
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith('#'):
            continue
        neg = line.startswith('!')
        pat = os.path.normpath(line.lstrip('!').strip()).lstrip('/')
        rx, i = '', 0
        while i < len(pat):
            if pat.startswith('**', i):
                rx += '.*'
                i += 2
                if pat.startswith('/', i):
                    rx, i = rx[:-2] + '(.*/)?', i + 1
            elif pat[i] == '*':
                rx, i = rx + '[^/]*', i + 1
            elif pat[i] == '?':
                rx, i = rx + '[^/]', i + 1
            else:
                rx, i = rx + re.escape(pat[i]), i + 1
        out.append((neg, re.compile(rx + r'\Z')))
    return out


def excluded(rel: str, patterns) -> bool:
    """Whether the build context leaves out rel (a pattern matching it or a parent)."""
    parts = rel.split('/')
    candidates = ['/'.join(parts[:i]) for i in range(1, len(parts) + 1)]
    result = False
    for neg, rx in patterns:
        if any(rx.match(c) for c in candidates):
            result = not neg
    return result


@pytest.fixture(scope='module')
def dockerfile():
    text = (DOCKER / 'Dockerfile').read_text()
    instructions = dockerfile_instructions(text)
    return text, instructions, split_stages(instructions)


def test_dockerfile_instructions_parse(dockerfile):
    text, instructions, stages = dockerfile
    assert text.startswith('# syntax=docker/dockerfile:1\n')
    for line, word, args in instructions:
        assert word.upper() in KNOWN_INSTRUCTIONS, f'line {line}: unknown instruction {word}'
        assert word == word.upper(), f'line {line}: write instructions in upper case'
        assert args, f'line {line}: {word} without arguments'
        if word in ('CMD', 'ENTRYPOINT', 'SHELL'):
            assert isinstance(json.loads(args), list), f'line {line}: exec form expected'
    assert instructions[0][1] == 'FROM'
    aliases = [s['alias'] for s in stages if s['alias']]
    assert len(aliases) == len(set(aliases)) == len(stages) >= 2, 'multi-stage, named'
    external = [s['image'] for s in stages if s['image'] not in aliases]
    assert external == ['ros:jazzy-ros-base-noble'], external   # official image, pinned tag
    for i, s in enumerate(stages):
        if s['image'] in aliases:
            assert aliases.index(s['image']) < i, f"stage {s['alias']} uses a later one"


def test_dockerfile_copies_what_exists_and_is_sent(dockerfile):
    _, _, stages = dockerfile
    aliases = [s['alias'] for s in stages]
    patterns = ignore_patterns(DOCKER / 'Dockerfile.dockerignore')
    copied = 0
    for stage in stages:
        for line, word, args in stage['body']:
            if word not in ('COPY', 'ADD'):
                continue
            flags, sources, _ = copy_sources(args)
            if 'from' in flags:
                assert flags['from'] in aliases, f'line {line}: no stage {flags["from"]}'
                continue
            for src in sources:
                path = ROOT / src
                assert path.exists(), f'line {line}: {src} is not in the repository'
                files = [path] if path.is_file() else [
                    p for p in path.rglob('*') if p.is_file()
                    and '__pycache__' not in p.parts and not p.name.endswith('.pyc')
                    and not any(x.endswith('.egg-info') for x in p.parts)]
                assert files, f'line {line}: {src} is empty'
                for f in files:
                    rel = f.relative_to(ROOT).as_posix()
                    assert not excluded(rel, patterns), f'line {line}: {rel} not in context'
                    copied += 1
    assert copied > 20
    for rel in ('.venv/bin/python', 'runs/x/summary.json', 'install/setup.bash', '.git/HEAD',
                'src/coil_deploy/coil_deploy/__pycache__/graph.cpython-312.pyc',
                'src/coil_deploy/coil_deploy.egg-info/PKG-INFO', 'README.md'):
        assert excluded(rel, patterns), f'{rel} would be sent to the daemon'


def test_dockerfile_runtime_stage(dockerfile):
    """Non-root user, the entrypoint, the default command, DDS kept local, the Python
    dependencies from apt (matching Jazzy's NumPy 1.26) and pip (rosbags, trimesh)."""
    text, instructions, stages = dockerfile
    final = stages[-1]
    body = final['body']
    users = [args for _, word, args in body if word == 'USER']
    assert users, 'the runtime stage sets no USER'
    args_env = {}
    for _, word, args in body:
        if word == 'ARG':
            key, _, value = args.partition('=')
            args_env[key] = value
    user = re.sub(r'\$\{?(\w+)\}?', lambda m: args_env.get(m.group(1), m.group(0)), users[-1])
    assert user not in ('root', '0') and not user.startswith('0:'), user
    assert args_env.get('USER_UID') not in (None, '0')
    # entrypoint: the script copied from docker/, executable, sourcing both setup files
    (entry,) = [json.loads(a) for _, w, a in body if w == 'ENTRYPOINT']
    copies = {copy_sources(a)[2]: copy_sources(a)[1] for _, w, a in body if w == 'COPY'}
    assert copies.get(entry[0]) == ['docker/entrypoint.sh'], entry
    script = DOCKER / 'entrypoint.sh'
    assert os.access(script, os.X_OK), 'docker/entrypoint.sh is not executable'
    assert script.read_text().startswith('#!/bin/bash\n')
    assert subprocess.run(['bash', '-n', str(script)]).returncode == 0
    # default command: bringup.py on the default scenario into /data
    (cmd,) = [json.loads(a) for _, w, a in body if w == 'CMD']
    env = env_of(final)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert (CONFIG / f"{env['SCENARIO']}.yaml").is_file()
    assert env['SCENARIO'] == 'r4a_deployment'
    line = ' '.join(cmd)
    assert '/ws/launch_scripts/bringup.py' in line and '/ws/config/${SCENARIO}.yaml' in line
    assert '--out "/data/' in line
    assert any(dest.startswith('/ws/launch_scripts') for dest in copies)
    # Python dependencies
    runs = ' '.join(a for s in stages for _, w, a in s['body'] if w == 'RUN')
    apt = re.search(r'apt-get install ([^&]*)', runs).group(1).split()
    assert set(APT_OF_KEY.values()) <= set(apt), apt
    assert 'python3-pip' in apt
    pip = re.search(r'pip install ([^&]*)', runs).group(1).split()
    assert '--break-system-packages' in pip and '-c' in pip, pip
    assert not [w for w in pip if w.lower().startswith(('numpy', 'scipy', 'matplotlib'))]
    assert "grep -E '^(rosbags|trimesh)==' requirements.txt" in runs
    assert 'colcon build --base-paths src' in runs
    constraints = (DOCKER / 'pip-constraints.txt').read_text()
    assert not re.search(r'^(numpy|scipy|shapely|matplotlib|pyyaml)\b', constraints,
                         re.M | re.I), 'the apt versions are appended at build time'


def path_map(tmp: Path, ws: Path, config: Path) -> list[tuple[str, str]]:
    """Image path -> path here."""
    return [('/ws/install', str(ws / 'install')), ('/ws/config', str(config)),
            ('/ws/launch_scripts', str(ROOT / 'launch_scripts')),
            ('/ws/entrypoint.sh', str(DOCKER / 'entrypoint.sh')),
            ('/opt/coil_deploy/cache', str(tmp / 'cache')), ('/data', str(tmp / 'data')),
            ('/tmp/', f'{tmp}/tmp/')]


def mapped(text: str, mapping) -> str:
    """Replace the image paths in one pass (a replacement is never mapped again)."""
    table = dict(mapping)
    rx = re.compile(r'(?<![\w.-])(' + '|'.join(re.escape(a) for a, _ in mapping) + ')')
    return rx.sub(lambda m: table[m.group(1)], text)


def entrypoint_env(tmp: Path, ws: Path, **extra: str) -> dict[str, str]:
    empty = tmp / 'ros_setup.bash'
    empty.write_text('# no ROS 2 install here: the wheels are on the venv path\n')
    return base_env(COIL_ROS_SETUP=str(empty), COIL_WS_SETUP=str(ws / 'install' / 'setup.bash'),
                    PATH=f'{ros2_shim(tmp / "bin")}{os.pathsep}{VENV_BIN}{os.pathsep}'
                         f'{os.environ.get("PATH", "")}', **extra)


def test_entrypoint_sources_the_workspace_and_execs(workspace, tmp_path):
    env = entrypoint_env(tmp_path, workspace)
    code = ('from ament_index_python.packages import get_package_prefix as p; '
            'import os; print(p("coil_deploy"), os.getpid())')
    proc = subprocess.run([str(DOCKER / 'entrypoint.sh'), 'python', '-c', code], env=env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[0] == str(workspace / 'install' / PACKAGE)
    proc = subprocess.run([str(DOCKER / 'entrypoint.sh'), 'bash', '-c', 'exit 7'], env=env)
    assert proc.returncode == 7                          # the command's exit code
    bad = dict(env, COIL_WS_SETUP=str(tmp_path / 'none.bash'))
    proc = subprocess.run([str(DOCKER / 'entrypoint.sh'), 'true'], env=bad,
                          capture_output=True, text=True)
    assert proc.returncode == 1 and 'none.bash is missing' in proc.stderr


def test_image_smoke_test_runs_here(dockerfile, workspace, tmp_path):
    """The runtime stage's RUN smoke test (ament index, plant kernel, matplotlib, a short
    in-process run) executed here, through the entrypoint, with the image's ENV."""
    _, _, stages = dockerfile
    final = stages[-1]
    (run,) = [a for _, w, a in final['body'] if w == 'RUN' and a.startswith('/ws/entrypoint.sh')]
    config = tmp_path / 'config'
    config.mkdir()
    env_image = env_of(final)
    smoke_scenario(config, name=env_image['SCENARIO'])
    (tmp_path / 'tmp').mkdir()
    mapping = path_map(tmp_path, workspace, config)
    env = entrypoint_env(tmp_path, workspace,
                         **{k: mapped(v, mapping) for k, v in env_image.items()})
    for d in ('XDG_CACHE_HOME', 'MPLCONFIGDIR'):
        Path(env[d]).mkdir(parents=True, exist_ok=True)
    run = mapped(run, mapping)
    proc = subprocess.run(['bash', '-o', 'pipefail', '-c', run], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert list((Path(env['XDG_CACHE_HOME']) / 'coil_deploy').glob('plant_kernel_*.so'))
    assert list((Path(env['XDG_CACHE_HOME']) / 'coil_deploy').glob('tick_kernel_*.so'))


def test_image_default_command_runs_here(dockerfile, workspace, tmp_path):
    """The image's CMD (bringup.py on $SCENARIO into /data) through the entrypoint."""
    _, _, stages = dockerfile
    final = stages[-1]
    (cmd,) = [json.loads(a) for _, w, a in final['body'] if w == 'CMD']
    config = tmp_path / 'config'
    config.mkdir()
    smoke_scenario(config)
    (tmp_path / 'data').mkdir()
    mapping = path_map(tmp_path, workspace, config)
    domain = claim_domain(85)
    env = entrypoint_env(tmp_path, workspace, SCENARIO='smoke', ROS_DOMAIN_ID=str(domain),
                         **{k: mapped(v, mapping) for k, v in env_of(final).items()
                            if k not in ('SCENARIO', 'ROS_AUTOMATIC_DISCOVERY_RANGE')})
    argv = [str(DOCKER / 'entrypoint.sh')] + [mapped(a, mapping) for a in cmd]
    proc = subprocess.run(argv, env=env, cwd=tmp_path, capture_output=True, text=True,
                          timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (run,) = list((tmp_path / 'data').glob('smoke_*'))
    summary = json.loads((run / 'summary.json').read_text())
    assert summary['outcome'] == 'completed' and summary['domain_id'] == domain
    assert (run / 'bag' / 'metadata.yaml').is_file() and list((run / 'report').glob('*.png'))
    assert all((run / 'logs' / f'{n}.log').is_file() for n in NODE_NAMES)


# -- compose.yaml ---------------------------------------------------------------------------
def interpolate(value, variables: dict[str, str]):
    """Compose's ${VAR:-default} / ${VAR} interpolation of a string (or list)."""
    if isinstance(value, list):
        return [interpolate(v, variables) for v in value]
    if not isinstance(value, str):
        return value

    def sub(m):
        name, default = m.group(1), m.group(3)
        got = variables.get(name)
        return got if got else (default if default is not None else '')
    return re.sub(r'\$\{(\w+)(:-([^}]*))?\}', sub, value)


@pytest.fixture(scope='module')
def compose():
    data = yaml.safe_load((DOCKER / 'compose.yaml').read_text())
    return data


def test_compose_has_one_service_per_node_plus_the_orchestrator(compose):
    services = compose['services']
    assert set(services) == set(NODE_NAMES) | {'orchestrator'}
    domains = {interpolate(s['environment']['ROS_DOMAIN_ID'], {}) for s in services.values()}
    assert len(domains) == 1 and domains.pop().isdigit(), 'one ROS_DOMAIN_ID for all'
    for name, s in services.items():
        env = s['environment']
        assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET', name
        assert s['image'] == 'coil_deploy:jazzy' and s['build']['dockerfile'] == \
            'docker/Dockerfile' and s['build']['context'] == '..', name
        assert s['networks'] == ['dds'], name
        assert s.get('stop_signal') == 'SIGINT' and s.get('init') is True, name
    assert compose['networks']['dds']['driver'] == 'bridge'
    for name in NODE_NAMES:
        cmd = interpolate(services[name]['command'], {})
        assert cmd[:4] == ['ros2', 'run', PACKAGE, name], cmd
        expected = ros_arguments(['/ws/config/r4a_deployment.yaml'], False, name, True)
        assert cmd[4:] == expected, (name, cmd[4:], expected)
        assert (CONFIG / 'r4a_deployment.yaml').is_file()
    orch = services['orchestrator']
    cmd = interpolate(orch['command'], {})
    assert cmd[:4] == ['ros2', 'run', PACKAGE, 'start_plant']
    assert cmd[cmd.index('--scenario') + 1] == '/ws/config/r4a_deployment.yaml'
    assert cmd[cmd.index('--out-root') + 1] == '/data'
    assert set(orch['depends_on']) == set(NODE_NAMES)
    assert any(v.endswith(':/data') for v in orch['volumes'])


def test_compose_services_run_here(compose, workspace, tmp_path):
    """Every service's command, verbatim (interpolated, image paths mapped), through the
    entrypoint, with `ros2 run` resolved as in a ROS 2 install: the orchestrator attaches
    to the six nodes, starts the plant, records and reports; exit 0."""
    config = tmp_path / 'config'
    config.mkdir()
    smoke_scenario(config)
    (tmp_path / 'data').mkdir()
    mapping = path_map(tmp_path, workspace, config)
    domain = claim_domain(86)
    variables = {'SCENARIO': 'smoke', 'ROS_DOMAIN_ID': str(domain)}
    procs = {}
    try:
        for name, service in compose['services'].items():
            env = {k: str(interpolate(v, variables)) for k, v in service['environment'].items()}
            env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'   # tests never leave here
            argv = [mapped(a, mapping) for a in interpolate(service['command'], variables)]
            log = open(tmp_path / f'{name}.log', 'w')
            procs[name] = subprocess.Popen(
                [str(DOCKER / 'entrypoint.sh')] + argv, env=entrypoint_env(
                    tmp_path, workspace, **env), cwd=tmp_path, stdout=log,
                stderr=subprocess.STDOUT, start_new_session=True)
            log.close()
        code = procs['orchestrator'].wait(timeout=180)
        node_codes = {n: stop(procs[n]) for n in NODE_NAMES}
    finally:
        kill_all(procs.values())
    logs = {n: (tmp_path / f'{n}.log').read_text() for n in procs}
    assert code == 0, logs['orchestrator']
    assert node_codes == {n: 0 for n in NODE_NAMES}, node_codes
    (run,) = list((tmp_path / 'data').glob('smoke_*'))
    summary = json.loads((run / 'summary.json').read_text())
    assert summary['outcome'] == 'completed', summary
    assert summary['simulated_time_s'] == pytest.approx(SMOKE_S)
    assert (run / 'bag' / 'metadata.yaml').is_file() and list((run / 'report').glob('*.png'))
    for n, text in logs.items():
        assert '[ERROR]' not in text and 'Traceback' not in text, f'{n}:\n{text}'


# -- docker/README.md -------------------------------------------------------------------------
def test_readme_gives_the_commands():
    text = (DOCKER / 'README.md').read_text()
    for needle in ('docker build -f docker/Dockerfile', 'docker run', '-v "$PWD/runs:/data"',
                   'docker compose -f docker/compose.yaml up', '--exit-code-from orchestrator',
                   'SCENARIO=', 'colcon build', 'source install/setup.bash',
                   'ros2 run coil_deploy', '--params-file',
                   'ros2 launch coil_deploy bringup.launch.py scenario:=',
                   'rosdep install', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID'):
        assert needle in text, needle
