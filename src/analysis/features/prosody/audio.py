"""The input of §2.2: a recording as float samples, checked before any analysis.

A wav path is read by the corpus layer (:func:`analysis.corpus.io.read_wav`, 16 kHz mono); an
array is taken with its rate. Empty, non-finite or too-short audio is refused with a message
naming the file, and clipping is warned about (judged on the file's own quantisation: see
:func:`check_samples`).
"""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from analysis.core.errors import AnalysisWarning, AudioError
from analysis.corpus.io import read_wav, wav_info
from analysis.features.prosody.activity import mask_runs
from analysis.features.prosody.intensity import INTENSITY_WINDOW_S

__all__ = ["load_audio", "check_samples", "quantisation_step"]

#: The slowest waveform assumed to reach a peak (Hz): a low voice's F0. A smooth wave of this
#: frequency dwells ``sqrt(2 q / A) / (2 pi f)`` seconds within one quantisation step q of its
#: peak A; a plateau no longer than that is quantisation, not clipping.
SLOWEST_PEAK_HZ = 50.0

_STEPS = {"uint8": 2.0 ** -7, "int16": 2.0 ** -15, "int24": 2.0 ** -23, "int32": 2.0 ** -31}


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
            raise AudioError(f"audio file {path} not found: check the path (a manifest's "
                             "relative paths resolve against its folder)")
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


def quantisation_step(audio: Any) -> float:
    """The input's own quantisation step on the ±1 full scale: ``2**-(bits-1)`` for integer PCM
    (a wav's sample format from its header, or an integer array's dtype), 0.0 for float."""
    if isinstance(audio, (str, os.PathLike)):
        return _STEPS.get(wav_info(audio).sample_format, 0.0)
    dtype = getattr(audio, "dtype", None)
    if dtype is not None and np.issubdtype(dtype, np.integer):
        return 2.0 ** -(8 * dtype.itemsize - 1)
    return 0.0


def check_samples(x: np.ndarray, sr: float, name: str, step: float = 0.0) -> None:
    """Refuse samples no analysis can use, and warn when the recording looks clipped.

    Clipping is a run of consecutive samples at the positive or the negative peak that is
    longer than quantisation explains. With a fine quantisation (16-bit and up, float) that is
    ≥ 3 samples, as before; with a coarse one (8-bit: ``step`` = 1/128) a smooth wave near its
    peak stays within a step of it for several samples — ``sqrt(2 step / |peak|) / (2 pi · 50
    Hz)`` seconds for the slowest voice (:data:`SLOWEST_PEAK_HZ`) — so the run must be longer
    than that. Judging on the peak (not only on ±1) still catches a recording clipped at the
    converter and scaled down afterwards.

    Parameters
    ----------
    x, sr, name
        Samples (±1 full scale), rate (Hz), the name used in messages.
    step : float
        The file's own quantisation step on the ±1 scale (:func:`quantisation_step`); 0 for
        float data.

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
    n_runs, min_run = _count_clipped_runs(x, sr, step)
    if n_runs:
        warnings.warn(f"audio {name} looks clipped ({n_runs} runs of ≥ {min_run} samples at the peak "
                      "amplitude): pitch and intensity of the loudest parts are unreliable; "
                      "re-record at a lower gain if you can", AnalysisWarning, stacklevel=3)


def _count_clipped_runs(x: np.ndarray, sr: float, step: float = 0.0) -> tuple[int, int]:
    """Runs of ≥ ``min_run`` consecutive samples at the positive or the negative peak, and
    ``min_run`` (3, or the quantisation dwell of :func:`check_samples`, whichever is longer)."""
    hi, lo = float(np.max(x)), float(np.min(x))
    peak = max(abs(hi), abs(lo))
    dwell = (math.sqrt(2.0 * step / peak) / (2 * math.pi * SLOWEST_PEAK_HZ) * sr
             if step > 0 and peak > 0 else 0.0)
    min_run = max(3, int(math.floor(dwell)) + 1)
    if hi == lo:
        return 0, min_run
    # each polarity on its own (int16 clips at +32767 and −32768)
    at = np.zeros(x.shape, bool)
    if hi > 0:
        at |= x >= hi * (1.0 - 1e-9)
    if lo < 0:
        at |= x <= lo * (1.0 - 1e-9)
    if np.count_nonzero(at) < min_run:
        return 0, min_run
    starts, stops = mask_runs(at)
    return int(np.count_nonzero(stops - starts >= min_run)), min_run

