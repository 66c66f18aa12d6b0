"""Stage training over a corpus, the model bundle, synthesis (§4) and the systems of Table 1."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

from analysis import models
from analysis.__main__ import main
from analysis.core.errors import AnalysisWarning, ModelError, ParameterError
from analysis.corpus.bvh import read_bvh
from analysis.corpus.manifest import load_manifest
from analysis.demo import build_demo_corpus
from analysis.evaluation import registry
from analysis.evaluation.crossval import fold_splits, make_folds, train_bundle
from analysis.evaluation.registry import SYSTEMS
from analysis.evaluation.report import format_table1, verdicts
from analysis.evaluation.table1 import (METRICS, HeldOutRecording, evaluate_folds, evaluate_systems,
                                        fit_fixed_cca_weights)
from analysis.features.gesture import gesture_features
from analysis.features.prosody import extract_prosody
from analysis.synthesis.generate import generate_angles, random_gesture_labels, synthesize

FIT = dict(n_init=1, max_iter=15)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A bundle trained on the smoke-size demo corpus (quick EM settings)."""
    root = tmp_path_factory.mktemp("demo")
    corpus = load_manifest(build_demo_corpus(seed=0, duration_s=10.0, root=root / "corpus"))
    pf = {r.id: extract_prosody(r.audio_path, rng=np.random.default_rng([0, i]))
          for i, r in enumerate(corpus.recordings)}
    ang = {r.id: r.load_pose()[0] for r in corpus.train + corpus.test}
    lg = models.train_gesture_model([ang[r.id] for r in corpus.train], fps=30.0, random_state=0,
                                   **FIT)
    lp = models.train_prosody_model([pf[r.id].features for r in corpus.train], random_state=0, **FIT)
    lab = {r.id: (lg.branch_labels(gesture_features(ang[r.id])),
                  models.prosody_labels_at_gesture_rate(lp, pf[r.id].features, ang[r.id].shape[0],
                                                       fps=30.0))
           for r in corpus.train + corpus.test}
    gg = models.train_joint_model([models.joint_label_stream(*lab[r.id]) for r in corpus.train],
                                  n_gesture=5, n_prosody=5, random_state=0, **FIT)
    io = models.train_iohmm([lab[r.id][1] for r in corpus.train], [lab[r.id][0] for r in corpus.train],
                            n_prosody=5, n_gesture=5, random_state=0, **FIT)
    bundle = models.ModelBundle(
        lg, lp, gg, io, prosody_params={}, fps=30.0,
        mean_pose=np.concatenate([ang[r.id] for r in corpus.train]).mean(0).tolist(),
        label_stats=models.label_statistics([lab[r.id][0] for r in corpus.train], 5))
    return dict(corpus=corpus, bundle=bundle, prosody=pf, angles=ang, labels=lab, root=root)


def test_label_statistics_exact():
    stats = models.label_statistics([np.array([0, 0, 1, 1, 1, 0]), np.array([1, 1])], 2)
    assert stats["durations"] == [[2, 1], [3, 2]]
    # first segments: label 0 once, label 1 once, plus 0.5 smoothing each
    assert stats["first"] == [0.5, 0.5]
    # transitions 0→1 once, 1→0 once; diagonal is structurally zero
    assert stats["transitions"] == [[0.0, 1.0], [1.0, 0.0]]


def test_joint_label_stream_checks_lengths():
    with pytest.raises(ModelError, match="equally long"):
        models.joint_label_stream(np.zeros(5, int), np.zeros(4, int))


def test_bundle_round_trip(trained, tmp_path):
    b = trained["bundle"]
    b.save(tmp_path / "models")
    b2 = models.ModelBundle.load(tmp_path / "models")
    audio = trained["corpus"].test[0].audio_path
    m1 = synthesize(audio, b, rng=5)
    m2 = synthesize(audio, b2, rng=5)
    np.testing.assert_array_equal(m1.angles, m2.angles)


def test_bundle_load_errors(tmp_path):
    with pytest.raises(ModelError, match="does not exist"):
        models.ModelBundle.load(tmp_path / "nope")
    (tmp_path / "half").mkdir()
    with pytest.raises(ModelError, match="bundle.json is missing"):
        models.ModelBundle.load(tmp_path / "half")


def test_synthesis_is_seeded_and_sized(trained):
    b, rec = trained["bundle"], trained["corpus"].test[0]
    a = synthesize(rec.audio_path, b, rng=1)
    again = synthesize(rec.audio_path, b, rng=1)
    other = synthesize(rec.audio_path, b, rng=2)
    np.testing.assert_array_equal(a.angles, again.angles)
    assert not np.allclose(a.angles, other.angles)
    n_pose = trained["angles"][rec.id].shape[0]
    assert abs(a.angles.shape[0] - n_pose) <= 1
    assert a.angles.shape[1] == 3 and np.isfinite(a.angles).all()
    # every segment is long enough for its branch, and segments tile the stream
    lengths = [stop - start for start, stop, _ in a.segments]
    assert sum(lengths) == a.angles.shape[0] and min(lengths) >= b.lambda_g.n_states


def test_generated_angles_are_continuous(trained):
    """Across segment boundaries the jump is no larger than inside segments (delta-consistent)."""
    b = trained["bundle"]
    labels = np.repeat([0, 1, 2, 3, 4, 0], 40)
    raw, lab = generate_angles(b.lambda_g, labels, np.random.default_rng(0), method="sample")
    steps = np.linalg.norm(np.diff(raw, axis=0), axis=1)
    bounds = np.flatnonzero(np.diff(lab)) 
    inside = np.delete(steps, bounds)
    assert steps[bounds].max() <= 4 * np.percentile(inside, 99) + 1e-9
    mean_traj, _ = generate_angles(b.lambda_g, labels, np.random.default_rng(0), method="mlpg")
    # the ML trajectory is smoother than a draw from the trajectory model
    assert np.abs(np.diff(mean_traj, 2, axis=0)).mean() < np.abs(np.diff(raw, 2, axis=0)).mean()


def test_too_short_speech_is_a_clear_error(trained):
    with pytest.raises(ParameterError, match="at least 10 frames"):
        generate_angles(trained["bundle"].lambda_g, np.zeros(5, int), np.random.default_rng(0))


def test_random_labels_follow_training_durations(trained):
    stats = {"first": [1.0, 0.0], "transitions": [[0.0, 1.0], [1.0, 0.0]],
             "durations": [[3], [5]]}
    lab = random_gesture_labels(stats, 20, np.random.default_rng(0))
    np.testing.assert_array_equal(lab, [0] * 3 + [1] * 5 + [0] * 3 + [1] * 5 + [0] * 3 + [1])


def _held_out(trained, recs):
    return [HeldOutRecording(r.id, trained["angles"][r.id], trained["prosody"][r.id].features,
                             active=trained["prosody"][r.id].active) for r in recs]


def test_evaluate_systems_schema_and_controls(trained):
    b, corpus = trained["bundle"], trained["corpus"]
    tests, train = _held_out(trained, corpus.test), _held_out(trained, corpus.train)
    with pytest.warns(AnalysisWarning, match="shifted controls"):
        res = evaluate_systems(b, tests, train=train, n_draws=2, seed=0, n_boot=200,
                               keep_motions=True)
    assert set(res["systems"]) == set(SYSTEMS)
    for s, metrics in res["systems"].items():
        assert set(metrics) == set(METRICS)
        assert all(np.isfinite(v["mean"]) and v["std"] >= 0 for v in metrics.values())
    mp = res["systems"]["mean_pose"]
    assert mp["euclidean"]["std"] == 0 and mp["jerk"]["mean"] == 0 and mp["cca"]["mean"] == 0
    # the gap is |cca − cca_original| with the original scored under the same fixed weights
    assert mp["cca_gap"]["mean"] == pytest.approx(abs(res["reference"]["original"]["cca"]))
    # ε_e of mean_pose, computed independently
    rec = corpus.test[0]
    want = np.linalg.norm(trained["angles"][rec.id] - np.asarray(b.mean_pose), axis=1).mean()
    assert mp["euclidean"]["mean"] == pytest.approx(want)
    # the difference table's point estimate equals the difference of the Table 1 means
    d = res["differences"]["mean_pose"]["euclidean"]
    assert d["mean"] == pytest.approx(res["systems"]["joint_hmm"]["euclidean"]["mean"] - want)
    assert d["ci_low"] <= d["mean"] <= d["ci_high"] and 0 < d["p_value"] <= 1
    assert set(res["differences"]) == set(SYSTEMS) - {"joint_hmm"}
    assert set(res["differences_vs_shifted"]) == {"joint_hmm", "iohmm"}
    # the smoothed original is far smoother than the raw (noisy) one
    assert res["reference"]["original"]["jerk_smoothed"] < res["reference"]["original"]["jerk"]
    with pytest.warns(AnalysisWarning):
        again = evaluate_systems(b, tests, train=train, n_draws=2, seed=0, n_boot=200)
    res.pop("motions")
    assert json.dumps(res, sort_keys=True) == json.dumps(again, sort_keys=True)
    table = format_table1(res, corpus.name)
    assert f"{res['systems']['joint_hmm']['euclidean']['mean']:.3f}" in table
    assert "shifted_prosody" in table and "iohmm_shifted" in table
    # the sentence follows the interval: mean_pose's ε_e difference decides "beats"/"LOSES to"
    d = res["differences"]["mean_pose"]["euclidean"]
    word = "beats" if d["ci_high"] < 0 else "LOSES to" if d["ci_low"] > 0 else "does NOT beat"
    assert f"joint_hmm {word}" in next(v for v in verdicts(res) if "mean_pose on ε_e" in v)


def test_table1_motion_is_the_motion_notebook_04_exports(trained):
    """Draw 0 of joint_hmm for test recording 0 is synthesize(audio, rng=default_rng([seed, 0])):
    the gap noise is redrawn per draw exactly as extract_prosody draws it."""
    b, corpus = trained["bundle"], trained["corpus"]
    tests, train = _held_out(trained, corpus.test), _held_out(trained, corpus.train)
    with pytest.warns(AnalysisWarning):
        res = evaluate_systems(b, tests, train=train, n_draws=2, seed=7, n_boot=200,
                               systems=("joint_hmm", "random_labels"), keep_motions=True)
    rec = corpus.test[0]
    exported = synthesize(rec.audio_path, b, rng=np.random.default_rng([7, 0]))
    np.testing.assert_array_equal(res["motions"]["joint_hmm"][rec.id][0], exported.angles)
    exported_random = synthesize(rec.audio_path, b, rng=np.random.default_rng([7, 0]),
                                 system="random_labels")
    np.testing.assert_array_equal(res["motions"]["random_labels"][rec.id][0],
                                  exported_random.angles)
    # a new gap fill per draw: draws differ
    assert not np.allclose(res["motions"]["joint_hmm"][rec.id][0],
                           res["motions"]["joint_hmm"][rec.id][1])


def test_evaluate_systems_bad_input(trained):
    train = _held_out(trained, trained["corpus"].train)
    with pytest.raises(ParameterError, match="no test recordings"):
        evaluate_systems(trained["bundle"], [], train=train, n_draws=1)
    t = _held_out(trained, trained["corpus"].test)
    with pytest.raises(ParameterError, match="unknown systems"):
        evaluate_systems(trained["bundle"], t, train=train, systems=("best",))
    with pytest.raises(ParameterError, match="train= is empty"):
        evaluate_systems(trained["bundle"], t, train=[])


def test_head_motion_exports(trained, tmp_path):
    m = synthesize(trained["corpus"].test[0].audio_path, trained["bundle"], rng=0)
    m.to_csv(tmp_path / "m.csv")
    m.to_bvh(tmp_path / "m.bvh")
    angles, fps = read_bvh(tmp_path / "m.bvh")
    assert fps == pytest.approx(30.0) and angles.shape == m.angles.shape
    np.testing.assert_allclose(angles, m.angles, atol=1e-5)


# --------------------------------------------------------------------------- corrupt models (issue 8)

@pytest.fixture
def saved_run(trained, tmp_path):
    """A run folder with params.yaml and the bundle in models/."""
    run = tmp_path / "myrun"
    trained["bundle"].save(run / "models")
    (run / "params.yaml").write_text("manifest: /data/corpus.yaml\nseed: 3\nsmoke: true\n")
    return run


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty"])
@pytest.mark.parametrize("name", ["lambda_g", "gamma_gp", "iohmm"])
def test_corrupt_model_file_names_the_file_and_the_run(saved_run, name, damage):
    npz = saved_run / "models" / f"{name}.npz"
    b = npz.read_bytes()
    npz.write_bytes({"truncate": b[:len(b) // 2], "garbage": b"\0" * 100 + b[100:],
                     "empty": b""}[damage])
    with pytest.raises(ModelError) as info:
        models.ModelBundle.load(saved_run / "models")
    msg = str(info.value)
    assert str(npz) in msg and f"retrain run {saved_run}" in msg, msg
    assert f"--manifest /data/corpus.yaml --out {saved_run} --force --smoke --seed 3" in msg


def test_corrupt_bundle_json(saved_run):
    (saved_run / "models" / "bundle.json").write_text('{"version": 1, "fps": ')
    with pytest.raises(ModelError, match=r"bundle.json cannot be read.*retrain run"):
        models.ModelBundle.load(saved_run / "models")


def test_synthesize_cli_reports_a_truncated_model(saved_run, trained, tmp_path, capsys):
    npz = saved_run / "models" / "lambda_p.npz"
    npz.write_bytes(npz.read_bytes()[:200])
    audio = trained["corpus"].synth[0].audio_path
    code = main(["synthesize", "--models", str(saved_run / "models"), "--audio", str(audio),
                 "--out", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    assert code == 2 and "lambda_p.npz" in err and "retrain run" in err
    assert "Traceback" not in err and not (tmp_path / "o.csv").exists()


def _resampled(angles: np.ndarray, src: float, dst: float) -> np.ndarray:
    """``angles`` at the instants k/dst, k = 0.. within the recording (np.interp per axis: a
    resampler independent of the package's to_gesture_rate)."""
    t_src = np.arange(angles.shape[0]) / src
    t_dst = np.arange(int(np.floor(t_src[-1] * dst + 1e-9)) + 1) / dst
    return np.stack([np.interp(t_dst, t_src, angles[:, j]) for j in range(angles.shape[1])], 1)


def test_a_25_fps_corpus_gets_the_cca_of_its_30_fps_original(trained):
    """The fixed CCA weights are fitted at the models' frame rate (issue 19: they were fitted at
    30 fps whatever the corpus, so a 25 fps corpus paired prosody frame k, at k/30 s, with pose
    frame k, at k/25 s). Oracle: the same recordings resampled from 30 to 25 fps give the same
    canonical correlation, on the training split and on the held-out recording.

    The angles are first band-limited (Gaussian, σ = 2 frames = 67 ms; its gain at the 12.5 Hz
    Nyquist rate of 25 fps is ~1e-6): without that, resampling the demo head's frame-to-frame
    jitter by linear interpolation low-passes the velocity and raises ρ (0.22 → 0.31, as much as
    a 2-tap average at 30 fps does), a property of resampling, not of the code under test. On
    the band-limited motion the two rates differ only by their frame grid: measured ≤ 0.003 in
    ρ (σ = 1–3 frames, 10 s and 25 s demo corpora), so the tolerance 0.02 leaves a 7× margin and
    stays well below the error of fitting at the wrong rate (0.37 in ρ, 0.10 held out, checked
    below so the test can fail).
    """
    corpus, pf = trained["corpus"], trained["prosody"]
    smooth = {k: gaussian_filter1d(a, 2.0, axis=0, mode="nearest")
              for k, a in trained["angles"].items()}

    def held(recs, fps):
        return [HeldOutRecording(r.id, _resampled(smooth[r.id], 30.0, fps), pf[r.id].features,
                                 pf[r.id].rate, pf[r.id].active) for r in recs]

    tr30, te30 = held(corpus.train, 30.0), held(corpus.test, 30.0)
    tr25, te25 = held(corpus.train, 25.0), held(corpus.test, 25.0)
    assert tr25[0].angles.shape[0] == 250 and tr30[0].angles.shape[0] == 300
    np.testing.assert_allclose(tr30[0].angles, smooth[corpus.train[0].id])
    w30, w25 = fit_fixed_cca_weights(tr30, fps=30.0), fit_fixed_cca_weights(tr25, fps=25.0)
    assert w25.rho == pytest.approx(w30.rho, abs=0.02)
    assert abs(fit_fixed_cca_weights(tr25, fps=30.0).rho - w30.rho) > 0.2   # the old pairing
    b25 = train_bundle({h.id: h.angles for h in tr25 + te25}, {h.id: h.prosody for h in tr25},
                       [h.id for h in tr25], stage1=FIT, stage2=FIT, seed=0, fps=25.0)
    with pytest.warns(AnalysisWarning, match="shifted controls"):
        r30 = evaluate_systems(trained["bundle"], te30, train=tr30, n_draws=1, n_boot=100,
                               systems=("mean_pose",))
        r25 = evaluate_systems(b25, te25, train=tr25, n_draws=1, n_boot=100,
                               systems=("mean_pose",))
    c30, c25 = r30["reference"]["original"]["cca"], r25["reference"]["original"]["cca"]
    assert c25 == pytest.approx(c30, abs=0.02) and c30 > 0.2

def test_registering_a_prosody_driven_system_adds_its_shifted_control(trained):
    b, corpus = trained["bundle"], trained["corpus"]
    seen = []

    def labels(inp):
        seen.append(inp.shift_frames)
        return inp.prosody_labels % b.lambda_g.n_branches

    try:
        registry.register_system("echo", registry.label_system(labels), prosody_driven=True)
        assert registry.REGISTRY["echo_shifted"].shifted_of == "echo"
        with pytest.raises(ParameterError, match="already registered"):
            registry.register_system("echo", registry.label_system(labels), prosody_driven=True)
        with pytest.warns(AnalysisWarning):
            res = evaluate_systems(b, _held_out(trained, corpus.test),
                                   train=_held_out(trained, corpus.train), n_draws=2, n_boot=200,
                                   systems=("joint_hmm", "echo", "echo_shifted"))
        assert set(res["differences_vs_shifted"]) == {"echo"}  # shifted_prosody not asked for
        assert set(res["differences"]) == {"echo", "echo_shifted"}
        # the real system sees the real timing, its control a shift of 1/3..2/3 of 10 s
        assert seen[0] == 0 and 333 <= seen[1] <= 667
    finally:
        registry.REGISTRY.pop("echo", None)
        registry.REGISTRY.pop("echo_shifted", None)


def test_fold_splits_hold_every_recording_out_once():
    ids = [f"r{i}" for i in range(7)]
    for folds in (2, 3, 7, -1):
        splits = fold_splits(ids, folds, seed=3)
        held = [i for _, te in splits for i in te]
        assert sorted(held) == sorted(ids) and len(held) == len(ids)
        for tr, te in splits:
            assert set(tr).isdisjoint(te) and set(tr) | set(te) == set(ids) and tr
    assert len(fold_splits(ids, -1)) == 7
    assert fold_splits(ids, 0, train=["r0"], test=["r1"]) == [(["r0"], ["r1"])]
    assert fold_splits(ids, 3, seed=1) == fold_splits(ids, 3, seed=1)
    for bad in (1, 8, -2, True):
        with pytest.raises(ParameterError, match="folds"):
            fold_splits(ids, bad)


def test_two_fold_cross_validation_trains_per_fold_and_pools(trained):
    """Each fold's models are trained on its own recordings only: the held-out recording's
    labels never reach Γ_gp; Table 1 pools all four recordings."""
    corpus = trained["corpus"]
    recs = _held_out(trained, corpus.train + corpus.test)
    quick = dict(n_init=1, max_iter=15)
    folds = make_folds(recs, 2, stage1=quick, stage2=quick, seed=0, fps=30.0)
    assert len(folds) == 2 and all(len(f.train) == 2 and len(f.test) == 2 for f in folds)
    # fold 0's mean pose is the mean of its own training angles
    want = np.concatenate([r.angles for r in folds[0].train]).mean(0)
    np.testing.assert_allclose(folds[0].models.mean_pose, want)
    assert folds[0].models.mean_pose != folds[1].models.mean_pose
    with pytest.warns(AnalysisWarning):
        res = evaluate_folds(folds, n_draws=2, n_boot=200, systems=("joint_hmm", "mean_pose",
                                                                    "shifted_prosody"))
    assert sorted(res["test"]) == sorted(r.id for r in recs)
    assert [f["test"] for f in res["per_fold"]] == [[r.id for r in f.test] for f in folds]
    # pooled ε_e of mean_pose = frame-weighted mean of the per-fold values (equal lengths here)
    per = [f["systems"]["mean_pose"]["euclidean"]["mean"] for f in res["per_fold"]]
    assert res["systems"]["mean_pose"]["euclidean"]["mean"] == pytest.approx(np.mean(per))
    assert set(res["differences_vs_shifted"]) == {"joint_hmm"}


def _saved(model, path):
    model.save(path)
    hyper = json.loads(path.with_suffix(".json").read_text())
    hyper["hyper_parameters"].pop("n_jobs")  # threads only: given here, so compared apart
    return path.with_suffix(".npz").read_bytes(), hyper


@pytest.mark.parametrize("n_jobs", (2, 1))
def test_stage1_side_by_side_is_the_two_fits_in_a_row(trained, n_jobs, tmp_path):
    """``train_stage1`` (Λ_g and Λ_p on two threads with n_jobs=2, one after the other with 1)
    against the fixture's ``train_gesture_model`` then ``train_prosody_model``: the same arrays,
    byte for byte in the saved files, the same log-likelihood path, and ``n_jobs`` as given."""
    c = trained["corpus"]
    lg, lp = models.train_stage1(
        [trained["angles"][r.id] for r in c.train], [trained["prosody"][r.id].features for r in c.train],
        fps=30.0, gesture=dict(random_state=0, **FIT), prosody_model=dict(random_state=0, **FIT),
        n_jobs=n_jobs)
    b = trained["bundle"]
    for name, got, want in (("g", lg, b.lambda_g), ("p", lp, b.lambda_p)):
        assert got.monitor_ == want.monitor_
        assert _saved(got, tmp_path / f"{name}_got") == _saved(want, tmp_path / f"{name}_want")
        assert got.n_jobs == n_jobs


def test_stage1_side_by_side_raises_either_fits_error(trained):
    c = trained["corpus"]
    angles = [trained["angles"][r.id] for r in c.train]
    with pytest.raises(ModelError, match="n_jobs once"):
        models.train_stage1(angles, [], fps=30.0, gesture=dict(n_jobs=2))
    with pytest.raises(ModelError):  # Λ_p of nothing: its own error, after Λ_g has finished
        models.train_stage1(angles, [], fps=30.0, gesture=dict(random_state=0, **FIT),
                            prosody_model=dict(random_state=0, **FIT), n_jobs=2)


@pytest.mark.parametrize("n_jobs", (2, 1))
def test_stage2_side_by_side_is_the_two_fits_in_a_row(trained, n_jobs, tmp_path):
    """``train_stage2`` (Γ_gp and the IOHMM on two threads with n_jobs=2, in a row with 1)
    against the fixture's ``train_joint_model`` then ``train_iohmm``: the same models, their saved
    files byte for byte (Γ_gp's ``n_jobs`` apart, as given)."""
    c, lab, b = trained["corpus"], trained["labels"], trained["bundle"]
    gg, io = models.train_stage2(
        [models.joint_label_stream(*lab[r.id]) for r in c.train], [lab[r.id][1] for r in c.train],
        [lab[r.id][0] for r in c.train], n_gesture=5, n_prosody=5,
        joint=dict(random_state=0, **FIT), iohmm=dict(random_state=0, **FIT), n_jobs=n_jobs)
    assert gg.monitor_ == b.gamma_gp.monitor_ and gg.n_jobs == n_jobs
    assert _saved(gg, tmp_path / "gg_got") == _saved(b.gamma_gp, tmp_path / "gg_want")
    io.save(tmp_path / "io_got")
    b.iohmm.save(tmp_path / "io_want")
    assert io.monitor_ == b.iohmm.monitor_
    for a, w in zip(sorted(tmp_path.glob("io_got*")), sorted(tmp_path.glob("io_want*"))):
        assert a.read_bytes() == w.read_bytes(), a.name
    assert sorted(tmp_path.glob("io_got*"))


def test_train_bundle_reuses_a_given_gesture_model_bit_for_bit(trained, tmp_path):
    """``train_bundle(lambda_g=...)`` with the Λ_g of the same angles, on re-paired audio (each
    training pose with the next training recording's prosody: the mismatched-pairs control):
    the bundle a full refit gives, every model's saved files byte for byte. The oracle is the
    refit; the fixture's Λ_g (fitted on its own) is the refit's too."""
    c, b = trained["corpus"], trained["bundle"]
    ids = [r.id for r in c.train]
    repaired = {i: trained["prosody"][ids[(k + 1) % len(ids)]].features for k, i in enumerate(ids)}
    kw = dict(stage1=FIT, stage2=FIT, seed=0, fps=30.0)
    full = train_bundle(trained["angles"], repaired, ids, **kw)
    reused = train_bundle(trained["angles"], repaired, ids, lambda_g=b.lambda_g, **kw)
    assert reused.lambda_g is b.lambda_g
    assert _saved(full.lambda_g, tmp_path / "g_full") == _saved(b.lambda_g, tmp_path / "g_fixture")
    for name in ("lambda_p", "gamma_gp"):
        assert (_saved(getattr(reused, name), tmp_path / f"{name}_reused")
                == _saved(getattr(full, name), tmp_path / f"{name}_full")), name
    reused.iohmm.save(tmp_path / "io_reused")
    full.iohmm.save(tmp_path / "io_full")
    pairs = list(zip(sorted(tmp_path.glob("io_reused*")), sorted(tmp_path.glob("io_full*"))))
    assert pairs and all(a.read_bytes() == w.read_bytes() for a, w in pairs)
    assert reused.mean_pose == full.mean_pose
    assert json.dumps(reused.label_stats, default=np.ndarray.tolist) == json.dumps(
        full.label_stats, default=np.ndarray.tolist)
    with pytest.raises(ParameterError, match="5 branches × 10 states, the settings ask for 5 × 4"):
        train_bundle(trained["angles"], repaired, ids, lambda_g=b.lambda_g,
                     **{**kw, "stage1": {**FIT, "gesture_states": 4}})
