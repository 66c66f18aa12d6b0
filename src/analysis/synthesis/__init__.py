"""Synthesis of head motion from speech (§4): segments, generation, smoothing.

Re-exports only; the numerical code lives in the submodules:
:mod:`.segments` (step iv), :mod:`.mlpg` (delta-consistent generation), :mod:`.smoothing` (step v).
"""

from __future__ import annotations

from analysis.synthesis.mlpg import mlpg, mlpg_system
from analysis.synthesis.segments import merge_short_runs, runs_to_segments, segments_to_labels
from analysis.synthesis.smoothing import (GAUSSIAN_FRAMES, MEDIAN_FRAMES, gaussian_kernel, smooth_angles)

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


def __getattr__(name: str):
    # synthesize & co. import the HMM layer; load them only when asked for
    if name in ("synthesize", "synthesize_from_labels", "HeadMotion", "generate_angles"):
        from analysis.synthesis import generate
        return getattr(generate, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
