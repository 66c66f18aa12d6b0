"""The scaled forward and backward passes of :mod:`~analysis.hmm.backends.numba_backend`, written
for the parallel topology of §3.1 (:class:`~analysis.hmm.topology.ParallelTopology`).

The numba backend's general passes read a state's incoming (forward) or outgoing (backward) edges
through an index list, one edge at a time: ~20 CPU cycles per state and frame on Λ_g
(measured with ``bench/bench_stage1.py``'s fits), and no loop the compiler can vectorise. The parallel
topology has only three kinds of edge: every state's self-loop, the advance from state k − 1 to
k inside a branch, and the M² re-entries from each branch's last state to each branch's first
state. Here each kind is one loop over plain arrays:

* forward, per frame: ``p = prev · a_self`` over all states, ``p[k] += prev[k − 1] · a_in[k]``
  (``a_in`` = 0 at first states), then each first state adds its M re-entries in order; the
  emissions' row shift and exponential are taken in the same loop, and only where the predicted
  mass is kept (:func:`forward_parallel`);
* backward, per frame: ``w_self = a_self · u``, ``w_adv[k] = a_out[k] · u[k + 1]`` (``a_out`` = 0
  at last states) and their ξ, then each last state adds its M re-entries.

**The same bits as the general passes.** Each sum adds the same terms in the same order as the
general pass (which sums in the edge list's order: self-loop, then advance or re-entries by
branch); the terms these loops add and the general pass does not are exact zeros (an advance
into a first state, or out of a last one, has weight 0 here and the masses it multiplies are
finite and ≥ 0), and x + 0 = x. Skipping a state with α̂ = 0 (the general backward pass does)
changes nothing either: its ξ terms are 0 · w = 0. ``tests/test_hmm_numba.py`` checks that both
passes give identical log-likelihoods, γ and ξ on random parallel models and on the Stage-I fits.

:func:`parallel_shape` tells whether an edge list is exactly the topology's (the callers pass
plain edge lists, the backend interface); any other graph takes the general passes.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from analysis.hmm.backends.kernels import (TINY, close_frame, end_mass, exact_shift_frame, last_posterior,
                                          mass_ratios)
from analysis.hmm.topology import ParallelTopology

__all__ = ["parallel_shape", "parallel_weights", "forward_parallel", "backward_parallel"]

_TINY = TINY  # as numba_backend: masses, terms and posteriors at or below it are dropped
_SAFE = 1e-200  # as numba_backend: below this scale sum, the frame is redone with the exact shift
_EXP_FLOOR = -700.0  # as numba_backend: shifted logs below it change nothing


def parallel_shape(src: np.ndarray, dst: np.ndarray, n_total: int) -> tuple[int, int] | None:
    """``(M, N)`` when ``src → dst`` is exactly :class:`ParallelTopology` (M, N)'s edge list, in its
    order, over ``n_total`` = M·N states; None for any other graph."""
    E, K = src.shape[0], int(n_total)
    # E = 2K − M + M²: M is the positive root of M² − M + (2K − E) = 0
    disc = 1 + 4 * (E - 2 * K)
    if K < 1 or disc < 1:
        return None
    r = int(round(disc ** 0.5))
    if r * r != disc or (1 + r) % 2:
        return None
    M = (1 + r) // 2
    if M < 1 or K % M:
        return None
    s, d = ParallelTopology(M, K // M).edges
    if not (np.array_equal(src, s) and np.array_equal(dst, d)):
        return None
    return M, K // M


def parallel_weights(a: np.ndarray, M: int, N: int):
    """``(a_self (K,), a_in (K,), a_out (K,), a_re (M·M,))`` from the topology's edge weights ``a``
    (E,): ``a_in[k]`` the advance into k (0 at first states), ``a_out[k]`` the advance out of k
    (0 at last states), ``a_re[m·M + m′]`` the re-entry from branch m's last state to m′'s first."""
    K = M * N
    a_self = np.ascontiguousarray(a[:K])
    adv = a[K:2 * K - M]
    is_last = np.zeros(K, dtype=bool)
    is_last[np.arange(M) * N + N - 1] = True
    a_out = np.zeros(K)
    a_out[~is_last] = adv
    a_in = np.zeros(K)
    a_in[np.flatnonzero(~is_last) + 1] = adv
    return a_self, a_in, a_out, np.ascontiguousarray(a[2 * K - M:])


@njit(cache=True, nogil=True)
def forward_parallel(log_b, M, N, a_self, a_in, a_re, start, end, alpha, pred):
    """:func:`~analysis.hmm.backends.numba_backend._forward` for the parallel topology, with the
    emissions' shift and exponential inside: returns (status, frame, log_lik, z); status 0 = ok,
    1 = zero probability, 2 = a NaN or +inf in ``log_b`` at ``frame``. The edge weights come as
    :func:`parallel_weights` gives them; ``alpha`` (T, K) receives α̂ (its contents on entry do not
    matter), ``pred`` (T, K) the predicted masses (it may be ``log_b`` itself: row t is written
    once frame t is done).

    Per frame: the row maximum ``c_t`` of ``log_b`` (as :func:`numba_backend._shift_rows`), the
    predicted masses, then ``b̂_t(k) = exp(max(log_b_t(k) − c_t, −700))`` only where the
    predicted mass is kept (> 1e-300): elsewhere the term ``pred · b̂`` is 0 whatever b̂ is. numba's
    ``np.exp`` is the C library's, as in the general pass (:func:`numba_backend._shift_rows`), so
    the terms are the general pass's, bit for bit, on any CPU; on Λ_g about 40 % of the
    exponentials are skipped, and the pass over (T, K) memory that wrote the exponentials is gone."""
    T, K = log_b.shape
    log_lik = 0.0
    v = np.empty(K)
    p = np.empty(K)
    for t in range(T):
        at = alpha[t]
        lb = log_b[t]
        mx = -np.inf
        for k in range(K):
            x = lb[k]
            if x != x or x == np.inf:
                return 2, t, 0.0, 0.0
            mx = max(mx, x)
        c = mx if mx > -np.inf else 0.0
        if t == 0:
            for k in range(K):
                p[k] = start[k]
        else:
            prev = alpha[t - 1]
            for k in range(K):
                p[k] = prev[k] * a_self[k]
            for k in range(1, K):
                p[k] += prev[k - 1] * a_in[k]
            for mt in range(M):
                k = mt * N
                acc = p[k]
                for mf in range(M):
                    acc += prev[mf * N + N - 1] * a_re[mf * M + mt]
                p[k] = acc
        s = 0.0
        for k in range(K):
            y = 0.0
            if p[k] > _TINY:
                y = p[k] * np.exp(max(lb[k] - c, _EXP_FLOOR))
                if y <= _TINY:
                    y = 0.0
            else:
                p[k] = 0.0
            at[k] = y
            s += y
        if s < _SAFE:  # the general pass's slow path (numba_backend)
            c, s = exact_shift_frame(p, lb, at, v)
            if not (c > -np.inf):
                return 1, t, 0.0, 0.0
        log_lik += c + np.log(s)
        close_frame(at, pred[t], p, s)
    z = end_mass(alpha[T - 1], end)
    if not (z > 0.0):
        return 1, T, 0.0, 0.0
    log_lik += np.log(z)
    return 0, -1, log_lik, z


@njit(cache=True, nogil=True)
def backward_parallel(M, N, a_self, a_out, a_re, end, z, alpha, pred):
    """:func:`~analysis.hmm.backends.numba_backend._backward` for the parallel topology: γ over α̂
    in ``alpha``; returns ξ (E,) in the topology's edge order (self-loops, advances, re-entries)."""
    T, K = alpha.shape
    xi_self = np.zeros(K)
    xi_out = np.zeros(K)
    xi_re = np.zeros(M * M)
    u = np.zeros(K + 1)  # u[K] = 0: the advance out of the last state, weight 0
    b = np.empty(K)
    gamma = alpha
    last_posterior(alpha, end, z)
    for t in range(T - 2, -1, -1):
        mass_ratios(gamma[t + 1], pred[t + 1], u)
        at = alpha[t]
        for i in range(K):
            ai = at[i]
            ws = a_self[i] * u[i]
            wa = a_out[i] * u[i + 1]
            b[i] = ws + wa
            xi_self[i] += ai * ws
            xi_out[i] += ai * wa
        for mf in range(M):
            i = mf * N + N - 1
            ai = at[i]
            acc = b[i]
            for mt in range(M):
                w = a_re[mf * M + mt] * u[mt * N]
                acc += w
                xi_re[mf * M + mt] += ai * w
            b[i] = acc
        for i in range(K):
            g = at[i] * b[i]
            at[i] = g if g > _TINY else 0.0
    xi = np.empty(2 * K - M + M * M)
    xi[:K] = xi_self
    j = K
    for i in range(K):
        if i % N != N - 1:
            xi[j] = xi_out[i]
            j += 1
    xi[j:] = xi_re
    return xi
