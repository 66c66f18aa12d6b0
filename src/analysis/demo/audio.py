"""The demo speaker's voice: speech synthesised from the planted F0 (source-filter model).

Audio (16 kHz, 16-bit mono) comes from a source-filter model: a Rosenberg glottal pulse
train following the F0 contour (differentiated for lip radiation, 0.6 % jitter, 4 %
shimmer per period, a little aspiration noise), syllables of 0.18–0.27 s (≈ 4.4 Hz) each with
its own vowel (5 vowels, formants of an adult male speaker, 3 cascaded resonators with
targets smoothed over 25 ms) and a raised-sine intensity envelope that never drops below
35 % inside an utterance (so that the whole utterance stays voiced for a pitch tracker), and
a constant white noise floor 60 dB below the speech RMS level (the only thing left in
pauses). Speech is scaled to an RMS of 0.1 full scale over voiced samples.

Memory
------
A recording is synthesised block by block (:data:`BLOCK_SAMPLES` samples, 4 s): besides the
returned signal, only its F0, its voicing and one running sum live at full length, about
26 bytes per sample at the peak (a 28-minute recording: 0.7 GB). Every step that is not per
sample — the running sums of the moving averages, the glottal phase, the resonators' state,
the jitter's and the pulse train's standard deviation, the voiced RMS — is carried from one
block to the next or taken over the whole signal, so the output is bit for bit the one of
a single pass over the whole recording (``tests/test_demo_audio.py`` checks it against that
pass; the random numbers are drawn in the same order).
"""

from __future__ import annotations

import math
import wave
from collections.abc import Callable, Iterator
from functools import lru_cache
from pathlib import Path

import numpy as np

from analysis.demo.patterns import F0_RATE_HZ, Timeline, f0_track

__all__ = ["AUDIO_SR", "BLOCK_SAMPLES", "synthesize_speech", "formant_filter", "write_wav"]

#: Audio sample rate (Hz), as the paper's corpus (§5).
AUDIO_SR = 16000
#: Samples synthesised (and written) per block; the result does not depend on it.
BLOCK_SAMPLES = 1 << 16
_SYLLABLE_S = (0.18, 0.27)
_ENV_FLOOR = 0.35
_SPEECH_RMS = 0.1
_NOISE_FLOOR_DB = -60.0
_JITTER, _SHIMMER, _ASPIRATION = 0.006, 0.04, 0.02
#: Moving-average widths (samples): voicing gate 10 ms, jitter 4 ms, formant targets 25 ms.
_GATE_W, _JITTER_W, _FORMANT_W = int(0.01 * AUDIO_SR), int(0.004 * AUDIO_SR), int(0.025 * AUDIO_SR)
#: (F1, F2, F3) Hz of /a e i o u/, adult male (Peterson & Barney 1952), and bandwidths.
_VOWELS_HZ = np.array([[730, 1090, 2440], [530, 1840, 2480], [270, 2290, 3010],
                       [570, 840, 2410], [300, 870, 2240]], dtype=np.float64)
_BANDWIDTHS_HZ = np.array([80.0, 100.0, 140.0])


@lru_cache(maxsize=1)
def _resonator_kernel():
    """One 2nd-order resonator run in place over a block, its state (y[-1], y[-2]) carried in
    ``state``; compiled once per process (numba is imported here, late: a ~0.2 s import plus
    the compilation, needed only when speech is synthesised)."""
    import numba

    @numba.njit(cache=True)
    def resonate(y, a1, a2, b0, state):  # pragma: no cover - compiled
        y1 = state[0]
        y2 = state[1]
        for i in range(y.size):
            v = b0[i] * y[i] + a1[i] * y1 + a2 * y2
            y2 = y1
            y1 = v
            y[i] = v
        state[0] = y1
        state[1] = y2

    return resonate


def _blocks(n: int) -> Iterator[slice]:
    for lo in range(0, n, BLOCK_SAMPLES):
        yield slice(lo, min(lo + BLOCK_SAMPLES, n))


def _times(sl: slice) -> np.ndarray:
    """Sample times (s) of a block: the values of ``np.arange(n) / AUDIO_SR`` there."""
    return np.arange(sl.start, sl.stop) / AUDIO_SR


def _cumsum_(x: np.ndarray) -> None:
    """``x[:] = np.cumsum(x)`` block by block (the same sums: numpy's cumsum adds left to right)."""
    carry = 0.0
    for sl in _blocks(x.size):
        seg = x[sl]
        seg[0] += carry
        np.cumsum(seg, out=seg)
        carry = seg[-1]


def _running_sum(values: Callable[[slice], np.ndarray], n: int) -> np.ndarray:
    """``[0, x0, x0 + x1, …]`` (n + 1,) of the signal ``x`` given block by block by ``values``."""
    c = np.empty(n + 1)
    c[0] = 0.0
    for sl in _blocks(n):
        c[sl.start + 1:sl.stop + 1] = values(sl)
    _cumsum_(c[1:])
    return c


def _moving_average(c: np.ndarray, sl: slice, width: int) -> np.ndarray:
    """Block ``sl`` of :func:`analysis.demo.patterns.smooth` (centred, ``width`` > 1 samples)
    of the signal whose running sum is ``c``."""
    n = c.size - 1
    i = np.arange(sl.start, sl.stop)
    lo = np.clip(i - width // 2, 0, n)
    hi = np.clip(i - width // 2 + width, 0, n)
    return (c[hi] - c[lo]) / (hi - lo)


def _resonator_coefficients(formant_hz: np.ndarray, k: int
                            ) -> tuple[np.ndarray, float, np.ndarray]:
    """``a1`` (per sample), ``a2`` and ``b0`` (per sample, unity DC gain) of resonator ``k``."""
    r = np.exp(-np.pi * _BANDWIDTHS_HZ[k] / AUDIO_SR)
    a1 = 2 * r * np.cos(2 * np.pi * formant_hz / AUDIO_SR)
    a2 = -r ** 2
    return a1, a2, 1.0 - a1 - a2


def formant_filter(x: np.ndarray, formants: np.ndarray) -> np.ndarray:
    """Cascade of 2nd-order resonators (unity DC gain), per-sample formants (3, n) in Hz."""
    y = np.array(x, dtype=np.float64)
    resonate = _resonator_kernel()
    for k in range(len(formants)):
        state = np.zeros(2)
        for sl in _blocks(y.size):
            a1, a2, b0 = _resonator_coefficients(np.asarray(formants[k][sl], dtype=np.float64), k)
            resonate(y[sl], a1, float(a2), b0, state)
    return y


def synthesize_speech(tl: Timeline, n_samples: int, f0_frames: np.ndarray, vfrac: np.ndarray,
                      rng: np.random.Generator) -> np.ndarray:
    """Speech (n_samples,) in [-1, 1] at :data:`AUDIO_SR` following the planted F0.

    ``f0_frames`` is the F0 at :data:`~analysis.demo.patterns.F0_RATE_HZ` with unvoiced frames
    filled (``f0_filled`` of :func:`~analysis.demo.patterns.draw_f0`), ``vfrac`` the voiced
    fraction of each ``low-flat`` sub-unit; see the module docstring for the model and for
    the block-by-block evaluation (``signal`` below is the one full-length working array:
    jitter noise, then jitter, glottal phase, pulse train, source, speech).
    """
    n, sr = int(n_samples), AUDIO_SR
    tf = np.arange(f0_frames.size) / F0_RATE_HZ
    ones = np.ones(len(tl.prosody))
    f0 = np.empty(n)
    voiced = np.empty(n, dtype=bool)
    for sl in _blocks(n):
        ts = _times(sl)
        f0[sl] = np.interp(ts, tf, f0_frames)
        voiced[sl] = f0_track(tl, ts, ones, vfrac)[1]    # voicing; F0 from frames
    # source: Rosenberg pulses with jitter (smooth per-period F0 noise) and shimmer
    signal = rng.normal(size=n)
    c = _running_sum(lambda sl: signal[sl], n)
    for sl in _blocks(n):
        signal[sl] = _moving_average(c, sl, _JITTER_W)
    del c
    signal *= _JITTER / max(signal.std(), 1e-12)                      # the jitter
    for sl in _blocks(n):
        signal[sl] = f0[sl] * (1.0 + signal[sl]) / sr
    _cumsum_(signal)                                                  # the glottal phase
    shimmer = 1.0 + _SHIMMER * rng.normal(size=int(np.floor(signal[-1])) + 2)
    tp, tn = 0.40, 0.16
    for sl in _blocks(n):
        phase = signal[sl]
        period = np.floor(phase).astype(np.int64)
        frac = phase - period
        pulse = np.where(frac < tp, 0.5 * (1 - np.cos(np.pi * frac / tp)),
                         np.where(frac < tp + tn, np.cos(np.pi * (frac - tp) / (2 * tn)), 0.0))
        pulse *= shimmer[period]
        signal[sl] = pulse                                            # the pulse train
    aspiration = _ASPIRATION * signal.std()
    before = 0.0
    for sl in _blocks(n):
        pulse = signal[sl]
        lip = np.empty_like(pulse)                   # lip radiation; keep level ~F0-flat
        lip[0] = pulse[0] - before
        np.subtract(pulse[1:], pulse[:-1], out=lip[1:])
        source = lip * (f0[sl] / 120.0)
        source += aspiration * rng.normal(size=pulse.size) * pulse
        before = float(pulse[-1])
        signal[sl] = source                                           # the source
    # syllables: vowel per syllable, raised-sine envelope with a floor inside utterances
    t_last = (n - 1) / sr
    syl_b = [0.0]
    while syl_b[-1] < t_last + 1.0 / sr:
        syl_b.append(syl_b[-1] + rng.uniform(*_SYLLABLE_S))
    syl_b = np.asarray(syl_b)
    vowels = rng.integers(len(_VOWELS_HZ), size=syl_b.size)
    stress = rng.uniform(0.8, 1.2, size=syl_b.size)

    def syllable(sl: slice) -> np.ndarray:
        return np.clip(np.searchsorted(syl_b, _times(sl), "right") - 1, 0, syl_b.size - 2)

    for sl in _blocks(n):
        si = syllable(sl)
        v = (_times(sl) - syl_b[si]) / (syl_b[si + 1] - syl_b[si])
        env = stress[si] * (_ENV_FLOOR + (1 - _ENV_FLOOR) * np.sin(np.pi * v) ** 2)
        env *= np.sqrt(f0[sl] / 140.0)       # louder when higher, as speakers tend to be
        signal[sl] *= env
    del f0
    resonate = _resonator_kernel()
    for k in range(3):                       # the formant cascade, one resonator at a time
        c = _running_sum(lambda sl: _VOWELS_HZ[vowels[syllable(sl)], k], n)
        state = np.zeros(2)
        for sl in _blocks(n):
            a1, a2, b0 = _resonator_coefficients(_moving_average(c, sl, _FORMANT_W), k)
            resonate(signal[sl], a1, float(a2), b0, state)
        del c
    c = _running_sum(lambda sl: voiced[sl].astype(np.float64), n)
    for sl in _blocks(n):
        signal[sl] *= _moving_average(c, sl, _GATE_W)                 # the speech
    del c
    if voiced.any():
        power = signal[voiced]
        power *= power
        rms = math.sqrt(float(np.mean(power)))
        del power
    else:
        rms = 1.0
    signal *= _SPEECH_RMS / rms
    noise_level = _SPEECH_RMS * 10 ** (_NOISE_FLOOR_DB / 20)
    for sl in _blocks(n):
        block = signal[sl]
        block += noise_level * rng.normal(size=block.size)
        np.clip(block, -0.999, 0.999, out=block)
    return signal


def write_wav(path: Path, audio: np.ndarray) -> None:
    """16-bit mono wav at :data:`AUDIO_SR` via :mod:`wave` (byte-stable, unlike a codec),
    written block by block."""
    audio = np.asarray(audio)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(AUDIO_SR)
        for sl in _blocks(audio.size):
            pcm = np.round(np.clip(audio[sl], -1.0, 1.0) * 32767.0).astype("<i2")
            w.writeframes(pcm.tobytes())
