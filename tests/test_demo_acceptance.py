"""The method works on the default-size demo speaker (3 × 60 s train, 1 × 60 s test): what
``make demo`` shows.

Slow (a few minutes): run with ``python -m pytest -m slow``. The default suite holds the
claims themselves on five smaller demo speakers with ≥ 40 bootstrap blocks
(tests/test_claims.py); tests/test_pipeline.py checks the smoke run's plumbing.

Asserted here: the planted gestures recovered, and joint_hmm below random_labels (the same
gestures without prosody) on ε_e and ε_m, by the means and by the interval of the paired
difference. Not asserted: "joint_hmm beats iohmm", the paper's Table-1 result, which neither the
README nor a notebook claims for the demo: on five demo speakers it holds with an interval on one
(tests/test_claims.py, ``test_joint_hmm_against_iohmm_varies_from_speaker_to_speaker``), so one
seed that passes would prove nothing. The 60 s test story gives 12 blocks of 5 s, fewer than the
~40 at which the intervals reach their nominal coverage (:mod:`analysis.evaluation.stats`): the
interval here is a check of this run, the claim's test is tests/test_claims.py."""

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
    for metric in ("euclidean", "mahalanobis"):
        d = m["differences"]["random_labels"][metric]  # joint_hmm − random_labels
        assert m["systems"]["joint_hmm"][metric]["mean"] < m["systems"]["random_labels"][metric]["mean"]
        assert d["ci_high"] < 0 and checks[f"joint_hmm_beats_random_labels_{metric}_ci"], (metric, d)
