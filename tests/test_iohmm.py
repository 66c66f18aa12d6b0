"""IOHMM baseline (§5): brute-force oracles, EM monotonicity, planted recovery, persistence, errors."""

from __future__ import annotations

import doctest
import itertools
import json

import numpy as np
import pytest

from analysis.core.errors import AnalysisWarning, ModelError
from analysis.hmm import iohmm
from analysis.hmm.iohmm import IOHMM


# ------------------------------------------------------------------ helpers


def random_model(rng, n_states=2, n_inputs=2, n_outputs=2, output_depends_on_input=True):
    m = IOHMM(n_states=n_states, n_inputs=n_inputs, n_outputs=n_outputs,
              output_depends_on_input=output_depends_on_input)
    m.startprob_ = rng.dirichlet(np.ones(n_states), size=n_inputs)
    m.transmat_ = rng.dirichlet(np.ones(n_states), size=(n_inputs, n_states))
    shape = (n_inputs, n_states) if output_depends_on_input else (n_states,)
    m.emissionprob_ = rng.dirichlet(np.ones(n_outputs), size=shape)
    return m


def emis(m, u, s, y):
    return m.emissionprob_[u, s, y] if m.output_depends_on_input else m.emissionprob_[s, y]


def path_prob(m, u, s):
    """P(s_1..T | u_1..T), outputs marginalised."""
    p = m.startprob_[u[0], s[0]]
    for t in range(1, len(u)):
        p *= m.transmat_[u[t], s[t - 1], s[t]]
    return p


def brute_joint(m, u, y, s):
    p = path_prob(m, u, s)
    for t in range(len(u)):
        p *= emis(m, u[t], s[t], y[t])
    return p


def all_paths(K, T):
    return [np.array(s) for s in itertools.product(range(K), repeat=T)]


def brute_score(m, u, y):
    return np.log(sum(brute_joint(m, u, y, s) for s in all_paths(m.n_states, len(u))))


def brute_counts(m, u, y):
    """Expected counts (start, trans, emission) of one sequence by enumeration."""
    K = m.n_states
    paths = all_paths(K, len(u))
    w = np.array([brute_joint(m, u, y, s) for s in paths])
    w /= w.sum()
    start = np.zeros_like(m.startprob_)
    trans = np.zeros_like(m.transmat_)
    em = np.zeros((m.n_inputs if m.output_depends_on_input else 1, K, m.n_outputs))
    for wi, s in zip(w, paths):
        start[u[0], s[0]] += wi
        for t in range(1, len(u)):
            trans[u[t], s[t - 1], s[t]] += wi
        for t in range(len(u)):
            em[u[t] if m.output_depends_on_input else 0, s[t], y[t]] += wi
    return start, trans, em.reshape(m.emissionprob_.shape)


def planted_model(n_states=3):
    """5 inputs → 5 outputs through a noisy, context-dependent mapping with persistence.

    Inputs 0..K-1 are "cues" that move the chain to state u (p = 0.95); the other inputs keep the
    state (p = 0.99).  In state s the output is (u + s) mod 5 with p = 0.9, else uniform noise,
    so inputs 3 and 4 map to different outputs depending on the last cue.
    """
    K, n = n_states, 5
    m = IOHMM(n_states=K, n_inputs=n, n_outputs=n)
    trans = np.empty((n, K, K))
    for u in range(n):
        if u < K:
            trans[u] = 0.05 / (K - 1)
            trans[u][:, u] = 0.95
        else:
            trans[u] = 0.01 / (K - 1)
            np.fill_diagonal(trans[u], 0.99)
    em = np.full((n, K, n), 0.1 / (n - 1))
    for u in range(n):
        for s in range(K):
            em[u, s, (u + s) % n] = 0.9
    m.startprob_ = trans[:, 0, :].copy()
    m.transmat_ = trans
    m.emissionprob_ = em
    return m


def persistent_inputs(rng, T, n=5, mean_run=8):
    """Label runs with geometric lengths (like 30 fps segment labels)."""
    out = []
    while len(out) < T:
        out.extend([int(rng.integers(n))] * int(rng.geometric(1.0 / mean_run)))
    return np.array(out[:T])


# ------------------------------------------------------------------ brute-force oracles


@pytest.mark.parametrize("dep", [True, False])
@pytest.mark.parametrize("T", [1, 2, 4, 6])
def test_score_equals_enumeration(rng, dep, T):
    m = random_model(rng, output_depends_on_input=dep)
    for _ in range(3):
        u = rng.integers(0, 2, T)
        y = rng.integers(0, 2, T)
        assert m.score(u, y) == pytest.approx(brute_score(m, u, y), rel=1e-12, abs=1e-12)


def test_score_of_a_list_is_the_sum(rng):
    m = random_model(rng, n_states=3, n_inputs=3, n_outputs=2)
    us = [rng.integers(0, 3, 5), rng.integers(0, 3, 3)]
    ys = [rng.integers(0, 2, 5), rng.integers(0, 2, 3)]
    assert m.score(us, ys) == pytest.approx(m.score(us[0], ys[0]) + m.score(us[1], ys[1]))


@pytest.mark.parametrize("dep", [True, False])
def test_expected_counts_equal_enumeration(rng, dep):
    m = random_model(rng, n_states=2, n_inputs=2, n_outputs=3, output_depends_on_input=dep)
    pairs = [(rng.integers(0, 2, 5), rng.integers(0, 3, 5)),
             (rng.integers(0, 2, 1), rng.integers(0, 3, 1))]
    pairs = m._check_pairs([p[0] for p in pairs], [p[1] for p in pairs])
    ll, start_c, trans_c, emis_c = m._e_step_all(pairs, m.startprob_, m.transmat_,
                                                  m.emissionprob_)
    expected = [brute_counts(m, u, y) for u, y in pairs]
    np.testing.assert_allclose(start_c, sum(e[0] for e in expected), atol=1e-12)
    np.testing.assert_allclose(trans_c, sum(e[1] for e in expected), atol=1e-12)
    np.testing.assert_allclose(emis_c, sum(e[2] for e in expected), atol=1e-12)
    assert ll == pytest.approx(sum(brute_score(m, u, y) for u, y in pairs))


@pytest.mark.parametrize("dep", [True, False])
def test_predict_proba_equals_enumerated_output_marginals(rng, dep):
    """P(y_t | u_1..T) by summing P(y_1..T | u) over every output sequence (2^T) — the filter
    must be exact although it never looks at future inputs."""
    m = random_model(rng, output_depends_on_input=dep)
    T = 5
    u = rng.integers(0, 2, T)
    marg = np.zeros((T, 2))
    for y in itertools.product(range(2), repeat=T):
        p = np.exp(brute_score(m, u, np.array(y)))
        for t in range(T):
            marg[t, y[t]] += p
    np.testing.assert_allclose(marg.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(m.predict_proba(u), marg, atol=1e-12)
    np.testing.assert_array_equal(m.predict(u), np.argmax(marg, axis=1))


def test_decode_and_viterbi_predict_equal_enumeration(rng):
    for _ in range(5):
        m = random_model(rng, n_states=2, n_inputs=2, n_outputs=3)
        u = rng.integers(0, 2, 6)
        paths = all_paths(2, 6)
        probs = np.array([path_prob(m, u, s) for s in paths])
        best = paths[int(np.argmax(probs))]
        log_prob, path = m.decode(u)
        assert log_prob == pytest.approx(np.log(probs.max()), rel=1e-12)
        np.testing.assert_array_equal(path, best)
        expected = [int(np.argmax(m.emissionprob_[u[t], best[t]])) for t in range(6)]
        np.testing.assert_array_equal(m.predict(u, method="viterbi"), expected)


def test_hand_made_filter_values():
    """Two states, input 1 forces state 1, input 0 keeps the state; exact numbers."""
    m = IOHMM(n_states=2, n_inputs=2, n_outputs=2, output_depends_on_input=False)
    m.startprob_ = np.array([[1.0, 0.0], [0.0, 1.0]])
    m.transmat_ = np.array([[[0.8, 0.2], [0.2, 0.8]], [[0.0, 1.0], [0.0, 1.0]]])
    m.emissionprob_ = np.array([[0.9, 0.1], [0.3, 0.7]])
    np.testing.assert_allclose(m.state_proba([0, 0, 1, 0]),
                               [[1, 0], [0.8, 0.2], [0, 1], [0.2, 0.8]])
    np.testing.assert_allclose(m.predict_proba([0, 0, 1, 0]),
                               [[0.9, 0.1], [0.78, 0.22], [0.3, 0.7], [0.42, 0.58]])
    np.testing.assert_array_equal(m.predict([0, 0, 1, 0]), [0, 0, 1, 1])
    np.testing.assert_array_equal(m.decode([0, 0, 1, 0])[1], [0, 0, 1, 1])


def test_sample_matches_predict_proba(rng):
    m = random_model(rng, n_states=3, n_inputs=2, n_outputs=3)
    u = np.array([0, 1, 1, 0])
    draws = np.array([m.sample(u, rng)[1] for _ in range(6000)])
    freq = np.stack([np.bincount(draws[:, t], minlength=3) / len(draws) for t in range(4)])
    np.testing.assert_allclose(freq, m.predict_proba(u), atol=0.03)  # > 4.5 binomial sd


# ------------------------------------------------------------------ EM


def small_data(rng, n_seq=3, T=60):
    gen = random_model(rng, n_states=3, n_inputs=3, n_outputs=4)
    us = [rng.integers(0, 3, T) for _ in range(n_seq)]
    ys = [gen.sample(u, rng)[1] for u in us]
    return us, ys


@pytest.mark.parametrize("dep", [True, False])
def test_em_log_likelihood_never_decreases_without_prior(rng, dep):
    us, ys = small_data(rng)
    m = IOHMM(n_states=4, n_inputs=3, n_outputs=4, max_iter=60, tol=0.0, n_init=2,
              pseudocount=0.0, output_depends_on_input=dep, random_state=1).fit(us, ys)
    d = np.diff(m.monitor_)
    assert len(m.monitor_) > 10
    assert (d >= -1e-9 * abs(m.monitor_[-1])).all()
    assert m.monitor_ == m.objective_
    assert m.score(us, ys) == pytest.approx(m.monitor_[-1], rel=1e-12)


def test_em_penalised_objective_never_decreases(rng):
    us, ys = small_data(rng)
    m = IOHMM(n_states=4, n_inputs=3, n_outputs=4, max_iter=60, tol=0.0, n_init=1,
              pseudocount=0.5, random_state=2).fit(us, ys)
    assert (np.diff(m.objective_) >= -1e-9 * abs(m.objective_[-1])).all()
    assert m.objective_[-1] < m.monitor_[-1]  # the log prior is negative
    assert (m.transmat_ > 0).all() and (m.emissionprob_ > 0).all()


def test_converges_on_tol_and_keeps_best_restart(rng):
    us, ys = small_data(rng)
    m = IOHMM(n_states=3, n_inputs=3, n_outputs=4, max_iter=500, tol=1e-3, n_init=3,
              n_screen=500, random_state=3).fit(us, ys)  # no screening: best of full runs
    assert m.converged_ and m.n_iter_ < 500
    assert len(m.monitor_) == m.n_iter_ + 1
    # the first restart of the 3-restart fit is the 1-restart fit with the same seed
    single = IOHMM(n_states=3, n_inputs=3, n_outputs=4, max_iter=500, tol=1e-3, n_init=1,
                   random_state=np.random.default_rng(3)).fit(us, ys)
    assert m.objective_[-1] >= single.objective_[-1]


def test_screening_keeps_best_short_run_and_continues_it(rng, monkeypatch):
    us, ys = small_data(rng)
    m = IOHMM(n_states=4, n_inputs=3, n_outputs=4, max_iter=30, tol=0.0, n_init=4, n_screen=3,
              pseudocount=0.0, random_state=4)
    calls, inner = [], m._em

    def spy(pairs, run, until):
        out = inner(pairs, run, until)
        calls.append((until, list(out["objective"]), id(out)))
        return out

    monkeypatch.setattr(m, "_em", spy)
    m.fit(us, ys)
    screened, final = calls[:4], calls[4]
    assert [c[0] for c in screened] == [3] * 4 and all(len(c[1]) == 4 for c in screened)
    best = max(screened, key=lambda c: c[1][-1])
    assert final[2] == best[2] and final[0] == 30
    assert m.objective_[:4] == best[1] and len(m.monitor_) == 31 and m.n_iter_ == 30
    assert (np.diff(m.monitor_) >= -1e-9 * abs(m.monitor_[-1])).all()
    assert m.score(us, ys) == pytest.approx(m.monitor_[-1], rel=1e-12)
    # a single restart ignores n_screen
    kw = dict(n_states=4, n_inputs=3, n_outputs=4, max_iter=12, n_init=1, random_state=9)
    assert IOHMM(n_screen=0, **kw).fit(us, ys).monitor_ == IOHMM(n_screen=99, **kw).fit(us, ys).monitor_
    with pytest.raises(ModelError, match="n_screen=-1 must be >= 0"):
        IOHMM(n_screen=-1)


def test_same_random_state_gives_identical_fit(rng):
    us, ys = small_data(rng)
    kw = dict(n_states=4, n_inputs=3, n_outputs=4, max_iter=20, n_init=2, random_state=7)
    a, b = IOHMM(**kw).fit(us, ys), IOHMM(**kw).fit(us, ys)
    np.testing.assert_array_equal(a.transmat_, b.transmat_)
    np.testing.assert_array_equal(a.emissionprob_, b.emissionprob_)
    np.testing.assert_array_equal(a.startprob_, b.startprob_)
    assert a.monitor_ == b.monitor_
    c = IOHMM(**{**kw, "random_state": 8}).fit(us, ys)
    assert not np.array_equal(a.transmat_, c.transmat_)


def test_unseen_input_label_warns_and_stays_uniform(rng):
    us = [rng.integers(0, 2, 50)]
    ys = [rng.integers(0, 2, 50)]
    with pytest.warns(AnalysisWarning, match=r"input label\(s\) \[2\] never occur"):
        m = IOHMM(n_states=2, n_inputs=3, n_outputs=2, max_iter=5, n_init=1).fit(us, ys)
    np.testing.assert_allclose(m.transmat_[2], 0.5)
    np.testing.assert_allclose(m.emissionprob_[2], 0.5)


# ------------------------------------------------------------------ planted recovery


def accuracy(model, us, ys, method="filter"):
    hits = sum(int((model.predict(u, method=method) == y).sum()) for u, y in zip(us, ys))
    return hits / sum(len(y) for y in ys)


def test_planted_mapping_is_recovered(rng):
    gen = planted_model()
    train_u = [persistent_inputs(rng, 2500) for _ in range(3)]
    train_y = [gen.sample(u, rng)[1] for u in train_u]
    test_u = [persistent_inputs(rng, 4000)]
    test_y = [gen.sample(u, rng)[1] for u in test_u]

    majority = np.bincount(np.concatenate(test_y), minlength=5).max() / len(test_y[0])
    oracle = accuracy(gen, test_u, test_y)
    assert oracle > majority + 0.25  # the planted task is learnable

    m = IOHMM(n_states=3, n_inputs=5, n_outputs=5, max_iter=200, tol=1e-3, n_init=3,
              random_state=0).fit(train_u, train_y)
    fitted = accuracy(m, test_u, test_y)
    assert fitted > majority + 0.2
    assert fitted >= oracle - 0.03
    assert accuracy(m, test_u, test_y, "viterbi") >= accuracy(gen, test_u, test_y, "viterbi") - 0.03
    # held-out likelihood close to the generating model's
    n = len(test_y[0])
    assert m.score(test_u, test_y) / n >= gen.score(test_u, test_y) / n - 0.02


def test_context_matters_beyond_a_frame_wise_lookup(rng):
    """A 1-state IOHMM is a per-input lookup table P(y | u); the planted context needs more."""
    gen = planted_model()
    train_u = [persistent_inputs(rng, 3000) for _ in range(2)]
    train_y = [gen.sample(u, rng)[1] for u in train_u]
    test_u = [persistent_inputs(rng, 3000)]
    test_y = [gen.sample(u, rng)[1] for u in test_u]
    lookup = IOHMM(n_states=1, n_inputs=5, n_outputs=5, n_init=1, max_iter=5).fit(train_u, train_y)
    counts = np.zeros((5, 5))
    np.add.at(counts, (np.concatenate(train_u), np.concatenate(train_y)), 1)
    np.testing.assert_allclose(lookup.emissionprob_[:, 0], (counts + 1e-3)
                               / (counts + 1e-3).sum(axis=1, keepdims=True))
    full = IOHMM(n_states=6, n_inputs=5, n_outputs=5, n_init=2, max_iter=100, tol=1e-3,
                 random_state=1).fit(train_u, train_y)
    assert accuracy(full, test_u, test_y) > accuracy(lookup, test_u, test_y) + 0.1


@pytest.mark.slow
def test_paper_scale_fit(rng):
    """K = 24 fully connected states on ~40k frames, as in §5."""
    gen = planted_model()
    train_u = [persistent_inputs(rng, 13000) for _ in range(3)]
    train_y = [gen.sample(u, rng)[1] for u in train_u]
    test_u = [persistent_inputs(rng, 12000)]
    test_y = [gen.sample(u, rng)[1] for u in test_u]
    m = IOHMM(n_states=24, n_inputs=5, n_outputs=5, max_iter=100, n_init=3,
              random_state=0).fit(train_u, train_y)
    assert accuracy(m, test_u, test_y) >= accuracy(gen, test_u, test_y) - 0.05


# ------------------------------------------------------------------ persistence


@pytest.mark.parametrize("dep", [True, False])
def test_save_load_round_trip(tmp_path, rng, dep):
    us, ys = small_data(rng)
    m = IOHMM(n_states=3, n_inputs=3, n_outputs=4, max_iter=10, n_init=1,
              output_depends_on_input=dep, random_state=4).fit(us, ys)
    npz = m.save(tmp_path / "models" / "iohmm")
    assert npz.name == "iohmm.npz" and (tmp_path / "models" / "iohmm.json").is_file()
    for path in (tmp_path / "models" / "iohmm", npz, tmp_path / "models" / "iohmm.json"):
        back = IOHMM.load(path)
        np.testing.assert_array_equal(back.transmat_, m.transmat_)
        np.testing.assert_array_equal(back.startprob_, m.startprob_)
        np.testing.assert_array_equal(back.emissionprob_, m.emissionprob_)
        assert back.monitor_ == m.monitor_ and back.converged_ == m.converged_
        assert back.output_depends_on_input == dep and back.pseudocount == m.pseudocount
        np.testing.assert_array_equal(back.predict(us[0]), m.predict(us[0]))
        assert back.score(us, ys) == m.score(us, ys)


def test_load_validates(tmp_path, rng):
    m = random_model(rng, n_states=2, n_inputs=2, n_outputs=2)
    m.save(tmp_path / "m")
    meta = json.loads((tmp_path / "m.json").read_text())

    with pytest.raises(ModelError, match="does not exist"):
        IOHMM.load(tmp_path / "absent")

    (tmp_path / "m.json").write_text(json.dumps({**meta, "version": 99}))
    with pytest.raises(ModelError, match="version 99"):
        IOHMM.load(tmp_path / "m")

    (tmp_path / "m.json").write_text(json.dumps({**meta, "format": "something else"}))
    with pytest.raises(ModelError, match="not an IOHMM file"):
        IOHMM.load(tmp_path / "m")

    (tmp_path / "m.json").write_text("{not json")
    with pytest.raises(ModelError, match="not valid JSON"):
        IOHMM.load(tmp_path / "m")

    wrong = {**meta, "params": {**meta["params"], "n_states": 3}}
    (tmp_path / "m.json").write_text(json.dumps(wrong))
    with pytest.raises(ModelError, match=r"startprob_ has shape \(2, 2\), expected \(2, 3\)"):
        IOHMM.load(tmp_path / "m")

    (tmp_path / "m.json").write_text(json.dumps(meta))
    np.savez(tmp_path / "m.npz", startprob=m.startprob_, transmat=m.transmat_ * 2,
             emissionprob=m.emissionprob_)
    with pytest.raises(ModelError, match="rows of transmat_ must sum to one"):
        IOHMM.load(tmp_path / "m")

    np.savez(tmp_path / "m.npz", startprob=m.startprob_, transmat=m.transmat_)
    with pytest.raises(ModelError, match="lacks the array 'emissionprob'"):
        IOHMM.load(tmp_path / "m")


# ------------------------------------------------------------------ bad input


@pytest.fixture
def fitted(rng):
    us, ys = small_data(rng)
    return IOHMM(n_states=2, n_inputs=3, n_outputs=4, max_iter=3, n_init=1).fit(us, ys)


def test_bad_training_input():
    m = IOHMM(n_states=2, n_inputs=3, n_outputs=2, max_iter=2, n_init=1)
    u, y = np.array([0, 1, 2, 1]), np.array([0, 1, 1, 0])
    with pytest.raises(ModelError, match="inputs have 4 frames but outputs have 3"):
        m.fit([u], [y[:3]])
    with pytest.raises(ModelError, match="inputs_list has 2 sequences but outputs_list has 1"):
        m.fit([u, u], [y])
    with pytest.raises(ModelError, match=r"inputs sequence 0 contains label 3, outside \[0, 3\)"):
        m.fit([u + 1], [y])
    with pytest.raises(ModelError, match=r"outputs sequence 1 contains label -1"):
        m.fit([u, u], [y, y - 1])
    with pytest.raises(ModelError, match="inputs sequence 0 is empty"):
        m.fit([np.array([], dtype=int)], [np.array([], dtype=int)])
    with pytest.raises(ModelError, match="inputs_list is an empty list"):
        m.fit([], [])
    with pytest.raises(ModelError, match="outputs sequence 0 contains NaN"):
        m.fit([u], [np.array([0.0, np.nan, 1.0, 0.0])])
    with pytest.raises(ModelError, match="has dtype float64.*astype\\(int\\)"):
        m.fit([u.astype(float)], [y])
    with pytest.raises(ModelError, match="1-D array of labels"):
        m.fit([np.stack([u, u])], [np.stack([y, y])])
    with pytest.raises(ModelError, match="list of 1-D integer arrays"):
        m.fit("0120", "0110")


def test_bad_prediction_input(fitted):
    with pytest.raises(ModelError, match=r"inputs contains label 5, outside \[0, 3\)"):
        fitted.predict([0, 5])
    with pytest.raises(ModelError, match="inputs is empty"):
        fitted.predict_proba(np.array([], dtype=int))
    with pytest.raises(ModelError, match="unknown method 'posterior'"):
        fitted.predict([0, 1], method="posterior")
    with pytest.raises(ModelError, match="has dtype float"):
        fitted.predict(np.array([0.0, 1.0]))
    with pytest.raises(ModelError, match="rng must be a numpy.random.Generator"):
        fitted.sample([0, 1], rng=3)


def test_unfitted_and_bad_parameters():
    with pytest.raises(ModelError, match="not fitted"):
        IOHMM(n_states=2, n_inputs=2, n_outputs=2).predict([0, 1])
    with pytest.raises(ModelError, match="n_states=0 must be >= 1"):
        IOHMM(n_states=0)
    with pytest.raises(ModelError, match="n_inputs=2.5 must be an integer"):
        IOHMM(n_inputs=2.5)
    with pytest.raises(ModelError, match="pseudocount=-1"):
        IOHMM(pseudocount=-1)
    with pytest.raises(ModelError, match="tol=nan"):
        IOHMM(tol=float("nan"))
    with pytest.raises(ModelError, match="random_state"):
        IOHMM(random_state="seed")
    with pytest.raises(ModelError, match="output_depends_on_input"):
        IOHMM(output_depends_on_input="yes")


def test_zero_probability_outputs_raise_with_a_fix():
    m = IOHMM(n_states=1, n_inputs=2, n_outputs=2, output_depends_on_input=True)
    m.startprob_ = np.ones((2, 1))
    m.transmat_ = np.ones((2, 1, 1))
    m.emissionprob_ = np.array([[[1.0, 0.0]], [[0.0, 1.0]]])
    assert m.score([0, 1], [0, 1]) == pytest.approx(0.0)
    with pytest.raises(ModelError, match="probability zero.*pseudocount > 0"):
        m.score([0, 1], [1, 1])


def test_module_doctest():
    assert doctest.testmod(iohmm).failed == 0
