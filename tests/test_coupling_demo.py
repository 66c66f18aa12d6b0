"""Issue 8's acceptance on a reduced demo speaker (planted coupling) and on mismatched pairs.

Planted: the demo speaker's gestures follow its prosody, so the coupling diagnostic must find it
(p < 0.01) and ``joint_hmm`` must beat ``shifted_prosody`` and ``random_labels`` on ε_e and ε_m
with 95 % intervals that exclude 0. Mismatched: the same corpus with every pose paired with
*another* recording's audio has no coupling by construction: the diagnostic must not find any
(p > 0.05 for most pairings) and no difference against ``shifted_prosody`` may be significant.

Size: recordings of 40 s (3 train + 1 test), one EM start per model, 5 draws (about 12 s of
CPU for the module). Over demo seeds the ``joint_hmm − random_labels`` intervals are the
fragile ones (they depend on how well one EM start recovers the planted gestures), and the
continuous CCA's p-value on mismatched pairs is not asserted: it fell below 0.01 for one
seed and pairing (the seed sweep is in bench/README.md).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from analysis import models
from analysis.demo import build_demo_corpus
from analysis.corpus.manifest import load_manifest
from analysis.evaluation.crossval import train_bundle
from analysis.evaluation.coupling import coupling_diagnostic
from analysis.evaluation.table1 import HeldOutRecording, evaluate_systems
from analysis.features.gesture import gesture_features
from analysis.features.prosody import extract_prosody

DURATION_S, SEED = 40.0, 0
QUICK = dict(n_init=1, max_iter=50)
SYSTEMS = ("joint_hmm", "shifted_prosody", "random_labels")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    root = tmp_path_factory.mktemp("demo40")
    corpus = load_manifest(build_demo_corpus(seed=SEED, duration_s=DURATION_S, root=root / "c"))
    recs = corpus.train + corpus.test
    pf = [extract_prosody(r.audio_path, rng=np.random.default_rng([SEED, i]))
          for i, r in enumerate(recs)]
    return [r.id for r in recs], [r.load_pose()[0] for r in recs], pf


def analyse(ids, angles, pf, lambda_g=None):
    """Train on the first three recordings, diagnose and evaluate on the fourth; ``lambda_g``: the
    planted analysis' Λ_g, reused where only the audio is re-paired (the same model as a refit:
    ``train_bundle``'s docstring, held by tests/test_integration_models.py)."""
    held = [HeldOutRecording(i, a, p.features, p.rate, p.active) for i, a, p in zip(ids, angles, pf)]
    b = train_bundle({h.id: h.angles for h in held}, {h.id: h.prosody for h in held}, ids[:3],
                     stage1=QUICK, stage2=dict(n_init=1, max_iter=100), seed=SEED, fps=30.0,
                     lambda_g=lambda_g)

    def inp(h):
        return {"id": h.id, "gesture_labels": b.lambda_g.branch_labels(gesture_features(h.angles)),
                "prosody_labels": models.prosody_labels_at_gesture_rate(
                    b.lambda_p, h.prosody, h.angles.shape[0], fps=b.fps),
                "angles": h.angles, "prosody": h.prosody, "active": h.active}

    coupling = coupling_diagnostic([inp(h) for h in held[:3]], [inp(h) for h in held[3:]],
                                   n_shifts=300, seed=SEED)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = evaluate_systems(b, held[3:], train=held[:3], n_draws=5, seed=SEED,
                               systems=SYSTEMS)
    return coupling, res, b


@pytest.fixture(scope="module")
def planted(demo):
    return analyse(*demo)


def test_planted_coupling_is_found_and_used(planted):
    coupling, res, _ = planted
    assert coupling["labels"]["pooled"]["p_value"] < 0.01
    assert coupling["labels"]["pooled"]["mi"] > coupling["labels"]["pooled"]["null_q95"]
    assert coupling["continuous"]["p_value"] < 0.01
    # the planted gesture boundaries lead or lag prosody by at most 0.1 s
    assert abs(coupling["labels"]["pooled"]["lag_profile"]["best_lag_s"]) <= 0.2
    for control in ("shifted_prosody", "random_labels"):
        for metric in ("euclidean", "mahalanobis"):
            d = res["differences"][control][metric]
            assert d["ci_high"] < 0 and d["mean"] < 0, (control, metric, d)
    d = res["differences_vs_shifted"]["joint_hmm"]["euclidean"]
    assert d == res["differences"]["shifted_prosody"]["euclidean"]


@pytest.mark.parametrize("k", [1, 2, 3])
def test_mismatched_pairs_show_no_coupling(demo, planted, k):
    """Pose of recording i with the audio of recording i + k (mod 4): the same angles, so the
    planted analysis' Λ_g."""
    ids, angles, pf = demo
    coupling, res, _ = analyse(ids, angles, pf[k:] + pf[:k], lambda_g=planted[2].lambda_g)
    assert coupling["labels"]["pooled"]["p_value"] > 0.05
    for metric in ("euclidean", "mahalanobis"):
        d = res["differences"]["shifted_prosody"][metric]
        assert d["ci_low"] <= 0 <= d["ci_high"], (metric, d)
