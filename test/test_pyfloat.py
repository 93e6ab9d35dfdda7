"""core/loop/pyfloat.h reproduces CPython's math.hypot(x, y) and sum(floats) bit for bit.

A tiny C shim that includes the header is compiled with the kernels' flags (no FMA
contraction, no fast-math) and loaded with ctypes; its results are compared with the
running interpreter's, with minor = sys.version_info.minor. "Bit for bit" means equal
IEEE bytes (so -0.0 and 0.0 differ), except that any NaN matches any NaN (CPython's
NaN payloads are not part of the claim).

If other CPython 3.10-3.13 interpreters are on this machine (python3.M on PATH, or
pyenv's versions/3.M.*), the same inputs are also run through each of them in a
subprocess and compared with the shim at that minor; otherwise those cases skip.
"""

from __future__ import annotations

import ctypes
import glob
import math
import os
import random
import shutil
import struct
import subprocess
import sys
from array import array
from pathlib import Path

import pytest

HEADER_DIR = Path(__file__).resolve().parents[1] / 'src' / 'coil_deploy' / 'coil_deploy' / 'core' / 'loop'
FLAGS = ['-O2', '-fPIC', '-shared', '-ffp-contract=off', '-fno-fast-math', '-std=c99']
MINOR = sys.version_info.minor
SEED = 20260512
N_PAIRS = 200_000
N_LISTS = 20_000
INF = math.inf
NAN = math.nan
DBL_MAX = sys.float_info.max
DBL_MIN = sys.float_info.min                  # smallest normal
DBL_TRUE_MIN = 5e-324                          # smallest subnormal
MAX_SUBNORMAL = DBL_MIN - DBL_TRUE_MIN

SHIM = r'''
#include "pyfloat.h"

void shim_hypot(const double *x, const double *y, double *out, int n, int minor)
{
    for (int i = 0; i < n; i++)
        out[i] = py_hypot2(x[i], y[i], minor);
}

void shim_sum(const double *flat, const int *lens, int nlists, double *out, int minor)
{
    for (int i = 0; i < nlists; i++) {
        out[i] = py_sum(flat, lens[i], minor);
        flat += lens[i];
    }
}
'''

# Run in another interpreter: reads the pairs and lists from stdin, writes its results.
CHILD = r'''
import math, struct, sys
from array import array
data = sys.stdin.buffer.read()
npairs, nlists, nflat = struct.unpack_from('<qqq', data, 0)
off = 24
def take(code, count):
    global off
    a = array(code)
    a.frombytes(data[off:off + a.itemsize * count])
    off += a.itemsize * count
    return a
xs, ys, lens, flat = take('d', npairs), take('d', npairs), take('q', nlists), take('d', nflat)
out = array('d', map(math.hypot, xs, ys))
pos = 0
for n in lens:
    out.append(float(sum(flat[pos:pos + n].tolist())))
    pos += n
sys.stdout.buffer.write(out.tobytes())
'''


def _compiler():
    return shutil.which(os.environ.get('CC', 'cc')) or shutil.which('gcc')


def _build(tmp: Path, extra=()):
    cc = _compiler()
    if cc is None:
        pytest.skip('no C compiler (cc/gcc) on PATH')
    src = tmp / 'shim.c'
    src.write_text(SHIM)
    lib_path = tmp / 'libpyfloat_shim.so'
    done = subprocess.run([cc, *FLAGS, *extra, '-Wall', '-Werror', f'-I{HEADER_DIR}', '-o', str(lib_path),
                           str(src), '-lm'], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return lib_path


@pytest.fixture(scope='module')
def lib(tmp_path_factory):
    lib = ctypes.CDLL(str(_build(tmp_path_factory.mktemp('pyfloat'))))
    dp = ctypes.POINTER(ctypes.c_double)
    lib.shim_hypot.argtypes = [dp, dp, dp, ctypes.c_int, ctypes.c_int]
    lib.shim_hypot.restype = None
    lib.shim_sum.argtypes = [dp, ctypes.POINTER(ctypes.c_int), ctypes.c_int, dp, ctypes.c_int]
    lib.shim_sum.restype = None
    return lib


def _ptr(a: array, ctype=ctypes.c_double):
    addr, _ = a.buffer_info()
    return ctypes.cast(addr, ctypes.POINTER(ctype))


def c_hypot(lib, xs, ys, minor) -> array:
    xa, ya = array('d', xs), array('d', ys)
    out = array('d', bytes(8 * len(xa)))
    lib.shim_hypot(_ptr(xa), _ptr(ya), _ptr(out), len(xa), minor)
    return out


def c_sum(lib, lists, minor) -> array:
    flat = array('d', [v for lst in lists for v in lst] or [0.0])
    lens = array('i', [len(lst) for lst in lists])
    out = array('d', bytes(8 * len(lists)))
    lib.shim_sum(_ptr(flat), _ptr(lens, ctypes.c_int), len(lists), _ptr(out), minor)
    return out


def same(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return struct.pack('<d', a) == struct.pack('<d', b)


def differences(got, want, inputs):
    """The inputs whose results are not the same (fast path: identical bytes)."""
    got, want = array('d', got), array('d', want)
    assert len(got) == len(want) == len(inputs)
    if got.tobytes() == want.tobytes():
        return []
    return [(inp, g, w) for inp, g, w in zip(inputs, got, want) if not same(g, w)]


def _report(bad, what):
    lines = [f'{len(bad)} {what} differ; first ones (input, C, Python):']
    lines += [f'  {inp!r}: {g!r} ({g.hex()}) vs {w!r} ({w.hex()})' for inp, g, w in bad[:10]]
    return '\n'.join(lines)


# ---- inputs ------------------------------------------------------------------------------

def _rand_double(rng, lo=-1074, hi=1023):
    """A random double of random sign whose exponent is uniform in [lo, hi] (below -1022:
    subnormal)."""
    return rng.choice((-1.0, 1.0)) * math.ldexp(1.0 + rng.random(), rng.randint(lo, hi))


def _rand_bits(rng):
    return struct.unpack('<d', struct.pack('<Q', rng.getrandbits(64)))[0]


CORNERS = [0.0, -0.0, DBL_TRUE_MIN, -DBL_TRUE_MIN, 2 * DBL_TRUE_MIN, 3 * DBL_TRUE_MIN, MAX_SUBNORMAL,
           -MAX_SUBNORMAL, 1e-310, DBL_MIN, -DBL_MIN, 2 * DBL_MIN, 2.0 ** -1000, 1e-300,
           sys.float_info.epsilon, 0.5, 1.0, -1.0, 1.5, 3.0, 4.0, 5.0, 1e300, 2.0 ** 1023,
           DBL_MAX / 2, DBL_MAX, -DBL_MAX, INF, -INF, NAN, -NAN,
           struct.unpack('<d', struct.pack('<Q', 0x7FF0000000000001))[0]]       # signalling-pattern NaN


def hypot_inputs():
    rng = random.Random(SEED)
    pairs = [(x, y) for x in CORNERS for y in CORNERS]
    n_rest = N_PAIRS - len(pairs)
    for _ in range(n_rest * 9 // 20):             # independent magnitudes over the whole range
        pairs.append((_rand_double(rng), _rand_double(rng)))
    for _ in range(n_rest * 7 // 20):             # close magnitudes (both terms count)
        e = rng.randint(-1074, 1023)
        d = rng.randint(-40, 40)
        pairs.append((rng.choice((-1.0, 1.0)) * math.ldexp(1.0 + rng.random(), e),
                      rng.choice((-1.0, 1.0)) * math.ldexp(1.0 + rng.random(), min(1023, max(-1074, e + d)))))
    for _ in range(n_rest * 2 // 20):             # random bit patterns (NaN payloads, inf too)
        pairs.append((_rand_bits(rng), _rand_bits(rng)))
    while len(pairs) < N_PAIRS:                   # small integers scaled by powers of two
        k = rng.randint(-1080, 1000)
        pairs.append((math.ldexp(rng.randint(-1000, 1000), k), math.ldexp(rng.randint(-1000, 1000), k)))
    rng.shuffle(pairs)
    return pairs


SPECIAL_LISTS = [
    [], [0.0], [-0.0], [-0.0, -0.0], [0.0, -0.0], [-0.0, 0.0], [-1.0, 1.0, -0.0], [DBL_TRUE_MIN],
    [-DBL_TRUE_MIN, DBL_TRUE_MIN], [1e16, 1.0, -1e16], [1.0, 1e16, -1e16], [1e16, -1e16, 1.0],
    [1e100, 1.0, -1e100, 1e-100], [0.1] * 10, [0.1, 0.2, 0.3], [1.0, 1e-16, 1e-16],
    [INF], [-INF], [NAN], [INF, -INF], [INF, 1.0], [1.0, INF], [INF, INF], [-INF, 1e308, -1.0],
    [NAN, INF], [INF, NAN], [1.0, NAN, 2.0], [DBL_MAX, DBL_MAX], [DBL_MAX, DBL_MAX, -DBL_MAX],
    [DBL_MAX, -DBL_MAX, 1.0], [1e308, 1e308, -1e308, -1e308], [DBL_MAX, 1e292], [-DBL_MAX, -1e292, 1e292],
    [DBL_MAX, 1.0, -DBL_MAX], [2.0 ** 53, 1.0, 1.0], [2.0 ** 53, 1.0, -2.0 ** 53], [-2.0 ** 53, -1.0, 2.0 ** 53],
    [1e-308, 1e-308, -1e-308], [MAX_SUBNORMAL, DBL_TRUE_MIN, -DBL_MIN],
]


def sum_inputs():
    rng = random.Random(SEED + 1)
    specials = (INF, -INF, NAN)
    lists = [list(lst) for lst in SPECIAL_LISTS]
    while len(lists) < N_LISTS:
        n = rng.randint(0, 40)
        kind = rng.randrange(5)
        if kind == 0:           # moderate magnitudes
            lst = [_rand_double(rng, -60, 60) for _ in range(n)]
        elif kind == 1:         # whole range, overflow to inf included
            lst = [_rand_double(rng) for _ in range(n)]
        elif kind == 2:         # big terms that cancel, small ones that would be lost
            half = [_rand_double(rng, 30, 80) for _ in range(n // 3)]
            lst = half + [-v for v in half] + [_rand_double(rng, -20, 5) for _ in range(n - 2 * len(half))]
            rng.shuffle(lst)
        elif kind == 3:         # the [1e16, 1.0, -1e16] pattern, scaled and mixed
            s = math.ldexp(1.0, rng.randint(-900, 900))
            lst = []
            while len(lst) + 3 <= n:
                big = rng.choice((1e16, 2.0 ** 53, 1e20, 3e17)) * rng.choice((-1.0, 1.0))
                lst += [big * s, rng.choice((1.0, -1.0, 0.5, 3.0, 1e-3)) * s, -big * s]
            lst += [rng.choice((-1.0, 1.0)) * s] * (n - len(lst))
        else:                   # near-equal values, small integers, signed zeros
            lst = [rng.choice((0.0, -0.0, 1.0, -1.0, 0.1, -0.1, 1.0 + 2.0 ** -52, rng.randint(-5, 5) * 0.25))
                   for _ in range(n)]
        if lst and rng.random() < 0.05:
            lst.insert(rng.randrange(len(lst) + 1), rng.choice(specials))
        lists.append(lst)
    return lists


@pytest.fixture(scope='module')
def pairs():
    return hypot_inputs()


@pytest.fixture(scope='module')
def lists():
    return sum_inputs()


def _py_hypot(pairs):
    return array('d', (math.hypot(x, y) for x, y in pairs))


def _py_sum(lists):
    return array('d', (float(sum(lst)) for lst in lists))


# ---- the running interpreter ---------------------------------------------------------------

def test_hypot_corner_cases(lib):
    pairs = [(x, y) for x in CORNERS for y in CORNERS]
    got = c_hypot(lib, [x for x, _ in pairs], [y for _, y in pairs], MINOR)
    bad = differences(got, _py_hypot(pairs), pairs)
    assert not bad, _report(bad, 'hypot corner cases')
    # the rules these follow, spelled out: inf beats nan, nan beats finite, zeros are +0.0
    h = dict(zip(pairs, got))
    assert h[(NAN, -INF)] == INF and h[(-INF, NAN)] == INF
    assert math.isnan(h[(NAN, 1.0)]) and math.isnan(h[(0.0, NAN)])
    assert struct.pack('<d', h[(-0.0, -0.0)]) == struct.pack('<d', 0.0)
    assert h[(DBL_MAX, DBL_MAX)] == INF and h[(3.0, 4.0)] == 5.0


def test_hypot_random_pairs(lib, pairs):
    assert len(pairs) == N_PAIRS
    got = c_hypot(lib, [x for x, _ in pairs], [y for _, y in pairs], MINOR)
    bad = differences(got, _py_hypot(pairs), pairs)
    assert not bad, _report(bad, f'of {len(pairs)} hypot pairs')


def test_sum_special_lists(lib):
    got = c_sum(lib, SPECIAL_LISTS, MINOR)
    bad = differences(got, _py_sum(SPECIAL_LISTS), SPECIAL_LISTS)
    assert not bad, _report(bad, 'special sum lists')


def test_sum_random_lists(lib, lists):
    assert len(lists) == N_LISTS
    got = c_sum(lib, lists, MINOR)
    bad = differences(got, _py_sum(lists), lists)
    assert not bad, _report(bad, f'of {len(lists)} sum lists')


def test_wrong_minor_is_caught(lib, pairs):
    """The comparison can fail: the shim told the other side of the 3.11/3.12 change
    disagrees with this interpreter.

    On [1e16, 1.0, -1e16], 3.11's left-to-right sum loses the 1.0 (1e16 + 1.0 rounds
    back to 1e16, whose ulp is 2) and returns 0.0, while 3.12+'s Neumaier sum keeps it in
    the compensation term and returns 1.0. The assertion is made only because the two
    algorithms do differ on this list, which the first assert checks."""
    vals = [1e16, 1.0, -1e16]
    other = 12 if MINOR <= 11 else 11
    by_minor = {m: c_sum(lib, [vals], m)[0] for m in (11, 12)}
    assert (by_minor[11], by_minor[12]) == (0.0, 1.0)     # the versions differ here
    real = float(sum(vals))
    assert same(c_sum(lib, [vals], MINOR)[0], real)
    wrong = c_sum(lib, [vals], other)[0]
    assert not same(wrong, real), f'minor {other} gave {wrong!r}, the interpreter {real!r}'


def test_wrong_minor_is_caught_by_hypot(lib):
    """The same for hypot, on subnormals: 3.11 divides them by max (and rounds there),
    3.12+ scales them up by 1/DBL_MIN exactly and recurses. This pair is one of the 3 of the
    200,000 random pairs whose results differ (by 1 ulp) between the two; checked against
    real 3.10.13, 3.11.7, 3.12.1 and 3.13.0 interpreters."""
    x, y = -3.634214871438764e-309, 9.72383351251926e-310
    by_minor = {m: c_hypot(lib, [x], [y], m)[0] for m in (11, 12)}
    assert (by_minor[11].hex(), by_minor[12].hex()) == ('0x0.2b48874c404e5p-1022', '0x0.2b48874c404e6p-1022')
    real = math.hypot(x, y)
    assert same(by_minor[12 if MINOR >= 12 else 11], real)
    assert not same(by_minor[11 if MINOR >= 12 else 12], real)


def test_unreliable_fma_variant_compiles(tmp_path):
    """The PYFLOAT_UNRELIABLE_FMA branch (CPython's UNRELIABLE_FMA build, Dekker's
    splitting instead of fma()) is valid C99 under the kernel flags. Its results are not
    checked: no interpreter here is built that way."""
    assert _build(tmp_path, ['-DPYFLOAT_UNRELIABLE_FMA']).exists()


# ---- other interpreters on this machine, if any -------------------------------------------

def _interpreter(minor):
    """A working CPython 3.<minor> on this machine, or None."""
    root = os.environ.get('PYENV_ROOT') or os.path.expanduser('~/.pyenv')
    candidates = [shutil.which(f'python3.{minor}')]
    candidates += sorted(glob.glob(os.path.join(root, 'versions', f'3.{minor}.*', 'bin', f'python3.{minor}')))
    for exe in filter(None, candidates):
        try:
            done = subprocess.run([exe, '-I', '-c', 'import sys, platform; '
                                   'print(sys.version_info[:2], platform.python_implementation())'],
                                  capture_output=True, text=True, timeout=30)
        except (OSError, subprocess.SubprocessError):
            continue
        if done.returncode == 0 and done.stdout.strip() == f"(3, {minor}) CPython":
            return exe
    return None


@pytest.mark.parametrize('minor', [m for m in (10, 11, 12, 13) if m != MINOR])
def test_other_interpreter_versions(lib, pairs, lists, minor):
    exe = _interpreter(minor)
    if exe is None:
        pytest.skip(f'no CPython 3.{minor} on this machine')
    flat = array('d', [v for lst in lists for v in lst])
    payload = (struct.pack('<qqq', len(pairs), len(lists), len(flat))
               + array('d', [x for x, _ in pairs]).tobytes() + array('d', [y for _, y in pairs]).tobytes()
               + array('q', [len(lst) for lst in lists]).tobytes() + flat.tobytes())
    done = subprocess.run([exe, '-I', '-c', CHILD], input=payload, capture_output=True, timeout=120)
    assert done.returncode == 0, done.stderr.decode(errors='replace')
    theirs = array('d')
    theirs.frombytes(done.stdout)
    assert len(theirs) == len(pairs) + len(lists)
    got_h = c_hypot(lib, [x for x, _ in pairs], [y for _, y in pairs], minor)
    bad = differences(got_h, theirs[:len(pairs)], pairs)
    assert not bad, _report(bad, f'hypot pairs against {exe}')
    got_s = c_sum(lib, lists, minor)
    bad = differences(got_s, theirs[len(pairs):], lists)
    assert not bad, _report(bad, f'sum lists against {exe}')
