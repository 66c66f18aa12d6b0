"""Synthesis of head motion from speech (§4): segments, generation, smoothing.

Re-exports only; the numerical code lives in the submodules:
:mod:`.segments` (step iv), :mod:`.mlpg` (delta-consistent generation), :mod:`.smoothing` (step v).
"""

from __future__ import annotations

from .mlpg import mlpg, mlpg_system
from .segments import merge_short_runs, runs_to_segments, segments_to_labels
from .smoothing import GAUSSIAN_FRAMES, MEDIAN_FRAMES, gaussian_kernel, smooth_angles

__all__ = [
    "mlpg",
    "mlpg_system",
    "merge_short_runs",
    "runs_to_segments",
    "segments_to_labels",
    "GAUSSIAN_FRAMES",
    "MEDIAN_FRAMES",
    "gaussian_kernel",
    "smooth_angles",
]
