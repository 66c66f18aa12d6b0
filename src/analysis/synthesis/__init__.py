"""Synthesis of head motion from speech (§4): segments, generation, smoothing.

Re-exports only; the numerical code lives in the submodules: :mod:`.generate` (steps i–v from
speech, and from labels), :mod:`.segments` (step iv), :mod:`.mlpg` (delta-consistent generation),
:mod:`.smoothing` (step v), :mod:`.beyond` (the step-iii variants turned into motion).
"""

from __future__ import annotations

from analysis.synthesis.generate import (HeadMotion, generate_angles, synthesize,
                                         synthesize_from_labels)
from analysis.synthesis.mlpg import mlpg, mlpg_system
from analysis.synthesis.segments import merge_short_runs, runs_to_segments, segments_to_labels
from analysis.synthesis.smoothing import (GAUSSIAN_FRAMES, MEDIAN_FRAMES, gaussian_kernel, smooth_angles)

__all__ = [
    "HeadMotion",
    "generate_angles",
    "synthesize",
    "synthesize_from_labels",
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
