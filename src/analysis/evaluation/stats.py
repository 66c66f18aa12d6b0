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
    ``mean`` is the statistic on the full data; ``ci_low``/``ci_high`` the 2.5 % / 97.5 %
    percentiles of its bootstrap replicates; ``p_value`` the two-sided bootstrap p-value of
    "no difference": ``min(1, 2·min(P*(Δ* ≤ 0), P*(Δ* ≥ 0)))`` with the ``(1 + count) /
    (1 + n_boot)`` convention. An interval that excludes 0 is the same as ``p_value < 0.05``
    up to the percentile rounding.
Coverage
    Measured on AR(1) series (the numbers are in bench/README.md): close to 95 % from ~40
    blocks (~3 min of test speech) on; below that the interval is slightly too narrow, as
    block-bootstrap intervals are known to be; the smoke corpus (10 s, 2 blocks) gives
    intervals for the schema only.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from scipy import sparse

from analysis.core.errors import ParameterError

__all__ = ["moving_block_bootstrap", "difference_summary", "bootstrap_statistic"]


def moving_block_bootstrap(series: Sequence[np.ndarray], *, block: int = 150, n_boot: int = 1000,
                           rng=None, resample_draws: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Pooled column means and their moving-block bootstrap replicates.

    Parameters
    ----------
    series : list of ndarray, shape (n_draws, n_frames_r, k)
        Per-frame columns of every recording (same ``n_draws`` and ``k``).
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
    """
    if not series:
        raise ParameterError("moving_block_bootstrap needs at least one recording")
    if not isinstance(block, (int, np.integer)) or block < 1:
        raise ParameterError(f"block={block!r} must be a positive number of frames")
    if not isinstance(n_boot, (int, np.integer)) or n_boot < 100:
        raise ParameterError(f"n_boot={n_boot!r}: use at least 100 bootstrap replicates")
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(
        0 if rng is None else rng)
    arrs = [np.asarray(s, dtype=np.float64) for s in series]
    D, k = arrs[0].shape[0], arrs[0].shape[2]
    for i, a in enumerate(arrs):
        if a.ndim != 3 or a.shape[0] != D or a.shape[2] != k:
            raise ParameterError(f"series[{i}] has shape {a.shape}; expected ({D}, n_frames, {k})")
        if not np.all(np.isfinite(a)):
            raise ParameterError(f"series[{i}] contains NaN or inf")
    total = sum(a.sum(axis=(0, 1)) for a in arrs)
    point = total / (D * sum(a.shape[1] for a in arrs))
    w = (rng.multinomial(D, np.full(D, 1.0 / D), size=n_boot).astype(np.float64)
         if resample_draws and D > 1 else np.ones((n_boot, D)))
    sums = np.zeros((n_boot, k))
    frames = 0
    for a in arrs:
        T = a.shape[1]
        L = min(block, T)
        nb = max(1, int(round(T / L)))
        frames += nb * L
        # frames × (draw, column), contiguous, with the first L − 1 frames appended (circular)
        A = np.empty((T + L, D * k))
        A[0] = 0.0
        A[1:T + 1] = a.transpose(1, 0, 2).reshape(T, D * k)
        A[T + 1:] = A[1:L]
        np.cumsum(A, axis=0, out=A)
        BS = A[L:] - A[:T]                                 # (T, D·k) block sums, start 0..T−1
        starts = rng.integers(0, T, size=(n_boot, nb))
        counts = sparse.csr_matrix((np.ones(n_boot * nb), (np.repeat(np.arange(n_boot), nb),
                                                           starts.ravel())), shape=(n_boot, T))
        R = counts @ BS                                    # (n_boot, D·k)
        sums += np.einsum("bd,bdk->bk", w, np.asarray(R).reshape(n_boot, D, k))
    return point, sums / (D * frames)


def difference_summary(point: float, reps: np.ndarray) -> dict:
    """``{mean, ci_low, ci_high, p_value}`` of one bootstrapped difference (module docstring)."""
    reps = np.asarray(reps, dtype=np.float64)
    reps = reps[np.isfinite(reps)]
    if reps.size == 0:
        return {"mean": float(point), "ci_low": float("nan"), "ci_high": float("nan"),
                "p_value": float("nan")}
    lo, hi = np.quantile(reps, [0.025, 0.975])
    n = reps.size
    p = 2 * min((1 + np.sum(reps <= 0)) / (1 + n), (1 + np.sum(reps >= 0)) / (1 + n))
    return {"mean": float(point), "ci_low": float(lo), "ci_high": float(hi),
            "p_value": float(min(1.0, p))}


def bootstrap_statistic(statistic: Callable[[np.ndarray], np.ndarray], point: np.ndarray,
                        reps: np.ndarray) -> dict:
    """:func:`difference_summary` of ``statistic`` (a function of the column means, vectorised
    over the leading axis) applied to the point means and to every replicate."""
    return difference_summary(float(statistic(point[None])[0]), statistic(reps))
