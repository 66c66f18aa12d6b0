"""Evaluation metrics (§5 Table 1 and the distribution controls of issue 5): exact values."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import linalg
from scipy.spatial.distance import mahalanobis as scipy_mahalanobis

from analysis.core.errors import ParameterError
from analysis.evaluation.metrics import (METRIC_NAMES, angular_speed, cca, euclidean, evaluate, frechet, gaussian_frechet, mahalanobis, mean_jerk, original_parts, velocity_hellinger, window_statistics)


@pytest.fixture
def walk(rng):
    """A smooth-ish random head trajectory, 300 frames, degrees."""
    return np.cumsum(rng.normal(scale=0.5, size=(300, 3)), axis=0)


# ---------------------------------------------------------------- ε_e


def test_euclidean_exact():
    orig = np.zeros((10, 3))
    assert euclidean(orig, orig + [3.0, 4.0, 0.0]) == 5.0
    synth = orig.copy()
    synth[:5] = [0.0, 3.0, 4.0]  # half the frames 5° off, half exact
    assert euclidean(orig, synth) == 2.5
    assert euclidean(orig, orig) == 0.0


# ---------------------------------------------------------------- ε_m


def test_mahalanobis_known_covariance():
    orig = np.zeros((4, 3))
    synth = np.array([[2.0, 0, 0], [0, 3.0, 0], [0, 0, 1.0], [0, 0, 0]])
    assert mahalanobis(orig, synth, cov=np.diag([4.0, 9.0, 1.0])) == pytest.approx(0.75)
    C = np.array([[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 1.0]])
    d = np.array([[1.0, 1.0, 0.0]])
    assert mahalanobis(np.zeros((1, 3)), d, cov=C) == pytest.approx(np.sqrt(2 / 3))


def test_mahalanobis_default_covariance_is_that_of_orig():
    # six points ±e_i: mean 0, sample covariance (ddof 1) = 2/5 · I
    orig = np.vstack([np.eye(3), -np.eye(3)])
    assert mahalanobis(orig, orig + [1.0, 0.0, 0.0]) == pytest.approx(np.sqrt(2.5))
    assert mahalanobis(orig, orig) == 0.0


def test_mahalanobis_matches_scipy(walk, rng):
    synth = walk + rng.normal(size=walk.shape)
    VI = np.linalg.inv(np.cov(walk, rowvar=False))
    expected = np.mean([scipy_mahalanobis(u, v, VI) for u, v in zip(walk, synth)])
    assert mahalanobis(walk, synth) == pytest.approx(expected, rel=1e-10)


def test_mahalanobis_singular_covariance_is_a_clear_error():
    orig = np.zeros((20, 3))
    orig[:, 0] = np.arange(20)
    orig[:, 1] = np.sin(np.arange(20))  # roll stays 0
    with pytest.raises(ParameterError, match="singular.*pass cov="):
        mahalanobis(orig, orig + 1)
    with pytest.raises(ParameterError, match=r"cov must have shape \(3, 3\)"):
        mahalanobis(orig, orig, cov=np.eye(2))


# ---------------------------------------------------------------- CCA


def test_cca_planted_linear_coupling_is_one(rng):
    prosody = rng.normal(size=(500, 3))
    A = np.array([[1.0, 0.5, 0.0], [0.0, 2.0, 0.0], [0.3, 0.0, -1.0]])
    vel = prosody[1:] @ A
    motion = np.vstack([np.zeros((1, 3)), np.cumsum(vel, axis=0)])
    assert cca(prosody, motion) == pytest.approx(1.0, abs=1e-10)
    np.testing.assert_allclose(cca(prosody, motion, return_all=True), 1.0, atol=1e-10)
    # independent noise scores low, angles mode of a random walk does not reach 1
    assert cca(prosody, np.cumsum(rng.normal(size=(500, 3)), axis=0)) < 0.25


def test_cca_hand_made_values():
    x = np.array([1.0, -1.0, 1.0, -1.0])
    y = np.array([1.0, 1.0, -1.0, -1.0])
    assert cca(x, y, motion_feature="angles") == pytest.approx(0.0, abs=1e-15)
    assert cca(x, -2 * x + 5, motion_feature="angles") == pytest.approx(1.0)
    # one-dimensional CCA is |Pearson r|
    z = np.array([0.0, 2.0, 1.0, 5.0, 3.0])
    w = np.array([1.0, 0.0, 2.0, 2.0, 7.0])
    r = np.corrcoef(z, w)[0, 1]
    assert cca(z, w, motion_feature="angles") == pytest.approx(abs(r))


def test_cca_matches_eigen_formula(rng):
    X = rng.normal(size=(200, 3))
    Y = 0.5 * X[:, [0, 1, 1]] + rng.normal(size=(200, 3))
    Y[:, 2] += X[:, 2] ** 2
    rho = cca(X, Y, motion_feature="angles", return_all=True)
    C = np.cov(np.hstack([X, Y]), rowvar=False)
    Cxx, Cyy, Cxy = C[:3, :3], C[3:, 3:], C[:3, 3:]
    ev = np.linalg.eigvals(np.linalg.solve(Cxx, Cxy) @ np.linalg.solve(Cyy, Cxy.T))
    np.testing.assert_allclose(rho, np.sqrt(np.sort(ev.real)[::-1]), atol=1e-10)


def test_cca_frozen_head_gets_zero_not_nan(rng):
    prosody = rng.normal(size=(100, 3))
    frozen = np.tile([7.3, -2.1, 0.4], (100, 1))
    assert cca(prosody, frozen) == 0.0
    assert cca(prosody, frozen, motion_feature="angles") == 0.0
    assert cca(np.zeros((100, 3)), rng.normal(size=(100, 3))) == 0.0
    assert cca(prosody, frozen, return_all=True).size == 0
    # a single moving axis is enough to correlate
    one = frozen.copy()
    one[1:, 0] += np.cumsum(prosody[1:, 2])
    assert cca(prosody, one) == pytest.approx(1.0)


def test_cca_bad_input(rng):
    with pytest.raises(ParameterError, match="prosody has 10 frames but motion has 9"):
        cca(rng.normal(size=(10, 3)), rng.normal(size=(9, 3)))
    with pytest.raises(ParameterError, match="motion_feature='speed'"):
        cca(rng.normal(size=(10, 3)), rng.normal(size=(10, 3)), motion_feature="speed")


# ---------------------------------------------------------------- jerk


def test_mean_jerk_of_a_cubic_is_exact():
    fps = 30.0
    t = np.arange(60) / fps
    a = np.array([1.0, 2.0, 2.0])  # ‖6a‖ = 18
    angles = t[:, None] ** 3 * a
    assert mean_jerk(angles, fps) == pytest.approx(18.0, rel=1e-6)
    quad = 5 + 2 * t[:, None] + 3 * t[:, None] ** 2 * np.ones(3)
    assert mean_jerk(quad, fps) == pytest.approx(0.0, abs=1e-6)
    assert mean_jerk(np.zeros((4, 3)), fps) == 0.0


def test_mean_jerk_alternating_sequence():
    # x = +1, -1, +1, -1: third difference = ∓8 each step, times fps³
    x = np.array([1.0, -1.0, 1.0, -1.0, 1.0])
    assert mean_jerk(x, fps=2.0) == 8.0 * 8.0
    with pytest.raises(ParameterError, match="at least 4"):
        mean_jerk(np.zeros((3, 3)))
    with pytest.raises(ParameterError, match="fps=0"):
        mean_jerk(np.zeros((5, 3)), fps=0)


# ---------------------------------------------------------------- Hellinger


def test_angular_speed_exact():
    a = np.array([[0.0, 0, 0], [3.0, 4.0, 0], [3.0, 4.0, 0]])
    np.testing.assert_allclose(angular_speed(a, fps=30), [150.0, 0.0])


def test_hellinger_identical_and_disjoint():
    t = np.arange(100)[:, None] * np.ones(3)
    slow, fast = 0.1 * t, 1.0 * t  # constant speeds, 10× apart
    assert velocity_hellinger(slow, slow) == 0.0
    assert velocity_hellinger(slow, fast) == 1.0
    frozen = np.zeros_like(t)
    assert velocity_hellinger(frozen, frozen) == 0.0
    assert velocity_hellinger(slow, frozen) == 1.0


def test_hellinger_hand_computed_with_edges():
    # orig speeds: half 0.5, half 1.5 deg/s; synth speeds: half 0.5, half 2.5 deg/s
    o = np.concatenate([[0.0], np.cumsum([0.5, 1.5] * 10)])
    s = np.concatenate([[0.0], np.cumsum([0.5, 2.5] * 10)])
    h = velocity_hellinger(o, s, fps=1.0, bins=[0.0, 1.0, 2.0, 3.0])
    assert h == pytest.approx(np.sqrt(1 - 0.5))
    # speeds beyond the last edge are counted in the last bin
    h2 = velocity_hellinger(o, s, fps=1.0, bins=[0.0, 1.0, 2.0])
    assert h2 == 0.0


def test_hellinger_penalises_a_frozen_head(walk):
    frozen = np.tile(walk.mean(axis=0), (len(walk), 1))
    assert velocity_hellinger(walk, frozen) > 0.9
    with pytest.raises(ParameterError, match="strictly increasing"):
        velocity_hellinger(walk, walk, bins=[0.0, 0.0, 1.0])


# ---------------------------------------------------------------- Fréchet


def test_window_statistics_exact():
    x = np.arange(8.0)
    ws = window_statistics(x, window=4, hop=2)
    np.testing.assert_allclose(ws[:, 0], [1.5, 3.5, 5.5])
    np.testing.assert_allclose(ws[:, 1], np.std([0, 1, 2, 3]))


def test_gaussian_frechet_hand_values_and_scipy_oracle(rng):
    assert gaussian_frechet([0, 0], np.eye(2), [0, 0], 4 * np.eye(2)) == pytest.approx(2.0)
    assert gaussian_frechet([1, 2], np.eye(2), [4, 6], np.eye(2)) == pytest.approx(25.0)
    for _ in range(5):
        A, B = rng.normal(size=(2, 6, 6))
        C1, C2 = A @ A.T, B @ B.T + 0.1 * np.eye(6)
        m1, m2 = rng.normal(size=(2, 6))
        ref = np.sum((m1 - m2) ** 2) + np.trace(C1 + C2) - 2 * np.trace(linalg.sqrtm(C1 @ C2)).real
        assert gaussian_frechet(m1, C1, m2, C2) == pytest.approx(ref, rel=1e-8)


def test_frechet_identical_shift_and_frozen(walk):
    assert frechet(walk, walk) == pytest.approx(0.0, abs=1e-8)
    delta = np.array([2.0, -1.0, 0.5])
    assert frechet(walk, walk + delta) == pytest.approx(np.sum(delta**2), rel=1e-8)
    frozen = np.tile(walk.mean(axis=0), (len(walk), 1))
    fw = window_statistics(walk)
    expected = np.sum((fw.mean(axis=0) - np.r_[walk.mean(axis=0), 0, 0, 0]) ** 2)
    expected += np.trace(np.cov(fw, rowvar=False))
    assert frechet(walk, frozen) == pytest.approx(expected, rel=1e-8)
    with pytest.raises(ParameterError, match="Fréchet needs >= 2"):
        frechet(walk[:40], walk[:40], window=30)


# ---------------------------------------------------------------- shared checks


@pytest.mark.parametrize("metric", [euclidean, mahalanobis, velocity_hellinger, frechet])
def test_length_mismatch_names_both_lengths(metric, walk):
    with pytest.raises(ParameterError, match="orig has 300 frames but synth has 299"):
        metric(walk, walk[:-1])


@pytest.mark.parametrize("metric", [euclidean, mahalanobis, velocity_hellinger, frechet])
def test_nan_is_refused(metric, walk):
    bad = walk.copy()
    bad[17, 1] = np.nan
    with pytest.raises(ParameterError, match="NaN or inf.*frame 17"):
        metric(walk, bad)
    with pytest.raises(ParameterError, match="NaN"):
        mean_jerk(bad)


def test_identical_sequences_give_zero_for_every_distance(walk):
    m = evaluate(walk, walk, prosody=np.zeros((len(walk), 3)))
    assert tuple(m) == METRIC_NAMES
    for key in ("euclidean", "mahalanobis", "velocity_hellinger"):
        assert m[key] == 0.0
    assert m["frechet"] == pytest.approx(0.0, abs=1e-8)
    assert m["cca"] == 0.0  # constant prosody
    assert m["jerk"] == mean_jerk(walk)
    assert np.isnan(evaluate(walk, walk)["cca"])


def test_evaluate_with_original_parts_gives_the_same_numbers(rng):
    """Oracle: evaluate() without parts (every metric from orig itself), bit for bit; parts of
    another frame rate, window or length are refused."""
    orig = np.cumsum(rng.normal(size=(600, 3)), axis=0)
    cov = np.cov(orig, rowvar=False)
    parts = original_parts(orig, fps=25.0)
    for _ in range(3):
        synth = orig + np.cumsum(rng.normal(size=orig.shape), axis=0) * 0.3
        got, want = evaluate(orig, synth, fps=25.0, cov=cov, parts=parts), evaluate(orig, synth, fps=25.0, cov=cov)
        assert got.keys() == want.keys() and np.isnan(got.pop("cca")) and np.isnan(want.pop("cca"))
        assert got == want
    with pytest.raises(ParameterError, match="original_parts"):
        evaluate(orig, orig, fps=30.0, parts=parts)
    with pytest.raises(ParameterError, match="original_parts"):
        evaluate(orig[:500], orig[:500], fps=25.0, parts=parts)
