"""Recursions of the input-output HMM (:class:`analysis.hmm.iohmm.IOHMM`, the §5 baseline).

numba kernels over **one** sequence of input labels ``u`` (T,) (and output labels ``y`` (T,)),
with the model's tables ``start`` (U, K) = P(s_1 | u_1), ``trans`` (U, K, K) = P(s_t | s_{t−1}, u_t)
and the emission table ``emis`` (U_e, K, V) = P(y | s, u) indexed by ``ue`` (the input label of
each frame, or 0 when outputs do not depend on the input) — for the passes as ``emis_t``
(U_e, V, K), its last two axes swapped (C-contiguous), so that frame t's likelihoods
P(y_t | s_t = ·, u_t) are the one contiguous row ``emis_t[ue_t, y_t]``: read from a table of a
few kB rather than from a (T, K) array gathered anew at every EM iteration (that array was ~10 %
of an E-step and T × K × 8 bytes of memory traffic, 2.4 MB for a 7-minute recording). See
:mod:`analysis.hmm.iohmm` for the model and the EM algorithm.

* :func:`forward` — scaled forward pass (log-likelihood from the log scales);
* :func:`e_step` — scaled forward–backward, expected counts accumulated in place;
* :func:`predictive_filter` / :func:`output_marginal` — P(s_t | u_1..t) and P(y_t | u_1..T);
* :func:`viterbi_states` — the most probable state path of the input-driven chain;
* :func:`sample_paths` — states and outputs drawn along given inputs.

The kernels release the GIL (``nogil``): another thread may run meanwhile
(:func:`analysis.models.stage2.train_stage2` fits the IOHMM beside Γ_gp).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["e_step", "forward", "output_marginal", "predictive_filter", "sample_paths", "viterbi_states"]




@njit(cache=True, nogil=True)
def forward(u, ue, y, emis_t, start, trans):
    """Scaled forward pass.  Returns (alpha_hat (T, K), log scales (T,)); -inf scale on failure."""
    T = u.shape[0]
    K = start.shape[1]
    alpha = np.empty((T, K))
    logc = np.zeros(T)
    s = 0.0
    b = emis_t[ue[0], y[0]]
    for k in range(K):
        v = start[u[0], k] * b[k]
        alpha[0, k] = v
        s += v
    if not s > 0.0:
        logc[0] = -np.inf
        return alpha, logc
    for k in range(K):
        alpha[0, k] /= s
    logc[0] = math.log(s)
    for t in range(1, T):
        A = trans[u[t]]
        b = emis_t[ue[t], y[t]]
        for j in range(K):
            alpha[t, j] = 0.0
        for i in range(K):
            a = alpha[t - 1, i]
            if a != 0.0:
                for j in range(K):
                    alpha[t, j] += a * A[i, j]
        s = 0.0
        for j in range(K):
            v = alpha[t, j] * b[j]
            alpha[t, j] = v
            s += v
        if not s > 0.0:
            logc[t] = -np.inf
            return alpha, logc
        for j in range(K):
            alpha[t, j] /= s
        logc[t] = math.log(s)
    return alpha, logc


@njit(cache=True, nogil=True)
def e_step(u, ue, y, emis_t, start, trans, trans_t, start_counts, trans_counts_t, emis_counts):
    """Forward–backward on one sequence; adds expected counts in place; returns log P(y | u).

    ``ue`` is the input index used by the emission table (``u`` or all zeros). ``trans_t`` is
    ``trans`` with its last two axes swapped (C-contiguous, ``trans_t[u, j, i] = trans[u, i, j]``)
    and ``trans_counts_t`` receives the expected transition counts in that layout: the backward
    sums then run over contiguous rows, one vector lane per source state (each source state's sum
    still adds its terms in the order of the destination states, so the sums are those of the
    row-by-row loop, bit for bit, about 4× sooner at 24 states). Returns ``-inf`` (and adds
    nothing) when the sequence has probability zero.
    """
    T = u.shape[0]
    K = start.shape[1]
    alpha, logc = forward(u, ue, y, emis_t, start, trans)
    ll = 0.0
    for t in range(T):
        ll += logc[t]
    if not ll > -np.inf:
        return -np.inf
    beta = np.ones(K)
    prev = np.empty(K)
    tmp = np.empty(K)
    # last frame occupancy: gamma_T = alpha_hat_T
    for j in range(K):
        g = alpha[T - 1, j]
        emis_counts[ue[T - 1], j, y[T - 1]] += g
    for t in range(T - 1, 0, -1):
        At = trans_t[u[t]]
        Ct = trans_counts_t[u[t]]
        inv_c = math.exp(-logc[t])
        b = emis_t[ue[t], y[t]]
        for j in range(K):
            tmp[j] = b[j] * beta[j] * inv_c
        a = alpha[t - 1]
        for i in range(K):
            prev[i] = 0.0
        for j in range(K):  # β̂_{t−1}(i) = Σ_j A[i, j] tmp[j], each i's sum in j order
            tj = tmp[j]
            row = At[j]
            crow = Ct[j]
            for i in range(K):
                w = row[i] * tj
                prev[i] += w
                crow[i] += a[i] * w
        for i in range(K):
            beta[i] = prev[i]
            g = alpha[t - 1, i] * prev[i]
            emis_counts[ue[t - 1], i, y[t - 1]] += g
            if t == 1:
                start_counts[u[0], i] += g
    if T == 1:
        for j in range(K):
            start_counts[u[0], j] += alpha[0, j]
    return ll


@njit(cache=True, nogil=True)
def predictive_filter(u, start, trans):
    """P(s_t | u_1..t) for every t (no outputs), shape (T, K)."""
    T = u.shape[0]
    K = start.shape[1]
    p = np.empty((T, K))
    for k in range(K):
        p[0, k] = start[u[0], k]
    for t in range(1, T):
        A = trans[u[t]]
        for j in range(K):
            p[t, j] = 0.0
        for i in range(K):
            a = p[t - 1, i]
            if a != 0.0:
                for j in range(K):
                    p[t, j] += a * A[i, j]
        s = 0.0
        for j in range(K):
            s += p[t, j]
        for j in range(K):  # renormalise rounding drift only (rows sum to one)
            p[t, j] /= s
    return p


@njit(cache=True, nogil=True)
def output_marginal(p, ue, emis):
    """P(y_t | u) = Σ_s p[t, s] emis[ue_t, s, y], shape (T, n_outputs)."""
    T, K = p.shape
    n_out = emis.shape[2]
    out = np.zeros((T, n_out))
    for t in range(T):
        E = emis[ue[t]]
        for k in range(K):
            w = p[t, k]
            if w != 0.0:
                for y in range(n_out):
                    out[t, y] += w * E[k, y]
    return out


@njit(cache=True, nogil=True)
def viterbi_states(u, log_start, log_trans):
    """argmax over state paths of P(s_1..T | u_1..T); returns (log_prob, path)."""
    T = u.shape[0]
    K = log_start.shape[1]
    delta = np.empty(K)
    new = np.empty(K)
    back = np.empty((T, K), dtype=np.int64)
    for k in range(K):
        delta[k] = log_start[u[0], k]
        back[0, k] = 0
    for t in range(1, T):
        L = log_trans[u[t]]
        for j in range(K):
            best = -np.inf
            arg = 0
            for i in range(K):
                v = delta[i] + L[i, j]
                if v > best:
                    best = v
                    arg = i
            new[j] = best
            back[t, j] = arg
        for j in range(K):
            delta[j] = new[j]
    best = -np.inf
    arg = 0
    for k in range(K):
        if delta[k] > best:
            best = delta[k]
            arg = k
    path = np.empty(T, dtype=np.int64)
    path[T - 1] = arg
    for t in range(T - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return best, path


@njit(cache=True, nogil=True)
def sample_paths(u, ue, start, trans, emis, r_state, r_out):
    """Ancestral sampling by inverse CDF from pre-drawn uniforms (T,) and (T,)."""
    T = u.shape[0]
    K = start.shape[1]
    n_out = emis.shape[2]
    states = np.empty(T, dtype=np.int64)
    outputs = np.empty(T, dtype=np.int64)
    for t in range(T):
        if t == 0:
            row = start[u[0]]
        else:
            row = trans[u[t], states[t - 1]]
        acc = 0.0
        s = K - 1
        for k in range(K):
            acc += row[k]
            if r_state[t] < acc:
                s = k
                break
        states[t] = s
        E = emis[ue[t], s]
        acc = 0.0
        o = n_out - 1
        for y in range(n_out):
            acc += E[y]
            if r_out[t] < acc:
                o = y
                break
        outputs[t] = o
    return states, outputs
