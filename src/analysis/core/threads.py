"""Thread control for the numerical kernels."""

from __future__ import annotations

import contextlib
import math
import os
from pathlib import Path

__all__ = ["blas_one_thread", "available_cpus", "cgroup_cpus"]

_BLAS = []  # lazily: [threadpoolctl controller] or [None] when threadpoolctl is not installed


def blas_one_thread():
    """Context in which BLAS runs on the calling thread only (threadpoolctl; a no-op without it).

    Choice: the HMM M-step's products and the scikit-learn fits of the step-iii variants run
    single-threaded. Multi-threaded OpenBLAS leaves its worker threads spinning for a while after
    each call, and on a small machine they then compete with the E-step's own threads and with
    every other process (measured on 2 cores: EM iterations ~25 % slower; the variants'
    cross-validated fits took 14× more CPU time); one thread loses ~1 ms on these small products.
    """
    if not _BLAS:
        try:
            from threadpoolctl import ThreadpoolController
            _BLAS.append(ThreadpoolController())
        except ImportError:  # pragma: no cover - optional
            _BLAS.append(None)
    return contextlib.nullcontext() if _BLAS[0] is None else _BLAS[0].limit(limits=1, user_api="blas")


def cgroup_cpus(root: str | os.PathLike = "/sys/fs/cgroup") -> float | None:
    """The cgroup's CPU limit in CPUs (v2 ``cpu.max``, v1 ``cpu/cpu.cfs_quota_us`` over
    ``cpu.cfs_period_us``) under ``root``; None when unlimited or unknown."""
    root = Path(root)
    try:
        quota, period = (root / "cpu.max").read_text().split()[:2]
    except (OSError, ValueError):
        try:
            quota = (root / "cpu" / "cpu.cfs_quota_us").read_text().strip()
            period = (root / "cpu" / "cpu.cfs_period_us").read_text().strip()
        except OSError:
            return None
    if quota in ("max", "-1"):
        return None
    try:
        return int(quota) / int(period) if int(period) > 0 and int(quota) > 0 else None
    except ValueError:
        return None


def available_cpus() -> int:
    """CPUs this process may actually use: the least of ``os.cpu_count()``, the CPU affinity mask
    and the cgroup CPU quota (rounded up), at least 1.

    Choice: the default thread count of the HMM E-step and the default number of sweep workers.
    ``os.cpu_count()`` alone counts the host's CPUs: in a container limited to 2 CPUs by a quota
    on a 64-core host it says 64, and 64 busy threads then share 2 CPUs (each time slice ends in
    the middle of someone's work, and the spinning BLAS threads make it worse).
    """
    n = os.cpu_count() or 1
    if hasattr(os, "sched_getaffinity"):
        try:
            n = min(n, len(os.sched_getaffinity(0)))
        except OSError:  # pragma: no cover
            pass
    q = cgroup_cpus()
    if q is not None:
        n = min(n, math.ceil(q))
    return max(1, n)
