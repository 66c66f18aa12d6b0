"""Tracking validated on the demo speaker's rendered stereo video (issue 13).

Planted truth: the demo recording's pose csv; the frames come from analysis.render (a
different head and renderer from the ray-cast scene of test_tracking.py).
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from analysis.core.errors import ManifestError, ParameterError, PoseError
from analysis.corpus.io import read_pose_csv
from analysis.corpus.manifest import load_manifest
from analysis.demo import (
    SMOKE_DURATION_S,
    build_demo_corpus,
    build_demo_stereo,
    resolve_manifest,
    stereo_cameras,
    write_video,
)
from analysis.features.gesture import relative_to_reference
from analysis.features.tracking import StereoCalibration, track_head

WINDOW = 75  # frames (2.5 s) of the smoke test recording, the stretch with most motion


@pytest.fixture(scope="module")
def smoke_corpus(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ANALYSIS_DATA_DIR", str(tmp_path_factory.mktemp("data")))
        yield build_demo_corpus(0, SMOKE_DURATION_S)


def _accuracy(est, truth):
    mae = np.abs(est - truth).mean(axis=0)
    corr = np.array([np.corrcoef(est[:, j], truth[:, j])[0, 1] for j in range(3)])
    return mae, corr


def test_tracker_on_rendered_demo_clip(smoke_corpus):
    from analysis.render import render_frames
    truth, fps, _ = read_pose_csv(smoke_corpus.parent / "pose" / "story4.csv")
    start = max(range(0, len(truth) - WINDOW, 15),
                key=lambda s: np.ptp(truth[s:s + WINDOW], axis=0).min())
    clip = truth[start:start + WINDOW]
    left_cam, right_cam = stereo_cameras((320, 240))
    left = render_frames(clip, camera=left_cam)
    right = render_frames(clip, camera=right_cam)
    cal = StereoCalibration(left_cam.fx, left_cam.fy, left_cam.cx, left_cam.cy, 0.08)
    tr = track_head(left, right, cal, rng=np.random.default_rng(1))   # Haar finds the face
    mae, corr = _accuracy(tr.angles, relative_to_reference(clip, 0))
    assert np.all(mae < 1.5) and np.all(corr > 0.95), (mae, corr)
    assert tr.valid.mean() > 0.95


@pytest.mark.slow
def test_demo_stereo_manifest_whole_smoke_clip(smoke_corpus):
    """The issue's check: a whole smoke clip (10 s, 640×480) through the stereo manifest."""
    m = build_demo_stereo(0, SMOKE_DURATION_S, recordings=["story4"])
    assert build_demo_stereo(0, SMOKE_DURATION_S, recordings=["story4"]) == m   # cached
    rec = load_manifest(m)["story4"]
    assert rec.pose_format == "stereo-video" and rec.pose_n_frames == 300
    angles, fps = rec.load_pose()
    truth, _, _ = read_pose_csv(smoke_corpus.parent / "pose" / "story4.csv")
    mae, corr = _accuracy(angles, relative_to_reference(truth, 0))
    assert fps == 30.0 and np.all(mae < 1.5) and np.all(corr > 0.95), (mae, corr)


def test_gesture_source_parameter():
    with pytest.raises(ParameterError, match="gesture_source='mocap'.*'csv'.*'video'"):
        resolve_manifest("demo", gesture_source="mocap")
    with pytest.raises(ParameterError, match="recordings=.*story1"):
        build_demo_stereo(0, SMOKE_DURATION_S, recordings=["synth1"])


def test_stereo_video_manifest_bad_input(smoke_corpus, tmp_path):
    frames = np.random.default_rng(0).integers(0, 255, (6, 48, 64, 3), dtype=np.uint8)
    write_video(tmp_path / "l.mkv", frames, 30.0)
    write_video(tmp_path / "r.mkv", frames[:5], 30.0)
    (tmp_path / "cal.yaml").write_text("fx: 100\nfy: 100\ncx: 32\ncy: 24\nbaseline: 0.1\n")
    audio = smoke_corpus.parent / "audio" / "story4.wav"

    def manifest(pose):
        recs = [{"id": "a", "split": "train", "audio": str(audio), "pose": pose},
                {"id": "b", "split": "test", "audio": str(audio),
                 "pose": str(smoke_corpus.parent / "pose" / "story4.csv")}]
        p = tmp_path / "m.yaml"
        p.write_text(yaml.safe_dump({"name": "s", "license": "CC0", "recordings": recs}))
        return p

    pose = {"format": "stereo-video", "left": "l.mkv", "right": "r.mkv",
            "calibration": "cal.yaml"}
    with pytest.raises(ManifestError, match=r"l\.mkv and .*r\.mkv differ in length \(6 vs 5"):
        load_manifest(manifest(pose))
    with pytest.raises(ManifestError, match=r"needs `calibration:`"):
        load_manifest(manifest({k: v for k, v in pose.items() if k != "calibration"}))
    (tmp_path / "cal.yaml").write_text("fx: -1\nfy: 100\ncx: 32\ncy: 24\nbaseline: 0.1\n")
    with pytest.raises(ManifestError, match=r"cal\.yaml.*focal length fx=-1.0 must be positive"):
        load_manifest(manifest(dict(pose, right="l.mkv")))


def test_stereo_video_needs_a_registered_tracker(tmp_path, monkeypatch):
    """The corpus's stereo-video format borrows the tracker from above; without it, a clear
    error names the import (analysis.demo imports it, so it is registered here)."""
    from analysis.corpus import formats
    from analysis.corpus.formats import stereo
    from analysis.features import stereo_format

    assert formats.stereo_tracker() is stereo_format.STEREO_TRACKER
    assert stereo_format.STEREO_TRACKER.track is track_head
    frames = np.random.default_rng(0).integers(0, 255, (4, 48, 64, 3), dtype=np.uint8)
    write_video(tmp_path / "l.mkv", frames, 30.0)
    (tmp_path / "cal.yaml").write_text("fx: 100\nfy: 100\ncx: 32\ncy: 24\nbaseline: 0.1\n")
    monkeypatch.setattr(stereo, "_TRACKER", None)
    with pytest.raises(PoseError, match=r"no stereo tracker is registered.*"
                                        r"import analysis\.features\.stereo_format"):
        formats.read_pose(tmp_path / "l.mkv", "stereo-video", right=str(tmp_path / "l.mkv"),
                          calibration=str(tmp_path / "cal.yaml"))
