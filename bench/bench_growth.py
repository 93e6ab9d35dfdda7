"""Benchmark of Algorithm 2: a 1000-segment coil in the scenario's conical sac.

Run as ``python bench/bench_growth.py``; prints the result of :func:`bench_growth` as JSON.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

try:
    from coil_deploy.core.growth.aneurysm_mesh import conical_sac
except ImportError:  # run from a source checkout without installing the package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "coil_deploy"))
    from coil_deploy.core.growth.aneurysm_mesh import conical_sac

from coil_deploy.core.growth.geometric import conical_sac_profile

N_SEGMENTS = 1000
N_RUNS = 3


def bench_growth():
    """Time Algorithm 2 on the conical sac mesh (default resolution, about 3300 faces).

    Returns
    -------
    dict
        ``growth_alg2_ms_per_segment`` (median of 3 runs), ``growth_alg2_segments`` and
        ``growth_alg2_faces``.
    """
    mesh = conical_sac()  # built once: the timing is of the trajectory, not the mesh
    durations = []
    for _ in range(N_RUNS):
        start = time.perf_counter()
        profile = conical_sac_profile(mesh, n_coil=N_SEGMENTS)
        durations.append(time.perf_counter() - start)
    if profile.trajectory.n_coil != N_SEGMENTS:
        raise RuntimeError("benchmark coil has the wrong number of segments")
    return {
        "growth_alg2_ms_per_segment": 1e3 * statistics.median(durations) / N_SEGMENTS,
        "growth_alg2_segments": N_SEGMENTS,
        "growth_alg2_faces": int(mesh.n_faces),
    }


if __name__ == "__main__":
    print(json.dumps(bench_growth(), indent=2))
