"""Issue 24's learned baseline ``neural`` on a reduced demo speaker (planted prosody → gesture
coupling): it beats its own shifted-prosody control on ε_e; on mismatched audio/pose pairs it
does not; it is seeded, deterministic, early-stopped, and round-trips as plain data.

Reduced demo: 3 × 30 s train + 1 × 30 s test (seed 0); Λ_g/Λ_p with 1 restart × 10 iterations
(the neural system does not use them; the bundle needs them); the network at its defaults
(at most 30 epochs, patience 6: ~2–7 s CPU of training on one thread); 5 draws, 300 bootstrap replicates.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from analysis import models
from analysis.__main__ import SYNTH_SYSTEMS, main
from analysis.corpus.io import read_pose_csv
from analysis.core.errors import ModelError, ParameterError
from analysis.corpus.manifest import load_manifest
from analysis.demo import build_demo_corpus
from analysis.evaluation.beyond import beyond_systems
from analysis.evaluation.registry import REGISTRY, SYSTEMS, system_names
from analysis.evaluation.synthesize import cli_systems, synthesize_system
from analysis.evaluation.table1 import HeldOutRecording, evaluate_systems
from analysis.evaluation.timing import beat_align, speech_speed_corr
from analysis.features.gesture import gesture_features
from analysis.features.prosody import extract_prosody, to_gesture_rate
from analysis.models.neural import NeuralProsodyModel, train_neural
from analysis.synthesis.generate import synthesize
from analysis.synthesis.neural import neural_angles
from analysis.synthesis.smoothing import smooth_angles

FIT = dict(n_init=1, max_iter=10)
NET = dict(max_epochs=30, patience=6)        # smoke size: the demo's best epoch is ~15
EVAL = dict(n_draws=5, n_boot=300)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    root = tmp_path_factory.mktemp("neuraldemo")
    corpus = load_manifest(build_demo_corpus(seed=0, duration_s=30.0, root=root / "corpus"))
    pf = {r.id: extract_prosody(r.audio_path, rng=np.random.default_rng([0, i]))
          for i, r in enumerate(corpus.recordings)}
    ang = {r.id: r.load_pose()[0] for r in corpus.train + corpus.test}
    train, test = [r.id for r in corpus.train], [r.id for r in corpus.test]
    lg = models.train_gesture_model([ang[k] for k in train], fps=30.0, random_state=0, **FIT)
    lp = models.train_prosody_model([pf[k].features for k in train], random_state=0, n_init=1,
                                    max_iter=3)   # only random_labels' CLI check reads Λ_p
    d = dict(pf=pf, ang=ang, train=train, test=test, lg=lg, lp=lp,
             audio={r.id: r.audio_path for r in corpus.recordings})
    d["bundle"] = _bundle(d, pf, seed=0)
    return d


def _p30(d, speech, k):
    return to_gesture_rate(speech[k].features, n_frames=d["ang"][k].shape[0], kind="features")


def _bundle(d, speech, seed):
    net = train_neural([_p30(d, speech, k) for k in d["train"]],
                       [gesture_features(d["ang"][k]) for k in d["train"]], random_state=seed,
                       **NET)
    mean = np.concatenate([d["ang"][k] for k in d["train"]]).mean(0).tolist()
    stats = models.label_statistics([d["lg"].branch_labels(gesture_features(d["ang"][k]))
                                     for k in d["train"]], d["lg"].n_branches)
    return models.ModelBundle(d["lg"], d["lp"], d["lg"], None, fps=30.0, mean_pose=mean,
                              label_stats=stats, neural=net)


def _held(d, speech, ids):
    return [HeldOutRecording(k, d["ang"][k], speech[k].features, active=speech[k].active)
            for k in ids]


def test_neural_beats_its_shifted_control_on_the_demo(demo):
    res = evaluate_systems(demo["bundle"], _held(demo, demo["pf"], demo["test"]),
                           train=_held(demo, demo["pf"], demo["train"]), seed=0,
                           systems=beyond_systems(("neural",), paper=False), **EVAL)
    d = res["differences_vs_shifted"]["neural"]
    assert d["euclidean"]["ci_high"] < 0, d["euclidean"]
    assert d["mahalanobis"]["ci_high"] < 0, d["mahalanobis"]
    assert set(d) >= {"speech_speed_gap", "speech_speed_gap_pitch", "beat_align"}


def test_neural_does_not_beat_its_shifted_control_on_mismatched_pairs(demo):
    """Pose of one recording with another's speech (training poses with a rotation of the
    training speech, the test pose with ``synth1``'s speech), the network retrained per seed."""
    pf, train, test = demo["pf"], demo["train"], demo["test"]
    significant = []
    for seed, rot in ((0, [1, 2, 0]), (1, [2, 0, 1])):
        speech = {train[i]: pf[train[j]] for i, j in enumerate(rot)}
        speech[test[0]] = pf["synth1"]
        res = evaluate_systems(_bundle(demo, speech, seed), _held(demo, speech, test),
                               train=_held(demo, speech, train), seed=seed,
                               systems=("neural", "neural_shifted"), **EVAL)
        significant.append(res["differences_vs_shifted"]["neural"]["euclidean"]["ci_high"] < 0)
    assert not any(significant), significant


def test_timing_columns_pool_to_the_direct_metrics(demo):
    """One recording, one draw: the bootstrap's pooled point estimates of the speech-timing
    differences equal the metrics computed directly on the kept motions (timing.py)."""
    k = demo["test"][0]
    res = evaluate_systems(demo["bundle"], _held(demo, demo["pf"], [k]),
                           train=_held(demo, demo["pf"], demo["train"]), seed=3,
                           systems=("neural", "neural_shifted"), n_draws=1, n_boot=100,
                           keep_motions=True)
    p30 = _p30(demo, demo["pf"], k)
    act = to_gesture_rate(demo["pf"][k].active, n_frames=p30.shape[0], kind="labels").astype(bool)
    ref = res["reference"]["original"]
    assert ref["speech_speed_corr"] == pytest.approx(
        speech_speed_corr(demo["ang"][k], p30[:, 2], act), abs=1e-9)
    gap, ba = {}, {}
    for s in ("neural", "neural_shifted"):
        mot = res["motions"][s][k][0]
        r = speech_speed_corr(mot, p30[:, 2], act)
        gap[s] = abs(r - ref["speech_speed_corr"])
        ba[s] = beat_align(mot, p30[:, 2], act)
        assert res["systems"][s]["speech_speed_gap"]["mean"] == pytest.approx(gap[s], abs=1e-9)
        assert res["systems"][s]["beat_align"]["mean"] == pytest.approx(ba[s], abs=1e-12)
        ra = speech_speed_corr(mot, p30[:, 2], act, pauses="quiet")
        assert res["systems"][s]["speech_speed_corr_all"]["mean"] == pytest.approx(ra, abs=1e-9)
    d = res["differences_vs_shifted"]["neural"]
    assert d["speech_speed_gap"]["mean"] == pytest.approx(gap["neural"] - gap["neural_shifted"],
                                                          abs=1e-9)
    assert d["beat_align"]["mean"] == pytest.approx(ba["neural"] - ba["neural_shifted"], abs=1e-9)


def test_training_is_seeded_deterministic_and_early_stopped(demo):
    xs = [_p30(demo, demo["pf"], k) for k in demo["train"]]
    ys = [gesture_features(demo["ang"][k]) for k in demo["train"]]
    kw = dict(max_epochs=12, patience=3)
    a = train_neural(xs, ys, random_state=5, **kw)
    b = train_neural(xs, ys, random_state=5, **kw)
    c = train_neural(xs, ys, random_state=6, **kw)
    for name in a.params_:
        np.testing.assert_array_equal(a.params_[name], b.params_[name])
    assert any(not np.array_equal(a.params_[n], c.params_[n]) for n in a.params_)
    h = a.history_
    assert h["epochs"] <= 12 and h["best_epoch"] < h["epochs"]
    # the kept parameters are those of the best held-out epoch: recompute its NLL from predict()
    nll, n = 0.0, 0
    for x, y in zip(xs, ys):
        v = max(1, int(round(a.held_out * x.shape[0])))
        mu, var = a.predict(x)
        z = (y - mu)[-v:] / a.y_scale_
        s2 = var[-v:] / a.y_scale_ ** 2
        nll += 0.5 * np.mean(np.log(s2) + z ** 2 / s2) * v
        n += v
    # predict sees the whole recording (context across the split edge), training the tail alone
    assert nll / n == pytest.approx(min(h["val_nll"]), abs=0.05)
    assert h["val_nll"][h["best_epoch"]] == min(h["val_nll"])


def test_samples_move_like_the_original_not_like_the_mean_pose(demo):
    """Draws keep the original's amount of motion (not a head near the mean pose), and two
    draws differ (the per-frame Gaussian is sampled, not its mean taken)."""
    k = demo["test"][0]
    p30, true = _p30(demo, demo["pf"], k), smooth_angles(demo["ang"][k])
    a = neural_angles(demo["bundle"], p30, np.random.default_rng(0))
    b = neural_angles(demo["bundle"], p30, np.random.default_rng(1))
    amount = np.linalg.norm(a.std(axis=0)) / np.linalg.norm(true.std(axis=0))
    assert 0.5 < amount < 1.5, (a.std(axis=0), true.std(axis=0))
    assert np.std(a - b) > 0.05
    mean = neural_angles(demo["bundle"], p30, None, method="mlpg")
    np.testing.assert_array_equal(mean, neural_angles(demo["bundle"], p30, None, method="mlpg"))


def test_bundle_round_trip_old_bundles_and_shape_checks(demo, tmp_path):
    b = demo["bundle"]
    b.save(tmp_path / "models")
    back = models.ModelBundle.load(tmp_path / "models")
    x = _p30(demo, demo["pf"], demo["test"][0])
    for u, v in zip(b.neural.predict(x), back.neural.predict(x)):
        np.testing.assert_array_equal(u, v)
    # a bundle without the baseline (every run before issue 24) loads with neural=None
    for f in ("neural.npz", "neural.json"):
        (tmp_path / "models" / f).rename(tmp_path / f)
    assert models.ModelBundle.load(tmp_path / "models").neural is None
    with pytest.raises(ModelError, match="no neural baseline"):
        neural_angles(models.ModelBundle.load(tmp_path / "models"), x, 0)
    # wrong shapes in the spec: refused with the file named
    meta = json.loads((tmp_path / "neural.json").read_text())
    meta["spec"]["channels"] = 16
    (tmp_path / "neural.json").write_text(json.dumps(meta))
    with pytest.raises(ModelError, match="neural.npz does not match the architecture"):
        NeuralProsodyModel.load(tmp_path / "neural")
    with pytest.raises(ParameterError, match="shape \\(n_frames, 3\\)"):
        b.neural.predict(x[:, :2])
    with pytest.raises(ParameterError, match="unknown neural parameters"):
        train_neural([x], [gesture_features(demo["ang"][demo["test"][0]])], width=3)


def test_neural_is_registered_selectable_and_not_default():
    assert REGISTRY["neural_shifted"].shifted_of == "neural"
    assert REGISTRY["neural"].prosody_driven
    assert system_names(default_only=True) == SYSTEMS
    assert beyond_systems(("neural",), paper=False) == ("neural", "neural_shifted")


def test_synthesize_cli_offers_every_registered_system(demo, tmp_path, capsys):
    assert SYNTH_SYSTEMS == cli_systems()
    demo["bundle"].save(tmp_path / "models")
    audio = demo["audio"][demo["test"][0]]
    for system in ("neural", "neural_shifted", "mean_pose", "random_labels"):
        out = tmp_path / f"{system}.csv"
        assert main(["synthesize", "--models", str(tmp_path / "models"), "--audio", str(audio),
                     "--out", str(out), "--system", system, "--seed", "4"]) == 0
        angles = read_pose_csv(out)[0]
        direct = synthesize_system(audio, demo["bundle"], system, rng=4).angles
        np.testing.assert_allclose(angles, direct, atol=1e-4)   # the csv's decimals
    # the paper's systems are exactly what synthesize() made before
    np.testing.assert_array_equal(synthesize_system(audio, demo["bundle"], "random_labels", 4).angles,
                                  synthesize(audio, demo["bundle"], rng=4, system="random_labels").angles)
    # neural's shifted control is neural on rolled speech: the motion differs
    a = synthesize_system(audio, demo["bundle"], "neural", rng=4).angles
    b = synthesize_system(audio, demo["bundle"], "neural_shifted", rng=4).angles
    assert np.abs(a - b).mean() > 0.1
    code = main(["synthesize", "--models", str(tmp_path / "models"), "--audio", str(audio),
                 "--out", str(tmp_path / "o.csv"), "--system", "oracle_labels"])
    assert code == 2 and "true motion" in capsys.readouterr().err
