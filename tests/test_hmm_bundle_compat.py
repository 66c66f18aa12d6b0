"""Model bundles written by the code before issue 9's refactor (tests/data/hmm_bundle_v1, see its
make_bundle.py) load with today's code and give identical paths, labels, scores and samples."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis.hmm.parallel import ParallelHMM

BUNDLE = Path(__file__).parent / "data" / "hmm_bundle_v1"


@pytest.fixture(scope="module")
def expected():
    with np.load(BUNDLE / "expected.npz") as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("name", ["gauss_full", "gauss_diag", "categorical"])
def test_v1_bundle_loads_with_identical_outputs(expected, name):
    model = ParallelHMM.load(BUNDLE / name)
    Xq = expected[f"{name}_X"]
    np.testing.assert_array_equal(model.decode(Xq)[1], expected[f"{name}_path"])
    np.testing.assert_array_equal(model.branch_labels(Xq), expected[f"{name}_labels"])
    np.testing.assert_array_equal(model.sample(80, np.random.default_rng(4))[0], expected[f"{name}_sample"])
    m = 2 if name == "categorical" else 1
    np.testing.assert_array_equal(model.sample_branch(m, 9, np.random.default_rng(5))[1], expected[f"{name}_branch"])
    if name == "categorical":
        np.testing.assert_array_equal(model.branch_labels(Xq, streams=[0]), expected["categorical_labels_stream0"])


@pytest.mark.parametrize("name", ["gauss_full", "gauss_diag", "categorical"])
def test_v1_bundle_scores_as_before(expected, name):
    """A v1 bundle keeps its end rule (a sequence ends in a branch's last state), so scores match."""
    model = ParallelHMM.load(BUNDLE / name)
    assert model.score(expected[f"{name}_X"]) == pytest.approx(float(expected[f"{name}_score"]), rel=1e-10)
