"""Objective evaluation of synthesised head motion (§5, Table 1, plus distribution metrics).

All functions take Euler angles as arrays of shape (n_frames, 3), degrees, ``[pitch, yaw, roll]``
at the gesture frame rate (``fps``, 30 by default); arrays of shape (n_frames, D) work the same way and a 1-D
array is one axis. Paired inputs must have the same number of frames
(:class:`~analysis.core.errors.ParameterError` names both lengths otherwise); NaN/inf is refused.

The paper's distances
    :func:`euclidean` (ε_e) and :func:`mahalanobis` (ε_m) compare the synthesised trajectory
    frame by frame with the original one. They reward a frozen head at the mean pose, so the
    issue adds metrics of the *distribution* of motion that a frozen head scores badly on:
Distribution metrics
    :func:`cca` (prosody–motion coupling; 0 for a frozen head), :func:`mean_jerk` (smoothness),
    :func:`velocity_hellinger` (distribution of angular speed) and :func:`frechet` (distribution
    of pose-window statistics).

:func:`evaluate` computes all of them with the key names of ``metrics.json``.
Speech timing (issue 24)
    The distances above score *where* the head is; these score *when and how much* it moves
    relative to the speech: ``speech_speed_corr`` (windowed angular speed against windowed
    intensity or pitch, active frames) and ``beat_align`` (BEAT/EMAGE's beat-alignment
    score: motion beats — minima of angular speed — against audio onsets,
    ``motion_beats``, ``audio_onsets``) live in :mod:`analysis.evaluation.timing`
    (they build on :func:`angular_speed`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.linalg import solve_triangular

from analysis.core.errors import ParameterError

__all__ = [
    "METRIC_NAMES",
    "euclidean",
    "mahalanobis",
    "cca",
    "CanonicalWeights",
    "fit_canonical_weights",
    "fit_motion_cca",
    "fixed_cca",
    "jerk_per_frame",
    "mean_jerk",
    "angular_speed",
    "velocity_hellinger",
    "window_statistics",
    "frechet",
    "gaussian_frechet",
    "original_parts",
    "evaluate",
]

#: keys of :func:`evaluate` (and of each system in ``metrics.json``)
METRIC_NAMES = ("euclidean", "mahalanobis", "cca", "jerk", "velocity_hellinger", "frechet")


# ---------------------------------------------------------------------------- validation


def _one(x, name: str, min_frames: int = 1) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise ParameterError(f"{name} must have shape (n_frames, n_axes), got {np.shape(x)}")
    if a.shape[0] < min_frames:
        raise ParameterError(f"{name} has {a.shape[0]} frames; this metric needs at least "
                             f"{min_frames}")
    if not np.all(np.isfinite(a)):
        bad = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
        raise ParameterError(f"{name} contains NaN or inf (first at frame {bad}); interpolate "
                             "or drop untracked frames before evaluating")
    return a


def _pair(orig, synth, min_frames: int = 1, names=("orig", "synth")):
    a, b = _one(orig, names[0]), _one(synth, names[1])
    if a.shape[0] != b.shape[0]:
        raise ParameterError(f"{names[0]} has {a.shape[0]} frames but {names[1]} has "
                             f"{b.shape[0]}; trim both to the same length")
    if a.shape[1] != b.shape[1]:
        raise ParameterError(f"{names[0]} has {a.shape[1]} axes but {names[1]} has {b.shape[1]}")
    if a.shape[0] < min_frames:
        raise ParameterError(f"{names[0]} and {names[1]} have {a.shape[0]} frames; this metric "
                             f"needs at least {min_frames}")
    return a, b


def _fps(fps) -> float:
    f = float(fps)
    if not np.isfinite(f) or f <= 0:
        raise ParameterError(f"fps={fps!r} must be a positive frame rate (frames per second)")
    return f


# ---------------------------------------------------------------------------- paper's ε_e, ε_m


def euclidean(orig, synth) -> float:
    """ε_e: mean over frames of the Euclidean norm of the angle difference (§5).

    Parameters
    ----------
    orig, synth : array_like, shape (n_frames, 3), degrees

    Returns
    -------
    float, degrees
        ``mean_k ‖orig_k − synth_k‖₂``.
    """
    a, b = _pair(orig, synth)
    return float(np.mean(np.linalg.norm(a - b, axis=1)))


def mahalanobis(orig, synth, cov=None) -> float:
    """ε_m: mean over frames of the Mahalanobis norm of the angle difference (§5).

    Parameters
    ----------
    orig, synth : array_like, shape (n_frames, 3), degrees
    cov : array_like, shape (3, 3), optional
        Covariance C (degrees²). Default: the sample covariance of ``orig`` (the original test
        angles; ``np.cov`` with ddof = 1). Pass a pooled covariance to compare across recordings.

    Returns
    -------
    float, dimensionless
        ``mean_k sqrt(d_kᵀ C⁻¹ d_k)`` with ``d_k = orig_k − synth_k``.

    Raises
    ------
    ParameterError
        If C is not symmetric positive definite (e.g. an angle is constant in ``orig``).
    """
    a, b = _pair(orig, synth, min_frames=1 if cov is not None else 2)
    D = a.shape[1]
    if cov is None:
        C = np.atleast_2d(np.cov(a, rowvar=False))
        what = "the covariance of orig (the original test angles)"
    else:
        C = np.asarray(cov, dtype=np.float64)
        what = "cov"
        if C.shape != (D, D):
            raise ParameterError(f"cov must have shape ({D}, {D}), got {C.shape}")
        if not np.all(np.isfinite(C)) or not np.allclose(C, C.T, rtol=1e-10, atol=0):
            raise ParameterError("cov must be finite and symmetric")
    w = np.linalg.eigvalsh(C)
    if w[0] <= 1e-12 * max(w[-1], 0.0) or w[-1] <= 0:
        raise ParameterError(
            f"{what} is singular or not positive definite (eigenvalues {w.tolist()}); an angle "
            "may be constant — pass cov= (e.g. the training-set covariance)"
        )
    L = np.linalg.cholesky(C)
    z = solve_triangular(L, (a - b).T, lower=True)  # L z = d  ⇒  ‖z‖² = dᵀ C⁻¹ d
    return float(np.mean(np.sqrt(np.sum(z * z, axis=0))))


# ---------------------------------------------------------------------------- CCA


def _whitener(X: np.ndarray, raw: np.ndarray, rtol: float, reg: float) -> np.ndarray:
    """Columns spanning the non-degenerate directions of centred X, scaled to unit variance."""
    n = X.shape[0]
    C = X.T @ X / n
    if reg:
        C = C + reg * np.trace(C) / C.shape[0] * np.eye(C.shape[0])
    w, V = np.linalg.eigh(C)
    # a constant column centred in floating point leaves ~1e-16·|x| of noise: drop it absolutely
    floor = (1e-9 * np.abs(raw).max()) ** 2
    keep = w > max(rtol * w[-1], floor, np.finfo(float).tiny)
    return V[:, keep] / np.sqrt(w[keep])


def cca(prosody, motion, motion_feature: str = "velocity", reg: float = 0.0,
        return_all: bool = False, rtol: float = 1e-10):
    """Canonical correlation between prosody features and head motion.

    Parameters
    ----------
    prosody : array_like, shape (n_frames, P)
        Prosody features at the gesture rate of ``motion``, e.g. f^p = [P, ΔP, I] downsampled.
    motion : array_like, shape (n_frames, 3), degrees
        Euler angles, same frames as ``prosody``.
    motion_feature : {"velocity", "angles"}
        ``"velocity"`` (default): angular velocity ``θ_k − θ_{k−1}`` for k = 1..n−1 paired with
        prosody frame k (frame 0 has no velocity and is dropped; prosody is thought to drive
        movement more than absolute pose, and a constant offset of the head cannot score).
        ``"angles"``: the angles themselves, all frames.
    reg : float, >= 0
        Ridge added to each covariance as ``reg · tr(C)/dim · I`` (0: plain CCA).
    return_all : bool
        Return all canonical correlations (descending) instead of the first.
    rtol : float
        Directions whose variance is below ``rtol`` times the largest are dropped (rank
        deficiency, e.g. a constant prosody channel).

    Returns
    -------
    float in [0, 1] (or ndarray of them)
        The first canonical correlation ρ₁ = max over projections a, b of corr(Xa, Yb).
        A frozen head (or constant prosody) has no variance to correlate and gets **0**
        (``return_all``: an empty array).
    """
    X0, Y0 = _one(prosody, "prosody"), _one(motion, "motion")
    if X0.shape[0] != Y0.shape[0]:
        raise ParameterError(f"prosody has {X0.shape[0]} frames but motion has {Y0.shape[0]}; "
                             "resample prosody to the gesture rate (30 fps) and trim both")
    if X0.shape[0] < 3:
        raise ParameterError(f"prosody and motion have {X0.shape[0]} frames; cca needs >= 3")
    if motion_feature == "velocity":
        X, Y = X0[1:], np.diff(Y0, axis=0)
    elif motion_feature == "angles":
        X, Y = X0, Y0
    else:
        raise ParameterError(f"motion_feature={motion_feature!r}: choose 'velocity' or 'angles'")
    if not reg >= 0:
        raise ParameterError(f"reg={reg!r} must be >= 0")
    Xc, Yc = X - X.mean(axis=0), Y - Y.mean(axis=0)
    Wx, Wy = _whitener(Xc, X, rtol, reg), _whitener(Yc, Y, rtol, reg)
    if Wx.shape[1] == 0 or Wy.shape[1] == 0:
        return np.zeros(0) if return_all else 0.0
    M = (Xc @ Wx).T @ (Yc @ Wy) / X.shape[0]
    rho = np.clip(np.linalg.svd(M, compute_uv=False), 0.0, 1.0)
    return rho if return_all else float(rho[0])


@dataclass
class CanonicalWeights:
    """First canonical pair fitted once: project ``X @ a`` and ``Y @ b``.

    Attributes
    ----------
    a : ndarray, shape (d_x,) ; b : ndarray, shape (d_y,)
        Canonical weights (unit variance projections on the fitting data).
    mean_x, mean_y : ndarray
        Means of the fitting data.
    rho : float
        First canonical correlation on the fitting data (in-sample).
    """

    a: np.ndarray
    b: np.ndarray
    mean_x: np.ndarray
    mean_y: np.ndarray
    rho: float

    def score(self, X, Y) -> float:
        """Pearson correlation of ``X @ a`` and ``Y @ b`` (the weights stay fixed)."""
        u0 = (np.asarray(X, dtype=float) - self.mean_x) @ self.a
        v0 = (np.asarray(Y, dtype=float) - self.mean_y) @ self.b
        u, v = u0 - u0.mean(), v0 - v0.mean()
        # a constant projection (a frozen head) centred in floating point leaves ~1e-16·|x| of
        # noise, whose "correlation" is arbitrary: such a side has no variance and scores 0
        if (np.abs(u).max(initial=0.0) <= 1e-9 * max(np.abs(u0).max(initial=0.0), 1e-300)
                or np.abs(v).max(initial=0.0) <= 1e-9 * max(np.abs(v0).max(initial=0.0), 1e-300)):
            return 0.0
        d = np.sqrt((u @ u) * (v @ v))
        return float(u @ v / d) if d > 0 else 0.0


def fit_canonical_weights(X, Y, reg: float = 1e-3, rtol: float = 1e-10) -> CanonicalWeights:
    """Weights of the first canonical correlation of X (n, d_x) and Y (n, d_y).

    Same estimator as :func:`cca` (ridge ``reg · tr(C)/dim · I`` on each covariance, degenerate
    directions dropped), returning the weights so that other data can be scored with them.
    A degenerate side (no variance) gives zero weights and ``rho = 0``.
    """
    X, Y = _one(X, "X", min_frames=3), _one(Y, "Y", min_frames=3)
    if X.shape[0] != Y.shape[0]:
        raise ParameterError(f"X has {X.shape[0]} rows but Y has {Y.shape[0]}")
    if not reg >= 0:
        raise ParameterError(f"reg={reg!r} must be >= 0")
    mx, my = X.mean(axis=0), Y.mean(axis=0)
    Xc, Yc = X - mx, Y - my
    Wx, Wy = _whitener(Xc, X, rtol, reg), _whitener(Yc, Y, rtol, reg)
    if Wx.shape[1] == 0 or Wy.shape[1] == 0:
        return CanonicalWeights(np.zeros(X.shape[1]), np.zeros(Y.shape[1]), mx, my, 0.0)
    M = (Xc @ Wx).T @ (Yc @ Wy) / X.shape[0]
    U, sv, Vt = np.linalg.svd(M)
    return CanonicalWeights(Wx @ U[:, 0], Wy @ Vt[0], mx, my, float(np.clip(sv[0], 0, 1)))


def _velocity_pairs(prosody, motion, active=None):
    X0, Y0 = _one(prosody, "prosody"), _one(motion, "motion")
    if X0.shape[0] != Y0.shape[0]:
        raise ParameterError(f"prosody has {X0.shape[0]} frames but motion has {Y0.shape[0]}; "
                             "resample prosody to the gesture rate (30 fps) and trim both")
    m = np.ones(X0.shape[0], bool) if active is None else np.asarray(active, bool)
    if m.shape != (X0.shape[0],):
        raise ParameterError(f"active has shape {m.shape}, expected ({X0.shape[0]},)")
    return X0[1:], np.diff(Y0, axis=0), m[1:]


def fit_motion_cca(prosody: list, motion: list, active: list | None = None,
                   reg: float = 1e-3) -> CanonicalWeights:
    """Fixed CCA weights for Table 1, fitted once on the training split's *true* motion.

    Parameters
    ----------
    prosody : list of ndarray, shape (n_frames_r, 3)
        f^p of each training recording at the gesture rate of its ``motion``.
    motion : list of ndarray, shape (n_frames_r, 3), degrees
        The training recordings' true angles; paired as in :func:`cca` (angular velocity
        ``θ_k − θ_{k−1}`` with prosody frame k).
    active : list of ndarray (n_frames_r,) bool, optional
        Active-utterance masks at the gesture rate: only active frames are used (the N(0, 1) gap fill of
        §2.2 carries no information about the speech, and a system that follows it must not
        score).
    """
    active = [None] * len(prosody) if active is None else active
    triples = [_velocity_pairs(p, m, a) for p, m, a in zip(prosody, motion, active)]
    if not triples:
        raise ParameterError("fit_motion_cca needs at least one training recording")
    X = np.concatenate([x[m] for x, _, m in triples])
    Y = np.concatenate([y[m] for _, y, m in triples])
    return fit_canonical_weights(X, Y, reg=reg)


def fixed_cca(weights: CanonicalWeights, prosody, motion, active=None) -> float:
    """Correlation of prosody and motion under weights fitted elsewhere (:func:`fit_motion_cca`).

    Unlike :func:`cca` the projection is not re-optimised for the motion being scored, so a
    system cannot raise its score by following whatever direction of the prosody it happens
    to track; compare a system's value with the original motion's (the gap ``|cca − cca_orig|``
    is what Table 1 ranks). Active frames only. Can be negative. A frozen head scores 0.
    """
    X, Y, m = _velocity_pairs(prosody, motion, active)
    if m.sum() < 3:
        raise ParameterError("fixed_cca needs at least 3 active frames")
    return weights.score(X[m], Y[m])


# ---------------------------------------------------------------------------- jerk and speed


def jerk_per_frame(angles, fps: float = 30.0) -> np.ndarray:
    """``‖Δ³θ_k‖₂ · fps³`` for k = 0..n−4 (deg/s³); :func:`mean_jerk` is its mean."""
    a = _one(angles, "angles", min_frames=4)
    return np.linalg.norm(np.diff(a, n=3, axis=0), axis=1) * _fps(fps) ** 3


def mean_jerk(angles, fps: float = 30.0) -> float:
    """Mean magnitude of the angular jerk.

    Parameters
    ----------
    angles : array_like, shape (n_frames, 3), degrees, n_frames >= 4
    fps : float
        Frame rate (frames per second).

    Returns
    -------
    float, degrees / s³
        ``mean_k ‖Δ³θ_k‖₂ · fps³`` with the third forward difference
        ``Δ³θ_k = θ_{k+3} − 3θ_{k+2} + 3θ_{k+1} − θ_k`` (k = 0..n−4).
        For ``θ(t) = a·t³`` this is exactly ``6|a|``.
    """
    a = _one(angles, "angles", min_frames=4)
    f = _fps(fps)
    return float(np.mean(np.linalg.norm(np.diff(a, n=3, axis=0), axis=1)) * f**3)


def angular_speed(angles, fps: float = 30.0) -> np.ndarray:
    """Angular speed per frame: ``‖θ_k − θ_{k−1}‖₂ · fps`` for k = 1..n−1.

    Returns
    -------
    ndarray, shape (n_frames − 1,), degrees / s
        The norm of the Euler-angle velocity vector (not the geodesic rotation speed; the two
        agree to first order for the small angles of head gestures).
    """
    a = _one(angles, "angles", min_frames=2)
    return np.linalg.norm(np.diff(a, axis=0), axis=1) * _fps(fps)


def velocity_hellinger(orig, synth, fps: float = 30.0, bins=32,
                       upper_quantile: float = 0.99, *, orig_speed=None) -> float:
    """Hellinger distance between the angular-speed histograms of two trajectories.

    Parameters
    ----------
    orig, synth : array_like, shape (n_frames, 3), degrees
    fps : float
    bins : int or array_like
        An int: that many equal bins on ``[0, s_max]`` shared by both, where ``s_max`` is the
        larger of the two sequences' ``upper_quantile`` speeds (robust to a few tracking
        glitches; 1.0 gives the plain maximum; both frozen → ``[0, 1]``). An array: the shared
        bin edges (deg/s), strictly increasing.
        Speeds beyond the outer edges are counted in the outermost bins.
    upper_quantile : float in (0, 1]
    orig_speed : ndarray, optional
        ``angular_speed(orig, fps)``, when the caller scores many trajectories against one
        original (:func:`original_parts`).

    Returns
    -------
    float in [0, 1]
        ``H = sqrt(1 − Σ_b sqrt(p_b q_b))`` for the normalised histograms p (orig), q (synth):
        0 for identical histograms, 1 for disjoint ones. A frozen head puts all its mass in the
        first bin and so scores far from a moving original.
    """
    a, b = _pair(orig, synth, min_frames=2)
    sa = angular_speed(a, fps) if orig_speed is None else orig_speed
    sb = angular_speed(b, fps)
    if np.ndim(bins) == 0:
        nb = int(bins)
        if nb != bins or nb < 1:
            raise ParameterError(f"bins={bins!r} must be a positive integer or an array of edges")
        if not 0 < upper_quantile <= 1:
            raise ParameterError(f"upper_quantile={upper_quantile!r} must be in (0, 1]")
        hi = max(np.quantile(sa, upper_quantile), np.quantile(sb, upper_quantile))
        edges = np.linspace(0.0, hi if hi > 0 else 1.0, nb + 1)
    else:
        edges = np.asarray(bins, dtype=np.float64)
        if edges.ndim != 1 or edges.size < 2 or not np.all(np.diff(edges) > 0):
            raise ParameterError("bins as edges must be a 1-D strictly increasing array of "
                                 ">= 2 speeds (deg/s)")
    lo, hi = edges[0], edges[-1]
    p = np.histogram(np.clip(sa, lo, hi), bins=edges)[0] / sa.size
    q = np.histogram(np.clip(sb, lo, hi), bins=edges)[0] / sb.size
    bc = np.sum(np.sqrt(p * q))
    return float(np.sqrt(max(0.0, 1.0 - bc)))


# ---------------------------------------------------------------------------- Fréchet


def window_statistics(angles, window: int = 30, hop: int | None = None) -> np.ndarray:
    """Per-window mean and standard deviation of each angle.

    Parameters
    ----------
    angles : array_like, shape (n_frames, D), degrees
    window : int
        Window length in frames (default 30 = 1 s at 30 fps).
    hop : int, optional
        Step between window starts (default ``window // 2``, half overlap).

    Returns
    -------
    ndarray, shape (n_windows, 2·D), degrees
        ``[mean_1..mean_D, std_1..std_D]`` (population std, ddof = 0) of windows starting at
        0, hop, 2·hop, … that fit entirely in the sequence.
    """
    a = _one(angles, "angles")
    if not isinstance(window, (int, np.integer)) or window < 1:
        raise ParameterError(f"window={window!r} must be a positive integer (frames)")
    hop = max(1, window // 2) if hop is None else hop
    if not isinstance(hop, (int, np.integer)) or hop < 1:
        raise ParameterError(f"hop={hop!r} must be a positive integer (frames)")
    if a.shape[0] < window:
        raise ParameterError(f"angles has {a.shape[0]} frames, fewer than window={window}")
    w = sliding_window_view(a, window, axis=0)[::hop]  # (n_windows, D, window)
    return np.concatenate([w.mean(axis=2), w.std(axis=2)], axis=1)


def _sqrt_psd(C: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(C)
    return (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T


def gaussian_frechet(mu1, cov1, mu2, cov2) -> float:
    """Fréchet (2-Wasserstein²) distance between N(μ1, C1) and N(μ2, C2).

    ``‖μ1 − μ2‖² + tr C1 + tr C2 − 2 tr (C1 C2)^{1/2}``. The trace of the matrix square root is
    computed as ``tr (C1^{1/2} C2 C1^{1/2})^{1/2}`` from symmetric eigendecompositions with
    negative round-off eigenvalues clipped to 0: the same value as ``scipy.linalg.sqrtm(C1 @ C2)``
    (whose usual guards — adding ε·I when the product is singular, dropping a tiny imaginary
    part — this form does not need), but real and stable for singular covariances (a frozen
    head). The result is clipped at 0 against round-off.
    """
    mu1, mu2 = np.atleast_1d(mu1).astype(float), np.atleast_1d(mu2).astype(float)
    C1, C2 = np.atleast_2d(cov1).astype(float), np.atleast_2d(cov2).astype(float)
    s1 = _sqrt_psd(C1)
    M = s1 @ C2 @ s1
    tr_sqrt = np.sum(np.sqrt(np.clip(np.linalg.eigvalsh((M + M.T) / 2), 0.0, None)))
    d = mu1 - mu2
    return float(max(0.0, d @ d + np.trace(C1) + np.trace(C2) - 2.0 * tr_sqrt))


def frechet(orig, synth, window: int = 30, hop: int | None = None, *,
            orig_windows=None) -> float:
    """Fréchet distance between Gaussians fitted to pose-window statistics.

    Each trajectory is summarised by :func:`window_statistics` (per-window mean and std of
    every angle: where the head is and how much it moves, second by second); a Gaussian
    (mean, sample covariance with ddof = 1) is fitted to each set of windows and the two are
    compared with :func:`gaussian_frechet`.

    Parameters
    ----------
    orig, synth : array_like, shape (n_frames, 3), degrees
        Same length; at least ``window + hop`` frames (two windows).
    window, hop : int
        As in :func:`window_statistics`.
    orig_windows : ndarray, optional
        ``window_statistics(orig, window, hop)``, when the caller scores many trajectories
        against one original (:func:`original_parts`).

    Returns
    -------
    float, degrees²
        0 for identical trajectories; a constant offset δ of the angles gives exactly ‖δ‖²
        (the window means shift by δ, the stds do not change).
    """
    a, b = _pair(orig, synth)
    fa = window_statistics(a, window, hop) if orig_windows is None else orig_windows
    fb = window_statistics(b, window, hop)
    if fa.shape[0] < 2:
        raise ParameterError(f"only {fa.shape[0]} window of {window} frames fits in "
                             f"{a.shape[0]} frames; Fréchet needs >= 2 (shorter window or hop)")
    return gaussian_frechet(fa.mean(axis=0), np.atleast_2d(np.cov(fa, rowvar=False)),
                            fb.mean(axis=0), np.atleast_2d(np.cov(fb, rowvar=False)))


# ---------------------------------------------------------------------------- all at once


def original_parts(orig, fps: float = 30.0, window: int = 30) -> dict:
    """What :func:`evaluate` computes from ``orig`` alone — its angular speed and window
    statistics — once, for scoring many trajectories against one original (Table 1: every
    system × draw against the recording's true angles). Pass it as ``evaluate(...,
    parts=...)`` with the same ``fps`` and ``window``; the metrics are the same numbers."""
    a = _one(orig, "orig")
    return {"fps": float(fps), "window": int(window), "speed": angular_speed(a, fps),
            "windows": window_statistics(a, window)}


def evaluate(orig, synth, prosody=None, fps: float = 30.0, cov=None,
             window: int = 30, bins=32, parts=None) -> dict[str, float]:
    """All metrics of one synthesised trajectory against the original.

    Parameters
    ----------
    orig, synth : array_like, shape (n_frames, 3), degrees
    prosody : array_like, shape (n_frames, P), optional
        Prosody features at the gesture rate ``fps`` for :func:`cca` (of ``synth``); ``cca`` is NaN without it.
    fps, cov, window, bins
        Passed to the individual metrics.
    parts : dict, optional
        :func:`original_parts` of ``orig`` (same ``fps`` and ``window``).

    Returns
    -------
    dict
        Keys :data:`METRIC_NAMES`: ``euclidean`` (deg), ``mahalanobis``, ``cca`` (of synth with
        prosody), ``jerk`` (mean jerk of synth, deg/s³), ``velocity_hellinger``, ``frechet``
        (deg²).
    """
    a, b = _pair(orig, synth)
    if parts is not None and (parts["fps"] != float(fps) or parts["window"] != window
                              or parts["speed"].shape[0] != a.shape[0] - 1):
        raise ParameterError(f"parts= were made for fps={parts['fps']:g}, "
                             f"window={parts['window']} and another length; make them with "
                             "original_parts(orig, fps, window) of this orig")
    return {
        "euclidean": euclidean(a, b),
        "mahalanobis": mahalanobis(a, b, cov),
        "cca": float("nan") if prosody is None else cca(prosody, b),
        "jerk": mean_jerk(b, fps),
        "velocity_hellinger": velocity_hellinger(
            a, b, fps, bins=bins, orig_speed=None if parts is None else parts["speed"]),
        "frechet": frechet(a, b, window=window,
                           orig_windows=None if parts is None else parts["windows"]),
    }

