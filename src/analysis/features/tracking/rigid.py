"""Step 4 of §2.1: the rigid motion carrying the reference points to frame k.

:func:`kabsch` fits a rotation and translation to 3-D correspondences; :func:`ransac_rigid`
finds it robustly from the points triangulated in frame k, scoring hypotheses by their
reprojection error in both rectified images and polishing the best by Gauss–Newton.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from analysis.core.errors import FeatureError
from analysis.core.rotations import axis_angle_to_matrix
from analysis.features.tracking.calibration import StereoCalibration, triangulate

__all__ = ["kabsch", "ransac_rigid", "RigidFit", "RANSAC_CHUNK"]


def kabsch(P, Q, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid motion ``Q ≈ R·P + t`` (Kabsch / Umeyama without scale).

    Parameters
    ----------
    P, Q : array_like, shape (n, 3) or (b, n, 3)
        Corresponding points (a batch of b problems allowed); n ≥ 3, not collinear.
    weights : array_like, shape (n,) or (b, n), optional

    Returns
    -------
    R : ndarray, shape (3, 3) or (b, 3, 3)
        Proper rotation (det +1; the reflection SVD can give is corrected).
    t : ndarray, shape (3,) or (b, 3)
    """
    P, Q = np.asarray(P, float), np.asarray(Q, float)
    single = P.ndim == 2
    if single:
        P, Q = P[None], Q[None]
    if P.shape != Q.shape or P.shape[-1] != 3 or P.shape[-2] < 3:
        raise FeatureError(f"kabsch needs two (n >= 3, 3) point sets, got {P.shape}, {Q.shape}")
    w = np.ones(P.shape[:2]) if weights is None else np.broadcast_to(
        np.asarray(weights, float), P.shape[:2])
    w = w / w.sum(axis=1, keepdims=True)
    mp = np.einsum("bn,bnk->bk", w, P)
    mq = np.einsum("bn,bnk->bk", w, Q)
    H = np.einsum("bn,bni,bnj->bij", w, P - mp[:, None], Q - mq[:, None])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.transpose(Vt, (0, 2, 1)) @ np.transpose(U, (0, 2, 1))))
    d[d == 0] = 1.0
    D = np.zeros((len(d), 3, 3))
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    R = np.transpose(Vt, (0, 2, 1)) @ D @ np.transpose(U, (0, 2, 1))
    t = mq - np.einsum("bij,bj->bi", R, mp)
    return (R[0], t[0]) if single else (R, t)


def _reproj_residuals(R, t, X_ref, uv, u_right, calib) -> np.ndarray:
    """Per-point reprojection residuals (n, 3): du_left, dv, du_right (pixels); batch over R."""
    X = X_ref @ np.swapaxes(R, -1, -2) + t[..., None, :]
    Z = np.where(X[..., 2] > 1e-9, X[..., 2], 1e-9)
    u = calib.fx * X[..., 0] / Z + calib.cx
    v = calib.fy * X[..., 1] / Z + calib.cy
    ur = u - calib.fx * calib.baseline / Z
    return np.stack([u - uv[:, 0], v - uv[:, 1], ur - u_right], axis=-1)


def _refine(R, t, X_ref, uv, u_right, calib, iters: int = 3):
    """Gauss–Newton on the reprojection error (left u, v and right u) over (rotation, t)."""
    eps = 1e-6
    for _ in range(iters):
        r0 = _reproj_residuals(R, t, X_ref, uv, u_right, calib).reshape(-1)
        J = np.empty((r0.size, 6))
        for j in range(6):
            dw = np.zeros(3)
            dt = np.zeros(3)
            (dw if j < 3 else dt)[j % 3] = eps
            J[:, j] = (_reproj_residuals(axis_angle_to_matrix(dw) @ R, t + dt, X_ref, uv,
                                         u_right, calib).reshape(-1) - r0) / eps
        step, *_ = np.linalg.lstsq(J, -r0, rcond=None)
        R = axis_angle_to_matrix(step[:3]) @ R
        t = t + step[3:]
        if np.abs(step).max() < 1e-9:
            break
    return R, t


#: hypotheses scored per batch in :func:`ransac_rigid`
RANSAC_CHUNK = 25


@dataclass(frozen=True)
class RigidFit:
    """Result of :func:`ransac_rigid`: ``X_k ≈ R·X_ref + t``."""

    R: np.ndarray          #: (3, 3) rotation, left-camera (OpenCV) axes
    t: np.ndarray          #: (3,) metres
    inliers: np.ndarray    #: (n,) bool
    rms_px: float          #: RMS reprojection error of the inliers (pixels)


def ransac_rigid(X_ref, uv, u_right, calib: StereoCalibration, *, rng: np.random.Generator,
                 n_iter: int = 200, threshold_px: float = 2.0, refine: bool = True
                 ) -> RigidFit | None:
    """Robust rigid motion of reference points to their observations in frame k.

    Minimal samples of 3 correspondences are fitted with :func:`kabsch` (3-D, triangulated
    points of frame k), each hypothesis is scored by the number of points whose reprojection
    into **both** images lies within ``threshold_px`` (the error model of the measurements:
    pixel noise, where a 3-D distance would over-weight the poorly known depth), the best
    is refitted by Kabsch on its inliers and, with ``refine``, polished by Gauss–Newton on
    the inliers' reprojection error; inliers are then re-selected once.

    Parameters
    ----------
    X_ref : ndarray, shape (n, 3)
        Reference 3-D points (left camera frame, metres).
    uv : ndarray, shape (n, 2)
        Their left-image pixels in frame k.
    u_right : ndarray, shape (n,)
        Their right-image columns in frame k.
    calib : StereoCalibration
    rng : numpy.random.Generator
        Draws the minimal samples (same seed → same result).
    n_iter : int, default 200
        Most hypotheses; 200 samples of 3 find an all-inlier sample with probability
        > 1 − 1e-9 at 50 % inliers. Scoring stops early (in batches of 25) once the best
        inlier fraction w gives ``(1 − w³)^drawn < 1e-3`` — one batch when w ≥ 0.6.
    threshold_px : float, default 2.0

    Returns
    -------
    RigidFit or None
        None when fewer than 3 points are given or no hypothesis has 3 inliers.
    """
    X_ref, uv = np.asarray(X_ref, float), np.asarray(uv, float)
    u_right = np.asarray(u_right, float)
    n = len(X_ref)
    if n < 3:
        return None
    d = uv[:, 0] - u_right
    good = d > 0
    Xk = np.full_like(X_ref, np.nan)
    Xk[good] = triangulate(uv[good], d[good], calib)
    idx_ok = np.flatnonzero(good)
    if len(idx_ok) < 3:
        return None
    draw = rng.integers(0, len(idx_ok), size=(3 * n_iter, 3))
    distinct = (draw[:, 0] != draw[:, 1]) & (draw[:, 0] != draw[:, 2]) & (draw[:, 1] != draw[:, 2])
    samples = idx_ok[draw[distinct][:n_iter]]
    # Hypotheses in chunks, stopping once the best inlier fraction w makes a missed all-inlier
    # sample unlikely: (1 − w³)^drawn < 1e-3 (adaptive RANSAC, Hartley & Zisserman §4.7).
    best_count, inliers, drawn = -1, None, 0
    for c0 in range(0, len(samples), RANSAC_CHUNK):
        chunk = samples[c0:c0 + RANSAC_CHUNK]
        R, t = kabsch(X_ref[chunk], Xk[chunk])
        res = _reproj_residuals(R, t, X_ref, uv, u_right, calib)
        inl = (res ** 2).max(axis=-1) <= threshold_px ** 2   # worst of the 3 coordinates
        counts = inl.sum(axis=1)
        b = int(np.argmax(counts))
        if counts[b] > best_count:
            best_count, inliers = int(counts[b]), inl[b]
        drawn += len(chunk)
        w = best_count / len(idx_ok)
        if w >= 1.0 or (w > 0 and drawn * math.log1p(-min(w ** 3, 1 - 1e-12)) < math.log(1e-3)):
            break
    inliers = inliers & good
    if inliers.sum() < 3:
        return None
    for _ in range(2):
        Rb, tb = kabsch(X_ref[inliers], Xk[inliers])
        if refine and inliers.sum() >= 4:
            Rb, tb = _refine(Rb, tb, X_ref[inliers], uv[inliers], u_right[inliers], calib)
        res = _reproj_residuals(Rb, tb, X_ref, uv, u_right, calib)
        new = (np.sqrt((res ** 2).max(axis=-1)) <= threshold_px) & good
        if new.sum() < 3 or np.array_equal(new, inliers):
            break
        inliers = new
    res = _reproj_residuals(Rb, tb, X_ref[inliers], uv[inliers], u_right[inliers], calib)
    return RigidFit(R=Rb, t=tb, inliers=inliers, rms_px=float(np.sqrt(np.mean(res ** 2))))


