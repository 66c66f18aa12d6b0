"""Issue 11 acceptance on a reduced demo speaker with a planted lag: the lag is recovered, every
step-iii variant beats its own shifted-prosody control, and on a mismatched-pair corpus (pose of
one recording, speech of another) none does for most seeds.

Reduced demo: 3 × 30 s train + 1 × 30 s test (seed 0), gestures lagging their prosody pattern by
6 frames (0.2 s); EM with 3 restarts × 30 iterations (Γ_gp_lag: warm-started from Γ_gp, as
notebook 05b trains it); 5 synthesis draws, 500 bootstrap replicates (about 20 s).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from analysis import models
from analysis.demo import build_demo_corpus
from analysis.corpus.manifest import load_manifest
from analysis.evaluation.registry import REGISTRY, SYSTEMS, system_names
from analysis.evaluation.table1 import HeldOutRecording, evaluate_systems
from analysis.evaluation.beyond import DEFAULT_VARIANTS, beyond_systems
from analysis.core.errors import ModelError, ParameterError
from analysis.features.gesture import gesture_features
from analysis.features.prosody import extract_prosody, to_gesture_rate
from analysis.models.variants import VARIANTS, train_step3
from analysis.synthesis.beyond import classifier_labels, lagged_joint_labels

LAG = 6
FIT = dict(n_init=3, max_iter=30)
EVAL = dict(n_draws=5, n_boot=500)


def _train_upper(lg, lp, ang, pros, train, seed=0):
    """Stage-I labels with given Λ_g / Λ_p, then Γ_gp, the IOHMM and the step-iii variants."""
    lab = {k: (lg.branch_labels(gesture_features(ang[k])),
               models.prosody_labels_at_gesture_rate(lp, pros[k].features, ang[k].shape[0], fps=30.0))
           for k in ang}
    gg = models.train_joint_model([models.joint_label_stream(*lab[k]) for k in train],
                                  n_gesture=5, n_prosody=5, random_state=seed, **FIT)
    io = models.train_iohmm([lab[k][1] for k in train], [lab[k][0] for k in train],
                            n_prosody=5, n_gesture=5, random_state=seed, **FIT)
    p30 = {k: to_gesture_rate(pros[k].features, n_frames=ang[k].shape[0], kind="features")
           for k in train}
    s3 = train_step3([lab[k][0] for k in train], [lab[k][1] for k in train],
                     [p30[k] for k in train], [gesture_features(ang[k]) for k in train],
                     n_gesture=5, n_prosody=5, random_state=seed, gamma_gp=gg, **FIT)
    return models.ModelBundle(
        lg, lp, gg, io, prosody_params={}, fps=30.0,
        mean_pose=np.concatenate([ang[k] for k in train]).mean(0).tolist(),
        label_stats=models.label_statistics([lab[k][0] for k in train], 5), step3=s3), lab


def _held(ang, pros, ids):
    return [HeldOutRecording(k, ang[k], pros[k].features, active=pros[k].active) for k in ids]


@pytest.fixture(scope="module")
def lagged(tmp_path_factory):
    root = tmp_path_factory.mktemp("lagdemo")
    corpus = load_manifest(build_demo_corpus(seed=0, duration_s=30.0, root=root / "corpus",
                                             gesture_lag_frames=LAG))
    pf = {r.id: extract_prosody(r.audio_path, rng=np.random.default_rng([0, i]))
          for i, r in enumerate(corpus.recordings)}
    ang = {r.id: r.load_pose()[0] for r in corpus.train + corpus.test}
    train, test = [r.id for r in corpus.train], [r.id for r in corpus.test]
    lg = models.train_gesture_model([ang[k] for k in train], fps=30.0, random_state=0, **FIT)
    lp = models.train_prosody_model([pf[k].features for k in train], random_state=0, **FIT)
    bundle, lab = _train_upper(lg, lp, ang, pf, train)
    return dict(corpus=corpus, pf=pf, ang=ang, train=train, test=test, lg=lg, lp=lp,
                bundle=bundle, labels=lab)


def test_joint_hmm_lag_recovers_the_planted_lag(lagged):
    s3 = lagged["bundle"].step3
    assert abs(s3.lag - LAG) <= 2, s3.lag
    assert s3.available() == VARIANTS
    assert s3.classifier.lag == s3.regression.lag == s3.lag


def test_every_variant_beats_its_shifted_control_on_the_lagged_demo(lagged):
    b = lagged["bundle"]
    res = evaluate_systems(b, _held(lagged["ang"], lagged["pf"], lagged["test"]),
                           train=_held(lagged["ang"], lagged["pf"], lagged["train"]), seed=0,
                           systems=beyond_systems(VARIANTS, paper=False), **EVAL)
    for v in VARIANTS:
        assert f"{v}_shifted" in res["systems"]
        for m in ("euclidean", "mahalanobis"):
            d = res["differences_vs_shifted"][v][m]
            assert d["ci_high"] < 0, (v, m, d)   # V − V_shifted < 0 with the interval


def test_no_variant_beats_its_shifted_control_on_mismatched_pairs(lagged):
    """Pose of one recording paired with another's speech: the test pose with ``synth1``'s
    speech, the training poses with a rotation of the training speech (a different rotation per
    seed). Λ_g and Λ_p are the fixture's (same sets of training poses and speech); Γ_gp, the
    IOHMM and the variants are retrained on the mismatched pairs with each seed."""
    ang, pf, train, test = lagged["ang"], lagged["pf"], lagged["train"], lagged["test"]
    rotations = ([1, 2, 0], [2, 0, 1])
    significant = []
    for seed in (0, 1, 2):
        rot = rotations[seed % 2]
        speech = {train[i]: pf[train[j]] for i, j in enumerate(rot)}
        speech[test[0]] = pf["synth1"]
        bundle, _ = _train_upper(lagged["lg"], lagged["lp"], ang, speech, train, seed=seed)
        res = evaluate_systems(bundle, _held(ang, speech, test), train=_held(ang, speech, train),
                               seed=seed, systems=beyond_systems(VARIANTS, paper=False), **EVAL)
        significant.append(any(res["differences_vs_shifted"][v][m]["ci_high"] < 0
                               for v in VARIANTS for m in ("euclidean", "mahalanobis")))
    assert sum(significant) <= 1, significant


def test_bundle_with_variants_round_trips(lagged, tmp_path):
    b = lagged["bundle"]
    b.save(tmp_path / "models")
    back = models.ModelBundle.load(tmp_path / "models")
    k = lagged["test"][0]
    lp = lagged["labels"][k][1]
    np.testing.assert_array_equal(lagged_joint_labels(back, lp), lagged_joint_labels(b, lp))
    p30 = to_gesture_rate(lagged["pf"][k].features, n_frames=lp.size, kind="features")
    labels = classifier_labels(back, p30)
    np.testing.assert_array_equal(labels, classifier_labels(b, p30))
    runs = np.diff(np.flatnonzero(np.diff(np.r_[-1, labels, -1]) != 0))
    assert runs.min() >= b.lambda_g.n_states   # gesture-length runs from the hybrid Viterbi
    (tmp_path / "models" / "step3" / "gamma_gp_lag.npz").write_bytes(b"PK\x03\x04 cut")
    with pytest.raises(ModelError, match="gamma_gp_lag.npz is truncated or corrupt"):
        models.ModelBundle.load(tmp_path / "models")


def test_variant_systems_need_step3_and_are_selectable(lagged):
    plain = dataclasses.replace(lagged["bundle"], step3=None)
    with pytest.raises(ModelError, match="no step-iii variants"):
        lagged_joint_labels(plain, np.zeros(30, dtype=int))
    assert all(REGISTRY[f"{v}_shifted"].shifted_of == v for v in VARIANTS)
    # registered, but never evaluated by systems=None (notebook 05, other callers)
    assert system_names(default_only=True) == SYSTEMS
    assert {*VARIANTS, *(f"{v}_shifted" for v in VARIANTS)} <= set(system_names())
    assert set(DEFAULT_VARIANTS) <= set(VARIANTS)
    assert beyond_systems(("prosody_regression",), paper=False) == (
        "prosody_regression", "prosody_regression_shifted")
    with pytest.raises(ParameterError, match="unknown step-iii variants"):
        beyond_systems(("nope",))
