"""rclpy's logger finds each call's caller with inspect.getframeinfo, which maps every
loaded module to its source file the first time, and again for each module imported
since: measured 475 ms (1038 modules, 9004 lstat calls, cProfile) inside the supervisor's
first /safety/status callback, the writer-identity activation's log line. In realtime
that held the supervisor's FBG callbacks back for 0.1-0.55 s at the start of the run and
broke R4-A on sensor_stale (3 of 3 runs without RT priority). Warmed here once a node is
active and before the spin starts, so that a log line in a callback costs what it
costs warm (about 0.5 ms here).
"""

from __future__ import annotations

import inspect
import time

# a file name no module has: inspect.getmodule then walks sys.modules, filling its
# file -> module cache for every module it has not mapped yet
_UNMAPPED = '<coil_deploy: warm the caller lookup>'


def warm_caller_lookup() -> float:
    """Map every module loaded so far (inspect's cache); seconds it took."""
    t0 = time.perf_counter()
    inspect.getmodule(None, _UNMAPPED)
    return time.perf_counter() - t0
