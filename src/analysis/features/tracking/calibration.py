"""The rectified stereo pair of §2.1: its calibration, triangulation and projection.

Triangulation works in the left camera's OpenCV frame (x right, y down, z forward into the
scene, metres). A rotation ``R_cv`` found there is the project's head rotation
``R = C·R_cv·C`` with ``C = diag(1, −1, −1)`` (:data:`CV_TO_PROJECT`: x right, y up, z toward
the camera); with the head facing the camera in the reference frame this is the head's rotation
in the project's convention (:mod:`analysis.core.rotations`): +pitch = nose down, +yaw = nose to
the viewer's right, +roll = top of the head to the viewer's left.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from analysis.core.errors import FeatureError

__all__ = ["CV_TO_PROJECT", "StereoCalibration", "triangulate", "project"]

#: diag(1, −1, −1): OpenCV camera axes ↔ project axes (its own inverse).
CV_TO_PROJECT = np.diag([1.0, -1.0, -1.0])

_CALIB_KEYS = ("fx", "fy", "cx", "cy", "baseline")


@dataclass(frozen=True)
class StereoCalibration:
    """Intrinsics of a rectified stereo pair (both cameras share them) and its baseline.

    Parameters
    ----------
    fx, fy : float
        Focal lengths in pixels, > 0.
    cx, cy : float
        Principal point in pixels (of both rectified images).
    baseline : float
        Distance between the camera centres in metres, > 0; the right camera sits at
        ``+baseline`` along the left camera's x axis, so disparity ``d = u_left − u_right > 0``
        and depth ``Z = fx · baseline / d``.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    baseline: float

    def __post_init__(self):
        for k in _CALIB_KEYS:
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) \
                    or not math.isfinite(float(v)):
                raise FeatureError(f"StereoCalibration: {k}={v!r} must be a finite number")
            object.__setattr__(self, k, float(v))
        for k in ("fx", "fy"):
            if getattr(self, k) <= 0:
                raise FeatureError(f"StereoCalibration: focal length {k}={getattr(self, k)} "
                                   "must be positive (pixels); check the calibration file")
        if self.baseline <= 0:
            raise FeatureError(f"StereoCalibration: baseline={self.baseline} must be positive "
                               "(metres, right camera at +x of the left one); if your right "
                               "camera is on the left, swap the two videos")

    @classmethod
    def load(cls, path: str | os.PathLike) -> "StereoCalibration":
        """Read a YAML file with exactly the keys ``fx, fy, cx, cy, baseline``.

        Raises
        ------
        FeatureError
            Missing file, bad YAML, missing or extra keys. Extra keys such as ``R``, ``T``,
            ``dist`` or per-camera intrinsics mean the pair is not rectified: rectify it first
            (``cv2.stereoRectify``) and write the rectified ``P1``/``P2`` values.
        """
        p = Path(path)
        try:
            doc = yaml.safe_load(p.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError) as exc:
            raise FeatureError(f"cannot read stereo calibration {p}: {exc}") from exc
        except yaml.YAMLError as exc:
            raise FeatureError(f"stereo calibration {p} is not valid YAML ({exc})") from None
        if not isinstance(doc, dict):
            raise FeatureError(f"stereo calibration {p} must be a mapping with keys "
                               f"{', '.join(_CALIB_KEYS)}")
        missing = [k for k in _CALIB_KEYS if k not in doc]
        extra = [k for k in doc if k not in _CALIB_KEYS]
        if extra:
            raise FeatureError(
                f"stereo calibration {p} has key(s) {', '.join(map(str, extra))}: tracking "
                "needs a rectified pair described by exactly fx, fy, cx, cy (pixels, shared by "
                "both rectified images) and baseline (metres). Rectify the videos first "
                "(cv2.stereoRectify + cv2.remap) and take fx, fy, cx, cy from P1 and "
                "baseline = -P2[0, 3] / P2[0, 0]")
        if missing:
            raise FeatureError(f"stereo calibration {p} lacks key(s) {', '.join(missing)}; "
                               f"it needs exactly {', '.join(_CALIB_KEYS)}")
        try:
            return cls(**{k: doc[k] for k in _CALIB_KEYS})
        except FeatureError as exc:
            raise FeatureError(f"stereo calibration {p}: {exc}") from None

    @classmethod
    def from_projections(cls, P1, P2, *, tol: float = 1e-6) -> "StereoCalibration":
        """From the rectified projection matrices ``P1, P2`` (3×4) of ``cv2.stereoRectify``.

        Raises :class:`FeatureError` unless the pair is rectified: both share
        ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` and ``P2`` differs from ``P1`` only by
        ``P2[0, 3] = −fx · baseline`` (no rotation, no vertical offset).
        """
        P1, P2 = np.asarray(P1, float), np.asarray(P2, float)
        if P1.shape != (3, 4) or P2.shape != (3, 4):
            raise FeatureError(f"P1, P2 must be 3×4 projection matrices, got {P1.shape}, "
                               f"{P2.shape}")
        K1, K2 = P1[:, :3], P2[:, :3]
        scale = max(1.0, np.abs(K1).max())
        off = [abs(K1[0, 1]), abs(K1[1, 0]), abs(K1[2, 0]), abs(K1[2, 1]), abs(K1[2, 2] - 1)]
        if (np.abs(K1 - K2).max() > tol * scale or max(off) > tol * scale
                or np.abs(P1[:, 3]).max() > tol * scale or abs(P2[1, 3]) > tol * scale
                or abs(P2[2, 3]) > tol * scale):
            raise FeatureError(
                "the stereo pair is not rectified (P1 and P2 differ by more than a horizontal "
                "shift, or K is not upper-triangular with zero skew); rectify the videos with "
                "cv2.stereoRectify + cv2.remap and pass the rectified P1, P2")
        return cls(fx=K1[0, 0], fy=K1[1, 1], cx=K1[0, 2], cy=K1[1, 2],
                   baseline=-P2[0, 3] / K1[0, 0])

    def to_dict(self) -> dict[str, float]:
        """The five numbers, as :meth:`load` reads them."""
        return {k: getattr(self, k) for k in _CALIB_KEYS}


def triangulate(uv_left, disparity, calib: StereoCalibration) -> np.ndarray:
    """3-D points (left camera, OpenCV axes, metres) from left pixels and disparities.

    ``Z = fx·B/d``, ``X = (u − cx)·Z/fx``, ``Y = (v − cy)·Z/fy``.

    Parameters
    ----------
    uv_left : array_like, shape (n, 2), pixels
    disparity : array_like, shape (n,), pixels, > 0
    calib : StereoCalibration

    Returns
    -------
    ndarray, shape (n, 3)
    """
    uv = np.asarray(uv_left, float).reshape(-1, 2)
    d = np.asarray(disparity, float).reshape(-1)
    if np.any(d <= 0):
        raise FeatureError("triangulate: disparities must be positive (point in front of "
                           "both cameras); filter matches with d <= 0 first")
    Z = calib.fx * calib.baseline / d
    return np.column_stack([(uv[:, 0] - calib.cx) * Z / calib.fx,
                            (uv[:, 1] - calib.cy) * Z / calib.fy, Z])


def project(X, calib: StereoCalibration) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of 3-D points (left camera frame) in the left and right rectified images.

    Returns
    -------
    uv_left : ndarray, shape (n, 2)
    u_right : ndarray, shape (n,)
        The right image's column (same row as the left).
    """
    X = np.asarray(X, float).reshape(-1, 3)
    Z = X[:, 2]
    u = calib.fx * X[:, 0] / Z + calib.cx
    v = calib.fy * X[:, 1] / Z + calib.cy
    return np.column_stack([u, v]), u - calib.fx * calib.baseline / Z

