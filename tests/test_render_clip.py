"""A bounded render (issue 23): ``to_video(..., max_s=)`` writes only the first ``max_s``
seconds of a long motion and its speech, and notebook 04's ``clip_s`` passes it on, so that a
15-min test recording costs a clip rather than ~27 000 frames."""

from __future__ import annotations

import json
import shutil
import wave

import numpy as np
import pytest
import yaml

from analysis.core.errors import RenderError
from analysis.core.layout import RunLayout
from analysis.render import probe_video, to_video

SIZE = (64, 48)


def _wav(path, seconds, sr=16000):
    x = 0.1 * np.sin(2 * np.pi * 200 * np.arange(int(round(sr * seconds))) / sr) * 32767
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(sr)
        w.writeframes(x.astype(np.int16).tobytes())
    return path


def test_max_s_cuts_motion_and_speech_to_the_clip(tmp_path):
    t = np.arange(90) / 30  # 3 s
    motion = np.stack([8 * np.sin(2 * np.pi * t), 20 * np.sin(np.pi * t), 0 * t], axis=1)
    wav = _wav(tmp_path / "speech.wav", 3.0)
    clip = probe_video(to_video(motion, tmp_path / "c.mp4", audio=wav, size=SIZE, max_s=1.0,
                                side_by_side=-motion))
    assert clip["n_frames"] == 30 and clip["has_audio"]
    assert abs(clip["audio_duration"] - 1.0) <= 1 / 30 + 0.03
    whole = probe_video(to_video(motion, tmp_path / "w.mp4", audio=wav, size=SIZE))
    assert whole["n_frames"] == 90 and abs(whole["audio_duration"] - 3.0) <= 1 / 30 + 0.03
    longer = probe_video(to_video(motion, tmp_path / "l.mp4", size=SIZE, max_s=60.0))
    assert longer["n_frames"] == 90  # a limit beyond the motion changes nothing
    # the length check still compares the whole motion with the whole audio
    with pytest.raises(RenderError, match="lasts 2.000 s"):
        to_video(motion, tmp_path / "x.mp4", audio=_wav(tmp_path / "s2.wav", 2.0), size=SIZE,
                 max_s=1.0)
    for bad in (0.0, -1.0, float("nan"), 0.01):
        with pytest.raises(RenderError, match="max_s"):
            to_video(motion, tmp_path / "y.mp4", size=SIZE, max_s=bad)


def test_notebook_04_renders_clip_s_of_each_test_recording(demo_run, tmp_path):
    """``clip_s=2`` on a copy of the shared smoke run (10 s test story): a 2 s mp4 with 2 s of
    speech; the csv motion and the summary still cover the whole recording."""
    from analysis.workflow.notebook_runner import execute_notebook

    run = tmp_path / "run"
    shutil.copytree(demo_run["run"], run)
    files = RunLayout(run)
    files.video("story4").unlink()
    manifest = yaml.safe_load(files.params.read_text())["manifest"]  # the shared corpus
    execute_notebook("04_synthesis", tmp_path, {"run_dir": str(run), "manifest": manifest,
                                                "smoke": True, "clip_s": 2.0},
                     progress_bar=False)
    info = probe_video(files.video("story4"))
    assert info["n_frames"] == 60 and abs(info["audio_duration"] - 2.0) <= 1 / 30 + 0.03
    summary = json.loads(files.synthesis_summary.read_text())
    assert summary["story4"]["n_frames"] >= 290
