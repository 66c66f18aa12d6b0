"""Notebook 01b (stereo head tracking) runs and records what it did."""

from __future__ import annotations

import json
import wave

import numpy as np
import pytest
import yaml

from analysis.core.layout import RunLayout
from analysis.demo import write_video
from analysis.workflow.notebook_runner import execute_notebook

import _stereo_scene as scene


def _check_outputs(run_dir, rid):
    files = RunLayout(run_dir)
    summary = json.loads(files.tracking_summary.read_text())
    z = np.load(files.tracking(rid))
    assert summary["recording"] == rid and z["angles"].shape == (summary["n_frames"], 3)
    assert z["features"].shape == (summary["n_frames"], 6) and np.isfinite(z["angles"]).all()
    for name in ("reference", "error", "diagnostics"):
        png = files.figure(f"tracking_{name}_{rid}.png")
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return summary, z


def test_notebook_01b_own_stereo_manifest(tmp_runs):
    """A user's corpus (the ray-cast head, given by ellipse): no truth, angles + diagnostics."""
    folder = tmp_runs / "corpus"
    folder.mkdir()
    cal = scene.calibration(240, 180)
    k = np.arange(45)
    truth = np.column_stack([6 * np.sin(k / 8), 9 * np.sin(k / 11), 4 * np.sin(k / 9)])
    left, right = scene.render_pair(truth, cal, 240, 180)
    write_video(folder / "l.mkv", left, 30.0)
    write_video(folder / "r.mkv", right, 30.0)
    (folder / "cal.yaml").write_text(yaml.safe_dump(cal.to_dict()))
    for name, sr in (("a.wav", 16000), ("b.wav", 22050)):  # a test recording has its own speech
        with wave.open(str(folder / name), "wb") as w:
            w.setnchannels(1), w.setsampwidth(2), w.setframerate(sr)
            w.writeframes(np.zeros(int(1.5 * sr), "<i2").tobytes())
    np.savetxt(folder / "p.csv", np.column_stack([k / 30, truth]), delimiter=",", fmt="%.6f",
               header="time,pitch,yaw,roll", comments="")
    pose = {"format": "stereo-video", "left": "l.mkv", "right": "r.mkv",
            "calibration": "cal.yaml", "ellipse": [float(v) for v in scene.head_ellipse(cal)]}
    recs = [{"id": "s1", "split": "train", "audio": "a.wav", "pose": "p.csv"},
            {"id": "s2", "split": "test", "audio": "b.wav", "pose": pose}]
    (folder / "m.yaml").write_text(yaml.safe_dump({"name": "rig", "license": "CC0",
                                                   "recordings": recs}))
    run_dir = tmp_runs / "runs" / "nb01b"
    execute_notebook("01b_head_tracking", tmp_runs / "out",
                     {"manifest": str(folder / "m.yaml"), "run_dir": str(run_dir), "seed": 1})
    summary, z = _check_outputs(run_dir, "s2")
    assert summary["accuracy"] is None and summary["valid_fraction"] == 1.0
    assert np.abs(z["angles"] - truth).mean() < 1.0     # checked here, outside the notebook


@pytest.mark.slow
def test_notebook_01b_demo_smoke(tmp_runs):
    run_dir = tmp_runs / "runs" / "nb01b-demo"
    execute_notebook("01b_head_tracking", tmp_runs / "out",
                     {"run_dir": str(run_dir), "seed": 0, "smoke": True, "n_boot": 200})
    summary, _ = _check_outputs(run_dir, "story4")
    for axis, a in summary["accuracy"].items():
        assert a["mae"] < 1.5 and a["corr"] > 0.95 and a["mae"] < a["control_mae"], (axis, a)
        assert a["mae_ci"][0] <= a["mae"] <= a["mae_ci"][1]
