"""Starts of the parallel HMM Λ's EM (§3.1): the chunk start and the chain start.

A start turns the training frames into initial parameters ``{"selfloop", "entry", <emission>}``
(see :mod:`analysis.hmm.em` for the dict and the arguments ``em``, ``data``, ``bounds``):

* :func:`chunk_start` — k-means on chunks of N..2N frames, each chunk cut uniformly into the N
  states of its cluster's branch (topology-aware, works for every emission family);
* :func:`chain_start` — Gaussian only: frames clustered into K = M·N states by a sparse ergodic
  HMM whose transitions are chained into M left-to-right branches (finds the branches' structure
  where chunks straddle pattern boundaries).

Both end in a first fit from a hard state assignment (:func:`params_from_states`,
:func:`params_from_segments`, also the start of a merge–split move). Measurements behind the
choices: ``bench/README.md`` (HMM history).
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.cluster.vq import kmeans2

from analysis.core.errors import ModelError

__all__ = ["INIT_METHODS", "MIN_INIT_STAY", "chain_paths", "chain_start", "chain_window", "chunk_start",
           "chunks", "initial_params", "params_from_segments", "params_from_states", "restart_method"]

#: the values of ``ParallelHMM(init_method=...)`` besides None
INIT_METHODS = ("alternate", "chains", "chunks")
#: floor of the initial self-loops (a self-loop of exactly 0 is a fixed point of EM)
MIN_INIT_STAY = 0.2
_KMEANS_TRIES = 10  # k-means++ runs per chunk start (the lowest within-cluster SSE is kept)
_CHAIN_KMEANS_TRIES = 1  # k-means++ runs of the frame clustering of the chain start
_CHAIN_ITERS = 4  # EM iterations of the sparse ergodic K-state HMM of the chain start
_CHAIN_SUCCESSORS = 2  # successors per state of that ergodic HMM, in multiples of M
_CHAIN_MIN_FRAMES_PER_STATE = 100  # below this, "alternate" starts every restart from chunks
_CHAIN_MAX_FRAMES = 25000  # frames the chain start looks at (see chain_window)


def restart_method(method: str, i: int, n_frames: int, n_total: int) -> str:
    """Restart i's start under ``init_method`` ``method``: ``"alternate"`` gives even restarts the
    chain start, odd ones chunks, when there are at least 100 training frames per state, else
    chunks for all (the chain start clusters frames into M·N states, which needs many frames per
    state: on few frames its extra freedom fits the frames, not the patterns)."""
    if method == "alternate":
        if n_frames < _CHAIN_MIN_FRAMES_PER_STATE * n_total:
            return "chunks"
        return "chains" if i % 2 == 0 else "chunks"
    return method


def initial_params(em, data, bounds, rng, method="chunks"):
    """One restart's initial parameters (:func:`chain_start` or :func:`chunk_start`)."""
    if method == "chains":
        return chain_start(em, data, bounds, rng)
    return chunk_start(em, data, bounds, rng)


def chunks(bounds, rng, length):
    """Consecutive chunks (start, stop) of about ``length`` frames, random phase per sequence."""
    out = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        T = b - a
        n = max(1, T // length)
        off = int(rng.integers(0, T - n * length + 1)) if T >= length else 0
        edges = a + off + np.arange(n + 1) * min(length, T)
        edges[0], edges[-1] = a, b  # fold the remainder into the first and last chunk
        out += [(int(s), int(e)) for s, e in zip(edges[:-1], edges[1:])]
    return out


def chunk_start(em, data, bounds, rng):
    """Topology-aware start: k-means on chunk summaries, uniform state alignment in each chunk.

    Chunks of L ≈ N..2N frames (L drawn per restart; shorter chunks straddle fewer pattern
    boundaries) are summarised by the emission component's ``summaries`` (Gaussian: the N piece
    means, a coarse trajectory; categorical: per-stream symbol histograms of the chunk); k-means
    (``scipy.cluster.vq.kmeans2``, k-means++, best of 10 by SSE) groups them into M branches; each
    chunk is cut uniformly into N pieces assigned to the branch's states in order. Self-loops start
    at max(1 − N/L, 0.2) (dwell ≈ L/N frames per state); π at the share of chunks per branch.
    The floor: a self-loop of exactly 0 is a fixed point of EM (its expected stay count stays 0)
    and makes every branch last exactly N frames, so that only sequence lengths that are sums of
    multiples of N are possible (with L = N this made Γ_gp's label streams impossible: issue 8).
    """
    M, N, K = em.n_branches, em.n_states, em.n_total
    n_frames = int(bounds[-1])
    length = int(round(N * rng.uniform(1.0, 2.0)))
    cuts = chunks(bounds, rng, length)
    if len(cuts) < M:
        length = N
        cuts = chunks(bounds, rng, length)
    if len(cuts) < M:
        raise ModelError(f"only {len(cuts)} segments of {N} frames in the data, fewer than n_branches={M}: "
                         "use fewer branches or more data")
    starts = np.array([c[0] for c in cuts], dtype=np.int64)
    stops = np.array([c[1] for c in cuts], dtype=np.int64)
    # piece boundaries, row c = np.linspace(start_c, stop_c, N + 1) rounded; the pieces tile the data
    pieces = np.linspace(starts, stops, N + 1, axis=1).round().astype(np.int64)  # (C, N + 1)
    summ = em.emission.summaries(data, pieces)
    best_sse, lab = np.inf, None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(_KMEANS_TRIES):  # cheap next to EM: keep the tightest of several k-means++ runs
            cent, lab_try = kmeans2(summ, M, minit="++", seed=rng)
            sse = ((summ - cent[lab_try]) ** 2).sum()
            if sse < best_sse:
                best_sse, lab = sse, lab_try
    # empty clusters: give them random chunks
    for m in range(M):
        if not (lab == m).any():
            lab[rng.integers(len(lab))] = m
    state_of_piece = lab[:, None] * N + np.arange(N)  # (C, N)
    state_of_frame = np.repeat(state_of_piece.ravel(), np.diff(pieces, axis=1).ravel())
    R = np.zeros((n_frames, K))
    R[np.arange(n_frames), state_of_frame] = 1.0
    selfloop = np.full(K, max(MIN_INIT_STAY, 1.0 - N / length))
    counts = np.bincount(lab, minlength=M).astype(float)
    entry = counts / counts.sum()
    params = {"selfloop": selfloop, "entry": entry}
    params.update(em.m_step_emission(R, data, shrink=True))
    return params


def chain_start(em, data, bounds, rng):
    """Structure-finding start (Gaussian): cluster the frames into K = M·N states, learn which
    state follows which with a sparse ergodic HMM, and chain the states into M branches.

    1. k-means (k-means++, one run) of the standardised frames into K clusters.
    2. A K-state ergodic Gaussian HMM, each state allowed its self-loop and its 2M most frequent
       successors in the k-means labels (transitions from those label counts, add-one), run for
       4 EM iterations (the backend's passes over this edge list; the densities keep the first
       fit's pooled shrinkage): temporal context cleans the clusters.
    3. Its expected transition counts ξ_ij (i ≠ j), normalised as ξ_ij / √(out_i · in_j),
       are linked greedily, strongest first, into paths of at most N states (:func:`chain_paths`):
       a branch's inner steps are the strong, exclusive links; a branch's last state has M spread
       successors and so weak links.
    4. The M longest paths (most frames first on ties) become the branches, their states spread
       over the N positions in order; states of the other paths join the chained state with
       the nearest mean. The ergodic model's Viterbi path, read through this map, is the hard
       state assignment of the first fit (:func:`params_from_states`).

    Why: a chunk of N..2N frames mixes the ends of two branches, and k-means then groups
    half-branches; clustering frames and chaining them finds the branches themselves. What is
    left to EM and the moves is the clustering's impurity. Categorical models (Γ_gp's few label
    combinations) keep the chunk start.
    """
    M, N, K = em.n_branches, em.n_states, em.n_total
    data, bounds = chain_window(data, bounds, rng, N)
    Xs = data["Xs"]
    T = Xs.shape[0]
    best_sse, z = np.inf, None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(_CHAIN_KMEANS_TRIES):
            cent, lab = kmeans2(Xs, K, minit="++", seed=rng)
            sse = ((Xs - cent[lab]) ** 2).sum()
            if sse < best_sse:
                best_sse, z = sse, lab
    for k in range(K):  # an empty cluster gets a random frame
        if not (z == k).any():
            z[rng.integers(T)] = k
    spans = list(zip(bounds[:-1].tolist(), bounds[1:].tolist()))
    C = np.zeros((K, K))
    for a, b in spans:
        np.add.at(C, (z[a:b - 1], z[a + 1:b]), 1.0)
    off = C.copy()
    np.fill_diagonal(off, -1.0)  # never among the successors below
    L = min(K - 1, _CHAIN_SUCCESSORS * M)
    succ = np.argsort(-off, axis=1, kind="stable")[:, :L]
    src = np.repeat(np.arange(K), L + 1)
    dst = np.concatenate([np.arange(K)[:, None], succ], axis=1).ravel()

    def normalised(w):
        return w / np.bincount(src, weights=w, minlength=K)[src]

    trans = normalised(C[src, dst] + 1.0)
    R = np.zeros((T, K))
    R[np.arange(T), z] = 1.0
    emission, backend = em.emission, em.backend
    params = emission.m_step(R, data, shrink=True)
    log_start, log_end = np.full(K, -np.log(K)), np.zeros(K)
    for _ in range(_CHAIN_ITERS):
        emission.set_params(params)
        log_b = em.log_b(data["X"], data=data)
        log_a = np.log(trans)
        res = em.map(lambda ab: backend.forward_backward(
            log_b[ab[0]:ab[1]], src, dst, log_a, log_start, log_end), spans)
        gamma = np.concatenate([g for _, g, _ in res])
        xi = np.sum([x for _, _, x in res], axis=0)
        params = emission.m_step(gamma, data, shrink=True)
        trans = normalised(xi + 1e-3)
    emission.set_params(params)
    log_b = em.log_b(data["X"], data=data)
    log_a = np.log(trans)
    z = np.concatenate(em.map(lambda ab: backend.viterbi(
        log_b[ab[0]:ab[1]], src, dst, log_a, log_start, log_end)[1], spans))
    flow = np.zeros((K, K))
    np.add.at(flow, (src, dst), xi)
    np.fill_diagonal(flow, 0.0)
    paths = chain_paths(flow, N)
    frames = np.bincount(z, minlength=K)
    paths.sort(key=lambda p: (-len(p), -int(frames[p].sum())))
    slot = np.full(K, -1)
    for m, path in enumerate(paths[:M]):
        pos = np.round(np.linspace(0, N - 1, len(path))).astype(np.int64) if len(path) > 1 else [0]
        slot[path] = m * N + np.asarray(pos)
    chained = np.flatnonzero(slot >= 0)
    mu = params["mu"]
    for k in np.flatnonzero(slot < 0):
        slot[k] = slot[chained[np.argmin(((mu[chained] - mu[k]) ** 2).sum(1))]]
    state = slot[z]
    return params_from_states(em, state, spans, data)


def chain_window(data, bounds, rng, n_states: int):
    """At most 25 000 frames for the chain start: from every sequence one window, its share of the
    budget long (at least 2N frames), at a random offset (each restart its own). The start's
    parameters come from these frames; EM then runs on all of them. Choice: 25 000 frames (about
    14 min at 30 fps) bounds the start's cost on long corpora while keeping the windows long enough
    to recover the planted branches. Returns ``(data, bounds)`` of the window (the arrays
    themselves when it holds every frame)."""
    total = int(bounds[-1])
    if total <= _CHAIN_MAX_FRAMES:
        return data, bounds
    idx, new_bounds = [], [0]
    for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist()):
        w = max(2 * n_states, int(np.ceil((b - a) * _CHAIN_MAX_FRAMES / total)))
        w = min(w, b - a)
        off = a + int(rng.integers(0, b - a - w + 1))
        idx.append(np.arange(off, off + w))
        new_bounds.append(new_bounds[-1] + w)
    idx = np.concatenate(idx)
    window = {k: v[idx] for k, v in data.items()
              if not k.startswith("_") and isinstance(v, np.ndarray) and len(v) == total}
    return window, np.array(new_bounds)


def chain_paths(flow, max_len):
    """Greedy path cover of a transition-flow matrix (``flow[i, j]``, i ≠ j, ≥ 0): links taken
    strongest first by ``flow_ij / √(out_i · in_j)``, each node at most one successor and one
    predecessor, no cycles, no path longer than ``max_len``. Returns the paths (lists of nodes,
    in order), every node in exactly one."""
    K = len(flow)
    out, inn = flow.sum(1), flow.sum(0)
    score = flow / np.sqrt(np.maximum(out[:, None] * inn[None, :], 1e-300))
    np.fill_diagonal(score, 0.0)
    succ, pred = np.full(K, -1), np.full(K, -1)
    size = np.ones(K, dtype=np.int64)  # path length, valid at a path's head
    head = np.arange(K)  # head of each node's path
    for idx in np.argsort(-score, axis=None, kind="stable"):
        i, j = divmod(int(idx), K)
        if score[i, j] <= 0:
            break
        if succ[i] >= 0 or pred[j] >= 0 or head[i] == j or size[head[i]] + size[j] > max_len:
            continue
        succ[i], pred[j] = j, i
        h = head[i]
        size[h] += size[j]
        k = j
        while k >= 0:
            head[k] = h
            k = succ[k]
    paths = []
    for h in np.flatnonzero(pred < 0):
        p = [int(h)]
        while succ[p[-1]] >= 0:
            p.append(int(succ[p[-1]]))
        paths.append(p)
    return paths


def params_from_states(em, state, spans, data):
    """First-fit parameters from a hard state path over all frames (``spans`` = sequences):
    emissions by the component's first fit, self-loops from the runs, π from branch entries."""
    M, N, K = em.n_branches, em.n_states, em.n_total
    T = len(state)
    R = np.zeros((T, K))
    R[np.arange(T), state] = 1.0
    stay = np.zeros(K)
    entries = np.zeros(M)
    for a, b in spans:
        s = state[a:b]
        same = s[1:] == s[:-1]
        np.add.at(stay, s[:-1][same], 1.0)
        br = s // N
        np.add.at(entries, br[np.r_[True, br[1:] != br[:-1]]], 1.0)
    occ = np.bincount(state, minlength=K).astype(float)
    selfloop = np.clip(stay / np.maximum(occ, 1.0), MIN_INIT_STAY, 0.95)
    entry = (entries + 1.0) / (entries + 1.0).sum()
    params = {"selfloop": selfloop, "entry": entry}
    params.update(em.m_step_emission(R, data, shrink=True))
    return params


def params_from_segments(em, segs, data, n_frames):
    """Initial parameters from a hard segmentation ``segs`` (per sequence, ``(start, stop, branch)``
    in global frame indices): each segment cut uniformly into N pieces assigned to its branch's
    states in order (as :func:`chunk_start` does with chunks)."""
    M, N, K = em.n_branches, em.n_states, em.n_total
    state = np.empty(n_frames, dtype=np.int64)
    pieces = np.zeros(K)
    counts = np.zeros(M)
    for seq in segs:
        for s, e, m in seq:
            cut = np.linspace(s, e, N + 1).round().astype(np.int64)
            for n in range(N):
                state[cut[n]:cut[n + 1]] = m * N + n
                pieces[m * N + n] += cut[n + 1] > cut[n]
            counts[m] += 1
    R = np.zeros((n_frames, K))
    R[np.arange(n_frames), state] = 1.0
    occ = R.sum(0)
    selfloop = np.clip(1.0 - pieces / np.maximum(occ, 1.0), MIN_INIT_STAY, 0.98)
    entry = (counts + 1e-3) / (counts + 1e-3).sum()
    params = {"selfloop": selfloop, "entry": entry}
    params.update(em.m_step_emission(R, data, shrink=True))
    return params
