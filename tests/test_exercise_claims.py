"""What the exercise answers (``notebooks/solutions/``) claim, at smoke size in the default suite.

The answers' numbers name the run that made them (the smoke demo run, seed 0); what is asserted
here is the part of each answer that does not hang on one run's digits, checked where it can fail:
the run's own models for notebook 05's answers, a direct call for notebook 07's. The exercises
themselves run whole only under ``-m slow`` (tests/test_teaching.py). Answers whose statement is
about one run's numbers only (01b, 02, 05b, 06) are not repeated here; their text names the run.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from analysis import models
from analysis.core.errors import ModelError
from analysis.core.layout import RunLayout
from analysis.corpus.excerpt import first_minutes
from analysis.corpus.manifest import load_manifest
from analysis.demo import resolve_manifest
from analysis.evaluation.table1 import HeldOutRecording, evaluate_systems
from analysis.features.prosody import ProsodyFeatures
from analysis.models.bundle import ModelBundle

SYSTEMS = ("joint_hmm", "iohmm", "random_labels", "oracle_labels")


@pytest.fixture(scope="module")
def run_models(demo_run):
    """The shared smoke demo run's models and its held-out recordings (as notebook 05 reads them)."""
    files = RunLayout(demo_run["run"])
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ANALYSIS_DATA_DIR", str(demo_run["data"]))
        corpus = load_manifest(resolve_manifest("demo", seed=0, smoke=True))

    def held(rec):
        pf = ProsodyFeatures.load_npz(files.prosody(rec.id))
        return HeldOutRecording(rec.id, rec.load_pose()[0], pf.features, pf.rate, pf.active)

    bundle = ModelBundle.load(files.models_dir)
    train, test = [held(r) for r in corpus.train], [held(r) for r in corpus.test]

    def evaluate(**kw):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return evaluate_systems(bundle, test, train=train, seed=0, systems=SYSTEMS,
                                    n_boot=100, **kw)["systems"]
    return evaluate


def test_05_exercise_1_mlpg_moves_no_system_beyond_the_spread_over_draws(run_models):
    """ANSWER (05 / 1, ``method="mlpg"``): "Nothing moves beyond the noise … MLPG removes only the
    within-state jitter; the error is decided by *when* and *which* gestures are made". Held as:
    every system's ε_e changes by less than its standard deviation over the 10 draws."""
    sample, mlpg = run_models(n_draws=10, method="sample"), run_models(n_draws=10, method="mlpg")
    for s in SYSTEMS:
        a, b = sample[s]["euclidean"], mlpg[s]["euclidean"]
        assert abs(a["mean"] - b["mean"]) < max(a["std"], 1e-3), (s, a, b)


def test_05_exercise_2_two_draws_move_the_means_by_about_the_standard_error(run_models):
    """ANSWER (05 / 2, ``n_draws=2``): "The means move by about the spread over draws divided by
    √n". Held as: |mean of 2 draws − mean of 10| within 4 standard errors (sd/√2 of the 10-draw
    spread) for every system — and not identical, so the draws do differ."""
    ten, two = run_models(n_draws=10), run_models(n_draws=2)
    for s in SYSTEMS:
        a, b = ten[s]["euclidean"], two[s]["euclidean"]
        assert abs(a["mean"] - b["mean"]) < 4 * a["std"] / np.sqrt(2) + 1e-9, (s, a, b)
    assert any(ten[s]["euclidean"]["mean"] != two[s]["euclidean"]["mean"] for s in SYSTEMS)


def test_07_exercise_2_six_seconds_cannot_train_stage_one(tmp_runs):
    """ANSWER (07 / 2, ``smoke_minutes="0.1,..."``): "The 0.1-minute cell fails … ModelError: 180
    frames cannot support 5 branches × 10 states (need at least 4·M·N = 200)". 0.1 min × 60 s ×
    30 fps = 180 frames, computed here, against Λ_g's default 5 × 10 states."""
    corpus = first_minutes(load_manifest(resolve_manifest("demo", seed=0, smoke=True)), 0.1)
    angles = [r.load_pose()[0] for r in corpus.train]
    n = sum(a.shape[0] for a in angles)
    assert n == round(0.1 * 60 * 30)
    with pytest.raises(ModelError, match=r"180 frames cannot support 5 branches × 10 states "
                                         r"\(need at least 4·M·N = 200\)"):
        models.train_gesture_model(angles, fps=30.0, n_branches=5, n_states=10, n_init=1,
                                   max_iter=5, random_state=0)
