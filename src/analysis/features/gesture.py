"""Head-gesture features f^g (§2.1, eq. 1): Euler angles and their first differences.

Conventions used throughout the package
---------------------------------------
* Angles are in **degrees**, one row per video frame (at the pose files' frame rate, 30 fps in
  the paper), columns
  ``[pitch, yaw, roll] = [θ, φ, ψ]``: pitch is the rotation about x (nodding), yaw about y
  (shaking), roll about z (tilting).
* The rotation matrix of a pose is ``R = Rz(roll) · Ry(yaw) · Rx(pitch)`` acting on column
  vectors (intrinsic z-y'-x'', i.e. "ZYX" Tait–Bryan angles). Its inverse map
  (:func:`matrix_to_euler`) returns yaw in [−90°, 90°] and pitch, roll in (−180°, 180°].
* The delta features are backward first differences, ``Δθ_k = θ_k − θ_{k−1}`` for k ≥ 1 and
  ``Δθ_0 = 0`` (the first frame has no predecessor; it is treated as at rest).
  :mod:`analysis.synthesis.mlpg` uses exactly this definition, so static+delta trajectories
  produced here are the ones MLPG generates back.
"""

from __future__ import annotations

import numpy as np

from analysis.core.errors import FeatureError
from analysis.core.rotations import euler_to_matrix, matrix_to_euler

__all__ = [
    "N_ANGLES",
    "ANGLE_NAMES",
    "deltas",
    "gesture_features",
    "angles_from_features",
    "euler_to_matrix",
    "matrix_to_euler",
    "relative_to_reference",
]

#: number of Euler angles per frame
N_ANGLES = 3
#: column names of an angle array, in order
ANGLE_NAMES = ("pitch", "yaw", "roll")


def _as_angles(angles, name: str = "angles") -> np.ndarray:
    a = np.asarray(angles, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != N_ANGLES:
        raise FeatureError(
            f"{name} must have shape (n_frames, 3) [pitch, yaw, roll] in degrees, got {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        bad = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
        raise FeatureError(f"{name} contains NaN or inf (first at frame {bad}); "
                           "interpolate or drop missing frames first")
    return a


def deltas(x) -> np.ndarray:
    """Backward first differences along frames with ``Δ_0 = 0``.

    Parameters
    ----------
    x : array_like, shape (n_frames, ...)

    Returns
    -------
    ndarray, same shape as ``x``
        ``out[k] = x[k] − x[k−1]`` for k ≥ 1 and ``out[0] = 0``.

    Examples
    --------
    >>> deltas([1.0, 3.0, 2.0]).tolist()
    [0.0, 2.0, -1.0]
    """
    x = np.asarray(x, dtype=np.float64)
    out = np.zeros_like(x)
    if x.shape[0] > 1:
        out[1:] = x[1:] - x[:-1]
    return out


def gesture_features(angles) -> np.ndarray:
    """f^g_k = [θ_k, φ_k, ψ_k, Δθ_k, Δφ_k, Δψ_k] (eq. 1).

    Parameters
    ----------
    angles : array_like, shape (n_frames, 3), degrees
        ``[pitch, yaw, roll]`` per pose frame, relative to the reference frame k_r
        (see :func:`relative_to_reference`).

    Returns
    -------
    ndarray, shape (n_frames, 6)
        Angles (degrees) followed by their backward differences (degrees per frame), with
        ``Δ_0 = 0``.
    """
    a = _as_angles(angles)
    if a.shape[0] == 0:
        raise FeatureError("angles has no frames; gesture features need at least one frame")
    return np.concatenate([a, deltas(a)], axis=1)


def angles_from_features(features) -> np.ndarray:
    """The static part ``[θ, φ, ψ]`` of gesture features.

    Parameters
    ----------
    features : array_like, shape (n_frames, 6)

    Returns
    -------
    ndarray, shape (n_frames, 3), degrees
    """
    f = np.asarray(features, dtype=np.float64)
    if f.ndim != 2 or f.shape[1] != 2 * N_ANGLES:
        raise FeatureError(f"gesture features must have shape (n_frames, 6), got {f.shape}")
    return f[:, :N_ANGLES].copy()


def relative_to_reference(angles, ref_frame: int = 0) -> np.ndarray:
    """Angles of each frame's rotation relative to the reference frame k_r (§2.1).

    The relative rotation is ``R_k · R_ref^T`` (the rotation that carries the reference head
    pose to the pose of frame k, expressed in the camera frame), converted back to Euler angles
    with :func:`matrix_to_euler`. For small angles this is close to ``angles − angles[ref]``
    but it stays correct for large ones, where plain subtraction of Euler angles is wrong.

    Parameters
    ----------
    angles : array_like, shape (n_frames, 3), degrees
    ref_frame : int
        Index k_r of the reference frame (the first frame with the head in neutral position);
        negative indices count from the end.

    Returns
    -------
    ndarray, shape (n_frames, 3), degrees
        The reference frame itself maps to exactly (0, 0, 0).
    """
    a = _as_angles(angles)
    n = a.shape[0]
    if not isinstance(ref_frame, (int, np.integer)) or not -n <= ref_frame < n:
        raise FeatureError(f"ref_frame={ref_frame!r} must be an integer frame index in [0, {n})")
    R = euler_to_matrix(a)
    rel = R @ R[ref_frame].T
    out = matrix_to_euler(rel)
    out[ref_frame] = 0.0
    return out
