"""The time grid of the prosody streams and the parameters of the extraction (§2.2).

Frame ``k`` of every stream is centred at ``t_k = k · 10 ms``; :data:`DEFAULT_PARAMS` names every
choice the extraction makes where the paper is silent, and :func:`resolve_params` checks a
caller's overrides against it.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from analysis.core.errors import FeatureError

__all__ = ["PROSODY_RATE", "HOP_S", "PITCH_PRESETS", "DEFAULT_PARAMS", "n_frames_for",
           "resolve_params", "is_number", "is_positive"]

#: Frame rate of the prosody streams, Hz (10 ms hop).
PROSODY_RATE = 100.0
#: Frame hop, seconds.
HOP_S = 1.0 / PROSODY_RATE
#: Usual pitch ranges (floor, ceiling) in Hz, for manifests that name a voice type.
PITCH_PRESETS = {"male": (75.0, 300.0), "female": (100.0, 500.0), "child": (150.0, 700.0),
                 "wide": (75.0, 600.0)}

#: Every parameter of :func:`~analysis.features.prosody.extract_prosody` with its default.
DEFAULT_PARAMS: dict[str, Any] = {
    "pitch_floor": "auto",          # Hz, or "auto" (two-pass), or a PITCH_PRESETS name
    "pitch_ceiling": "auto",        # Hz, or "auto"
    "floor_factor": 0.75,           # auto: floor = floor_factor · q25
    "ceiling_factor": 1.5,          # auto: ceiling = ceiling_factor · q75 (2.5 for expressive speech)
    "auto_time_step": 0.05,         # s, time step of the first pass
    "auto_min_voiced": 5,           # first-pass voiced frames needed, else fallback 75–600 Hz
    "voicing_threshold": 0.45,      # Praat To Pitch (ac) defaults from here on
    "praat_silence_threshold": 0.03,
    "octave_cost": 0.01,
    "octave_jump_cost": 0.35,
    "voiced_unvoiced_cost": 0.14,
    "max_candidates": 15,
    "very_accurate": False,
    "silence_threshold_db": 25.0,   # dB below the 99th percentile of intensity
    "noise_floor_percentile": 10.0,  # percentile of intensity taken as the noise floor
    "noise_margin_db": 6.0,         # loud = also this far above the noise floor; None = off
    "speech_range_db": 15.0,        # ... but the noise term never rises above q99 − this
    "min_pause_s": 0.2,             # shorter pauses inside an utterance are closed
    "min_utterance_s": 0.1,         # shorter loud runs are dropped
    "min_voiced_s": 0.03,           # an utterance needs this much voiced time
    "pitch_unit": "hz",             # "hz" or "semitones" (re. 100 Hz)
    "lowpass_hz": 5.0,              # pitch low-pass cut-off, Hz; None = no filter
    "lowpass_order": 4,             # Butterworth order (doubled by the forward-backward pass)
    "intensity_scale": "db",        # "db" or "linear"
}


def n_frames_for(n_samples: int, sr: float) -> int:
    """Number of 10 ms frames of a signal: ``floor(duration / 10 ms)`` (frame k at k·10 ms)."""
    return int(math.floor(n_samples / (sr * HOP_S) + 1e-9))



def resolve_params(params: Mapping[str, Any]) -> dict[str, Any]:
    """:data:`DEFAULT_PARAMS` updated by ``params``, checked; a preset name becomes its range.

    Raises
    ------
    FeatureError
        An unknown name, or a value of the wrong kind or range (the message names it).
    """
    unknown = sorted(set(params) - set(DEFAULT_PARAMS))
    if unknown:
        raise FeatureError(f"unknown prosody parameter(s) {unknown}; known: "
                           f"{sorted(DEFAULT_PARAMS)}")
    p = {**DEFAULT_PARAMS, **params}
    fl, ce = p["pitch_floor"], p["pitch_ceiling"]
    if isinstance(fl, str) and fl in PITCH_PRESETS:
        if ce not in ("auto", None, fl):
            raise FeatureError(f"pitch_floor={fl!r} names a preset; leave pitch_ceiling unset")
        p["pitch_floor"], p["pitch_ceiling"] = PITCH_PRESETS[fl]
    for key in ("pitch_floor", "pitch_ceiling"):
        v = p[key]
        if isinstance(v, str):
            if v != "auto":
                raise FeatureError(f"{key}={v!r}: give Hz, 'auto' or one of {sorted(PITCH_PRESETS)}")
        elif not is_positive(v):
            raise FeatureError(f"{key}={v!r} must be a positive frequency in Hz or 'auto'")
    fl, ce = p["pitch_floor"], p["pitch_ceiling"]
    if not isinstance(fl, str) and not isinstance(ce, str) and fl >= ce:
        raise FeatureError(f"pitch_floor={fl} Hz must be below pitch_ceiling={ce} Hz")
    for key in ("floor_factor", "ceiling_factor", "auto_time_step", "silence_threshold_db",
                "lowpass_order", "speech_range_db"):
        if not is_positive(p[key]):
            raise FeatureError(f"{key}={p[key]!r} must be a positive number")
    pct = p["noise_floor_percentile"]
    if not (is_number(pct) and 0 <= pct < 99):
        raise FeatureError(f"noise_floor_percentile={pct!r} must be a percentile in [0, 99)")
    if p["noise_margin_db"] is not None and not is_number(p["noise_margin_db"]):
        raise FeatureError(f"noise_margin_db={p['noise_margin_db']!r} must be a number of dB or "
                           "None (peak-relative threshold only)")
    for key in ("min_pause_s", "min_utterance_s", "min_voiced_s"):
        if not (is_number(p[key]) and p[key] >= 0):
            raise FeatureError(f"{key}={p[key]!r} must be a duration ≥ 0 in seconds")
    if p["lowpass_hz"] is not None and not (is_positive(p["lowpass_hz"])
                                            and p["lowpass_hz"] < PROSODY_RATE / 2):
        raise FeatureError(f"lowpass_hz={p['lowpass_hz']!r} must be None or in (0, 50) Hz "
                           "(the prosody stream is sampled at 100 Hz)")
    if p["pitch_unit"] not in ("hz", "semitones"):
        raise FeatureError(f"pitch_unit={p['pitch_unit']!r}: use 'hz' or 'semitones'")
    if p["intensity_scale"] not in ("db", "linear"):
        raise FeatureError(f"intensity_scale={p['intensity_scale']!r}: use 'db' or 'linear'")
    for key in ("voicing_threshold", "praat_silence_threshold", "octave_cost",
                "octave_jump_cost", "voiced_unvoiced_cost"):
        if not is_number(p[key]):
            raise FeatureError(f"{key}={p[key]!r} must be a number (Praat To Pitch (ac))")
    mc = p["max_candidates"]
    if not (isinstance(mc, (int, np.integer)) and not isinstance(mc, bool) and mc >= 2):
        raise FeatureError(f"max_candidates={mc!r} must be an integer ≥ 2 (Praat To Pitch (ac))")
    if not isinstance(p["very_accurate"], (bool, np.bool_)):
        raise FeatureError(f"very_accurate={p['very_accurate']!r} must be True or False")
    p["lowpass_order"] = int(p["lowpass_order"])
    return p


def is_number(v: Any) -> bool:
    """A finite real number (a bool is not one)."""
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) \
        and math.isfinite(float(v))


def is_positive(v: Any) -> bool:
    """A finite real number > 0."""
    return is_number(v) and float(v) > 0

