"""From the prosody rate to the gesture rate (§3.1): f^p and its labels at the pose frames.

The prosody streams run at 100 Hz; the head poses at the frame rate read from the pose files
(30 fps in the paper, 25 fps in some corpora). Stage I labels and the step-iii systems pair
prosody with gesture frame by frame, so the streams are brought to the gesture rate first.
"""

from __future__ import annotations

import math

import numpy as np

from analysis.core.errors import FeatureError
from analysis.features.prosody.params import PROSODY_RATE, is_positive

__all__ = ["to_gesture_rate"]


def to_gesture_rate(x: np.ndarray, n_frames: int | None = None, src_rate: float = PROSODY_RATE,
                    dst_rate: float = 30.0, kind: str = "labels") -> np.ndarray:
    """Resample a 100 Hz label or feature stream to the gesture rate ``dst_rate`` (§3.1).

    Parameters
    ----------
    x : ndarray, shape (n_src,) or (n_src, d)
        Stream at ``src_rate``, frame k at ``k / src_rate``.
    n_frames : int, optional
        Output length (e.g. the pose frame count); default ``floor(n_src · dst / src)``.
        Instants past the end of ``x`` take its last frame.
    src_rate : float, default :data:`~analysis.features.prosody.PROSODY_RATE`, Hz
    dst_rate : float, default 30.0, frames/s
        The pose files' frame rate (read from them, e.g. ``Recording.pose_fps``); the default
        is the paper's 30 fps.
    kind : {"labels", "features"}
        ``"labels"``: the value of the source frame nearest to each instant ``k / dst_rate``
        (index ``floor(k · src/dst + ½)``, ties to the later frame; no averaging, labels stay
        labels, dtype kept). ``"features"``: linear interpolation (float64).

    Returns
    -------
    ndarray, shape (n_frames,) or (n_frames, d)

    Examples
    --------
    >>> to_gesture_rate(np.arange(10), kind="labels")
    array([0, 3, 7])
    """
    x = np.asarray(x)
    if x.ndim not in (1, 2) or x.shape[0] == 0:
        raise FeatureError(f"stream of shape {x.shape}: pass a non-empty (n,) or (n, d) array")
    if not (is_positive(src_rate) and is_positive(dst_rate)):
        raise FeatureError(f"src_rate={src_rate!r} and dst_rate={dst_rate!r} must be positive Hz")
    if kind not in ("labels", "features"):
        raise FeatureError(f"kind={kind!r}: use 'labels' or 'features'")
    n_src = x.shape[0]
    if n_frames is None:
        n_frames = int(math.floor(n_src * dst_rate / src_rate + 1e-9))
    if not (isinstance(n_frames, (int, np.integer)) and n_frames >= 0):
        raise FeatureError(f"n_frames={n_frames!r} must be an integer ≥ 0")
    pos = np.arange(n_frames) * (float(src_rate) / float(dst_rate))
    if kind == "labels":
        idx = np.minimum(np.floor(pos + 0.5 + 1e-9).astype(np.int64), n_src - 1)
        return x[idx]
    xf = x.astype(np.float64)
    src_pos = np.arange(n_src)
    if xf.ndim == 1:
        return np.interp(pos, src_pos, xf)
    return np.stack([np.interp(pos, src_pos, xf[:, j]) for j in range(xf.shape[1])], axis=1)

