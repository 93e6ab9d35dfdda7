"""Optional compiled plant kernel (plant_kernel.c), loaded with ctypes.

Built on first use with the system C compiler into a per-user cache, keyed by the
source's hash; a missing compiler or a failed build falls back to the pure-Python
dynamics with identical results (only slower). COIL_DEPLOY_KERNEL=python forces the
fallback. The build flags forbid FMA contraction so rounding matches CPython's.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

_SOURCE = Path(__file__).with_name('plant_kernel.c')
_FLAGS = ['-O2', '-fPIC', '-shared', '-ffp-contract=off', '-fno-fast-math', '-std=c99']
_lib = None
_tried = False
why_not = ''


def _cache_dir() -> Path:
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'coil_deploy'


def build(name: str, sources: list[Path], headers: list[Path] = ()) -> ctypes.CDLL:
    """Compile ``sources`` (with the ``headers`` they include, from their folders) into
    one shared library in the cache, keyed by the hash of every file and the flags, and
    load it. Raises OSError (no compiler: FileNotFoundError) or SubprocessError."""
    cc = shutil.which(os.environ.get('CC', 'cc')) or shutil.which('gcc')
    digest = hashlib.sha256(' '.join(_FLAGS).encode())
    for path in [*sources, *headers]:
        digest.update(path.name.encode() + b'\0' + path.read_bytes())
    target = _cache_dir() / f'{name}_{digest.hexdigest()[:16]}.so'
    if not target.exists():
        if cc is None:
            raise FileNotFoundError('no C compiler')
        target.parent.mkdir(parents=True, exist_ok=True)
        includes = [f'-I{d}' for d in sorted({str(h.parent) for h in headers})]
        with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
            out = Path(tmp) / target.name
            subprocess.run([cc, *_FLAGS, *includes, '-o', str(out), *map(str, sources),
                            '-lm'], check=True, capture_output=True, timeout=120)
            os.replace(out, target)          # atomic: parallel nodes may race here
    return ctypes.CDLL(str(target))


def load():
    """The kernel's ctypes function, or None (see ``why_not``)."""
    global _lib, _tried, why_not
    if _tried:
        return _lib
    _tried = True
    if os.environ.get('COIL_DEPLOY_KERNEL', '').lower() == 'python':
        why_not = 'COIL_DEPLOY_KERNEL=python'
        return None
    try:
        lib = build('plant_kernel', [_SOURCE])
    except FileNotFoundError as exc:
        why_not = str(exc) if 'compiler' in str(exc) else f'build failed: {exc}'
        return None
    except (OSError, subprocess.SubprocessError) as exc:
        why_not = f'build failed: {exc}'
        return None
    fn = lib.plant_steps
    dp = ctypes.POINTER(ctypes.c_double)
    fn.argtypes = [dp, dp, dp, ctypes.c_int] + [ctypes.c_double] * 7
    fn.restype = None
    fn_io = lib.plant_steps_io      # the same steps, inputs and state in one array
    fn_io.argtypes = [dp, dp, ctypes.c_int]
    fn_io.restype = None
    fn.io = fn_io
    _lib = fn
    return fn
