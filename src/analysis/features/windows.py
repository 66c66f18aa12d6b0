"""Windowed prosody context at the gesture rate, and delayed label streams.

The paper's step iii sees prosody only through one label per frame (ℓ^p_k). The variants of
issue 11 (:mod:`analysis.models.variants`) read the prosody *around* each frame instead: f^p
brought to the gesture rate (the pose files' frame rate, 30 fps in the paper) and stacked over a
window of ±0.5 s, optionally delayed by a lag so that a gesture may follow (positive lag) or
precede (negative lag) the prosody that drives it.

Conventions
-----------
*Lag*: ``lag > 0`` frames means **gestures follow prosody**: gesture frame ``t`` is paired with
the prosody around frame ``t − lag``. Everything in the package that takes a lag uses this sign.
*Edges*: frames before the first (after the last) frame repeat the first (last) frame — edge
replication, so every output frame has a full window and no value is invented.
"""

from __future__ import annotations

import numpy as np

from analysis.core.errors import FeatureError

__all__ = ["WINDOW_HALF_S", "WINDOW_STRIDE", "window_offsets", "windowed_prosody", "delayed"]

#: Half-width of the prosody context window, seconds (issue 11: ±0.5 s).
WINDOW_HALF_S = 0.5
#: Step between window taps, frames (100 ms at 30 fps).
WINDOW_STRIDE = 3


def _int(value, name: str, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise FeatureError(f"{name}={value!r} must be an integer (frames)")
    if minimum is not None and value < minimum:
        raise FeatureError(f"{name}={value!r} must be >= {minimum}")
    return int(value)


def window_offsets(half_width: int, stride: int = WINDOW_STRIDE) -> np.ndarray:
    """Tap offsets (frames) of a window ``[−half_width, +half_width]`` every ``stride`` frames.

    The centre tap 0 is always included and the taps are symmetric about it.

    >>> window_offsets(15, 3).tolist()
    [-15, -12, -9, -6, -3, 0, 3, 6, 9, 12, 15]
    """
    h = _int(half_width, "half_width", 0)
    s = _int(stride, "stride", 1)
    right = np.arange(0, h + 1, s)
    return np.concatenate([-right[:0:-1], right]).astype(np.int64)


def delayed(x, lag: int) -> np.ndarray:
    """``y[t] = x[t − lag]`` with edge replication (shape and dtype kept).

    >>> delayed(np.array([1, 2, 3, 4]), 1).tolist()
    [1, 1, 2, 3]
    >>> delayed(np.array([1, 2, 3, 4]), -2).tolist()
    [3, 4, 4, 4]
    """
    a = np.asarray(x)
    lag = _int(lag, "lag")
    if a.ndim == 0 or a.shape[0] == 0:
        raise FeatureError(f"stream of shape {a.shape}: pass a non-empty (n,) or (n, d) array")
    idx = np.clip(np.arange(a.shape[0]) - lag, 0, a.shape[0] - 1)
    return a[idx]


def windowed_prosody(features, *, half_width: int = 15, stride: int = WINDOW_STRIDE,
                     lag: int = 0) -> np.ndarray:
    """Stack prosody frames around each gesture frame (±``half_width`` frames, every ``stride``).

    Parameters
    ----------
    features : array_like, shape (n_frames, P)
        Prosody features at the gesture rate (f^p = [P, ΔP, I] resampled to the pose frame rate
        with :func:`analysis.features.prosody.to_gesture_rate`, ``kind="features"``).
    half_width : int
        Window half-width in frames; 15 = ±0.5 s at 30 fps (issue 11).
    stride : int
        Keep every ``stride``-th tap. Choice: 3 (a tap every 100 ms → 11 taps, 33 features for
        f^p): f^p is low-pass filtered (§2.2), so neighbouring 30 fps taps are nearly collinear,
        and 3× fewer columns make the cross-validated ridge / logistic fits 3× cheaper.
    lag : int
        Gestures follow prosody by ``lag`` frames: the window of frame t is centred on t − lag.

    Returns
    -------
    ndarray, shape (n_frames, n_taps · P), float64
        Column ``j · P + p`` is feature p at offset ``window_offsets(...)[j]`` from the centre.
    """
    X = np.asarray(features, dtype=np.float64)
    if X.ndim == 1:
        X = X[:, None]
    if X.ndim != 2 or X.shape[0] == 0:
        raise FeatureError(f"prosody features of shape {np.shape(features)}: pass a non-empty "
                           "(n_frames, P) array at the gesture rate")
    if not np.all(np.isfinite(X)):
        raise FeatureError("prosody features contain NaN or inf; extract them with "
                           "analysis.features.prosody.extract_prosody (gaps are noise-filled)")
    offsets = window_offsets(half_width, stride)
    lag = _int(lag, "lag")
    T = X.shape[0]
    idx = np.clip(np.arange(T)[:, None] + offsets[None, :] - lag, 0, T - 1)
    return X[idx].reshape(T, -1)
