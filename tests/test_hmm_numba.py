"""The numba backend against brute-force enumeration of all state paths (dynamax-style oracle)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from analysis.core.errors import ModelError
from analysis.hmm.backends import get_backend
from analysis.hmm.topology import ParallelTopology

nb = get_backend("numba")


def _random_model(rng, M, N):
    topo = ParallelTopology(M, N)
    selfloop = rng.uniform(0.2, 0.8, topo.n_total)
    entry = rng.dirichlet(np.ones(M))
    return topo, selfloop, entry


def _enumerate(log_b, start, A, end):
    """All K^T paths: returns (log Σ P, best log P, best path, posterior gamma, xi dense)."""
    T, K = log_b.shape
    paths = np.array(list(itertools.product(range(K), repeat=T)))
    with np.errstate(divide="ignore"):
        lp = np.log(start[paths[:, 0]]) + np.log(end[paths[:, -1]])
        lp = lp + log_b[np.arange(T)[None, :], paths].sum(axis=1)
        for t in range(1, T):
            lp = lp + np.log(A[paths[:, t - 1], paths[:, t]])
    finite = np.isfinite(lp)
    top = lp[finite].max()
    w = np.exp(lp - top)
    total = top + np.log(w.sum())
    post = w / w.sum()
    gamma = np.zeros((T, K))
    for t in range(T):
        np.add.at(gamma[t], paths[:, t], post)
    xi = np.zeros((K, K))
    for t in range(1, T):
        np.add.at(xi, (paths[:, t - 1], paths[:, t]), post)
    best = int(np.argmax(lp))
    return total, lp[best], paths[best], gamma, xi


@pytest.mark.parametrize("T", [2, 3, 5, 8])
def test_forward_backward_and_viterbi_match_enumeration(rng, T):
    topo, selfloop, entry = _random_model(rng, 2, 2)
    src, dst = topo.edges
    log_a, log_start, log_end = topo.log_edge_probs(selfloop, entry)
    a, start, end = topo.edge_probs(selfloop, entry)
    A = topo.dense_transmat(selfloop, entry)
    log_b = rng.normal(0.0, 2.0, (T, topo.n_total))
    total, best_lp, best_path, gamma_ref, xi_ref = _enumerate(log_b, start, A, end)

    log_lik, gamma, xi = nb.forward_backward(log_b, src, dst, log_a, log_start, log_end)
    assert log_lik == pytest.approx(total, abs=1e-10)
    np.testing.assert_allclose(gamma, gamma_ref, atol=1e-12)
    xi_dense = np.zeros_like(xi_ref)
    np.add.at(xi_dense, (src, dst), xi)
    np.testing.assert_allclose(xi_dense, xi_ref, atol=1e-12)

    log_prob, path = nb.viterbi(log_b, src, dst, log_a, log_start, log_end)
    assert log_prob == pytest.approx(best_lp, abs=1e-10)
    np.testing.assert_array_equal(path, best_path)


def test_wide_emission_range_does_not_underflow(rng):
    """Frames where the best-fitting state is unreachable (log_b gap ~ 5000) keep a finite likelihood."""
    topo, selfloop, entry = _random_model(rng, 2, 3)
    src, dst = topo.edges
    log_a, log_start, log_end = topo.log_edge_probs(selfloop, entry)
    T = 6
    log_b = rng.normal(0.0, 1.0, (T, topo.n_total))
    log_b[0, 1] = 5000.0  # state 1 cannot be occupied at frame 0
    log_b[1:, :] -= 3000.0
    ll, gamma, _ = nb.forward_backward(log_b, src, dst, log_a, log_start, log_end)
    # log-domain reference forward pass (no scaling at all)
    A = topo.dense_transmat(selfloop, entry)
    with np.errstate(divide="ignore"):
        logA = np.log(A)
    la = log_start + log_b[0]
    for t in range(1, T):
        la = np.logaddexp.reduce(la[:, None] + logA, axis=0) + log_b[t]
    ll_ref = np.logaddexp.reduce(la + log_end)
    assert np.isfinite(ll)
    assert ll == pytest.approx(ll_ref, rel=1e-12)
    np.testing.assert_allclose(gamma.sum(axis=1), 1.0, atol=1e-12)
    assert gamma[0, 1] == 0.0


def test_categorical_impossible_emissions(rng):
    """-inf emissions (zero-probability symbols) are handled exactly."""
    topo, selfloop, entry = _random_model(rng, 2, 2)
    src, dst = topo.edges
    log_a, log_start, log_end = topo.log_edge_probs(selfloop, entry)
    A = topo.dense_transmat(selfloop, entry)
    a, start, end = topo.edge_probs(selfloop, entry)
    log_b = rng.normal(0.0, 1.0, (6, 4))
    log_b[2, [0, 3]] = -np.inf
    total, best_lp, best_path, _, _ = _enumerate(log_b, start, A, end)
    assert nb.forward_backward(log_b, src, dst, log_a, log_start, log_end)[0] == pytest.approx(total, abs=1e-10)
    lp, path = nb.viterbi(log_b, src, dst, log_a, log_start, log_end)
    assert lp == pytest.approx(best_lp, abs=1e-10)
    np.testing.assert_array_equal(path, best_path)


def test_too_short_sequence_raises(rng):
    topo, selfloop, entry = _random_model(rng, 2, 4)
    src, dst = topo.edges
    args = topo.log_edge_probs(selfloop, entry)
    log_b = np.zeros((3, topo.n_total))
    with pytest.raises(ModelError, match="zero probability"):
        nb.forward_backward(log_b, src, dst, *args)
    with pytest.raises(ModelError, match="zero probability"):
        nb.viterbi(log_b, src, dst, *args)
    # exactly N frames is possible
    ll, gamma, _ = nb.forward_backward(np.zeros((4, topo.n_total)), src, dst, *args)
    np.testing.assert_allclose(gamma.sum(axis=1), 1.0)


def test_bad_arrays_raise():
    topo = ParallelTopology(2, 2)
    src, dst = topo.edges
    args = topo.log_edge_probs(np.full(4, 0.5), np.full(2, 0.5))
    with pytest.raises(ModelError, match="NaN"):
        nb.forward_backward(np.full((3, 4), np.nan), src, dst, *args)
    with pytest.raises(ModelError, match="shape"):
        nb.forward_backward(np.zeros((3, 5)), src, dst, *args)
    for bad in (np.nan, np.inf):  # one bad entry among finite ones, wherever it sits in the row
        for k in range(4):
            log_b = np.full((3, 4), -1.0)
            log_b[1, 0] = -np.inf
            log_b[2, k] = bad
            with pytest.raises(ModelError, match="NaN or \\+inf"):
                nb.forward_backward(log_b, src, dst, *args)
            with pytest.raises(ModelError, match="NaN or \\+inf"):
                nb.viterbi(log_b, src, dst, *args)
    log_b = np.full((4, 4), -1.0)
    log_b[1] = -np.inf  # no state can emit frame 1: the scaled pass stops there ...
    log_b[3, 2] = np.nan  # ... before it reaches the NaN, which is still the error reported
    with pytest.raises(ModelError, match="NaN or \\+inf"):
        nb.forward_backward(log_b, src, dst, *args)


def test_row_shift_is_the_finite_row_max():
    log_b = np.array([[-3.0, -1.0, -np.inf], [-np.inf, -np.inf, -np.inf], [2.0, -7.0, 1.0]])
    shift, bad = nb._row_shift(log_b)
    np.testing.assert_array_equal(shift, [-1.0, 0.0, 2.0])
    assert not bad


def test_shifted_exponentials_are_the_c_librarys_on_any_cpu():
    """The general pass's b̂ = exp(max(log_b − row max, −700)), against Python's ``math.exp`` (the C
    library's) element by element, to the bit: the exponential of the parallel topology's forward
    loop. numpy's float64 exp (which this pass used before) is that function only on CPUs without
    AVX-512; on a Zen 5 box its own SIMD code differed in the last bit and the general and parallel
    passes parted there."""
    import math

    rng = np.random.default_rng(16)
    log_b = rng.normal(0.0, 40.0, (300, 17))
    log_b[5] = -np.inf  # a frame no state emits: shift 0, every b̂ e^-700
    b_hat = np.empty_like(log_b)
    shift, bad = nb._shift_rows(log_b, b_hat)
    assert not bad
    for t in range(log_b.shape[0]):
        c = max(log_b[t].max(), -np.inf) if np.isfinite(log_b[t]).any() else 0.0
        assert shift[t] == c
        want = [math.exp(max(x - c, -700.0)) for x in log_b[t].tolist()]
        assert b_hat[t].tolist() == want, t


def test_mass_on_badly_fitting_states_uses_exact_shift():
    """Frame 0: the best-fitting state has prior 1e-250, the likely one fits 1000 nats worse."""
    topo = ParallelTopology(2, 2)
    src, dst = topo.edges
    selfloop = np.full(4, 0.5)
    entry = np.array([1e-250, 1.0])
    log_a, log_start, log_end = topo.log_edge_probs(selfloop, entry)
    log_b = np.zeros((4, 4))
    log_b[0] = [0.0, 0.0, -1000.0, -1000.0]
    ll, gamma, _ = nb.forward_backward(log_b, src, dst, log_a, log_start, log_end)
    A = topo.dense_transmat(selfloop, entry)
    with np.errstate(divide="ignore"):
        logA = np.log(A)
    la = log_start + log_b[0]
    for t in range(1, 4):
        la = np.logaddexp.reduce(la[:, None] + logA, axis=0) + log_b[t]
    assert ll == pytest.approx(np.logaddexp.reduce(la + log_end), rel=1e-12)
    assert gamma[0, 0] == pytest.approx(1.0)


def test_edge_order_and_random_graphs_match_enumeration(rng):
    """Any edge order, any sparse graph: the kernel's grouping by source / destination is exact."""
    K, T = 4, 5
    mask = rng.random((K, K)) < 0.6
    mask[np.arange(K), (np.arange(K) + 1) % K] = True  # keep every state reachable
    src, dst = np.nonzero(mask)
    perm = rng.permutation(src.size)
    src, dst = src[perm], dst[perm]
    A = np.zeros((K, K))
    A[src, dst] = rng.uniform(0.1, 1.0, src.size)
    A /= A.sum(1, keepdims=True)
    start, end = rng.dirichlet(np.ones(K)), rng.uniform(0.1, 1.0, K)
    log_b = rng.normal(0.0, 2.0, (T, K))
    total, _, _, gamma_ref, xi_ref = _enumerate(log_b, start, A, end)
    ll, gamma, xi = nb.forward_backward(log_b, src, dst, np.log(A[src, dst]), np.log(start), np.log(end))
    assert ll == pytest.approx(total, abs=1e-10)
    np.testing.assert_allclose(gamma, gamma_ref, atol=1e-12)
    np.testing.assert_allclose(xi, xi_ref[src, dst], atol=1e-12)


def test_out_and_work_buffers(rng):
    topo, selfloop, entry = _random_model(rng, 3, 2)
    src, dst = topo.edges
    args = topo.log_edge_probs(selfloop, entry)
    log_b = rng.normal(0.0, 2.0, (50, topo.n_total))
    ll, gamma, xi = nb.forward_backward(log_b, src, dst, *args)
    big = np.full((60, topo.n_total), 7.0)
    work = np.full_like(log_b, np.nan)  # scratch contents must not matter
    ll2, gamma2, xi2 = nb.forward_backward(log_b, src, dst, *args, out=big[5:55], work=work)
    assert gamma2.base is big and ll2 == ll
    np.testing.assert_array_equal(big[5:55], gamma)
    np.testing.assert_array_equal(xi2, xi)
    assert (big[:5] == 7.0).all() and (big[55:] == 7.0).all()
    with pytest.raises(ModelError, match="out= must be a writeable C-contiguous float64 array of shape"):
        nb.forward_backward(log_b, src, dst, *args, out=np.empty((49, topo.n_total)))
    with pytest.raises(ModelError, match="work= must be"):
        nb.forward_backward(log_b, src, dst, *args, work=np.empty((topo.n_total, 50)).T)


def test_split_passes_and_log_b_as_scratch(rng):
    """forward_pass + backward_pass == forward_backward, also with work=log_b (log_b overwritten)."""
    topo, selfloop, entry = _random_model(rng, 3, 3)
    src, dst = topo.edges
    args = topo.log_edge_probs(selfloop, entry)
    log_b = rng.normal(0.0, 3.0, (40, topo.n_total))
    log_b[7, 2] = -np.inf
    ll, gamma, xi = nb.forward_backward(log_b, src, dst, *args)
    ll2, gamma2, xi2 = nb.backward_pass(nb.forward_pass(log_b, src, dst, *args))
    assert ll2 == ll
    np.testing.assert_array_equal(gamma2, gamma)
    np.testing.assert_array_equal(xi2, xi)
    scratch = log_b.copy()
    ll3, gamma3, xi3 = nb.forward_backward(scratch, src, dst, *args, work=scratch)
    assert ll3 == ll
    np.testing.assert_array_equal(gamma3, gamma)
    np.testing.assert_array_equal(xi3, xi)
    assert not np.array_equal(scratch, log_b)  # it really was the scratch space


def test_no_subnormal_posteriors_and_the_exp_floor_match_log_space(rng):
    """Sharp emissions (log_b gaps of thousands of nats): the scaled pass, which drops terms and
    posteriors <= 1e-300 and floors the shifted logs at −700 before numpy's exp, agrees with the
    exact log-domain forward–backward (an independent recursion with logaddexp per edge), and γ holds
    no subnormal number where the exact γ does. (On data drawn from the model: on adversarial data
    a filtered mass below 1e-300 can hold the path that wins later, which no scaled float64 pass
    represents; the log-domain pass is the fallback only for zero probability.)"""
    topo, selfloop, entry = _random_model(rng, 3, 4)
    src, dst = topo.edges
    log_a, log_start, log_end = topo.log_edge_probs(selfloop, entry)
    K, T = topo.n_total, 600
    A = topo.dense_transmat(selfloop, entry)
    _, start, _ = topo.edge_probs(selfloop, entry)
    path = [rng.choice(K, p=start)]
    for _ in range(T - 1):
        path.append(rng.choice(K, p=A[path[-1]] / A[path[-1]].sum()))
    mu = np.linspace(-6.0, 6.0, K)[rng.permutation(K)]
    x = mu[path] + rng.normal(0.0, 0.2, T)  # drawn from the model: the scaled pass's domain
    log_b = -0.5 * ((x[:, None] - mu[None, :]) / 0.2) ** 2  # gaps up to ~1800 nats
    ref_gamma = np.empty((T, K))
    ref_ll, ref_xi = nb._forward_backward_log(log_b, src, dst, log_a, log_start, np.zeros(K), ref_gamma)
    ll, gamma, xi = nb.forward_backward(log_b, src, dst, log_a, log_start, np.zeros(K))
    tiny = np.finfo(float).tiny
    assert ((ref_gamma > 0) & (ref_gamma < tiny)).any()  # the exact posteriors do reach subnormals
    assert not ((gamma > 0) & (gamma < tiny)).any()
    assert (gamma[(gamma > 0)] > 1e-300).all()
    assert ll == pytest.approx(ref_ll, rel=1e-12)
    np.testing.assert_allclose(gamma, ref_gamma, rtol=1e-8, atol=1e-290)
    np.testing.assert_allclose(xi, ref_xi, rtol=1e-8, atol=1e-290)


def _general_passes(monkeypatch):
    """The backend with its parallel-topology passes switched off: every graph takes the general
    (edge-list) passes, the second implementation the parallel ones are held to."""
    monkeypatch.setattr(nb, "parallel_shape", lambda src, dst, n_total: None)


@pytest.mark.parametrize("seed", range(6))
def test_parallel_passes_give_the_general_passes_bits(seed, monkeypatch):
    """The parallel topology's own passes (analysis.hmm.backends.parallel_passes) against the
    general edge-list passes on random models: single-state and single-branch topologies,
    self-loops of exactly 0 and 1, a branch never entered, both end rules, emissions from mild
    to thousands of nats apart (the exact-shift frames and dropped masses): the same
    log-likelihood, γ and ξ to the last bit, or the same error."""
    rng = np.random.default_rng(seed)
    for _ in range(40):
        M, N = int(rng.integers(1, 7)), int(rng.integers(1, 8))
        topo = ParallelTopology(M, N)
        K = topo.n_total
        selfloop = rng.uniform(0.0, 1.0, K)
        selfloop[rng.random(K) < 0.1] = rng.choice([0.0, 1.0])
        entry = rng.dirichlet(np.ones(M))
        if M > 1 and rng.random() < 0.3:
            entry[0] = 0.0
            entry /= entry.sum()
        src, dst = topo.edges
        log_a, log_start, log_end = topo.log_edge_probs(selfloop, entry)
        if rng.random() < 0.5:
            log_end = np.zeros(K)  # the censored end rule
        log_b = rng.normal(0.0, float(rng.choice([1.0, 10.0, 300.0])), (int(rng.integers(1, 200)), K))
        outcomes = []
        for general in (False, True):
            if general:
                _general_passes(monkeypatch)
            try:
                outcomes.append(nb.forward_backward(log_b, src, dst, log_a, log_start, log_end))
            except ModelError as exc:
                outcomes.append(str(exc))
        fast, slow = outcomes
        monkeypatch.undo()
        if isinstance(fast, str) or isinstance(slow, str):
            assert fast == slow
            continue
        assert fast[0] == slow[0]
        np.testing.assert_array_equal(fast[1], slow[1])
        np.testing.assert_array_equal(fast[2], slow[2])


def test_parallel_shape_knows_the_topology_and_nothing_else(rng):
    for M, N in [(1, 1), (1, 4), (4, 1), (5, 10), (5, 5), (6, 4)]:
        src, dst = ParallelTopology(M, N).edges
        assert nb.parallel_shape(src, dst, M * N) == (M, N)
    src, dst = ParallelTopology(3, 4).edges
    perm = rng.permutation(src.size)  # the same graph in another order: the general passes
    assert nb.parallel_shape(src[perm], dst[perm], 12) is None
    assert nb.parallel_shape(src, dst, 13) is None
    dst2 = dst.copy()
    dst2[-1] = 1  # one re-entry into a middle state
    assert nb.parallel_shape(src, dst2, 12) is None
    K = 6  # an ergodic graph of another length (the chain start's)
    src3, dst3 = np.repeat(np.arange(K), K), np.tile(np.arange(K), K)
    assert nb.parallel_shape(src3, dst3, K) is None


def test_a_stage1_fit_is_the_same_with_the_general_passes(monkeypatch):
    """A whole Λ-style fit (restarts and moves, Gaussian, full covariance) with the parallel
    passes and with the general ones: the same monitor and parameters, bit for bit."""
    from analysis.hmm.parallel import ParallelHMM
    from analysis.hmm.planted import draw, gesture_rest

    X, _, _, _ = draw(gesture_rest(0, M=3, N=5, D=3), 0, lengths=(900, 700), held_out=10)
    fits = []
    for general in (False, True):
        if general:
            _general_passes(monkeypatch)
        fits.append(ParallelHMM(n_branches=3, n_states=5, n_init=2, max_iter=12, random_state=0,
                                n_jobs=1).fit(X))
    a, b = fits
    assert a.monitor_ == b.monitor_
    np.testing.assert_array_equal(a.means_, b.means_)
    np.testing.assert_array_equal(a.covars_, b.covars_)
    np.testing.assert_array_equal(a.transmat_, b.transmat_)
