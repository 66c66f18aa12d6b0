"""extract_prosody_many: a corpus's f^p in worker processes, against a loop of extract_prosody
(the oracle: the one-process recipe the rest of tests/test_prosody.py checks)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.io import wavfile

from analysis.core.errors import AnalysisWarning, AudioError, FeatureError
from analysis.features.prosody import PARALLEL_MIN_AUDIO_S, extract_prosody, extract_prosody_many
from analysis.features.prosody import batch
from test_prosody import SR, glottal_voice


def _voice(seconds: float, f0: float, seed: int) -> np.ndarray:
    t = np.arange(int(seconds * SR)) / SR
    on = (t % 2.0) < 1.4  # 1.4 s utterances, 0.6 s pauses
    return glottal_voice(np.where(on, f0 + 15 * np.sin(2 * np.pi * 0.7 * t), 0.0), seed=seed)


@pytest.fixture(scope="module")
def wavs(tmp_path_factory):
    root = tmp_path_factory.mktemp("batch")
    paths = []
    for i, (sec, f0) in enumerate([(6.0, 120.0), (4.0, 210.0), (5.0, 160.0)]):
        p = root / f"rec{i}.wav"
        wavfile.write(p, SR, (_voice(sec, f0, i) * 32767).astype(np.int16))
        paths.append(p)
    return paths


def _same(a, b):
    assert np.array_equal(a.features, b.features)
    assert np.array_equal(a.active, b.active)
    assert np.array_equal(a.pitch_hz, b.pitch_hz, equal_nan=True)
    assert a.params == b.params


@pytest.mark.parametrize("threads", [1, 3], ids=["forked", "spawned"])
def test_processes_give_the_loop_s_numbers_in_order(wavs, monkeypatch, threads):
    """Forked workers (no other Python thread) and spawned ones (other threads: a kernel)."""
    started = []
    real = batch.multiprocessing.get_context
    monkeypatch.setattr(batch.threading, "active_count", lambda: threads)
    monkeypatch.setattr(batch.multiprocessing, "get_context",
                        lambda method: started.append(method) or real(method))
    loop = [extract_prosody(p, rng=np.random.default_rng([3, i])) for i, p in enumerate(wavs)]
    many = extract_prosody_many(wavs, [np.random.default_rng([3, i]) for i in range(len(wavs))],
                                n_jobs=2)
    assert len(many) == len(loop)
    for a, b in zip(loop, many):
        _same(a, b)
    # the recordings differ (so the order is checked): their pitch medians follow the planted f0
    med = [np.nanmedian(pf.pitch_hz) for pf in many]
    assert med[0] < med[2] < med[1]
    assert started == ["fork" if threads == 1 else "spawn"]
    one = extract_prosody_many(wavs, [np.random.default_rng([3, i]) for i in range(len(wavs))],
                               n_jobs=1)
    for a, b in zip(loop, one):
        _same(a, b)


def test_parameters_reach_the_workers(wavs):
    many = extract_prosody_many(wavs[:2], n_jobs=2, pitch_floor=90.0, pitch_ceiling=300.0,
                                pitch_unit="semitones")
    loop = [extract_prosody(p, pitch_floor=90.0, pitch_ceiling=300.0, pitch_unit="semitones")
            for p in wavs[:2]]
    for a, b in zip(loop, many):
        _same(a, b)
        assert b.params["pitch_floor"] == 90.0 and b.params["pitch_unit"] == "semitones"


def test_a_worker_s_warning_and_error_reach_the_caller(wavs, tmp_path):
    clipped = tmp_path / "clipped.wav"
    x = np.clip(4 * _voice(3.0, 130.0, 9), -1, 1)
    wavfile.write(clipped, SR, np.clip(np.round(x * 32768), -32768, 32767).astype(np.int16))
    with pytest.warns(AnalysisWarning, match="clipped"):
        extract_prosody_many([wavs[0], clipped], n_jobs=2)
    missing = tmp_path / "nope.wav"
    with pytest.raises(AudioError, match="nope.wav"):
        extract_prosody_many([wavs[0], missing, wavs[1]], n_jobs=2)


def test_bad_arguments_are_refused(wavs):
    with pytest.raises(FeatureError, match="one rng per recording"):
        extract_prosody_many(wavs, [np.random.default_rng(0)])
    with pytest.raises(FeatureError, match="n_jobs"):
        extract_prosody_many(wavs, n_jobs=0)


def test_short_corpora_stay_in_this_process(wavs, monkeypatch):
    """Below PARALLEL_MIN_AUDIO_S of audio no pool is started (its start would cost more)."""
    assert sum(wavfile.read(p)[1].size / SR for p in wavs) < PARALLEL_MIN_AUDIO_S

    def no_pool(*a, **k):
        raise AssertionError("a process pool was started for 15 s of audio")

    monkeypatch.setattr(batch, "ProcessPoolExecutor", no_pool)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = extract_prosody_many(wavs)
    assert len(out) == len(wavs)
    monkeypatch.setattr(batch, "PARALLEL_MIN_AUDIO_S", 10.0)  # 15 s is now "long"
    monkeypatch.setattr(batch, "available_cpus", lambda: 2)
    with pytest.raises(AssertionError, match="process pool"):
        extract_prosody_many(wavs)
    with pytest.raises(AssertionError, match="process pool"):  # arrays: their size and rate
        extract_prosody_many([wavfile.read(p)[1] for p in wavs], sr=SR)
