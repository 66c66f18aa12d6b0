"""The input of §2.2: a recording as float samples, checked before any analysis.

A wav path is read by the corpus layer (:func:`analysis.corpus.io.read_wav`, 16 kHz mono); an
array is taken with its rate. Empty, non-finite or too-short audio is refused with a message
naming the file, and clipping is warned about.
"""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from analysis.core.errors import AnalysisWarning, AudioError
from analysis.corpus.io import read_wav
from analysis.features.prosody.activity import mask_runs
from analysis.features.prosody.intensity import INTENSITY_WINDOW_S

__all__ = ["load_audio", "check_samples"]


def load_audio(audio: Any, sr: float | None) -> tuple[np.ndarray, float, str, list[str]]:
    """Samples (float64, 1-D), rate, a name for messages and conversion notes.

    Parameters
    ----------
    audio : str, Path or ndarray, shape (n_samples,)
        A wav path, or samples (float full scale ±1, or integers, scaled by their dtype's full
        scale).
    sr : float or None
        Sampling rate in Hz; required with an array, ignored with a path.

    Returns
    -------
    x : ndarray, shape (n_samples,), float64
    sr : float, Hz
    name : str
        The path, or ``"<array>"``.
    notes : list of str
        What the reader converted (channels mixed down, resampled).

    Raises
    ------
    AudioError
        A missing or undecodable file, or an array without a valid rate, not 1-D, or not numeric.
    """
    if isinstance(audio, (str, os.PathLike)):
        path = Path(audio)
        if not path.is_file():
            raise AudioError(f"audio file {path} not found: check the manifest path")
        x, rate, notes = read_wav(path, target_sr=16000)
        return np.asarray(x, dtype=np.float64), float(rate), str(path), list(notes)
    if sr is None:
        raise AudioError("audio given as an array needs its sampling rate: pass sr=<Hz>")
    try:
        sr = float(sr)
    except (TypeError, ValueError):
        raise AudioError(f"sr={sr!r} is not a number: pass the sampling rate in Hz") from None
    if not (sr > 0 and math.isfinite(sr)):
        raise AudioError(f"sr={sr!r} must be a positive sampling rate in Hz")
    x = np.asarray(audio)
    if x.ndim != 1:
        raise AudioError(f"audio array has shape {x.shape}: pass a 1-D mono signal "
                         "(mix channels down first, e.g. x.mean(axis=1))")
    if np.issubdtype(x.dtype, np.integer):
        x = x.astype(np.float64) / float(2 ** (8 * x.dtype.itemsize - 1))
    elif not np.issubdtype(x.dtype, np.floating):
        raise AudioError(f"audio array has dtype {x.dtype}: pass float or integer samples")
    return x.astype(np.float64, copy=False), sr, "<array>", []


def check_samples(x: np.ndarray, sr: float, name: str) -> None:
    """Refuse samples no analysis can use, and warn when the recording looks clipped.

    Raises
    ------
    AudioError
        Empty, non-finite, or shorter than one 32 ms intensity window.

    Warns
    -----
    AnalysisWarning
        Runs of ≥ 3 samples at the peak amplitude (clipping).
    """
    if x.size == 0:
        raise AudioError(f"audio {name} is empty (0 samples): check the file or the slice")
    bad = np.count_nonzero(~np.isfinite(x))
    if bad:
        raise AudioError(f"audio {name} has {bad} NaN or infinite samples: repair or re-export it")
    if x.size / sr < INTENSITY_WINDOW_S:
        raise AudioError(f"audio {name} lasts {1e3 * x.size / sr:.1f} ms, shorter than one "
                         f"{1e3 * INTENSITY_WINDOW_S:.0f} ms analysis window: use a longer clip")
    n_runs = _count_clipped_runs(x)
    if n_runs:
        warnings.warn(f"audio {name} looks clipped ({n_runs} runs of ≥ 3 samples at the peak "
                      "amplitude): pitch and intensity of the loudest parts are unreliable; "
                      "re-record at a lower gain if you can", AnalysisWarning, stacklevel=3)


def _count_clipped_runs(x: np.ndarray, min_run: int = 3) -> int:
    """Runs of ≥ ``min_run`` consecutive samples at the positive or the negative peak."""
    hi, lo = float(np.max(x)), float(np.min(x))
    if hi == lo:
        return 0
    # each polarity on its own (int16 clips at +32767 and −32768)
    at = np.zeros(x.shape, bool)
    if hi > 0:
        at |= x >= hi * (1.0 - 1e-9)
    if lo < 0:
        at |= x <= lo * (1.0 - 1e-9)
    if np.count_nonzero(at) < min_run:
        return 0
    starts, stops = mask_runs(at)
    return int(np.count_nonzero(stops - starts >= min_run))

