"""Notebook 01 (prosody features) runs in smoke mode and records what it did."""

from __future__ import annotations

import json

import numpy as np
import pytest

from analysis.core.layout import RunLayout
from analysis.demo import resolve_manifest
from analysis.corpus.manifest import load_manifest
from analysis.features.prosody import PROSODY_RATE, ProsodyFeatures, extract_prosody
from analysis.workflow.notebook_runner import execute_notebook


def test_notebook_01_smoke(tmp_runs):
    run_dir = tmp_runs / "runs" / "nb01"
    files = RunLayout(run_dir)
    out = execute_notebook("01_prosody_features", tmp_runs / "out",
                           {"run_dir": str(run_dir), "seed": 3, "smoke": True, "lowpass_hz": 4.0})
    assert out.is_file()
    summary = json.loads(files.prosody_summary.read_text())
    recs = summary["recordings"]
    assert summary["seed"] == 3 and summary["smoke"] is True and len(recs) >= 2
    for rid, s in recs.items():
        pf = ProsodyFeatures.load_npz(files.prosody(rid))
        assert pf.rate == PROSODY_RATE and pf.features.shape == (s["n_frames"], 3)
        assert np.isfinite(pf.features).all()
        assert s["active_fraction"] == pytest.approx(pf.active.mean())
        assert 0.2 < s["voiced_fraction"] < 1.0 and s["active_fraction"] > 0.2
        assert s["params"]["lowpass_hz"] == 4.0 and s["params"]["pitch_floor_requested"] == "auto"
        lo, hi = s["pitch_hz"]["p5"], s["pitch_hz"]["p95"]
        assert s["params"]["pitch_floor"] < lo < hi < s["params"]["pitch_ceiling"]
        png = files.figure(f"prosody_{rid}.png")
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "prosody_summary.json" in json.loads(files.outputs.read_text())

    # per-recording seeding default_rng([seed, i]): the run is reproducible from the API
    # (the demo corpus built by the notebook is in tmp_runs/data and is reused here)
    corpus = load_manifest(resolve_manifest("demo", seed=3, smoke=True))
    assert sorted(corpus.ids) == sorted(recs)
    for i, rec in enumerate(corpus):
        saved = ProsodyFeatures.load_npz(files.prosody(rec.id))
        direct = extract_prosody(rec.audio_path, rng=np.random.default_rng([3, i]), lowpass_hz=4.0)
        np.testing.assert_array_equal(saved.features, direct.features)
        np.testing.assert_array_equal(saved.active, direct.active)


def test_notebook_01_speaker_range(tmp_runs):
    run_dir = tmp_runs / "runs" / "nb01-speaker"
    execute_notebook("01_prosody_features", tmp_runs / "out",
                     {"run_dir": str(run_dir), "seed": 3, "smoke": True, "speaker_range": True},
                     figures=False)  # the summary only: the figures are the smoke test's
    summary = json.loads(RunLayout(run_dir).prosody_summary.read_text())
    req = summary["requested"]
    assert isinstance(req["pitch_floor"], float) and req["pitch_floor"] < req["pitch_ceiling"]
    for s in summary["recordings"].values():
        assert (s["params"]["pitch_floor"], s["params"]["pitch_ceiling"]) == (
            req["pitch_floor"], req["pitch_ceiling"])
