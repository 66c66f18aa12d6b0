"""Default CPU backend: scaled float64 forward–backward and log-domain Viterbi over an edge list.

Both recursions touch every non-zero transition once per frame, so one pass costs O(T·E) with E the
number of edges (for the parallel HMM of §3.1, E = 2K − M + M² instead of K²). See
:mod:`analysis.hmm.backends` for the interface.

Numerical scheme (forward–backward)
-----------------------------------
The forward pass keeps, per frame t, the *predicted* mass ``pred_t(k) = Σ_e α̂_{t−1}(src_e) a_e``
(``pred_1 = start``) and the normalised filtered state ``α̂_t(k) ∝ pred_t(k) · b_t(k)``. Emissions
enter after the per-frame max-subtraction ``b̂_t = exp(log_b_t − max_k log_b_t)``: one numba pass
finds the row maxima, rejects NaN / +inf and writes b̂ into the buffer that will hold α̂ (and then
γ), and the forward loop overwrites row t of b̂ with α̂_t once it has read it. The exponential is
the C library's (numba's ``np.exp``) in both forward passes, general and parallel, so that they
agree to the bit on every CPU (numpy's own float64 exp differs from it where AVX-512 is present).
When that leaves the frame's scale ``s_t = Σ_k pred_t(k) b̂_t(k)`` below 1e-200 (the
predicted mass sits on states that fit the frame thousands of nats worse than an unreachable one),
the frame is redone exactly with the shift ``c_t = max_k [log pred_t(k) + log b_t(k)]``, so the
largest term is 1 and nothing underflows. ``log P(X) = Σ_t (c_t + log s_t) + log Σ_k α̂_T(k) end(k)``.

The backward pass needs no further exponentials: with ``u_{t+1}(j) = γ_{t+1}(j) / pred_{t+1}(j)``
(which equals ``b̂_{t+1}(j) β̂_{t+1}(j) / s_{t+1}`` of the textbook scaled recursion),
``β̂_t(i) = Σ_j a_ij u_{t+1}(j)``, ``γ_t = α̂_t β̂_t`` and ``ξ_t(e) = α̂_t(src) a_e u_{t+1}(dst)``.

Memory and order: the kernel holds two (T, K) arrays, α̂ (overwritten in place by γ during the
backward pass, since ξ_t and γ_t are the last uses of α̂_t) and ``pred``; callers may pass both
(``out=``, ``work=``) to avoid fresh allocations. The edge list is regrouped once per call by
destination (forward sums) and by source (backward sums), stably, so each state's sum runs in a
register in the edge list's order: the results are those of a plain loop over the edge list.

Parallel topology: when the edge list is exactly :class:`~analysis.hmm.topology.ParallelTopology`'s
(every fit of :class:`~analysis.hmm.parallel.ParallelHMM`), :mod:`.parallel_passes` runs the same
recursions with one loop per kind of edge and the shift and exponential inside the forward loop
(skipped where the predicted mass is dropped): the same bits, about 2–3× sooner. Other graphs take
the passes below.

Beyond the backend interface (numba-backend extensions, used by :class:`analysis.hmm.parallel.ParallelHMM`):
``out=`` / ``work=`` buffers of :func:`forward_backward`, and :func:`forward_pass` /
:func:`backward_pass`, its two halves, so a caller can run one sequence's backward pass while
another sequence's forward pass runs on another thread.

Choice: predicted masses below ``1e-300`` (relative to the frame's total) are set to zero, i.e.
paths whose posterior weight is below 1e-300 are dropped; this keeps ``u`` finite. For the same
reason terms ``pred_t(k) b̂_t(k)`` and posteriors γ_t(k) at or below 1e-300 are set to zero: they
would otherwise be subnormal numbers, whose arithmetic x86 CPUs run in microcode (the M-step
product γᵀZ and the passes slowed down measurably, the results did not change: ``bench/README.md``).

Log-space fallback (issue 9): dropping those masses can lose *every* path that ends where the
sequence may end: e.g. a sequence cut mid-branch under end weights that allow only a branch's last
state, with sharp emissions, where each path into a last state is > 690 nats below the frame's best
one. The scaled pass then finds no end mass although the sequence has a finite likelihood. Whenever
the scaled pass reports zero probability, the sequence is redone by :func:`_forward_backward_log`, an
exact log-domain forward–backward (``logaddexp`` per edge, about 5× slower, run only on those
sequences), and only if that also finds no path is :class:`ModelError` raised.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from analysis.core.errors import ModelError
from analysis.hmm.backends.kernels import (TINY, close_frame, end_mass, exact_shift_frame, last_posterior,
                                          logaddexp, mass_ratios)
from analysis.hmm.backends.parallel_passes import (backward_parallel, forward_parallel, parallel_shape,
                                                   parallel_weights)

__all__ = ["forward_backward", "forward_pass", "backward_pass", "viterbi", "ScratchOverwritten"]


class ScratchOverwritten(ModelError):
    """The log-space fallback is needed but ``log_b`` was the scaled pass's scratch (``work=log_b``)
    and is gone: the caller recomputes ``log_b`` and calls again without ``work=``."""

_TINY = TINY  # masses, terms and posteriors at or below it are dropped (kernels.TINY)
_SAFE = 1e-200  # below this scale sum, the fast per-frame shift is redone exactly
_EXP_FLOOR = -700.0  # e^-700 ≈ 1e-304 < _TINY: lower shifted logs change nothing (see _shift_rows)


@njit(cache=True, nogil=True)
def _shift_rows(log_b, b_hat):
    """Row shifts, the NaN / +inf check and the shifted exponentials in one pass: returns
    (shift (T,), bad); shift_t = max_k log_b[t, k] (0 where that is −inf) and
    ``b_hat[t, k] = exp(max(log_b[t, k] − shift_t, _EXP_FLOOR))``, what :func:`_forward` reads.

    The exponential is numba's, i.e. the C library's, as in the parallel topology's forward loop
    (:func:`~analysis.hmm.backends.parallel_passes.forward_parallel`), so both passes give the
    same bits on every CPU. numpy's float64 ``exp`` is that same function on CPUs without AVX-512
    only: where AVX-512 is present it runs its own SIMD exponential, whose last bits differ, and
    the two passes parted by an ulp there (found on a Zen 5 box, session 16). Without AVX-512
    the numbers are those of the numpy exponential this pass used before.

    The shifted logs are floored at ``_EXP_FLOOR`` = −700: any b̂ ≤ e^−700 ≈ 1e-304 makes a term
    pred·b̂ ≤ 1e-304, which the forward pass drops (≤ _TINY) anyway: the floor changes no result
    (and numpy's exponential left its SIMD path for arguments that underflow)."""
    T, K = log_b.shape
    shift = np.empty(T)
    for t in range(T):
        lb = log_b[t]
        mx = -np.inf
        for k in range(K):
            x = lb[k]
            if x != x or x == np.inf:
                return shift, True
            mx = max(mx, x)
        c = mx if mx > -np.inf else 0.0
        shift[t] = c
        bt = b_hat[t]
        for k in range(K):
            bt[k] = np.exp(max(lb[k] - c, _EXP_FLOOR))
    return shift, False


@njit(cache=True, nogil=True)
def _forward(log_b, shift, in_ptr, in_src, in_a, start, end, alpha, pred):
    """Forward pass: return (status, frame, log_lik, z); status 0 = ok, 1 = zero probability.

    ``alpha`` (T, K) holds b̂_t(k) = exp(log_b_t(k) − shift_t) on entry (:func:`_shift_rows`)
    and receives α̂ (row t is overwritten once it has been read; γ replaces α̂ in the
    backward pass); ``pred`` (T, K) is scratch and may be ``log_b`` itself (row t is written once
    frame t is done).

    Edges come twice, grouped by destination for the forward pass (CSR: state k's incoming edges are
    ``in_ptr[k]:in_ptr[k+1]``, sources ``in_src``, probabilities ``in_a``) and grouped by source for
    the backward pass (:func:`_backward`: ``out_ptr``, ``out_dst``, ``out_a``; its ξ is in that order).
    Each state's sum then accumulates in a register, in the edge list's order (stable grouping), so
    every sum is the same as over the plain edge list.
    """
    T, K = log_b.shape
    log_lik = 0.0
    v = np.empty(K)
    p = np.empty(K)
    for t in range(T):
        at = alpha[t]
        lb = log_b[t]
        if t == 0:
            for k in range(K):
                p[k] = start[k]
        else:
            prev = alpha[t - 1]
            for k in range(K):
                acc = 0.0
                for e in range(in_ptr[k], in_ptr[k + 1]):
                    acc += prev[in_src[e]] * in_a[e]
                p[k] = acc
        c = shift[t]
        # fast path: α̃_t(k) = pred_t(k) b̂_t(k); masses and terms <= _TINY dropped (no subnormals)
        s = 0.0
        for k in range(K):
            pk = p[k] if p[k] > _TINY else 0.0
            p[k] = pk
            y = pk * at[k]
            if y <= _TINY:
                y = 0.0
            at[k] = y
            s += y
        if s < _SAFE:
            # slow path: the mass sits on states that fit the frame badly; shift by
            # max_k [log pred + log b] so the largest term is exactly 1
            c, s = exact_shift_frame(p, lb, at, v)
            if not (c > -np.inf):
                return 1, t, 0.0, 0.0
        log_lik += c + np.log(s)
        close_frame(at, pred[t], p, s)  # pred stored last: it may be log_b itself, row t now dead
    z = end_mass(alpha[T - 1], end)
    if not (z > 0.0):
        return 1, T, 0.0, 0.0
    log_lik += np.log(z)
    return 0, -1, log_lik, z


@njit(cache=True, nogil=True)
def _backward(out_ptr, out_dst, out_a, end, z, alpha, pred):
    """Backward pass after :func:`_forward`: γ over α̂ in ``alpha``; returns ξ in source-grouped order."""
    T, K = alpha.shape
    E = out_dst.shape[0]
    xi = np.zeros(E)
    u = np.empty(K)
    # backward: beta_{T-1} = end / z; γ_t overwrites α̂_t once ξ_t is done with it
    gamma = alpha
    last_posterior(alpha, end, z)
    for t in range(T - 2, -1, -1):
        mass_ratios(gamma[t + 1], pred[t + 1], u)
        at = alpha[t]
        for i in range(K):
            ai = at[i]
            if ai == 0.0:  # γ_t(i) = 0 and no ξ
                continue
            b = 0.0
            for e in range(out_ptr[i], out_ptr[i + 1]):
                w = out_a[e] * u[out_dst[e]]
                b += w
                xi[e] += ai * w
            g = ai * b
            at[i] = g if g > _TINY else 0.0  # no subnormal γ (see the module docstring)
    return xi


@njit(cache=True, nogil=True)
def _forward_backward_log(log_b, src, dst, log_a, log_start, log_end, gamma):
    """Exact log-domain forward–backward over the plain edge list (the fallback of :func:`forward_pass`).

    Writes γ into ``gamma`` (T, K); returns (log_lik, xi (E,) in edge-list order). log_lik = −inf
    when no path has non-zero probability (γ and ξ are then meaningless)."""
    T, K = log_b.shape
    E = src.shape[0]
    la = np.empty((T, K))  # log α
    lbeta = np.empty((T, K))
    for k in range(K):
        la[0, k] = log_start[k] + log_b[0, k]
    for t in range(1, T):
        for k in range(K):
            la[t, k] = -np.inf
        for e in range(E):
            la[t, dst[e]] = logaddexp(la[t, dst[e]], la[t - 1, src[e]] + log_a[e])
        for k in range(K):
            la[t, k] += log_b[t, k]
    ll = -np.inf
    for k in range(K):
        ll = logaddexp(ll, la[T - 1, k] + log_end[k])
    xi = np.zeros(E)
    if ll == -np.inf:
        return ll, xi
    for k in range(K):
        lbeta[T - 1, k] = log_end[k]
    for t in range(T - 2, -1, -1):
        for k in range(K):
            lbeta[t, k] = -np.inf
        for e in range(E):
            w = log_a[e] + log_b[t + 1, dst[e]] + lbeta[t + 1, dst[e]]
            lbeta[t, src[e]] = logaddexp(lbeta[t, src[e]], w)
            v = la[t, src[e]] + w - ll
            if v > -np.inf:
                xi[e] += np.exp(v)
    for t in range(T):
        for k in range(K):
            v = la[t, k] + lbeta[t, k] - ll
            gamma[t, k] = np.exp(v) if v > -np.inf else 0.0
    return ll, xi


@njit(cache=True)
def _viterbi(log_b, src, dst, log_a, log_start, log_end, back):
    """``back`` (T, K): the back-pointers' buffer, of the narrowest integer type holding K."""
    T, K = log_b.shape
    E = src.shape[0]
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


def _buffer(arr, name, shape):
    if arr is None:
        return np.empty(shape)
    if not (isinstance(arr, np.ndarray) and arr.dtype == np.float64 and arr.shape == shape
            and arr.flags.c_contiguous and arr.flags.writeable):
        raise ModelError(f"{name}= must be a writeable C-contiguous float64 array of shape {shape} "
                         f"(the shape of log_b), got {getattr(arr, 'dtype', type(arr))} {getattr(arr, 'shape', '')}")
    return arr


def forward_backward(log_b, src, dst, log_a, log_start, log_end, *, out=None, work=None):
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
    out : ndarray, shape (T, K), float64, C-contiguous, optional
        Where to write ``gamma`` (returned as is); e.g. a row block of a caller's array over all
        sequences, which saves the copy. Default: a new array.
    work : ndarray, shape (T, K), float64, C-contiguous, optional
        Scratch space for the predicted masses (overwritten), e.g. a buffer reused across calls, or
        ``log_b`` itself when the caller no longer needs it (it is then overwritten): either saves
        the page faults of a fresh (T, K) allocation, a sizeable part of a pass's cost. Default: new.
        ``out`` and ``work`` are numba-backend extensions of the backend interface.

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
    return backward_pass(forward_pass(log_b, src, dst, log_a, log_start, log_end, out=out, work=work))


def forward_pass(log_b, src, dst, log_a, log_start, log_end, *, out=None, work=None):
    """First half of :func:`forward_backward` (same parameters and errors); returns an opaque state
    for :func:`backward_pass`. Splitting the passes lets a caller schedule the forward pass of one
    sequence and the backward pass of another on different threads (numba-backend extension)."""
    log_b, src, dst, log_a, log_start, log_end = _check(log_b, src, dst, log_a, log_start, log_end)
    K = log_b.shape[1]
    with np.errstate(over="ignore", under="ignore"):
        a, start, end = np.exp(log_a), np.exp(log_start), np.exp(log_end)
    gamma = _buffer(out, "out", log_b.shape)
    pred = _buffer(work, "work", log_b.shape)
    shape = parallel_shape(src, dst, K)
    if shape is not None:  # the parallel topology's own passes (parallel_passes): the same bits, sooner
        M, N = shape
        a_self, a_in, a_out, a_re = parallel_weights(a, M, N)
        status, frame, log_lik, z = forward_parallel(log_b, M, N, a_self, a_in, a_re, start, end,
                                                     gamma, pred)
        # the kernel checks each frame as it goes: a frame after the one that stopped it is
        # checked here (rows it overwrote as its scratch are finite), before any fallback
        if status == 2 or (status == 1 and _row_shift(log_b)[1]):
            raise ModelError("log_b contains NaN or +inf: check the emission model's parameters")
        after = ("parallel", M, N, a_self, a_out, a_re, end)
    else:
        shift, bad = _shift_rows(log_b, gamma)  # b̂, in the buffer that receives α̂ then γ
        if bad:
            raise ModelError("log_b contains NaN or +inf: check the emission model's parameters")
        by_dst = np.argsort(dst, kind="stable")
        by_src = np.argsort(src, kind="stable")
        in_ptr = np.searchsorted(dst[by_dst], np.arange(K + 1))
        out_ptr = np.searchsorted(src[by_src], np.arange(K + 1))
        status, frame, log_lik, z = _forward(log_b, shift, in_ptr, src[by_dst], a[by_dst], start, end,
                                             gamma, pred)
        after = ("edges", out_ptr, dst[by_src], a[by_src], end, by_src)
    if status:  # the scaled pass lost every admissible path (or there is none): redo in log space
        if np.shares_memory(pred, log_b):
            raise ScratchOverwritten(
                "the scaled forward pass found no admissible path and log_b, used as its scratch "
                "(work=log_b), is overwritten: call forward_pass again with a fresh log_b and no work=")
        log_lik, xi = _forward_backward_log(log_b, src, dst, log_a, log_start, log_end, gamma)
        if log_lik > -np.inf:
            return ("log", float(log_lik), gamma, xi)
        where = "at the end (no end state reachable)" if frame == log_b.shape[0] else f"at frame {frame}"
        raise ModelError(
            f"the sequence of {log_b.shape[0]} frames has zero probability under the model ({where}): "
            "it may be shorter than the shortest path through the topology, or emissions are impossible"
        )
    return (float(log_lik), z, gamma, pred, after)


def backward_pass(state):
    """Second half of :func:`forward_backward`: ``(log_lik, gamma, xi)`` from :func:`forward_pass`'s state."""
    if state[0] == "log":  # the log-space fallback did both passes
        return state[1], state[2], state[3]
    log_lik, z, gamma, pred, after = state
    if after[0] == "parallel":
        _, M, N, a_self, a_out, a_re, end = after
        return log_lik, gamma, backward_parallel(M, N, a_self, a_out, a_re, end, z, gamma, pred)
    _, out_ptr, out_dst, out_a, end, by_src = after
    xi_out = _backward(out_ptr, out_dst, out_a, end, z, gamma, pred)
    xi = np.empty_like(xi_out)
    xi[by_src] = xi_out
    return log_lik, gamma, xi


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
    # int16 back-pointers while K allows: a quarter of the (T, K) memory written and faulted in
    # (a long recording's table is tens of MB; the path is the same)
    back = np.full(log_b.shape, -1, dtype=np.int16 if log_b.shape[1] <= np.iinfo(np.int16).max else np.int64)
    log_prob, path, status = _viterbi(log_b, src, dst, log_a, log_start, log_end, back)
    if status or not np.isfinite(log_prob):
        raise ModelError(
            f"the sequence of {log_b.shape[0]} frames has zero probability under the model: "
            "it may be shorter than the shortest path through the topology, or emissions are impossible"
        )
    return float(log_prob), path
