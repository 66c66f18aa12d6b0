"""Oracle for tests/test_demo_audio.py: the demo speaker's speech synthesis as one pass over
the whole recording (generator version 3 as first written, before the block-by-block
evaluation of :mod:`analysis.demo.audio`), self-contained so that a change to the package
cannot change the oracle with it. Not a module of the package: do not import it elsewhere."""

from __future__ import annotations

import math

import numba
import numpy as np

SR = 16000
F0_RATE_HZ = 100.0
PROSODY = ("rising", "falling", "rise-fall", "high-flat", "low-flat")
F0_LIMITS_HZ = (90.0, 220.0)
VOWELS_HZ = np.array([[730, 1090, 2440], [530, 1840, 2480], [270, 2290, 3010],
                      [570, 840, 2410], [300, 870, 2240]], dtype=np.float64)
BANDWIDTHS_HZ = np.array([80.0, 100.0, 140.0])


def f0_track(tl, times, scale, vfrac):
    S = len(tl.prosody)
    seg = np.clip(np.searchsorted(tl.bounds, times, "right") - 1, 0, S - 1)
    a, b = tl.bounds[seg], tl.bounds[seg + 1]
    u = np.clip((times - a) / (b - a), 0.0, 1.0)
    names = np.array(PROSODY)[tl.prosody[seg]]
    f0 = np.empty_like(times)
    f0[names == "rising"] = (115 + 80 * u ** 1.5)[names == "rising"]
    f0[names == "falling"] = (175 - 75 * u)[names == "falling"]
    rf = 120 - 10 * u + 80 * np.sin(np.pi * u) ** 1.5
    f0[names == "rise-fall"] = rf[names == "rise-fall"]
    f0[names == "high-flat"] = (180 - 8 * u)[names == "high-flat"]
    low = names == "low-flat"
    f0[low] = (98 - 4 * u)[low]
    voiced = ~low | (u < vfrac[seg])
    return np.clip(f0 * scale[seg], *F0_LIMITS_HZ), voiced


def smooth(x, width):
    c = np.concatenate([[0.0], np.cumsum(x, dtype=np.float64)])
    n = x.size
    lo = np.clip(np.arange(n) - width // 2, 0, n)
    hi = np.clip(np.arange(n) - width // 2 + width, 0, n)
    return (c[hi] - c[lo]) / (hi - lo)


@numba.njit
def _cascade(x, a1, a2, b0):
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


def formant_filter(x, formants):
    r = np.exp(-np.pi * BANDWIDTHS_HZ[:, None] / SR)
    a1 = 2 * r * np.cos(2 * np.pi * formants / SR)
    a2 = np.broadcast_to(-r ** 2, formants.shape)
    b0 = 1.0 - a1 - a2
    return _cascade(np.ascontiguousarray(x), np.ascontiguousarray(a1), np.ascontiguousarray(a2),
                    np.ascontiguousarray(b0))


def synthesize_speech(tl, n_samples, f0_frames, vfrac, rng):
    sr = SR
    ts = np.arange(n_samples) / sr
    tf = np.arange(f0_frames.size) / F0_RATE_HZ
    f0 = np.interp(ts, tf, f0_frames)
    _, voiced = f0_track(tl, ts, np.ones(len(tl.prosody)), vfrac)
    gate = smooth(voiced.astype(np.float64), int(0.01 * sr))
    jit = smooth(rng.normal(size=n_samples), int(0.004 * sr))
    jit *= 0.006 / max(jit.std(), 1e-12)
    phase = np.cumsum(f0 * (1.0 + jit) / sr)
    period = np.floor(phase).astype(np.int64)
    frac = phase - period
    tp, tn = 0.40, 0.16
    pulse = np.where(frac < tp, 0.5 * (1 - np.cos(np.pi * frac / tp)),
                     np.where(frac < tp + tn, np.cos(np.pi * (frac - tp) / (2 * tn)), 0.0))
    shimmer = 1.0 + 0.04 * rng.normal(size=period[-1] + 2)
    pulse *= shimmer[period]
    source = np.diff(pulse, prepend=0.0) * (f0 / 120.0)
    source += 0.02 * pulse.std() * rng.normal(size=n_samples) * pulse
    syl_b = [0.0]
    while syl_b[-1] < ts[-1] + 1.0 / sr:
        syl_b.append(syl_b[-1] + rng.uniform(0.18, 0.27))
    syl_b = np.asarray(syl_b)
    vowels = rng.integers(len(VOWELS_HZ), size=syl_b.size)
    stress = rng.uniform(0.8, 1.2, size=syl_b.size)
    si = np.clip(np.searchsorted(syl_b, ts, "right") - 1, 0, syl_b.size - 2)
    v = (ts - syl_b[si]) / (syl_b[si + 1] - syl_b[si])
    env = stress[si] * (0.35 + (1 - 0.35) * np.sin(np.pi * v) ** 2)
    env *= np.sqrt(f0 / 140.0)
    formants = np.stack([smooth(VOWELS_HZ[vowels[si], k], int(0.025 * sr)) for k in range(3)])
    speech = formant_filter(source * env, formants) * gate
    rms = math.sqrt(float(np.mean(speech[voiced] ** 2))) if voiced.any() else 1.0
    speech *= 0.1 / rms
    noise = 0.1 * 10 ** (-60.0 / 20) * rng.normal(size=n_samples)
    return np.clip(speech + noise, -0.999, 0.999)


def wav_bytes(audio):
    """The 16-bit samples of the wav, written in one piece."""
    return np.round(np.clip(audio, -1.0, 1.0) * 32767.0).astype("<i2").tobytes()
