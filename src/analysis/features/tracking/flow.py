"""Steps 2 and 3 of §2.1: sparse optical flow and stereo matching by Lucas–Kanade.

Good features (Shi–Tomasi corners) are followed from frame to frame by pyramidal LK, and
matched between the rectified left and right images along the epipolar row; every match is
checked forward–backward. The disparities of the reference frame, which have no prior, come
from semi-global matching refined by LK (:func:`initial_disparities`).

OpenCV is imported inside each function: it costs ~0.5 s at start-up
(:mod:`analysis.features.tracking.video`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["FLOW_WINDOW", "STEREO_WINDOW", "lk_flow", "stereo_disparities", "good_corners",
           "initial_disparities"]

#: LK windows (pixels): temporal flow, and stereo matching. Choice: small windows. A large
#: window spans a curved, rotating surface whose far side foreshortens more than its near side,
#: which biases translational LK; 9×9 gave the smallest angle errors and nearly unbiased stereo
#: disparities on the ray-cast test head (tests/_stereo_scene.py; figures in bench/README.md).
FLOW_WINDOW, STEREO_WINDOW = 9, 9


def _lk(a, b, pts, guess, win=FLOW_WINDOW):
    """Pyramidal LK a → b from ``guess`` (3 levels): (positions in b, status)."""
    import cv2  # late: heavy start-up (module docstring)
    if len(pts) == 0:
        return np.zeros((0, 2)), np.zeros(0, bool)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
    p1, st, _ = cv2.calcOpticalFlowPyrLK(a, b, pts.astype(np.float32).reshape(-1, 1, 2),
                                         guess.astype(np.float32).reshape(-1, 1, 2),
                                         flags=cv2.OPTFLOW_USE_INITIAL_FLOW, criteria=crit,
                                         winSize=(win, win), maxLevel=3)
    return p1.reshape(-1, 2).astype(float), st.reshape(-1).astype(bool)


def lk_flow(a, b, pts, guess, fb_max, win=FLOW_WINDOW):
    """LK flow of points from image a to image b, with a forward–backward check.

    Parameters
    ----------
    a, b : ndarray, shape (H, W), uint8
        Gray images.
    pts : ndarray, shape (n, 2), pixels
        Points in ``a``.
    guess : ndarray, shape (n, 2), pixels
        Where they are expected in ``b`` (the search starts there).
    fb_max : float, pixels
        A point is kept when flowing it back from ``b`` lands within this of where it started.
    win : int, default :data:`FLOW_WINDOW`

    Returns
    -------
    positions : ndarray, shape (n, 2), pixels in ``b``
    ok : ndarray, shape (n,), bool
        Found both ways, inside ``b`` and back within ``fb_max``.
    """
    pb, st = _lk(a, b, pts, guess, win)
    back, stb = _lk(b, a, pb, pts, win)
    h, w = a.shape
    inside = (pb[:, 0] >= 0) & (pb[:, 0] <= w - 1) & (pb[:, 1] >= 0) & (pb[:, 1] <= h - 1)
    return pb, st & stb & inside & (np.linalg.norm(back - pts, axis=1) <= fb_max)


def stereo_disparities(left, right, uv, guess_d, max_dy, fb_max):
    """Disparities of left points by LK along the rectified row (left → right, checked back).

    Parameters
    ----------
    left, right : ndarray, shape (H, W), uint8
        The rectified pair of one frame.
    uv : ndarray, shape (n, 2), pixels
        Points in the left image.
    guess_d : ndarray, shape (n,), pixels
        Expected disparities (the search starts at ``u − guess_d`` on the same row).
    max_dy, fb_max : float, pixels
        A match more than ``max_dy`` off the row, or failing the forward–backward check by more
        than ``fb_max``, is dropped.

    Returns
    -------
    d : ndarray, shape (n,), pixels
        ``u_left − u_right``.
    ok : ndarray, shape (n,), bool
        Matched, on the row, and ``d > 0.5`` (in front of the rig).
    """
    guess = np.column_stack([uv[:, 0] - guess_d, uv[:, 1]])
    pr, ok = lk_flow(left, right, uv, guess, fb_max, STEREO_WINDOW)
    d = uv[:, 0] - pr[:, 0]
    return d, ok & (np.abs(pr[:, 1] - uv[:, 1]) <= max_dy) & (d > 0.5)


def good_corners(gray, mask, max_points):
    """Shi–Tomasi corners (quality 0.01, 5 px apart, 5×5 blocks) inside ``mask``, (n, 2) pixels."""
    import cv2  # late: heavy start-up (module docstring)
    pts = cv2.goodFeaturesToTrack(gray, maxCorners=max_points, qualityLevel=0.01,
                                  minDistance=5, mask=mask, blockSize=5)
    return np.zeros((0, 2)) if pts is None else pts.reshape(-1, 2).astype(float)


def initial_disparities(L, R, uv, max_dy, fb_max):
    """Disparities with no prior: OpenCV semi-global matching (StereoSGBM) for the coarse
    value at each point, refined to sub-pixel by LK along the row (checked back).

    Returns ``(d, ok)`` as :func:`stereo_disparities`, ``ok`` also requiring the refined value
    within 3 px of the coarse one.

    Choice: SGBM with 5×5 blocks over ``16·⌈W/32⌉`` disparity levels (up to half the image
    width, so any head in front of the rig is covered); the coarse value is the median of
    the valid SGBM disparities in a 7×7 neighbourhood of the point. Points whose SGBM
    neighbourhood is invalid fall back to the median of the others.
    """
    import cv2  # late: heavy start-up (module docstring)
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
    d, ok = stereo_disparities(L, R, uv, guess, max_dy, fb_max)
    return d, ok & (np.abs(d - guess) <= 3.0)

