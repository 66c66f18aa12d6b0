"""The method works on the default-size demo speaker (3 × 60 s train, 1 × 60 s test).

Slow (a few minutes): run with ``python -m pytest -m slow``. The default suite holds the
claims themselves on five smaller demo speakers with ≥ 40 bootstrap blocks
(tests/test_claims.py); tests/test_pipeline.py checks the smoke run's plumbing."""

from __future__ import annotations

import json

import pytest

from analysis.core.layout import RunLayout
from analysis.__main__ import main

pytestmark = pytest.mark.slow


def test_default_demo_meets_the_acceptance_bounds(tmp_path, monkeypatch):
    monkeypatch.setenv("ANALYSIS_DATA_DIR", str(tmp_path / "data"))
    out = tmp_path / "runs" / "demo"
    assert main(["run", "--manifest", "demo", "--out", str(out), "--no-progress"]) == 0
    m = json.loads(RunLayout(out).metrics.read_text())
    checks = m["demo_checks"]
    assert checks["stage1_train_agreement"] >= 0.9
    assert all(v >= 0.9 for v in m["stage1_planted_gesture_agreement"].values())
    for other in ("random_labels", "iohmm"):
        for metric in ("euclidean", "mahalanobis"):
            assert checks[f"joint_hmm_beats_{other}_{metric}"], (other, metric)
