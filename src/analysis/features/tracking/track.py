"""The stereo head tracker of §2.1: from two rectified videos to f^g.

:func:`track_head` runs the paper's steps in order — the head ellipse in the reference frame
k_r (:mod:`~analysis.features.tracking.detect`), flow and stereo matching of the points inside
it (:mod:`~analysis.features.tracking.flow`), triangulation
(:mod:`~analysis.features.tracking.calibration`), the rigid motion to each frame
(:mod:`~analysis.features.tracking.rigid`), Euler angles relative to k_r and Kalman smoothing
(:mod:`~analysis.features.tracking.kalman`) — and returns them as a :class:`HeadPoseTrack`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from analysis.core.errors import FeatureError
from analysis.core.rotations import matrix_to_euler
from analysis.features.gesture import gesture_features
from analysis.features.tracking.calibration import (CV_TO_PROJECT, StereoCalibration, project,
                                                    triangulate)
from analysis.features.tracking.detect import detect_head_ellipse
from analysis.features.tracking.flow import (good_corners, initial_disparities, lk_flow,
                                             stereo_disparities)
from analysis.features.tracking.kalman import kalman_smooth
from analysis.features.tracking.rigid import ransac_rigid
from analysis.features.tracking.video import open_frames

__all__ = ["HeadPoseTrack", "track_head"]


@dataclass
class HeadPoseTrack:
    """Head pose tracked from stereo video.

    Attributes
    ----------
    angles : ndarray, shape (T, 3), degrees
        Kalman-smoothed ``[pitch, yaw, roll]`` relative to the reference frame (project
        convention); invalid frames bridged by the smoother.
    features : ndarray, shape (T, 6)
        f^g = angles and their first differences (:func:`gesture_features`).
    valid : ndarray, shape (T,), bool
        Frames with a trusted rigid fit (enough RANSAC inliers).
    raw_angles : ndarray, shape (T, 3), degrees
        Per-frame angles before smoothing; NaN where invalid.
    translation : ndarray, shape (T, 3), metres
        Head translation in the left camera's OpenCV frame (x right, y down, z forward);
        NaN where invalid.
    n_tracked : ndarray, shape (T,), int
        Reference points followed into the frame (flow + stereo match + checks passed).
    n_inliers : ndarray, shape (T,), int
        RANSAC inliers among them.
    reprojection_error : ndarray, shape (T,), pixels
        RMS reprojection error of the inliers; NaN where no fit.
    ellipse : tuple (cx, cy, half_w, half_h)
        Head region in the reference frame (left image pixels).
    ref_frame : int
    n_reference_points : int
    fps : float or None
        From the video container when paths were given.
    notes : list of str
        What a reader of the track should know (e.g. how many frames were bridged).
    """

    angles: np.ndarray
    features: np.ndarray
    valid: np.ndarray
    raw_angles: np.ndarray
    translation: np.ndarray
    n_tracked: np.ndarray
    n_inliers: np.ndarray
    reprojection_error: np.ndarray
    ellipse: tuple
    ref_frame: int
    n_reference_points: int
    fps: float | None = None
    notes: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.valid)



class _Model:
    """The tracked head: 3-D points in the reference frame's coordinates, and where each is now."""

    def __init__(self, X, uv, d):
        self.X, self.uv, self.d = X, uv, d
        self.alive = np.ones(len(X), bool)


def _track_pass(frames, L0, model: _Model, calib, rng, p) -> list[dict]:
    """Track frames in order, starting from the reference image ``L0``; one dict per frame."""
    out = []
    L_prev = L0
    R_pose, t_pose = np.eye(3), np.zeros(3)
    X0, uv0 = model.X.copy(), model.uv.copy()
    n0 = len(X0)
    for Lk, Rk in frames:
        if Lk.shape != L0.shape or Rk.shape != L0.shape:
            raise FeatureError("a frame differs in size from the reference frame; the videos "
                               "must keep one frame size throughout")
        m = model
        idx = np.flatnonzero(m.alive)
        if len(idx) < p["min_inliers"]:
            # region lost: re-acquire the reference points, flow w.r.t. the reference frame,
            # seeded by their projection under the last good pose
            guess, _ = project((R_pose @ X0.T).T + t_pose, calib)
            uvr, okr = lk_flow(L0, Lk, uv0, guess, p["fb_max_px"])
            model = m = _Model(X0.copy(), uvr, np.zeros(n0))
            m.alive = okr
            _, ur = project((R_pose @ X0.T).T + t_pose, calib)
            m.d = guess[:, 0] - ur
            idx = np.flatnonzero(m.alive)
            uvk, ok = m.uv[idx], np.ones(len(idx), bool)
        else:
            uvk, ok = lk_flow(L_prev, Lk, m.uv[idx], m.uv[idx], p["fb_max_px"])
        d, okd = stereo_disparities(Lk, Rk, uvk, m.d[idx], p["max_dy_px"], p["fb_max_px"])
        ok &= okd
        fit = None
        if ok.sum() >= 3:
            sel = idx[ok]
            fit = ransac_rigid(m.X[sel], uvk[ok], uvk[ok, 0] - d[ok], calib, rng=rng,
                               threshold_px=p["threshold_px"])
        n_in = 0 if fit is None else int(fit.inliers.sum())
        good = fit is not None and n_in >= max(p["min_inliers"], 0.2 * n0)
        # update the model: survivors move on; RANSAC outliers of a good fit are dropped
        m.alive[idx] = ok
        m.uv[idx[ok]], m.d[idx[ok]] = uvk[ok], d[ok]
        if good:
            m.alive[idx[ok][~fit.inliers]] = False
            R_pose, t_pose = fit.R, fit.t
            if m.alive.sum() < p["replenish"] * n0:
                _replenish(m, Lk, Rk, calib, R_pose, t_pose, p)
        out.append(dict(valid=good, n_tracked=int(ok.sum()), n_inliers=n_in,
                        rms=np.nan if fit is None else fit.rms_px,
                        R=fit.R if good else None, t=fit.t if good else None))
        L_prev = Lk
    return out


def _replenish(m: _Model, L, R, calib, R_pose, t_pose, p) -> None:
    """Add corners inside the tracked region of frame k, mapped back to reference coordinates
    through the frame's pose (``X_ref = Rᵀ·(X_k − t)``), so that points lost to occlusion or
    foreshortening are replaced and the angles stay relative to the reference frame."""
    import cv2  # late: heavy start-up (analysis.features.tracking.video)
    alive = np.flatnonzero(m.alive)
    if len(alive) < 3:
        return
    mask = np.zeros(L.shape, np.uint8)
    hull = cv2.convexHull(m.uv[alive].astype(np.float32)).astype(np.int32)
    cv2.fillConvexPoly(mask, hull, 255)
    for u, v in m.uv[alive]:
        cv2.circle(mask, (int(round(u)), int(round(v))), 5, 0, -1)
    new = good_corners(L, mask, p["max_points"] - len(alive))
    if len(new) == 0:
        return
    d, ok = stereo_disparities(L, R, new, np.full(len(new), np.median(m.d[alive])),
                    p["max_dy_px"], p["fb_max_px"])
    if not ok.any():
        return
    Xk = triangulate(new[ok], d[ok], calib)
    Xr = (Xk - t_pose) @ R_pose          # Rᵀ(X − t), row-wise
    keep = m.alive.copy()
    m.X = np.concatenate([m.X[keep], Xr])
    m.uv = np.concatenate([m.uv[keep], new[ok]])
    m.d = np.concatenate([m.d[keep], d[ok]])
    m.alive = np.ones(len(m.X), bool)


def track_head(left, right, calibration: StereoCalibration | str | os.PathLike, *,
               ellipse=None, rng: np.random.Generator | None = None, ref_frame: int = 0,
               max_points: int = 300, min_inliers: int = 12, threshold_px: float = 2.0,
               fb_max_px: float = 1.0, max_dy_px: float = 1.0, replenish: float = 0.7,
               measurement_std: float = 0.15, acceleration_std: float = 1.0) -> HeadPoseTrack:
    """Track the head's rotation in a rectified stereo video (§2.1).

    Parameters
    ----------
    left, right : ndarray (T, H, W, 3) uint8 RGB, or str / Path of a video
        The rectified left and right views, frame-synchronous, same size and length.
    calibration : StereoCalibration or path of its YAML (:meth:`StereoCalibration.load`)
    ellipse : (cx, cy, half_width, half_height), optional
        Head region in pixels of the left reference frame; default: OpenCV's Haar face
        detector on that frame (:func:`detect_head_ellipse`).
    rng : numpy.random.Generator, optional
        RANSAC sampling; default ``np.random.default_rng(0)`` (reproducible either way).
    ref_frame : int, default 0
        k_r, the reference frame (head in neutral position); angles are relative to it.
        Frames before it are tracked backwards from it.
    max_points : int, default 300
        Shi–Tomasi corners inside the ellipse (quality 0.01, 5 px apart).
    min_inliers : int, default 12
        A frame is valid when its RANSAC fit has at least this many inliers (and ≥ 20 % of
        the reference points).
    threshold_px : float, default 2.0
        RANSAC reprojection threshold.
    fb_max_px : float, default 1.0
        Forward–backward check of every flow and stereo match (pixels).
    max_dy_px : float, default 1.0
        A rectified pair matches on the same row: a stereo match further off is dropped.
    replenish : float, default 0.7
        When fewer than this fraction of the initial points survive, new corners inside the
        tracked region are added (mapped into reference coordinates by the current pose).
    measurement_std, acceleration_std : float
        Kalman smoother parameters (:func:`kalman_smooth`).

    Returns
    -------
    HeadPoseTrack

    Raises
    ------
    FeatureError
        Unreadable videos, videos of different sizes or lengths, a bad calibration, no face
        found (pass ``ellipse=``), too few trackable points in the head region, or tracking
        that failed on every frame.

    Notes
    -----
    The 2-D flow is the classic KLT tracker: each reference point is followed frame to frame
    (pyramidal LK, 9×9 window, 3 levels, forward–backward checked), so its displacement is
    measured with respect to the reference frame without the foreshortening that direct
    reference → k matching suffers at large rotations (measured on the ray-cast test head:
    direct matching lost 90 % of the points beyond 15° of yaw). When too few points survive
    (region lost) the reference points are re-acquired by flow from the reference frame,
    seeded by the last good pose. Choice: no reference re-selection (angles must stay
    relative to k_r); the model is replenished instead.
    """
    import cv2  # late: heavy start-up (analysis.features.tracking.video)
    if rng is None:
        rng = np.random.default_rng(0)
    calib = (calibration if isinstance(calibration, StereoCalibration)
             else StereoCalibration.load(calibration))
    gl, nl, size_l, fps_l = open_frames(left, "left")
    gr, nr, size_r, fps_r = open_frames(right, "right")
    if size_l != size_r:
        raise FeatureError(f"left and right videos differ in size ({size_l[1]}×{size_l[0]} vs "
                           f"{size_r[1]}×{size_r[0]}); a rectified pair has equal image sizes")
    if nl is not None and nr is not None and nl != nr:
        raise FeatureError(f"left and right videos differ in length ({nl} vs {nr} frames); "
                           "cut both to the same synchronised span")
    if ref_frame < 0:
        if nl is None:
            raise FeatureError("ref_frame must be >= 0 for a video whose length is unknown")
        ref_frame += nl
    it_l, it_r = iter(gl), iter(gr)
    before = []                     # frames up to and including the reference
    for _ in range(ref_frame + 1):
        a, b = next(it_l, None), next(it_r, None)
        if a is None or b is None:
            raise FeatureError(f"ref_frame={ref_frame} is past the end of the videos")
        before.append((a, b))
    L0, R0 = before[-1]
    if ellipse is None:
        ellipse = detect_head_ellipse(L0)
        if ellipse is None:
            raise FeatureError(
                "no face found in the left reference frame by OpenCV's Haar face detector; "
                "give the head region as ellipse=(cx, cy, half_width, half_height) in pixels "
                "of the left reference frame (e.g. for a profile view or a mannequin)")
    ellipse = tuple(float(v) for v in ellipse)
    if len(ellipse) != 4 or ellipse[2] <= 0 or ellipse[3] <= 0:
        raise FeatureError(f"ellipse={ellipse!r} must be (cx, cy, half_width, half_height) "
                           "with positive half-axes, in pixels")
    mask = np.zeros(L0.shape, np.uint8)
    cv2.ellipse(mask, (int(round(ellipse[0])), int(round(ellipse[1]))),
                (int(round(ellipse[2])), int(round(ellipse[3]))), 0, 0, 360, 255, -1)
    uv0 = good_corners(L0, mask, max_points)
    if len(uv0) < min_inliers:
        raise FeatureError(
            f"only {len(uv0)} trackable points inside the head ellipse "
            f"{tuple(round(v) for v in ellipse)} of the reference frame (need {min_inliers}); "
            "check that the ellipse covers the face, the lighting and the focus")
    d0, ok0 = initial_disparities(L0, R0, uv0, max_dy_px, fb_max_px)
    uv0, d0 = uv0[ok0], d0[ok0]
    if len(uv0) < min_inliers:
        raise FeatureError(f"only {len(uv0)} head points matched between the left and right "
                           f"reference images (need {min_inliers}); is the pair rectified "
                           "(same rows), and are left and right not swapped?")
    X_ref = triangulate(uv0, d0, calib)
    p = dict(min_inliers=min_inliers, threshold_px=threshold_px, fb_max_px=fb_max_px,
             max_dy_px=max_dy_px, replenish=replenish, max_points=max_points)

    def after():
        while True:
            a, b = next(it_l, None), next(it_r, None)
            if a is None and b is None:
                return
            if (a is None) != (b is None):
                raise FeatureError("left and right videos differ in length (one ended "
                                   "early); cut both to the same synchronised span")
            yield a, b

    fwd = _track_pass(after(), L0, _Model(X_ref, uv0, d0), calib, rng, p)
    bwd = _track_pass(reversed(before[:-1]), L0, _Model(X_ref, uv0, d0), calib, rng, p)
    ref = dict(valid=True, n_tracked=len(uv0), n_inliers=len(uv0), rms=0.0,
               R=np.eye(3), t=np.zeros(3))
    rows = bwd[::-1] + [ref] + fwd
    valid = np.array([r["valid"] for r in rows], bool)
    T = len(rows)
    raw = np.full((T, 3), np.nan)
    trans = np.full((T, 3), np.nan)
    for k, r in enumerate(rows):
        if r["valid"]:
            raw[k] = matrix_to_euler(CV_TO_PROJECT @ r["R"] @ CV_TO_PROJECT)
            trans[k] = r["t"]
    notes = []
    if (~valid).any():
        notes.append(f"{int((~valid).sum())} of {T} frames invalid (lost region or too few "
                     "inliers); bridged by the Kalman smoother")
    angles = kalman_smooth(raw, valid, measurement_std=measurement_std,
                           acceleration_std=acceleration_std)
    return HeadPoseTrack(
        angles=angles, features=gesture_features(angles), valid=valid, raw_angles=raw,
        translation=trans, n_tracked=np.array([r["n_tracked"] for r in rows]),
        n_inliers=np.array([r["n_inliers"] for r in rows]),
        reprojection_error=np.array([r["rms"] for r in rows], float), ellipse=ellipse,
        ref_frame=ref_frame, n_reference_points=len(X_ref), fps=fps_l, notes=notes)

