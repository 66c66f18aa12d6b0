"""``train_minutes``: the first N minutes of the training split (analysis.corpus.excerpt)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.corpus import load_manifest
from analysis.demo import resolve_manifest
from analysis.corpus.excerpt import RecordingExcerpt, crop_stream, first_minutes, train_seconds
from analysis.core.errors import ParameterError


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    """The smoke demo corpus: story1-3 train (10 s = 300 frames at 30 fps each), story4 test."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ANALYSIS_DATA_DIR", str(tmp_path_factory.mktemp("excerpt") / "data"))
        return load_manifest(resolve_manifest("demo", seed=0, smoke=True))


@pytest.mark.parametrize("minutes, frames", [
    (0.25, {"story1": 300, "story2": 150}),           # 15 s: one whole, half of the next
    (0.1, {"story1": 180}),                           # 6 s
    (0.5, {"story1": 300, "story2": 300, "story3": 300}),
    (0.3 + 1 / 1800, {"story1": 300, "story2": 241}),  # 18 s + 1 frame (1/30 s)
])
def test_exact_frame_counts(corpus, minutes, frames):
    cut = first_minutes(corpus, minutes)
    assert {r.id: r.pose_n_frames for r in cut.train} == frames
    assert sum(frames.values()) == round(minutes * 60 * 30)
    for r in cut.train:
        angles, fps = r.load_pose()
        full, _ = corpus[r.id].load_pose()
        assert angles.shape == (frames[r.id], 3) and fps == 30.0
        np.testing.assert_array_equal(angles, full[: frames[r.id]])
    assert [r.id for r in cut.test] == ["story4"] and cut.test[0] is corpus.test[0]
    assert [r.id for r in cut.synth] == ["synth1"]
    assert train_seconds(cut) == {k: v / 30.0 for k, v in frames.items()}


def test_other_streams_end_at_the_same_instant(corpus):
    r = first_minutes(corpus, 0.25)["story2"]  # 150 frames = 5 s
    assert isinstance(r, RecordingExcerpt) and r.duration == 5.0
    audio, sr = r.load_audio()
    assert audio.shape == (5 * 16000,)
    np.testing.assert_array_equal(audio, corpus["story2"].load_audio()[0][: 5 * 16000])
    full, lab = corpus["story2"].load_labels(), r.load_labels()
    for key in ("gesture", "prosody", "joint"):
        np.testing.assert_array_equal(lab[key], full[key][:150])
    np.testing.assert_array_equal(lab["f0_hz"], full["f0_hz"][:500])
    seg = lab["segments"]
    assert seg[-1, 1] == 150 and seg[0, 0] == 0 and np.all(seg[1:, 0] == seg[:-1, 1])
    feats = np.arange(1000 * 3).reshape(1000, 3)  # a 100 Hz stream of the full 10 s
    np.testing.assert_array_equal(crop_stream(r, feats, 100.0), feats[:500])
    assert crop_stream(corpus["story4"], feats, 100.0) is not None
    assert len(crop_stream(corpus["story4"], feats, 100.0)) == 1000


def test_zero_keeps_everything(corpus):
    assert first_minutes(corpus, 0) is corpus and first_minutes(corpus, None) is corpus


@pytest.mark.parametrize("bad", [0.6, 30])
def test_more_than_the_split_is_an_error(corpus, bad):
    with pytest.raises(ParameterError, match=r"train_minutes=.*exceeds the training split.*0\.5"):
        first_minutes(corpus, bad)


@pytest.mark.parametrize("bad", [-1, float("nan"), "2", True])
def test_bad_values(corpus, bad):
    with pytest.raises(ParameterError, match="train_minutes"):
        first_minutes(corpus, bad)
