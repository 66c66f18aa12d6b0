"""The demo speaker's speech synthesis, block by block: the same signal as one pass over the
whole recording, in a small fraction of its memory (tests/_reference_speech.py is that pass,
the generator as first written)."""

from __future__ import annotations

import tracemalloc
import wave

import numpy as np
import pytest

import _reference_speech as reference
from analysis.demo import audio
from analysis.demo.patterns import F0_RATE_HZ, POSE_FPS, draw_f0, draw_pose, draw_timeline


def _inputs(seed: int, duration_s: float):
    """What generate_recording hands the synthesis (the same draws before it), and its rng."""
    rng = np.random.default_rng([seed, 3])
    tl = draw_timeline(duration_s, rng)
    draw_pose(tl, int(round(duration_s * POSE_FPS)), rng)
    _, f0_filled, vfrac = draw_f0(tl, int(round(duration_s * F0_RATE_HZ)), rng)
    return tl, int(round(duration_s * audio.AUDIO_SR)), f0_filled, vfrac, rng


@pytest.mark.parametrize("block", [1 << 16, 4099, 1000, 1 << 22])
@pytest.mark.parametrize("seed, duration_s", [(0, 3.0), (1, 7.31), (5, 23.9)])
def test_speech_is_the_one_pass_synthesis_bit_for_bit(monkeypatch, block, seed, duration_s):
    """Blocks of 4099 and 1000 samples cut every running sum, the glottal phase, the pulse
    train's first difference and each resonator's state hundreds of times; one block of 2^22
    holds the whole recording. The random stream is left where the one pass leaves it."""
    monkeypatch.setattr(audio, "BLOCK_SAMPLES", block)
    tl, n, f0_filled, vfrac, rng = _inputs(seed, duration_s)
    rng_ref = np.random.default_rng()
    rng_ref.bit_generator.state = rng.bit_generator.state
    got = audio.synthesize_speech(tl, n, f0_filled, vfrac, rng)
    want = reference.synthesize_speech(tl, n, f0_filled, vfrac, rng_ref)
    assert got.shape == (n,) and got.dtype == np.float64
    np.testing.assert_array_equal(got, want)
    assert rng.bit_generator.state == rng_ref.bit_generator.state


def test_formant_filter_is_the_resonator_cascade(monkeypatch):
    """The public filter, cut into blocks, against the one-pass cascade on white noise under
    formants that move every sample."""
    monkeypatch.setattr(audio, "BLOCK_SAMPLES", 777)
    rng = np.random.default_rng(4)
    x = rng.normal(size=5000)
    formants = np.stack([rng.uniform(250, 800, 5000), rng.uniform(800, 2300, 5000),
                         rng.uniform(2200, 3100, 5000)])
    np.testing.assert_array_equal(audio.formant_filter(x, formants),
                                  reference.formant_filter(x, formants))
    # unity DC gain: a constant input settles at itself
    flat = audio.formant_filter(np.ones(4000), np.full((3, 4000), 1000.0))
    assert flat[-1] == pytest.approx(1.0, abs=1e-9)


def test_speech_peak_memory_is_a_few_bytes_per_sample():
    """60 s of speech (960 000 samples): the one pass allocates ~217 bytes per sample at its
    peak (about 27 full-length float64 arrays at once); block by block it stays under 40,
    i.e. the returned signal, the F0, the voicing and one running sum."""
    audio.synthesize_speech(*_inputs(0, 3.0))           # compiled outside the measure
    tl, n, f0_filled, vfrac, rng = _inputs(2, 60.0)
    tracemalloc.start()
    try:
        out = audio.synthesize_speech(tl, n, f0_filled, vfrac, rng)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert out.nbytes == 8 * n
    assert peak / n < 40.0, f"{peak / n:.1f} bytes per sample at the peak"


def test_wav_written_by_blocks_is_the_one_piece_file(tmp_path, monkeypatch):
    """The same bytes as :mod:`wave` writing every sample at once (header patched to the final
    length), clipping and rounding included."""
    monkeypatch.setattr(audio, "BLOCK_SAMPLES", 1001)
    x = np.random.default_rng(9).normal(scale=0.4, size=12345)
    x[[0, 7, 5000]] = [1.7, -3.0, 0.99999]
    audio.write_wav(tmp_path / "blocks.wav", x)
    with wave.open(str(tmp_path / "one.wav"), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(audio.AUDIO_SR)
        w.writeframes(reference.wav_bytes(x))
    assert (tmp_path / "blocks.wav").read_bytes() == (tmp_path / "one.wav").read_bytes()
    with wave.open(str(tmp_path / "blocks.wav"), "rb") as r:
        assert r.getnframes() == x.size and r.getframerate() == audio.AUDIO_SR
