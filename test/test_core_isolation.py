"""Everything below ros/ is ROS-free (design.md "Principles"), and the layers hold.

One subprocess (``python -c``) makes rclpy unimportable (``sys.modules['rclpy'] = None``
before anything else is imported) and then imports every module of contract/, core/,
bag/ and analysis/ (and the in-process CLI app.simulate), reporting per module; a source
scan backs it up. An import scan checks the layering (contract < core < bag < analysis <
ros < app: no module imports from a higher layer) and that no module imports itself
through others (no import circles, lazy imports inside functions included).
"""

from __future__ import annotations

import json
import pkgutil
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import ast

import coil_deploy

PACKAGE_DIR = Path(coil_deploy.__file__).parent
CORE_DIR = PACKAGE_DIR / 'core'
ROS_FREE = ('contract', 'core', 'bag', 'analysis')      # the layers below ros/
# layer rank: a module may import only from its own rank or lower ones
LAYERS = {'contract': 0, 'core': 1, 'bag': 2, 'analysis': 3, 'ros': 4, 'app': 5}


def _modules(folder: str) -> list[str]:
    return sorted(m.name for m in pkgutil.walk_packages([str(PACKAGE_DIR / folder)],
                                                         prefix=f'coil_deploy.{folder}.'))


CORE_MODULES = [m for folder in ROS_FREE for m in _modules(folder)]
HELPERS = ['coil_deploy.app.simulate', 'coil_deploy.simulate', 'coil_deploy.report']
# The modules the brief lists; a rename or a lost module must not shrink the check.
EXPECTED_CORE = {'core.params.table', 'core.model.catheter', 'core.model.kinematics',
                 'core.model.dynamics', 'core.control.joint', 'core.control.constraints',
                 'core.control.base', 'core.growth.rate', 'core.growth.source',
                 'core.safety.supervisor', 'core.plant.physics', 'core.plant.kernel',
                 'core.loop.simulation', 'contract.topics', 'contract.wire',
                 'bag.writer', 'bag.reader', 'analysis.metrics', 'analysis.figures'}
# ROS client / message packages the core has no business loading
ROS_PACKAGES = ('rclpy', 'rosidl_runtime_py', 'rosidl_parser', 'rpyutils', 'sensor_msgs',
                'geometry_msgs', 'std_msgs', 'diagnostic_msgs', 'rosgraph_msgs',
                'visualization_msgs', 'builtin_interfaces')

_CHILD = textwrap.dedent('''
    import sys
    sys.modules['rclpy'] = None          # any import of rclpy (or rclpy.x) now fails
    import importlib, json, traceback
    out = {}
    try:
        import rclpy
        out['__blocked__'] = False
    except ImportError:
        out['__blocked__'] = True
    for name in sys.argv[1:]:
        try:
            importlib.import_module(name)
            out[name] = None
        except BaseException:
            out[name] = traceback.format_exc()
    roots = {m.split('.')[0] for m, mod in sys.modules.items() if mod is not None}
    out['__ros_loaded__'] = sorted(roots & set(%r))
    print(json.dumps(out))
''' % (ROS_PACKAGES,))


@pytest.fixture(scope='module')
def child_report() -> dict:
    proc = subprocess.run([sys.executable, '-c', _CHILD, *CORE_MODULES, *HELPERS],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_module_list_is_complete():
    found = {m.split('.', 1)[1] for m in CORE_MODULES}
    assert EXPECTED_CORE <= found, f'missing core modules: {EXPECTED_CORE - found}'


def test_rclpy_is_really_blocked_in_the_child(child_report):
    assert child_report['__blocked__'] is True


@pytest.mark.parametrize('module', CORE_MODULES + HELPERS)
def test_imports_without_rclpy(child_report, module):
    assert child_report[module] is None, f'{module} needs rclpy:\n{child_report[module]}'


def test_no_ros_package_loaded_by_the_core(child_report):
    assert child_report['__ros_loaded__'] == []


_RCLPY_IMPORT = re.compile(r'^\s*(import\s+rclpy\b|from\s+rclpy\b)', re.MULTILINE)


def _offenders(root: Path) -> list[str]:
    hits = []
    for path in sorted(root.rglob('*.py')):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if _RCLPY_IMPORT.match(line):
                hits.append(f'{path}:{n}: {line.strip()}')
    return hits


def test_scanner_detects_an_rclpy_import(tmp_path):
    """The scan itself can fail: a planted import is found, a mention in text is not."""
    (tmp_path / 'a.py').write_text('x = 1\n    from rclpy.node import Node\n')
    (tmp_path / 'b.py').write_text('"""never import rclpy here"""\nimport rclpyx\n')
    hits = _offenders(tmp_path)
    assert len(hits) == 1 and 'a.py:2' in hits[0]


@pytest.mark.parametrize('folder', ROS_FREE)
def test_source_scan_finds_no_rclpy_import_below_ros(folder):
    assert len(list((PACKAGE_DIR / folder).rglob('*.py'))) >= 2
    assert _offenders(PACKAGE_DIR / folder) == []


def _imports(path: Path, module: str) -> set[str]:
    """Every coil_deploy module that ``path`` imports, at any depth of the file."""
    tree = ast.parse(path.read_text())
    package = module if path.name == '__init__.py' else module.rpartition('.')[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                parts = package.split('.')
                base = '.'.join(parts[:len(parts) - node.level + 1] + ([base] if base else []))
            found.add(base)
            found |= {f'{base}.{a.name}' for a in node.names}   # `from pkg import module`
    return {m for m in found if m.startswith('coil_deploy')}


def _import_graph(root: Path) -> dict[str, set[str]]:
    files = {}
    for path in sorted(root.rglob('*.py')):
        rel = path.relative_to(root.parent).with_suffix('')
        name = '.'.join(rel.parts[:-1] if rel.name == '__init__' else rel.parts)
        files[name] = path
    graph = {}
    for name, path in files.items():
        graph[name] = {m for m in _imports(path, name) if m in files and m != name
                       and not name.startswith(m + '.')}      # a package's own __init__
    return graph


def _layer(module: str) -> int | None:
    parts = module.split('.')
    return LAYERS.get(parts[1]) if len(parts) > 1 else None


def _violations(graph: dict[str, set[str]]) -> list[str]:
    out = []
    for mod, deps in graph.items():
        lm = _layer(mod)
        for dep in deps:
            ld = _layer(dep)
            if lm is not None and ld is not None and ld > lm:
                out.append(f'{mod} imports {dep} (a higher layer)')
    return sorted(out)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_from_a_higher_layer():
    assert _violations(_import_graph(PACKAGE_DIR)) == []


def test_no_import_circles():
    assert _cycles(_import_graph(PACKAGE_DIR)) == []


def test_no_circles_between_core_subpackages():
    graph = _import_graph(PACKAGE_DIR)
    packages: dict[str, set[str]] = {}
    for mod, deps in graph.items():
        if mod.startswith('coil_deploy.core.') and mod.count('.') >= 3:
            p = '.'.join(mod.split('.')[:3])
            packages.setdefault(p, set()).update(
                '.'.join(d.split('.')[:3]) for d in deps
                if d.startswith('coil_deploy.core.') and d.count('.') >= 3)
    for p in packages:
        packages[p].discard(p)
    assert _cycles(packages) == []


def test_the_scans_can_fail(tmp_path):
    """A planted upward import and a planted circle are both found."""
    pkg = tmp_path / 'coil_deploy'
    for sub in ('core', 'ros'):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / '__init__.py').write_text('')
    (pkg / '__init__.py').write_text('')
    (pkg / 'core' / 'a.py').write_text('def f():\n    from coil_deploy.ros import b\n')
    (pkg / 'ros' / 'b.py').write_text('from coil_deploy.core.a import f\n')
    graph = _import_graph(pkg)
    assert 'coil_deploy.core.a imports coil_deploy.ros.b (a higher layer)' in _violations(graph)
    assert _cycles(graph) == [['coil_deploy.core.a', 'coil_deploy.ros.b']]
