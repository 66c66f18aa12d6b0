"""Synthesis primitives: segments (§4 iv), smoothing (§4 v), MLPG (Tokuda et al. 2000)."""

from __future__ import annotations


import numpy as np
import pytest
from scipy import ndimage

from analysis.core.errors import ParameterError
from analysis.features.gesture import deltas, gesture_features
from analysis.synthesis import (gaussian_kernel, merge_short_runs, mlpg, mlpg_system, runs_to_segments, segments_to_labels, smooth_angles)
from analysis.synthesis.smoothing import median_nearest

# ---------------------------------------------------------------- segments


def test_runs_to_segments_exact_and_round_trip(rng):
    assert runs_to_segments([3, 3, 1, 1, 1, 3]) == [(0, 2, 3), (2, 5, 1), (5, 6, 3)]
    assert runs_to_segments([7]) == [(0, 1, 7)]
    assert runs_to_segments([]) == []
    lab = np.repeat(rng.integers(0, 4, size=200), rng.integers(1, 9, size=200))
    segs = runs_to_segments(lab)
    np.testing.assert_array_equal(segments_to_labels(segs, lab.size), lab)
    assert all(segs[i][2] != segs[i + 1][2] for i in range(len(segs) - 1))


def test_segments_to_labels_rejects_gaps_and_overlaps():
    with pytest.raises(ParameterError, match=r"tile \[0, 6\)"):
        segments_to_labels([(0, 2, 1), (3, 6, 0)], 6)
    with pytest.raises(ParameterError, match=r"tile \[0, 7\)"):
        segments_to_labels([(0, 2, 1), (2, 6, 0)], 7)
    with pytest.raises(ParameterError, match="empty"):
        segments_to_labels([(0, 0, 1), (0, 3, 0)], 3)


def _merge_oracle(labels, min_len):
    """Slow list-based implementation of the documented rule."""
    runs = [[s[1] - s[0], s[2]] for s in runs_to_segments(labels)]
    while len(runs) > 1:
        short = [i for i, r in enumerate(runs) if r[0] < min_len]
        if not short:
            break
        i = min(short, key=lambda j: (runs[j][0], j))
        left = runs[i - 1][0] if i > 0 else -1
        right = runs[i + 1][0] if i + 1 < len(runs) else -1
        runs[i][1] = runs[i - 1][1] if left >= right else runs[i + 1][1]
        merged = []
        for r in runs:
            if merged and merged[-1][1] == r[1]:
                merged[-1][0] += r[0]
            else:
                merged.append(list(r))
        runs = merged
    return np.repeat([r[1] for r in runs], [r[0] for r in runs])


def test_merge_short_runs_hand_made():
    lab = [0] * 12 + [1] * 2 + [0] * 12 + [2] * 3 + [1] * 20
    out = merge_short_runs(lab, 10)
    # shortest first: the 2-frame run of 1 joins the 0s around it (26 frames); then the 3-frame
    # run of 2 joins its longer neighbour, which is now the 0s, not the 20-frame run of 1
    np.testing.assert_array_equal(out, [0] * 29 + [1] * 20)
    # a tie goes to the left neighbour
    np.testing.assert_array_equal(merge_short_runs([0] * 5 + [1] + [2] * 5, 2), [0] * 6 + [2] * 5)
    # a stream shorter than min_len ends as one run, labelled by successive merging
    assert np.unique(merge_short_runs([0, 1, 1, 2], 10)).size == 1
    np.testing.assert_array_equal(merge_short_runs([4, 4, 5], 1), [4, 4, 5])


def test_merge_short_runs_matches_oracle(rng):
    for _ in range(30):
        lab = np.repeat(rng.integers(0, 3, size=40), rng.integers(1, 15, size=40))
        out = merge_short_runs(lab, 8)
        np.testing.assert_array_equal(out, _merge_oracle(lab, 8))
        assert min(b - a for a, b, _ in runs_to_segments(out)) >= 8
        assert out.size == lab.size


def test_merge_short_runs_bad_min_len():
    with pytest.raises(ParameterError, match="min_len=0"):
        merge_short_runs([0, 1], 0)


# ---------------------------------------------------------------- smoothing


def test_gaussian_kernel_sums_to_one_with_documented_sigma():
    k = gaussian_kernel(15)
    assert k.shape == (15,)
    assert k.sum() == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(k, k[::-1])
    offsets = np.arange(15) - 7
    # σ = 15/6 = 2.5: ratio of neighbouring taps is exp(-(2k+1)/(2σ²))
    assert k[8] / k[7] == pytest.approx(np.exp(-1 / (2 * 2.5**2)))
    assert k[14] / k[7] == pytest.approx(np.exp(-49 / (2 * 2.5**2)))
    # the truncated kernel's variance is just under σ²
    assert 2.3**2 < (k * offsets**2).sum() < 2.5**2


def test_median_removes_interior_spikes_shorter_than_6():
    x = np.zeros((80, 3))
    x[20:25, 0] = 40.0  # 5 frames: removed
    x[50:51, 2] = -90.0  # 1 frame: removed
    np.testing.assert_array_equal(smooth_angles(x, gaussian_frames=1), 0.0)
    y = np.zeros((80, 3))
    y[20:26, 1] = 40.0  # 6 frames: survives the median (6 of 11 values)
    assert smooth_angles(y, gaussian_frames=1)[22, 1] == 40.0


def test_constant_stays_constant_and_step_is_monotone():
    c = np.tile([3.0, -7.5, 12.25], (50, 1))
    np.testing.assert_allclose(smooth_angles(c), c, rtol=0, atol=1e-12)
    step = np.zeros(60)
    step[30:] = 1.0
    out = smooth_angles(step)
    assert np.all(np.diff(out) >= -1e-15)
    assert out[0] == 0.0 and out[-1] == pytest.approx(1.0)
    assert out[29] == pytest.approx(1 - out[30])  # symmetric kernel around the step


def test_smoothing_equals_direct_formula_in_interior(rng):
    x = rng.normal(size=(100, 3))
    out = smooth_angles(x)
    med = np.array([[np.median(x[t - 5:t + 6, d]) for d in range(3)] for t in range(5, 95)])
    k = gaussian_kernel(15)
    t = 50
    expected = (med[t - 5 - 7:t - 5 + 8] * k[:, None]).sum(axis=0)
    np.testing.assert_allclose(out[t], expected, atol=1e-12)


@pytest.mark.parametrize("m", [1, 3, 11, 21])
def test_median_nearest_equals_scipy_median_filter(rng, m):
    """Oracle: scipy's median filter with repeated edges (what smooth_angles used before issue
    23), value for value, on signals with many ties, shorter than the window, and 1-D."""
    for T in (1, 4, 15, 300):
        for x in (rng.normal(size=(T, 3)), np.round(rng.normal(size=(T, 3)) * 2) / 2 + 0.25):
            np.testing.assert_array_equal(median_nearest(x, m),
                                          ndimage.median_filter(x, size=(m, 1), mode="nearest"))
    x = rng.normal(size=50)
    np.testing.assert_array_equal(median_nearest(x, m), ndimage.median_filter(x, size=m, mode="nearest"))


def test_smoothing_equals_scipy_median_then_convolution_bit_for_bit(rng):
    x = np.cumsum(rng.normal(size=(2000, 3)), axis=0)
    old = ndimage.convolve1d(ndimage.median_filter(x, size=(11, 1), mode="nearest"),
                             gaussian_kernel(15), axis=0, mode="nearest")
    assert np.array_equal(smooth_angles(x), old)
    with pytest.raises(ParameterError, match="finite"):
        median_nearest(np.array([[0.0], [np.inf]]), 3)


def test_smoothing_bad_windows():
    with pytest.raises(ParameterError, match="median_frames=10"):
        smooth_angles(np.zeros((20, 3)), median_frames=10)
    with pytest.raises(ParameterError, match="NaN"):
        smooth_angles(np.full((20, 3), np.nan))


# ---------------------------------------------------------------- MLPG


def _dense_solution(mu, P):
    """Dense oracle: W from the delta definition of features.gesture, then solve."""
    T, D2 = mu.shape
    D = D2 // 2
    N = T * D
    W = np.zeros((T * D2, N))
    for j in range(N):
        e = np.zeros(N)
        e[j] = 1.0
        c = e.reshape(T, D)
        W[:, j] = np.concatenate([c, deltas(c)], axis=1).reshape(-1)
    Pbig = np.zeros((T * D2, T * D2))
    for t in range(T):
        Pbig[t * D2:(t + 1) * D2, t * D2:(t + 1) * D2] = P[t]
    A = W.T @ Pbig @ W
    b = W.T @ Pbig @ mu.reshape(-1)
    return np.linalg.solve(A, b).reshape(T, D), A


def _random_spd(rng, T, n):
    X = rng.normal(size=(T, n, n))
    return X @ np.swapaxes(X, 1, 2) + 0.5 * np.eye(n)


def test_mlpg_matches_dense_solve_full_covariance(rng):
    T, D = 9, 3
    mu = rng.normal(size=(T, 2 * D))
    cov = _random_spd(rng, T, 2 * D)
    c_dense, A = _dense_solution(mu, np.linalg.inv(cov))
    np.testing.assert_allclose(mlpg(mu, cov), c_dense, atol=1e-10)
    np.testing.assert_allclose(mlpg(mu, precisions=np.linalg.inv(cov)), c_dense, atol=1e-10)
    # the banded storage holds exactly the dense matrix
    ab, _ = mlpg_system(mu, cov)
    for i in range(T * D):
        for j in range(max(0, i - (2 * D - 1)), i + 1):
            assert ab[i - j, j] == pytest.approx(A[i, j], abs=1e-10)
    assert np.allclose(A[np.abs(np.subtract.outer(np.arange(T * D), np.arange(T * D))) >= 2 * D], 0)


def test_mlpg_matches_dense_solve_diagonal_and_one_dim(rng):
    mu = rng.normal(size=(7, 2))
    var = rng.uniform(0.1, 3.0, size=(7, 2))
    P = np.zeros((7, 2, 2))
    P[:, 0, 0], P[:, 1, 1] = 1 / var[:, 0], 1 / var[:, 1]
    np.testing.assert_allclose(mlpg(mu, var), _dense_solution(mu, P)[0], atol=1e-12)


def test_mlpg_huge_delta_variance_gives_static_means(rng):
    mu = rng.normal(size=(30, 6))
    var = np.ones((30, 6))
    var[:, 3:] = 1e12
    np.testing.assert_allclose(mlpg(mu, var), mu[:, :3], atol=1e-9)
    prec = np.ones((30, 6))
    prec[:, 3:] = 0.0
    np.testing.assert_allclose(mlpg(mu, precisions=prec), mu[:, :3], atol=1e-13)


def test_mlpg_consistent_means_recovered_exactly(rng):
    c = np.cumsum(rng.normal(size=(200, 3)), axis=0)
    mu = gesture_features(c)
    cov = _random_spd(rng, 200, 6)
    np.testing.assert_allclose(mlpg(mu, cov), c, atol=1e-9)


def test_mlpg_delta_precision_smooths_a_step():
    # static means jump 0 → 1; zero-delta means with high precision pull the path smooth
    mu = np.zeros((40, 2))
    mu[20:, 0] = 1.0
    c = mlpg(mu, np.column_stack([np.ones(40), np.full(40, 0.01)]))[:, 0]
    assert np.all(np.diff(c) > 0)
    assert 0 < c[19] < 0.5 < c[20] < 1


def test_mlpg_bad_input():
    with pytest.raises(ParameterError, match="exactly one"):
        mlpg(np.zeros((4, 6)))
    with pytest.raises(ParameterError, match=r"shape \(n_frames, 6, 6\)"):
        mlpg(np.zeros((4, 6)), np.ones((4, 3)))
    bad = np.tile(np.eye(6), (4, 1, 1))
    bad[2, 0, 0] = -1.0
    with pytest.raises(ParameterError, match=r"covariances\[2\] is not positive definite"):
        mlpg(np.zeros((4, 6)), bad)
    with pytest.raises(ParameterError, match="singular"):
        prec = np.zeros((4, 6))
        prec[:, 3:] = 1.0
        mlpg(np.zeros((4, 6)), precisions=prec)
    with pytest.raises(ParameterError, match=r"2·D"):
        mlpg(np.zeros((4, 5)), np.ones((4, 5)))


def test_mlpg_precision_checks():
    bad = np.tile(np.eye(6), (3, 1, 1))
    bad[1, 4, 4] = -0.5
    with pytest.raises(ParameterError, match=r"precisions\[1\] is not positive semi-definite"):
        mlpg(np.zeros((3, 6)), precisions=bad)
    asym = np.tile(np.eye(6), (3, 1, 1))
    asym[2, 0, 1] = 0.3
    with pytest.raises(ParameterError, match=r"precisions\[2\] is not symmetric"):
        mlpg(np.zeros((3, 6)), precisions=asym)


def test_mlpg_states_index_a_table_bit_for_bit(rng):
    """``states=``: rows of a per-state table give exactly what the rows frame by frame give
    (full and diagonal, covariances and precisions); out-of-range states are refused."""
    K, T = 7, 500
    states = rng.integers(0, K, T)
    mu = rng.normal(size=(T, 6))
    cov = _random_spd(rng, K, 6)
    var = rng.uniform(0.5, 2.0, (K, 6))
    for kw in ({"precisions": np.linalg.inv(cov)}, {"covariances": cov}, {"covariances": var},
               {"precisions": 1.0 / var}):
        (name, table), = kw.items()
        assert np.array_equal(mlpg(mu, states=states, **kw), mlpg(mu, **{name: table[states]}))
    with pytest.raises(ParameterError, match="index the 7 rows"):
        mlpg(mu, precisions=np.linalg.inv(cov), states=np.full(T, 7))
    with pytest.raises(ParameterError, match="states must be integer"):
        mlpg(mu, precisions=np.linalg.inv(cov), states=states[:-1])
    bad = np.linalg.inv(cov)
    bad[3, 4, 4] = -5.0
    with pytest.raises(ParameterError, match=r"precisions\[3\]"):
        mlpg(mu, precisions=bad, states=states)
