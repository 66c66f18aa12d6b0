"""State paths drawn from a parallel HMM Λ (§3.1, synthesis step iv of §4).

* :func:`branch_path` — a path through one branch with an exact number of frames, the dwell times
  drawn exactly from the product of the states' geometric dwell distributions conditioned on the
  total;
* :func:`run_path` — a path for a run of one branch label with an exact number of frames: one or
  more complete passes of the branch (a run of equal Viterbi labels holds every consecutive pass
  of its branch, issue 21), the passes and their dwell times drawn exactly from the model
  conditioned on the run's length;
* :func:`free_path` — a free-running path (branch entries from π, re-entries after each exit);
* :func:`segment_paths` — the paths of many consecutive runs at once from their uniforms (what
  :func:`run_path` / :func:`branch_path` give run by run, without the Python work per run).

Emissions along a path come from the emission component (``emission.sample(states, rng)``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from analysis.core.errors import ModelError
from analysis.hmm.backends.kernels import logaddexp

__all__ = ["branch_path", "free_path", "run_path", "sample_branch_states", "sample_run_states",
           "segment_paths"]


@njit(cache=True, nogil=True)
def sample_branch_states(la, L, u):
    """State offsets 0..N−1 (non-decreasing, each visited) of an exactly-L-frame branch path.

    ``la`` (N,) log self-loop probabilities, ``u`` (L,) uniforms on [0, 1). The backward table
    g[n, r] = log total weight of spending exactly r frames in states n..N−1 gives each frame
    the exact conditional probability of staying, ``a_n g(n, r−1) / g(n, r)``.
    """
    return _branch_walk(la, _branch_table(la, L), L, u)


@njit(cache=True, nogil=True)
def _branch_table(la, L):
    """g of :func:`sample_branch_states` for r = 0..L (an entry does not depend on L: a table
    for the longest run serves every shorter one, value for value)."""
    N = la.shape[0]
    g = np.full((N + 1, L + 1), -np.inf)
    g[N, 0] = 0.0
    for n in range(N - 1, -1, -1):
        for r in range(1, L + 1):
            g[n, r] = logaddexp(g[n + 1, r - 1], la[n] + g[n, r - 1])
    return g


@njit(cache=True, nogil=True)
def _branch_walk(la, g, L, u):
    N = la.shape[0]
    out = np.empty(L, dtype=np.int64)
    n, r = 0, L
    for t in range(L):
        out[t] = n
        if r == 1:
            break
        log_stay, log_adv = la[n] + g[n, r - 1], g[n + 1, r - 1]
        p_stay = 0.0 if log_stay == -np.inf else 1.0 / (1.0 + np.exp(log_adv - log_stay))
        if n < N - 1 and not u[t] < p_stay:
            n += 1
        r -= 1
    return out


@njit(cache=True, nogil=True)
def sample_run_states(la, lb, log_reenter, L, u):
    """State offsets 0..N−1 of an exactly-L-frame path made of k ≥ 1 complete passes of a branch.

    ``la`` (N,) log self-loop probabilities, ``lb`` (N,) log advance (leave) probabilities
    log(1 − a_n), ``log_reenter`` the log probability of entering the same branch again after
    its exit (log π_m), ``u`` (L,) uniforms. The path ends with an exit of the last state at its
    last frame. A path of k passes with dwell times d has weight
    π_m^(k−1) · Π_passes Π_n a_n^(d_n − 1)(1 − a_n), its probability under the model given
    that all L frames belong to the branch; the backward table g[n, r] (log total weight of the
    paths that spend the remaining r frames from state n on) gives each frame's stay / advance /
    re-enter choice its exact conditional probability. With ``log_reenter = −inf`` this is
    :func:`sample_branch_states` (one pass).
    """
    return _run_walk(la, lb, log_reenter, _run_table(la, lb, log_reenter, L), L, u)


@njit(cache=True, nogil=True)
def _run_table(la, lb, log_reenter, L):
    """g of :func:`sample_run_states` for r = 0..L (independent of L entry by entry, as
    :func:`_branch_table`)."""
    N = la.shape[0]
    g = np.full((N, L + 1), -np.inf)
    g[N - 1, 1] = lb[N - 1]
    for r in range(2, L + 1):
        for n in range(N - 1, -1, -1):
            nxt = lb[n] + g[n + 1, r - 1] if n < N - 1 else lb[n] + log_reenter + g[0, r - 1]
            g[n, r] = logaddexp(la[n] + g[n, r - 1], nxt)
    return g


@njit(cache=True, nogil=True)
def _run_walk(la, lb, log_reenter, g, L, u):
    N = la.shape[0]
    out = np.empty(L, dtype=np.int64)
    n, r = 0, L
    for t in range(L):
        out[t] = n
        if r == 1:
            break
        log_stay = la[n] + g[n, r - 1]
        log_move = lb[n] + g[n + 1, r - 1] if n < N - 1 else lb[n] + log_reenter + g[0, r - 1]
        p_stay = 0.0 if log_stay == -np.inf else 1.0 / (1.0 + np.exp(log_move - log_stay))
        if not u[t] < p_stay:
            n = n + 1 if n < N - 1 else 0
        r -= 1
    return out


def run_path(selfloop, entry, m: int, n_states: int, n_frames: int, rng: np.random.Generator) -> np.ndarray:
    """States of an ``n_frames``-frame path through one or more complete passes of branch m
    (:func:`sample_run_states`; ``entry`` (M,) is π, whose π_m weighs each re-entry). Draws
    ``n_frames`` uniforms. Needs ``n_frames >= n_states``."""
    N, L = n_states, int(n_frames)
    a = np.asarray(selfloop[m * N:(m + 1) * N], dtype=np.float64)
    with np.errstate(divide="ignore"):
        la, lb, lr = np.log(a), np.log1p(-a), np.log(float(entry[m]))
    return m * N + sample_run_states(la, lb, lr, L, rng.random(L))


def branch_path(selfloop, m: int, n_states: int, n_frames: int, rng: np.random.Generator) -> np.ndarray:
    """States m·N .. m·N + N − 1 (non-decreasing, each visited) of an ``n_frames``-frame path
    through branch m; ``selfloop`` (K,) the self-loop probabilities. Draws ``n_frames`` uniforms."""
    N, L = n_states, int(n_frames)
    with np.errstate(divide="ignore"):
        la = np.log(selfloop[m * N:(m + 1) * N])
    return m * N + sample_branch_states(la, L, rng.random(L))


@njit(cache=True, nogil=True)
def _segment_states(la, lb, lr, branches, lengths, u, one_pass):
    """States of consecutive segments: segment i is branch ``branches[i]`` for ``lengths[i]``
    frames from the next ``lengths[i]`` uniforms of ``u``; la, lb (M, N), lr (M,). One backward
    table per branch, for its longest segment."""
    M, N = la.shape
    longest = np.zeros(M, dtype=np.int64)
    for i in range(branches.shape[0]):
        longest[branches[i]] = max(longest[branches[i]], lengths[i])
    tables = []
    for m in range(M):
        L = max(longest[m], 1)
        tables.append(_branch_table(la[m], L) if one_pass else _run_table(la[m], lb[m], lr[m], L))
    out = np.empty(u.shape[0], dtype=np.int64)
    a = 0
    for i in range(branches.shape[0]):
        m, L = branches[i], lengths[i]
        if one_pass:
            s = _branch_walk(la[m], tables[m], L, u[a:a + L])
        else:
            s = _run_walk(la[m], lb[m], lr[m], tables[m], L, u[a:a + L])
        for t in range(L):
            out[a + t] = m * N + s[t]
        a += L
    return out


def segment_paths(selfloop, entry, n_states: int, branches, lengths, u, one_pass: bool = False
                  ) -> np.ndarray:
    """The state paths of consecutive segments, concatenated, shape (Σ lengths,), int64.

    Segment i is a run of ``lengths[i]`` frames labelled branch ``branches[i]``, drawn as
    :func:`run_path` (``one_pass``: :func:`branch_path`) draws it, from the uniforms
    ``u[a_i:a_i + lengths[i]]`` (a_i = the lengths before it) — the ``rng.random(L)`` of that
    call, so the result is bit-identical to calling it segment by segment. The log-probabilities
    are taken per branch with the same expressions as those functions. Needs every length
    ``>= n_states``.
    """
    N = int(n_states)
    M = len(entry)
    la, lb, lr = np.empty((M, N)), np.empty((M, N)), np.empty(M)
    with np.errstate(divide="ignore"):
        for m in range(M):
            a = np.asarray(selfloop[m * N:(m + 1) * N], dtype=np.float64)
            la[m] = np.log(selfloop[m * N:(m + 1) * N]) if one_pass else np.log(a)
            lb[m], lr[m] = np.log1p(-a), np.log(float(entry[m]))
    branches = np.asarray(branches, dtype=np.int64)
    lengths = np.asarray(lengths, dtype=np.int64)
    u = np.ascontiguousarray(u, dtype=np.float64)
    if u.shape != (int(lengths.sum()),):
        raise ModelError(f"u has shape {u.shape}, the segments need {int(lengths.sum())} uniforms")
    return _segment_states(la, lb, lr, branches, lengths, u, bool(one_pass))


def free_path(selfloop, entry, n_states: int, n_frames: int, rng: np.random.Generator) -> np.ndarray:
    """A free-running state path of ``n_frames`` frames: the first branch and every re-entry drawn
    from π = ``entry`` (M,), each frame stays with its state's self-loop probability."""
    N, M = n_states, len(entry)
    states = np.empty(int(n_frames), dtype=np.int64)
    k = N * int(rng.choice(M, p=entry))
    for t in range(len(states)):
        states[t] = k
        if rng.random() >= selfloop[k]:
            k = k + 1 if k % N != N - 1 else N * int(rng.choice(M, p=entry))
    return states
