"""Moves after EM converged (issue 9: a stronger start where it pays; issue 21: the truth's basin).

Ueda et al. (2000)'s split-and-merge, at the level of Viterbi segments of the parallel HMM Λ
(§3.1): merge two branches (a nearly empty one first, else the pair whose posterior occupancies
overlap most: Ueda's J_merge, normalised) and split a third in two (2-means on its segments' N-piece
summaries; the branch whose segments that separates most first), refit from that hard segmentation
(:func:`analysis.hmm.init.params_from_segments`). ``"shift"`` moves every branch boundary by one
state instead. Two moves at the level of states (Gaussian emissions; issue 21), each a new hard
state path refit by :func:`analysis.hmm.init.params_from_states`: :func:`state_move` merges two
neighbouring states of a branch and splits another in time (EM cannot move a state past its
neighbours), :func:`rest_state_move` shares a boundary's rest frames between the branch that
ends and the one that starts (gestures that leave from rest and return to it). :func:`refine`
tries the candidates of :func:`move_candidates` greedily. Every
function takes the fit's :class:`analysis.hmm.em.EM` as ``em``. Measurements behind the choices:
``bench/README.md`` (HMM history).

The state-level moves score thousands of small frame sets per round, so they share one memo of
:func:`hard_logliks` per path and batch the eigendecompositions, computing every number as one
call per set does, bit for bit: a fit's result does not depend on how its moves were computed
(``tests/test_hmm_rest.py`` holds them against their step-by-step definitions).
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.cluster.vq import kmeans2

from analysis.hmm.init import params_from_segments, params_from_states

__all__ = ["MOVES", "hard_loglik", "hard_logliks", "merge_split_move", "move_candidates", "refine",
           "rest_state_move", "shift_move", "split_gain", "state_move", "viterbi_segments"]

#: the values of ``ParallelHMM(moves=...)``
MOVES = ("shift", "merge_split", "states", "rest_states")
_MOVE_ROUNDS = 6  # rounds of moves after convergence (each stops at the first winner)
#: With the state-level moves (issue 21) a fit needs more rounds: each round moves one boundary.
_STATE_MOVE_ROUNDS = 10
#: rounds of hard alignment when :func:`state_move` cuts a state's runs in two
_ALIGN_ITERS = 4
#: names of the state-level candidates (:func:`move_candidates`)
_STATE_LEVEL = ("states", "rest-states-last", "rest-states-first", "rest-shift-last", "rest-shift-first")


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


def hard_loglik(X, floor):
    """Log-likelihood of the frames ``X`` (n, D) under their own ML Gaussian (covariance
    eigenvalues floored at ``floor``): the cost of one state in a hard assignment."""
    n, D = X.shape
    if n == 0:
        return 0.0
    d = X - X.mean(0)
    w = np.linalg.eigvalsh(d.T @ d / n)
    return float(-0.5 * n * (np.log(np.maximum(w, floor)).sum() + D * (1.0 + np.log(2 * np.pi))))


def _mean_cov(X):
    """Mean and ML covariance of the rows ``X`` (n, D), n >= 1: ``X.mean(0)`` (written as the sum
    and division it does, without its overhead on a few rows) and ``d.T @ d / n``."""
    n = len(X)
    mu = np.add.reduce(X, 0) / n
    d = X - mu
    return mu, d.T @ d / n


def hard_logliks(Xs, sets, floor):
    """:func:`hard_loglik` of ``Xs[f]`` for each index array ``f`` in ``sets``, bit for bit, as an
    array: each set's mean and covariance computed as there (:func:`_mean_cov`), the eigenvalues
    of all the sets from one stacked ``eigvalsh`` (LAPACK runs the same routine on each matrix)
    and the last line on the stacked rows. Tens of microseconds of numpy overhead per set fewer
    than one call each: the state-level moves score thousands of sets on a few frames each."""
    D = Xs.shape[1]
    n = np.array([len(f) for f in sets], dtype=np.int64)
    out = np.zeros(len(sets))  # an empty set costs 0, as in hard_loglik
    full = np.flatnonzero(n)
    if len(full) == 0:
        return out
    w = np.linalg.eigvalsh(np.stack([_mean_cov(Xs[sets[s]])[1] for s in full.tolist()]))
    out[full] = -0.5 * n[full] * (np.log(np.maximum(w, floor)).sum(1) + D * (1.0 + np.log(2 * np.pi)))
    return out


class _HardCosts:
    """:func:`hard_logliks` of frame sets of one data matrix, memoised by the indices.

    The moves of one :func:`move_candidates` call score the same sets again and again (the
    states' own frames and their neighbours' merges in :func:`state_move` and in each
    :func:`rest_state_move`, a state whose frames a step left alone). A key is the index array's
    length and bytes, in its order: the order of the frames sets the order of the sums."""

    def __init__(self, Xs, floor):
        self.Xs, self.floor, self._memo = Xs, floor, {}

    def __call__(self, sets):
        """The costs of the index arrays ``sets`` (int64, any order), an array of floats."""
        keys = [(len(f), f.tobytes()) for f in sets]
        todo = {k: f for k, f in zip(keys, sets) if k not in self._memo}
        if todo:
            self._memo.update(zip(todo, hard_logliks(self.Xs, list(todo.values()), self.floor)))
        return np.array([self._memo[k] for k in keys])


def _best_state_pair(frames, second, cost):
    """The (merge j into t, split k) of one branch with the largest gain of hard log-likelihood,
    ``(gain, (j, t, k))``; gain 0 and None when no pair gains. ``frames[n]``: the frames of the
    branch's state n; ``second[n]``: which of them the split gives the new state;
    ``cost``: a :class:`_HardCosts` of the fit's frames."""
    N = len(frames)
    pairs = [(j, t) for j in range(N) for t in (j - 1, j + 1) if 0 <= t < N]
    sets = (frames + [f[~s] for f, s in zip(frames, second)] + [f[s] for f, s in zip(frames, second)]
            + [np.concatenate([frames[j], frames[t]]) for j, t in pairs])
    c = cost(sets)
    own, first, last, merged = c[:N], c[N:2 * N], c[2 * N:3 * N], c[3 * N:]
    split = first + last - own
    best = (0.0, None)
    for (j, t), m in zip(pairs, merged):
        loss = m - own[j] - own[t]
        for k in range(N):
            if k not in (j, t) and split[k] + loss > best[0]:
                best = (split[k] + loss, (j, t, k))
    return best


def _gauss_logpdf(Xq, mu, w, V, floor):
    """Log-density of the rows ``Xq`` under the Gaussian of mean ``mu`` and covariance
    ``V diag(w) V^T`` (eigenvalues floored at ``floor``)."""
    w = np.maximum(w, floor)
    z = ((Xq - mu) @ V) / np.sqrt(w)
    return -0.5 * ((z ** 2).sum(1) + np.log(w).sum() + len(w) * np.log(2 * np.pi))


def _aligned_seconds(Xs, sets, floor, iters=_ALIGN_ITERS):
    """For the frames ``f`` of each state in ``sets`` (sorted global indices): whether each frame
    lies in the second part of its run when the state's runs are cut in two in time. From the
    halves of the runs, a few rounds of hard alignment (two ML Gaussians, the first and the
    second parts; each run cut where the pair scores highest, both parts at least one frame).
    A state of under 2 (D + 1) frames: the halves of its runs.

    A function of ``f`` alone (its runs are its stretches of consecutive frames), so that
    :func:`state_move` computes it once per frame set. The states run their rounds side by side
    only so that each round's eigendecompositions are one stacked ``eigh`` call (LAPACK runs the
    same routine on each matrix: the same bits as one call per state)."""
    D = Xs.shape[1]
    runs, secs = [], []
    for f in sets:
        starts = np.flatnonzero(np.concatenate(([True], f[1:] != f[:-1] + 1)))
        lens = np.diff(starts, append=len(f))
        pos = np.arange(len(f)) - np.repeat(starts, lens)
        last = np.repeat(np.maximum(lens - 2, 0), lens)  # the last valid cut index in the run
        runs.append((starts, lens, pos, last))
        secs.append(pos >= np.repeat((lens + 1) // 2, lens))  # the halves of the runs
    live = [i for i, f in enumerate(sets) if len(f) >= 2 * (D + 1)]
    Xf = {i: Xs[sets[i]] for i in live}
    for _ in range(iters):
        live = [i for i in live if (~secs[i]).sum() > D and secs[i].sum() > D]
        if not live:
            break
        fits = [_mean_cov(Xf[i][part]) for i in live for part in (~secs[i], secs[i])]
        w, V = np.linalg.eigh(np.stack([c for _, c in fits]))
        still = []
        for q, i in enumerate(live):
            (mu1, _), (mu2, _) = fits[2 * q], fits[2 * q + 1]
            gain = (_gauss_logpdf(Xf[i], mu1, w[2 * q], V[2 * q], floor)
                    - _gauss_logpdf(Xf[i], mu2, w[2 * q + 1], V[2 * q + 1], floor))
            starts, lens, pos, last = runs[i]
            cs = np.cumsum(gain)
            before = np.concatenate(([0.0], cs))[starts]  # the sum before each run
            pref = cs - np.repeat(before, lens)  # first part = frames 0..pos
            pref = np.where(pos <= last, pref, -np.inf)
            best = np.repeat(np.maximum.reduceat(pref, starts), lens)
            cut = np.minimum.reduceat(np.where(pref == best, pos, len(sets[i])), starts)
            new = pos > np.repeat(cut, lens)
            if not (new == secs[i]).all():
                secs[i] = new
                still.append(i)
        live = still
    return secs


def state_move(em, path, data, max_steps=None, cost=None):
    """Within-branch merge–split of states (issue 21), a hard local search: in every branch,
    merge a state into a neighbour and split another one in time (each of its runs cut in two,
    the first part stays, the second becomes a new state just after it; the states between move
    by one place; the cuts from the halves of the runs refined by a few rounds of hard alignment,
    :func:`_aligned_seconds`, since the halves alone underrate a split: issue 21), taking the
    (merge, split) pair with the largest gain of hard log-likelihood (each state's frames under
    their own ML Gaussian, :func:`hard_loglik`; ``cost``: the memo of them that
    :func:`move_candidates` shares between the moves of one path, else a new one), and repeat
    while a pair gains
    (at most ``max_steps`` times per branch, default N). EM from a hard segmentation leaves a
    branch with states aligned unlike the truth's — a state squeezed to one frame per visit beside
    one that spans several planted states — and EM cannot move a state past its neighbours; this
    move can. Returns the new state path, or None when no branch gains."""
    M, N = em.n_branches, em.n_states
    Xs = data["Xs"]
    floor = getattr(em.emission, "covar_floor", 1e-3)
    cost = _HardCosts(Xs, floor) if cost is None else cost
    halves = {}  # frame set (index bytes) -> its _aligned_seconds: most states survive a step
    new = path.copy()
    changed = False
    for m in range(M):
        for _ in range(N if max_steps is None else max_steps):
            frames = [np.flatnonzero(new == m * N + n) for n in range(N)]
            if any(len(f) == 0 for f in frames):
                break
            todo = [f for f in frames if f.tobytes() not in halves]
            halves.update((f.tobytes(), sec) for f, sec in zip(todo, _aligned_seconds(Xs, todo, floor)))
            second = [halves[f.tobytes()] for f in frames]
            gain, pair = _best_state_pair(frames, second, cost)
            if pair is None:
                break
            j, t, k = pair
            order = [n for n in range(N) if n != j]  # old state (or its half) at each new position
            pos = order.index(k)
            order[pos:pos + 1] = [k, -1 - k]  # -1 - k: the second halves of k's runs
            for new_n, old in enumerate(order):
                if old >= 0:
                    sel = frames[old] if old != k else frames[k][~second[k]]
                    if old == t:
                        sel = np.concatenate([sel, frames[j]])
                else:
                    sel = frames[k][second[k]]
                new[sel] = m * N + new_n
            changed = True
    return new if changed else None


def _rest_runs(loc, br, last):
    """For every segment start ``t`` of one sequence (a frame of local state 0 after one of local
    state ``last``; ``loc``, ``br``: the frames' local states and branches, in the orientation of
    :func:`rest_state_move`): the length of the run of frames before it that hold state ``last``
    of the branch of frame ``t - 1`` (frame 0 of the sequence never counts). ``(starts, lengths)``.

    Each run ends at its own start and begins after another frame of another state or branch, so
    the runs of different starts do not overlap (for ``last >= 1``)."""
    starts = np.flatnonzero((loc[1:] == 0) & (loc[:-1] == last)) + 1
    if len(starts) == 0:
        return starts, starts
    i = np.arange(len(loc))
    # the first frame of each run of one branch's state `last` (every other frame starts its own)
    begins = np.concatenate(([True], (loc[1:] != last) | (loc[:-1] != last) | (br[1:] != br[:-1])))
    first = np.maximum.accumulate(np.where(begins, i, 0))
    return starts, starts - np.maximum(first[starts - 1], 1)


def rest_state_move(em, path, data, bounds, which, share=0.5, cost=None):
    """Rest at both ends of every branch, at the level of states (issue 21).

    ``which = "last"``: the model holds a boundary's rest frames in the last state of the branch
    before it (and has a spare state inside every branch). The second half of every run of
    last-state frames becomes the first state of the next segment; in every branch the states
    move one place on, and the pair of neighbours (j − 1, j), j < N − 1, whose merge loses the
    least hard log-likelihood (:func:`hard_loglik`; ``cost`` as in :func:`state_move`) becomes
    one state. ``"first"`` is the mirror image (the rest held in first states: the first half of
    their runs closes the segment before). ``share = 1``: the whole run moves and every branch's
    states move one place, with no merge (a model that holds a boundary's two rest states both
    at the start of the next branch: the first of them becomes the last state of the branch
    before). Returns the new state path (the fit then starts from it,
    :func:`analysis.hmm.init.params_from_states`). Needs N >= 2."""
    M, N = em.n_branches, em.n_states
    Xs = data["Xs"]
    floor = getattr(em.emission, "covar_floor", 1e-3)
    cost = _HardCosts(Xs, floor) if cost is None else cost
    rev = which == "first"
    local = (N - 1 - path % N) if rev else path % N  # positions in the "last" orientation
    branch = path // N
    old_to_new = np.empty((M, N), dtype=np.int64)
    for m in range(M):
        if share >= 1:  # no merge: every state moves one place on but the last
            j = N - 1
        else:
            frames = [np.flatnonzero((branch == m) & (local == n)) for n in range(N)]
            c = cost(frames + [np.concatenate([frames[j - 1], frames[j]]) for j in range(1, N - 1)])
            own, merged = c[:N], c[N:]
            loss = [(merged[j - 1] - own[j - 1] - own[j], j) for j in range(1, N - 1)]
            j = max(loss)[1] if loss else 1
        old_to_new[m] = [n + 1 if n < j else n for n in range(N)]  # old j - 1 and j both land on j
    new_local = old_to_new[branch, local]
    for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist()):
        idx = np.arange(a, b)[::-1] if rev else np.arange(a, b)
        loc, br = local[idx], branch[idx]
        out = new_local[idx]
        starts, run = _rest_runs(loc, br, N - 1)
        half = run if share >= 1 else run // 2  # of the run of the last state before each start
        starts, half = starts[half > 0], half[half > 0]
        # the `half` frames just before each start join the next segment's first state
        moved = np.repeat(starts - half, half) + np.arange(half.sum()) - np.repeat(np.cumsum(half) - half, half)
        out[moved] = 0
        br[moved] = np.repeat(br[starts], half)
        new_local[idx] = out
        branch[idx] = br
    new_local = (N - 1 - new_local) if rev else new_local
    return branch * N + new_local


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


def move_candidates(em, gamma, segs, path, data, bounds, rng, *, moves, n_moves):
    """Candidate segmentations ``(name, segs)`` from the converged model's, most promising first.

    Merge–split ranking (issue 9): a pair holding a nearly empty branch (under a quarter of its
    fair share of the frames) ranks first, the empty one re-used for the split; then pairs by
    Ueda's posterior overlap (from ``gamma``, the last E-step's occupancies). Every branch (but
    nearly empty ones) is a split candidate, ranked by :func:`split_gain`; the (split, pair)
    combinations are tried in order of rank sum, so the best pairs of several splits come before
    the worse pairs of the first; at most ``n_moves`` merge–split candidates."""
    cands = []
    gaussian = "Xs" in data  # the state-level moves score frames under Gaussians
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
    # the state-level moves of one path score many of the same frame sets: one memo for all
    cost = _HardCosts(data["Xs"], getattr(em.emission, "covar_floor", 1e-3)) if gaussian else None
    if "states" in moves and gaussian:
        new = state_move(em, path, data, cost=cost)
        if new is not None:
            cands.append(("states", new))
    if "rest_states" in moves and gaussian and em.n_states >= 2:
        # a boundary's rest is shared between one branch's last state and the next one's first:
        # with one state per branch there is no such pair (and no candidate)
        cands += [("rest-states-last", rest_state_move(em, path, data, bounds, "last", cost=cost)),
                  ("rest-states-first", rest_state_move(em, path, data, bounds, "first", cost=cost)),
                  ("rest-shift-last", rest_state_move(em, path, data, bounds, "last", 1.0, cost=cost)),
                  ("rest-shift-first", rest_state_move(em, path, data, bounds, "first", 1.0, cost=cost))]
    return cands


def refine(em, run, data, bounds, rng, log, *, moves, n_moves, n_screen, max_iter,
           skip_branch_moves_after_states=True):
    """Greedy moves after convergence: each candidate runs ``n_screen`` EM iterations (8 when
    ``n_screen >= max_iter``); one that then beats the current model continues to ``max_iter``
    and replaces it if its final log-likelihood is higher by more than ``tol`` per frame. Rounds
    repeat until no candidate wins (at most 6; 10 with the state-level moves). With both kinds of
    moves (``skip_branch_moves_after_states``), the rounds after a state-level winner try only the
    state-level candidates (the branches' segments are nearly those on which the branch-level
    ones lost; ``bench/README.md``, issue 21). ``log`` receives one dict per candidate
    (``move``, ``ll_after_screen``, ``ll_final``, ``n_iter``, ``accepted``). Returns the run kept.

    Not done: dropping a candidate early when it trails the current model by more than its last
    EM gain times the screening iterations left — a candidate's gains can grow while EM re-sorts
    its branches, and an accepted move was lost that way."""
    n_frames = int(bounds[-1])
    screen = 8 if n_screen >= max_iter else max(1, n_screen)
    # the state-level moves score frames under Gaussians: other emissions keep the branch-level ones
    state_level = {"states", "rest_states"} & set(moves) if "Xs" in data else set()
    rounds = _STATE_MOVE_ROUNDS if state_level else _MOVE_ROUNDS
    branch_level = tuple(m for m in moves if m not in state_level)
    now = moves  # the candidates of this round
    for _ in range(rounds):
        current = run["monitor"][-1]
        segs, path = viterbi_segments(em, run["params"], data, bounds)
        won = False
        gamma = run["stats"]["gamma"]
        for name, new in move_candidates(em, gamma, segs, path, data, bounds, rng, moves=now, n_moves=n_moves):
            if isinstance(new, np.ndarray):  # a state path
                spans = list(zip(bounds[:-1].tolist(), bounds[1:].tolist()))
                cand = em.start(params_from_states(em, new, spans, data), data, bounds)
            else:
                cand = em.start(params_from_segments(em, new, data, n_frames), data, bounds)
            cand = em.run(cand, data, bounds, rng, screen)
            entry = {"move": name, "ll_after_screen": float(cand["monitor"][-1]), "ll_final": None}
            if cand["monitor"][-1] > current:
                cand = em.run(cand, data, bounds, rng, max_iter)
                entry["ll_final"] = float(cand["monitor"][-1])
            log.append(entry)
            entry["n_iter"] = len(cand["monitor"]) - 1
            if cand["monitor"][-1] > current + em.tol * n_frames:
                em.release(run)  # its γ was the candidates' source: nothing reads it any more
                run, won = cand, True
                entry["accepted"] = True
                break
            em.release(cand)
        if not won:
            break
        if skip_branch_moves_after_states and state_level and branch_level and name in _STATE_LEVEL:
            # after a state-level move the branches' segments are nearly those on which the
            # branch-level candidates lost: only state-level candidates from then on
            now = tuple(state_level)
    return run
