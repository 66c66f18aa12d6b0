"""Prosody features f^p = [P, ΔP, I] (§2.2): planted F0 contours, analytic intensity, bad input."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.io import wavfile
from scipy.signal import lfilter

from analysis.core.errors import AnalysisWarning, AudioError, FeatureError
from analysis.features.prosody import (DEFAULT_PARAMS, PROSODY_RATE, ProsodyFeatures, butter_lowpass_response, detect_active, extract_prosody, intensity_db, intervals_from_mask, kaiser_window, mask_runs, n_frames_for, sample_pitch_on_grid, speaker_pitch_range, to_gesture_rate, windowed_energy, zero_phase_lowpass)

SR = 16000


def glottal_voice(f0: np.ndarray, sr: int = SR, amp: float = 0.3, noise_db: float = -70.0,
                  seed: int = 1) -> np.ndarray:
    """Pulse train at the per-sample F0 (Hz, 0 = silence) through three formant resonators."""
    phase = np.cumsum(f0) / sr
    k = np.floor(phase)
    pulse = np.zeros(f0.size)
    pulse[np.flatnonzero(np.diff(k, prepend=k[0]) > 0)] = 1.0
    y = lfilter([1.0], [1, -0.9], pulse)
    for fr, bw in [(700, 130), (1220, 70), (2600, 160)]:
        r = np.exp(-np.pi * bw / sr)
        y = lfilter([1 - r], [1, -2 * r * np.cos(2 * np.pi * fr / sr), r * r], y)
    y = y / np.max(np.abs(y)) * amp
    y[f0 == 0] = 0.0
    return y + 10 ** (noise_db / 20) * np.random.default_rng(seed).standard_normal(y.size)


def true_f0(t: np.ndarray) -> np.ndarray:
    """110→180 Hz glide over 2 s, a 2 s pause, then 150→130 Hz over 2 s (NaN in the pause)."""
    return np.where(t < 2, 110 + 35 * t, np.where(t >= 4, 150 - 10 * (t - 4), np.nan))


@pytest.fixture(scope="module")
def glide():
    t = np.arange(6 * SR) / SR
    x = glottal_voice(np.nan_to_num(true_f0(t)))
    return x, extract_prosody(x, SR, rng=np.random.default_rng(7))


# ------------------------------------------------------------------ planted pitch contour

def test_glide_pitch_error_below_one_percent(glide):
    _, pf = glide
    tf = true_f0(pf.times)
    speech = ~np.isnan(tf)
    v = pf.voiced & speech
    assert v.sum() > 0.95 * speech.sum()
    err = np.abs(pf.pitch_hz[v] - tf[v]) / tf[v]
    assert np.median(err) < 0.01
    assert not pf.voiced[(pf.times > 2.05) & (pf.times < 3.95)].any()


def test_pause_detected_within_30_ms(glide):
    _, pf = glide
    utt = np.asarray(pf.utterances)
    assert utt.shape == (2, 2)
    assert abs(utt[0, 1] - 2.0) <= 0.03 and abs(utt[1, 0] - 4.0) <= 0.03
    assert utt[0, 0] <= 0.03 and utt[1, 1] >= 6.0 - 0.03
    # mask and intervals agree
    assert np.array_equal(pf.active, (pf.times >= utt[0, 0]) & (pf.times < utt[0, 1])
                          | (pf.times >= utt[1, 0]) & (pf.times < utt[1, 1]))


def test_fill_is_the_rng_draw_and_active_part_standardised(glide):
    _, pf = glide
    gap = ~pf.active
    expected = np.random.default_rng(7).standard_normal((gap.sum(), 3))
    np.testing.assert_array_equal(pf.features[gap], expected)
    fill = pf.features[gap]
    n = fill.shape[0]
    assert n >= 190  # the 2 s pause
    # N(0, 1): 5-sigma bounds on the sample mean and standard deviation
    assert np.all(np.abs(fill.mean(axis=0)) < 5 / np.sqrt(n))
    assert np.all(np.abs(fill.std(axis=0) - 1) < 5 / np.sqrt(2 * n))
    act = pf.features[pf.active]
    np.testing.assert_allclose(act.mean(axis=0), 0.0, atol=1e-10)
    np.testing.assert_allclose(act.std(axis=0), 1.0, rtol=1e-10)


def test_processed_pitch_follows_the_planted_contour(glide):
    _, pf = glide
    first = pf.active & (pf.times < 2.0)
    P = pf.features[first, 0]
    # a rising glide stays rising after mean removal and a 5 Hz low-pass
    assert np.corrcoef(P, pf.times[first])[0, 1] > 0.99
    second = pf.active & (pf.times > 4.0)
    assert np.corrcoef(pf.features[second, 0], pf.times[second])[0, 1] < -0.99


def test_delta_pitch_is_gradient_of_pitch_within_utterances(glide):
    _, pf = glide
    (pm, ps), (dm, ds) = pf.params["normalisation"]["P"], pf.params["normalisation"]["dP"]
    spans = np.round(np.asarray(pf.utterances) * PROSODY_RATE + 0.5).astype(int)
    for s, e in spans:
        contour = pf.features[s:e, 0] * ps + pm  # undo the standardisation
        np.testing.assert_allclose(pf.features[s:e, 1], (np.gradient(contour) - dm) / ds,
                                   atol=1e-9)


def test_auto_range_is_two_pass_quartiles(glide):
    _, pf = glide
    p = pf.params
    assert p["pitch_floor"] == pytest.approx(0.75 * p["auto_q25_hz"])
    assert p["pitch_ceiling"] == pytest.approx(1.5 * p["auto_q75_hz"])
    # the glide spans 110–180 and 130–150 Hz: quartiles inside that, range brackets it
    assert 110 <= p["auto_q25_hz"] <= p["auto_q75_hz"] <= 180
    assert p["pitch_floor"] < 110 and p["pitch_ceiling"] > 180
    assert p["pitch_floor_requested"] == "auto"


def test_praat_frames_are_aligned_to_the_10_ms_grid():
    """A steep glide (100 Hz/s): 5 ms misalignment would bias pitch by 0.5 Hz."""
    t = np.arange(3 * SR) / SR
    x = glottal_voice(100 + 100 * t)
    for n_extra in (0, 37, 101):  # durations that offset Praat's own frame train differently
        pf = extract_prosody(np.concatenate([x, np.zeros(n_extra)]), SR, pitch_floor=75,
                             pitch_ceiling=500)
        assert pf.params["praat_grid_offset_s"] < 1e-9
        g = pf.times
        v = pf.voiced & (g > 0.1) & (g < 2.9)
        shifts = np.arange(-10, 11) * 1e-3
        bias = [abs(np.median(pf.pitch_hz[v] - (100 + 100 * (g[v] + s)))) for s in shifts]
        assert abs(shifts[int(np.argmin(bias))]) <= 0.0025


def test_sample_pitch_on_grid_interpolates_when_unaligned():
    xs = np.array([0.005, 0.015, 0.025, 0.035])
    f0 = np.array([100.0, 110.0, 0.0, 130.0])
    grid = np.array([0.001, 0.01, 0.019, 0.024, 0.031, 0.041, 0.05])
    out = sample_pitch_on_grid(xs, f0, grid)
    # 0.001: before the first frame, nearest is voiced → its value; 0.01: both neighbours
    # voiced → midpoint; 0.019: nearest voiced, other neighbour unvoiced → nearest value;
    # 0.024: nearest unvoiced → NaN; 0.031: nearest (130) voiced; 0.041+: past the last frame
    np.testing.assert_allclose(out, [100.0, 105.0, 110.0, np.nan, 130.0, np.nan, np.nan])
    aligned = sample_pitch_on_grid(xs, f0, xs)
    np.testing.assert_array_equal(aligned, [100.0, 110.0, np.nan, 130.0])


def test_unvoiced_gap_inside_utterance_is_interpolated():
    """A 60 ms loud unvoiced burst inside a glide: P is a straight line across it (no LPF)."""
    t = np.arange(3 * SR) / SR
    f0 = 120 + 20 * t
    x = glottal_voice(f0)
    burst = (t >= 1.5) & (t < 1.56)
    x[burst] = 0.1 * np.random.default_rng(3).standard_normal(burst.sum())
    pf = extract_prosody(x, SR, lowpass_hz=None, pitch_floor=75, pitch_ceiling=300)
    assert pf.active[(pf.times > 0.05) & (pf.times < 2.95)].all()
    gap = np.flatnonzero(~pf.voiced & (pf.times > 1.4) & (pf.times < 1.7))
    assert gap.size >= 4
    P = pf.features[:, 0]
    seg = slice(gap[0] - 1, gap[-1] + 2)
    np.testing.assert_allclose(np.diff(P[seg], 2)[:gap.size - 1], 0.0, atol=1e-10)


def test_lowpass_removes_fast_pitch_wobble():
    t = np.arange(3 * SR) / SR
    f0 = 140 + 15 * np.sin(2 * np.pi * 0.7 * t) + 6 * np.sin(2 * np.pi * 12 * t)
    x = glottal_voice(f0)
    raw = extract_prosody(x, SR, lowpass_hz=None, pitch_floor=75, pitch_ceiling=300)
    low = extract_prosody(x, SR, lowpass_hz=5.0, pitch_floor=75, pitch_ceiling=300)

    def hf_fraction(P):
        spec = np.abs(np.fft.rfft(P - P.mean())) ** 2
        f = np.fft.rfftfreq(P.size, 1 / PROSODY_RATE)
        return spec[f > 8].sum() / spec.sum()
    sel = raw.active & low.active
    assert hf_fraction(raw.features[sel, 0]) > 0.03
    assert hf_fraction(low.features[sel, 0]) < 0.1 * hf_fraction(raw.features[sel, 0])


# ------------------------------------------------------------------ intensity

def test_tone_intensity_equals_windowed_energy():
    amp, f = 0.25, 440.0
    n = SR  # 1 s
    x = amp * np.sin(2 * np.pi * f * np.arange(n) / SR + 0.3)
    e = windowed_energy(x, SR)
    w = kaiser_window(SR)
    half = (w.size - 1) // 2
    assert w.size == 513 and n_frames_for(n, SR) == 100 == e.size
    xp = np.concatenate([np.zeros(half), x, np.zeros(half + 200)])
    brute = np.array([np.sum(w * xp[k * 160:k * 160 + w.size] ** 2) for k in range(100)])
    np.testing.assert_allclose(e, brute, rtol=1e-12)
    interior = slice(3, 97)
    np.testing.assert_allclose(e[interior], amp ** 2 / 2 * w.sum(), rtol=1e-4)
    idb = intensity_db(x, SR)
    np.testing.assert_allclose(idb[interior], 20 * np.log10(amp) - 10 * np.log10(2), atol=1e-3)


def test_six_db_amplitude_step_gives_six_db_intensity_step():
    t = np.arange(2 * SR) / SR
    x = 0.1 * np.sin(2 * np.pi * 300 * t) * np.where(t < 1, 1.0, 2.0)
    idb = intensity_db(x, SR)
    step = idb[150:190].mean() - idb[10:90].mean()
    assert step == pytest.approx(20 * np.log10(2), abs=0.01)
    # β = 20 window: the step is resolved within ±20 ms of t = 1 s
    assert np.all(np.abs(idb[3:98] - idb[50]) < 0.01) and np.all(np.abs(idb[102:190] - idb[150]) < 0.01)


def test_intensity_floor_on_digital_silence():
    idb = intensity_db(np.zeros(SR // 2), SR)
    np.testing.assert_array_equal(idb, -100.0)


def test_linear_intensity_option(glide):
    x, pf = glide
    lin = extract_prosody(x, SR, rng=np.random.default_rng(7), intensity_scale="linear")
    e = 10 ** (pf.intensity_db / 10)
    a = lin.active
    np.testing.assert_allclose(lin.features[a, 2], (e[a] - e[a].mean()) / e[a].std(), atol=1e-9)


# ------------------------------------------------------------------ determinism, grid

def test_same_seed_same_features_other_seed_other_fill(glide):
    x, pf = glide
    again = extract_prosody(x, SR, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(again.features, pf.features)
    other = extract_prosody(x, SR, rng=np.random.default_rng(8))
    np.testing.assert_array_equal(other.features[pf.active], pf.features[pf.active])
    assert not np.allclose(other.features[~pf.active], pf.features[~pf.active])
    np.testing.assert_array_equal(extract_prosody(x, SR).features,
                                  extract_prosody(x, SR).features)


@pytest.mark.parametrize("n", [SR, SR + 159, SR + 160, int(1.2345 * SR)])
def test_frame_count_is_floor_of_duration(n):
    assert n_frames_for(n, SR) == int(np.floor(n / SR / 0.01 + 1e-9))
    assert n_frames_for(n, 22050) == int(np.floor(n / 22050 / 0.01 + 1e-9))


def test_frame_count_and_shapes_of_extraction():
    n = int(1.2345 * SR)
    t = np.arange(n) / SR
    pf = extract_prosody(glottal_voice(np.full(n, 130.0) + 10 * t), SR)
    assert pf.n_frames == 123 and pf.features.shape == (123, 3) and pf.rate == 100.0
    assert pf.active.dtype == bool and pf.pitch_hz.shape == pf.intensity_db.shape == (123,)
    assert set(DEFAULT_PARAMS) <= set(pf.params)


def test_other_sampling_rate_gives_same_pitch():
    sr2 = 22050
    t = np.arange(2 * sr2) / sr2
    pf = extract_prosody(glottal_voice(120 + 30 * t, sr=sr2), sr2, pitch_floor=75,
                         pitch_ceiling=300)
    assert pf.n_frames == 200
    v = pf.voiced & (pf.times > 0.05) & (pf.times < 1.95)
    tf = 120 + 30 * pf.times[v]
    assert np.median(np.abs(pf.pitch_hz[v] - tf) / tf) < 0.01


def test_npz_round_trip(glide, tmp_path):
    _, pf = glide
    path = pf.save_npz(tmp_path / "p.npz")
    back = ProsodyFeatures.load_npz(path)
    np.testing.assert_array_equal(back.features, pf.features)
    np.testing.assert_array_equal(back.active, pf.active)
    np.testing.assert_array_equal(back.pitch_hz, pf.pitch_hz)
    np.testing.assert_array_equal(back.utterances, pf.utterances)
    assert back.params["pitch_floor"] == pf.params["pitch_floor"]
    np.savez(tmp_path / "bad.npz", features=np.zeros((3, 2)))
    with pytest.raises(FeatureError, match="lacks"):
        ProsodyFeatures.load_npz(tmp_path / "bad.npz")


# ------------------------------------------------------------------ activity detection

def test_detect_active_closes_short_pauses_and_drops_short_runs():
    idb = np.full(200, -60.0)
    idb[10:50] = -20.0   # utterance
    idb[60:100] = -20.0  # 100 ms gap to the previous one: closed (min_pause 0.2 s)
    idb[130:135] = -20.0  # 50 ms blip: dropped (min_utterance 0.1 s)
    idb[170:190] = -20.0  # loud but unvoiced: dropped
    voiced = np.zeros(200, bool)
    voiced[20:40] = True
    voiced[130:135] = True
    active, thr = detect_active(idb, voiced, silence_threshold_db=25, min_pause_s=0.2,
                                min_utterance_s=0.1, min_voiced_s=0.03)
    assert thr == pytest.approx(-45.0)
    expected = np.zeros(200, bool)
    expected[10:100] = True
    np.testing.assert_array_equal(active, expected)
    np.testing.assert_allclose(intervals_from_mask(active), [[0.095, 0.995]])


# ------------------------------------------------------------------ rate conversion

def test_labels_nearest_frame_against_brute_force():
    x = np.arange(1000) % 7
    out = to_gesture_rate(x)
    assert out.shape == (300,) and out.dtype == x.dtype
    brute = np.array([x[np.argmin(np.abs(np.arange(1000) / 100 - k / 30))] for k in range(300)])
    np.testing.assert_array_equal(out, brute)


def test_features_linear_interpolation_and_length():
    t = np.arange(500) / 100
    x = np.stack([2 * t + 1, -t], axis=1)
    out = to_gesture_rate(x, kind="features")
    k = np.arange(150) / 30
    np.testing.assert_allclose(out, np.stack([2 * k + 1, -k], axis=1), atol=1e-12)
    longer = to_gesture_rate(x[:, 0], n_frames=160, kind="features")
    assert longer.shape == (160,) and longer[-1] == x[-1, 0]
    assert to_gesture_rate(np.arange(10), n_frames=5).tolist() == [0, 3, 7, 9, 9]


def test_to_gesture_rate_bad_input():
    with pytest.raises(FeatureError, match="kind"):
        to_gesture_rate(np.arange(10), kind="nearest")
    with pytest.raises(FeatureError, match="non-empty"):
        to_gesture_rate(np.zeros(0))
    with pytest.raises(FeatureError, match="dst_rate"):
        to_gesture_rate(np.arange(10), dst_rate=0)


# ------------------------------------------------------------------ bad input

def test_bad_audio_arrays():
    with pytest.raises(AudioError, match="empty"):
        extract_prosody(np.zeros(0), SR)
    x = glottal_voice(np.full(SR, 120.0))
    x[100] = np.nan
    with pytest.raises(AudioError, match="NaN"):
        extract_prosody(x, SR)
    with pytest.raises(AudioError, match="shorter than one 32 ms"):
        extract_prosody(np.ones(int(0.02 * SR)), SR)
    with pytest.raises(AudioError, match="sr="):
        extract_prosody(np.zeros(SR))
    with pytest.raises(AudioError, match="1-D"):
        extract_prosody(np.zeros((SR, 2)), SR)


def test_silent_audio_names_the_file(tmp_path):
    with pytest.raises(FeatureError, match="no active speech found in <array>"):
        extract_prosody(np.zeros(SR), SR)
    path = tmp_path / "silent.wav"
    wavfile.write(path, SR, np.zeros(SR, np.int16))
    with pytest.raises(FeatureError, match=r"no active speech found in .*silent\.wav.*silence "
                                           r"threshold"):
        extract_prosody(path)


def test_noise_only_has_no_active_speech(tmp_path):
    path = tmp_path / "hiss.wav"
    noise = 0.05 * np.random.default_rng(0).standard_normal(SR)
    wavfile.write(path, SR, (noise * 32767).astype(np.int16))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AnalysisWarning)
        with pytest.raises(FeatureError, match="hiss.wav: check the silence threshold"):
            extract_prosody(path)


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(AudioError, match="nope.wav"):
        extract_prosody(tmp_path / "nope.wav")
    bad = tmp_path / "garbage.wav"
    bad.write_bytes(b"this is not a wav file at all" * 10)
    with pytest.raises(AudioError, match="garbage.wav"):
        extract_prosody(bad)


def test_clipping_warns():
    t = np.arange(SR) / SR
    x = np.clip(3 * glottal_voice(np.full(SR, 120.0) + 20 * t), -0.5, 0.5)
    with pytest.warns(AnalysisWarning, match="clipped"):
        extract_prosody(x, SR)


def test_bad_parameters():
    x = glottal_voice(np.full(SR, 120.0))
    with pytest.raises(FeatureError, match="pitch_floor=300.*below pitch_ceiling=200"):
        extract_prosody(x, SR, pitch_floor=300, pitch_ceiling=200)
    with pytest.raises(FeatureError, match="pitch_floor=200.*below pitch_ceiling=200"):
        extract_prosody(x, SR, pitch_floor=200, pitch_ceiling=200)
    with pytest.raises(FeatureError, match="unknown prosody parameter"):
        extract_prosody(x, SR, pitch_flor=75)
    with pytest.raises(FeatureError, match="lowpass_hz"):
        extract_prosody(x, SR, lowpass_hz=60)
    with pytest.raises(FeatureError, match="Nyquist"):
        extract_prosody(x, 1000, pitch_floor=75, pitch_ceiling=600)
    with pytest.raises(FeatureError, match="max_candidates"):
        extract_prosody(x, SR, max_candidates=0)
    with pytest.raises(FeatureError, match="octave_cost"):
        extract_prosody(x, SR, octave_cost="high")
    with pytest.raises(FeatureError, match="Generator"):
        extract_prosody(x, SR, rng=0)


def test_semitone_pitch_unit(glide):
    x, pf = glide
    st = extract_prosody(x, SR, rng=np.random.default_rng(7), pitch_unit="semitones",
                         lowpass_hz=None)
    hz = extract_prosody(x, SR, rng=np.random.default_rng(7), lowpass_hz=None)
    np.testing.assert_array_equal(st.active, hz.active)
    # log and linear contours of the same glide: monotone relation, not identical
    a = st.active
    assert np.corrcoef(st.features[a, 0], hz.features[a, 0])[0, 1] > 0.99
    assert not np.allclose(st.features[a, 0], hz.features[a, 0])
    assert st.params["pitch_unit"] == "semitones"


def test_int16_clipping_at_both_rails_warns():
    t = np.arange(SR) / SR
    x = np.clip(4 * glottal_voice(np.full(SR, 120.0) + 20 * t), -1, 1)
    pcm = np.clip(np.round(x * 32768), -32768, 32767).astype(np.int16)
    with pytest.warns(AnalysisWarning, match="clipped"):
        extract_prosody(pcm, SR)


def test_speaker_range_pools_recordings(glide):
    x, pf = glide
    t = np.arange(2 * SR) / SR
    high = glottal_voice(220 + 20 * t)
    fl, ce = speaker_pitch_range([x, high], SR)
    # pooled quartiles lie between those of either recording alone
    fl_low, ce_low = speaker_pitch_range([x], SR)
    fl_high, ce_high = speaker_pitch_range(high, SR)
    assert fl_low < fl < fl_high and ce_low < ce < ce_high
    assert fl_low == pytest.approx(pf.params["pitch_floor"])  # same first pass as extract
    with pytest.raises(FeatureError, match="voiced frames"):
        speaker_pitch_range([np.zeros(SR)], SR)
    with pytest.raises(FeatureError, match="at least one"):
        speaker_pitch_range([], SR)


def test_preset_range():
    t = np.arange(SR) / SR
    pf = extract_prosody(glottal_voice(np.full(SR, 120.0) + 20 * t), SR, pitch_floor="male")
    assert (pf.params["pitch_floor"], pf.params["pitch_ceiling"]) == (75.0, 300.0)


# ------------------------------------------------------------------ real speech

def test_real_speech_is_plausible(shared_data):
    wavs = sorted((shared_data / "styletalk-samples" / "wav").glob("*.wav"))
    if not wavs:
        pytest.skip("no styletalk wavs")
    for path in wavs:
        pf = extract_prosody(path, rng=np.random.default_rng(0))
        assert np.isfinite(pf.features).all(), path.name
        assert 0.3 < pf.voiced.mean() < 0.9, path.name
        assert 0.5 < pf.active.mean() <= 1.0, path.name
        lo, med, hi = np.nanpercentile(pf.pitch_hz, [5, 50, 95])
        assert 60 < lo < med < hi < 400 and 70 < med < 300, path.name
        assert 40 <= pf.params["pitch_floor"] < pf.params["pitch_ceiling"] <= 700, path.name
        assert abs(pf.n_frames - pf.params["duration_s"] * 100) <= 1


# ------------------------------------------------------------------ noisy recordings (issue 8)

@pytest.mark.parametrize("below_db", [18.0, 23.0])
def test_pause_found_when_the_background_is_close_to_speech(below_db):
    """White background noise only 18–23 dB below the speech peak (q99 of intensity): the old
    peak-relative threshold (25 dB below q99) read the whole signal as active; the noise-floor
    term finds the planted 2 s pause within 30 ms."""
    t = np.arange(6 * SR) / SR
    f0 = np.nan_to_num(true_f0(t))
    peak = np.percentile(intensity_db(glottal_voice(f0, noise_db=-200.0), SR), 99)
    x = glottal_voice(f0, noise_db=peak - below_db)
    pf = extract_prosody(x, SR, rng=np.random.default_rng(7))
    utt = np.asarray(pf.utterances)
    assert utt.shape == (2, 2)
    assert abs(utt[0, 1] - 2.0) <= 0.03 and abs(utt[1, 0] - 4.0) <= 0.03
    floor = np.percentile(pf.intensity_db, DEFAULT_PARAMS["noise_floor_percentile"])
    q99 = np.percentile(pf.intensity_db, 99)
    assert pf.params["intensity_threshold_db"] == pytest.approx(min(floor + 6.0, q99 - 15.0))


def test_threshold_is_the_larger_of_peak_and_noise_floor_terms():
    """Closed form on a hand-made intensity track: 70 frames at −20 dB, 30 at −40 dB."""
    inten = np.r_[np.full(35, -20.0), np.full(30, -40.0), np.full(35, -20.0)]
    voiced = inten > -30
    kw = dict(min_pause_s=0.0, min_utterance_s=0.0, min_voiced_s=0.0)
    # peak rule alone: −20 − 25 = −45 dB, below the −40 dB background: all active
    act, thr = detect_active(inten, voiced, silence_threshold_db=25.0, **kw)
    assert thr == pytest.approx(-45.0) and act.all()
    # noise floor (10th percentile = −40 dB) + 6 dB = −34 dB wins: the 30 quiet frames are a pause
    act, thr = detect_active(inten, voiced, silence_threshold_db=25.0, noise_floor_percentile=10.0,
                             noise_margin_db=6.0, speech_range_db=10.0, **kw)
    assert thr == pytest.approx(-34.0)
    np.testing.assert_array_equal(act, inten > -30)
    # ... capped at q99 − speech_range_db: −20 − 15 = −35 dB
    act, thr = detect_active(inten, voiced, silence_threshold_db=25.0, noise_floor_percentile=10.0,
                             noise_margin_db=6.0, speech_range_db=15.0, **kw)
    assert thr == pytest.approx(-35.0)
    np.testing.assert_array_equal(act, inten > -30)
    # on clean speech (background 60 dB down) the peak rule is the larger: unchanged
    clean = np.where(inten < -30, -80.0, inten)
    act, thr = detect_active(clean, voiced, silence_threshold_db=25.0, noise_floor_percentile=10.0,
                             noise_margin_db=6.0, **kw)
    assert thr == pytest.approx(-45.0)


def test_noise_floor_parameters_are_checked():
    x = glottal_voice(np.full(SR, 120.0))
    with pytest.raises(FeatureError, match="noise_floor_percentile"):
        extract_prosody(x, SR, noise_floor_percentile=99.5)
    with pytest.raises(FeatureError, match="noise_margin_db"):
        extract_prosody(x, SR, noise_margin_db="6")
    with pytest.raises(FeatureError, match="speech_range_db"):
        extract_prosody(x, SR, speech_range_db=0)


def test_continuous_voicing_stays_active():
    """No pause at all: the 10th percentile is speech, and the cap keeps it all active."""
    pf = extract_prosody(glottal_voice(np.full(2 * SR, 120.0), noise_db=-40.0), SR)
    assert pf.active.mean() > 0.98


def _silent_pauses(pf, min_s=0.3):
    """Oracle pauses independent of intensity: runs of ≥ min_s without a voiced frame."""
    s, e = mask_runs(~pf.voiced)
    return [(a, b) for a, b in zip(s, e) if b - a >= min_s * PROSODY_RATE]


@pytest.mark.parametrize("name", ["andrew_clip_1", "andrew_clip_2", "KristiNoem", "reagan_clip1"])
def test_real_recordings_pauses_are_found(shared_data, name):
    """The andrew_* clips' background sits ~28 dB below their speech peak: they read 98.8 / 99.1 %
    active before. Now every recording has a sensible active fraction and at least 85 % of the
    long voiceless stretches (≥ 0.3 s, judged by Praat's voicing alone) are mostly pause."""
    path = shared_data / "styletalk-samples" / "wav" / f"{name}.wav"
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    pf = extract_prosody(path, rng=np.random.default_rng(0))
    assert 0.6 < pf.active.mean() < 0.93, pf.active.mean()
    pauses = _silent_pauses(pf)
    assert len(pauses) >= 3
    found = [(~pf.active[a:b]).mean() >= 0.5 for a, b in pauses]
    assert np.mean(found) >= 0.85, found
    assert len(pf.utterances) >= 3
    # voiced speech is kept: at most 12 % of voiced frames fall outside the utterances
    assert (pf.voiced & ~pf.active).sum() <= 0.12 * pf.voiced.sum()


# ------------------------------------------------------------------ speed without scipy.signal (issue 8)

@pytest.mark.parametrize("order", [1, 2, 3, 4, 5, 8])
@pytest.mark.parametrize("cutoff", [0.5, 5.0, 45.0])
def test_zero_phase_lowpass_equals_scipy_sosfiltfilt(order, cutoff):
    """Second implementation as oracle: scipy's butter + sosfiltfilt, same padding rule."""
    from scipy.signal import butter, sosfiltfilt
    sos = butter(order, cutoff, btype="low", fs=100.0, output="sos")
    pad = 3 * (2 * len(sos) + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum()))
    h, gain, n_sections = butter_lowpass_response(order, cutoff, 100.0)
    assert n_sections == len(sos) and gain == pytest.approx(1.0, abs=1e-12)
    assert 3 * (2 * n_sections + 1 - order % 2) == pad
    r = np.random.default_rng(order)
    for n in (3, 4, 11, 250, 2000):
        x = r.standard_normal(n).cumsum() + 3.0
        p = min(pad, n - 1)
        want = sosfiltfilt(sos, x, padtype="odd", padlen=p)
        got = zero_phase_lowpass(x, h, gain, padlen=p)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-10 * np.max(np.abs(want)))


def test_kaiser_window_equals_scipy():
    from scipy.signal.windows import kaiser
    for sr in (8000, 16000, 22050, 44100):
        w = kaiser_window(sr)
        np.testing.assert_allclose(w, kaiser(w.size, 20.0, sym=True), rtol=1e-12, atol=1e-15)


def test_strided_energy_equals_brute_force():
    """Integral hop (16 kHz) takes the strided path; brute-force sum per frame as oracle."""
    r = np.random.default_rng(3)
    x = r.standard_normal(SR // 2 + 37)
    e = windowed_energy(x, SR)
    w = kaiser_window(SR)
    half = (w.size - 1) // 2
    xp = np.concatenate([np.zeros(half), x, np.zeros(half + 200)])
    brute = np.array([np.sum(w * xp[c:c + w.size] ** 2) for c in range(0, 160 * e.size, 160)])
    np.testing.assert_allclose(e, brute, rtol=1e-12)


def test_first_call_imports_neither_scipy_signal_nor_scipy_io(tmp_path):
    """The first extraction of a 16 kHz PCM wav paid ~0.85 s of CPU importing scipy.signal (the
    Kaiser window, the low-pass) and scipy.io (the wav reader); neither is needed now."""
    import subprocess
    import sys

    wav = tmp_path / "a.wav"
    wavfile.write(wav, SR, (glottal_voice(np.full(SR, 120.0)) * 20000).astype(np.int16))
    code = ("import sys; from analysis.features.prosody import extract_prosody; "
            f"extract_prosody({str(wav)!r}); "
            "print(sorted(m for m in ('scipy.signal', 'scipy.io') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


def _write_pcm8(path, x, sr):
    import wave

    pcm = np.clip(np.round(x * 128) + 128, 0, 255).astype(np.uint8)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(1)
        w.setframerate(sr)
        w.writeframes(pcm.tobytes())
    return path


def test_8bit_wav_is_judged_on_its_own_quantisation(tmp_path):
    """An 8-bit wav dwells several samples within one step (1/128) of its peak by quantisation
    alone: no clipping warning for it; a really clipped 8-bit wav (long plateaus) still warns."""
    import warnings

    t = np.arange(2 * SR) / SR
    phase = 2 * np.pi * np.cumsum(110.0 + 15 * t) / SR  # a smooth voiced tone, 110-140 Hz
    x = 0.6 * (np.sin(phase) + 0.2 * np.sin(2 * phase)) / 1.1
    clean = _write_pcm8(tmp_path / "clean8.wav", x, SR)
    # oracle: the plain ≥ 3-samples-at-the-peak rule does fire on this file (the false alarm)
    from analysis.corpus.io import read_wav
    from analysis.features.prosody.activity import mask_runs
    y = read_wav(clean)[0]
    starts, stops = mask_runs(y >= y.max())
    assert np.any(stops - starts >= 3)
    with warnings.catch_warnings():
        warnings.simplefilter("error", AnalysisWarning)
        extract_prosody(clean)
    hot = _write_pcm8(tmp_path / "hot8.wav", np.clip(4 * x, -1, 1), SR)
    with pytest.warns(AnalysisWarning, match="hot8.wav looks clipped"):
        extract_prosody(hot)
    # the same quiet voice as 16-bit PCM: fine quantisation, no false alarm either
    from analysis.features.prosody.audio import quantisation_step
    assert quantisation_step(clean) == 2 ** -7
    assert quantisation_step((x * 32767).astype(np.int16)) == 2 ** -15
    assert quantisation_step(x) == 0.0


def test_cli_prints_analysis_warnings_without_source_lines(tmp_path):
    """At the command line a warning is its message, not a line of the package's code."""
    import subprocess
    import sys

    code = ("import warnings; from analysis.core.errors import AnalysisWarning, "
            "show_warnings_plainly; show_warnings_plainly(); show_warnings_plainly(); "
            "warnings.warn('audio x.wav looks clipped', AnalysisWarning); "
            "warnings.warn('other', DeprecationWarning)")
    r = subprocess.run([sys.executable, "-W", "always", "-c", code], capture_output=True,
                       text=True, timeout=60)
    lines = r.stderr.splitlines()
    assert lines[0] == "warning: audio x.wav looks clipped"
    assert "warnings.warn" not in lines[0] and "DeprecationWarning: other" in r.stderr
    assert sum("looks clipped" in ln for ln in lines) == 1
    # the command line installs it: a failing call, then a warning in the same process
    code = ("import warnings; from analysis.__main__ import main; "
            f"main(['synthesize', '--models', {str(tmp_path)!r}, '--audio', 'nope.wav', "
            "'--out', 'x.csv']); from analysis.core.errors import AnalysisWarning; "
            "warnings.warn('audio y.wav looks clipped', AnalysisWarning)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                       cwd=tmp_path)
    assert r.stderr.splitlines()[-1] == "warning: audio y.wav looks clipped", r.stderr
