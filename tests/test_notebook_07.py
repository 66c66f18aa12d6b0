"""Notebook 07 (learning-curve sweep) runs in smoke mode, records its curve, and resumes."""

from __future__ import annotations

import json

import pytest

from analysis.workflow.notebook_runner import execute_notebook


def test_notebook_07_smoke(tmp_runs):
    run_dir = tmp_runs / "runs" / "lc07"
    params = {"run_dir": str(run_dir), "smoke": True, "workers": 2}
    execute_notebook("07_sweeps", tmp_runs / "out", params)
    cells = {p.parent.name for p in run_dir.glob("*/metrics.json")}
    assert cells == {"train_minutes-0.25__seed-0", "train_minutes-0.5__seed-0"}
    curve = json.loads((run_dir / "learning_curve.json").read_text())
    for size in ("0.25", "0.5"):
        m = json.loads((run_dir / f"train_minutes-{size}__seed-0" / "metrics.json").read_text())
        assert curve["joint_hmm.euclidean"][size] == pytest.approx(m["systems"]["joint_hmm"]["euclidean"]["mean"])
        assert curve["mean_pose.euclidean"][size] == pytest.approx(m["systems"]["mean_pose"]["euclidean"]["mean"])
    for name in ("learning_curve_euclidean.png", "learning_curve_recovery.png"):
        assert (run_dir / "figures" / name).read_bytes()[:4] == b"\x89PNG"
    before = (run_dir / "train_minutes-0.5__seed-0" / "metrics.json").read_bytes()
    out = execute_notebook("07_sweeps", tmp_runs / "out2", params)  # resumed: nothing to run
    status = json.loads((run_dir / "sweep.json").read_text())
    assert {c["status"] for c in status["cells"]} == {"skipped"}
    assert (run_dir / "train_minutes-0.5__seed-0" / "metrics.json").read_bytes() == before
    assert out.is_file()
