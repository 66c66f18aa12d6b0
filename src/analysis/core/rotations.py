"""The one rotation module: Euler angles, rotation matrices and axis-angle vectors.

Convention (§2.1, PAPER.md "Choice"): angles are ``[pitch, yaw, roll]`` in degrees about the
project axes x (pitch / nod), y (yaw / shake) and z (roll / tilt), composed as
``R = Rz(roll) · Ry(yaw) · Rx(pitch)`` acting on column vectors. Every pose format, the stereo
tracker, the gesture features and the 3-D head use these functions, so one convention holds
everywhere.
"""

from __future__ import annotations

import numpy as np

from analysis.core.errors import FeatureError

__all__ = ["euler_to_matrix", "matrix_to_euler", "axis_angle_to_matrix", "axis_rotation"]


def euler_to_matrix(angles) -> np.ndarray:
    """Rotation matrices ``R = Rz(roll) · Ry(yaw) · Rx(pitch)``.

    Parameters
    ----------
    angles : array_like, shape (3,) or (n, 3), degrees
        ``[pitch, yaw, roll]``.

    Returns
    -------
    ndarray, shape (3, 3) or (n, 3, 3)
        Proper rotations acting on column vectors.
    """
    a = np.asarray(angles, dtype=np.float64)
    single = a.ndim == 1
    a = np.atleast_2d(a)
    if a.ndim != 2 or a.shape[1] != 3:
        raise FeatureError(f"angles must have shape (3,) or (n, 3), got {np.shape(angles)}")
    x, y, z = np.deg2rad(a).T
    cx, sx, cy, sy, cz, sz = np.cos(x), np.sin(x), np.cos(y), np.sin(y), np.cos(z), np.sin(z)
    R = np.empty((a.shape[0], 3, 3))
    R[:, 0, 0] = cz * cy
    R[:, 0, 1] = cz * sy * sx - sz * cx
    R[:, 0, 2] = cz * sy * cx + sz * sx
    R[:, 1, 0] = sz * cy
    R[:, 1, 1] = sz * sy * sx + cz * cx
    R[:, 1, 2] = sz * sy * cx - cz * sx
    R[:, 2, 0] = -sy
    R[:, 2, 1] = cy * sx
    R[:, 2, 2] = cy * cx
    return R[0] if single else R


def matrix_to_euler(R) -> np.ndarray:
    """Inverse of :func:`euler_to_matrix`.

    Parameters
    ----------
    R : array_like, shape (3, 3) or (n, 3, 3)
        Rotation matrices.

    Returns
    -------
    ndarray, shape (3,) or (n, 3), degrees
        ``[pitch, yaw, roll]`` with yaw in [−90, 90] and pitch, roll in (−180, 180].
        At gimbal lock (|yaw| = 90°, where only pitch ∓ roll is defined) roll is set to 0 and
        the whole rotation is put into pitch.
    """
    R = np.asarray(R, dtype=np.float64)
    single = R.ndim == 2
    R = R[None] if single else R
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise FeatureError(f"R must have shape (3, 3) or (n, 3, 3), got {np.shape(R)}")
    yaw = np.arcsin(np.clip(-R[:, 2, 0], -1.0, 1.0))
    cy = np.hypot(R[:, 0, 0], R[:, 1, 0])
    locked = cy < 1e-9
    pitch = np.where(locked, np.arctan2(-R[:, 1, 2], R[:, 1, 1]), np.arctan2(R[:, 2, 1], R[:, 2, 2]))
    roll = np.where(locked, 0.0, np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    out = np.rad2deg(np.stack([pitch, yaw, roll], axis=1))
    # arctan2 gives [-180, 180]; map -180 to 180 for a half-open range
    out[:, [0, 2]] = np.where(out[:, [0, 2]] <= -180.0, out[:, [0, 2]] + 360.0, out[:, [0, 2]])
    return out[0] if single else out


def axis_angle_to_matrix(rotvec) -> np.ndarray:
    """Axis-angle vectors (..., 3), radians, to rotation matrices (..., 3, 3) (Rodrigues' formula).

    The norm of each vector is the angle and its direction the axis; a zero vector is the
    identity (the Taylor limits of sin θ / θ and (1 − cos θ) / θ² are used below 1e-8 rad).
    """
    v = np.asarray(rotvec, dtype=np.float64)
    if v.shape[-1:] != (3,):
        raise FeatureError(f"axis-angle vectors must have a last axis of 3, got shape {v.shape}")
    theta = np.linalg.norm(v, axis=-1)[..., None, None]
    K = np.zeros(v.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -v[..., 2], v[..., 1]
    K[..., 1, 0], K[..., 1, 2] = v[..., 2], -v[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -v[..., 1], v[..., 0]
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    # sin(θ)/θ and (1 − cos θ)/θ², with their Taylor limits near 0
    a = np.where(small, 1.0 - theta ** 2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta ** 2 / 24.0, (1.0 - np.cos(safe)) / safe ** 2)
    return np.eye(3) + a * K + b * (K @ K)


def axis_rotation(axis: str, angle) -> np.ndarray:
    """Elementary rotations about ``axis`` (``"X"``, ``"Y"`` or ``"Z"``) by ``angle`` radians.

    ``angle`` may be an array (...,); the result has shape (..., 3, 3).
    """
    a = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    rows = {"X": ((o, z, z), (z, c, -s), (z, s, c)),
            "Y": ((c, z, s), (z, o, z), (-s, z, c)),
            "Z": ((c, -s, z), (s, c, z), (z, z, o))}
    if axis not in rows:
        raise FeatureError(f"rotation axis must be 'X', 'Y' or 'Z', got {axis!r}")
    return np.stack([np.stack(r, -1) for r in rows[axis]], -2)
