"""Step 1 of §2.1: an ellipse around the head in the reference frame k_r."""

from __future__ import annotations

import os

import numpy as np

__all__ = ["detect_head_ellipse", "HAAR_CASCADES"]

#: OpenCV-shipped cascades tried in order. Choice: ``alt2`` first — on the rendered demo head
#: (analysis.render, 640×480 front view) it finds the face where ``default`` does not; both
#: find the real StyleTalk faces.
HAAR_CASCADES = ("haarcascade_frontalface_alt2.xml", "haarcascade_frontalface_default.xml")


def detect_head_ellipse(gray: np.ndarray) -> tuple[float, float, float, float] | None:
    """Head ellipse ``(cx, cy, half_w, half_h)`` from OpenCV's frontal-face Haar cascades.

    The largest detection of the first cascade in :data:`HAAR_CASCADES` that finds one.
    Choice: the ellipse is centred on the face box, with half-width 0.5× the box width and
    half-height 0.65× the box height — the Haar box spans brows to chin, and the ellipse
    reaches up over the forehead, where texture helps the flow, while staying off the
    background at the sides.

    Parameters
    ----------
    gray : ndarray, shape (H, W), uint8
        The left reference frame.

    Returns
    -------
    tuple (cx, cy, half_w, half_h) of float, pixels, or None if no face is found.
    """
    import cv2  # late: heavy start-up (analysis.features.tracking.video)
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

