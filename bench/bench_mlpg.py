"""MLPG speed (§4's smooth trajectory, :func:`analysis.synthesis.mlpg.mlpg`): 15 000 frames (over
8 minutes at 30 fps) of 6-D means with full covariances, median of ``--repeats`` calls after a
warm-up. Target < 50 ms (the timing that was a timed test before; house rule: speed is checked
here, not in the suite).

    python bench/bench_mlpg.py [--repeats 5] [--frames 15000]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import cpu_model  # noqa: E402

from analysis.synthesis.mlpg import mlpg  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--frames", type=int, default=15_000)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    T = args.frames
    mu = rng.normal(size=(T, 6))
    a = rng.normal(size=(T, 6, 6))
    cov = a @ np.swapaxes(a, 1, 2) + 0.5 * np.eye(6)
    mlpg(mu, cov)  # warm-up: numba's cached kernels load
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        mlpg(mu, cov)
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs ({cpu_model()}), Python "
          f"{platform.python_version()}; 1-min load {os.getloadavg()[0]:.1f}")
    print(f"mlpg, {T} frames, 6-D full covariance: median {1e3 * med:.1f} ms of {args.repeats} "
          f"({', '.join(f'{1e3 * t:.1f}' for t in times)} ms); target < 50 ms: "
          f"{'met' if med < 0.05 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
