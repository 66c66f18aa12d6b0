"""The demo speaker's voice: speech synthesised from the planted F0 (source-filter model).

Audio (16 kHz, 16-bit mono) comes from a source-filter model: a Rosenberg glottal pulse
train following the F0 contour (differentiated for lip radiation, 0.6 % jitter, 4 %
shimmer per period, a little aspiration noise), syllables of 0.18–0.27 s (≈ 4.4 Hz) each with
its own vowel (5 vowels, formants of an adult male speaker, 3 cascaded resonators with
targets smoothed over 25 ms) and a raised-sine intensity envelope that never drops below
35 % inside an utterance (so that the whole utterance stays voiced for a pitch tracker), and
a constant white noise floor 60 dB below the speech RMS level (the only thing left in
pauses). Speech is scaled to an RMS of 0.1 full scale over voiced samples.
"""

from __future__ import annotations

import math
import wave
from functools import lru_cache
from pathlib import Path

import numpy as np

from analysis.demo.patterns import F0_RATE_HZ, Timeline, f0_track, smooth

__all__ = ["AUDIO_SR", "synthesize_speech", "formant_filter", "write_wav"]

#: Audio sample rate (Hz), as the paper's corpus (§5).
AUDIO_SR = 16000
_SYLLABLE_S = (0.18, 0.27)
_ENV_FLOOR = 0.35
_SPEECH_RMS = 0.1
_NOISE_FLOOR_DB = -60.0
_JITTER, _SHIMMER, _ASPIRATION = 0.006, 0.04, 0.02
#: (F1, F2, F3) Hz of /a e i o u/, adult male (Peterson & Barney 1952), and bandwidths.
_VOWELS_HZ = np.array([[730, 1090, 2440], [530, 1840, 2480], [270, 2290, 3010],
                       [570, 840, 2410], [300, 870, 2240]], dtype=np.float64)
_BANDWIDTHS_HZ = np.array([80.0, 100.0, 140.0])


@lru_cache(maxsize=1)
def _resonator_kernel():
    """The resonator cascade, compiled once per process (numba is imported here, late: a ~0.2 s
    import plus the compilation, needed only when speech is synthesised)."""
    import numba

    @numba.njit(cache=True)
    def cascade(x, a1, a2, b0):  # pragma: no cover - compiled
        y = x.copy()
        n_res, n = a1.shape
        for r in range(n_res):
            y1 = 0.0
            y2 = 0.0
            for i in range(n):
                v = b0[r, i] * y[i] + a1[r, i] * y1 + a2[r, i] * y2
                y2 = y1
                y1 = v
                y[i] = v
        return y

    return cascade


def formant_filter(x: np.ndarray, formants: np.ndarray) -> np.ndarray:
    """Cascade of 2nd-order resonators (unity DC gain), per-sample formants (3, n) in Hz."""
    r = np.exp(-np.pi * _BANDWIDTHS_HZ[:, None] / AUDIO_SR)
    a1 = 2 * r * np.cos(2 * np.pi * formants / AUDIO_SR)
    a2 = np.broadcast_to(-r ** 2, formants.shape)
    b0 = 1.0 - a1 - a2
    return _resonator_kernel()(np.ascontiguousarray(x), np.ascontiguousarray(a1),
                               np.ascontiguousarray(a2), np.ascontiguousarray(b0))


def synthesize_speech(tl: Timeline, n_samples: int, f0_frames: np.ndarray, vfrac: np.ndarray,
                      rng: np.random.Generator) -> np.ndarray:
    """Speech (n_samples,) in [-1, 1] at :data:`AUDIO_SR` following the planted F0.

    ``f0_frames`` is the F0 at :data:`~analysis.demo.patterns.F0_RATE_HZ` with unvoiced frames
    filled (``f0_filled`` of :func:`~analysis.demo.patterns.draw_f0`), ``vfrac`` the voiced
    fraction of each ``low-flat`` sub-unit; see the module docstring for the model.
    """
    sr = AUDIO_SR
    ts = np.arange(n_samples) / sr
    tf = np.arange(f0_frames.size) / F0_RATE_HZ
    f0 = np.interp(ts, tf, f0_frames)
    _, voiced = f0_track(tl, ts, np.ones(len(tl.prosody)), vfrac)  # voicing; F0 from frames
    gate = smooth(voiced.astype(np.float64), int(0.01 * sr))
    # source: Rosenberg pulses with jitter (smooth per-period F0 noise) and shimmer
    jit = smooth(rng.normal(size=n_samples), int(0.004 * sr))
    jit *= _JITTER / max(jit.std(), 1e-12)
    phase = np.cumsum(f0 * (1.0 + jit) / sr)
    period = np.floor(phase).astype(np.int64)
    frac = phase - period
    tp, tn = 0.40, 0.16
    pulse = np.where(frac < tp, 0.5 * (1 - np.cos(np.pi * frac / tp)),
                     np.where(frac < tp + tn, np.cos(np.pi * (frac - tp) / (2 * tn)), 0.0))
    shimmer = 1.0 + _SHIMMER * rng.normal(size=period[-1] + 2)
    pulse *= shimmer[period]
    source = np.diff(pulse, prepend=0.0) * (f0 / 120.0)  # lip radiation; keep level ~F0-flat
    source += _ASPIRATION * pulse.std() * rng.normal(size=n_samples) * pulse
    # syllables: vowel per syllable, raised-sine envelope with a floor inside utterances
    syl_b = [0.0]
    while syl_b[-1] < ts[-1] + 1.0 / sr:
        syl_b.append(syl_b[-1] + rng.uniform(*_SYLLABLE_S))
    syl_b = np.asarray(syl_b)
    vowels = rng.integers(len(_VOWELS_HZ), size=syl_b.size)
    stress = rng.uniform(0.8, 1.2, size=syl_b.size)
    si = np.clip(np.searchsorted(syl_b, ts, "right") - 1, 0, syl_b.size - 2)
    v = (ts - syl_b[si]) / (syl_b[si + 1] - syl_b[si])
    env = stress[si] * (_ENV_FLOOR + (1 - _ENV_FLOOR) * np.sin(np.pi * v) ** 2)
    env *= np.sqrt(f0 / 140.0)               # louder when higher, as speakers tend to be
    formants = np.stack([smooth(_VOWELS_HZ[vowels[si], k], int(0.025 * sr)) for k in range(3)])
    speech = formant_filter(source * env, formants) * gate
    rms = math.sqrt(float(np.mean(speech[voiced] ** 2))) if voiced.any() else 1.0
    speech *= _SPEECH_RMS / rms
    noise = _SPEECH_RMS * 10 ** (_NOISE_FLOOR_DB / 20) * rng.normal(size=n_samples)
    return np.clip(speech + noise, -0.999, 0.999)



def write_wav(path: Path, audio: np.ndarray) -> None:
    """16-bit mono wav at :data:`AUDIO_SR` via :mod:`wave` (byte-stable, unlike a codec)."""
    pcm = np.round(np.clip(audio, -1.0, 1.0) * 32767.0).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(AUDIO_SR)
        w.writeframes(pcm.tobytes())

