"""What the exercise answers (``notebooks/solutions/``) claim, at smoke size in the default suite.

The answers' numbers name the run that made them (the smoke demo run, seed 0); what is asserted
here is the part of each answer that does not hang on one run's digits, checked where it can fail:
the run's own models for notebook 05's answers, a direct call for notebook 07's. The exercises
themselves run whole only under ``-m slow`` (tests/test_teaching.py). Answers whose statement is
about one run's numbers only (01b, 02, 05b, 06) are not repeated here; their text names the run.
Held here: 01 / 1 and 01 / 2 (the prosody of the smoke story1 with the exercise's parameter, by
direct calls), the log-likelihood part of 03 / 1 and 03 / 2 (Γ_gp refitted on the run's labels),
04 / 1 and 04 / 2 (synthesis from the run's models), 05 / 1, 05 / 2, 07 / 2.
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
from analysis.features.prosody import ProsodyFeatures, extract_prosody
from analysis.models.bundle import ModelBundle
from analysis.synthesis.generate import synthesize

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


@pytest.fixture(scope="module")
def story1(demo_run):
    """The smoke demo's story1 (audio path) and its prosody with the default parameters."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ANALYSIS_DATA_DIR", str(demo_run["data"]))
        corpus = load_manifest(resolve_manifest("demo", seed=0, smoke=True))
    rec = next(r for r in corpus.recordings if r.id == "story1")
    return rec.audio_path, extract_prosody(rec.audio_path, rng=np.random.default_rng(0))


def _roughness(x: np.ndarray, mask: np.ndarray) -> float:
    """Mean squared second difference over runs of ``mask`` (frame-to-frame jitter)."""
    d2 = np.diff(x, 2, axis=0)
    keep = mask[2:] & mask[1:-1] & mask[:-2]
    return float(np.mean(d2[keep] ** 2))


def test_01_exercise_1_a_15_hz_low_pass_leaves_p_and_roughens_delta_p(story1):
    """ANSWER (01 / 1, ``lowpass_hz=15.0``): "P itself barely changes … ΔP does: with a 15 Hz
    cut-off it keeps the frame-to-frame jitter of the pitch tracker". Held as, over the voiced
    active frames (where P is the tracked pitch, not the gap fill): P with 15 Hz correlates
    ≥ 0.95 with P at 5 Hz, and ΔP's frame-to-frame jitter (mean squared second difference) is
    at least twice the 5 Hz one."""
    path, five = story1
    fifteen = extract_prosody(path, rng=np.random.default_rng(0), lowpass_hz=15.0)
    voiced = five.active & fifteen.active & five.voiced & fifteen.voiced
    assert voiced.sum() > 100
    p5, p15 = five.features[voiced, 0], fifteen.features[voiced, 0]
    assert np.corrcoef(p5, p15)[0, 1] >= 0.95
    assert _roughness(fifteen.features[:, 1], voiced) >= 2 * _roughness(five.features[:, 1], voiced)


def test_01_exercise_2_a_10_db_threshold_shrinks_the_utterances(story1):
    """ANSWER (01 / 2, ``silence_threshold_db=10.0``): "only the loudest syllables count as active
    speech: the shaded utterances shrink … Everything outside them is filled with N(0, 1) noise".
    Held as: fewer active frames than with the default 25 dB, every active frame of the 10 dB
    run also active at 25 dB, and shorter utterances on average."""
    path, default = story1
    strict = extract_prosody(path, rng=np.random.default_rng(0), silence_threshold_db=10.0)
    assert strict.active.sum() < default.active.sum()
    assert not (strict.active & ~default.active).any()
    mean_len = lambda u: float(np.mean(u[:, 1] - u[:, 0]))  # noqa: E731
    assert mean_len(strict.utterances) < mean_len(default.utterances)


@pytest.fixture(scope="module")
def story4_draws(demo_run):
    """Three synthesis seeds of the smoke story4 with the run's models, both methods (as notebook
    04's variation figure draws them)."""
    files = RunLayout(demo_run["run"])
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ANALYSIS_DATA_DIR", str(demo_run["data"]))
        corpus = load_manifest(resolve_manifest("demo", seed=0, smoke=True))
    bundle = ModelBundle.load(files.models_dir)
    rec = corpus.test[0]
    return {method: [synthesize(rec.audio_path, bundle, rng=np.random.default_rng([0, 1000 + k]),
                                method=method) for k in range(3)]
            for method in ("sample", "mlpg")}


def test_04_exercise_2_the_speech_decides_the_gestures_the_seed_their_timing(story4_draws):
    """ANSWER (04 / 2, ``n_variations=6``): "The same in every draw: *which* gesture happens
    *when* … the seed enters them only through the N(0, 1) fill of the pauses … the seeds' label
    sequences agree on nearly every frame. What varies: onsets … peaks". Held as: the three
    seeds' gesture labels agree on ≥ 95 % of the frames, and their angles differ. (The answer
    said "deterministically … the same label sequence" until this test found one frame in 300
    that differs: the pause fill is drawn from the seed.)"""
    draws = story4_draws["sample"]
    for d in draws[1:]:
        assert np.mean(d.gesture_labels == draws[0].gesture_labels) >= 0.95
        assert not np.allclose(d.angles, draws[0].angles)


def test_04_exercise_1_mlpg_keeps_the_labels_and_varies_with_the_seed(story4_draws):
    """ANSWER (04 / 1, ``method="mlpg"``): "the three seeds keep their different timings and
    amplitudes … on the same gesture labels as the sampled version (the seeds are the same)".
    Held as: the three MLPG draws differ from one another, and each has the gesture labels of
    the sampled draw of its seed. (The answer also said "smoother with MLPG" until this test
    measured the opposite on the frame-to-frame measure; its words now say so.)"""
    sample, mlpg = story4_draws["sample"], story4_draws["mlpg"]
    for d in mlpg[1:]:
        assert not np.allclose(d.angles, mlpg[0].angles)
    for s, m in zip(sample, mlpg):
        np.testing.assert_array_equal(m.gesture_labels, s.gesture_labels)


@pytest.mark.parametrize("exercise, branches, states", [("03 / 1", 3, 4), ("03 / 2", 6, 1)])
def test_03_fewer_joint_branches_or_states_explain_the_labels_worse(demo_run, exercise, branches,
                                                                      states):
    """ANSWERS (03 / 1, ``joint_branches=3``: "The log-likelihood falls … the model explains the
    label streams worse"; 03 / 2, ``joint_states=1``: "the log-likelihood falls too"). Held as:
    on the run's own training labels (5 gesture × 5 prosody labels, the run's Stage-I sizes),
    Γ_gp with the exercise's size ends at a lower log-likelihood than the default 6 × 4, both
    with the default fit (3 restarts, seed 0)."""
    files = RunLayout(demo_run["run"])
    streams = []
    for rid in ("story1", "story2", "story3"):
        lab = np.load(files.labels(rid))
        streams.append(models.joint_label_stream(lab["gesture"], lab["prosody"]))
    fit = lambda m, n: models.train_joint_model(streams, n_gesture=5, n_prosody=5, n_branches=m,  # noqa: E731
                                                 n_states=n, random_state=0).monitor_[-1]
    assert fit(branches, states) < fit(6, 4), exercise
