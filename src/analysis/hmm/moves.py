"""Moves after EM converged (issue 9: a stronger start where it pays): split-and-merge of branches.

Ueda et al. (2000)'s split-and-merge, at the level of Viterbi segments of the parallel HMM Λ
(§3.1): merge two branches (a nearly empty one first, else the pair whose posterior occupancies
overlap most: Ueda's J_merge, normalised) and split a third in two (2-means on its segments' N-piece
summaries; the branch whose segments that separates most first), refit from that hard segmentation
(:func:`analysis.hmm.init.params_from_segments`). ``"shift"`` moves every branch boundary by one
state instead. :func:`refine` tries the candidates of :func:`move_candidates` greedily. Every
function takes the fit's :class:`analysis.hmm.em.EM` as ``em``. Measurements behind the choices:
``bench/README.md`` (HMM history).
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.cluster.vq import kmeans2

from analysis.hmm.init import params_from_segments

__all__ = ["MOVES", "merge_split_move", "move_candidates", "refine", "shift_move", "split_gain",
           "viterbi_segments"]

#: the values of ``ParallelHMM(moves=...)``
MOVES = ("shift", "merge_split")
_MOVE_ROUNDS = 6  # rounds of moves after convergence (each stops at the first winner)


def viterbi_segments(em, params, data, bounds):
    """Viterbi segments ``(start, stop, branch)`` (global frame indices, per sequence) and the
    concatenated state path of the model ``params``."""
    em.emission.set_params(params)
    src, dst = em.topology.edges
    log_a, log_start, log_end = em.log_edges(params["selfloop"], params["entry"])
    segs, paths = [], []
    for a, b in zip(bounds[:-1], bounds[1:]):
        lb = em.log_b_rows(data, a, b)
        path = em.backend.viterbi(lb, src, dst, log_a, log_start, log_end)[1]
        paths.append(path)
        segs.append([(s + a, e + a, m) for s, e, m in em.topology.path_segments(path)])
    return segs, np.concatenate(paths)


def shift_move(segs, path, direction, n_states):
    """Move every branch boundary by one state: ``+1`` gives each segment's last-state frames to
    the next segment, ``-1`` each segment's first-state frames to the previous one (a model that
    put a pose shared by all branches at their ends instead of their starts, or vice versa)."""
    N = n_states
    out = []
    for seq in segs:
        seq = [list(x) for x in seq]
        for i in range(len(seq) - 1):
            a, b = seq[i], seq[i + 1]
            if direction > 0:
                cut = b[0]
                while cut - 1 > a[0] and path[cut - 1] % N == N - 1:
                    cut -= 1
            else:
                cut = a[1]
                while cut + 1 < b[1] and path[cut] % N == 0:
                    cut += 1
            a[1] = b[0] = cut
        out.append([tuple(x) for x in seq])
    return out


def merge_split_move(em, segs, data, i, j, k, rng):
    """Merge branch j into branch i and split branch k in two (k and j) by 2-means on its
    segments' summaries (Ueda et al. 2000's split-and-merge, at the level of segments); None when
    branch k has too few segments to split."""
    flat = [(s, e, m) for seq in segs for (s, e, m) in seq]
    mine = [c for c, (s, e, m) in enumerate(flat) if m == k]
    if len(mine) < 2:
        return None
    N = em.n_states
    pieces = np.array([np.linspace(flat[c][0], flat[c][1], N + 1).round() for c in mine], dtype=np.int64)
    pieces = np.maximum.accumulate(pieces, axis=1)
    ok = (np.diff(pieces, axis=1) > 0).all(1)
    if ok.sum() < 2:
        return None
    summ_ok = em.emission.loose_summaries(data, pieces[ok])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, lab = kmeans2(summ_ok, 2, minit="++", seed=rng)
    side = np.zeros(len(mine), dtype=np.int64)
    side[ok] = lab
    new_of = {c: (j if side[q] else k) for q, c in enumerate(mine)}
    out, c = [], 0
    for seq in segs:
        row = []
        for s, e, m in seq:
            row.append((s, e, new_of.get(c, i if m == j else m)))
            c += 1
        out.append(row)
    if not any(m == j for seq in out for _, _, m in seq):
        return None
    return out


def _segment_summaries(em, segs, data, m):
    """N-piece summaries of branch m's segments (those of at least N frames); None under 3."""
    N = em.n_states
    rows = [np.linspace(s, e, N + 1).round().astype(np.int64)
            for seq in segs for s, e, b in seq if b == m and e - s >= N]
    return None if len(rows) < 3 else em.emission.loose_summaries(data, np.array(rows))


def split_gain(em, segs, data, m, rng) -> float:
    """Scatter of branch m's segment summaries that 2-means removes (0 if too few segments).

    Absolute, not the fraction of the branch's scatter: a branch that holds two patterns has
    about twice the segments of one that holds one, so the fraction can rank such a double branch
    last while the absolute scatter removed ranks it first."""
    summ = _segment_summaries(em, segs, data, m)
    if summ is None:
        return 0.0
    sse1 = ((summ - summ.mean(0)) ** 2).sum()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cent, lab = kmeans2(summ, 2, minit="++", seed=rng)
    sse2 = ((summ - cent[lab]) ** 2).sum()
    return float(sse1 - sse2)


def move_candidates(em, gamma, segs, path, data, rng, *, moves, n_moves):
    """Candidate segmentations ``(name, segs)`` from the converged model's, most promising first.

    Merge–split ranking (issue 9): a pair holding a nearly empty branch (under a quarter of its
    fair share of the frames) ranks first, the empty one re-used for the split; then pairs by
    Ueda's posterior overlap (from ``gamma``, the last E-step's occupancies). Every branch (but
    nearly empty ones) is a split candidate, ranked by :func:`split_gain`; the (split, pair)
    combinations are tried in order of rank sum, so the best pairs of several splits come before
    the worse pairs of the first; at most ``n_moves`` merge–split candidates."""
    cands = []
    if "shift" in moves:
        cands += [("shift+1", shift_move(segs, path, +1, em.n_states)),
                  ("shift-1", shift_move(segs, path, -1, em.n_states))]
    if "merge_split" in moves and em.n_branches >= 3:
        M, N = em.n_branches, em.n_states
        # Ueda's merge criterion: the overlap of the two branches' posterior occupancies
        # (normalised), from the converged model's last E-step
        G = gamma.reshape(len(gamma), M, N).sum(2)
        J = G.T @ G
        d = np.sqrt(np.maximum(np.diag(J), 1e-300))
        J = J / d[:, None] / d[None, :]
        # a branch with under a quarter of its fair share of the frames is nearly empty: merging
        # it away costs nothing, so its pairs rank first (a converged fit can hold two true
        # branches in one model branch beside a nearly empty one: "merge the empty branch, split
        # the double one" must not wait behind the first split's pairs)
        share = G.sum(0) / max(G.sum(), 1e-300)
        tiny = share < 0.25 / M
        # (a, b): b is merged into a and then re-used for the split, so b is the nearly empty one
        pairs = sorted(((not (tiny[a] or tiny[b]), -J[a, b]) + ((b, a) if tiny[a] and not tiny[b] else (a, b))
                        for a in range(M) for b in range(a + 1, M)))
        # split criterion: the branch whose segments fall most clearly into two groups (the SSE
        # that 2-means on its segments' N-piece summaries removes): a branch that holds two patterns
        gains = np.array([split_gain(em, segs, data, m, rng) for m in range(M)])
        splits = [int(m) for m in np.argsort(-gains, kind="stable") if not tiny[m]]
        # candidates ranked by (split rank + pair rank): the best pairs of several splits come
        # before the worse pairs of the first
        combos = sorted((si + pi, si, pi) for si, kk in enumerate(splits)
                        for pi, (_, _, a, b) in enumerate(p for p in pairs if kk not in p[2:]))
        tried = 0
        for _, si, pi in combos:
            if tried >= n_moves:
                break
            kk = splits[si]
            _, _, a, b = [p for p in pairs if kk not in p[2:]][pi]
            new = merge_split_move(em, segs, data, a, b, kk, rng)
            if new is not None:
                cands.append((f"merge{a}{b}-split{kk}", new))
                tried += 1
    return cands


def refine(em, run, data, bounds, rng, log, *, moves, n_moves, n_screen, max_iter):
    """Greedy moves after convergence: each candidate runs ``n_screen`` EM iterations (8 when
    ``n_screen >= max_iter``); one that then beats the current model continues to ``max_iter``
    and replaces it if its final log-likelihood is higher by more than ``tol`` per frame. Rounds
    repeat until no candidate wins (at most 6). ``log`` receives one dict per candidate
    (``move``, ``ll_after_screen``, ``ll_final``, ``n_iter``, ``accepted``). Returns the run kept.

    Not done: dropping a candidate early when it trails the current model by more than its last
    EM gain times the screening iterations left — a candidate's gains can grow while EM re-sorts
    its branches, and an accepted move was lost that way."""
    n_frames = int(bounds[-1])
    screen = 8 if n_screen >= max_iter else max(1, n_screen)
    for _ in range(_MOVE_ROUNDS):
        current = run["monitor"][-1]
        segs, path = viterbi_segments(em, run["params"], data, bounds)
        won = False
        gamma = run["stats"]["gamma"]
        for name, new in move_candidates(em, gamma, segs, path, data, rng, moves=moves, n_moves=n_moves):
            cand = em.start(params_from_segments(em, new, data, n_frames), data, bounds)
            cand = em.run(cand, data, bounds, rng, screen)
            entry = {"move": name, "ll_after_screen": float(cand["monitor"][-1]), "ll_final": None}
            if cand["monitor"][-1] > current:
                cand = em.run(cand, data, bounds, rng, max_iter)
                entry["ll_final"] = float(cand["monitor"][-1])
            log.append(entry)
            entry["n_iter"] = len(cand["monitor"]) - 1
            if cand["monitor"][-1] > current + em.tol * n_frames:
                run, won = cand, True
                entry["accepted"] = True
                break
        if not won:
            break
    return run
