"""The pose frame rate is read from the pose files, never assumed to be the paper's 30 fps
(issue 8, item 8): a 25 fps corpus is trained, labelled and bundled at 25 fps."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from analysis import models
from analysis.demo import build_demo_corpus
from analysis.corpus.io import read_pose_csv, write_pose_csv
from analysis.corpus.manifest import load_manifest
from analysis.core.errors import ModelError
from analysis.features.prosody import extract_prosody
from analysis.hmm.parallel import ParallelHMM
from analysis.workflow.notebook_runner import execute_notebook

FPS = 25.0


def _resample_pose(src, dst, fps):
    """The demo's 30 fps pose, linearly interpolated onto k / fps (a 25 fps recording)."""
    angles, fps0, times = read_pose_csv(src)
    t = np.arange(int(np.floor(times[-1] * fps)) + 1) / fps
    new = np.stack([np.interp(t, times, angles[:, j]) for j in range(3)], axis=1)
    write_pose_csv(dst, new, fps)


@pytest.fixture(scope="module")
def corpus25(tmp_path_factory):
    """The smoke demo (2 train + 1 test, 10 s) with its pose files rewritten at 25 fps."""
    root = tmp_path_factory.mktemp("fps25")
    manifest = build_demo_corpus(seed=1, duration_s=10.0, n_train=2, n_test=1, root=root / "demo")
    doc = yaml.safe_load(manifest.read_text())
    for rec in doc["recordings"]:
        rec["audio"] = str(manifest.parent / rec["audio"]["path"])
        rec.pop("labels", None)
        if rec.get("pose"):
            dst = root / "pose25" / f"{rec['id']}.csv"
            _resample_pose(manifest.parent / rec["pose"]["path"], dst, FPS)
            rec["pose"] = {"path": str(dst), "format": "csv"}
    out = root / "manifest25.yaml"
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return load_manifest(out)


def test_gesture_rate_is_read_from_the_pose_files(corpus25):
    posed = corpus25.train + corpus25.test
    assert models.gesture_rate(posed) == FPS


def test_gesture_rate_refuses_mixed_rates(corpus25, tmp_path):
    a, b = corpus25.train[:2]
    b.pose_fps = 30.0
    try:
        with pytest.raises(ModelError, match=r"different frame rates.*25 fps.*30 fps.*resample"):
            models.gesture_rate([a, b])
    finally:
        b.pose_fps = FPS


def test_train_gesture_model_needs_one_rate(rng):
    angles = [rng.standard_normal((60, 3)).cumsum(0) for _ in range(2)]
    with pytest.raises(TypeError):
        models.train_gesture_model(angles, n_branches=2, n_states=3)  # fps is required
    with pytest.raises(ModelError, match="different frame rates"):
        models.train_gesture_model(angles, fps=[25.0, 30.0], n_branches=2, n_states=3)
    with pytest.raises(ModelError, match="2 recordings"):
        models.train_gesture_model(angles, fps=[25.0], n_branches=2, n_states=3)
    m = models.train_gesture_model(angles, fps=[25.0, 25.0], n_branches=2, n_states=3,
                                   n_init=1, max_iter=2)
    assert m.fps_ == 25.0
    with pytest.raises(ModelError, match="trained at 25 fps"):
        models.ModelBundle(m, m, m, fps=30.0)
    with pytest.raises(ModelError, match="needs fps"):
        models.ModelBundle(m, m, m)


def test_prosody_labels_need_the_rate():
    with pytest.raises(TypeError):
        models.prosody_labels_at_gesture_rate(None, np.zeros((10, 3)), 3)


def test_notebook_02_labels_a_25_fps_corpus_at_25_fps(corpus25, tmp_path):
    """ℓ^p of every recording equals Λ_p's 100 Hz labels read at k / 25 s (brute force: 100 Hz
    frame 4k), not at k / 30 s as when 30 fps was assumed."""
    run_dir = tmp_path / "run"
    feats = {}
    for i, rec in enumerate(corpus25.recordings):
        pf = extract_prosody(rec.audio_path, rng=np.random.default_rng([1, i]))
        pf.save_npz(run_dir / "features" / f"prosody_{rec.id}.npz")
        feats[rec.id] = pf.features
    execute_notebook("02_stage1_patterns", tmp_path / "nb",
                     {"manifest": str(corpus25.path), "run_dir": str(run_dir), "seed": 0,
                      "smoke": True, "n_init": 1, "max_iter": 3, "gesture_states": 5},
                     progress_bar=False, figures=False)  # the labels only: no drawing
    lambda_p = ParallelHMM.load(run_dir / "models" / "lambda_p")
    for rec in corpus25.train + corpus25.test:
        with np.load(run_dir / "labels" / f"{rec.id}.npz") as z:
            got = z["prosody"]
        n = rec.pose_n_frames
        assert got.shape == (n,)
        lab100 = lambda_p.branch_labels(feats[rec.id])
        expect = lab100[np.minimum(4 * np.arange(n), lab100.size - 1)]
        np.testing.assert_array_equal(got, expect)
    assert json.loads((run_dir / "stage1_summary.json").read_text())["fps"] == FPS
