"""Scalar numba kernels shared by the backends and the models (one copy of each).

:func:`logaddexp` is the log-domain sum of the exact forward–backward fallback
(:mod:`analysis.hmm.backends.numba_backend`) and of the exact branch sampler of
:class:`analysis.hmm.parallel.ParallelHMM` (:mod:`analysis.hmm.sampling`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["logaddexp", "exact_shift_frame", "close_frame", "end_mass", "last_posterior", "mass_ratios"]

#: masses, terms and posteriors at or below this are dropped by the scaled passes (no subnormals)
TINY = 1e-300


@njit(cache=True, nogil=True)
def logaddexp(a, b):
    """log(e^a + e^b) of two float64 scalars, exact at ``-inf`` (either argument may be ``-inf``)."""
    if a == -np.inf:
        return b
    if b == -np.inf:
        return a
    hi = max(a, b)
    return hi + np.log1p(np.exp(min(a, b) - hi))


# ---- the scaled forward passes' per-frame pieces (numba_backend's general pass and the parallel
# topology's pass in parallel_passes share them)

@njit(cache=True, nogil=True)
def exact_shift_frame(p, lb, at, v):
    """A forward pass's slow path for one frame: the kept predicted masses ``p`` sit on states
    that fit the frame badly, so the terms are redone with the shift ``c = max_k [log p_k + lb_k]``
    (the largest term is exactly 1) and written into ``at``; ``v`` is scratch. Returns (c, s), s the
    terms' sum; c = −inf when no kept mass sits on a state that can emit the frame."""
    K = p.shape[0]
    c = -np.inf
    for k in range(K):
        if p[k] > 0.0 and lb[k] > -np.inf:
            v[k] = np.log(p[k]) + lb[k]
            if v[k] > c:
                c = v[k]
        else:
            v[k] = -np.inf
    if not (c > -np.inf):
        return c, 0.0
    s = 0.0
    for k in range(K):
        y = np.exp(v[k] - c) if v[k] > -np.inf else 0.0
        if y <= TINY:
            y = 0.0
        at[k] = y
        s += y
    return c, s


@njit(cache=True, nogil=True)
def close_frame(at, pt, p, s):
    """End of a forward frame: the terms ``at`` normalised by their sum ``s`` (α̂_t), then the
    predicted masses ``p`` stored in ``pt`` (last: ``pt`` may be the frame's row of log_b)."""
    inv = 1.0 / s
    for k in range(at.shape[0]):
        at[k] *= inv
    for k in range(pt.shape[0]):
        pt[k] = p[k]


@njit(cache=True, nogil=True)
def end_mass(alpha_last, end):
    """Σ_k α̂_T(k) end(k): the end weights' share of the last frame's filtered mass."""
    z = 0.0
    for k in range(alpha_last.shape[0]):
        z += alpha_last[k] * end[k]
    return z


# ---- and the backward passes' (the same two modules)

@njit(cache=True, nogil=True)
def last_posterior(alpha, end, z):
    """γ_T = α̂_T · end / z, over α̂_T in the last row of ``alpha`` (the backward pass's start)."""
    T, K = alpha.shape
    for k in range(K):
        alpha[T - 1, k] = alpha[T - 1, k] * (end[k] / z)


@njit(cache=True, nogil=True)
def mass_ratios(gn, pn, u):
    """``u[k] = γ_{t+1}(k) / pred_{t+1}(k)`` (0 where the predicted mass was dropped), for the
    states of ``gn``; entries of ``u`` past them are left as they are."""
    for k in range(gn.shape[0]):
        u[k] = gn[k] / pn[k] if pn[k] > 0.0 else 0.0
