"""The one inference rule of analysis.evaluation.stats: the interval excludes 0 exactly when
p < α, from the same replicates; checked on replicates built so that an interpolated quantile
and the p-value disagree, and against a brute-force count."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.core.errors import ParameterError
from analysis.evaluation.stats import difference_summary, format_p, inference


def _reps(n: int, n_nonpositive: int, rng, zeros: int = 0) -> np.ndarray:
    """n replicates, ``n_nonpositive`` of them ≤ 0 (``zeros`` of those exactly 0), the rest > 0."""
    neg = -rng.uniform(0.01, 1.0, n_nonpositive - zeros)
    pos = rng.uniform(0.01, 2.0, n - n_nonpositive)
    return rng.permutation(np.concatenate([neg, np.zeros(zeros), pos]))


def _p_brute(r: np.ndarray) -> float:
    """Two-sided p by counting in Python, the module's (1 + count) / (1 + n) convention."""
    le = sum(1 for x in r if x <= 0)
    ge = sum(1 for x in r if x >= 0)
    return min(1.0, 2 * (1 + min(le, ge)) / (1 + len(r)))


def test_interval_and_p_agree_where_an_interpolated_quantile_did_not():
    """25 of 1000 replicates ≤ 0: np.quantile's 2.5 % point is > 0 ("≠ 0") while
    p = 2·26/1001 = 0.052 — Table 1's [+0.020, +1.674] beside p = 0.052. One rule: neither."""
    rng = np.random.default_rng(7)
    r = _reps(1000, 25, rng)
    assert np.quantile(r, 0.025) > 0 and _p_brute(r) > 0.05  # the two old rules disagree here
    lo, hi, p = inference(r)
    assert lo <= 0 < hi and p == pytest.approx(52 / 1001)
    lo, hi, p = inference(_reps(1000, 24, rng))  # one fewer: both say ≠ 0
    assert lo > 0 and p == pytest.approx(50 / 1001) and p < 0.05


@pytest.mark.parametrize("level", [0.95, 0.9, 0.99])
@pytest.mark.parametrize("n", [100, 199, 400, 1000, 1001])
def test_interval_excludes_zero_iff_p_below_alpha(n, level):
    rng = np.random.default_rng(n)
    alpha = round(1 - level, 12)
    if n < 2 / alpha:  # too few replicates to reach p < α: refused, not answered
        with pytest.raises(ParameterError, match=f"n_boot ≥ {round(2 / alpha)}"):
            inference(np.ones(n), level)
        return
    seen = set()
    for c in range(0, min(n, 80)):
        for sign in (1, -1):
            for zeros in (0, min(c, 2)):
                r = sign * _reps(n, c, rng, zeros)
                lo, hi, p = inference(r, level)
                assert p == pytest.approx(_p_brute(r))
                excludes = lo > 0 or hi < 0
                assert excludes == (p < alpha), (n, c, sign, zeros, lo, hi, p)
                assert lo <= np.quantile(r, 0.5) <= hi
                seen.add(excludes)
    assert seen == {True, False}  # both outcomes were exercised


def test_summary_format_and_refusals():
    s = difference_summary(0.5, np.ones(200))
    assert s["ci_low"] == s["ci_high"] == 1.0 and s["p_value"] == pytest.approx(2 / 201)
    assert np.isnan(difference_summary(0.0, np.full(200, np.nan))["p_value"])
    with pytest.raises(ParameterError, match="n_boot ≥ 40"):
        inference(np.ones(30))
    with pytest.raises(ParameterError, match="level"):
        inference(np.ones(100), level=95)
    # a printed p never crosses α by rounding: every p that 1000 replicates can give
    for c in range(0, 1001):
        p = min(1.0, 2 * (1 + c) / 1001)
        assert (float(format_p(p)) < 0.05) == (p < 0.05), (c, format_p(p))
    assert format_p(50 / 1001) == "0.04995" and format_p(0.5) == "0.500" and format_p(np.nan) == "–"
