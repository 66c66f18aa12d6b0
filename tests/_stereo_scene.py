"""A ray-cast stereo scene for tracking tests: a solid-textured ellipsoid head before a
textured wall, seen by a rectified pair (independent of analysis.render).

The texture is a sum of random 3-D cosines evaluated at the surface point in the head's own
frame, so it moves rigidly with the head (a planted truth for the tracker).
"""

from __future__ import annotations

import numpy as np

from analysis.core.rotations import euler_to_matrix
from analysis.features.tracking import CV_TO_PROJECT, StereoCalibration, project

AXES = np.array([0.08, 0.11, 0.095])        # head semi-axes (m), OpenCV x, y, z
CENTRE = np.array([0.0, 0.0, 0.75])          # head centre in the left camera (m)


def calibration(width: int = 320, height: int = 240) -> StereoCalibration:
    f = 1.25 * width
    return StereoCalibration(fx=f, fy=f, cx=width / 2 - 0.5, cy=height / 2 - 0.5,
                             baseline=0.12)


def _texture(p, seed):
    r = np.random.default_rng(seed)
    k = r.normal(0, 1, (24, 3))
    k *= (2 * np.pi / r.uniform(0.02, 0.06, 24) / np.linalg.norm(k, axis=1))[:, None]
    ph = r.uniform(0, 2 * np.pi, 24)
    return np.cos(p @ k.T + ph).mean(axis=-1)


def _candidates(c, o, calib: StereoCalibration, width: int, height: int) -> np.ndarray:
    """Flat indices of the pixels whose rays may meet the head: the image box of the head's
    bounding sphere (radius max(AXES) about ``c``, camera at ``o``), 2 px wider; every other
    ray misses the ellipsoid (``disc <= 0`` there), so testing these alone gives the same frame."""
    r = AXES.max()
    x, y, z = c - o
    if z - r <= 0:  # the sphere reaches the camera plane: every pixel
        return np.arange(width * height)
    box = []
    for q, f, cq, n in ((x, calib.fx, calib.cx, width), (y, calib.fy, calib.cy, height)):
        ends = [(q + sgn * r) / (z + dz) for sgn in (-1, 1) for dz in (-r, r)]
        lo = int(np.floor(cq + f * min(ends))) - 2
        hi = int(np.ceil(cq + f * max(ends))) + 2
        box.append((max(lo, 0), min(hi, n - 1)))
    (u0, u1), (v0, v1) = box
    if u0 > u1 or v0 > v1:
        return np.zeros(0, dtype=np.intp)
    return (np.arange(v0, v1 + 1)[:, None] * width + np.arange(u0, u1 + 1)[None, :]).ravel()


def render_pair(angles, calib: StereoCalibration, width=320, height=240, seed=0,
                translation=None):
    """Left/right uint8 RGB frames (T, H, W, 3) of the head at project angles (T, 3) degrees.

    Each frame ray-casts only the pixels of :func:`_candidates` (the head's bounding box): the
    same frames as testing every pixel, at about a quarter of the CPU."""
    angles = np.atleast_2d(angles)
    T = len(angles)
    trans = np.zeros((T, 3)) if translation is None else np.asarray(translation)
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    d = np.stack([(u - calib.cx) / calib.fx, (v - calib.cy) / calib.fy, np.ones_like(u, float)],
                 -1).reshape(-1, 3)
    out = []
    Rp = euler_to_matrix(angles)
    for o in (np.zeros(3), np.array([calib.baseline, 0, 0])):
        frames = np.empty((T, height, width, 3), np.uint8)
        # wall at z = 2 m
        s = (2.0 - o[2]) / d[:, 2]
        wall = 0.5 + 0.35 * _texture(o + s[:, None] * d, seed + 1)
        for k in range(T):
            R = CV_TO_PROJECT @ Rp[k] @ CV_TO_PROJECT
            c = CENTRE + trans[k]
            box = _candidates(c, o, calib, width, height)
            pl = (R.T @ (o - c)) / AXES
            dl = (d[box] @ R) / AXES
            A = (dl ** 2).sum(1)
            B = 2 * dl @ pl
            Cq = (pl ** 2).sum() - 1
            disc = B ** 2 - 4 * A * Cq
            inside = np.flatnonzero(disc > 0)
            hit = box[inside]
            tt = (-B[inside] - np.sqrt(disc[inside])) / (2 * A[inside])
            ploc = (pl + tt[:, None] * dl[inside]) * AXES
            img = wall.copy()
            img[hit] = 0.55 + 0.4 * _texture(ploc, seed)
            frames[k] = np.clip(img * 255, 0, 255).astype(np.uint8).reshape(height, width, 1)
        out.append(frames)
    return out[0], out[1]


def head_ellipse(calib: StereoCalibration):
    (uv,), _ = project(CENTRE[None], calib)
    return (uv[0], uv[1], 0.9 * calib.fx * AXES[0] / CENTRE[2],
            0.9 * calib.fy * AXES[1] / CENTRE[2])
