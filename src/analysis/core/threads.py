"""Thread control for the numerical kernels."""

from __future__ import annotations

import contextlib

__all__ = ["blas_one_thread"]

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
