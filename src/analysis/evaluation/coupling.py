"""Does prosody drive this head? Coupling diagnostics between the speech and the head motion.

Stage II (§3.2) can only learn a gesture–prosody relation that is in the data. These
diagnostics measure it *before* Stage II, from the Stage-I labels and the features alone (they
never look inside a model), each against a circular-shift null that keeps every statistic of
both streams and breaks only their timing.

Label coupling (:func:`label_coupling`)
    Frame-aligned mutual information I(ℓ^g; ℓ^p) in nats, plug-in estimate from the joint label
    counts at the gesture rate: ``I = Σ_ij p_ij log(p_ij / (p_i· p_·j))``. The null statistic is
    the same MI with the prosody labels circularly shifted by ``s`` frames, ``s`` drawn uniformly
    from ``[min_shift_s, T − min_shift_s]`` (default 2 s: longer than a gesture, so a shift breaks
    the alignment of every gesture with its own speech), ``n_shifts`` draws (default 500 ≥ 200),
    seeded. ``p_value = (1 + #{null ≥ mi}) / (1 + n_shifts)`` (one-sided, never 0), and
    ``null_q95`` is the critical value that same count implies (:func:`shift_test`): "``mi``
    exceeds ``null_q95``" ⇔ "``p_value`` < 0.05", one rule for both.
    Pooled over recordings, the joint counts of all recordings are summed at the same shift in
    frames (shift taken modulo each recording's length). The plug-in MI is biased upwards by
    about ``(K_g − 1)(K_p − 1) / (2T)`` nats; the shift null has the same bias, so the test is
    fair and ``mi − null_mean`` is the bias-corrected excess.
Lag profile
    The MI at lags −1 s..+1 s: ``mi[lag]`` pairs gesture frame t with prosody frame t − lag, so a
    positive lag means *gestures follow speech*. Computed circularly (the ≤ 1 s that wraps
    round is a negligible share of a recording of minutes; with 10 s smoke recordings up to
    10 %). ``best_lag_s`` maximises it; its significance is tested against the null of the
    maximum over the same window of lags around each null shift (``max_null_q95``,
    ``max_p_value``), so the look-elsewhere effect of choosing the lag is paid for.
    All shifts are computed at once: the joint counts at every circular shift are the circular
    cross-correlations of the label indicator sequences (FFT, O((K_g − 1)(K_p − 1) T log T); the
    last row and column from the margins), and the MI only at the shifts looked up (the null
    shifts with their lag windows, the profile): a number of shifts independent of T.
Continuous coupling (:func:`continuous_coupling`)
    First canonical correlation between windowed prosody and gesture features, with weights
    fitted once on the training recordings and scored on the test recordings (so the value is
    an out-of-sample correlation, not the optimistic in-sample ρ₁). Choices (the issue is
    silent): prosody f^p is brought to the gesture rate ``fps``; per frame t, ``X_t`` = mean and
    standard deviation of [P, ΔP, I] over the *active* frames of a centred window of ``window_s``
    (default 0.5 s; gap frames, filled with N(0, 1) noise by §2.2, never enter); frames whose
    own prosody is inactive, or whose window has fewer than 3 active frames, are dropped.
    ``Y_t`` = the gesture features f^g (§2.1: angles and their first differences) plus the mean
    angular speed per axis over the same window. Weights: ridge-regularised CCA
    (:func:`analysis.evaluation.metrics.fit_canonical_weights`). The null shifts the test
    recordings' prosody (features and active mask) circularly by ≥ ``min_shift_s`` and scores
    again with the same weights (``n_shifts`` draws, seeded); one-sided p-value as above.

What a non-significant result means: the speech and the head of this speaker are no more
aligned than the same speech played at another time. Stage II can then only learn the
marginal gesture statistics, and a prosody-driven system cannot be expected to beat its
shifted-prosody control (:mod:`analysis.evaluation.registry`).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from numba import njit
import scipy.fft
from scipy.fft import next_fast_len
from scipy.special import xlogy

from analysis.core.errors import ParameterError
from analysis.core.labels import entropy, label_stream, mutual_information
from analysis.features.gesture import gesture_features
from analysis.features.prosody import to_gesture_rate
from analysis.evaluation.metrics import fit_canonical_weights

__all__ = ["mutual_information", "entropy", "circular_xcorr", "circular_window_sums", "shifted_counts",
           "shift_test", "label_coupling", "continuous_coupling", "coupling_diagnostic", "correlation",
           "shifted_correlations"]


# ---------------------------------------------------------------------------- plug-in MI


def circular_xcorr(x: np.ndarray, y: np.ndarray, *, convolve: bool = False) -> np.ndarray:
    """``out[..., s] = Σ_t x[..., t] · y[..., (t − s) mod T]`` over the last axis (length T),
    for s = 0 … T − 1, the leading axes broadcast: by FFT. ``convolve=True``: the circular
    convolution ``Σ_t x[..., t] · y[..., (s − t) mod T]`` instead.

    An FFT's cost depends on the factors of its length: at a length with a large prime factor
    numpy's FFT is 4–6× slower than at a length of small factors (measured on 5 × 5 label
    streams: 34 ms at T = 50 400 = 2⁵·3²·5²·7, 127 ms at T = 50 401, 700 ms at T = 201 601),
    and a recording's frame count is whatever it is. So at a length that is a product of 2, 3,
    5, 7 and 11 (``scipy.fft.next_fast_len(T) == T``) the circular correlation is one FFT of
    length T, and otherwise the linear correlation at the next length ≥ 2T − 1 that is a
    product of 2, 3 and 5 (``next_fast_len(2T − 1, real=True)``), folded back onto T
    (``out[s] = lin[s] + lin[s − T]``): the same sums, a cost that grows with T alone.

    The transforms are scipy's (``scipy.fft``, pocketfft's C++ version), not numpy's: on 5 × 5
    label streams padded to 2T its cost per frame stayed flat from 7 to 56 minutes per
    recording, where numpy's grew (1.0 → 1.8 µs per frame at lengths with factors 7 and 11:
    the coupling diagnostic grew 2.3–2.6× per doubling in bench/bench_pipeline.py --scale,
    session 21). The padded length counts only 2, 3 and 5 for the same reason.
    """
    T = x.shape[-1]
    n = _fft_length(T)
    Y = scipy.fft.rfft(y, n=n, axis=-1)
    full = scipy.fft.irfft(scipy.fft.rfft(x, n=n, axis=-1) * (Y if convolve else np.conj(Y)),
                           n=n, axis=-1)
    return _fold(full, T, convolve)


def _fft_length(T: int) -> int:
    """The transform length of :func:`circular_xcorr` for sequences of T frames."""
    return T if next_fast_len(T) == T else next_fast_len(2 * T - 1, real=True)


def _fold(full: np.ndarray, T: int, convolve: bool = False) -> np.ndarray:
    """The circular sums at lags 0 … T − 1 from the inverse transform ``full`` (last axis of
    length :func:`_fft_length` (T)): itself at length T, else the linear sums folded back."""
    n = full.shape[-1]
    if n == T:
        return full
    out = full[..., :T].copy()  # the linear sums at lags 0 … T − 1, plus the wrapped-around ones:
    if convolve:
        out[..., :T - 1] += full[..., T:2 * T - 1]  # lag s + T, for s ≤ T − 2
    else:
        out[..., 1:] += full[..., n - T + 1:]  # lag s − T (stored at n − T + s), for s ≥ 1
    return out


def shifted_counts(g, p, n_g: int | None = None, n_p: int | None = None, *,
                   shifts=None) -> np.ndarray:
    """Joint label counts at every circular shift, or at the shifts ``shifts``.

    Parameters
    ----------
    shifts : array of int, optional
        The shifts wanted (any integers, taken mod T, in any order, repeats allowed); default
        every shift 0 … T − 1.

    Returns
    -------
    ndarray, shape (T, n_g, n_p) or (len(shifts), n_g, n_p), C-contiguous
        ``out[k, i, j] = #{t : g_t = i, p_{(t − s_k) mod T} = j}``: rounded FFT cross-correlations
        of the label indicators for i < n_g − 1 and j < n_p − 1 ((n_g − 1)(n_p − 1) inverse
        transforms, not n_g · n_p), the last row and column from the margins, which no shift
        changes (exact: the rounded counts are integers). Contiguous, so that one shift's table
        is one run of memory: :func:`label_coupling` reads tables at scattered shifts, and from
        the (n_g, n_p, T) layout of the FFTs each table was n_g · n_p reads T frames apart (out
        of cache for recordings of minutes). With ``shifts`` only their rows are kept, one
        gesture label's transforms at a time: :func:`label_coupling` needs a number of shifts
        that does not grow with T, and the whole (T, n_g, n_p) grid (10 MB a recording of 28
        minutes at 5 × 5 labels, 40 MB for four) outgrew the cache: the coupling grew 2.3–2.7×
        from 56 to 112 minutes of speech in session 21's scale runs.
    """
    g, p = label_stream(g, "gesture labels"), label_stream(p, "prosody labels")
    if g.size != p.size:
        raise ParameterError(f"gesture labels have {g.size} frames but prosody labels {p.size}")
    n_g = int(g.max() + 1 if n_g is None else n_g)
    n_p = int(p.max() + 1 if n_p is None else n_p)
    T = g.size
    rows = None
    if shifts is not None:
        rows = np.mod(np.asarray(shifts, dtype=np.int64).ravel(), max(T, 1))
    out = np.empty((T if rows is None else rows.size, n_g, n_p))
    a, b = n_g - 1, n_p - 1  # the last row and column follow from the margins
    if a and b and out.shape[0]:
        n = _fft_length(T)
        P = np.zeros((b, T))
        P[p[p < b], np.flatnonzero(p < b)] = 1.0       # one-hot of labels 0 … n_p − 2
        Pf = np.conj(scipy.fft.rfft(P, n=n, axis=-1))   # (n_p − 1, n // 2 + 1)
        for i in range(a):  # one gesture label at a time: the arrays of a row stay small
            cc = _fold(scipy.fft.irfft(scipy.fft.rfft((g == i).astype(np.float64), n=n) * Pf,
                                       n=n, axis=-1), T)  # (n_p − 1, T)
            if rows is not None:
                cc = cc[:, rows]
            np.rint(cc, out=cc)
            np.maximum(cc, 0.0, out=cc)
            out[:, i, :b] = cc.T
    # a circular shift moves no label: at every shift row i sums to #{g = i}, column j to #{p = j}
    out[:, :a, b] = np.bincount(g, minlength=n_g)[:a] - out[:, :a, :b].sum(axis=2)
    out[:, a, :] = np.bincount(p, minlength=n_p)[:n_p] - out[:, :a, :].sum(axis=1)
    return out


#: Shifts whose MI :func:`_mi_of_tables` computes at once: the count tables of a block (4096 ×
#: n_g × n_p) stay in cache, where the whole grid's (T × n_g × n_p, 10 MB a recording at 28 min
#: and 5 × 5 labels) did not, and the step grew 2.3× per doubling of the speech.
SHIFT_BLOCK = 4096


def _mi_of_tables(tables: np.ndarray) -> np.ndarray:
    """``mutual_information_from_counts(tables)`` for count tables (n_shifts, n_g, n_p) of one
    pair of streams at several circular shifts, the same numbers bit for bit, sooner.

    A circular shift moves neither stream's labels, so the margins (``n``, ``Σ c_i· log c_i·``,
    ``Σ c_·j log c_·j``) are the same at every shift: they are computed once, from the first
    shift's table, and only ``Σ c log c`` per shift, by looking the integer counts up in a table
    of ``k log k`` (``xlogy``, as :func:`~analysis.core.labels.mutual_information_from_counts`),
    one :data:`SHIFT_BLOCK` of shifts at a time.
    """
    first = np.asarray(tables[0], dtype=np.float64)
    n = first.sum()
    ci, cj = first.sum(axis=-1), first.sum(axis=-2)
    margins_i, margins_j = xlogy(ci, ci).sum(), xlogy(cj, cj).sum()
    k = np.arange(int(n) + 1, dtype=np.float64)
    klogk = xlogy(k, k)
    out = np.empty(tables.shape[0])
    for a in range(0, tables.shape[0], SHIFT_BLOCK):
        c = tables[a:a + SHIFT_BLOCK].astype(np.intp)
        h = klogk[c].sum(axis=(-2, -1)) - margins_i - margins_j
        out[a:a + SHIFT_BLOCK] = np.maximum(h / n + np.log(n), 0.0)
    return out


def _null_shifts(n_frames_min: int, fps: float, n_shifts: int, min_shift_s: float,
                 rng: np.random.Generator) -> np.ndarray:
    lo = int(np.ceil(min_shift_s * fps))
    hi = n_frames_min - lo
    if hi < lo:
        raise ParameterError(
            f"min_shift_s={min_shift_s} needs recordings of at least {2 * min_shift_s:g} s; the "
            f"shortest has {n_frames_min / fps:.1f} s: lower min_shift_s or use longer recordings")
    return rng.integers(lo, hi + 1, size=n_shifts)


#: Level of every verdict of this module: "exceeds the null's 95 % critical value" ⇔ p < ALPHA.
ALPHA = 0.05
#: Null values within this much of the statistic count as ties (≥ it): equal counts reached
#: through different FFT shifts can differ in the last bits.
TIE_TOL = 1e-12


def shift_test(stat: float, null: np.ndarray, alpha: float = ALPHA) -> tuple[float, float]:
    """The one rule of this module: one-sided shift-null p-value and the critical value it implies.

    ``p = (1 + #{null_i + TIE_TOL ≥ stat}) / (1 + n)``. The critical value is the order statistic
    of ``null + TIE_TOL`` that this p crosses: with ``m`` the largest count ``c`` with
    ``(1 + c) / (1 + n) < alpha`` (the most null values at or above ``stat`` that still give
    ``p < alpha``), it is the (m+1)-th largest of
    ``null + TIE_TOL``, and ``stat > critical`` ⇔ ``p < alpha`` for every ``stat`` — ties and
    small ``n`` included — by construction, because both count the same shifted values. When
    ``n`` is too small for any p below ``alpha`` (``n < 1/alpha − 1``) the critical value is
    ``+inf``. (``np.quantile(null, 0.95)``, used before, interpolates between order statistics
    and could disagree with p at ties.)

    Returns
    -------
    p_value, critical : float
    """
    t = np.sort(np.asarray(null, dtype=np.float64) + TIE_TOL)[::-1]
    p = float((1 + np.sum(t >= stat)) / (1 + t.size))
    counts = np.arange(t.size + 1)  # m from the same floating-point expression as p
    allowed = counts[(1 + counts) / (1 + t.size) < alpha]
    if allowed.size == 0:
        return p, float("inf")
    m = int(allowed.max())
    return p, float(t[m]) if m < t.size else float("-inf")


def _summary(mi: float, null: np.ndarray) -> dict:
    p, critical = shift_test(mi, null)
    return {"mi": float(mi), "null_mean": float(null.mean()), "null_q95": critical,
            "p_value": p, "null": null.round(8).tolist()}


def _check_common(n_shifts, min_shift_s, fps):
    if not isinstance(n_shifts, (int, np.integer)) or n_shifts < 200:
        raise ParameterError(f"n_shifts={n_shifts!r}: the shift null needs at least 200 shifts")
    if not min_shift_s > 0:
        raise ParameterError(f"min_shift_s={min_shift_s!r} must be > 0 (seconds)")
    if not fps > 0:
        raise ParameterError(f"fps={fps!r} must be a positive frame rate")


def label_coupling(gesture_labels: Sequence, prosody_labels: Sequence, *, ids=None,
                   fps: float = 30.0, n_shifts: int = 500, min_shift_s: float = 2.0,
                   max_lag_s: float = 1.0, n_gesture: int | None = None,
                   n_prosody: int | None = None, rng=None) -> dict:
    """Mutual information of ℓ^g and ℓ^p per recording and pooled, with its shift null.

    Parameters
    ----------
    gesture_labels, prosody_labels : list of ndarray, shape (n_frames_r,), int
        Stage-I labels of each recording at the gesture rate (same length per recording).
    ids : list of str, optional
        Recording ids (default ``"0", "1", ...``).
    fps : float
        Frame rate of the label streams.
    n_shifts : int, >= 200
    min_shift_s : float
        Smallest circular shift of the null, seconds.
    max_lag_s : float
        Half-width of the lag profile, seconds.
    rng : np.random.Generator or int
        Draws the null shifts (default ``default_rng(0)``).

    Returns
    -------
    dict
        ``per_recording[id]`` and ``pooled``, each ``{mi, null_mean, null_q95, p_value, null,
        entropy_gesture, entropy_prosody, n_frames, lag_profile}``; ``lag_profile`` =
        ``{lags_s, mi, best_lag_s, best_mi, max_null_q95, max_p_value}``; plus ``n_shifts``,
        ``min_shift_s``, ``fps``, ``units: "nats"``.
    """
    _check_common(n_shifts, min_shift_s, fps)
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(
        0 if rng is None else rng)
    g_list = [label_stream(g, f"gesture labels[{i}]") for i, g in enumerate(gesture_labels)]
    p_list = [label_stream(p, f"prosody labels[{i}]") for i, p in enumerate(prosody_labels)]
    if not g_list or len(g_list) != len(p_list):
        raise ParameterError(f"got {len(g_list)} gesture and {len(p_list)} prosody label streams; "
                             "pass one of each per recording")
    ids = [str(i) for i in range(len(g_list))] if ids is None else [str(i) for i in ids]
    n_g = int(max(g.max() for g in g_list) + 1 if n_gesture is None else n_gesture)
    n_p = int(max(p.max() for p in p_list) + 1 if n_prosody is None else n_prosody)
    T = np.array([g.size for g in g_list])
    shifts = _null_shifts(int(T.min()), fps, n_shifts, min_shift_s, rng)
    L = int(round(max_lag_s * fps))
    lags = np.arange(-L, L + 1)

    # the shifts whose MI is looked up below, each computed once: the null shifts and the lag
    # window around each, the lag profile and 0 — at most n_shifts · (2L + 1) + 2L + 1 whatever
    # the recordings' length (every shift from −L to T_min + L before session 21: a cost that
    # grew with T on top of the FFTs'); each recording's count tables at those shifts only (mod
    # its length), and the pooled tables their sum
    needed = np.unique(np.concatenate([lags, (shifts[:, None] + lags[None, :]).ravel()]))
    counts = [shifted_counts(g, p, n_g, n_p, shifts=needed) for g, p in zip(g_list, p_list)]

    def one(tables, g_all, p_all, n_frames):
        table = _mi_of_tables(tables)
        mi_all = lambda s: table[np.searchsorted(needed, np.asarray(s))]  # noqa: E731
        mi0 = float(mi_all(np.array([0]))[0])
        null = mi_all(shifts)
        prof = mi_all(lags)
        # maximum over the lag window around every null shift: the null of choosing the lag
        win = mi_all((shifts[:, None] + lags[None, :]).ravel()).reshape(shifts.size, lags.size)
        max_null = win.max(axis=1)
        best = int(np.argmax(prof))
        max_p, max_crit = shift_test(float(prof[best]), max_null)
        out = _summary(mi0, null)
        out.update(entropy_gesture=entropy(g_all), entropy_prosody=entropy(p_all),
                   n_frames=int(n_frames),
                   lag_profile={"lags_s": (lags / fps).round(6).tolist(),
                                "mi": prof.round(8).tolist(),
                                "best_lag_s": float(lags[best] / fps), "best_mi": float(prof[best]),
                                "max_null_q95": max_crit, "max_p_value": max_p})
        return out

    per = {}
    for rid, c, g, p in zip(ids, counts, g_list, p_list):
        per[rid] = one(c, g, p, g.size)
    pooled = one(sum(counts), np.concatenate(g_list), np.concatenate(p_list), T.sum())
    return {"per_recording": per, "pooled": pooled, "n_shifts": int(n_shifts),
            "min_shift_s": float(min_shift_s), "fps": float(fps), "units": "nats"}


# ---------------------------------------------------------------------------- continuous CCA


def circular_window_sums(a: np.ndarray, half: int) -> np.ndarray:
    """``out[t] = Σ_{j=−half..half} a[(t + j) mod T]`` along axis 0 (T = ``a.shape[0]``), every
    frame once when the window is as long as the recording (2·half + 1 ≥ T).

    By cumulative sums over ``a`` padded circularly with ``half`` frames at each end: O(T) for
    any T. Choice (issue 23): it replaces the circular convolution by FFT with a box kernel,
    whose cost grew 2.3–2.7× per doubling between 14- and 28-minute recordings on the 2-core
    Zen 5 box (the FFT's arrays leave the cache). The two agree to about 1e-12 relative: the
    cumulative sums' rounding grows with T · max|a| as the FFT's does with log T."""
    a = np.asarray(a, dtype=np.float64)
    T = a.shape[0]
    if 2 * half + 1 >= T:
        return np.broadcast_to(a.sum(axis=0), a.shape).copy()
    padded = np.concatenate([a[T - half:], a, a[:half]]) if half else a
    c = np.zeros((T + 2 * half + 1,) + a.shape[1:])
    np.cumsum(padded, axis=0, out=c[1:])
    return c[2 * half + 1:] - c[:T]


def _window_mean(x: np.ndarray, w: np.ndarray, half: int) -> tuple[np.ndarray, np.ndarray]:
    """Circular centred window sums of w·x and of w (w: weights (T,), x: (T, d))."""
    return circular_window_sums(x * w[:, None], half), circular_window_sums(w, half)


def _prosody_windows(pros30: np.ndarray, active30: np.ndarray, half: int
                     ) -> tuple[np.ndarray, np.ndarray]:
    """X_t = [mean, std] of prosody over the active frames of the window; valid-frame mask."""
    a = active30.astype(np.float64)
    s1, n = _window_mean(pros30, a, half)
    s2, _ = _window_mean(pros30 ** 2, a, half)
    n = np.rint(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = s1 / n[:, None]
        var = np.maximum(s2 / n[:, None] - mean ** 2, 0.0)
    valid = active30 & (n >= 3)
    X = np.concatenate([mean, np.sqrt(var)], axis=1)
    X[~valid] = 0.0
    return X, valid


def _gesture_windows(angles: np.ndarray, half: int, fps: float) -> np.ndarray:
    f = gesture_features(angles)
    speed = np.abs(f[:, 3:]) * fps
    s, n = _window_mean(speed, np.ones(speed.shape[0]), half)
    return np.concatenate([f, s / n[:, None]], axis=1)


def _to_gesture_rate(features100, active100, n_frames, prosody_rate, fps):
    """f^p (linear interpolation) and its active mask (nearest frame) at the gesture rate."""
    pros = to_gesture_rate(np.asarray(features100, dtype=np.float64), n_frames=n_frames,
                           src_rate=prosody_rate, dst_rate=fps, kind="features")
    act = to_gesture_rate(np.asarray(active100, dtype=bool), n_frames=n_frames,
                          src_rate=prosody_rate, dst_rate=fps, kind="labels").astype(bool)
    return pros, act


def correlation(u, v) -> float:
    """Pearson correlation of two equally long 1-D arrays; 0 where either is constant (the
    statistic of :func:`continuous_coupling`)."""
    u, v = u - u.mean(), v - v.mean()
    d = np.sqrt((u @ u) * (v @ v))
    return float(u @ v / d) if d > 0 else 0.0


@njit(cache=True, nogil=True)
def _moments_at_shifts(a, au, v, shifts):
    """Per shift s (0 ≤ s < T): ``Σ_t a[t−s] v[t]``, ``Σ_t a[t−s] v[t]²``, ``Σ_t au[t−s] v[t]``
    (indices mod T), in two contiguous runs of t each."""
    T = v.size
    out = np.zeros((shifts.size, 3))
    for k in range(shifts.size):
        s = shifts[k]
        m1 = m2 = m3 = 0.0
        for t in range(s):
            j = t - s + T
            x = a[j] * v[t]
            m1 += x
            m2 += x * v[t]
            m3 += au[j] * v[t]
        for t in range(s, T):
            j = t - s
            x = a[j] * v[t]
            m1 += x
            m2 += x * v[t]
            m3 += au[j] * v[t]
        out[k, 0], out[k, 1], out[k, 2] = m1, m2, m3
    return out


def shifted_correlations(u_parts, valid_parts, v_all, shifts) -> np.ndarray:
    """:func:`correlation` of u and v over the valid frames, with u and its mask rolled by
    every shift at once: the shift null of :func:`continuous_coupling`.

    Per recording the moments that depend on the shift are summed directly at each of the
    ``shifts`` (:func:`_moments_at_shifts`): ``Σ_t m[t−s] v[t]``, ``Σ_t m[t−s] v[t]²``,
    ``Σ_t (m·u)[t−s] v[t]``; the moments of u alone do not depend on s. Identical (to rounding)
    to ``correlation(roll(u, s)[mask], v[mask])`` per shift, with u and the mask rolled within
    each recording and concatenated. Choice (issue 23): O(n_shifts · T), exactly linear in the
    frames, where the cross-correlations at all T shifts by FFT (three per recording) grew
    2.3–2.7× per doubling between 14- and 28-minute recordings on the 2-core Zen 5 box; at
    the null's 500 shifts the two cost about the same.

    Parameters
    ----------
    u_parts : list of ndarray, shape (T_r,)
        The prosody projection of each recording.
    valid_parts : list of ndarray, shape (T_r,) bool
        Each recording's valid frames (rolled with u).
    v_all : ndarray, shape (Σ T_r,)
        The gesture projection of all recordings, concatenated (never rolled).
    shifts : ndarray of int, shape (n_shifts,)
        Circular shifts in frames (taken modulo each recording's length).

    Returns
    -------
    ndarray, shape (n_shifts,)
    """
    shifts = np.asarray(shifts, dtype=np.int64)
    n = su = suu = 0.0
    sv = svv = suv = 0.0
    off = 0
    for u, m in zip(u_parts, valid_parts):
        u = np.asarray(u, dtype=np.float64)
        a = np.asarray(m).astype(np.float64)
        v = np.ascontiguousarray(v_all[off:off + u.size], dtype=np.float64)
        off += u.size
        n, su, suu = n + a.sum(), su + (a * u).sum(), suu + (a * u * u).sum()
        mom = _moments_at_shifts(a, a * u, v, np.mod(shifts, u.size))
        sv, svv, suv = sv + mom[:, 0], svv + mom[:, 1], suv + mom[:, 2]
    cov = suv - su * sv / n
    den = np.sqrt(np.maximum(suu - su * su / n, 0.0) * np.maximum(svv - sv * sv / n, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, cov / den, 0.0)


def continuous_coupling(train: Sequence, test: Sequence, *, fps: float = 30.0,
                        prosody_rate: float = 100.0, window_s: float = 0.5, reg: float = 1e-3,
                        n_shifts: int = 500, min_shift_s: float = 2.0, rng=None) -> dict:
    """Out-of-sample first canonical correlation of windowed prosody and gesture features.

    Parameters
    ----------
    train, test : list of (angles, prosody, active)
        ``angles`` (n_frames, 3) degrees at ``fps``; ``prosody`` f^p (n, 3) at ``prosody_rate``;
        ``active`` (n,) bool, the active-utterance mask of §2.2.
    window_s : float
        Window length (centred) in seconds.
    reg : float
        Ridge of the canonical weights (:func:`fit_canonical_weights`).

    Returns
    -------
    dict
        ``{rho_train, rho_test, null_mean, null_q95, p_value, null, per_recording: {i: rho},
        n_train_frames, n_test_frames, window_s}``.
    """
    _check_common(n_shifts, min_shift_s, fps)
    if not window_s > 0:
        raise ParameterError(f"window_s={window_s!r} must be > 0 seconds")
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(
        0 if rng is None else rng)
    half = max(1, int(round(window_s * fps / 2)))

    def prep(items, what):
        out = []
        for i, (ang, pros, act) in enumerate(items):
            ang = np.asarray(ang, dtype=np.float64)
            pros_g, act_g = _to_gesture_rate(pros, act, ang.shape[0], prosody_rate, fps)
            X, valid = _prosody_windows(pros_g, act_g, half)
            if not valid.any():
                raise ParameterError(f"{what} recording {i} has no active prosody frames")
            out.append((X, valid, _gesture_windows(ang, half, fps)))
        if not out:
            raise ParameterError(f"continuous_coupling needs at least one {what} recording")
        return out

    tr, te = prep(train, "train"), prep(test, "test")
    Xtr = np.concatenate([X[v] for X, v, _ in tr])
    Ytr = np.concatenate([Y[v] for _, v, Y in tr])
    w = fit_canonical_weights(Xtr, Ytr, reg=reg)
    v_all = np.concatenate([Y for _, _, Y in te]) @ w.b   # gesture projection is fixed
    u_parts = [X @ w.a for X, _, _ in te]
    valid_parts = [v for _, v, _ in te]
    u_all, valid_all = np.concatenate(u_parts), np.concatenate(valid_parts)
    rho_test = correlation(u_all[valid_all], v_all[valid_all])
    per, off = {}, 0
    for i, (u, m) in enumerate(zip(u_parts, valid_parts)):
        per[str(i)] = correlation(u[m], v_all[off:off + u.size][m])
        off += u.size
    T_min = min(u.size for u in u_parts)
    shifts = _null_shifts(T_min, fps, n_shifts, min_shift_s, rng)
    null = shifted_correlations(u_parts, valid_parts, v_all, shifts)
    out = _summary(rho_test, null)
    out["rho_test"] = out.pop("mi")
    out.update(rho_train=float(w.rho), per_recording=per, n_train_frames=int(Xtr.shape[0]),
               n_test_frames=int(valid_all.sum()), window_s=float(window_s))
    return out


def coupling_diagnostic(train: Sequence, test: Sequence, *, fps: float = 30.0,
                        prosody_rate: float = 100.0, n_shifts: int = 500,
                        min_shift_s: float = 2.0, seed: int = 0, n_gesture=None,
                        n_prosody=None) -> dict:
    """Everything of this module for ``metrics.json["coupling"]``.

    Parameters
    ----------
    train, test : list of dict
        Each ``{"id", "gesture_labels", "prosody_labels", "angles", "prosody", "active"}`` (labels
        at ``fps``; the features as in :func:`continuous_coupling`).

    Returns
    -------
    dict
        ``{"labels": label_coupling(train), "continuous": continuous_coupling(train → test)}``.
        The label MI is computed on the training split (what Stage II learns from).
    """
    ss = np.random.SeedSequence([int(seed), 8])
    r1, r2 = (np.random.default_rng(s) for s in ss.spawn(2))
    lab = label_coupling([r["gesture_labels"] for r in train], [r["prosody_labels"] for r in train],
                         ids=[r["id"] for r in train], fps=fps, n_shifts=n_shifts,
                         min_shift_s=min_shift_s, n_gesture=n_gesture, n_prosody=n_prosody, rng=r1)
    cont = continuous_coupling([(r["angles"], r["prosody"], r["active"]) for r in train],
                               [(r["angles"], r["prosody"], r["active"]) for r in test], fps=fps,
                               prosody_rate=prosody_rate, n_shifts=n_shifts,
                               min_shift_s=min_shift_s, rng=r2)
    cont["per_recording"] = {r["id"]: v for r, v in zip(test, cont["per_recording"].values())}
    return {"labels": lab, "continuous": cont}
