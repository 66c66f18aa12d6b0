"""HMM inference backends (issue 4, "Backends agree").

Both backends are anchored to a brute-force enumeration of every state path on tiny models, checked
against each other on random sparse topologies and on the parallel-HMM topology of §3.1 (structural
zeros, start and end constraints), and the scores and one EM step are checked against hmmlearn's
``GaussianHMM`` given the same structure.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from analysis.core.errors import ModelError
from analysis.hmm.backends import available_backends, get_backend

BACKENDS = ("numba", "pomegranate")
#: agreement tolerance of the issue: 1e-6 per frame
TOL = 1e-6


# ----------------------------------------------------------------------------- helpers


def brute_force(log_b, src, dst, log_a, log_start, log_end):
    """Exact log-likelihood, γ, ξ, best path and its log probability by enumerating K^T paths."""
    n_frames, n_states = log_b.shape
    dense = np.full((n_states, n_states), -np.inf)
    np.logaddexp.at(dense, (src, dst), log_a)
    paths = np.array(list(itertools.product(range(n_states), repeat=n_frames)), dtype=np.int64)
    with np.errstate(invalid="ignore"):
        scores = (
            log_start[paths[:, 0]]
            + log_b[np.arange(n_frames), paths].sum(axis=1)
            + dense[paths[:, :-1], paths[:, 1:]].sum(axis=1)
            + log_end[paths[:, -1]]
        )
    log_lik = np.logaddexp.reduce(scores)
    weights = np.exp(scores - log_lik)
    gamma = np.zeros((n_frames, n_states))
    for t in range(n_frames):
        np.add.at(gamma[t], paths[:, t], weights)
    # ξ per listed edge: a path crossing a merged duplicate edge is shared by edge probability
    share = np.exp(log_a - dense[src, dst])
    xi = np.zeros(src.size)
    for e in range(src.size):
        hits = (paths[:, :-1] == src[e]) & (paths[:, 1:] == dst[e])
        xi[e] = share[e] * (weights[:, None] * hits).sum()
    # Viterbi: parallel edges are distinct paths (eq. 4 segmentations), so the best one counts
    best_edge = np.full((n_states, n_states), -np.inf)
    np.maximum.at(best_edge, (src, dst), log_a)
    with np.errstate(invalid="ignore"):
        best_scores = scores - dense[paths[:, :-1], paths[:, 1:]].sum(axis=1) \
            + best_edge[paths[:, :-1], paths[:, 1:]].sum(axis=1)
    best_scores[~np.isfinite(scores)] = -np.inf
    best = int(np.argmax(best_scores))
    return log_lik, gamma, xi, best_scores[best], paths[best]


def random_sparse(rng, n_states, n_frames, density=0.5):
    """Random sparse transitions (un-normalised weights), starts and ends with some -inf entries."""
    while True:
        mask = rng.random((n_states, n_states)) < density
        src, dst = np.nonzero(mask)
        log_a = np.log(rng.uniform(0.05, 1.0, src.size))
        log_start = np.log(rng.uniform(0.05, 1.0, n_states))
        log_end = np.log(rng.uniform(0.05, 1.0, n_states))
        log_start[rng.random(n_states) < 0.3] = -np.inf
        log_end[rng.random(n_states) < 0.3] = -np.inf
        log_b = rng.normal(0.0, 2.0, (n_frames, n_states))
        log_b[rng.random((n_frames, n_states)) < 0.1] = -np.inf  # impossible emissions too
        args = (log_b, src.astype(np.int64), dst.astype(np.int64), log_a, log_start, log_end)
        if n_states ** n_frames <= 20_000:
            if np.isfinite(brute_force(*args)[0]):
                return args
        else:
            return args


def parallel_topology(rng, n_branches, n_states):
    """Edges of the §3.1 parallel HMM: M left-to-right branches of N states, folded start/end."""
    k = n_branches * n_states
    entry = rng.dirichlet(np.ones(n_branches))
    src, dst, prob = [], [], []
    log_start = np.full(k, -np.inf)
    log_end = np.full(k, -np.inf)
    for m in range(n_branches):
        first, last = m * n_states, (m + 1) * n_states - 1
        log_start[first] = np.log(entry[m])
        for i in range(first, last):
            stay = rng.uniform(0.5, 0.9)
            src += [i, i]
            dst += [i, i + 1]
            prob += [stay, 1 - stay]
        stay, leave = rng.uniform(0.5, 0.8), rng.uniform(0.05, 0.2)
        src.append(last)
        dst.append(last)
        prob.append(stay)
        for m2 in range(n_branches):
            src.append(last)
            dst.append(m2 * n_states)
            prob.append((1 - stay - leave) * entry[m2])
        log_end[last] = np.log(leave)
    return (np.array(src, dtype=np.int64), np.array(dst, dtype=np.int64), np.log(np.array(prob)),
            log_start, log_end)


def assert_fb_close(got, want, n_frames):
    log_lik, gamma, xi = got
    assert abs(log_lik - want[0]) / n_frames <= TOL
    np.testing.assert_allclose(gamma, want[1], atol=TOL, rtol=0)
    np.testing.assert_allclose(xi / n_frames, want[2] / n_frames, atol=TOL, rtol=0)
    assert gamma.dtype == np.float64 and xi.dtype == np.float64


@pytest.fixture(params=BACKENDS)
def backend(request):
    return get_backend(request.param)


# ----------------------------------------------------------------------------- oracle


def test_both_backends_are_registered():
    assert set(BACKENDS) <= set(available_backends())


@pytest.mark.parametrize("seed", range(6))
def test_backend_matches_brute_force(backend, seed):
    rng = np.random.default_rng(seed)
    n_states = int(rng.integers(2, 5))
    n_frames = int(rng.integers(1, 8))
    args = random_sparse(rng, n_states, n_frames)
    log_lik, gamma, xi, best, path = brute_force(*args)
    got = backend.forward_backward(*args)
    assert_fb_close(got, (log_lik, gamma, xi), n_frames)
    got_best, got_path = backend.viterbi(*args)
    assert abs(got_best - best) <= TOL
    np.testing.assert_array_equal(got_path, path)
    assert got_path.dtype == np.int64
    # impossible starts and emissions get exactly zero posterior
    assert np.all(got[1][0][~np.isfinite(args[4])] == 0)
    assert np.all(got[1][~np.isfinite(args[0])] == 0)


@pytest.mark.parametrize(("n_branches", "n_states"), [(2, 2), (3, 1)])
def test_parallel_topology_matches_brute_force(backend, n_branches, n_states, rng):
    # M=2, N=2 (K=4), T=7: only paths through whole branches, ending at a branch's last state;
    # M=3, N=1: each state's self-loop and its re-entry are parallel edges k → k
    src, dst, log_a, log_start, log_end = parallel_topology(rng, n_branches, n_states)
    log_b = rng.normal(0.0, 1.5, (7, n_branches * n_states))
    args = (log_b, src, dst, log_a, log_start, log_end)
    log_lik, gamma, xi, best, path = brute_force(*args)
    assert_fb_close(backend.forward_backward(*args), (log_lik, gamma, xi), 7)
    got_best, got_path = backend.viterbi(*args)
    assert abs(got_best - best) <= TOL
    np.testing.assert_array_equal(got_path, path)
    assert np.isfinite(log_end[path[-1]])  # end constraint: the last frame is in a last state


def test_hand_made_two_state_chain(backend):
    # start in 0, must end in 1, 0→0 (0.5), 0→1 (0.5), 1→1 (1): with T=2 the only path is 0,1
    log_b = np.log(np.array([[0.2, 0.8], [0.6, 0.4]]))
    src, dst = np.array([0, 0, 1]), np.array([0, 1, 1])
    log_a = np.log([0.5, 0.5, 1.0])
    log_start = np.array([0.0, -np.inf])
    log_end = np.array([-np.inf, 0.0])
    log_lik, gamma, xi = backend.forward_backward(log_b, src, dst, log_a, log_start, log_end)
    assert log_lik == pytest.approx(np.log(0.2 * 0.5 * 0.4), abs=1e-12)
    np.testing.assert_allclose(gamma, [[1, 0], [0, 1]], atol=1e-12)
    np.testing.assert_allclose(xi, [0, 1, 0], atol=1e-12)
    log_prob, path = backend.viterbi(log_b, src, dst, log_a, log_start, log_end)
    assert log_prob == pytest.approx(np.log(0.2 * 0.5 * 0.4), abs=1e-12)
    np.testing.assert_array_equal(path, [0, 1])


def test_no_admissible_path_raises(backend, rng):
    # a 5-state left-to-right chain entered at 0 and left at 4 cannot explain 3 frames
    src = np.array([0, 0, 1, 1, 2, 2, 3, 3, 4])
    dst = np.array([0, 1, 1, 2, 2, 3, 3, 4, 4])
    log_a = np.log(np.full(9, 0.5))
    log_start = np.array([0.0] + [-np.inf] * 4)
    log_end = np.array([-np.inf] * 4 + [0.0])
    log_b = rng.normal(size=(3, 5))
    with pytest.raises(ModelError, match="shortest"):
        backend.forward_backward(log_b, src, dst, log_a, log_start, log_end)
    with pytest.raises(ModelError, match="shortest"):
        backend.viterbi(log_b, src, dst, log_a, log_start, log_end)


# ----------------------------------------------------------------------------- agreement


@pytest.mark.parametrize("seed", range(4))
def test_backends_agree_on_random_sparse(seed):
    rng = np.random.default_rng(100 + seed)
    n_states, n_frames = int(rng.integers(5, 16)), int(rng.integers(20, 200))
    args = random_sparse(rng, n_states, n_frames, density=0.35)
    numba, pome = get_backend("numba"), get_backend("pomegranate")
    try:
        want = numba.forward_backward(*args)
    except ModelError:
        with pytest.raises(ModelError):
            pome.forward_backward(*args)
        return
    assert_fb_close(pome.forward_backward(*args), want, n_frames)
    (p_n, path_n), (p_p, path_p) = numba.viterbi(*args), pome.viterbi(*args)
    assert abs(p_n - p_p) / n_frames <= TOL
    np.testing.assert_array_equal(path_n, path_p)


@pytest.mark.parametrize(("n_branches", "n_states", "n_frames"), [(5, 10, 400), (5, 5, 300), (3, 1, 50)])
def test_backends_agree_on_parallel_topology(n_branches, n_states, n_frames, rng):
    src, dst, log_a, log_start, log_end = parallel_topology(rng, n_branches, n_states)
    k = n_branches * n_states
    log_b = multivariate_normal(np.zeros(2), np.eye(2)).logpdf(rng.normal(size=(n_frames * k, 2)))
    log_b = log_b.reshape(n_frames, k) * rng.uniform(0.5, 3.0, k)
    args = (log_b, src, dst, log_a, log_start, log_end)
    numba, pome = get_backend("numba"), get_backend("pomegranate")
    want = numba.forward_backward(*args)
    assert_fb_close(pome.forward_backward(*args), want, n_frames)
    (p_n, path_n), (p_p, path_p) = numba.viterbi(*args), pome.viterbi(*args)
    assert abs(p_n - p_p) / n_frames <= TOL
    np.testing.assert_array_equal(path_n, path_p)
    assert want[2].sum() == pytest.approx(n_frames - 1, rel=1e-9)  # Σξ = T-1 transitions


# ----------------------------------------------------------------------------- pomegranate specifics


def test_pomegranate_restores_default_dtype_and_uses_float64(rng):
    import torch

    pome = get_backend("pomegranate")
    args = random_sparse(rng, 3, 4)
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float32)
    try:
        log_lik, _, _ = pome.forward_backward(*args)
        assert torch.get_default_dtype() == torch.float32
        with pytest.raises(ModelError):
            pome.forward_backward(args[0][:, :2], *args[1:])
        assert torch.get_default_dtype() == torch.float32
    finally:
        torch.set_default_dtype(previous)
    # float32 would lose ~1e-7 relative per step; float64 matches enumeration to ~1e-12
    assert log_lik == pytest.approx(brute_force(*args)[0], abs=1e-10)


def test_pomegranate_keeps_end_weights_unnormalised(rng):
    # pomegranate 1.1 renormalises ends with each row in its M-step; the backend must not:
    # scaling every end weight by c adds log c to the log-likelihood and leaves γ, ξ unchanged.
    pome = get_backend("pomegranate")
    args = random_sparse(rng, 4, 6)
    base = pome.forward_backward(*args)
    shifted = pome.forward_backward(*args[:5], args[5] + np.log(7.0))
    assert shifted[0] == pytest.approx(base[0] + np.log(7.0), abs=1e-12)
    np.testing.assert_allclose(shifted[1], base[1], atol=1e-12)
    np.testing.assert_allclose(shifted[2], base[2], atol=1e-12)


def test_pomegranate_merges_duplicate_edges(rng):
    pome = get_backend("pomegranate")
    log_b, src, dst, log_a, log_start, log_end = random_sparse(rng, 3, 5, density=0.8)
    dup_src, dup_dst = np.append(src, src[0]), np.append(dst, dst[0])
    split = np.append(log_a, log_a[0])
    split[0], split[-1] = log_a[0] + np.log(0.25), log_a[0] + np.log(0.75)
    one = pome.forward_backward(log_b, src, dst, log_a, log_start, log_end)
    two = pome.forward_backward(log_b, dup_src, dup_dst, split, log_start, log_end)
    assert two[0] == pytest.approx(one[0], abs=1e-12)
    # each listed edge gets its own share of the merged transition's expected count
    assert two[2][0] == pytest.approx(0.25 * one[2][0], abs=1e-12)
    assert two[2][-1] == pytest.approx(0.75 * one[2][0], abs=1e-12)
    np.testing.assert_allclose(two[2][1:-1], one[2][1:], atol=1e-12)
    # and the oracle agrees
    want = brute_force(log_b, dup_src, dup_dst, split, log_start, log_end)
    assert_fb_close(two, want[:3], len(log_b))


def test_pomegranate_bad_input_messages(rng):
    pome = get_backend("pomegranate")
    log_b, src, dst, log_a, log_start, log_end = random_sparse(rng, 3, 4)
    with pytest.raises(ModelError, match="log_b must have shape"):
        pome.forward_backward(log_b[0], src, dst, log_a, log_start, log_end)
    with pytest.raises(ModelError, match="one length"):
        pome.viterbi(log_b, src, dst[:-1], log_a, log_start, log_end)
    with pytest.raises(ModelError, match=r"lie in \[0, 3\)"):
        pome.forward_backward(log_b, src + 3, dst, log_a, log_start, log_end)
    bad = log_b.copy()
    bad[1, 1] = np.nan
    with pytest.raises(ModelError, match="log_b contains NaN"):
        pome.forward_backward(bad, src, dst, log_a, log_start, log_end)
    with pytest.raises(ModelError, match=r"log_end must have shape \(3,\)"):
        pome.viterbi(log_b, src, dst, log_a, log_start, log_end[:2])
    with pytest.raises(ModelError, match="integer state indices"):
        pome.viterbi(log_b, src.astype(float), dst, log_a, log_start, log_end)


def test_pomegranate_device_env(monkeypatch, rng):
    import torch

    pome = get_backend("pomegranate")
    args = random_sparse(rng, 3, 4)
    monkeypatch.setenv("ANALYSIS_TORCH_DEVICE", "not-a-device")
    with pytest.raises(ModelError, match="ANALYSIS_TORCH_DEVICE"):
        pome.forward_backward(*args)
    monkeypatch.setenv("ANALYSIS_TORCH_DEVICE", "cuda")
    if torch.cuda.is_available():
        got = pome.forward_backward(*args)
        assert_fb_close(got, brute_force(*args)[:3], 4)
    else:
        with pytest.raises(ModelError, match="torch.cuda.is_available"):
            pome.viterbi(*args)


# ----------------------------------------------------------------------------- hmmlearn


def _gaussian_structure(rng, covariance_type, n_branches=2, n_states=3, n_dim=2):
    """A parallel-HMM structure with hmmlearn-compatible rows (no end mass) and Gaussian emissions."""
    k = n_branches * n_states
    src, dst, log_a, log_start, _ = parallel_topology(rng, n_branches, n_states)
    transmat = np.zeros((k, k))
    np.add.at(transmat, (src, dst), np.exp(log_a))
    transmat /= transmat.sum(axis=1, keepdims=True)  # hmmlearn has no end state: rows sum to 1
    startprob = np.exp(log_start)
    means = rng.normal(0.0, 3.0, (k, n_dim))
    if covariance_type == "full":
        factors = rng.normal(0.0, 0.5, (k, n_dim, n_dim))
        covars = factors @ factors.transpose(0, 2, 1) + 0.5 * np.eye(n_dim)
    else:
        covars = rng.uniform(0.3, 2.0, (k, n_dim))
    return startprob, transmat, means, covars


def _log_b(X, means, covars, covariance_type):
    full = covars if covariance_type == "full" else np.stack([np.diag(c) for c in covars])
    return np.stack([multivariate_normal(m, c).logpdf(X) for m, c in zip(means, full)], axis=1)


def _hmmlearn_model(startprob, transmat, means, covars, covariance_type, params="stmc", n_iter=1):
    hmm = pytest.importorskip("hmmlearn.hmm")
    model = hmm.GaussianHMM(
        n_components=len(startprob), covariance_type=covariance_type, init_params="",
        params=params, n_iter=n_iter, tol=0.0, implementation="log",
    )
    model.startprob_, model.transmat_, model.means_ = startprob, transmat, means
    model.covars_ = covars
    return model


@pytest.mark.parametrize("covariance_type", ["full", "diag"])
def test_score_matches_hmmlearn(backend, covariance_type, rng):
    startprob, transmat, means, covars = _gaussian_structure(rng, covariance_type)
    model = _hmmlearn_model(startprob, transmat, means, covars, covariance_type)
    X, _ = model.sample(300, random_state=int(rng.integers(1 << 30)))
    src, dst = np.nonzero(transmat)
    with np.errstate(divide="ignore"):
        log_start = np.log(startprob)
    log_lik, _, _ = backend.forward_backward(
        _log_b(X, means, covars, covariance_type), src, dst, np.log(transmat[src, dst]),
        log_start, np.zeros(len(startprob)),  # hmmlearn: every state may end, weight 1
    )
    assert abs(log_lik - model.score(X)) / len(X) <= TOL


@pytest.mark.parametrize("covariance_type", ["full", "diag"])
def test_one_em_step_matches_hmmlearn(backend, covariance_type, rng):
    startprob, transmat, means, covars = _gaussian_structure(rng, covariance_type)
    model = _hmmlearn_model(startprob, transmat, means, covars, covariance_type)
    lengths = [120, 200, 90]
    X, _ = model.sample(sum(lengths), random_state=int(rng.integers(1 << 30)))
    src, dst = np.nonzero(transmat)
    log_a = np.log(transmat[src, dst])
    with np.errstate(divide="ignore"):
        log_start = np.log(startprob)
    k = len(startprob)
    total, occ, first, trans, sums = 0.0, np.zeros(k), np.zeros(k), np.zeros(src.size), 0
    bounds = np.cumsum([0] + lengths)
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        log_lik, gamma, xi = backend.forward_backward(
            _log_b(X[lo:hi], means, covars, covariance_type), src, dst, log_a, log_start,
            np.zeros(k))
        total += log_lik
        occ += gamma.sum(axis=0)
        first += gamma[0]
        trans += xi
        sums = sums + gamma.T @ X[lo:hi]
    new_means = sums / occ[:, None]
    new_trans = np.zeros((k, k))
    new_trans[src, dst] = trans
    new_trans /= new_trans.sum(axis=1, keepdims=True)

    model.fit(X, lengths)
    assert abs(total - model.monitor_.history[0]) / len(X) <= TOL
    np.testing.assert_allclose(model.means_, new_means, atol=TOL, rtol=0)
    np.testing.assert_allclose(model.transmat_, new_trans, atol=TOL, rtol=0)
    np.testing.assert_allclose(model.startprob_, first / len(lengths), atol=TOL, rtol=0)
    assert np.all(model.transmat_[transmat == 0] == 0)  # the structures coincide after the step


# ----------------------------------------------------------------------------- ParallelHMM EM


@pytest.mark.parametrize("covariance", ["full", "diag"])
def test_parallel_hmm_em_identical_across_backends(covariance, rng):
    from analysis.hmm.parallel import ParallelHMM

    src, dst, log_a, log_start, log_end = parallel_topology(rng, 2, 3)
    means = np.array([[-2.0, 0.0], [0.0, 1.0], [2.0, 0.0], [0.0, -3.0], [3.0, 3.0], [-3.0, 3.0]])
    X = [means[np.repeat(np.arange(6), 8)[np.arange(n) % 48]] + rng.normal(0, 0.7, (n, 2))
         for n in (150, 190)]
    fits = {}
    for name in BACKENDS:
        fits[name] = ParallelHMM(2, 3, emission="gaussian", covariance=covariance, backend=name,
                                 random_state=7, max_iter=3, tol=0.0, n_init=1,
                                 moves=()).fit(X)  # EM alone (the default's state moves would refit)
    n_frames = sum(len(x) for x in X)
    numba_ll = np.asarray(fits["numba"].monitor_) / n_frames
    pome_ll = np.asarray(fits["pomegranate"].monitor_) / n_frames
    assert len(numba_ll) == len(pome_ll) == 4  # initial model + 3 EM iterations
    np.testing.assert_allclose(pome_ll, numba_ll, atol=TOL, rtol=0)
    np.testing.assert_allclose(fits["pomegranate"].means_, fits["numba"].means_, atol=1e-8)
    np.testing.assert_allclose(fits["pomegranate"].transmat_, fits["numba"].transmat_, atol=1e-8)
    assert np.all(np.diff(numba_ll) >= -1e-12)  # EM does not decrease the likelihood
    # both decode the same best path
    lp_n, path_n = fits["numba"].decode(X[0])
    lp_p, path_p = fits["pomegranate"].decode(X[0])
    assert abs(lp_n - lp_p) / len(X[0]) <= TOL
    np.testing.assert_array_equal(path_n, path_p)
