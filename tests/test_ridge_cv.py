"""``prosody_regression``'s cross-validated ridge (issue 23: from sufficient statistics instead of
sklearn's grid search) against sklearn itself: the same held-out R² per strength as
``GridSearchCV(Ridge(), cv=KFold(5))``, the same strength as ``RidgeCV``, and a fitted
``ProsodyRegression`` bit-identical to the ``RidgeCV`` fit it replaces."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.linear_model import Ridge, RidgeCV
from sklearn.model_selection import GridSearchCV, KFold

from analysis.core.errors import ParameterError
from analysis.features.windows import windowed_prosody
from analysis.models.variants import ProsodyRegression
from analysis.models.variants.common import block_bounds
from analysis.models.variants.regression import blocked_ridge_cv

ALPHAS = np.logspace(-2, 4, 13)


def planted(rng, n, p=33, q=6, signal=0.3):
    X = rng.standard_normal((n, p))
    X = (X - X.mean(0)) / X.std(0)
    beta = np.zeros((p, q))
    beta[:q, :q] = signal * np.eye(q)
    return X, X @ beta + 2.0 * rng.standard_normal((n, q)) + 10.0


@pytest.mark.parametrize("n", [23, 1003, 6000])
def test_scores_equal_sklearns_grid_search(n, rng):
    X, Y = planted(rng, n)
    gs = GridSearchCV(Ridge(), {"alpha": ALPHAS}, cv=KFold(5)).fit(X, Y)
    ours = blocked_ridge_cv(X, Y, ALPHAS, 5)
    np.testing.assert_allclose(ours, gs.cv_results_["mean_test_score"], rtol=0, atol=1e-10)
    assert ALPHAS[np.argmax(ours)] == RidgeCV(alphas=ALPHAS, cv=KFold(5)).fit(X, Y).alpha_


def test_a_constant_output_on_a_fold_scores_as_r2_score_does(rng):
    X, Y = planted(rng, 500, q=2)
    Y[:100, 1] = 3.0     # constant on the first fold
    gs = GridSearchCV(Ridge(), {"alpha": ALPHAS}, cv=KFold(5)).fit(X, Y)
    np.testing.assert_allclose(blocked_ridge_cv(X, Y, ALPHAS, 5),
                               gs.cv_results_["mean_test_score"], atol=1e-10)


def test_block_bounds_are_kfolds_test_folds():
    for n, k in [(10, 5), (23, 5), (7, 3), (2, 2)]:
        folds = [(te.min(), te.max() + 1) for _, te in KFold(k).split(np.zeros(n))]
        b = block_bounds(n, k)
        assert list(zip(b[:-1], b[1:])) == folds
    with pytest.raises(ParameterError, match="n_folds"):
        block_bounds(3, 5)


def test_prosody_regression_is_bit_identical_to_the_ridgecv_fit(rng):
    """The fit before issue 23 (``RidgeCV(cv=KFold(5))`` on the standardised windows) as the
    oracle: the same strength, coefficients, intercepts and residual covariance, bit for bit."""
    T = 3000
    pros = [rng.standard_normal((T, 3)), rng.standard_normal((T // 2, 3))]
    fg = [np.cumsum(rng.standard_normal((len(p), 6)), axis=0) * 0.1 + 2 * p[:, :1]
          for p in pros]
    reg = ProsodyRegression(half_width=6, stride=3, lag=2).fit(pros, fg)
    X = np.concatenate([windowed_prosody(p, half_width=6, stride=3, lag=2) for p in pros])
    Y = np.concatenate(fg)
    Xs = (X - reg.x_mean_) / reg.x_scale_
    old = RidgeCV(alphas=np.asarray(reg.alphas), cv=KFold(5)).fit(Xs, Y)
    assert reg.alpha_ == old.alpha_
    np.testing.assert_array_equal(reg.coef_, old.coef_)
    np.testing.assert_array_equal(reg.intercept_, old.intercept_)
    np.testing.assert_array_equal(reg.residual_cov_, np.cov(Y - old.predict(Xs), rowvar=False))
