"""Speech-timing metrics (issue 24) on constructed signals with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.lib.stride_tricks import sliding_window_view
from scipy.ndimage import gaussian_filter1d

from analysis.core.errors import ParameterError
from analysis.evaluation.timing import (audio_onsets, beat_align, beat_align_frames, motion_beats,
                                        speech_speed_corr, windowed_mean)

FPS = 30.0


def _smooth_noise(rng, n, width=15):
    k = np.hanning(2 * width + 1)
    return np.convolve(rng.standard_normal(n + 2 * width), k / k.sum(), mode="valid")[:n]


def _head_with_speed(speed):
    """Angles whose angular speed at frame k >= 1 is exactly speed[k] (yaw only, increasing)."""
    yaw = np.concatenate([[0.0], np.cumsum(speed[1:]) / FPS])
    return np.stack([np.zeros_like(yaw), yaw, np.zeros_like(yaw)], axis=1)


def test_windowed_mean_matches_a_loop(rng):
    x = rng.standard_normal(50)
    m = rng.random(50) > 0.3
    got = windowed_mean(x, 7, mask=m)
    for k in range(50):
        lo = max(0, k - 3)
        sel = [j for j in range(lo, min(50, lo + 7)) if m[j]]
        want = np.mean(x[sel]) if sel else np.nan
        np.testing.assert_allclose(got[k], want, equal_nan=True)


def test_speed_an_affine_function_of_intensity_gives_plus_or_minus_one(rng):
    n = int(120 * FPS)
    x = _smooth_noise(rng, n)
    for k, want in ((3.0, 1.0), (-0.5, -1.0)):
        speed = 5.0 + k * x                  # windowed speed = 5 + k·windowed intensity
        speed[0] = speed[1]                  # (frame 0 has no velocity: it repeats frame 1's)
        x0 = x.copy()
        x0[0] = x[1]
        assert speech_speed_corr(_head_with_speed(speed), x0, fps=FPS) == pytest.approx(want, abs=1e-12)


def test_known_correlation_with_independent_noise_and_a_brute_force_mask(rng):
    n = int(300 * FPS)
    x, z = _smooth_noise(rng, n), _smooth_noise(rng, n)
    active = np.ones(n, bool)
    for s in range(0, n, 200):
        active[s + 150:s + 200] = False      # 50-frame pauses; the gap gets noise as in §2.2
    xg = np.where(active, x, rng.standard_normal(n) * 3)
    speed = 5.0 + x + z
    speed[0] = speed[1]                      # frame 0 repeats frame 1's speed
    r = speech_speed_corr(_head_with_speed(speed), xg, active, fps=FPS)
    # brute force: the same windows by hand, speech over active frames only
    w, ws, wx = 30, np.empty(n), np.full(n, np.nan)
    for k in range(n):
        lo = max(0, k - 15)
        seg = slice(lo, min(n, lo + w))
        ws[k] = speed[seg].mean()
        if active[seg].any():
            wx[k] = xg[seg][active[seg]].mean()
    ok = active & np.isfinite(wx)
    assert r == pytest.approx(np.corrcoef(ws[ok], wx[ok])[0, 1], abs=1e-9)
    assert 0.5 < r < 0.9                     # x and z of equal variance: about 1/√2


def test_a_shifted_head_or_a_frozen_head_gives_about_zero(rng):
    n = int(300 * FPS)
    x = _smooth_noise(rng, n)
    head = _head_with_speed(5.0 + x)
    shifted = _head_with_speed(np.roll(5.0 + x, int(20 * FPS)))
    assert abs(speech_speed_corr(shifted, x, fps=FPS)) < 0.2
    frozen = np.zeros((n, 3))
    assert speech_speed_corr(frozen, x, fps=FPS) == 0.0
    assert speech_speed_corr(head, x, fps=FPS) > 0.99
    with pytest.raises(ParameterError, match="speech has 10 frames"):
        speech_speed_corr(head, x[:10], fps=FPS)


def _onset_speech(rng, n):
    """Intensity with a step up at each onset (every 12–24 frames) and a decay after."""
    onsets = np.cumsum(rng.integers(12, 25, size=n // 12))
    onsets = onsets[(onsets > 5) & (onsets < n - 5)]
    x = np.zeros(n)
    for o in onsets:
        x[o:] *= 0.0
        x[o:o + 10] = np.linspace(1.0, 0.2, 10)[: max(0, min(10, n - o))]
    return x, onsets


def test_audio_onsets_are_the_rises(rng):
    x, onsets = _onset_speech(rng, 900)
    np.testing.assert_array_equal(audio_onsets(x, fps=FPS), onsets)


def _old_motion_beats(angles, fps, smooth_s=1 / 15, order_s=1 / 6):
    """motion_beats before issue 23 (window copies, nanmax): the oracle of the shifted minima."""
    sp = np.linalg.norm(np.diff(angles, axis=0), axis=1) * fps
    sp = gaussian_filter1d(np.concatenate([sp[:1], sp]), smooth_s * fps, mode="nearest")
    k = max(1, int(round(order_s * fps)))
    win = sliding_window_view(np.pad(sp, k, mode="constant", constant_values=np.inf), 2 * k + 1)
    centre, others = win[:, k], np.delete(win, k, axis=1)
    rng_ = np.nanmax(np.where(np.isfinite(win), win, np.nan), axis=1) - centre
    return np.flatnonzero((centre < others.min(axis=1))
                          & (rng_ > 1e-9 * max(sp.max(initial=0.0), 1e-300)))


def test_motion_beats_equal_the_window_copy_formula(rng):
    for n in (3, 7, 40, 900):
        a = _smooth_noise(rng, n)[:, None] * rng.normal(size=3)
        a[n // 3: n // 2] = a[n // 3]                      # a frozen stretch: plateaus of speed 0
        for order_s in (1 / 6, 1 / 30, 0.5):
            np.testing.assert_array_equal(motion_beats(a, FPS, order_s=order_s),
                                          _old_motion_beats(a, FPS, order_s=order_s))
    assert motion_beats(np.zeros((50, 3)), FPS).size == 0


def test_beat_align_closed_form():
    ind, val = beat_align_frames([10, 40], [13, 100], 120, fps=FPS, sigma_s=0.1)
    assert ind.sum() == 2
    assert val[10] == pytest.approx(np.exp(-0.5))          # 3 frames = 0.1 s = σ from 13
    assert val[40] == pytest.approx(np.exp(-(27 / FPS) ** 2 / 0.02))


def test_beat_align_aligned_beats_score_high_and_shifted_ones_low(rng):
    n = 1800
    x, onsets = _onset_speech(rng, n)
    speed = np.full(n, 1.0)
    for a, b in zip(onsets[:-1], onsets[1:]):
        t = np.arange(a, b)
        speed[a:b] = 0.2 + np.sin(np.pi * (t - a) / (b - a)) ** 2   # minimum exactly at onsets
    head = _head_with_speed(speed)
    beats = motion_beats(head, FPS)
    near = np.abs(beats[:, None] - onsets[None, :]).min(axis=1)
    assert np.all(near[1:-1] <= 1) and beats.size >= onsets.size - 2
    aligned = beat_align(head, x, fps=FPS)
    shifted = beat_align(_head_with_speed(np.roll(speed, 8)), x, fps=FPS)  # 0.27 s late
    assert aligned > 0.9
    assert shifted < 0.4
    assert beat_align(np.zeros((n, 3)), x, fps=FPS) == 0.0    # frozen: no beats


def test_pauses_as_silence_over_all_frames_matches_a_brute_force(rng):
    n = int(120 * FPS)
    x = _smooth_noise(rng, n)
    active = np.ones(n, bool)
    for s in range(0, n, 240):
        active[s + 180:s + 240] = False
    xg = np.where(active, x, rng.standard_normal(n) * 3)     # the gap fill must not matter
    speed = np.where(active, 5.0, 1.0) + 0.3 * _smooth_noise(rng, n)  # moves more in speech
    speed[0] = speed[1]
    head = _head_with_speed(speed)
    r = speech_speed_corr(head, xg, active, fps=FPS, pauses="quiet")
    quiet = np.where(active, x, x[active].min())
    ws, wx = np.empty(n), np.empty(n)
    for k in range(n):
        lo = max(0, k - 15)
        ws[k], wx[k] = speed[lo:lo + 30].mean(), quiet[lo:lo + 30].mean()
    assert r == pytest.approx(np.corrcoef(ws, wx)[0, 1], abs=1e-9)
    assert r > 0.3                                   # pauses are still and silent
    assert abs(speech_speed_corr(head, xg, active, fps=FPS)) < 0.3   # not louder → faster
    with pytest.raises(ParameterError, match="pauses='loud'"):
        speech_speed_corr(head, xg, active, fps=FPS, pauses="loud")
