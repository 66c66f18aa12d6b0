"""The ``stereo-video`` pose format: a rectified stereo pair, tracked by the §2.1 tracker.

Manifest entry: ``pose: {format: stereo-video, left: L.mkv, right: R.mkv, calibration:
cal.yaml}`` (``left`` stands for ``path``; the calibration YAML has exactly ``fx, fy, cx, cy,
baseline``); optional ``ellipse: [cx, cy, half_w, half_h]`` (pixels of the left reference
frame, for heads the face detector misses) and ``fps`` (default: the video's).

Layering. The corpus layer sits below ``features`` and never imports it, yet angles from
video need the tracker (:func:`analysis.features.tracking.track_head`) and its calibration
(:class:`analysis.features.tracking.StereoCalibration`). So this module owns what a manifest
sees — the entry's keys, the file checks, the video probe, the error messages — and the
features layer supplies the algorithm from above through :func:`register_stereo_tracker`:
:mod:`analysis.features.stereo_format` makes that call when it is imported, and
:mod:`analysis.demo` (hence the pipeline, the sweep and the notebooks) imports it. Without a
registered tracker a stereo-video entry is refused with a :class:`PoseError` that names the
import to add.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from analysis.core.errors import FeatureError, PoseError
from analysis.corpus.formats.base import PoseData, PoseFormat
from analysis.corpus.framerate import positive_fps

__all__ = ["StereoVideoFormat", "StereoTracker", "register_stereo_tracker", "stereo_tracker"]


class TrackResult(Protocol):
    """What the tracker returns (:class:`analysis.features.tracking.HeadPoseTrack`)."""

    angles: np.ndarray   # (n_frames, 3) degrees [pitch, yaw, roll]
    valid: np.ndarray    # (n_frames,) bool, False where the tracker lost the head
    notes: list[str]


@dataclass(frozen=True)
class StereoTracker:
    """The two functions the stereo-video format borrows from the features layer.

    Attributes
    ----------
    load_calibration : callable ``(path) -> calibration``
        Reads and validates the calibration YAML; raises
        :class:`~analysis.core.errors.FeatureError` naming what is wrong.
    track : callable ``(left, right, calibration, *, ellipse, rng) -> TrackResult``
        Tracks the head through the two videos; raises ``FeatureError`` when it cannot.
    """

    load_calibration: Callable[[Path], Any]
    track: Callable[..., TrackResult]


_TRACKER: StereoTracker | None = None


def register_stereo_tracker(load_calibration: Callable[[Path], Any],
                            track: Callable[..., TrackResult]) -> StereoTracker:
    """Give the stereo-video format its calibration loader and tracker (called from above).

    :mod:`analysis.features.stereo_format` calls it with
    ``StereoCalibration.load`` and ``track_head``; a later call replaces the earlier one.
    """
    global _TRACKER
    _TRACKER = StereoTracker(load_calibration, track)
    return _TRACKER


def stereo_tracker() -> StereoTracker | None:
    """The registered :class:`StereoTracker`, or None when none is registered yet."""
    return _TRACKER


def _require_tracker(path: Path) -> StereoTracker:
    if _TRACKER is None:
        raise PoseError(f"stereo-video pose {path}: no stereo tracker is registered; "
                        "`import analysis.features.stereo_format` first (analysis.demo and "
                        "the pipeline do) so that the corpus can read tracked angles")
    return _TRACKER


def _probe_video(path: Path) -> tuple[int, tuple[int, int], float]:
    """``(n_frames, (width, height), fps)`` of a video, reading its first frame."""
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened() or not cap.read()[0]:
            raise PoseError(f"stereo video {path} cannot be read by OpenCV; re-encode it "
                            "(e.g. ffmpeg -i IN -c:v ffv1 OUT.mkv)")
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
    finally:
        cap.release()
    return n, size, fps


class StereoVideoFormat(PoseFormat):
    """Rectified stereo video, tracked by the registered tracker (§2.1; see the module doc).

    Loading the manifest only probes the files (both readable, same frame count and size,
    calibration valid); :meth:`read` runs the tracker (seeded, so the same videos give the
    same angles) and marks frames it could not track as invalid in :class:`PoseData`.
    """

    name = "stereo-video"
    options = {"right": None, "calibration": None, "ellipse": None, "fps": None}
    path_options = ("right", "calibration")

    def _check(self, path, right, calibration, fps):
        for what, v in (("right", right), ("calibration", calibration)):
            if v is None:
                raise PoseError(f"stereo-video pose {path}: the manifest's pose entry needs "
                                f"`{what}:` (the right video and the calibration YAML)")
            if not Path(v).is_file():
                raise PoseError(f"stereo-video pose: {what} file {v} does not exist; fix the "
                                "path (relative paths resolve against the manifest's folder)")
        nl, sl, fl = _probe_video(path)
        nr, sr, _ = _probe_video(Path(right))
        if sl != sr:
            raise PoseError(f"stereo videos {path} and {right} differ in size ({sl} vs {sr}); "
                            "a rectified pair has equal image sizes")
        if nl != nr:
            raise PoseError(f"stereo videos {path} and {right} differ in length ({nl} vs {nr} "
                            "frames); cut both to the same synchronised span")
        tracker = _require_tracker(path)
        try:
            calib = tracker.load_calibration(calibration)
        except FeatureError as exc:
            raise PoseError(str(exc)) from None
        rate = positive_fps(fps if fps is not None else fl, path,
                            "pose option fps" if fps is not None else "the video's frame rate")
        return nl, rate, calib, tracker

    def probe(self, path, *, right=None, calibration=None, ellipse=None, fps=None):
        n, rate, _, _ = self._check(path, right, calibration, fps)
        return n, rate, []

    def read(self, path, *, right=None, calibration=None, ellipse=None, fps=None) -> PoseData:
        n, rate, calib, tracker = self._check(path, right, calibration, fps)
        try:
            tr = tracker.track(path, right, calib, ellipse=ellipse, rng=np.random.default_rng(0))
        except FeatureError as exc:
            raise PoseError(f"stereo-video pose {path}: {exc}") from None
        return PoseData(tr.angles, rate, tr.valid, [f"{path.name}: {m}" for m in tr.notes])
