"""Scalar numba kernels shared by the backends and the models (one copy of each).

:func:`logaddexp` is the log-domain sum of the exact forward–backward fallback
(:mod:`analysis.hmm.backends.numba_backend`) and of the exact branch sampler of
:class:`analysis.hmm.parallel.ParallelHMM` (:mod:`analysis.hmm.sampling`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["logaddexp"]


@njit(cache=True, nogil=True)
def logaddexp(a, b):
    """log(e^a + e^b) of two float64 scalars, exact at ``-inf`` (either argument may be ``-inf``)."""
    if a == -np.inf:
        return b
    if b == -np.inf:
        return a
    hi = max(a, b)
    return hi + np.log1p(np.exp(min(a, b) - hi))
