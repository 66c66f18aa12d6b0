"""Video input of §2.1: the left and right views as gray uint8 frames, one at a time.

OpenCV (``cv2``) is imported inside the functions of this package that use it: it costs
~0.5 s at start-up, and the calibration, the rigid fit, the smoother and the accuracy do
without it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterator

import numpy as np

from analysis.core.errors import FeatureError

__all__ = ["open_frames"]


def open_frames(src, name: str) -> tuple[Iterator[np.ndarray], int | None, tuple, float | None]:
    """Gray uint8 frames of an array (T, H, W, 3) RGB / (T, H, W) or a video path.

    Parameters
    ----------
    src : str, Path or ndarray
        A video file OpenCV can decode, or the frames.
    name : str
        ``"left"`` or ``"right"``, for messages.

    Returns
    -------
    frames : iterator of ndarray, shape (H, W), uint8
        Decoded lazily (a video is read frame by frame).
    n_frames : int or None
        The frame count (None when the container does not say).
    size : tuple (H, W)
    fps : float or None
        The container's frame rate; None for arrays.

    Raises
    ------
    FeatureError
        A missing or undecodable file, or an array of the wrong dtype or shape.
    """
    import cv2  # late: heavy start-up (module docstring)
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

