"""Coupling diagnostics (issue 8 item 1) and the block bootstrap (item 3), against oracles:
closed-form entropies, brute-force shifted counts, planted lags and planted coupling, and the
coverage of the bootstrap interval on series with a known mean difference."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from analysis.core.errors import ParameterError
from analysis.core.labels import entropy, mutual_information
from analysis.evaluation.coupling import (continuous_coupling, correlation, label_coupling,
                                         shift_test, shifted_correlations, shifted_counts)
from analysis.evaluation.metrics import cca, fit_canonical_weights, fit_motion_cca, fixed_cca
from analysis.evaluation.stats import difference_summary, moving_block_bootstrap


def markov_labels(n, k, stay, rng):
    """Label stream with runs (serially correlated, like Stage-I labels)."""
    out = np.empty(n, dtype=np.int64)
    out[0] = rng.integers(k)
    for t in range(1, n):
        out[t] = out[t - 1] if rng.random() < stay else rng.integers(k)
    return out


def test_mi_of_identical_streams_is_the_entropy():
    x = np.array([0] * 5 + [1] * 3 + [2] * 2)
    h = -(0.5 * np.log(0.5) + 0.3 * np.log(0.3) + 0.2 * np.log(0.2))
    assert entropy(x) == pytest.approx(h, abs=1e-12)
    assert mutual_information(x, x) == pytest.approx(h, abs=1e-12)
    # a relabelling is still a bijection: same MI
    assert mutual_information(x, (x + 1) % 3) == pytest.approx(h, abs=1e-12)
    # independent by construction (product table): exactly 0
    a = np.repeat([0, 1], 6)
    b = np.tile([0, 1, 1], 4)
    assert mutual_information(a, b) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("T", [37, 36, 1, 2])  # a prime length (padded FFT), a smooth one, tiny
@pytest.mark.parametrize("shape", [(3, 4), (1, 4), (3, 1), (1, 1), (6, 5)])
def test_shifted_counts_match_brute_force(rng, T, shape):
    """Every shift's table against the pairs counted one by one: the FFT's cells, the last row
    and column taken from the margins, a single label on either side (margins only), and more
    labels than the streams use (6 × 5 over labels 0–2 and 0–3: empty rows and columns)."""
    n_g, n_p = shape
    g, p = rng.integers(0, min(n_g, 3), T), rng.integers(0, min(n_p, 4), T)
    c = shifted_counts(g, p, n_g, n_p)
    assert c.shape == (T, n_g, n_p) and c.flags.c_contiguous
    for s in range(T):
        brute = np.zeros((n_g, n_p))
        for t in range(T):
            brute[g[t], p[(t - s) % T]] += 1
        np.testing.assert_array_equal(c[s], brute)
    # only some shifts (label_coupling's way): any integers, negative, past T, repeated, unsorted
    want = np.array([T + 3, -1, 0, 2 * T - 1, 5, 5, -T - 2])
    sel = shifted_counts(g, p, n_g, n_p, shifts=want)
    assert sel.shape == (want.size, n_g, n_p) and sel.flags.c_contiguous
    for k, s in enumerate(want):
        brute = np.zeros((n_g, n_p))
        for t in range(T):
            brute[g[t], p[(t - s) % T]] += 1
        np.testing.assert_array_equal(sel[k], brute)
    assert shifted_counts(g, p, n_g, n_p, shifts=[]).shape == (0, n_g, n_p)


@pytest.mark.parametrize("T", [1, 2, 12, 37, 97, 100, 143])
def test_circular_xcorr_matches_the_sums(rng, T):
    """Circular correlation and convolution by FFT, against the sums written out: at lengths of
    small factors (one FFT of length T) and with a large prime factor (97, 143 = 11 · 13: the
    padded linear correlation folded back), leading axes broadcast."""
    from analysis.evaluation.coupling import circular_xcorr

    x, y = rng.standard_normal((2, 1, T)), rng.standard_normal((3, T))
    t = np.arange(T)
    for convolve in (False, True):
        got = circular_xcorr(x, y, convolve=convolve)
        assert got.shape == (2, 3, T)
        for a in range(2):
            for b in range(3):
                want = [np.sum(x[a, 0] * y[b, ((s - t) if convolve else (t - s)) % T])
                        for s in range(T)]
                np.testing.assert_allclose(got[a, b], want, rtol=0, atol=1e-12 * T)


def test_independent_streams_sit_in_their_null():
    pvals, excess = [], []
    for seed in range(8):
        r = np.random.default_rng(seed)
        gs = [markov_labels(1800, 5, 0.95, r) for _ in range(2)]
        ps = [markov_labels(1800, 5, 0.9, r) for _ in range(2)]
        res = label_coupling(gs, ps, n_shifts=200, rng=seed)
        pvals.append(res["pooled"]["p_value"])
        excess.append(res["pooled"]["mi"] - res["pooled"]["null_mean"])
    assert sum(p > 0.05 for p in pvals) >= 6, pvals
    assert abs(np.mean(excess)) < 0.01


def test_planted_lag_is_recovered_and_significant(rng):
    g = markov_labels(3000, 5, 0.93, rng)
    lag = 9  # gestures follow speech by 0.3 s: p_{t - 9} determines g_t
    p = np.roll(g, -lag)
    noisy = rng.random(p.size) < 0.4
    p[noisy] = rng.integers(0, 5, noisy.sum())
    res = label_coupling([g], [p], ids=["a"], n_shifts=300, rng=1)
    prof = res["per_recording"]["a"]["lag_profile"]
    assert prof["best_lag_s"] == pytest.approx(0.3)
    assert prof["max_p_value"] < 0.01 and prof["best_mi"] > prof["max_null_q95"]
    assert res["pooled"]["lag_profile"]["best_lag_s"] == pytest.approx(0.3)
    # the lag-0 MI is the plain MI
    assert res["per_recording"]["a"]["mi"] == pytest.approx(mutual_information(g, p), abs=1e-12)


def _brute_p(stat, null):
    """The p-value rule spelt out: (1 + #{null ≥ stat}) / (1 + n), ties counted as ≥."""
    return (1 + sum(1 for v in null if v + 1e-12 >= stat)) / (1 + len(null))


@pytest.mark.parametrize("null", [
    [0.0] * 190 + [1.0] * 10,          # ties at the critical order statistic
    [0.0] * 180 + [1.0] * 20,
    list(np.arange(200) % 7 / 7.0),    # many ties everywhere
    list(np.arange(39) / 39.0),        # small n: 39 shifts, p ≥ 1/40 = 0.025
    list(np.arange(19) / 19.0),        # n = 19: p ≥ 0.05, nothing can be significant
    list(np.random.default_rng(3).normal(size=500)),
])
def test_exceeding_the_critical_value_is_p_below_005(null):
    """One rule (issue 20 item 4): "the statistic exceeds null_q95" ⇔ "p_value < 0.05", for
    every statistic — at each null value (ties), just above and below it, and beyond the range.
    The p-value is checked against its formula by brute force; the old np.quantile(null, 0.95)
    threshold disagrees with p on the tied nulls (the case this rule removes)."""
    null = np.asarray(null)
    eps = 1e-9
    stats = np.unique(np.concatenate([null, null + eps, null - eps, [null.min() - 1,
                                                                     null.max() + 1]]))
    for stat in stats:
        p, critical = shift_test(stat, null)
        assert p == pytest.approx(_brute_p(stat, null), abs=1e-15)
        assert (stat > critical) == (p < 0.05), (stat, critical, p)
    if null.size < 20:
        assert shift_test(null.max() + 1, null) == (pytest.approx(1 / (1 + null.size)), np.inf)
    if null.size == 200 and np.sum(null == 1.0) == 10:
        stat = 1.0  # 10 null values ≥ 1: p = 11/201 > 0.05, yet above the interpolated q95
        assert _brute_p(stat, null) > 0.05 and stat > np.quantile(null, 0.95)
        assert not stat > shift_test(stat, null)[1]


def test_coupling_summaries_use_the_one_rule(rng):
    """Every verdict label_coupling reports: above null_q95 ⇔ p < 0.05 (per recording, pooled,
    the lag profile's maximum) on weak coupling near the threshold, and p recomputed from the
    stored null (continuous ρ: test_continuous_coupling_detects_planted_and_not_shifted)."""
    g = markov_labels(1200, 4, 0.9, rng)
    p = g.copy()
    noisy = rng.random(p.size) < 0.9  # weak coupling: near the threshold
    p[noisy] = rng.integers(0, 4, noisy.sum())
    res = label_coupling([g, markov_labels(900, 4, 0.9, rng)], [p, markov_labels(900, 4, 0.9, rng)],
                         n_shifts=200, rng=2)
    for r in (*res["per_recording"].values(), res["pooled"]):
        assert (r["mi"] > r["null_q95"]) == (r["p_value"] < 0.05)
        assert r["p_value"] == pytest.approx(_brute_p(r["mi"], r["null"]), abs=1e-12)
        lp = r["lag_profile"]
        assert (lp["best_mi"] > lp["max_null_q95"]) == (lp["max_p_value"] < 0.05)


def test_label_coupling_is_seeded_and_checks_input(rng):
    g, p = markov_labels(900, 4, 0.9, rng), markov_labels(900, 4, 0.9, rng)
    a, b = label_coupling([g], [p], rng=3), label_coupling([g], [p], rng=3)
    assert a == b
    with pytest.raises(ParameterError, match="at least 200"):
        label_coupling([g], [p], n_shifts=50)
    with pytest.raises(ParameterError, match="min_shift_s"):
        label_coupling([g[:90]], [p[:90]])
    with pytest.raises(ParameterError, match="frames"):
        label_coupling([g], [p[:-1]])


def test_label_coupling_equals_rolled_streams_over_several_shift_blocks(rng):
    """Recordings longer than a block of shifts (SHIFT_BLOCK): the MI at lag 0, the lag profile
    and the shift null, per recording and pooled, equal the plug-in MI of the rolled streams
    (brute force, :func:`mutual_information`); the p-values follow from that null."""
    from analysis.evaluation.coupling import SHIFT_BLOCK, _null_shifts

    fps, n_shifts = 30.0, 200
    lengths = (SHIFT_BLOCK + 900, 2 * SHIFT_BLOCK + 333)
    g = [markov_labels(n, 4, 0.9, rng) for n in lengths]
    p = [np.where(rng.random(n) < 0.6, np.roll(x, 5) % 3, markov_labels(n, 3, 0.9, rng))
         for n, x in zip(lengths, g)]
    got = label_coupling(g, p, ids=["a", "b"], fps=fps, n_shifts=n_shifts, max_lag_s=0.2,
                         rng=np.random.default_rng(11))
    shifts = _null_shifts(min(lengths), fps, n_shifts, 2.0, np.random.default_rng(11))

    def mi(parts, s):  # p rolled by s within each recording: out[t] = p[t − s]
        return mutual_information(np.concatenate([x for x, _ in parts]),
                                  np.concatenate([np.roll(y, s) for _, y in parts]), 4, 3)

    for name, parts in (("a", [(g[0], p[0])]), ("b", [(g[1], p[1])]),
                        ("pooled", list(zip(g, p)))):
        out = got["pooled"] if name == "pooled" else got["per_recording"][name]
        null = np.array([mi(parts, int(s)) for s in shifts])
        mi0 = mi(parts, 0)
        assert out["mi"] == pytest.approx(mi0, rel=1e-12, abs=1e-15)
        prof = [mi(parts, int(lag)) for lag in range(-6, 7)]
        np.testing.assert_allclose(out["lag_profile"]["mi"], prof, rtol=1e-7, atol=1e-8)
        p_value, critical = shift_test(mi0, null)
        assert out["p_value"] == pytest.approx(p_value)
        assert out["null_q95"] == pytest.approx(critical, rel=1e-12, abs=1e-15)
    assert got["pooled"]["p_value"] < 0.05  # the planted lag-5 coupling


def _coupled_recording(n, rng, coupled=True, fps=30.0):
    """Prosody at 100 Hz with gaps; head pitch follows intensity (delayed) when coupled."""
    n100 = int(n * 100 / fps)
    base = np.convolve(rng.standard_normal(n100 + 200), np.ones(25) / 5, "same")[:n100]
    feats = np.stack([base, np.gradient(base), np.roll(base, 7)], axis=1)
    active = np.convolve(rng.random(n100) < 0.02, np.ones(120), "same") == 0
    feats[~active] = rng.standard_normal(((~active).sum(), 3))
    drive = np.interp(np.arange(n) * 100 / fps, np.arange(n100), np.where(active, base, 0.0))
    if not coupled:
        drive = np.roll(drive, n // 2)
    pitch = np.cumsum(drive) * 0.5
    pitch -= np.convolve(pitch, np.ones(31) / 31, "same")
    angles = np.stack([pitch, 0.3 * rng.standard_normal(n), 0.3 * rng.standard_normal(n)], 1)
    return angles, feats, active


def test_continuous_coupling_detects_planted_and_not_shifted():
    r = np.random.default_rng(0)
    train = [_coupled_recording(1800, r) for _ in range(2)]
    test = [_coupled_recording(1800, r)]
    res = continuous_coupling(train, test, n_shifts=200, rng=0)
    assert res["p_value"] < 0.01 and res["rho_test"] > res["null_q95"]
    ind = continuous_coupling(train, [_coupled_recording(1800, r, coupled=False)],
                              n_shifts=200, rng=0)
    assert ind["rho_test"] < res["rho_test"] and ind["p_value"] > 0.01
    for x in (res, ind):  # one rule: above null_q95 ⇔ p < 0.05
        assert (x["rho_test"] > x["null_q95"]) == (x["p_value"] < 0.05)


def test_fixed_cca_cannot_be_gamed(rng):
    """Weights fitted on the true motion: a motion following a prosody direction the real head
    ignores scores ~0, while plain CCA (re-fitted per motion) rewards it."""
    n = 3000
    pros = rng.standard_normal((n, 3))
    true = np.cumsum(np.stack([pros[:, 0], rng.standard_normal(n), rng.standard_normal(n)], 1), 0)
    gamed = np.cumsum(np.stack([pros[:, 2] * 3, np.zeros(n), np.zeros(n)], 1), 0)
    w = fit_motion_cca([pros[:2000]], [true[:2000]])
    assert fixed_cca(w, pros[2000:], true[2000:]) > 0.5
    assert abs(fixed_cca(w, pros[2000:], gamed[2000:])) < 0.1
    assert cca(pros[2000:], gamed[2000:]) > 0.9
    # active mask: frames outside are ignored (gap noise cannot score)
    act = np.ones(n, bool)
    act[::2] = False
    assert np.isfinite(fixed_cca(w, pros, true, act))
    # the weights maximise correlation on the fit data: equal to the plain first canonical corr.
    X, Y = rng.standard_normal((500, 3)), rng.standard_normal((500, 2))
    Y[:, 0] += X[:, 1]
    cw = fit_canonical_weights(X, Y, reg=0.0)
    assert cw.score(X, Y) == pytest.approx(cw.rho, abs=1e-9)
    np.testing.assert_allclose(cw.rho, cca(X, Y, motion_feature="angles"), atol=1e-9)


def test_block_bootstrap_interval_covers_the_true_difference_at_its_nominal_rate():
    """AR(1) recordings (φ = 0.9, like smoothed motion errors) shared by every draw plus
    independent draw noise, true mean difference 0.3, two recordings of 100 s (40 blocks of 5 s):
    the 95 % interval covers 0.3 in about 95 % of 200 replications (binomial sd ≈ 1.5 %)."""
    rng = np.random.default_rng(2024)
    mu, phi, n, D = 0.3, 0.9, 6000, 5
    covered = 0
    for _ in range(200):
        x = lfilter([1.0], [1.0, -phi], rng.standard_normal(n + 200))[200:] * np.sqrt(1 - phi ** 2)
        d = mu + x[None, :] + 0.5 * rng.standard_normal((D, n))
        point, reps = moving_block_bootstrap([d[:, :3000, None], d[:, 3000:, None]], block=150,
                                             n_boot=400, rng=rng)
        s = difference_summary(point[0], reps[:, 0])
        covered += s["ci_low"] <= mu <= s["ci_high"]
    assert 0.90 <= covered / 200 <= 0.99, covered


def test_block_bootstrap_point_and_checks(rng):
    a = [rng.standard_normal((3, 400, 2)), rng.standard_normal((3, 200, 2))]
    point, reps = moving_block_bootstrap(a, block=50, n_boot=200, rng=0)
    np.testing.assert_allclose(point, np.concatenate([x.reshape(-1, 2) for x in a]).mean(0))
    again = moving_block_bootstrap(a, block=50, n_boot=200, rng=0)[1]
    np.testing.assert_array_equal(reps, again)
    # a constant series has no spread; its p-value for a non-zero mean is tiny
    s = difference_summary(*[v[0] for v in moving_block_bootstrap(
        [np.ones((2, 300, 1))], block=30, n_boot=200, rng=0)][:1], reps=np.ones(200))
    assert s["ci_low"] == s["ci_high"] == 1.0 and s["p_value"] < 0.01
    with pytest.raises(ParameterError, match="n_boot"):
        moving_block_bootstrap(a, n_boot=10)
    with pytest.raises(ParameterError, match="shape"):
        moving_block_bootstrap([a[0], rng.standard_normal((2, 100, 2))], n_boot=100)


def test_all_shift_correlation_matches_rolling(rng):
    u = [rng.standard_normal(50), rng.standard_normal(40)]
    m = [rng.random(50) < 0.7, rng.random(40) < 0.6]
    v = rng.standard_normal(90)
    v[:50] += np.roll(u[0], 3)
    shifts = np.array([0, 3, 7, 20, 39, -3, 95])  # taken modulo each recording's length
    got = shifted_correlations(u, m, v, shifts)
    for k, s in enumerate(shifts):
        uu = np.concatenate([np.roll(x, s) for x in u])
        mm = np.concatenate([np.roll(x, s) for x in m])
        assert got[k] == pytest.approx(correlation(uu[mm], v[mm]), abs=1e-9)


@pytest.mark.parametrize("T, half", [(1, 0), (7, 0), (7, 2), (7, 3), (7, 4), (50, 7), (301, 8)])
def test_circular_window_sums_match_the_sums(rng, T, half):
    """Brute force: the sum over j = −half..half of a[(t + j) mod T] per frame, each frame once
    when the window covers the recording; 1-D and 2-D input."""
    from analysis.evaluation.coupling import circular_window_sums

    a = rng.standard_normal((T, 3)) * 10.0 + 5.0
    if 2 * half + 1 >= T:
        want = np.broadcast_to(a.sum(0), a.shape)
    else:
        want = np.stack([sum(a[(t + j) % T] for j in range(-half, half + 1)) for t in range(T)])
    np.testing.assert_allclose(circular_window_sums(a, half), want, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(circular_window_sums(a[:, 0], half), want[:, 0], rtol=1e-12, atol=1e-9)
