"""Active utterances of §2.2: where the speaker speaks, from intensity and voicing.

The paper computes f^p over the active utterances and fills the frames between them with
N(0, 1) noise (:mod:`~analysis.features.prosody.extract`); this module finds them: loud runs
of frames (above a threshold set from the peak and the noise floor), short pauses closed, and
runs too short or without enough voiced frames dropped. The rule and its reasons:
:mod:`analysis.features.prosody`, step 5.
"""

from __future__ import annotations

import numpy as np

from analysis.features.prosody.intensity import INTENSITY_FLOOR_DB
from analysis.features.prosody.params import PROSODY_RATE

__all__ = ["mask_runs", "detect_active", "intervals_from_mask"]


def mask_runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and stop (exclusive) indices of the True runs of a 1-D bool mask.

    Examples
    --------
    >>> mask_runs(np.array([0, 1, 1, 0, 1], bool))
    (array([1, 4]), array([3, 5]))
    """
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(np.int8))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def detect_active(intensity: np.ndarray, voiced: np.ndarray, *, silence_threshold_db: float,
                  min_pause_s: float, min_utterance_s: float, min_voiced_s: float,
                  noise_floor_percentile: float = 10.0, noise_margin_db: float | None = None,
                  speech_range_db: float = 15.0, rate: float = PROSODY_RATE
                  ) -> tuple[np.ndarray, float]:
    """Active-utterance mask from intensity (dB) and voicing (step 5 of
    :mod:`analysis.features.prosody`).

    Parameters
    ----------
    intensity : ndarray, shape (n_frames,), dB
    voiced : ndarray, shape (n_frames,), bool
    silence_threshold_db : float
        Loud = above ``q99(intensity) − silence_threshold_db`` ...
    noise_floor_percentile, noise_margin_db, speech_range_db : float
        ... and above ``min(q_pct(intensity) + noise_margin_db, q99 − speech_range_db)`` (the
        noise floor plus a margin, capped 15 dB below the peak; ``noise_margin_db=None``, the
        default here, leaves the peak-relative rule alone; :func:`extract_prosody` passes its
        ``DEFAULT_PARAMS``, 10th percentile + 6 dB).
    min_pause_s, min_utterance_s, min_voiced_s : float, seconds

    Returns
    -------
    active : ndarray, shape (n_frames,), bool
    threshold_db : float
        The absolute intensity threshold used.
    """
    intensity = np.asarray(intensity, dtype=np.float64)
    voiced = np.asarray(voiced, dtype=bool)
    ref, floor = (float(v) for v in np.percentile(intensity, [99, noise_floor_percentile]))
    thr = ref - float(silence_threshold_db)
    if noise_margin_db is not None:
        thr = max(thr, min(floor + float(noise_margin_db), ref - float(speech_range_db)))
    loud = intensity > thr
    if ref <= INTENSITY_FLOOR_DB:
        return np.zeros(intensity.shape, bool), thr
    starts, stops = mask_runs(loud)
    # close short pauses between loud runs
    if starts.size > 1:
        gaps = starts[1:] - stops[:-1]
        close = gaps < min_pause_s * rate - 1e-9
        for s, e in zip(stops[:-1][close], starts[1:][close]):
            loud[s:e] = True
        starts, stops = mask_runs(loud)
    active = np.zeros_like(loud)
    cum_v = np.concatenate([[0], np.cumsum(voiced)])
    for s, e in zip(starts, stops):
        if (e - s) < min_utterance_s * rate - 1e-9:
            continue
        if cum_v[e] - cum_v[s] < min_voiced_s * rate - 1e-9 or cum_v[e] == cum_v[s]:
            continue
        active[s:e] = True
    return active, thr


def intervals_from_mask(mask: np.ndarray, rate: float = PROSODY_RATE,
                        duration: float | None = None) -> np.ndarray:
    """``[start_s, stop_s)`` of each True run; frame k covers ``[(k − ½)/rate, (k + ½)/rate)``.

    Returns
    -------
    ndarray, shape (n_runs, 2), seconds, clipped to ``[0, duration]``.
    """
    s, e = mask_runs(mask)
    out = np.stack([(s - 0.5) / rate, (e - 0.5) / rate], axis=1).astype(np.float64)
    out = np.clip(out, 0.0, duration if duration is not None else np.inf)
    return out.reshape(-1, 2)
