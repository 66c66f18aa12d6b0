"""Emission components (issue 9 structure): one interface, closed-form M-steps, plain-data arrays."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.core.errors import ModelError
from analysis.hmm.em import row_mapper
from analysis.hmm.emissions import (CategoricalEmission, GaussianEmission, dirichlet_map, make_emission)

INTERFACE = ("check_values", "setup", "prepare", "set_params", "params", "log_density", "rows", "m_step",
             "first_fit", "reseed", "summaries", "loose_summaries", "blocks", "sample", "to_arrays",
             "from_arrays")


@pytest.mark.parametrize("kind", ["gaussian", "categorical"])
def test_one_interface(kind):
    comp = make_emission(kind)
    assert comp.kind == kind and all(callable(getattr(comp, name)) for name in INTERFACE)
    with pytest.raises(ModelError, match="emission must be"):
        make_emission("poisson")


@pytest.mark.parametrize("covariance", ["full", "diag"])
def test_gaussian_hard_m_step_is_per_state_mean_and_covariance(rng, covariance):
    X = rng.normal(0, 2, (400, 3)) + rng.integers(0, 3, (400, 1))
    state = rng.integers(0, 4, 400)
    comp = GaussianEmission(covariance, covar_floor=1e-6)
    comp.setup(X)
    data = comp.prepare(X)
    R = np.eye(4)[state]
    p = comp.m_step(R, data)
    Xs = (X - X.mean(0)) / X.std(0)
    for k in range(4):
        sel = Xs[state == k]
        np.testing.assert_allclose(p["mu"][k], sel.mean(0), atol=1e-10)
        cov = np.cov(sel.T, bias=True)
        np.testing.assert_allclose(p["cov"][k], cov if covariance == "full" else np.diag(np.diag(cov)), atol=1e-10)
    comp.set_params(p)
    from scipy.stats import multivariate_normal
    ld = comp.log_density(X[:5])
    oracle = [multivariate_normal(comp.means[k], comp.covars[k]).logpdf(X[:5]) for k in range(4)]
    np.testing.assert_allclose(ld, np.array(oracle).T, atol=1e-9)


def test_categorical_m_step_is_dirichlet_map(rng):
    L = np.column_stack([rng.integers(0, 3, 300), rng.integers(0, 4, 300)])
    state = rng.integers(0, 2, 300)
    comp = CategoricalEmission(n_symbols=[3, 4], pseudocount=0.5)
    comp.setup(L)
    p = comp.m_step(np.eye(2)[state], comp.prepare(L))
    for s, V in enumerate((3, 4)):
        for k in range(2):
            c = np.bincount(L[state == k, s], minlength=V) + 0.5
            np.testing.assert_allclose(p["B"][s][k], c / c.sum(), atol=1e-12)
    np.testing.assert_array_equal(dirichlet_map(np.zeros((2, 3)), 0.0), np.full((2, 3), 1 / 3))


def test_categorical_fit_time_density_reuses_its_buffers_with_the_same_bits(rng):
    """At fit time (``data`` given) the density is written into the fit's buffers; its values are
    the brute-force Σ_s κ_s log B_s[k, x_ts] (bit for bit the sum onto zeros in stream order, as
    the inference path computes it), after new parameters too (the buffers hold no stale rows),
    with a zero-probability symbol (−inf) and a stream of weight 0, in one block or in the
    fit's row blocks."""
    L = np.column_stack([rng.integers(0, 3, 200), rng.integers(0, 4, 200)])
    comp = CategoricalEmission(n_symbols=[3, 4], stream_weights=[1.0, 0.5], pseudocount=0.5)
    comp.setup(L)
    data = comp.prepare(L)
    for trial in range(3):
        B = [rng.dirichlet(np.ones(V), size=5) for V in (3, 4)]
        B[0][:, 1] = 0.0 if trial == 2 else B[0][:, 1]  # symbol 1 of stream 0 impossible
        comp.set_params({"B": B})
        comp.kappa = np.array([0.0, 1.0]) if trial == 1 else np.array([1.0, 0.5])
        got = comp.log_density(None, data=data)
        assert got is data["_log_b"] and got.shape == (200, 5)
        with np.errstate(divide="ignore"):
            want = np.zeros((200, 5))
            for t in range(200):
                for s in range(2):
                    want[t] += comp.kappa[s] * np.log(B[s][:, L[t, s]])
        assert got.tobytes() == want.tobytes()
        assert comp.log_density(L).tobytes() == want.tobytes()  # the inference path
        row_blocks = row_mapper(3)  # the fit's threads: three row blocks, the same bits
        data["_log_b"][:] = np.nan  # no stale row survives
        assert comp.log_density(None, data=data, mapper=row_blocks).tobytes() == want.tobytes()
    assert np.isneginf(got[L[:, 0] == 1]).all()


@pytest.mark.parametrize("kind", ["gaussian", "categorical"])
def test_arrays_round_trip_and_bad_shapes(rng, kind):
    X = rng.normal(size=(200, 2)) if kind == "gaussian" else rng.integers(0, 3, (200, 2))
    comp = make_emission(kind)
    comp.setup(X)
    data = comp.prepare(X)
    comp.set_params(comp.first_fit(np.eye(3)[rng.integers(0, 3, 200)], data))
    arrays = comp.to_arrays()
    other = make_emission(kind)
    other.set_params(other.from_arrays(arrays, 3, 2, "m.npz"))
    np.testing.assert_array_equal(other.log_density(X), comp.log_density(X))
    r1, r2 = np.random.default_rng(1), np.random.default_rng(1)
    np.testing.assert_array_equal(other.sample(np.array([0, 1, 2, 2]), r1), comp.sample(np.array([0, 1, 2, 2]), r2))
    bad = dict(arrays)
    bad.pop("mu" if kind == "gaussian" else "kappa")
    with pytest.raises(ModelError, match="m.npz"):
        make_emission(kind).from_arrays(bad, 3, 2, "m.npz")


@pytest.mark.parametrize("covariance", ["full", "diag"])
def test_fit_time_design_density_matches_scipy_and_the_kernel(rng, covariance):
    """The fit's log-densities (one product with the M-step design) against scipy's logpdf and the
    Cholesky kernel used for decoding, with covariances at the floor and frames far from every mean
    (standardised values up to 30: the expanded quadratic form's worst cancellation)."""
    from scipy.stats import multivariate_normal

    D, K, T = 4, 7, 5000  # 5000 rows: several fixed blocks
    X = rng.normal(0.0, 1.0, (T, D)) * rng.uniform(0.5, 40.0, D) + rng.normal(0.0, 5.0, D)
    X[:50] *= 30.0  # far-out frames
    em = GaussianEmission(covariance=covariance)
    em.setup(X)
    data = em.prepare(X)
    mu = rng.normal(0.0, 2.0, (K, D))
    A = rng.normal(0.0, 1.0, (K, D, D))
    cov = A @ A.transpose(0, 2, 1) / D + em.covar_floor * np.eye(D)
    cov[0] = em.covar_floor * np.eye(D)  # a state at the floor: P = 1000
    if covariance == "diag":
        cov = cov * np.eye(D)
    em.set_params({"mu": mu, "cov": cov})
    fit_time = em.log_density(X, data=data)
    kernel = em.log_density(X)
    ref = np.stack([multivariate_normal(em.means[k], em.covars[k]).logpdf(X) for k in range(K)], axis=1)
    np.testing.assert_allclose(fit_time, ref, rtol=1e-12, atol=1e-8)
    np.testing.assert_allclose(fit_time, kernel, rtol=1e-12, atol=1e-8)
    np.testing.assert_array_equal(em.rows(data, 2048, 4096), fit_time[2048:4096])  # a block alone
    threaded = em.log_density(X, data={**data, "_log_b": None},
                              mapper=lambda fn, n: [fn(ab) for ab in [(0, 1), (1, n)]])
    np.testing.assert_array_equal(threaded, fit_time)


def test_gaussian_sampler_follows_new_parameters(rng):
    """Samples after set_params are those of a fresh component with the new parameters (the cached
    Cholesky factors are not reused across parameter sets), and are N(μ, Σ) draws."""
    D, K = 3, 4
    X = rng.normal(0.0, 2.0, (500, D))
    em = GaussianEmission()
    em.setup(X)
    p1 = {"mu": rng.normal(0.0, 1.0, (K, D)), "cov": np.stack([np.eye(D) * (k + 1) for k in range(K)])}
    A = rng.normal(0.0, 1.0, (K, D, D))
    p2 = {"mu": rng.normal(0.0, 1.0, (K, D)), "cov": A @ A.transpose(0, 2, 1) + 0.1 * np.eye(D)}
    states = np.repeat(np.arange(K), 5000)
    em.set_params(p1)
    em.sample(states[:10], np.random.default_rng(0))
    em.set_params(p2)
    again = em.sample(states, np.random.default_rng(1))
    fresh = GaussianEmission()
    fresh.setup(X)
    fresh.set_params(p2)
    np.testing.assert_array_equal(again, fresh.sample(states, np.random.default_rng(1)))
    for k in range(K):  # moments of the draws: N(μ_k, Σ_k) in data units
        x = again[states == k]
        np.testing.assert_allclose(x.mean(0), em.means[k], atol=0.15 * np.sqrt(em.covars[k].diagonal().max()))
        np.testing.assert_allclose(np.cov(x.T), em.covars[k], rtol=0.1, atol=0.1 * em.covars[k].diagonal().max())


def test_gaussian_loose_summaries_are_the_pieces_means_bit_for_bit(rng):
    """The summaries of pieces that do not tile (segments of one branch, gaps between them) are
    each piece's ``mean(0)``, concatenated, to the last bit (the oracle: numpy's ``mean`` per
    piece), on features of very different scales."""
    X = rng.normal(size=(3000, 6)) * 10.0 ** rng.uniform(-3, 3, size=6)
    comp = GaussianEmission("full")
    comp.setup(X)
    data = comp.prepare(X)
    N = 5
    starts = np.sort(rng.choice(np.arange(0, 2800, 40), size=30, replace=False))
    pieces = np.array([np.linspace(a, a + rng.integers(N, 40), N + 1).round() for a in starts], dtype=np.int64)
    want = np.stack([np.concatenate([data["Xs"][p[n]:p[n + 1]].mean(0) for n in range(N)]) for p in pieces])
    got = comp.loose_summaries(data, pieces)
    assert got.shape == (30, N * 6) and got.tobytes() == want.tobytes()
