"""Every result the README, the notebooks and the generated text claim, held in the default suite.

Each test quotes the claim it holds (``CLAIM``) beside its assertion, and checks it where the
claim is about: on five demo speakers (seeds 0–4), as a claim about "the demo speaker" must hold
for most speakers, not one chosen to pass — "most" is written as ≥ 4 of 5.

Size, reasoned. The intervals of :mod:`analysis.evaluation.stats` reach their nominal coverage
from about 40 blocks on (bench/README.md); the 40 s story of tests/test_coupling_demo.py gives 8
blocks of 5 s, where they are too narrow. Here each speaker has 3 training and 3 test stories of
40 s, and the bootstrap blocks are 3 s (``block_s=3``): 3 × 40 s / 3 s = 40 blocks. A 3 s block
is still longer than any planted gesture sub-unit (0.7–2.2 s, :mod:`analysis.demo.patterns`), so
a block holds whole gestures and the serial correlation that matters stays inside it. One EM
start per model, 5 synthesis draws, 1000 replicates: about a minute of CPU for the module.

Claims that do not hold at this size are not asserted in stronger words than they earn: where a
text says more than these tests show, the text was weakened (issue 20 item 2).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from analysis import models
from analysis.corpus.manifest import load_manifest
from analysis.demo import build_demo_corpus
from analysis.evaluation.coupling import coupling_diagnostic
from analysis.evaluation.crossval import train_bundle
from analysis.evaluation.recovery import matched_agreement
from analysis.evaluation.table1 import HeldOutRecording, evaluate_systems
from analysis.features.gesture import gesture_features
from analysis.features.prosody import extract_prosody

SEEDS = (0, 1, 2, 3, 4)
MOST = 4  # "most seeds": at least 4 of the 5
DURATION_S, N_TRAIN, N_TEST, BLOCK_S = 42.0, 3, 3, 3.0
CONTROLS = ("iohmm", "shifted_prosody", "random_labels")
METRICS = ("euclidean", "mahalanobis")


def _speaker(seed: int, root):
    corpus = load_manifest(build_demo_corpus(seed=seed, duration_s=DURATION_S, n_train=N_TRAIN,
                                             n_test=N_TEST, root=root / f"s{seed}"))
    recs = corpus.train + corpus.test
    pf = [extract_prosody(r.audio_path, rng=np.random.default_rng([seed, i]))
          for i, r in enumerate(recs)]
    return recs, pf


def _analyse(seed: int, recs, pf, lambda_g=None):
    """Train on the training stories, then Stage-I recovery, coupling and Table 1 on the test;
    ``lambda_g``: a Λ_g fitted on the same angles, reused (the mismatched pairs re-pair only the
    audio; the same model as a refit, held by tests/test_integration_models.py)."""
    held = [HeldOutRecording(r.id, r.load_pose()[0], p.features, p.rate, p.active)
            for r, p in zip(recs, pf)]
    train, test = held[:N_TRAIN], held[N_TRAIN:]
    b = train_bundle({h.id: h.angles for h in held}, {h.id: h.prosody for h in held},
                     [h.id for h in train], stage1=dict(n_init=1, max_iter=50),
                     stage2=dict(n_init=1, max_iter=100), seed=seed, fps=30.0, lambda_g=lambda_g)

    def inp(h):
        return {"id": h.id, "gesture_labels": b.lambda_g.branch_labels(gesture_features(h.angles)),
                "prosody_labels": models.prosody_labels_at_gesture_rate(
                    b.lambda_p, h.prosody, h.angles.shape[0], fps=b.fps),
                "angles": h.angles, "prosody": h.prosody, "active": h.active}

    recovery = {}
    for r, h in zip(recs[N_TRAIN:], test):
        truth = r.load_labels()
        recovery[h.id] = matched_agreement(truth["gesture"], inp(h)["gesture_labels"])[0]
    coupling = coupling_diagnostic([inp(h) for h in train], [inp(h) for h in test],
                                   n_shifts=300, seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = evaluate_systems(b, test, train=train, n_draws=5, seed=seed, n_boot=1000,
                               block_s=BLOCK_S, systems=("joint_hmm",) + CONTROLS)
    return {"recovery": recovery, "coupling": coupling, "table1": res, "lambda_g": b.lambda_g}


@pytest.fixture(scope="module")
def speakers(tmp_path_factory):
    """Per seed: the planted speaker's analysis, and the same corpus with every pose paired with
    the next recording's audio (mismatched pairs: no coupling by construction)."""
    root = tmp_path_factory.mktemp("claims")
    out = {}
    for seed in SEEDS:
        recs, pf = _speaker(seed, root)
        planted = _analyse(seed, recs, pf)
        out[seed] = {"planted": planted,
                     "mismatched": _analyse(seed, recs, pf[1:] + pf[:1], planted["lambda_g"])}
    return out


def _count(speakers, ok) -> tuple[int, dict]:
    verdicts = {seed: bool(ok(s)) for seed, s in speakers.items()}
    return sum(verdicts.values()), verdicts


def test_block_count_reaches_the_bootstraps_nominal_range(speakers):
    """The size argument of the module docstring, checked on the data: ≥ 40 blocks."""
    blocks = N_TEST * round(DURATION_S / BLOCK_S)
    assert blocks >= 40
    b = speakers[0]["planted"]["table1"]["bootstrap"]
    assert b["block_s"] == BLOCK_S and b["n_boot"] == 1000


def test_stage1_recovers_the_planted_gestures_on_held_out_speech(speakers):
    """CLAIM (README, "The demo speaker"): "Stage I must recover the planted patterns"; notebook
    05: "Stage I recovers the planted gesture patterns". Held-out stories, matched agreement
    ≥ 0.8 (chance with 5 gesture patterns is ≈ 0.3) on every test story, on most speakers."""
    n, v = _count(speakers, lambda s: min(s["planted"]["recovery"].values()) >= 0.8)
    assert n >= MOST, {seed: s["planted"]["recovery"] for seed, s in speakers.items()}


@pytest.mark.parametrize("control", ("shifted_prosody", "random_labels"))
@pytest.mark.parametrize("metric", METRICS)
def test_joint_hmm_beats_the_prosody_controls_with_intervals_excluding_zero(speakers, control,
                                                                            metric):
    """CLAIM (README: "synthesis must beat the controls"; notebook 05's demo checks
    ``joint_hmm_beats_<control>_<metric>_ci``): ``joint_hmm − control`` has a 95 % interval
    below 0 on ε_e and ε_m against the prosody-blind ``random_labels`` and the prosody-shifted
    ``shifted_prosody``, on most speakers."""
    n, v = _count(speakers, lambda s: s["planted"]["table1"]["differences"][control][metric]
                  ["ci_high"] < 0)
    assert n >= MOST, {seed: s["planted"]["table1"]["differences"][control][metric]
                       for seed, s in speakers.items()}


@pytest.mark.parametrize("metric", METRICS)
def test_joint_hmm_against_iohmm_varies_from_speaker_to_speaker(speakers, metric):
    """CLAIM (notebook 05, weakened): "whether it beats the IOHMM baseline varies from speaker to
    speaker at the demo's size". The paper's Table-1 result, "joint_hmm beats iohmm", is not
    claimed for the demo speaker: with an interval excluding 0 it held on 1 of 5 speakers (42
    blocks of 3 s), and even on the means only on 1 of 5 (ε_e) and 3 of 5 (ε_m) — so the
    notebook says it varies, and this test holds that: at least one speaker each way. Should
    joint_hmm come to win (or lose) on every speaker, this fails and the words must change."""
    n, v = _count(speakers, lambda s: s["planted"]["table1"]["differences"]["iohmm"][metric]
                  ["mean"] < 0)
    assert 1 <= n <= len(SEEDS) - 1, {seed: s["planted"]["table1"]["differences"]["iohmm"][metric]
                                      for seed, s in speakers.items()}


def test_planted_coupling_is_found(speakers):
    """CLAIM (notebook 03, the coupling diagnostic: "does prosody drive this head?"): on the
    planted speaker the label MI beats its circular-shift null, p < 0.01, on most speakers."""
    n, v = _count(speakers, lambda s: s["planted"]["coupling"]["labels"]["pooled"]["p_value"] < 0.01)
    assert n >= MOST, v


def test_mismatched_pairs_are_null(speakers):
    """CLAIM (tests/test_coupling_demo.py, notebook 05b's controls): pose paired with another
    recording's audio has no coupling — the diagnostic finds none (p > 0.05) and ``joint_hmm`` does
    not beat ``shifted_prosody`` on either metric (the interval holds 0), on most speakers."""
    def null(s):
        m = s["mismatched"]
        d = m["table1"]["differences"]["shifted_prosody"]
        return (m["coupling"]["labels"]["pooled"]["p_value"] > 0.05
                and all(d[k]["ci_low"] <= 0 <= d[k]["ci_high"] for k in METRICS))
    n, v = _count(speakers, null)
    assert n >= MOST, {seed: (s["mismatched"]["coupling"]["labels"]["pooled"]["p_value"],
                              {k: s["mismatched"]["table1"]["differences"]["shifted_prosody"][k]
                               for k in METRICS}) for seed, s in speakers.items()}


def test_intervals_and_p_values_give_one_verdict(speakers):
    """CLAIM (Table 1's "**≠0**" and "In words"; analysis.evaluation.stats): "the 95 % interval
    excludes 0" and "p < 0.05" are the same statement, for every difference of every speaker."""
    for s in speakers.values():
        for kind in ("planted", "mismatched"):
            for row in s[kind]["table1"]["differences"].values():
                for d in row.values():
                    assert (d["ci_low"] > 0 or d["ci_high"] < 0) == (d["p_value"] < 0.05), d


# --------------------------------------------------------------------------- text that follows the run
def _result(mean_pose_ci: tuple[float, float]) -> dict:
    """A Table-1 result with mean_pose's ε_e interval as given; joint_hmm beats iohmm."""
    def d(lo, hi):
        return {"mean": (lo + hi) / 2, "ci_low": lo, "ci_high": hi, "p_value": 0.5}

    def sysm(v):
        return {m: {"mean": v, "std": 0.1} for m in ("euclidean", "mahalanobis", "cca",
                                                     "cca_gap", "jerk", "velocity_hellinger",
                                                     "frechet")}
    metrics = ("euclidean", "mahalanobis", "cca_gap", "jerk")
    return {"systems": {"joint_hmm": sysm(1.0), "mean_pose": sysm(0.5), "iohmm": sysm(2.0)},
            "differences": {"mean_pose": {m: d(*mean_pose_ci) for m in metrics},
                            "iohmm": {m: d(-2.0, -0.5) for m in metrics}},
            "differences_vs_shifted": {}, "test": ["t"], "n_draws": 2, "method": "sample",
            "bootstrap": {"n_boot": 1000, "block_s": 5.0}}


@pytest.mark.parametrize("ci, words", [((0.1, 0.9), "in this run it beats `joint_hmm` on ε_e"),
                                       ((-0.9, -0.1), "in this run `joint_hmm` beats it even on ε_e"),
                                       ((-0.2, 0.3), "do not differ on ε_e")])
def test_table1_footnote_says_what_this_run_found(ci, words):
    """CLAIM (Table 1's footnote on `mean_pose`): it used to say "wins on ε_e by construction"
    in every run; now it says what this run's interval says."""
    from analysis.evaluation.report import format_table1

    table = format_table1(_result(ci), "demo")
    assert words in table and "by construction" not in table


def test_in_words_covers_the_distribution_metrics():
    """CLAIM ("In words"): a verdict per comparison on ε_e, ε_m and the CCA gap (by interval) and
    on velocity Hellinger and Fréchet (by means, said so) — not silent where the model loses."""
    from analysis.evaluation.report import verdicts

    words = verdicts(_result((0.1, 0.9)))
    assert "joint_hmm LOSES to mean_pose on the CCA gap: +0.500 [+0.100, +0.900]" in words
    assert ("joint_hmm is higher (worse) than mean_pose on velocity Hellinger: 1.000 vs 0.500 "
            "(means over draws; no interval)") in words
    assert any(w.startswith("joint_hmm is lower (better) than iohmm on pose-window Fréchet")
               for w in words)
