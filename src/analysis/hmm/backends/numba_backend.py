"""Default CPU backend: scaled float64 forward–backward and log-domain Viterbi over an edge list.

Both recursions touch every non-zero transition once per frame, so one pass costs O(T·E) with E the
number of edges (for the parallel HMM of §3.1, E = 2K − M + M² instead of K²). See
:mod:`analysis.hmm.backends` for the interface.

Numerical scheme (forward–backward)
-----------------------------------
The forward pass keeps, per frame t, the *predicted* mass ``pred_t(k) = Σ_e α̂_{t−1}(src_e) a_e``
(``pred_1 = start``) and the normalised filtered state ``α̂_t(k) ∝ pred_t(k) · b_t(k)``. Emissions
are exponentiated once, vectorised, after the per-frame max-subtraction ``b̂_t = exp(log_b_t − max_k
log_b_t)``. When that leaves the frame's scale ``s_t = Σ_k pred_t(k) b̂_t(k)`` below 1e-200 (the
predicted mass sits on states that fit the frame thousands of nats worse than an unreachable one),
the frame is redone exactly with the shift ``c_t = max_k [log pred_t(k) + log b_t(k)]``, so the
largest term is 1 and nothing underflows. ``log P(X) = Σ_t (c_t + log s_t) + log Σ_k α̂_T(k) end(k)``.

The backward pass needs no further exponentials: with ``u_{t+1}(j) = γ_{t+1}(j) / pred_{t+1}(j)``
(which equals ``b̂_{t+1}(j) β̂_{t+1}(j) / s_{t+1}`` of the textbook scaled recursion),
``β̂_t(i) = Σ_j a_ij u_{t+1}(j)``, ``γ_t = α̂_t β̂_t`` and ``ξ_t(e) = α̂_t(src) a_e u_{t+1}(dst)``.

Choice: predicted masses below ``1e-300`` (relative to the frame's total) are set to zero, i.e.
paths whose posterior weight is below 1e-300 are dropped; this keeps ``u`` finite.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ...errors import ModelError

__all__ = ["forward_backward", "viterbi"]

_TINY = 1e-300
_SAFE = 1e-200  # below this scale sum, the fast per-frame shift is redone exactly


@njit(cache=True, nogil=True)
def _forward_backward(log_b, b_hat, rowmax, src, dst, a, start, end):
    """Return (status, fail_frame, log_lik, gamma, xi); status 0 = ok, 1 = zero probability."""
    T, K = log_b.shape
    E = src.shape[0]
    alpha = np.zeros((T, K))
    pred = np.zeros((T, K))
    gamma = np.zeros((T, K))
    xi = np.zeros(E)
    log_lik = 0.0
    v = np.empty(K)
    for t in range(T):
        p = pred[t]
        if t == 0:
            for k in range(K):
                p[k] = start[k]
        else:
            prev = alpha[t - 1]
            for e in range(E):
                p[dst[e]] += prev[src[e]] * a[e]
        # fast path: b_hat = exp(log_b − rowmax) was precomputed (vectorised) outside the loop
        s = 0.0
        at = alpha[t]
        for k in range(K):
            if p[k] > _TINY:
                at[k] = p[k] * b_hat[t, k]
                s += at[k]
            else:
                p[k] = 0.0
        c = rowmax[t]
        if s < _SAFE:
            # slow path: the mass sits on states that fit the frame badly; shift by
            # max_k [log pred + log b] so the largest term is exactly 1
            c = -np.inf
            for k in range(K):
                if p[k] > 0.0 and log_b[t, k] > -np.inf:
                    v[k] = np.log(p[k]) + log_b[t, k]
                    if v[k] > c:
                        c = v[k]
                else:
                    v[k] = -np.inf
            if not (c > -np.inf):
                return 1, t, 0.0, gamma, xi
            s = 0.0
            for k in range(K):
                at[k] = np.exp(v[k] - c) if v[k] > -np.inf else 0.0
                s += at[k]
        inv = 1.0 / s
        for k in range(K):
            at[k] *= inv
        log_lik += c + np.log(s)
    z = 0.0
    for k in range(K):
        z += alpha[T - 1, k] * end[k]
    if not (z > 0.0):
        return 1, T, 0.0, gamma, xi
    log_lik += np.log(z)
    # backward: beta_{T-1} = end / z
    beta = np.empty(K)
    u = np.zeros(K)
    for k in range(K):
        beta[k] = end[k] / z
        gamma[T - 1, k] = alpha[T - 1, k] * beta[k]
    for t in range(T - 2, -1, -1):
        pn = pred[t + 1]
        gn = gamma[t + 1]
        for k in range(K):
            u[k] = gn[k] / pn[k] if pn[k] > 0.0 else 0.0
            beta[k] = 0.0
        at = alpha[t]
        for e in range(E):
            w = a[e] * u[dst[e]]
            beta[src[e]] += w
            xi[e] += at[src[e]] * w
        for k in range(K):
            gamma[t, k] = at[k] * beta[k]
    return 0, -1, log_lik, gamma, xi


@njit(cache=True)
def _viterbi(log_b, src, dst, log_a, log_start, log_end):
    T, K = log_b.shape
    E = src.shape[0]
    back = np.full((T, K), -1, dtype=np.int64)
    delta = np.empty(K)
    new = np.empty(K)
    for k in range(K):
        delta[k] = log_start[k] + log_b[0, k]
    for t in range(1, T):
        for k in range(K):
            new[k] = -np.inf
        for e in range(E):
            cand = delta[src[e]] + log_a[e]
            if cand > new[dst[e]]:
                new[dst[e]] = cand
                back[t, dst[e]] = src[e]
        for k in range(K):
            delta[k] = new[k] + log_b[t, k]
    best = -np.inf
    arg = -1
    for k in range(K):
        val = delta[k] + log_end[k]
        if val > best:
            best = val
            arg = k
    path = np.empty(T, dtype=np.int64)
    if arg < 0:
        return best, path, 1
    path[T - 1] = arg
    for t in range(T - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return best, path, 0


@njit(cache=True, nogil=True)
def _row_shift(log_b):
    """One pass over log_b: (shift (T,), bad); shift_t = max_k log_b[t, k], or 0 where that is −inf;
    bad = any NaN or +inf."""
    T, K = log_b.shape
    shift = np.empty(T)
    bad = False
    for t in range(T):
        mx = -np.inf
        for k in range(K):
            v = log_b[t, k]
            if v > mx:
                mx = v
            elif not (v <= mx):  # NaN
                bad = True
        if mx == np.inf:
            bad = True
        shift[t] = mx if mx > -np.inf else 0.0
    return shift, bad


def _check(log_b, src, dst, log_a, log_start, log_end):
    log_b = np.ascontiguousarray(log_b, dtype=np.float64)
    if log_b.ndim != 2 or log_b.shape[0] < 1:
        raise ModelError(f"log_b must have shape (T >= 1, K), got {log_b.shape}")
    K = log_b.shape[1]
    src = np.ascontiguousarray(src, dtype=np.int64)
    dst = np.ascontiguousarray(dst, dtype=np.int64)
    log_a = np.ascontiguousarray(log_a, dtype=np.float64)
    log_start = np.ascontiguousarray(log_start, dtype=np.float64)
    log_end = np.ascontiguousarray(log_end, dtype=np.float64)
    if not (src.shape == dst.shape == log_a.shape) or src.ndim != 1:
        raise ModelError(
            f"src, dst and log_a must be 1-D of equal length, got {src.shape}, {dst.shape}, {log_a.shape}"
        )
    if src.size and (src.min() < 0 or dst.min() < 0 or src.max() >= K or dst.max() >= K):
        raise ModelError(f"edge list names states outside 0..{K - 1}")
    if log_start.shape != (K,) or log_end.shape != (K,):
        raise ModelError(f"log_start and log_end must have shape ({K},), got {log_start.shape}, {log_end.shape}")
    return log_b, src, dst, log_a, log_start, log_end


def forward_backward(log_b, src, dst, log_a, log_start, log_end):
    """Posterior state occupancies and expected edge counts of one sequence.

    Parameters
    ----------
    log_b : ndarray, shape (T, K)
        log P(x_t | state k).
    src, dst : ndarray, shape (E,), int
        Non-zero transitions src[e] → dst[e].
    log_a : ndarray, shape (E,)
        Their log probabilities.
    log_start, log_end : ndarray, shape (K,)
        Log start probabilities and log end weights (``-inf`` where impossible).

    Returns
    -------
    log_lik : float
        log Σ_paths P(path, X), start and end weights included.
    gamma : ndarray, shape (T, K)
        Posterior P(s_t = k | X).
    xi : ndarray, shape (E,)
        Σ_t P(s_t = src[e], s_{t+1} = dst[e] | X).

    Raises
    ------
    ModelError
        If no state path has non-zero probability (e.g. the sequence is shorter than the shortest
        path from a start state to an end state).
    """
    log_b, src, dst, log_a, log_start, log_end = _check(log_b, src, dst, log_a, log_start, log_end)
    shift, bad = _row_shift(log_b)
    if bad:
        raise ModelError("log_b contains NaN or +inf: check the emission model's parameters")
    with np.errstate(over="ignore", under="ignore"):
        a, start, end = np.exp(log_a), np.exp(log_start), np.exp(log_end)
        b_hat = np.subtract(log_b, shift[:, None])
        np.exp(b_hat, out=b_hat)  # rows that are all −inf give 0: the slow path then reports them
    status, frame, log_lik, gamma, xi = _forward_backward(log_b, b_hat, shift, src, dst, a, start, end)
    if status:
        where = "at the end (no end state reachable)" if frame == log_b.shape[0] else f"at frame {frame}"
        raise ModelError(
            f"the sequence of {log_b.shape[0]} frames has zero probability under the model ({where}): "
            "it may be shorter than the shortest path through the topology, or emissions are impossible"
        )
    return float(log_lik), gamma, xi


def viterbi(log_b, src, dst, log_a, log_start, log_end):
    """Most probable state path of one sequence (eq. 4), in the log domain with back-pointers.

    Parameters are those of :func:`forward_backward`.

    Returns
    -------
    log_prob : float
        log P(best path, X), start and end weights included.
    path : ndarray, shape (T,), int64
        The best state path. Ties go to the lowest state index at the end and to the earliest edge
        of the edge list along the way.
    """
    log_b, src, dst, log_a, log_start, log_end = _check(log_b, src, dst, log_a, log_start, log_end)
    if _row_shift(log_b)[1]:
        raise ModelError("log_b contains NaN or +inf: check the emission model's parameters")
    log_prob, path, status = _viterbi(log_b, src, dst, log_a, log_start, log_end)
    if status or not np.isfinite(log_prob):
        raise ModelError(
            f"the sequence of {log_b.shape[0]} frames has zero probability under the model: "
            "it may be shorter than the shortest path through the topology, or emissions are impossible"
        )
    return float(log_prob), path
