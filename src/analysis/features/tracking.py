"""Head-pose tracking from rectified stereo video (§2.1): the paper's own front end for f^g.

The paper's steps, one function each:

1. an ellipse around the head in the reference frame k_r (:func:`detect_head_ellipse`, OpenCV's
   Haar face detector, or given);
2. per frame k, 2-D optical flow of good features inside the ellipse **with respect to the
   reference frame** (pyramidal Lucas–Kanade ``ref → k``, seeded with the prediction of the
   previous pose, checked forward–backward);
3. disparity by Lucas–Kanade between the rectified left and right images (a sparse stereo
   match along the epipolar row) and triangulation (:func:`triangulate`);
4. the rigid rotation + translation carrying the reference points to frame k
   (:func:`kabsch` inside :func:`ransac_rigid`, then a Gauss–Newton refinement of the
   reprojection error in both images);
5. Euler angles (project convention, :mod:`analysis.features.gesture`) of that rotation —
   relative to the reference frame by construction;
6. Kalman post-smoothing (:func:`kalman_smooth`), and f^g with first differences.

Coordinates. Triangulation works in the left camera's OpenCV frame (x right, y down, z forward
into the scene, metres). A rotation ``R_cv`` found there is the project's head rotation
``R = C·R_cv·C`` with ``C = diag(1, −1, −1)`` (x right, y up, z toward the camera); with the
head facing the camera in the reference frame this is the head's rotation in the project's
convention: +pitch = nose down, +yaw = nose to the viewer's right, +roll = top of the head to
the viewer's left.

Choices (where the paper is silent) are written on each function; the main ones: sparse
features (Shi–Tomasi, up to 300) rather than dense flow, reprojection-error inlier test
(2 px) for RANSAC, constant-velocity Kalman model smoothed with Rauch–Tung–Striebel
(post-processing is offline, so a smoother, not a lagging causal filter), frames with fewer
than ``min_inliers`` RANSAC inliers invalid and bridged by the smoother, no reference
re-selection.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from analysis.core.errors import FeatureError
from analysis.features.gesture import gesture_features
from analysis.core.rotations import matrix_to_euler

__all__ = [
    "StereoCalibration", "HeadPoseTrack", "track_head", "detect_head_ellipse", "triangulate",
    "project", "kabsch", "ransac_rigid", "kalman_smooth", "CV_TO_PROJECT", "tracking_accuracy",
]

#: diag(1, −1, −1): OpenCV camera axes ↔ project axes (its own inverse).
CV_TO_PROJECT = np.diag([1.0, -1.0, -1.0])

_CALIB_KEYS = ("fx", "fy", "cx", "cy", "baseline")


# --------------------------------------------------------------------------- calibration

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
        import yaml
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
        return {k: getattr(self, k) for k in _CALIB_KEYS}


# --------------------------------------------------------------------------- geometry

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


def _rotvec_to_matrix(w) -> np.ndarray:
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3)
    k = np.asarray(w) / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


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
            J[:, j] = (_reproj_residuals(_rotvec_to_matrix(dw) @ R, t + dt, X_ref, uv,
                                         u_right, calib).reshape(-1) - r0) / eps
        step, *_ = np.linalg.lstsq(J, -r0, rcond=None)
        R = _rotvec_to_matrix(step[:3]) @ R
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


# --------------------------------------------------------------------------- Kalman

def kalman_smooth(z, valid=None, *, measurement_std: float = 0.15,
                  acceleration_std: float = 1.0) -> np.ndarray:
    """Constant-velocity Kalman filter + Rauch–Tung–Striebel smoother, per column.

    Model per angle (one frame = one time step): state ``[θ, θ']``, ``θ_k = θ_{k−1} +
    θ'_{k−1}``, ``θ'_k = θ'_{k−1} + a``, ``a ~ N(0, acceleration_std²)`` (discrete white-noise
    acceleration), measurement ``z_k = θ_k + N(0, measurement_std²)``. Frames with
    ``valid = False`` (or NaN) get no measurement update: the smoother bridges them along the
    constant-velocity prediction, pulled to the next valid frame.

    Parameters
    ----------
    z : array_like, shape (n_frames,) or (n_frames, d)
        Measurements (e.g. degrees).
    valid : array_like of bool, shape (n_frames,), optional
    measurement_std, acceleration_std : float
        Degrees and degrees per frame². Choice for head tracking (defaults 0.15°, 1.0°/frame²),
        from measurements on the demo speaker's smoke test recording rendered at 640×480
        (notebook 01b): the raw per-frame tracking error had std 0.17° (pitch), 0.10° (yaw),
        0.03° (roll), hence 0.15°; the demo's fastest gestures (an 11° shake in ≈ 1 s) reach
        ≈ 2°/frame², hence 1.0. MAE against the truth was 0.19/0.14/0.11° with these values
        and 0.25/0.20/0.17° with 0.3°, 0.3°/frame² (over-smoothing; the truth carries 0.3°
        white jitter, which a smoother necessarily removes).

    Returns
    -------
    ndarray, same shape as ``z``
        Smoothed values; every frame finite once at least one frame is valid.
    """
    z = np.asarray(z, float)
    one = z.ndim == 1
    Z = z[:, None] if one else z
    n, dim = Z.shape
    ok = np.isfinite(Z).all(axis=1)
    if valid is not None:
        ok &= np.asarray(valid, bool)
    if not ok.any():
        raise FeatureError("kalman_smooth: no valid measurement at all; nothing to smooth "
                           "(tracking failed on every frame)")
    if measurement_std <= 0 or acceleration_std <= 0:
        raise FeatureError("kalman_smooth: measurement_std and acceleration_std must be > 0")
    F = np.array([[1.0, 1.0], [0.0, 1.0]])
    q = acceleration_std ** 2
    Q = q * np.array([[0.25, 0.5], [0.5, 1.0]])
    r = measurement_std ** 2
    first = int(np.argmax(ok))
    x = np.zeros((dim, 2))
    x[:, 0] = Z[first]
    P = np.array([[r, 0.0], [0.0, 100.0]])
    xf = np.empty((n, dim, 2))
    Pf = np.empty((n, 2, 2))
    xp_all = np.empty((n, dim, 2))
    Pp_all = np.empty((n, 2, 2))
    for k in range(n):
        if k > 0:
            x = x @ F.T
            P = F @ P @ F.T + Q
        xp_all[k], Pp_all[k] = x, P
        if ok[k]:
            S = P[0, 0] + r
            K = P[:, 0] / S
            x = x + (Z[k] - x[:, 0])[:, None] * K[None, :]
            P = P - np.outer(K, P[0, :])
        xf[k], Pf[k] = x, P
    xs = xf.copy()
    for k in range(n - 2, -1, -1):
        G = Pf[k] @ F.T @ np.linalg.inv(Pp_all[k + 1])
        xs[k] = xf[k] + (xs[k + 1] - xp_all[k + 1]) @ G.T
    out = xs[:, :, 0]
    return out[:, 0] if one else out


# --------------------------------------------------------------------------- frames, ellipse

def _open_frames(src, name: str) -> tuple[Iterator[np.ndarray], int | None, tuple, float | None]:
    """Gray uint8 frames of an array (T, H, W, 3) RGB / (T, H, W) or a video path."""
    import cv2
    if isinstance(src, (str, os.PathLike)):
        path = Path(src)
        if not path.is_file():
            raise FeatureError(f"{name} video {path} does not exist; check the path")
        cap = cv2.VideoCapture(str(path))
        ok, first = cap.read() if cap.isOpened() else (False, None)
        if not ok:
            cap.release()
            raise FeatureError(f"{name} video {path} cannot be read by OpenCV (codec or file "
                               "damaged); re-encode it, e.g. ffmpeg -i IN -c:v libx264 OUT.mp4")
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or None
        fps = cap.get(cv2.CAP_PROP_FPS) or None

        def gen():
            frame = first
            try:
                while frame is not None:
                    yield cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
                    ok, frame = cap.read()
                    if not ok:
                        frame = None
            finally:
                cap.release()
        return gen(), count, first.shape[:2], fps
    a = np.asarray(src)
    if a.dtype != np.uint8 or a.ndim not in (3, 4) or (a.ndim == 4 and a.shape[-1] != 3):
        raise FeatureError(f"{name} must be a video path or a (T, H, W, 3) uint8 RGB array "
                           f"(or (T, H, W) gray), got {a.dtype} {a.shape}")
    if a.shape[0] < 1:
        raise FeatureError(f"{name} has no frames")

    def gen_arr():
        for f in a:
            yield cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) if f.ndim == 3 else f
    return gen_arr(), a.shape[0], a.shape[1:3], None


#: OpenCV-shipped cascades tried in order. Choice: ``alt2`` first — on the rendered demo head
#: (analysis.render, 640×480 front view) it finds the face where ``default`` does not; both
#: find the real StyleTalk faces.
HAAR_CASCADES = ("haarcascade_frontalface_alt2.xml", "haarcascade_frontalface_default.xml")


def detect_head_ellipse(gray: np.ndarray) -> tuple[float, float, float, float] | None:
    """Head ellipse ``(cx, cy, half_w, half_h)`` from OpenCV's frontal-face Haar cascades.

    The largest detection of the first cascade in :data:`HAAR_CASCADES` that finds one. Choice: the ellipse is centred on the face box, with
    half-width 0.5× the box width and half-height 0.65× the box height — the Haar box spans
    brows to chin, and the ellipse reaches up over the forehead, where texture helps the
    flow, while staying off the background at the sides. Returns None if no face is found.
    """
    import cv2
    faces = ()
    for name in HAAR_CASCADES:
        cascade = cv2.CascadeClassifier(os.path.join(cv2.data.haarcascades, name))
        faces = cascade.detectMultiScale(gray, scaleFactor=1.1, minNeighbors=5,
                                         minSize=(max(24, gray.shape[1] // 16),) * 2)
        if len(faces):
            break
    if len(faces) == 0:
        return None
    x, y, w, h = max(faces, key=lambda f: f[2] * f[3])
    return (x + w / 2.0, y + h / 2.0 - 0.1 * h, 0.5 * w, 0.65 * h)


# --------------------------------------------------------------------------- the tracker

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


#: LK windows (pixels): temporal flow, and stereo matching. Choice from measurements on the
#: ray-cast test head (tests/_stereo_scene.py: 320×240, baseline 0.12 m at 0.75 m, yaw ±20°,
#: 60 frames): the mean absolute yaw error was 3.5° with 21×21 windows, 1.0° with 15×15,
#: 0.4° with 9×9 (pitch 0.15°, roll 0.13°). A large window spans a curved, rotating surface
#: whose far side foreshortens more than its near side, which biases translational LK; at
#: 9×9 the stereo disparities are also nearly unbiased (−0.07 px vs −0.27 px at 21×21).
FLOW_WINDOW, STEREO_WINDOW = 9, 9


def _lk(cv2, a, b, pts, guess, win=FLOW_WINDOW):
    if len(pts) == 0:
        return np.zeros((0, 2)), np.zeros(0, bool)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
    p1, st, _ = cv2.calcOpticalFlowPyrLK(a, b, pts.astype(np.float32).reshape(-1, 1, 2),
                                         guess.astype(np.float32).reshape(-1, 1, 2),
                                         flags=cv2.OPTFLOW_USE_INITIAL_FLOW, criteria=crit,
                                         winSize=(win, win), maxLevel=3)
    return p1.reshape(-1, 2).astype(float), st.reshape(-1).astype(bool)


def _flow(cv2, a, b, pts, guess, fb_max, win=FLOW_WINDOW):
    """LK a → b with a forward–backward check; (positions in b, ok)."""
    pb, st = _lk(cv2, a, b, pts, guess, win)
    back, stb = _lk(cv2, b, a, pb, pts, win)
    h, w = a.shape
    inside = (pb[:, 0] >= 0) & (pb[:, 0] <= w - 1) & (pb[:, 1] >= 0) & (pb[:, 1] <= h - 1)
    return pb, st & stb & inside & (np.linalg.norm(back - pts, axis=1) <= fb_max)


def _stereo(cv2, left, right, uv, guess_d, max_dy, fb_max):
    """Disparities of left points by LK along the rectified row (left → right, checked back)."""
    guess = np.column_stack([uv[:, 0] - guess_d, uv[:, 1]])
    pr, ok = _flow(cv2, left, right, uv, guess, fb_max, STEREO_WINDOW)
    d = uv[:, 0] - pr[:, 0]
    return d, ok & (np.abs(pr[:, 1] - uv[:, 1]) <= max_dy) & (d > 0.5)


def _corners(cv2, gray, mask, max_points):
    pts = cv2.goodFeaturesToTrack(gray, maxCorners=max_points, qualityLevel=0.01,
                                  minDistance=5, mask=mask, blockSize=5)
    return np.zeros((0, 2)) if pts is None else pts.reshape(-1, 2).astype(float)


def _initial_disparities(cv2, L, R, uv, max_dy, fb_max):
    """Disparities with no prior: OpenCV semi-global matching (StereoSGBM) for the coarse
    value at each point, refined to sub-pixel by LK along the row (checked back).

    Choice: SGBM with 5×5 blocks over ``16·⌈W/32⌉`` disparity levels (up to half the image
    width, so any head in front of the rig is covered); the coarse value is the median of
    the valid SGBM disparities in a 7×7 neighbourhood of the point. Points whose SGBM
    neighbourhood is invalid fall back to the median of the others.
    """
    h, w = L.shape
    nd = 16 * max(1, int(math.ceil(w / 32)))
    sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=nd, blockSize=5,
                                 P1=8 * 25, P2=32 * 25, uniquenessRatio=10,
                                 speckleWindowSize=50, speckleRange=2,
                                 mode=cv2.STEREO_SGBM_MODE_SGBM)
    disp = sgbm.compute(L, R).astype(np.float32) / 16.0
    guess = np.full(len(uv), np.nan)
    for i, (u, v) in enumerate(np.round(uv).astype(int)):
        patch = disp[max(0, v - 3):v + 4, max(0, u - 3):u + 4]
        good = patch[patch > 0]
        if good.size:
            guess[i] = float(np.median(good))
    if np.isfinite(guess).sum() == 0:
        return np.zeros(len(uv)), np.zeros(len(uv), bool)
    guess[~np.isfinite(guess)] = np.nanmedian(guess)
    d, ok = _stereo(cv2, L, R, uv, guess, max_dy, fb_max)
    return d, ok & (np.abs(d - guess) <= 3.0)


class _Model:
    """The tracked head: 3-D points in the reference frame's coordinates, and where each is now."""

    def __init__(self, X, uv, d):
        self.X, self.uv, self.d = X, uv, d
        self.alive = np.ones(len(X), bool)


def _track_pass(cv2, frames, L0, R0, model: _Model, calib, rng, p) -> list[dict]:
    """Track frames in order, starting from the reference images; one dict per frame."""
    out = []
    L_prev, R_prev_img = L0, R0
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
            uvr, okr = _flow(cv2, L0, Lk, uv0, guess, p["fb_max_px"])
            model = m = _Model(X0.copy(), uvr, np.zeros(n0))
            m.alive = okr
            _, ur = project((R_pose @ X0.T).T + t_pose, calib)
            m.d = guess[:, 0] - ur
            idx = np.flatnonzero(m.alive)
            uvk, ok = m.uv[idx], np.ones(len(idx), bool)
        else:
            uvk, ok = _flow(cv2, L_prev, Lk, m.uv[idx], m.uv[idx], p["fb_max_px"])
        d, okd = _stereo(cv2, Lk, Rk, uvk, m.d[idx], p["max_dy_px"], p["fb_max_px"])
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
                _replenish(cv2, m, Lk, Rk, calib, R_pose, t_pose, p)
        out.append(dict(valid=good, n_tracked=int(ok.sum()), n_inliers=n_in,
                        rms=np.nan if fit is None else fit.rms_px,
                        R=fit.R if good else None, t=fit.t if good else None))
        L_prev, R_prev_img = Lk, Rk
    return out


def _replenish(cv2, m: _Model, L, R, calib, R_pose, t_pose, p) -> None:
    """Add corners inside the tracked region of frame k, mapped back to reference coordinates
    through the frame's pose (``X_ref = Rᵀ·(X_k − t)``), so that points lost to occlusion or
    foreshortening are replaced and the angles stay relative to the reference frame."""
    alive = np.flatnonzero(m.alive)
    if len(alive) < 3:
        return
    mask = np.zeros(L.shape, np.uint8)
    hull = cv2.convexHull(m.uv[alive].astype(np.float32)).astype(np.int32)
    cv2.fillConvexPoly(mask, hull, 255)
    for u, v in m.uv[alive]:
        cv2.circle(mask, (int(round(u)), int(round(v))), 5, 0, -1)
    new = _corners(cv2, L, mask, p["max_points"] - len(alive))
    if len(new) == 0:
        return
    d, ok = _stereo(cv2, L, R, new, np.full(len(new), np.median(m.d[alive])),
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
    import cv2
    if rng is None:
        rng = np.random.default_rng(0)
    calib = (calibration if isinstance(calibration, StereoCalibration)
             else StereoCalibration.load(calibration))
    gl, nl, size_l, fps_l = _open_frames(left, "left")
    gr, nr, size_r, fps_r = _open_frames(right, "right")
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
    uv0 = _corners(cv2, L0, mask, max_points)
    if len(uv0) < min_inliers:
        raise FeatureError(
            f"only {len(uv0)} trackable points inside the head ellipse "
            f"{tuple(round(v) for v in ellipse)} of the reference frame (need {min_inliers}); "
            "check that the ellipse covers the face, the lighting and the focus")
    d0, ok0 = _initial_disparities(cv2, L0, R0, uv0, max_dy_px, fb_max_px)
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

    fwd = _track_pass(cv2, after(), L0, R0, _Model(X_ref, uv0, d0), calib, rng, p)
    bwd = _track_pass(cv2, reversed(before[:-1]), L0, R0, _Model(X_ref, uv0, d0), calib,
                      rng, p)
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


# --------------------------------------------------------------------------- accuracy

def tracking_accuracy(est, truth, *, rng: np.random.Generator, n_boot: int = 1000,
                      block: int = 30) -> dict:
    """Per-axis accuracy of tracked angles against known ones, with a control and 95 % CIs.

    Parameters
    ----------
    est, truth : array_like, shape (T, 3), degrees
        Tracked and true angles, both relative to the same reference frame.
    rng : numpy.random.Generator
        Draws the bootstrap blocks.
    n_boot : int
    block : int
        Circular moving-block bootstrap block length in frames (1 s at 30 fps). Choice:
        errors of neighbouring frames are correlated (smoother, shared features), so frames
        are resampled in blocks (the CI of an i.i.d. bootstrap would be too narrow), wrapped
        around the end so that every frame is drawn equally often.

    Returns
    -------
    dict
        Per axis name: ``mae`` and ``mae_ci`` (degrees), ``corr`` and ``corr_ci``,
        ``control_mae`` — the MAE of the *still-head control* (angles ≡ 0, the reference
        pose), which any useful tracker must beat — and ``rmse``.
    """
    est, truth = np.asarray(est, float), np.asarray(truth, float)
    if est.shape != truth.shape or est.ndim != 2 or est.shape[1] != 3 or len(est) < 2 * block:
        raise FeatureError(f"tracking_accuracy needs two (T >= {2 * block}, 3) arrays of the "
                           f"same shape, got {est.shape} and {truth.shape}")
    T = len(est)
    starts = rng.integers(0, T, size=(n_boot, int(np.ceil(T / block))))
    idx = ((starts[:, :, None] + np.arange(block)) % T).reshape(n_boot, -1)[:, :T]
    out = {}
    for j, name in enumerate(("pitch", "yaw", "roll")):
        e, t = est[:, j], truth[:, j]
        err = np.abs(e - t)
        boot_mae = err[idx].mean(axis=1)
        eb, tb = e[idx], t[idx]
        eb = eb - eb.mean(axis=1, keepdims=True)
        tb = tb - tb.mean(axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            boot_r = (eb * tb).sum(1) / np.sqrt((eb ** 2).sum(1) * (tb ** 2).sum(1))
        out[name] = {
            "mae": float(err.mean()),
            "mae_ci": [float(v) for v in np.percentile(boot_mae, [2.5, 97.5])],
            "rmse": float(np.sqrt(np.mean((e - t) ** 2))),
            "corr": float(np.corrcoef(e, t)[0, 1]),
            "corr_ci": [float(v) for v in np.nanpercentile(boot_r, [2.5, 97.5])],
            "control_mae": float(np.abs(t).mean()),
        }
    return out
