"""Step-iii variants (issue 11): windowed prosody, the hybrid Viterbi, the classifier, the
regression, the lag search, the lagged demo speaker; each against an independent oracle."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from analysis.demo import build_demo_corpus, generate_recording
from analysis.core.errors import FeatureError, ModelError, ParameterError
from analysis.features.windows import delayed, window_offsets, windowed_prosody
from analysis.hmm.parallel import ParallelHMM
from analysis.core.labels import mutual_information
from analysis.models.variants import (ProsodyClassifier, ProsodyRegression, Step3Models, label_lag_profile, positional_symbols, train_step3)
from analysis.synthesis.beyond import hybrid_viterbi, scaled_log_likelihoods


# ------------------------------------------------------------------------- windowed prosody


def test_windowed_prosody_matches_a_loop(rng):
    X = rng.normal(size=(40, 3))
    half, stride, lag = 7, 3, 4
    W = windowed_prosody(X, half_width=half, stride=stride, lag=lag)
    offs = window_offsets(half, stride)
    assert offs.tolist() == [-6, -3, 0, 3, 6]
    for t in range(40):
        row = []
        for o in offs:
            row.extend(X[min(max(t + o - lag, 0), 39)])
        np.testing.assert_array_equal(W[t], row)


def test_delayed_and_errors():
    assert delayed(np.arange(5), 2).tolist() == [0, 0, 0, 1, 2]
    assert delayed(np.arange(5), 0).tolist() == [0, 1, 2, 3, 4]
    with pytest.raises(FeatureError, match="lag"):
        delayed(np.arange(5), 1.5)
    with pytest.raises(FeatureError, match="NaN"):
        windowed_prosody(np.full((5, 3), np.nan))
    with pytest.raises(FeatureError, match="half_width"):
        windowed_prosody(np.zeros((5, 3)), half_width=-1)


# ------------------------------------------------------------------------- hybrid Viterbi


def _tiny_lambda_g():
    # M = 2 branches of N = 2 states; Gaussian means only to make a fitted-looking model
    return ParallelHMM.from_params(np.array([0.6, 0.3, 0.8, 0.5]), np.array([0.7, 0.3]),
                                   means=np.zeros((4, 1)), covars=np.ones((4, 1, 1)), n_states=2)


def test_hybrid_viterbi_equals_brute_force(rng):
    lam = _tiny_lambda_g()
    T = 7
    post = rng.dirichlet([1.0, 1.0], size=T)
    prior = np.array([0.4, 0.6])
    score, path = hybrid_viterbi(lam, post, prior)
    A, pi, end = lam.transmat_, lam.startprob_, lam.endprob_
    logb = np.log(post / prior)  # scaled likelihood of branch m = k // N
    best, arg = -np.inf, None
    for p in itertools.product(range(4), repeat=T):  # all 4^7 state paths
        w = pi[p[0]] * end[p[-1]] * np.prod([A[a, b] for a, b in zip(p[:-1], p[1:])])
        if w == 0:
            continue
        s = np.log(w) + sum(logb[t, k // 2] for t, k in enumerate(p))
        if s > best:
            best, arg = s, p
    assert score == pytest.approx(best, rel=1e-10)
    assert path.tolist() == list(arg)


def test_hybrid_viterbi_gives_gesture_length_runs():
    # frame-wise posteriors that flicker every frame: Λ_g's branches still force runs >= N
    lam = ParallelHMM.from_params(np.full(10, 0.5), np.array([0.5, 0.5]), means=np.zeros((10, 1)),
                                  covars=np.ones((10, 1, 1)), n_states=5)
    post = np.tile([[0.6, 0.4], [0.4, 0.6]], (20, 1))
    post[:20] = [0.9, 0.1]
    post[20:] = np.where(np.arange(20)[:, None] % 2 == 0, [0.45, 0.55], [0.55, 0.45])
    post[30:] = [0.05, 0.95]
    _, path = hybrid_viterbi(lam, post, np.array([0.5, 0.5]))
    labels = path // 5
    runs = np.diff(np.flatnonzero(np.diff(np.r_[-1, labels, -1]) != 0))
    assert runs.min() >= 5
    assert labels[0] == 0 and labels[-1] == 1


def test_scaled_log_likelihoods_and_errors():
    ll = scaled_log_likelihoods([[0.5, 0.5]], [0.25, 0.75], 3)
    np.testing.assert_allclose(ll, [[np.log(2)] * 3 + [np.log(2 / 3)] * 3])
    with pytest.raises(ParameterError, match="fewer than one gesture branch"):
        hybrid_viterbi(_tiny_lambda_g(), np.full((1, 2), 0.5), np.array([0.5, 0.5]))
    with pytest.raises(ParameterError, match="shape"):
        hybrid_viterbi(_tiny_lambda_g(), np.full((5, 3), 1 / 3), np.ones(3) / 3)


# ------------------------------------------------------------------------- classifier


def _planted_softmax(rng, T, W, b, half=3, stride=3):
    X = rng.normal(size=(T, 2))
    Z = windowed_prosody(X, half_width=half, stride=stride) @ W.T + b
    P = np.exp(Z - Z.max(1, keepdims=True))
    P /= P.sum(1, keepdims=True)
    y = (rng.random((T, 1)) > P.cumsum(1)).sum(1)
    return X, y, P


def test_classifier_posteriors_sum_to_one_and_are_calibrated(rng):
    W = rng.normal(scale=0.8, size=(4, 6))
    b = np.array([0.3, -0.2, 0.0, 0.4])
    Xtr, ytr, _ = _planted_softmax(rng, 6000, W, b)
    Xte, yte, Pte = _planted_softmax(rng, 6000, W, b)
    clf = ProsodyClassifier(n_labels=4, half_width=3, stride=3, train_stride=1).fit([Xtr], [ytr])
    P = clf.predict_proba(Xte)
    np.testing.assert_allclose(P.sum(1), 1.0, atol=1e-12)
    # reliability diagram over all (frame, label) pairs: observed frequency per predicted bin
    p, hit = P.ravel(), (yte[:, None] == np.arange(4)).ravel()
    bins = np.minimum((p * 10).astype(int), 9)
    for k in range(10):
        sel = bins == k
        if sel.sum() >= 200:
            assert abs(p[sel].mean() - hit[sel].mean()) < 0.1, k
    # and close to the planted posteriors themselves
    assert np.abs(P - Pte).mean() < 0.05
    assert clf.prior_ == pytest.approx(np.bincount(ytr, minlength=4) / ytr.size)


def test_classifier_absent_label_gets_zero_posterior(rng):
    X = rng.normal(size=(300, 3))
    y = (X[:, 0] > 0).astype(int) * 2  # labels 0 and 2 only of 4
    clf = ProsodyClassifier(n_labels=4, half_width=0).fit([X], [y])
    P = clf.predict_proba(X)
    assert np.all(P[:, [1, 3]] == 0)
    np.testing.assert_allclose(P.sum(1), 1.0)
    assert ((P[:, 2] > 0.5) == (X[:, 0] > 0)).mean() > 0.9
    with pytest.raises(ParameterError, match="0..3"):
        ProsodyClassifier(n_labels=4).fit([X], [y + 5])
    with pytest.raises(ParameterError, match="recording 0"):
        ProsodyClassifier(n_labels=4).fit([X], [y[:-1]])


# ------------------------------------------------------------------------- regression


def test_regression_recovers_a_planted_linear_map(rng):
    X = rng.normal(size=(4000, 3))
    B = rng.normal(size=(6, 15))
    noise_cov = np.diag([1.0, 2.0, 0.5, 0.1, 0.2, 0.3])
    mean = windowed_prosody(X, half_width=6, stride=3, lag=2) @ B.T + 1.5
    Y = mean + rng.multivariate_normal(np.zeros(6), noise_cov, size=4000)
    reg = ProsodyRegression(half_width=6, stride=3, lag=2).fit([X[:2000], X[2000:]],
                                                               [Y[:2000], Y[2000:]])
    Xn = rng.normal(size=(500, 3))
    truth = windowed_prosody(Xn, half_width=6, stride=3, lag=2) @ B.T + 1.5
    assert np.abs(reg.predict(Xn) - truth).max() < 0.5
    np.testing.assert_allclose(reg.residual_cov_, noise_cov, atol=0.15)
    assert reg.alpha_ in reg.alphas


def test_step3_models_round_trip_and_corrupt_files(rng, tmp_path):
    X = rng.normal(size=(200, 3))
    y = (X[:, 1] > 0).astype(int)
    s3 = Step3Models(lag=3, lag_profile={"lags": [0], "mi": [0.1]},
                     classifier=ProsodyClassifier(n_labels=2, lag=3).fit([X], [y]),
                     regression=ProsodyRegression(lag=3).fit([X], [rng.normal(size=(200, 6))]))
    s3.save(tmp_path / "step3")
    back = Step3Models.load(tmp_path / "step3")
    assert back.available() == ("prosody_classifier", "prosody_regression")
    np.testing.assert_array_equal(back.classifier.predict_proba(X), s3.classifier.predict_proba(X))
    np.testing.assert_array_equal(back.regression.predict(X), s3.regression.predict(X))
    (tmp_path / "step3" / "classifier.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(ModelError, match="classifier.npz is truncated or corrupt"):
        Step3Models.load(tmp_path / "step3")
    with pytest.raises(ModelError, match="step3.json is missing"):
        Step3Models.load(tmp_path / "nothing")


# ------------------------------------------------------------------------- label coupling, lag


def test_label_mi_matches_scikit_learn(rng):
    from sklearn.metrics import mutual_info_score

    a, b = rng.integers(0, 4, 500), rng.integers(0, 3, 500)
    b[:250] = a[:250] % 3
    assert mutual_information(a, b, 4, 3) == pytest.approx(mutual_info_score(a, b), rel=1e-10)


def test_label_lag_profile_finds_a_planted_lag(rng):
    p = [np.repeat(rng.integers(0, 5, 40), rng.integers(10, 40, 40))[:600] for _ in range(3)]
    g = [np.where(rng.random(600) < 0.8, delayed(x, 7), rng.integers(0, 5, 600)) for x in p]
    lags, mi = label_lag_profile(g, p, 5, 5, max_lag=15)
    assert lags[np.argmax(mi)] == 7
    with pytest.raises(ParameterError, match="max_lag"):
        label_lag_profile(g, p, 5, 5, max_lag=-1)


def test_label_lag_profile_against_frame_by_frame_counts(rng):
    """Brute force: at every lag, the overlapping frame pairs of every recording counted one by
    one into a dict and their plug-in MI in plain Python; recordings of unequal lengths, one
    shorter than the longest lags, one empty, and labels past n_gesture / n_prosody."""
    from math import log

    Ts = (90, 7, 0, 150)
    g = [rng.integers(0, 4, T) for T in Ts]
    p = [rng.integers(0, 3, T) for T in Ts]
    g[3][5] = 6  # a gesture label past n_gesture = 4
    lags, mi = label_lag_profile(g, p, 4, 3, max_lag=10)
    assert lags.tolist() == list(range(-10, 11))
    for L, m in zip(lags.tolist(), mi):
        pairs = [(int(a[t]), int(b[t - L])) for a, b in zip(g, p)
                 for t in range(len(a)) if 0 <= t - L < len(a)]
        n = len(pairs)
        joint, ga, pa = {}, {}, {}
        for x, y in pairs:
            joint[x, y] = joint.get((x, y), 0) + 1
            ga[x] = ga.get(x, 0) + 1
            pa[y] = pa.get(y, 0) + 1
        ref = sum(c / n * log(c * n / (ga[x] * pa[y])) for (x, y), c in joint.items())
        assert m == pytest.approx(max(ref, 0.0), abs=1e-12), L
    with pytest.raises(ParameterError, match="longer than every recording"):
        label_lag_profile([np.zeros(5, int)], [np.zeros(5, int)], 2, 2, max_lag=5)
    with pytest.raises(ParameterError, match="differ in length"):
        label_lag_profile([np.zeros(5, int)], [np.zeros(4, int)], 2, 2, max_lag=1)
    with pytest.raises(ParameterError, match="prosody labels of recording 0"):
        label_lag_profile([np.zeros(5, int)], [np.full(5, -1)], 2, 2, max_lag=1)


def test_positional_symbols():
    assert positional_symbols([2, 2, 2, 2, 2, 2, 0]).tolist() == [6, 6, 7, 7, 8, 8, 0]


# ------------------------------------------------------------------------- lagged demo speaker


def test_demo_lag_zero_is_the_ordinary_demo_and_lag_shifts_gestures():
    a = generate_recording(10.0, np.random.default_rng([0, 1]))
    z = generate_recording(10.0, np.random.default_rng([0, 1]), gesture_lag_frames=0)
    for k in a:
        np.testing.assert_array_equal(a[k], z[k])
    b = generate_recording(10.0, np.random.default_rng([0, 1]), gesture_lag_frames=6)
    np.testing.assert_array_equal(a["prosody"], b["prosody"])
    np.testing.assert_array_equal(a["audio"], b["audio"])
    agree = [(b["gesture"][L:] == a["gesture"][:300 - L]).mean() for L in range(12)]
    assert int(np.argmax(agree)) == 6 and agree[6] > 0.97
    with pytest.raises(ParameterError, match="gesture_lag_frames"):
        generate_recording(10.0, np.random.default_rng(0), gesture_lag_frames=40)


def test_demo_lag_corpus_has_its_own_cache_folder(tmp_runs):
    m0 = build_demo_corpus(seed=0, duration_s=3.0)
    m6 = build_demo_corpus(seed=0, duration_s=3.0, gesture_lag_frames=6)
    assert m0.parent.name == "seed0-3s" and m6.parent.name == "seed0-3s-lag6"
    import yaml
    d0, d6 = (yaml.safe_load(m.read_text()) for m in (m0, m6))
    assert d6["name"] == "demo-speaker-seed0-lag6" and d0["name"] == "demo-speaker-seed0"
    assert "by 6 frames (planted lag)" in d6["description"] and "lag" not in d0["description"]


def test_label_lag_profile_agrees_with_the_coupling_diagnostic(rng):
    """Second implementation: analysis.evaluation.coupling's (circular, FFT) lag profile."""
    from analysis.evaluation.coupling import label_coupling

    p = [np.repeat(rng.integers(0, 5, 80), rng.integers(10, 40, 80))[:1500] for _ in range(2)]
    g = [np.where(rng.random(1500) < 0.7, delayed(x, -4), rng.integers(0, 5, 1500)) for x in p]
    lags, mi = label_lag_profile(g, p, 5, 5, max_lag=30)
    ref = label_coupling(g, p, n_shifts=200, n_gesture=5, n_prosody=5)["pooled"]["lag_profile"]
    assert lags[np.argmax(mi)] == round(ref["best_lag_s"] * 30) == -4
    np.testing.assert_allclose(mi, ref["mi"], atol=0.01)  # circular vs dropped edges


# ------------------------------------------------------------------------- Γ_gp_lag warm start


def _planted_lagged_streams(rng, lag=6, n_rec=3, T=900):
    """ℓ^g, ℓ^p from a planted 3-branch Γ_gp whose branches couple gesture m with prosody m,
    then ℓ^p advanced by ``lag`` frames: the gestures follow their prosody by ``lag``, so the
    frame-aligned streams are only weakly coupled and the lagged ones strongly."""
    M, N = 3, 2
    B_g = np.full((M * N, 3), 0.05)
    B_p = np.full((M * N, 3), 0.05)
    for k in range(M * N):
        B_g[k, k // N] = B_p[k, k // N] = 0.9
    planted = ParallelHMM.from_params(np.full(M * N, 0.9), np.full(M, 1 / 3),
                                      emissionprob=[B_g, B_p], n_states=N)
    g, p = [], []
    for _ in range(n_rec):
        X, _ = planted.sample(T + lag, rng)
        g.append(X[:T, 0])
        p.append(X[lag:, 1])      # ℓ^p_t = planted prosody of frame t + lag
    return g, p


def _fit_gamma_gp(g, p, **kw):
    from analysis.models.stage2 import joint_label_stream, train_joint_model
    return train_joint_model([joint_label_stream(a, b) for a, b in zip(g, p)], n_gesture=3,
                             n_prosody=3, n_branches=3, n_states=2, random_state=0, **kw)


def _no_features(g):
    return [np.zeros((a.size, 3)) for a in g], [np.zeros((a.size, 6)) for a in g]


def test_gamma_gp_lag_is_gamma_gp_at_lag_zero(rng, tmp_path):
    g, p = _planted_lagged_streams(rng, lag=0)
    gg = _fit_gamma_gp(g, p)
    s3 = train_step3(g, p, *_no_features(g), n_gesture=3, n_prosody=3, lag=0,
                     variants=("joint_hmm_lag",), joint_branches=3, joint_states=2, gamma_gp=gg)
    assert s3.gamma_gp_lag is gg and s3.gamma_gp_lag_init == "reused"
    # the oracle: the saved-and-loaded Γ_gp_lag has exactly Γ_gp's parameters
    back = Step3Models.load(s3.save(tmp_path / "step3"))
    assert back.gamma_gp_lag_init == "reused"
    np.testing.assert_array_equal(back.gamma_gp_lag.selfloop_, gg.selfloop_)
    np.testing.assert_array_equal(back.gamma_gp_lag.branch_entry_, gg.branch_entry_)
    for a, b in zip(back.gamma_gp_lag.emissionprob_, gg.emissionprob_):
        np.testing.assert_array_equal(a, b)


def test_warm_started_gamma_gp_lag_matches_a_fit_from_scratch(rng):
    """Second implementation as the oracle: the warm start's log-likelihood of the lagged
    training streams is within 0.05 nats/frame of the from-scratch fit's (restarts + moves),
    and well above the copied Γ_gp's own (EM learnt the lagged coupling)."""
    lag = 6
    g, p = _planted_lagged_streams(rng, lag=lag)
    gg = _fit_gamma_gp(g, p)
    kw = dict(n_gesture=3, n_prosody=3, lag=lag, variants=("joint_hmm_lag",), joint_branches=3,
              joint_states=2)
    warm = train_step3(g, p, *_no_features(g), gamma_gp=gg, **kw)
    cold = train_step3(g, p, *_no_features(g), **kw)
    assert (warm.gamma_gp_lag_init, cold.gamma_gp_lag_init) == ("warm", "restarts")
    assert warm.gamma_gp_lag is not gg and warm.gamma_gp_lag.restarts_[0]["seed"] is None
    streams = [np.stack([a, warm.lagged_prosody_symbols(b)], axis=1) for a, b in zip(g, p)]
    n = sum(a.size for a in g)
    ll_warm, ll_cold = warm.gamma_gp_lag.score(streams), cold.gamma_gp_lag.score(streams)
    assert ll_warm >= ll_cold - 0.05 * n, (ll_warm / n, ll_cold / n)
    assert ll_warm > gg.score(streams) + 0.05 * n   # Γ_gp itself misses the lagged coupling
    # seeded: the same inputs give the same model
    again = train_step3(g, p, *_no_features(g), gamma_gp=gg, **kw)
    np.testing.assert_array_equal(again.gamma_gp_lag.selfloop_, warm.gamma_gp_lag.selfloop_)
    np.testing.assert_array_equal(again.gamma_gp_lag.emissionprob_[1],
                                  warm.gamma_gp_lag.emissionprob_[1])


def test_positional_gamma_gp_lag_is_fitted_from_scratch(rng):
    g, p = _planted_lagged_streams(rng, lag=3, T=400)
    gg = _fit_gamma_gp(g, p, n_init=1, max_iter=10)
    s3 = train_step3(g, p, *_no_features(g), n_gesture=3, n_prosody=3, lag=0, positions=True,
                     variants=("joint_hmm_lag",), joint_branches=3, joint_states=2, n_init=1,
                     max_iter=10, gamma_gp=gg)
    assert s3.gamma_gp_lag_init == "restarts" and s3.gamma_gp_lag is not gg
    assert [b.shape[1] for b in s3.gamma_gp_lag.emissionprob_] == [3, 9]


def test_train_step3_rejects_a_gamma_gp_of_other_alphabets(rng):
    g, p = _planted_lagged_streams(rng, lag=2, T=300)
    gg = _fit_gamma_gp(g, p, n_init=1, max_iter=5)
    with pytest.raises(ParameterError, match=r"gamma_gp=.*widths \[5, 3\]"):
        train_step3(g, p, *_no_features(g), n_gesture=5, n_prosody=3, lag=2,
                    variants=("joint_hmm_lag",), gamma_gp=gg)
    with pytest.raises(ParameterError, match="gamma_gp"):
        train_step3(g, p, *_no_features(g), n_gesture=3, n_prosody=3, lag=2,
                    variants=("joint_hmm_lag",), gamma_gp="not a model")
