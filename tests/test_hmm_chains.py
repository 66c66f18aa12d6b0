"""The chain start of the Gaussian parallel HMMs (issue 9: a start that finds Stage-I's patterns on
the 5 × 5 prosody generator, where chunk starts did not): the greedy path cover against planted
chains, the start's branches against planted truth before any EM, the alternation of restarts."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.core.errors import ModelError
from analysis.evaluation.recovery import matched_agreement
from analysis.hmm import init
from analysis.hmm.init import chain_paths, chain_window
from analysis.hmm.parallel import ParallelHMM
from analysis.hmm.planted import branch_labels, draw, prosody_phase


def agreement(model, X, states):
    """Matched branch agreement of a fitted model's Viterbi labels with the true branches."""
    return matched_agreement(*branch_labels(model, X, states), model.n_branches, model.n_branches)[0]


def _planted_flow(rng, M, N, inner=100.0, spread=None, noise=3.0):
    """Flow of M chains of N nodes (a random labelling): strong inner links, each chain's last node
    spreading its flow over every chain's first node (π possibly unequal), plus uniform noise."""
    K = M * N
    perm = rng.permutation(K)
    chains = [perm[m * N:(m + 1) * N].tolist() for m in range(M)]
    flow = rng.uniform(0, noise, (K, K))
    pi = np.full(M, 1.0 / M) if spread is None else np.asarray(spread)
    for c in chains:
        for a, b in zip(c[:-1], c[1:]):
            flow[a, b] += inner
        for m, d in enumerate(chains):
            flow[c[-1], d[0]] += inner * pi[m]
    np.fill_diagonal(flow, 0.0)
    return chains, flow


@pytest.mark.parametrize("seed", range(5))
def test_chain_paths_recover_planted_chains(seed):
    rng = np.random.default_rng(seed)
    spread = [None, [0.36, 0.24, 0.18, 0.13, 0.09]][seed % 2]
    chains, flow = _planted_flow(rng, 5, 6, spread=spread)
    paths = chain_paths(flow, 6)
    assert sorted(map(tuple, paths)) == sorted(map(tuple, chains))


def test_chain_paths_cover_every_node_once_and_respect_the_cap():
    """Random flows (no structure): a partition of the nodes into paths of at most max_len, every
    link of a path a positive flow (oracle: the definition)."""
    rng = np.random.default_rng(3)
    for K, cap in ((7, 2), (12, 4), (20, 5)):
        flow = rng.exponential(1.0, (K, K)) * (rng.uniform(size=(K, K)) < 0.5)
        np.fill_diagonal(flow, 0.0)
        paths = chain_paths(flow, cap)
        nodes = [k for p in paths for k in p]
        assert sorted(nodes) == list(range(K))
        assert all(1 <= len(p) <= cap for p in paths)
        assert all(flow[a, b] > 0 for p in paths for a, b in zip(p[:-1], p[1:]))


@pytest.fixture(scope="module")
def prosody_data():
    truth = prosody_phase(1)
    X, S, Xt, St = draw(truth, 1, lengths=(4000, 4000), held_out=3000)
    return truth, X, S, Xt, St


def _start_agreement(method, X, S, seed):
    model = ParallelHMM(5, 5, n_init=1, max_iter=0, moves=(), random_state=seed, init_method=method).fit(X)
    pred = np.concatenate([model.branch_labels(x) for x in X])
    return matched_agreement(np.concatenate(S) // 5, pred, 5, 5)[0]


def test_chain_start_finds_the_planted_branches_before_em(prosody_data):
    """The starts themselves (max_iter=0: no EM step), 3 seeds each, on the 5 × 5 prosody generator:
    the chain start's Viterbi branches agree with the planted ones far better than the chunk
    start's (measured here 0.67–0.82 against 0.41–0.46)."""
    _, X, S, *_ = prosody_data
    chains = [_start_agreement("chains", X, S, s) for s in range(3)]
    chunks = [_start_agreement("chunks", X, S, s) for s in range(3)]
    assert np.median(chains) >= 0.65 and max(chunks) < min(chains) - 0.1, (chains, chunks)


def test_default_recovers_the_prosody_generator_reduced(prosody_data):
    """Default fit (alternating starts, moves), 2 × 4000 frames: ≥ 0.95 on train and held out."""
    _, X, S, Xt, St = prosody_data
    model = ParallelHMM(5, 5, random_state=1).fit(X)
    assert agreement(model, X, S) >= 0.95 and agreement(model, Xt, St) >= 0.95
    assert [r["init"] for r in model.restarts_] == ["chains", "chunks", "chains"]


def test_init_method_is_checked():
    with pytest.raises(ModelError, match="init_method"):
        ParallelHMM(2, 3, init_method="kmeans")
    with pytest.raises(ModelError, match="gaussian"):
        ParallelHMM(2, 3, emission="categorical", init_method="chains")
    assert ParallelHMM(2, 3, emission="categorical").init_method_ == "chunks"
    assert ParallelHMM(2, 3).init_method_ == "alternate"


def test_chain_window_takes_one_window_per_sequence(monkeypatch):
    """Above the frame budget the chain start looks at one window per sequence, its share of the
    budget long, inside the sequence, the data rows those of the window (oracle: the frames
    themselves, which carry their global index)."""
    monkeypatch.setattr(init, "_CHAIN_MAX_FRAMES", 300)
    lengths = [400, 200, 100]
    bounds = np.concatenate([[0], np.cumsum(lengths)])
    X = np.arange(700, dtype=float)[:, None] * np.ones((1, 2))
    data = {"X": X, "Xs": X.copy(), "Z": np.hstack([np.ones((700, 1)), X]), "_log_b": np.zeros((700, 6))}
    win, wb = chain_window(data, bounds, np.random.default_rng(0), 3)
    assert set(win) == {"X", "Xs", "Z"}
    sizes = np.diff(wb)
    assert sizes.tolist() == [172, 86, 43]  # ceil(len · 300 / 700)
    for i, (a, b) in enumerate(zip(wb[:-1], wb[1:])):
        rows = win["X"][a:b, 0]
        assert np.all(np.diff(rows) == 1)  # contiguous
        assert bounds[i] <= rows[0] and rows[-1] < bounds[i + 1]  # inside sequence i
    assert np.array_equal(win["Z"][:, 1], win["X"][:, 0])
    same, sb = chain_window(data, np.array([0, 250]), np.random.default_rng(0), 3)
    assert same is data and sb.tolist() == [0, 250]  # under the budget: untouched


def test_alternate_falls_back_to_chunks_on_few_frames_per_state():
    """Under 100 training frames per state every restart starts from chunks (the smoke-size
    failure of the chain start, see analysis.hmm.init.restart_method); at and above it they alternate."""
    truth = prosody_phase(2)
    X, *_ = draw(truth, 2, lengths=(1200, 1200), held_out=100)  # 2400 frames, 25 states: 96 / state
    few = ParallelHMM(5, 5, max_iter=3, moves=(), random_state=0).fit(X)
    assert [r["init"] for r in few.restarts_] == ["chunks"] * 3
    X, *_ = draw(truth, 2, lengths=(1250, 1250), held_out=100)  # exactly 100 / state
    enough = ParallelHMM(5, 5, max_iter=3, moves=(), random_state=0).fit(X)
    assert [r["init"] for r in enough.restarts_] == ["chains", "chunks", "chains"]
    forced = ParallelHMM(5, 5, max_iter=3, moves=(), random_state=0, init_method="chains").fit(X[:1])
    assert [r["init"] for r in forced.restarts_] == ["chains"] * 3
