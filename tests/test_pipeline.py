"""The main job end to end: ``python -m analysis run`` on the smoke-size demo corpus, then
``python -m analysis synthesize`` with its models; schema, reproducibility and bad input."""

from __future__ import annotations

import json
import wave

import numpy as np
import pytest
import yaml

from analysis.__main__ import main
from analysis.core.layout import RunLayout
from analysis.corpus.io import read_pose_csv
from analysis.corpus.manifest import load_manifest
from analysis.evaluation.registry import SYSTEMS
from analysis.evaluation.table1 import METRICS
from analysis.corpus.bvh import read_bvh


@pytest.fixture(scope="module")
def smoke_runs(tmp_path_factory, demo_run):
    """``runs/a``: the session's shared smoke demo run of the whole chain (tests/conftest.py;
    never written here); ``data``: its demo corpus. The same-seed byte-identity check of
    ``metrics.json`` is in tests/test_sweep.py: a sweep cell with this run's parameters, run by
    another path, gives it byte for byte."""
    root = tmp_path_factory.mktemp("pipeline")
    (root / "runs").mkdir()
    (root / "runs" / "a").symlink_to(demo_run["run"], target_is_directory=True)
    (root / "data").symlink_to(demo_run["data"], target_is_directory=True)
    return root


def test_metrics_schema(smoke_runs):
    m = json.loads(RunLayout(smoke_runs / "runs" / "a").metrics.read_text())
    assert m["corpus"].startswith("demo") and m["seed"] == 0 and m["n_draws"] == 10
    assert m["test"] == ["story4"]
    # notebook 05's systems, then notebook 05b's step-iii variants and the neural baseline,
    # each with its shifted control
    assert set(m["systems"]) == set(SYSTEMS) | {f"{v}{x}" for v in ("joint_hmm_lag",
        "prosody_classifier", "prosody_regression", "neural") for x in ("", "_shifted")}
    for system in SYSTEMS:
        assert set(m["systems"][system]) == set(METRICS)
        for metric in METRICS:
            entry = m["systems"][system][metric]
            assert set(entry) == {"mean", "std"} and np.isfinite(entry["mean"])
    # computed values reach the table (not constants the code always prints)
    table = RunLayout(smoke_runs / "runs" / "a").table1.read_text()
    for system in ("joint_hmm", "shifted_prosody", "mean_pose"):
        assert f"{m['systems'][system]['euclidean']['mean']:.3f} ± " in table
    d = m["differences"]["shifted_prosody"]["euclidean"]
    assert f"{d['mean']:+.3f} [{d['ci_low']:+.3f}, {d['ci_high']:+.3f}]" in table
    # the differences: joint_hmm − every other system, V − V_shifted
    assert set(m["differences"]) == set(SYSTEMS) - {"joint_hmm"}
    assert set(m["differences_vs_shifted"]) == {"joint_hmm", "iohmm", "joint_hmm_lag",
                                                "prosody_classifier", "prosody_regression",
                                                "neural"}
    for block in (m["differences"], m["differences_vs_shifted"]):
        for row in block.values():
            for e in row.values():
                assert e["ci_low"] <= e["ci_high"] and 0 < e["p_value"] <= 1
    # joint_hmm − mean_pose = the difference of the two systems' Table 1 means
    dm = m["differences"]["mean_pose"]["euclidean"]["mean"]
    assert dm == pytest.approx(m["systems"]["joint_hmm"]["euclidean"]["mean"]
                               - m["systems"]["mean_pose"]["euclidean"]["mean"])
    # the coupling diagnostic of notebook 03
    c = m["coupling"]["labels"]
    assert set(c["per_recording"]) == {"story1", "story2", "story3"}
    for r in (*c["per_recording"].values(), c["pooled"]):
        assert len(r["null"]) == 500 and 0 < r["p_value"] <= 1
        assert r["mi"] <= min(r["entropy_gesture"], r["entropy_prosody"]) + 1e-9
    assert m["folds"] == 0 and len(m["per_fold"]) == 1


def test_run_directory_contents(smoke_runs):
    run = smoke_runs / "runs" / "a"
    for nb in ("00_corpus", "01_prosody_features", "02_stage1_patterns", "03_stage2_joint",
               "04_synthesis", "05_evaluation", "05b_beyond"):
        assert RunLayout(run).notebook(nb).is_file()
    files = RunLayout(run)
    for f in (files.params, files.environment, files.bundle, files.figure("evaluation_systems.png"),
              files.synthesis_csv("story4"), files.synthesis_bvh("synth1")):
        assert f.is_file(), f
    # finished means finished: the completion record names the whole chain and is written last
    record = json.loads(files.complete.read_text())
    assert record["notebooks"] == ["00_corpus", "01_prosody_features", "02_stage1_patterns",
                                   "03_stage2_joint", "04_synthesis", "05_evaluation", "05b_beyond"]
    last = max((p for p in run.rglob("*") if p.is_file()), key=lambda p: p.stat().st_mtime_ns)
    assert last.name in (files.complete.name, files.outputs.name)
    assert files.complete.stat().st_mtime_ns >= files.beyond.stat().st_mtime_ns
    # the executed notebooks' links to the exercise answers resolve from runs/<run>/notebooks/
    import re

    for nb in record["notebooks"]:
        text = files.notebook(nb).read_text()
        links = re.findall(r"\]\(([^)#\s]*solutions/[^)#\s]+)\)", text)
        assert links, nb
        for link in links:
            assert (files.notebooks_dir / link).resolve().is_file(), (nb, link)


def test_notebook_05b_adds_the_variants_with_their_shifted_controls(smoke_runs):
    run = smoke_runs / "runs" / "a"
    m = json.loads(RunLayout(run).metrics.read_text())
    beyond = json.loads(RunLayout(run).beyond.read_text())
    for v in ("joint_hmm_lag", "prosody_classifier", "prosody_regression"):
        assert {v, f"{v}_shifted"} <= set(m["systems"])
        e = m["differences_vs_shifted"][v]["euclidean"]
        # V − V_shifted is the difference of the two systems' Table 1 means
        assert e["mean"] == pytest.approx(m["systems"][v]["euclidean"]["mean"]
                                          - m["systems"][f"{v}_shifted"]["euclidean"]["mean"])
        assert e["ci_low"] <= e["ci_high"]
        assert beyond["beats_its_shifted_control"][v] == (
            e["ci_high"] < 0 or m["differences_vs_shifted"][v]["mahalanobis"]["ci_high"] < 0)
    assert (RunLayout(run).step3_dir / "step3.json").is_file()
    assert m["beyond"]["lag_frames"] == beyond["lag_frames"]
    assert "prosody_classifier_shifted" in RunLayout(run).table1_beyond.read_text()


def test_smoke_demo_recovers_planted_gestures(smoke_runs):
    """Smoke size (3 × 10 s of training speech): a looser bound than the 60 s demo's ≥ 0.9
    (see tests/test_demo_acceptance.py, marked slow)."""
    m = json.loads(RunLayout(smoke_runs / "runs" / "a").metrics.read_text())
    agreement = m["stage1_planted_gesture_agreement"]
    assert np.mean([agreement[k] for k in ("story1", "story2", "story3")]) >= 0.8
    s = m["systems"]
    assert s["oracle_labels"]["euclidean"]["mean"] < s["random_labels"]["euclidean"]["mean"]


def test_synthesize_cli_round_trip(smoke_runs, tmp_path):
    run = smoke_runs / "runs" / "a"
    audio = next((smoke_runs / "data").rglob("synth1.wav"))
    out, bvh = tmp_path / "motion.csv", tmp_path / "motion.bvh"
    assert main(["synthesize", "--models", str(RunLayout(run).models_dir), "--audio", str(audio),
                 "--out", str(out), "--bvh", str(bvh), "--seed", "3"]) == 0
    angles, fps, _ = read_pose_csv(out)
    with wave.open(str(audio)) as w:
        duration = w.getnframes() / w.getframerate()
    assert fps == pytest.approx(30.0) and abs(angles.shape[0] - int(duration * 30)) <= 1
    # the csv is a valid pose file of the manifests: it loads back through the corpus loader
    manifest = tmp_path / "synth.yaml"
    manifest.write_text(yaml.safe_dump({
        "name": "round-trip", "license": "CC0", "recordings": [
            {"id": "a", "split": "train", "audio": str(audio), "pose": str(out)},
            # a test recording must not reuse the train recording's files (issue 8)
            {"id": "b", "split": "test",
             "audio": str(next((smoke_runs / "data").rglob("story4.wav"))),
             "pose": str(next((smoke_runs / "data").rglob("story4.csv")))}]}))
    loaded, loaded_fps = load_manifest(manifest)["a"].load_pose()
    np.testing.assert_allclose(loaded, angles)
    assert loaded_fps == pytest.approx(30.0)
    b_angles, b_fps = read_bvh(bvh)
    assert b_angles.shape[0] == angles.shape[0] and b_fps == pytest.approx(30.0)
    # the output exists now: a second call refuses to overwrite it
    before = out.read_bytes()
    assert main(["synthesize", "--models", str(RunLayout(run).models_dir), "--audio", str(audio),
                 "--out", str(out)]) == 2
    assert out.read_bytes() == before


def test_synthesize_bad_input(smoke_runs, tmp_path, capsys):
    run = smoke_runs / "runs" / "a"
    audio = next((smoke_runs / "data").rglob("synth1.wav"))
    assert main(["synthesize", "--models", str(tmp_path / "missing"), "--audio", str(audio),
                 "--out", str(tmp_path / "m.csv")]) == 2
    assert "does not exist" in capsys.readouterr().err
    silent = tmp_path / "silent.wav"
    with wave.open(str(silent), "wb") as w:
        w.setnchannels(1), w.setsampwidth(2), w.setframerate(16000)
        w.writeframes(np.zeros(16000 * 3, dtype=np.int16).tobytes())
    assert main(["synthesize", "--models", str(RunLayout(run).models_dir), "--audio", str(silent),
                 "--out", str(tmp_path / "m.csv")]) == 2
    err = capsys.readouterr().err
    assert "no active speech" in err and "silent.wav" in err
    assert not (tmp_path / "m.csv").exists()


def test_run_refuses_existing_and_unknown_parameters(smoke_runs, capsys):
    run = smoke_runs / "runs" / "a"
    before = RunLayout(run).metrics.read_bytes()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ANALYSIS_DATA_DIR", str(smoke_runs / "data"))
        assert main(["run", "--manifest", "demo", "--out", str(run), "--smoke", "--no-progress"]) == 2
        assert "already exists" in capsys.readouterr().err
        assert main(["run", "--manifest", "demo", "--out", str(smoke_runs / "runs" / "c"),
                     "--smoke", "--set", "n_statez=3"]) == 2
        err = capsys.readouterr().err
        assert "n_statez" in err and "gesture_states" in err
        assert main(["run", "--manifest", "demo", "--out", str(smoke_runs / "runs" / "c"),
                     "--smoke", "--set", "gesture_states=many"]) == 2
        assert "expected int" in capsys.readouterr().err
    assert RunLayout(run).metrics.read_bytes() == before
    assert not (smoke_runs / "runs" / "c").exists()


def test_run_missing_manifest(tmp_path, capsys):
    assert main(["run", "--manifest", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "r")]) == 2
    assert "nope.yaml" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_failed_notebook_stops_the_run_and_keeps_it(smoke_runs, capsys):
    """Λ_g with 400 states per branch cannot be fitted on 3 × 10 s: notebook 02 fails."""
    out = smoke_runs / "runs" / "failing"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ANALYSIS_DATA_DIR", str(smoke_runs / "data"))
        code = main(["run", "--manifest", "demo", "--out", str(out), "--smoke", "--no-progress",
                     "--no-figures", "--set", "gesture_states=400"])
    err = capsys.readouterr().err
    assert code == 2
    assert "02_stage1_patterns" in err and "ModelError" in err and "kept at" in err
    partial = RunLayout(out).notebook("02_stage1_patterns")
    assert partial.is_file() and not RunLayout(out).notebook("03_stage2_joint").exists()
    assert RunLayout(out).features_dir.is_dir()  # the notebooks before the failure wrote their results
    # an unfinished run: no completion record, and running into it again says so and how to go on
    assert not RunLayout(out).complete.exists()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ANALYSIS_DATA_DIR", str(smoke_runs / "data"))
        assert main(["run", "--manifest", "demo", "--out", str(out), "--smoke", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "holds an unfinished run" in err and "--force" in err and "--archive-existing" in err
    assert "02_stage1_patterns" in err  # the notebooks that ran there are named


def test_notebook_05_leave_one_out(smoke_runs, tmp_path):
    """folds=-1 on the smoke corpus: every recording with pose is held out once, by a fold whose
    models never saw it; per-fold rows in metrics.json, Table 1 pooled over the folds."""
    import shutil

    from analysis.workflow.notebook_runner import execute_notebook

    run = tmp_path / "loo"
    shutil.copytree(smoke_runs / "runs" / "a", run)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ANALYSIS_DATA_DIR", str(smoke_runs / "data"))
        execute_notebook("05_evaluation", RunLayout(run).notebooks_dir,
                         {"manifest": "demo", "run_dir": str(run), "seed": 0, "smoke": True,
                          "folds": -1, "n_draws": 2, "n_boot": 200}, progress_bar=False,
                         figures=False)  # the folds' numbers only
    m = json.loads(RunLayout(run).metrics.read_text())
    ids = {"story1", "story2", "story3", "story4"}
    assert m["folds"] == -1 and sorted(m["test"]) == sorted(ids)
    assert [len(f["test"]) for f in m["per_fold"]] == [1, 1, 1, 1]
    for f in m["per_fold"]:
        assert set(f["train"]) == ids - set(f["test"])
    # the pooled mean_pose ε_e is the mean of the folds' (equal-length recordings)
    per = [f["systems"]["mean_pose"]["euclidean"]["mean"] for f in m["per_fold"]]
    assert m["systems"]["mean_pose"]["euclidean"]["mean"] == pytest.approx(np.mean(per))
    # each fold has its own mean pose: the folds' mean_pose errors differ
    assert len({round(v, 9) for v in per}) == 4


def test_synthesize_cli_writes_mp4_with_the_speech(smoke_runs, tmp_path):
    from analysis.render import probe_video

    run = smoke_runs / "runs" / "a"
    audio = next((smoke_runs / "data").rglob("synth1.wav"))
    out, mp4 = tmp_path / "motion.csv", tmp_path / "motion.mp4"
    assert main(["synthesize", "--models", str(RunLayout(run).models_dir), "--audio", str(audio),
                 "--out", str(out), "--mp4", str(mp4), "--seed", "3"]) == 0
    angles, fps, _ = read_pose_csv(out)
    info = probe_video(mp4)
    with wave.open(str(audio)) as w:
        duration = w.getnframes() / w.getframerate()
    assert info["has_audio"] and abs(info["audio_duration"] - duration) <= 1 / 30 + 0.03
    assert abs(info["n_frames"] - angles.shape[0]) <= 1 and info["fps"] == 30.0


def test_every_saved_figure_is_displayed(smoke_runs):
    """Each notebook cell that saves a figure shows it too: the executed notebooks of a run
    hold an image wherever a PNG was written (issue 10: 14 were saved and none shown)."""
    import nbformat

    run = smoke_runs / "runs" / "a"
    n_images = 0
    for path in sorted(RunLayout(run).notebooks_dir.glob("*.ipynb")):
        for c in nbformat.read(path, 4).cells:
            if c.cell_type != "code":
                continue
            saves = c.source.count(".savefig(") + c.source.count("save_figure(")
            images = sum("image/png" in o.get("data", {}) for o in c.get("outputs", []))
            assert images >= saves, f"{path.name}: a cell saves {saves} figure(s) and shows " \
                                    f"{images}:\n{c.source[:300]}"
            n_images += images
    assert n_images >= len(list(RunLayout(run).figures_dir.glob("*.png"))) >= 19


def test_run_writes_side_by_side_videos_with_the_speech(smoke_runs):
    from analysis.render import probe_video

    run = smoke_runs / "runs" / "a"
    videos = sorted(RunLayout(run).videos_dir.glob("*.mp4"))
    assert [v.name for v in videos] == ["story4.mp4"]
    audio = next((smoke_runs / "data").rglob("story4.wav"))
    with wave.open(str(audio)) as w:
        duration = w.getnframes() / w.getframerate()
    info = probe_video(videos[0])
    assert info["has_audio"] and abs(info["audio_duration"] - duration) <= 1 / 30 + 0.03
    assert abs(info["n_frames"] - 30 * duration) <= 1 and info["width"] == 2 * info["height"] * 4 / 3


def test_synthesize_cli_reports_each_step_and_names_its_own_arguments(smoke_runs, tmp_path,
                                                                       capsys):
    """Progress per step (features, labels, motion), then the last line; a missing --audio is
    named as the argument it is (synthesize takes no manifest)."""
    run = smoke_runs / "runs" / "a"
    audio = next((smoke_runs / "data").rglob("synth1.wav"))
    models = str(RunLayout(run).models_dir)
    assert main(["synthesize", "--models", models, "--audio", str(audio),
                 "--out", str(tmp_path / "p.csv")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln[:5] for ln in lines[:3]] == ["[1/3]", "[2/3]", "[3/3]"]
    assert "prosody features" in lines[0] and "gesture labels (joint_hmm" in lines[1]
    assert "head motion (sample" in lines[2] and "previous step" in lines[2]
    assert lines[3].endswith(f"written to {tmp_path / 'p.csv'}") and len(lines) == 4
    assert main(["synthesize", "--models", models, "--audio", str(audio),
                 "--out", str(tmp_path / "q.csv"), "--no-progress"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 1
    assert main(["synthesize", "--models", models, "--audio", str(tmp_path / "nope.wav"),
                 "--out", str(tmp_path / "r.csv")]) == 2
    err = capsys.readouterr().err
    assert "--audio" in err and "nope.wav does not exist" in err and "manifest" not in err
