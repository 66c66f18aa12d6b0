"""Notebook 00 (the corpus) runs end to end in smoke mode and records its summary."""

from __future__ import annotations

import json

from analysis.core.layout import RunLayout
from analysis.demo import SMOKE_DURATION_S
from analysis.workflow.notebook_runner import execute_notebook


def test_notebook_00_smoke(tmp_runs):
    run_dir = tmp_runs / "runs" / "nb00"
    files = RunLayout(run_dir)
    out = execute_notebook("00_corpus", tmp_runs / "executed",
                           {"manifest": "demo", "run_dir": str(run_dir), "seed": 0, "smoke": True})
    assert out.is_file()
    summary = json.loads(files.corpus_summary.read_text())
    assert summary["name"] == "demo-speaker-seed0"
    assert summary["license"].startswith("CC0 — synthetic demo speaker")
    # the demo corpus was built in the test's data dir, not in the checkout
    assert summary["manifest"] == str(tmp_runs / "data" / "demo" / "seed0-10s" / "manifest.yaml")
    recs = {r["id"]: r for r in summary["recordings"]}
    assert list(recs) == ["story1", "story2", "story3", "story4", "synth1"]
    assert [recs[i]["split"] for i in recs] == ["train"] * 3 + ["test", "synth"]
    for rid in ("story1", "story2", "story3", "story4"):
        assert recs[rid]["duration_s"] == SMOKE_DURATION_S
        assert recs[rid]["n_pose_frames"] == 300 and recs[rid]["fps"] == 30.0
        assert recs[rid]["has_labels"] is True and recs[rid]["notes"] == []
    assert recs["synth1"]["n_pose_frames"] is None and recs["synth1"]["fps"] is None
    for name in ("story1_waveform.png", "story1_pose.png"):
        png = files.figure(name)
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    outputs = json.loads(files.outputs.read_text())
    assert "corpus_summary.json" in outputs and "figures/story1_pose.png" in outputs

