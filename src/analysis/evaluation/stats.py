"""Confidence intervals for paired differences: a moving-block bootstrap over time and draws.

A difference of a few percent between two systems of Table 1 means something only with its
spread. The spread has two sources: the test speech (another minute of the same speaker would
give other numbers) and the synthesis draws. :func:`moving_block_bootstrap` resamples both.

Definitions
-----------
Per-frame columns
    Every metric used for differences is a function of means of per-frame columns (ε_e: the
    per-frame Euclidean norm; ε_m: the per-frame Mahalanobis norm; the fixed-weight CCA: the
    frame moments ``[m, m·u, m·u², m·v, m·v², m·u·v]`` of the active mask m and the projections
    u, v; …), given as arrays ``(n_draws, n_frames, k)`` per test recording.
One bootstrap replicate
    (1) the draws are resampled with replacement (multinomial weights over the ``n_draws``
    independent synthesis draws); (2) each recording's time axis is rebuilt from
    ``round(T_r / block)`` blocks of ``block`` consecutive frames (default 150 = 5 s at 30 fps:
    longer than a gesture and than the serial correlation of the smoothed motion), with start
    frames drawn uniformly from ``0..T_r − 1`` and blocks wrapping round the end of the
    recording: the *circular* variant (Politis & Romano 1992) of Künsch's (1989) moving blocks,
    chosen because every frame is then equally likely to be drawn (plain moving blocks
    under-sample the first and last ``block`` frames, which biased the bootstrap mean of a
    10 s smoke recording — two blocks — by more than the interval's width). The same blocks and
    draw weights are used for every column, so paired systems stay paired.
    The replicate value is the column mean pooled over recordings, frames and draws.
Statistic
    ``mean`` is the statistic on the full data; ``ci_low``/``ci_high`` and ``p_value`` follow the
    one inference rule below, from the same replicates.
One inference rule (the only one in the package for bootstrapped differences)
    Of the ``n`` finite replicates Δ*, sorted ``r_(1) ≤ … ≤ r_(n)``, let ``c₋ = #{Δ* ≤ 0}`` and
    ``c₊ = #{Δ* ≥ 0}``. The two-sided p-value of "no difference" is
    ``p = min(1, 2·(1 + min(c₋, c₊)) / (1 + n))`` (the ``(1 + count) / (1 + n)`` convention: never
    0); the ``level`` (default 95 %) interval is ``[r_(j), r_(n+1−j)]`` with
    ``j = ⌈α(1 + n)/2 − 1⌉``, ``α = 1 − level`` — the percentile interval, its order statistic
    chosen so that **the interval excludes 0 exactly when p < α** (``r_(j) > 0`` ⇔ ``c₋ < j`` ⇔
    ``p < α``; the same on the upper side). With n = 1000, j = 25: ``[r_(25), r_(976)]``. An
    interpolated quantile (``np.quantile``) with that p-value can disagree: an interval
    [+0.020, +1.674] beside p = 0.052 (25 replicates ≤ 0 of 1000) is what it gave. Fewer than
    ``2/α`` replicates cannot reach p < α and are refused. ``α`` is rounded to 12 decimals, so
    that ``p < α`` means what it says for ``level = 0.95``. Every table that prints a verdict
    (Table 1, notebook 05b, ``metrics.json``; Table 2 with its cluster bootstrap) takes both
    numbers from :func:`inference`, and prints p with :func:`format_p`, which never rounds a
    p-value across α.
Coverage
    Measured on AR(1) series (the numbers are in bench/README.md): close to 95 % from ~40
    blocks (~3 min of test speech) on; below that the interval is slightly too narrow, as
    block-bootstrap intervals are known to be; the smoke corpus (10 s, 2 blocks) gives
    intervals for the schema only.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from numba import njit

from analysis.core.errors import ParameterError

__all__ = ["moving_block_bootstrap", "inference", "format_p", "difference_summary",
           "bootstrap_statistic"]


#: floats of one column chunk of :func:`moving_block_bootstrap`'s replicate sums (n_boot × draws
#: × columns): 2 MB, which stay in cache while the chunk's block sums are formed frame by frame
CHUNK_FLOATS = 1 << 18


def moving_block_bootstrap(series: Sequence, *, block: int = 150, n_boot: int = 1000,
                           rng=None, resample_draws: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Pooled column means and their moving-block bootstrap replicates.

    Parameters
    ----------
    series : list over recordings of ndarray, shape (n_draws, n_frames_r, k), or of a sequence
        of ndarrays, shapes (n_draws or 1, n_frames_r, k_j) with Σ k_j = k
        Per-frame columns of every recording (same ``n_draws`` and ``k``). Given as parts, the
        recording's columns are the parts side by side, a part with one draw standing for every
        draw (columns shared by all draws: never copied ``n_draws`` times).
    block : int
        Block length in frames (a recording shorter than that is one block).
    n_boot : int
        Number of replicates.
    rng : np.random.Generator or int
    resample_draws : bool
        Also resample the draws (default). Off: time blocks only.

    Returns
    -------
    point : ndarray, shape (k,)
        Means over all draws and frames (pooled over recordings, frame-weighted).
    reps : ndarray, shape (n_boot, k)
        The same means in each replicate.

    Notes
    -----
    Cost linear in frames × draws × columns + n_boot × blocks × draws × columns, memory beyond
    the input linear in n_boot × draws × columns (not in frames): the block sums (differences of
    cumulative sums, the circular tail included) are formed frame by frame in a ring of
    ``block + 1`` rows and added into the replicates that start a block there
    (:func:`_replicate_block_sums`), column chunk by column chunk. The frames × columns arrays
    the earlier version built (cumulative sums, block sums, and the transposed copy of the
    input: 0.5 GB each at 28 min of test speech, 127 columns × 10 draws) fell out of cache and
    grew 2.7× per doubling (bench/README.md, issue 23). Every sum runs in the order it ran
    there, so the result is bit-identical (``tests/test_bootstrap_scale.py``).
    """
    if not series:
        raise ParameterError("moving_block_bootstrap needs at least one recording")
    if not isinstance(block, (int, np.integer)) or block < 1:
        raise ParameterError(f"block={block!r} must be a positive number of frames")
    if not isinstance(n_boot, (int, np.integer)) or n_boot < 100:
        raise ParameterError(f"n_boot={n_boot!r}: use at least 100 bootstrap replicates")
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(
        0 if rng is None else rng)
    recs = [_parts(s, i) for i, s in enumerate(series)]
    D = max(p.shape[0] for p in recs[0])
    k = sum(p.shape[2] for p in recs[0])
    for i, parts in enumerate(recs):
        shape = (max(p.shape[0] for p in parts), parts[0].shape[1], sum(p.shape[2] for p in parts))
        if (shape[0] != D or shape[2] != k or any(p.shape[1] != shape[1] for p in parts)
                or any(p.shape[0] not in (1, D) for p in parts)):
            raise ParameterError(f"series[{i}] has shape {shape if len(parts) > 1 else parts[0].shape}"
                                 f"; expected ({D}, n_frames, {k})")
        if not all(np.all(np.isfinite(p)) for p in parts):
            raise ParameterError(f"series[{i}] contains NaN or inf")
    w = (rng.multinomial(D, np.full(D, 1.0 / D), size=n_boot).astype(np.float64)
         if resample_draws and D > 1 else np.ones((n_boot, D)))
    total = 0
    sums = np.zeros((n_boot, k))
    frames = 0
    for parts in recs:
        T = parts[0].shape[1]
        L = min(block, T)
        nb = max(1, int(round(T / L)))
        frames += nb * L
        starts = rng.integers(0, T, size=(n_boot, nb))
        # how often each replicate starts a block at each frame, by start frame (CSC order:
        # replicates ascending within a start, repeats counted)
        key, cnt = np.unique((starts * n_boot + np.arange(n_boot)[:, None]).ravel(),
                             return_counts=True)
        col_ptr = np.searchsorted(key // n_boot, np.arange(T + 1))
        rows, cnt = key % n_boot, cnt.astype(np.float64)
        rec_total = np.empty(k)
        for lo, part, c0, c1 in _column_chunks(parts, D, n_boot):
            kc = c1 - c0
            rec_total[lo:lo + kc] = np.broadcast_to(part[:, :, c0:c1], (D, T, kc)).sum(axis=(0, 1))
            R = np.zeros((n_boot, D * kc))                 # (replicate, (draw, column))
            _replicate_block_sums(part, c0, c1, D, L, col_ptr, rows, cnt, R)
            sums[:, lo:lo + kc] += np.einsum("bd,bdk->bk", w, R.reshape(n_boot, D, kc))
        total = total + rec_total
    point = total / (D * sum(parts[0].shape[1] for parts in recs))
    return point, sums / (D * frames)


@njit(cache=True, nogil=True)
def _replicate_block_sums(x, c0, c1, D, L, col_ptr, rows, cnt, R):
    """``R[b, d·kc + j] += Σ_s cnt(b, s) · BS[s, d, j]`` over start frames s ascending, with
    ``BS[s] = C[s + L] − C[s]``, C the cumulative sums over frames of ``x[:, :, c0:c1]`` with a
    zero first row and the first ``L − 1`` frames appended (circular blocks); ``x`` with one draw
    stands for ``D`` equal draws. C is kept in a ring of ``L + 1`` rows. The same operations, in
    the same order, as ``np.cumsum`` of the (T + L, D·kc) array, its row differences and the
    CSR product ``counts @ BS`` of the unchunked version."""
    T = x.shape[1]
    kc = c1 - c0
    W = D * kc
    ring = np.zeros((L + 1, W))
    bs = np.empty(W)
    single = x.shape[0] == 1
    nxt = 1                                   # next row of C to form
    for s in range(T):
        while nxt <= s + L:
            f = nxt - 1 if nxt <= T else nxt - 1 - T
            r, rp = nxt % (L + 1), (nxt - 1) % (L + 1)
            for d in range(D):
                dd = 0 if single else d
                for j in range(kc):
                    ring[r, d * kc + j] = ring[rp, d * kc + j] + x[dd, f, c0 + j]
            nxt += 1
        if col_ptr[s] == col_ptr[s + 1]:
            continue
        ra, rb = (s + L) % (L + 1), s % (L + 1)
        for q in range(W):
            bs[q] = ring[ra, q] - ring[rb, q]
        for jj in range(col_ptr[s], col_ptr[s + 1]):
            b = rows[jj]
            c = cnt[jj]
            for q in range(W):
                R[b, q] += c * bs[q]


def _parts(s, i: int) -> list[np.ndarray]:
    """One recording of :func:`moving_block_bootstrap`'s ``series`` as a list of 3-D float parts."""
    parts = [s] if isinstance(s, np.ndarray) else list(s)
    out = [np.asarray(p, dtype=np.float64) for p in parts]
    if not out or any(p.ndim != 3 for p in out):
        raise ParameterError(f"series[{i}] has shape {[np.shape(p) for p in parts]}; expected "
                             "(n_draws, n_frames, k) arrays")
    return out


def _column_chunks(parts: list[np.ndarray], D: int, n_boot: int):
    """``(first column, part, c0, c1)``: the columns ``c0:c1`` of each part, at most
    :data:`CHUNK_FLOATS` / (n_boot·D) at a time (at least 2: a 1-column chunk of a wider
    recording would be summed pairwise by numpy, not in frame order)."""
    width = max(2, CHUNK_FLOATS // max(1, D * n_boot))
    lo = 0
    for p in parts:
        kp = p.shape[2]
        c = 0
        while c < kp:
            e = c + width if kp - (c + width) >= 2 else kp    # no 1-column tail chunk
            yield lo + c, p, c, e
            c = e
        lo += kp


def inference(reps, level: float = 0.95) -> tuple[float, float, float]:
    """``(ci_low, ci_high, p_value)`` of bootstrap replicates by the one rule of the module
    docstring: the interval excludes 0 if and only if ``p_value < 1 − level``.

    Parameters
    ----------
    reps : array_like, shape (n,)
        The replicates of the statistic (non-finite ones are dropped).
    level : float
        The interval's coverage, in (0, 1).

    Returns
    -------
    ci_low, ci_high, p_value : float
        ``nan`` for all three when no replicate is finite.

    Raises
    ------
    ParameterError
        ``level`` outside (0, 1), or fewer finite replicates than ``2 / (1 − level)``.
    """
    if not 0 < level < 1:
        raise ParameterError(f"level={level!r}: give the interval's coverage in (0, 1), e.g. 0.95")
    r = np.asarray(reps, dtype=np.float64).ravel()
    r = np.sort(r[np.isfinite(r)])
    n = r.size
    if n == 0:
        return float("nan"), float("nan"), float("nan")
    alpha = round(1.0 - level, 12)  # 1 − 0.95 is 0.05000000000000004 in floating point
    j = int(np.ceil(alpha * (1 + n) / 2 - 1 - 1e-9))
    if j < 1:
        raise ParameterError(f"{n} bootstrap replicates cannot decide at level {level}: give "
                             f"n_boot ≥ {int(np.ceil(2 / alpha))}")
    c_le = int(np.sum(r <= 0))
    c_ge = int(np.sum(r >= 0))
    p = min(1.0, 2 * (1 + min(c_le, c_ge)) / (1 + n))
    return float(r[j - 1]), float(r[n - j]), float(p)


def format_p(p: float, alpha: float = 0.05) -> str:
    """``p`` with 3 decimals, more where 3 would round it across ``alpha`` (0.04995 → ``0.04995``,
    not ``0.050``), ``–`` when not finite: a printed p agrees with the interval beside it."""
    if not np.isfinite(p):
        return "–"
    for digits in range(3, 8):
        text = f"{p:.{digits}f}"
        if (float(text) < alpha) == (p < alpha):
            return text
    return f"{p:.3g}"


def difference_summary(point: float, reps: np.ndarray, level: float = 0.95) -> dict:
    """``{mean, ci_low, ci_high, p_value}`` of one bootstrapped difference (:func:`inference`)."""
    lo, hi, p = inference(reps, level)
    return {"mean": float(point), "ci_low": lo, "ci_high": hi, "p_value": p}


def bootstrap_statistic(statistic: Callable[[np.ndarray], np.ndarray], point: np.ndarray,
                        reps: np.ndarray) -> dict:
    """:func:`difference_summary` of ``statistic`` (a function of the column means, vectorised
    over the leading axis) applied to the point means and to every replicate."""
    return difference_summary(float(statistic(point[None])[0]), statistic(reps))
