"""Pitch of §2.2: Praat's autocorrelation method on the 10 ms grid, and the pitch range.

Praat's ``To Pitch (ac)`` (through parselmouth) with a 10 ms time step. The sound handed to
Praat is zero-padded so that Praat's frame centres fall exactly on ``t_k = k · 10 ms``
(:func:`aligned_sound`; Praat centres its frame train on the signal, which would otherwise
offset it by a duration-dependent fraction of a frame), and the contour is read at ``t_k``
(:func:`sample_pitch_on_grid`). The floor and ceiling are given, or estimated by the two-pass
method of De Looze & Hirst (2008) per recording (:func:`auto_pitch_range`) or per speaker
(:func:`speaker_pitch_range`).

parselmouth is imported inside the functions that call Praat: it costs ~0.15 s at start-up,
and the intensity, activity and rate conversion do without it.
"""

from __future__ import annotations

import math
import os
import warnings
from typing import Any, Mapping

import numpy as np

from analysis.core.errors import AnalysisWarning, FeatureError
from analysis.features.prosody.audio import check_samples, load_audio, quantisation_step
from analysis.features.prosody.params import HOP_S, resolve_params

__all__ = ["AUTO_FIRST_PASS", "aligned_sound", "praat_pitch", "sample_pitch_on_grid",
           "grid_offset", "auto_pitch_range", "speaker_pitch_range"]

#: First-pass range of the automatic floor/ceiling (De Looze & Hirst 2008), Hz.
AUTO_FIRST_PASS = (50.0, 700.0)


def aligned_sound(x: np.ndarray, sr: float, window_s: float):
    """A parselmouth Sound, zero-padded so that Praat's frames fall on k·10 ms.

    Praat places ``n = floor((D − W)/Δ) + 1`` frames centred on the sound: the first at
    ``x_min + D/2 − (n − 1)Δ/2``. We pad ``a`` zeros before (so that a frame at t = 0 fits) and
    search the pad after (one frame period of candidates) that makes the first centre a multiple
    of Δ. If none does (``2·sr·Δ`` not an integer), the contour is interpolated instead.
    """
    import parselmouth  # late: start-up cost (module docstring)
    a = int(math.ceil(window_s / 2 * sr)) + 2
    n = x.size
    xmin = -(a + 0.5) / sr
    best_b = a
    for b in range(a, a + int(math.ceil(2 * sr * HOP_S)) + 2):
        dur = (n + a + b) / sr
        nf = math.floor((dur - window_s) / HOP_S + 1e-9) + 1
        t1 = xmin + 0.5 * dur - 0.5 * (nf - 1) * HOP_S
        k = t1 / HOP_S
        if abs(k - round(k)) < 1e-6:
            best_b = b
            break
    padded = np.concatenate([np.zeros(a), x, np.zeros(best_b)])
    # parselmouth: sample i of the padded sound sits at start_time + (i + ½)/sr
    return parselmouth.Sound(padded, sampling_frequency=sr, start_time=xmin)


def praat_pitch(sound, floor: float, ceiling: float, time_step: float,
                p: Mapping[str, Any], name: str = "<array>") -> tuple[np.ndarray, np.ndarray]:
    """Praat To Pitch (ac): frame times (s) and F0 (Hz, 0 = unvoiced)."""
    import parselmouth  # late: start-up cost (module docstring)
    try:
        pitch = _to_pitch(sound, floor, ceiling, time_step, p)
    except parselmouth.PraatError as exc:
        raise FeatureError(f"Praat To Pitch (ac) failed on {name} with floor {floor:.1f} Hz, "
                           f"ceiling {ceiling:.1f} Hz: {str(exc).strip()}; check the pitch "
                           "range and the Praat parameters") from exc
    return np.asarray(pitch.xs(), dtype=np.float64), pitch.selected_array["frequency"].astype(
        np.float64)


def _to_pitch(sound, floor: float, ceiling: float, time_step: float, p: Mapping[str, Any]):
    """``Sound.to_pitch_ac`` with the Praat settings of ``p`` (:data:`DEFAULT_PARAMS` keys)."""
    return sound.to_pitch_ac(
        time_step=time_step, pitch_floor=floor, max_number_of_candidates=int(p["max_candidates"]),
        very_accurate=bool(p["very_accurate"]), silence_threshold=p["praat_silence_threshold"],
        voicing_threshold=p["voicing_threshold"], octave_cost=p["octave_cost"],
        octave_jump_cost=p["octave_jump_cost"], voiced_unvoiced_cost=p["voiced_unvoiced_cost"],
        pitch_ceiling=ceiling)


def sample_pitch_on_grid(xs: np.ndarray, f0: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Pitch at the instants ``grid`` (s) from Praat frames at ``xs`` (uniform step).

    The nearest Praat frame decides voicing; a voiced value is the linear interpolation of the
    two neighbouring frames when both are voiced, else the nearest frame's value. Exact (no
    interpolation) when the grid coincides with ``xs``. Outside the frames: unvoiced.

    Returns
    -------
    ndarray, shape grid.shape, Hz, NaN where unvoiced.
    """
    out = np.full(grid.shape, np.nan)
    if xs.size == 0:
        return out
    step = xs[1] - xs[0] if xs.size > 1 else HOP_S
    pos = (grid - xs[0]) / step
    near = np.rint(pos).astype(np.int64)
    inside = (near >= 0) & (near < xs.size)
    i0 = np.clip(np.floor(pos).astype(np.int64), 0, xs.size - 1)
    i1 = np.clip(i0 + 1, 0, xs.size - 1)
    frac = np.clip(pos - i0, 0.0, 1.0)
    nearc = np.clip(near, 0, xs.size - 1)
    f_near = f0[nearc]
    both = (f0[i0] > 0) & (f0[i1] > 0)
    val = np.where(both, f0[i0] * (1 - frac) + f0[i1] * frac, f_near)
    ok = inside & (f_near > 0)
    out[ok] = val[ok]
    return out


def grid_offset(xs: np.ndarray, grid: np.ndarray) -> float:
    """Largest distance (s) from a grid instant to the nearest Praat frame centre."""
    if xs.size < 2:
        return float("nan")
    pos = (grid - xs[0]) / (xs[1] - xs[0])
    return float(np.max(np.abs(pos - np.rint(pos))) * (xs[1] - xs[0]))


def auto_pitch_range(sound, p: Mapping[str, Any], name: str = "<array>"
                     ) -> tuple[float, float, dict]:
    """Two-pass floor/ceiling (De Looze & Hirst 2008): ``0.75·q25``, ``1.5·q75`` of a 50–700 Hz pass.

    Returns floor, ceiling (Hz) and a dict of what was measured. Falls back to 75–600 Hz with an
    :class:`AnalysisWarning` when the first pass finds fewer than ``auto_min_voiced`` voiced frames.
    """
    _, f0 = praat_pitch(sound, AUTO_FIRST_PASS[0], AUTO_FIRST_PASS[1],
                        float(p["auto_time_step"]), p, name)
    v = f0[f0 > 0]
    info: dict[str, Any] = {"auto_first_pass_hz": list(AUTO_FIRST_PASS),
                            "auto_first_pass_voiced": int(v.size)}
    if v.size < int(p["auto_min_voiced"]):
        warnings.warn(f"automatic pitch range for {name}: only {v.size} voiced frames in the "
                      "50–700 Hz first pass; using 75–600 Hz (set pitch_floor/pitch_ceiling)",
                      AnalysisWarning, stacklevel=3)
        return 75.0, 600.0, {**info, "auto_fallback": True}
    q25, q75 = np.percentile(v, [25, 75])
    floor = float(p["floor_factor"]) * float(q25)
    ceiling = float(p["ceiling_factor"]) * float(q75)
    return floor, ceiling, {**info, "auto_q25_hz": float(q25), "auto_q75_hz": float(q75),
                            "auto_fallback": False}


def speaker_pitch_range(audios: Any, sr: float | None = None, **params: Any
                        ) -> tuple[float, float]:
    """One speaker's pitch floor and ceiling from several recordings (two-pass, pooled).

    The first pass (50–700 Hz, ``auto_time_step``) runs on every recording and the quartiles are
    taken over the pooled voiced frames, so a speaker gets one range (§5: one speaker) instead of
    one per recording. Pass the result as ``pitch_floor=``, ``pitch_ceiling=`` to
    :func:`extract_prosody`.

    Parameters
    ----------
    audios : sequence of (path or ndarray)
        Arrays share the rate ``sr``.
    **params
        ``floor_factor``, ``ceiling_factor``, ``auto_time_step`` and the Praat settings.

    Returns
    -------
    floor, ceiling : float, Hz

    Raises
    ------
    FeatureError
        No recordings, or fewer than ``auto_min_voiced`` voiced first-pass frames in all of them.
    """
    p = resolve_params(params)
    audios = list(audios) if not isinstance(audios, (str, os.PathLike, np.ndarray)) else [audios]
    if not audios:
        raise FeatureError("speaker_pitch_range needs at least one recording")
    voiced = []
    for a in audios:
        x, sr_f, name, _ = load_audio(a, sr)
        check_samples(x, sr_f, name, quantisation_step(a))
        sound = aligned_sound(x, sr_f, (6.0 if p["very_accurate"] else 3.0) / AUTO_FIRST_PASS[0])
        _, f0 = praat_pitch(sound, AUTO_FIRST_PASS[0], AUTO_FIRST_PASS[1],
                            float(p["auto_time_step"]), p, name)
        voiced.append(f0[f0 > 0])
    v = np.concatenate(voiced)
    if v.size < int(p["auto_min_voiced"]):
        raise FeatureError(f"only {v.size} voiced frames in {len(audios)} recording(s): cannot "
                           "estimate the speaker's pitch range; set pitch_floor/pitch_ceiling")
    q25, q75 = np.percentile(v, [25, 75])
    return float(p["floor_factor"]) * float(q25), float(p["ceiling_factor"]) * float(q75)

