"""What the exercise answers (``notebooks/solutions/``) claim, at smoke size in the default suite.

The answers' numbers name the run that made them; what is asserted here is the part of each
answer that does not hang on one run's digits, checked where it can fail against an oracle of
its own: the shared smoke demo run's models and labels (seed 0) for notebooks 02–05b, the planted
truth of the demo speaker (its labels, its audio) for 00 and the Stage-I recovery of 07, the
planted preferences and closed forms (a bound from the planted label shares, 1/√n, the number
of cluster resamples) for 02 / 2 and 06, direct calls for 01 and 07 / 2. Where a claim held
on one seed only, the answer's words were weakened, not the test; each test says what was
measured over seeds when it was written. The exercises themselves run whole only under
``-m slow`` (tests/test_teaching.py).

Held here: 00 / 1 and 00 / 2 (the planted inventory and pairings, seeds 0–4), 01 / 1 and 01 / 2
(the prosody of the smoke story1 with the exercise's parameter), 02 / 1, 02 / 2, 02 / 3 (Λ_g
refitted on the run's training stories with the exercise's parameter), the log-likelihood part
of 03 / 1 and 03 / 2 (Γ_gp refitted on the run's labels), 04 / 1 and 04 / 2 (synthesis from the
run's models), 05 / 1, 05 / 2, 05b / 1 (which variants ``positions`` reaches), 05b / 2 (the block
length moves the intervals, not the means), 06 / 1 and 06 / 2 (simulated panels, no videos),
07 / 1 (the Stage-I part: recovery rises from 0.25 to 0.5 min, seeds 0–2), 07 / 2.

Not held here: 01b / 1 and 01b / 2 (tracking at another resolution or on another story needs a
rendered stereo clip per case: ≈ 5 s of CPU per 240 × 180 clip with tests/_stereo_scene.py, ≈ 30
s per seed for the answer's own 640 × 480 / 320 × 240 pair; the tracker's error well below the
still-head control on five speakers' test stories is held by tests/test_claims_tracking.py), and
07 / 1's synthesis numbers (each cell's evaluation; the answer names the sweep that made them).
"""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from analysis import models
from analysis.abtest.protocol import COMPARISONS, equal_segments, make_answer_key
from analysis.abtest.simulate import simulate_panel
from analysis.abtest.table2 import PAPER_TABLE2, bootstrap_means, oriented_scores
from analysis.core.errors import ModelError
from analysis.core.layout import RunLayout
from analysis.corpus.excerpt import first_minutes
from analysis.corpus.manifest import load_manifest
from analysis.demo import (AUDIO_SR, GESTURE_PATTERNS, MIN_GESTURE_S, POSE_FPS, PROSODY_PATTERNS,
                           SMOKE_DURATION_S, generate_recording, resolve_manifest)
from analysis.evaluation.beyond import beyond_systems
from analysis.evaluation.recovery import matched_agreement
from analysis.evaluation.table1 import HeldOutRecording, evaluate_systems
from analysis.features.gesture import gesture_features
from analysis.features.prosody import ProsodyFeatures, extract_prosody, to_gesture_rate
from analysis.models.bundle import ModelBundle
from analysis.models.variants import Step3Models, train_step3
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


# ------------------------------------------------------------------------- 00: the demo speaker

SPEAKER_SEEDS = (0, 1, 2, 3, 4)


@pytest.fixture(scope="module")
def speakers():
    """story1 … story4 of the smoke demo speaker of each seed, in memory: recording ``i`` of seed
    ``s`` is ``generate_recording(10 s, default_rng([s, i]))``, as ``build_demo_corpus`` writes
    it (≈ 0.1 s of CPU each)."""
    return {s: [generate_recording(SMOKE_DURATION_S, np.random.default_rng([s, i]))
                for i in range(4)] for s in SPEAKER_SEEDS}


def _runs(labels: np.ndarray) -> list[tuple[int, int, int]]:
    """``(start, stop, label)`` of every run of equal labels (stop exclusive)."""
    cut = np.flatnonzero(np.diff(labels)) + 1
    return [(int(a), int(b), int(labels[a]))
            for a, b in zip(np.r_[0, cut], np.r_[cut, len(labels)])]


#: The answer's words, one per gesture, on the angles of one planted segment (n, 3) [p, y, r] in
#: degrees: "moves" is beyond 3° (the gestures' smallest peak is 0.75 × 4.5°), "quiet" is within
#: 1.5° (5 sd of the planted N(0, 0.3°²) noise).
GESTURE_RULES = {
    "nod": lambda x: x[:, 0].max() > 3 and _quiet(x[:, 1:]),       # a pitch excursion
    "shake": lambda x: x[:, 1].max() > 3 and x[:, 1].min() < -3     # an oscillation in yaw
    and _quiet(x[:, [0, 2]]),
    "tilt": lambda x: np.abs(x[:, 2]).max() > 3 and _quiet(x[:, :2]),  # a roll excursion
    "drift": lambda x: x[:, 1].max() > 3 and x[:, 0].min() < -2    # a move in yaw and pitch
    and x[:, 1].min() > -1.5 and _quiet(x[:, 2:]),
    "still": lambda x: _quiet(x),                                   # stays near zero
}


def _quiet(x: np.ndarray) -> bool:
    return bool(np.abs(x).max() < 1.5)


def test_00_exercise_1_every_seed_draws_the_same_inventory_and_rules(speakers):
    """ANSWER (00 / 1, ``seed=1``): "What changes: the *draw* — which joint patterns follow each
    other, how long each lasts … What stays: the speaker's inventory and its rules. A nod is still
    a pitch excursion …, a shake still an oscillation in yaw, a tilt a roll excursion, a drift a
    slow small move in yaw and pitch, and "still" stays near zero; every gesture starts and ends
    near the neutral pose". Held as, on every planted gesture segment of story1–4 of seeds 0–4
    (the labels the generator wrote beside the angles): the segment's angles obey its gesture's
    rule (:data:`GESTURE_RULES`), its first and last frames lie within 2.5° of neutral, it lasts
    at least 1/3 s; and seeds 0 and 1 draw different story1s (labels and angles)."""
    seen = set()
    for seed, recs in speakers.items():
        for i, rec in enumerate(recs):
            for a, b, g in _runs(rec["gesture"]):
                name, x = GESTURE_PATTERNS[g], rec["angles"][a:b]
                seen.add(name)
                where = (seed, f"story{i + 1}", name, a / POSE_FPS)
                assert GESTURE_RULES[name](x), (where, x.min(0).round(1), x.max(0).round(1))
                assert np.abs(x[[0, -1]]).max() < 2.5, where
                assert b - a >= MIN_GESTURE_S * POSE_FPS, where
    assert seen == set(GESTURE_PATTERNS)
    s0, s1 = speakers[0][0], speakers[1][0]
    assert not np.array_equal(s0["gesture"], s1["gesture"])
    assert not np.allclose(s0["angles"], s1["angles"])


def test_00_exercise_2_the_head_is_still_in_pauses_and_high_flat_hesitations(speakers):
    """ANSWER (00 / 2, ``seed=2``): "The head is still in two kinds of stretch: after a *low-flat*
    pitch …, which the demo speaker follows by a real pause — silence and a noise floor … — and
    during the *high-flat* hesitation at the start of a "hesitant-denial" … The pairing is
    planted (pause = low-flat + still; hesitant-denial = high-flat + still …)". Held as, on
    story1–4 of seeds 0–4 (seed 2 among them): ≥ 80 % of the frames of every still segment carry
    low-flat or high-flat prosody (the gesture boundaries lead or lag by up to 0.1 s); every
    low-flat segment turns silent in its second half — the median RMS of its 50-ms audio windows
    there below 10⁻³ (the noise floor is 10⁻⁴, speech 0.1) while its first quarter, voiced, is
    above 5·10⁻³."""
    quiet_prosody = {PROSODY_PATTERNS.index("low-flat"), PROSODY_PATTERNS.index("high-flat")}
    low_flat = PROSODY_PATTERNS.index("low-flat")
    n_still = n_pause = 0
    for seed, recs in speakers.items():
        for i, rec in enumerate(recs):
            for a, b, g in _runs(rec["gesture"]):
                if GESTURE_PATTERNS[g] == "still":
                    n_still += 1
                    share = np.isin(rec["prosody"][a:b], list(quiet_prosody)).mean()
                    assert share >= 0.8, (seed, f"story{i + 1}", a / POSE_FPS, share)
            for a, b, p in _runs(rec["prosody"]):
                if p != low_flat:
                    continue
                n_pause += 1
                rms = _window_rms(rec["audio"], a / POSE_FPS, (b - 1) / POSE_FPS)
                head, tail = rms[: len(rms) // 4], rms[len(rms) // 2:]
                where = (seed, f"story{i + 1}", a / POSE_FPS)
                assert np.median(tail) < 1e-3, (where, tail.round(4))
                assert np.median(head) > 5e-3, (where, head.round(4))
    assert n_still >= 10 and n_pause >= 10


def _window_rms(audio: np.ndarray, t0: float, t1: float, width_s: float = 0.05) -> np.ndarray:
    """RMS of the consecutive ``width_s`` windows of ``audio`` (at AUDIO_SR) from t0 to t1 (s)."""
    w = int(width_s * AUDIO_SR)
    x = audio[int(t0 * AUDIO_SR): int(t1 * AUDIO_SR)]
    x = x[: len(x) // w * w].reshape(-1, w)
    return np.sqrt(np.mean(x ** 2, axis=1))


# ------------------------------------------------------------------------------- 02: Stage I


@pytest.fixture(scope="module")
def stage1_run(demo_run):
    """The shared run's Stage-I inputs and results: the posed recordings' angles and planted
    gesture labels, its ``stage1_summary.json``, and a fit of Λ_g with the run's own training
    options (3 restarts, ≤ 50 iterations, seed 0) with some of them changed — the exercise."""
    files = RunLayout(demo_run["run"])
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ANALYSIS_DATA_DIR", str(demo_run["data"]))
        corpus = load_manifest(resolve_manifest("demo", seed=0, smoke=True))
        posed = {r.id: (r.load_pose()[0], r.load_labels()["gesture"], r.split)
                 for r in corpus.train + corpus.test}
    summary = json.loads(files.stage1_summary.read_text())
    opts = summary["training"]

    def fit(**change):
        kw = dict(n_branches=opts["gesture_branches"], n_states=opts["gesture_states"],
                  covariance=opts["covariance"], n_init=opts["n_init"], max_iter=opts["max_iter"],
                  tol=opts["tol"], backend=opts["backend"], random_state=0)
        return models.train_gesture_model([a for a, _, split in posed.values() if split == "train"],
                                          fps=summary["fps"], **{**kw, **change})
    return {"posed": posed, "summary": summary, "fit": fit,
            "lambda_g": ModelBundle.load(files.models_dir).lambda_g}


def test_02_exercise_1_three_states_fit_worse_and_allow_three_frame_patterns(stage1_run):
    """ANSWER (02 / 1, ``gesture_states=3``): "The model describes the trajectories much worse —
    the total log-likelihood drops … — and the minimum length of a pattern drops from 10 frames
    (1/3 s) to 3 frames (0.1 s)". Held as: Λ_g with 3 states per branch (the run's options
    otherwise) ends at a lower log-likelihood than the run's Λ_g (5 × 10); and every pass of the
    Viterbi path through a branch lasts at least N frames — N = 10 for the run's model, N = 3
    for the exercise's — on every posed recording (but the last pass, which the recording's end
    may cut), and the 3-state model does make passes shorter than 10 frames. (Measured when
    written, seeds 0–4: the log-likelihood fell by 1250–1470 nats on every seed. The answer's
    "the agreement … does **not** fall" is not held: the training agreement rose on 3 of 5
    seeds and fell on 2; its words now say so.)"""
    three, ten = stage1_run["fit"](n_states=3), stage1_run["lambda_g"]
    assert three.monitor_[-1] < stage1_run["summary"]["lambda_g"]["log_likelihood"]
    shortest = {}
    for model, n in ((ten, 10), (three, 3)):
        assert model.n_states == n
        for rid, (angles, _, _) in stage1_run["posed"].items():
            passes = model.segments(gesture_features(angles))[:-1]  # the end may cut the last
            assert min(stop - start for start, stop, _ in passes) >= n, (rid, n, passes)
            shortest[n] = min(shortest.get(n, 10**9), *(stop - start for start, stop, _ in passes))
    assert shortest[3] < 10, shortest  # the 3-state model does use passes shorter than 1/3 s


def test_02_exercise_2_three_branches_cannot_match_five_gestures(stage1_run):
    """ANSWER (02 / 2, ``gesture_branches=3``): "Agreement falls …, since one branch label now
    stands for three gestures. Stage I cannot find more patterns than it has branches". Held as
    a bound from the planted labels alone: after the one-to-one matching, three branch labels
    can match at most three gestures, so on every posed recording the agreement of Λ_g with 3
    branches is at most the frame share of its three most frequent planted gestures; and the
    mean of that bound over the training stories lies below the run's default (5-branch)
    training agreement — the fall the answer reports, whatever the 3-branch fit finds.
    (Measured when written, seeds 0–4: the bound's mean was below the default's on 4 of 5 —
    on seed 1 the default fit itself was poor, 0.75 against a bound of 0.78 — and the 3-branch
    fit's training agreement below the default's on all 5.)"""
    model = stage1_run["fit"](n_branches=3)
    bounds = {}
    for rid, (angles, truth, split) in stage1_run["posed"].items():
        labels = model.branch_labels(gesture_features(angles))
        assert set(np.unique(labels)) <= {0, 1, 2}
        agreement = matched_agreement(truth, labels)[0]
        bound = np.sort(np.bincount(truth, minlength=len(GESTURE_PATTERNS)))[-3:].sum() / truth.size
        assert agreement <= bound + 1e-12, (rid, agreement, bound)
        if split == "train":
            bounds[rid] = bound
    default = stage1_run["summary"]["planted_gesture_agreement_train"]
    assert len(bounds) == 3 and np.mean(list(bounds.values())) < default, (bounds, default)


def test_02_exercise_3_a_diagonal_covariance_fits_worse(stage1_run):
    """ANSWER (02 / 3, ``covariance="diag"``): "A diagonal covariance … cannot say that pitch and
    its derivative Δθ move together … The model fits the data much worse (log-likelihood …)".
    Held as: Λ_g with diagonal covariances (the run's options otherwise) ends at a lower
    log-likelihood than the run's full-covariance Λ_g. (Measured when written, seeds 0–4: lower
    by 1240–1530 nats on every seed. The answer's agreement comparison is one run's: on seeds
    0–4 the diagonal model's training agreement was higher on 2, equal on 1, lower on 2.)"""
    diag = stage1_run["fit"](covariance="diag")
    assert diag.covariance == "diag"
    assert diag.monitor_[-1] < stage1_run["summary"]["lambda_g"]["log_likelihood"]


# ------------------------------------------------------------------ 05b: the step-iii variants


@pytest.fixture(scope="module")
def step3_inputs(demo_run):
    """What notebook 05b trains the step-iii variants on, from the shared run: its bundle, the
    training labels, f^p at the gesture rate and f^g; and the held-out recordings."""
    files = RunLayout(demo_run["run"])
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ANALYSIS_DATA_DIR", str(demo_run["data"]))
        corpus = load_manifest(resolve_manifest("demo", seed=0, smoke=True))

        def held(rec):
            pf = ProsodyFeatures.load_npz(files.prosody(rec.id))
            return HeldOutRecording(rec.id, rec.load_pose()[0], pf.features, pf.rate, pf.active)
        train, test = [held(r) for r in corpus.train], [held(r) for r in corpus.test]
    bundle = ModelBundle.load(files.models_dir)
    bundle.step3 = Step3Models.load(files.step3_dir)
    labels = [dict(np.load(files.labels(r.id))) for r in corpus.train]
    args = ([lab["gesture"] for lab in labels], [lab["prosody"] for lab in labels],
            [to_gesture_rate(r.prosody, n_frames=r.angles.shape[0], src_rate=r.prosody_rate,
                             dst_rate=bundle.fps, kind="features") for r in train],
            [gesture_features(r.angles) for r in train])
    kw = dict(n_gesture=bundle.lambda_g.n_branches, n_prosody=bundle.lambda_p.n_branches,
              lag=bundle.step3.lag, random_state=0, gamma_gp=bundle.gamma_gp,
              joint_branches=bundle.gamma_gp.n_branches, joint_states=bundle.gamma_gp.n_states)
    return {"bundle": bundle, "train": train, "test": test,
            "train_step3": lambda **change: train_step3(*args, **{**kw, **change})}


def test_05b_exercise_1_positions_reach_gamma_gp_lag_only(step3_inputs):
    """ANSWER (05b / 1, ``positions=true``): "Γ_gp_lag is retrained with prosody symbols that
    also carry their position in the segment … (With ``positions=true`` Γ_gp_lag is fitted from
    scratch with its restarts, not warm-started from Γ_gp …) The other rows are unchanged: only
    Γ_gp_lag uses ``positions``." Held as, trained on the run's labels as notebook 05b does:
    with positions Γ_gp_lag reads 3 × 5 prosody symbols (start / middle / end of each Λ_p
    label) and is fitted by restarts, without them 5 symbols and not by restarts; the prosody
    classifier and the regression come out identical either way. (The gain in ε_e the answer
    reports is one run's; its text names it.)"""
    n_prosody = step3_inputs["bundle"].lambda_p.n_branches
    plain = step3_inputs["train_step3"](variants=("joint_hmm_lag",), positions=False)
    placed = step3_inputs["train_step3"](variants=("joint_hmm_lag",), positions=True)
    assert placed.gamma_gp_lag_init == "restarts" and plain.gamma_gp_lag_init != "restarts"
    assert [np.shape(e)[1] for e in placed.gamma_gp_lag.emissionprob_] == [
        step3_inputs["bundle"].lambda_g.n_branches, 3 * n_prosody]
    assert np.shape(plain.gamma_gp_lag.emissionprob_[1])[1] == n_prosody
    others = ("prosody_classifier", "prosody_regression")
    a, b = (step3_inputs["train_step3"](variants=others, positions=p) for p in (False, True))
    for name in ("classifier", "regression"):
        np.testing.assert_array_equal(getattr(a, name).coef_, getattr(b, name).coef_)
        np.testing.assert_array_equal(getattr(a, name).intercept_, getattr(b, name).intercept_)


def test_05b_exercise_2_the_block_length_moves_the_intervals_not_the_means(step3_inputs):
    """ANSWER (05b / 2, ``block_s=1.0``): "the means are identical (same draws) and no verdict
    changes" — the first half general, the second this run's (its text names it). Held as: the
    paired differences ``V − V_shifted`` of the run's prosody classifier and regression, 2 draws,
    evaluated with 5-s and with 1-s blocks: the same means to the last bit, other intervals."""
    systems = beyond_systems(("prosody_classifier", "prosody_regression"), paper=False)

    def evaluate(block_s):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = evaluate_systems(step3_inputs["bundle"], step3_inputs["test"],
                                      train=step3_inputs["train"], seed=0, systems=systems,
                                      n_draws=2, n_boot=200, block_s=block_s)
        return result["differences_vs_shifted"]
    five, one = evaluate(5.0), evaluate(1.0)
    assert set(five) == {"prosody_classifier", "prosody_regression"}
    for v in five:
        for metric in ("euclidean", "mahalanobis"):
            a, b = five[v][metric], one[v][metric]
            assert a["mean"] == b["mean"], (v, metric)
            assert (a["ci_low"], a["ci_high"]) != (b["ci_low"], b["ci_high"]), (v, metric)


# --------------------------------------------------------------- 06: the simulated A-B panel

#: Notebook 06's smoke protocol: 4 segments of 1 s cut from the 10-s story4, 2 drawn per
#: listener, 1 start-up and 1 identical pair, 3 listeners unless ``n_subjects`` is set.
SMOKE_AB = dict(n_drawn=2, n_startup=1, n_identical=1)


def _panel(n_subjects: int, seed: int):
    """The answer key and the simulated answers of notebook 06 in smoke mode (no videos)."""
    ids = [s.id for s in equal_segments([("story4", SMOKE_DURATION_S)], n_segments=4,
                                        segment_s=1.0)]
    key = make_answer_key(n_subjects, ids, seed=seed, **SMOKE_AB)
    return key, simulate_panel(key, np.random.default_rng(seed))


def _pooled_means(n_subjects: int, seeds) -> np.ndarray:
    """Pooled oriented mean per comparison (columns: COMPARISONS) of each seed's panel (rows)."""
    out = []
    for seed in seeds:
        key, answers = _panel(n_subjects, seed)
        scores = oriented_scores(answers, key)
        out.append([np.mean([v for g in scores[c].values() for v in g]) for c in COMPARISONS])
    return np.array(out)


def test_06_exercise_1_three_listeners_give_at_most_ten_resamples():
    """ANSWER (06 / 1, ``seed=1``): "Same planted preferences, another panel … a cluster
    bootstrap over 3 subjects has only 10 distinct resamples". Held as: seeds 0 and 1 give other
    answers on the same protocol; and the cluster bootstrap of each comparison of the seed-1
    panel takes at most C(3 + 3 − 1, 3) = 10 distinct values (the multisets of 3 listeners drawn
    from 3), counted over 1000 replicates."""
    (_, a0), (key, a1) = _panel(3, 0), _panel(3, 1)
    assert a0 != a1
    scores = oriented_scores(a1, key)
    assert len(scores[COMPARISONS[0]]) == 3
    for c in COMPARISONS:
        reps = bootstrap_means(list(scores[c].values()), np.random.default_rng(1), 1000)
        assert 1 <= np.unique(reps).size <= math.comb(3 + 3 - 1, 3), c


def test_06_exercise_2_four_times_the_listeners_halve_the_spread():
    """ANSWER (06 / 2, ``n_subjects=12``): "Four times the listeners should halve the intervals
    (1/√4). With 12 listeners … the means land near the planted values … Listeners s01–s03
    answer exactly as in the default run: the seed draws the same first three listeners."
    Held as: the first three listeners' answers of the 12-listener panel are those of the
    3-listener panel (seed 0); over 60 panels (seeds 0–59) the spread (sd) of each
    comparison's pooled mean with 12 listeners is 0.35–0.65 of the spread with 3, and the
    12-listener means average within 0.1 of the planted preference (the paper's Table 2; the
    spread of that average is about 0.02). ("Every comparison's interval now excludes 0" is the
    seed-0 run's: over seeds 0–9 all three intervals excluded 0 on 5 of 10, Original – Γ_gp's
    failing on the other 5; its words now say so.)"""
    (_, three), (_, twelve) = _panel(3, 0), _panel(12, 0)
    first = [a for a in twelve if a[0] in {"s01", "s02", "s03"}]
    assert first == three
    seeds = range(60)
    m3, m12 = _pooled_means(3, seeds), _pooled_means(12, seeds)
    ratio = m12.std(axis=0) / m3.std(axis=0)
    assert np.all((0.35 < ratio) & (ratio < 0.65)), ratio
    planted = np.array([PAPER_TABLE2[c] for c in COMPARISONS])
    assert np.all(np.abs(m12.mean(axis=0) - planted) < 0.1), m12.mean(axis=0)


# ------------------------------------------------------------------- 07: the learning curve


def test_07_exercise_1_stage_one_recovery_rises_with_more_speech(speakers):
    """ANSWER (07 / 1, ``n_seeds=3``): "What does change clearly with more speech is the *upper
    bound* … Stage-I recovery on the held-out story rises from 0.64 to 0.84". Held as, with the
    sweep's smoke settings (one EM restart of ≤ 10 iterations, seed = the speaker's seed) on
    the demo speakers of seeds 0–2, as the exercise's cells: Λ_g trained on the first 0.25 min
    of the training split (story1 and half of story2) and on all 0.5 min; the mean planted-
    gesture agreement on the held-out story4 is higher with 0.5 min. (Measured when written:
    0.68 → 0.82 over seeds 0–2, higher on 9 of seeds 0–9. The oracle_labels part of the answer
    needs the sweep's synthesis and evaluation: its text names the run.)"""
    recovery = {}
    for seed in (0, 1, 2):
        recs = speakers[seed]
        for minutes in (0.25, 0.5):
            left, train = int(round(minutes * 60 * POSE_FPS)), []
            for rec in recs[:3]:
                if left > 0:
                    train.append(rec["angles"][:left])
                    left -= train[-1].shape[0]
            model = models.train_gesture_model(train, fps=POSE_FPS, n_init=1, max_iter=10,
                                               random_state=seed)
            test = recs[3]
            labels = model.branch_labels(gesture_features(test["angles"]))
            recovery.setdefault(minutes, []).append(matched_agreement(test["gesture"], labels)[0])
    assert np.mean(recovery[0.5]) > np.mean(recovery[0.25]), recovery
