"""Frame rates of pose files: from a time-stamp column, a printed frame period, or an option.

Pose formats state their rate in different ways (OpenFace a ``timestamp`` column rounded to
1 ms, BVH a printed ``Frame Time``, SMPL-X a ``mocap_frame_rate`` field, the rest a manifest
option). Each way passes through here so that a file written at 30 fps reads back as exactly
30.0 Hz, and a rate that is not a positive number is refused with a message naming the fix.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from analysis.core.errors import PoseError

__all__ = ["snap_fps", "positive_fps", "timestamps_fps"]


def snap_fps(fps: float, span: float, resolution: float) -> float:
    """Snap a rate measured over ``span`` seconds to the nominal rate it stands for.

    Candidates, in order: the nearest integer rate (30), the nearest NTSC rate
    ``k·1000/1001`` (29.97), the nearest multiple of 0.001 Hz; the first one within what
    rounding the two end time stamps to ``resolution`` seconds explains
    (``|Δfps| ≤ fps·resolution/span``) is returned, else the measured rate.
    """
    tol = fps * resolution / span if span > 0 else 0.0
    for cand in (round(fps), round(fps * 1.001) / 1.001, round(fps, 3)):
        if cand > 0 and abs(fps - cand) <= tol:
            return float(cand)
    return float(fps)


def positive_fps(value: Any, path: Path, what: str) -> float:
    """``float(value)`` if it is a finite positive rate (Hz), else :class:`PoseError`.

    ``what`` names where the value came from (``"pose option fps"``, ``"mocap_frame_rate"``).
    """
    try:
        fps = float(value)
    except (TypeError, ValueError):
        fps = float("nan")
    if not (math.isfinite(fps) and fps > 0):
        raise PoseError(f"pose file {path}: {what} = {value!r} is not a positive frame rate; "
                        "give the rate in Hz with the manifest's pose option `fps:`")
    return fps


def timestamps_fps(t: np.ndarray, path: Path, name: str, resolution: float,
                   tolerance: float = 0.25) -> float:
    """Frame rate from a time-stamp column (seconds), written to ``resolution`` seconds.

    The rate must be constant, as for the pose csv: every period within ``tolerance`` of
    the median (a dropped frame, a period of 2×, is refused). The measured rate
    ``(n − 1) / span`` is snapped by :func:`snap_fps`.
    """
    if not np.all(np.isfinite(t)):
        raise PoseError(f"pose file {path}: {name} has NaN/inf values; the file is damaged")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0)) + 1
        raise PoseError(f"pose file {path}, frame {k}: {name} {t[k]:.6f} s does not increase; "
                        "rows must be one per frame in time order")
    med = float(np.median(dt))
    if np.any(np.abs(dt - med) > tolerance * med):
        k = int(np.argmax(np.abs(dt - med) > tolerance * med))
        raise PoseError(f"pose file {path}, frames {k}-{k + 1}: period {dt[k]:.6f} s differs "
                        f"from the median {med:.6f} s by more than {tolerance:.0%}; the frame "
                        "rate must be constant (a dropped frame? re-extract from the video)")
    span = float(t[-1] - t[0])
    return snap_fps((len(t) - 1) / span, span, resolution)
