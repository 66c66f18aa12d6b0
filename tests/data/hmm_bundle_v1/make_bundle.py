"""Writes the model bundles of this folder with the code of its commit (run once, before the
emission-component refactor of issue 9, at main f2093e5); tests/test_hmm_bundle_compat.py checks
that later code loads them and gives identical labels, paths, scores and samples.

    PYTHONPATH=src python tests/data/hmm_bundle_v1/make_bundle.py
"""
from pathlib import Path

import numpy as np

from analysis.hmm.parallel import ParallelHMM

HERE = Path(__file__).parent


def main():
    rng = np.random.default_rng(2007)
    out = {}
    # Gaussian, full and diag: 3 branches x 4 states, 3-D
    M, N, D = 3, 4, 3
    means = rng.normal(0, 3, (M * N, D))
    covars = np.tile(np.eye(D) * 0.4, (M * N, 1, 1))
    truth = ParallelHMM.from_params(np.full(M * N, 0.6), [0.5, 0.3, 0.2], means=means, covars=covars, n_states=N)
    X, _ = truth.sample(600, np.random.default_rng(1))
    for cov in ("full", "diag"):
        model = ParallelHMM(M, N, covariance=cov, n_init=2, n_screen=2, max_iter=6, random_state=0).fit(
            [X[:300], X[300:]])
        name = f"gauss_{cov}"
        model.save(HERE / name)
        Xq = model.sample(150, np.random.default_rng(3))[0]
        out[f"{name}_X"] = Xq
        out[f"{name}_path"] = model.decode(Xq)[1]
        out[f"{name}_labels"] = model.branch_labels(Xq)
        out[f"{name}_score"] = np.array(model.score(Xq))
        out[f"{name}_sample"] = model.sample(80, np.random.default_rng(4))[0]
        out[f"{name}_branch"] = model.sample_branch(1, 9, np.random.default_rng(5))[1]
    # categorical, two streams
    B = [rng.dirichlet(np.full(v, 0.4), size=M * N) for v in (4, 5)]
    truth = ParallelHMM.from_params(np.full(M * N, 0.7), [0.4, 0.4, 0.2], emissionprob=B, n_states=N)
    L, _ = truth.sample(700, np.random.default_rng(6))
    model = ParallelHMM(M, N, emission="categorical", n_symbols=[4, 5], n_init=2, n_screen=2, max_iter=6,
                        random_state=0).fit(L)
    model.save(HERE / "categorical")
    Lq = model.sample(150, np.random.default_rng(3))[0]
    out["categorical_X"] = Lq
    out["categorical_path"] = model.decode(Lq)[1]
    out["categorical_labels"] = model.branch_labels(Lq)
    out["categorical_labels_stream0"] = model.branch_labels(Lq, streams=[0])
    out["categorical_score"] = np.array(model.score(Lq))
    out["categorical_sample"] = model.sample(80, np.random.default_rng(4))[0]
    out["categorical_branch"] = model.sample_branch(2, 9, np.random.default_rng(5))[1]
    np.savez(HERE / "expected.npz", **out)


if __name__ == "__main__":
    main()
