"""Notebook 07 (learning-curve sweep) runs in smoke mode, records its curve, and resumes."""

from __future__ import annotations

import csv
import json

import pytest

from analysis.core.layout import SweepLayout
from analysis.workflow.notebook_runner import execute_notebook


def test_notebook_07_smoke(tmp_runs):
    run_dir = tmp_runs / "runs" / "lc07"
    files = SweepLayout(run_dir)
    # one Dask worker: the cells run one after the other, and the suite's other xdist worker has
    # the second core (two Dask workers here only added a second worker's start-up, ~4 CPU s a
    # sweep; the speed-up on two workers is bench/bench_sweep.py's, the 2-worker LocalCluster
    # tests/test_sweep.py's)
    params = {"run_dir": str(run_dir), "smoke": True, "workers": 1}
    execute_notebook("07_sweeps", tmp_runs / "out", params)
    cells = {p.parent.name for p in run_dir.glob("*/metrics.json")}
    assert cells == {"train_minutes-0.25__seed-0", "train_minutes-0.5__seed-0"}
    # smoke mode: the cells ran without their figure cells (the curve reads only their numbers)
    assert {json.loads(p.read_text())["figures"] for p in run_dir.glob("*/complete.json")} == {False}
    curve = json.loads(files.learning_curve.read_text())
    for size in ("0.25", "0.5"):
        m = json.loads(files.cell(f"train_minutes-{size}__seed-0").metrics.read_text())
        assert curve["joint_hmm.euclidean"][size] == pytest.approx(m["systems"]["joint_hmm"]["euclidean"]["mean"])
        assert curve["mean_pose.euclidean"][size] == pytest.approx(m["systems"]["mean_pose"]["euclidean"]["mean"])
    for name in ("learning_curve_euclidean.png", "learning_curve_recovery.png"):
        assert files.figure(name).read_bytes()[:4] == b"\x89PNG"
    # two demo speakers (seeds 1, 2) in one sweep: one cell each, the corpus in every row
    speakers = SweepLayout(run_dir.with_name("lc07_speakers"))
    names = ("demo-speaker-seed1", "demo-speaker-seed2")
    got = {p.parent.name for p in speakers.root.glob("*/metrics.json")}
    assert got == {f"corpus-{n}__train_minutes-0.5__seed-0" for n in names}
    with open(speakers.table) as f:
        assert sorted(r["corpus"] for r in csv.DictReader(f)) == list(names)
    md = speakers.report.read_text()
    part = md[md.index("## Per speaker"):]
    assert all(f"| {n} | 0.5 | 1 |" in part for n in names)
    before = files.cell("train_minutes-0.5__seed-0").metrics.read_bytes()
    out = execute_notebook("07_sweeps", tmp_runs / "out2", params)  # resumed: nothing to run
    status = json.loads(files.status.read_text())
    assert {c["status"] for c in status["cells"]} == {"skipped"}
    assert files.cell("train_minutes-0.5__seed-0").metrics.read_bytes() == before
    assert out.is_file()
