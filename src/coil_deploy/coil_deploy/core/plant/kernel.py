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


def load():
    """The kernel's ctypes function, or None (see ``why_not``)."""
    global _lib, _tried, why_not
    if _tried:
        return _lib
    _tried = True
    if os.environ.get('COIL_DEPLOY_KERNEL', '').lower() == 'python':
        why_not = 'COIL_DEPLOY_KERNEL=python'
        return None
    cc = shutil.which(os.environ.get('CC', 'cc')) or shutil.which('gcc')
    source = _SOURCE.read_bytes()
    tag = hashlib.sha256(source + ' '.join(_FLAGS).encode()).hexdigest()[:16]
    target = _cache_dir() / f'plant_kernel_{tag}.so'
    try:
        if not target.exists():
            if cc is None:
                why_not = 'no C compiler'
                return None
            target.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
                out = Path(tmp) / target.name
                subprocess.run([cc, *_FLAGS, '-o', str(out), str(_SOURCE), '-lm'], check=True,
                               capture_output=True, timeout=120)
                os.replace(out, target)          # atomic: parallel nodes may race here
        lib = ctypes.CDLL(str(target))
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
