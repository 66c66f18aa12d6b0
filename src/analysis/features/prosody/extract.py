"""§2.2 end to end: f^p = [P, ΔP, I] of one recording (:func:`extract_prosody`).

Runs the steps of :mod:`analysis.features.prosody` in order — input, intensity, pitch range
and pitch, active utterances — and then steps 6–8 itself: the pitch contour P (interpolated
inside each utterance, mean removed, low-passed per utterance), its derivative ΔP, the
standardisation of the three columns over the active frames and the N(0, 1) fill between
utterances, the only randomness.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from analysis.core.errors import AnalysisWarning, AudioError, FeatureError
from analysis.features.prosody.activity import detect_active, intervals_from_mask, mask_runs
from analysis.features.prosody.audio import check_samples, load_audio, quantisation_step
from analysis.features.prosody.container import ProsodyFeatures
from analysis.features.prosody.intensity import (INTENSITY_FLOOR_DB, INTENSITY_WINDOW_S,
                                                 KAISER_BETA, intensity_db, kaiser_window)
from analysis.features.prosody.lowpass import butter_lowpass_response, zero_phase_lowpass
from analysis.features.prosody.params import (DEFAULT_PARAMS, HOP_S, PROSODY_RATE,
                                              n_frames_for, resolve_params)
from analysis.features.prosody.pitch import (AUTO_FIRST_PASS, aligned_sound, auto_pitch_range,
                                             grid_offset, praat_pitch, sample_pitch_on_grid)

__all__ = ["extract_prosody"]


def _standardise(x: np.ndarray, active: np.ndarray, name: str, what: str
                 ) -> tuple[np.ndarray, float, float]:
    """``(x − μ) / σ`` with μ, σ over the active frames (step 8); a constant column is left
    unscaled (σ := 1), with a warning naming the recording."""
    mu = float(np.mean(x[active]))
    sd = float(np.std(x[active]))
    if not sd > 1e-12 * (1.0 + abs(mu)):
        warnings.warn(f"{what} is constant over the active speech of {name}: left unscaled "
                      "(zeros)", AnalysisWarning, stacklevel=3)
        sd = 1.0
    return (x - mu) / sd, mu, sd


def extract_prosody(audio: Any, sr: float | None = None, rng: np.random.Generator | None = None,
                    **params: Any) -> ProsodyFeatures:
    """Prosody features f^p = [P, ΔP, I] at 100 Hz (§2.2; steps: :mod:`analysis.features.prosody`).

    Parameters
    ----------
    audio : str, Path or ndarray, shape (n_samples,)
        A wav path (read with :func:`analysis.corpus.io.read_wav` at 16 kHz, mono) or samples
        (float full scale ±1, or integers, scaled by their dtype's full scale).
    sr : float, optional
        Sampling rate in Hz; required with an array.
    rng : numpy.random.Generator, optional
        Source of the N(0, 1) gap fill, the only randomness. Default ``default_rng(0)``, so that
        a call without ``rng`` is reproducible too.
    **params
        Any key of :data:`DEFAULT_PARAMS` (pitch range, Praat settings, activity thresholds,
        low-pass, units).

    Returns
    -------
    ProsodyFeatures
        ``n_frames = floor(duration / 10 ms)``; frame k centred at k·10 ms.

    Raises
    ------
    AudioError
        Missing, unreadable, empty, non-finite or too-short audio (message names the file).
    FeatureError
        Bad parameters (floor ≥ ceiling, unknown names, ...) or no active speech.

    Warns
    -----
    AnalysisWarning
        Clipped audio; constant features; automatic pitch range fallback.
    """
    p = resolve_params(params)
    x, sr_f, name, notes = load_audio(audio, sr)
    check_samples(x, sr_f, name, quantisation_step(audio))
    if rng is None:
        rng = np.random.default_rng(0)
    elif not isinstance(rng, np.random.Generator):
        raise FeatureError(f"rng={rng!r} must be a numpy.random.Generator "
                           "(np.random.default_rng(seed))")
    n = n_frames_for(x.size, sr_f)
    if n < 1:  # pragma: no cover - guaranteed by the window-length check
        raise AudioError(f"audio {name} is shorter than one 10 ms frame")
    idb = intensity_db(x, sr_f, n)
    if float(idb.max()) <= INTENSITY_FLOOR_DB:
        raise FeatureError(f"no active speech found in {name}: the signal is digitally silent; "
                           "check the silence threshold and the file")

    # pitch range and pitch
    fl, ce = p["pitch_floor"], p["pitch_ceiling"]
    periods = 6.0 if p["very_accurate"] else 3.0
    auto = fl == "auto" or ce == "auto"
    first_floor = min(AUTO_FIRST_PASS[0], fl) if auto and not isinstance(fl, str) else (
        AUTO_FIRST_PASS[0] if auto else fl)
    sound = aligned_sound(x, sr_f, periods / first_floor)
    auto_info: dict[str, Any] = {}
    if auto:
        afl, ace, auto_info = auto_pitch_range(sound, p, name)
        fl = afl if fl == "auto" else fl
        ce = ace if ce == "auto" else ce
        if fl >= ce:
            raise FeatureError(f"pitch_floor={fl:.1f} Hz ≥ pitch_ceiling={ce:.1f} Hz for {name} "
                               "after the automatic estimate: set both explicitly")
    nyq = sr_f / 2
    if ce >= nyq:
        raise FeatureError(f"pitch_ceiling={ce:.1f} Hz is not below the Nyquist frequency "
                           f"{nyq:.0f} Hz of {name}: lower it")
    if periods / fl != periods / first_floor:
        sound = aligned_sound(x, sr_f, periods / fl)
    xs, f0 = praat_pitch(sound, fl, ce, HOP_S, p, name)
    grid = np.arange(n) * HOP_S
    pitch_hz = sample_pitch_on_grid(xs, f0, grid)
    voiced = ~np.isnan(pitch_hz)
    align_err = grid_offset(xs, grid)

    active, thr = detect_active(idb, voiced, silence_threshold_db=p["silence_threshold_db"],
                                min_pause_s=p["min_pause_s"], min_utterance_s=p["min_utterance_s"],
                                min_voiced_s=p["min_voiced_s"],
                                noise_floor_percentile=p["noise_floor_percentile"],
                                noise_margin_db=p["noise_margin_db"],
                                speech_range_db=p["speech_range_db"])
    if not active.any():
        raise FeatureError(
            f"no active speech found in {name}: check the silence threshold "
            f"(silence_threshold_db={p['silence_threshold_db']}, {int(voiced.sum())} voiced "
            "frames) and min_utterance_s/min_voiced_s")

    # P: interpolate inside utterances, remove mean, low-pass per utterance; ΔP per utterance
    pv = pitch_hz if p["pitch_unit"] == "hz" else 12.0 * np.log2(pitch_hz / 100.0)
    starts, stops = mask_runs(active)
    contour = np.zeros(n)
    for s, e in zip(starts, stops):
        seg = pv[s:e]
        ok = ~np.isnan(seg)
        idx = np.flatnonzero(ok)
        contour[s:e] = np.interp(np.arange(e - s), idx, seg[idx])
    contour[active] -= contour[active].mean()
    contour[~active] = 0.0
    if p["lowpass_hz"] is not None:
        h, gain, n_sections = butter_lowpass_response(p["lowpass_order"], p["lowpass_hz"],
                                                      PROSODY_RATE)
        # scipy.signal.sosfiltfilt's default padlen (an odd order's first-order section counts less)
        default_pad = 3 * (2 * n_sections + 1 - p["lowpass_order"] % 2)
        for s, e in zip(starts, stops):
            if e - s >= 3:
                contour[s:e] = zero_phase_lowpass(contour[s:e], h, gain,
                                                  padlen=min(default_pad, e - s - 1))
    dpitch = np.zeros(n)
    for s, e in zip(starts, stops):
        if e - s >= 2:
            dpitch[s:e] = np.gradient(contour[s:e])

    inten = idb if p["intensity_scale"] == "db" else 10.0 ** (idb / 10.0)
    P, pm, ps = _standardise(contour, active, name, "the pitch contour P")
    dP, dm, ds = _standardise(dpitch, active, name, "the pitch derivative ΔP")
    I, im, isd = _standardise(inten, active, name, "the intensity I")
    feats = np.stack([P, dP, I], axis=1)
    gap = ~active
    feats[gap] = rng.standard_normal((int(gap.sum()), 3))

    used = dict(p)
    used.update({
        "pitch_floor": float(fl), "pitch_ceiling": float(ce),
        "pitch_floor_requested": params.get("pitch_floor", DEFAULT_PARAMS["pitch_floor"]),
        "pitch_ceiling_requested": params.get("pitch_ceiling", DEFAULT_PARAMS["pitch_ceiling"]),
        **auto_info,
        "intensity_threshold_db": float(thr), "rate": PROSODY_RATE,
        "intensity_window_s": INTENSITY_WINDOW_S, "kaiser_beta": KAISER_BETA,
        "kaiser_taps": int(kaiser_window(sr_f).size),
        "sr": sr_f, "n_samples": int(x.size), "duration_s": x.size / sr_f, "source": name,
        "read_notes": notes, "praat_grid_offset_s": align_err,
        "normalisation": {"P": [pm, ps], "dP": [dm, ds], "I": [im, isd]},
    })
    return ProsodyFeatures(features=feats, rate=PROSODY_RATE, active=active, pitch_hz=pitch_hz,
                           intensity_db=idb, params=used,
                           utterances=intervals_from_mask(active, PROSODY_RATE, x.size / sr_f))

