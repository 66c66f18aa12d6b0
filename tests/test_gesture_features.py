"""Gesture features f^g (§2.1, eq. 1) and the Euler-angle convention."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.core.errors import FeatureError
from analysis.features.gesture import angles_from_features, deltas, gesture_features, relative_to_reference
from analysis.core.rotations import euler_to_matrix, matrix_to_euler


def _rx(a):
    c, s = np.cos(np.deg2rad(a)), np.sin(np.deg2rad(a))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(np.deg2rad(a)), np.sin(np.deg2rad(a))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(np.deg2rad(a)), np.sin(np.deg2rad(a))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_features_exact_values():
    angles = np.array([[1.0, 2.0, 3.0], [2.0, 0.0, 3.5], [-1.0, 0.0, 3.5]])
    f = gesture_features(angles)
    assert f.shape == (3, 6)
    np.testing.assert_array_equal(f[:, :3], angles)
    np.testing.assert_array_equal(f[:, 3:], [[0, 0, 0], [1, -2, 0.5], [-3, 0, 0]])
    np.testing.assert_array_equal(angles_from_features(f), angles)


def test_deltas_first_frame_zero_and_cumsum_inverts():
    x = np.array([5.0, 7.0, 4.0, 4.0])
    d = deltas(x)
    assert d[0] == 0.0
    np.testing.assert_array_equal(x[0] + np.cumsum(d), x)
    assert deltas(np.array([[2.0, 3.0]])).tolist() == [[0.0, 0.0]]


def test_euler_to_matrix_matches_composed_elementary_rotations(rng):
    a = rng.uniform(-170, 170, size=(20, 3))
    a[:, 1] = rng.uniform(-85, 85, size=20)
    R = euler_to_matrix(a)
    for k in range(len(a)):
        expected = _rz(a[k, 2]) @ _ry(a[k, 1]) @ _rx(a[k, 0])
        np.testing.assert_allclose(R[k], expected, atol=1e-12)
    np.testing.assert_allclose(matrix_to_euler(R), a, atol=1e-9)
    # single-pose forms
    np.testing.assert_allclose(matrix_to_euler(euler_to_matrix(a[0])), a[0], atol=1e-9)


def test_matrix_to_euler_axes_and_gimbal_lock():
    np.testing.assert_allclose(matrix_to_euler(_rx(30)), [30, 0, 0], atol=1e-12)
    np.testing.assert_allclose(matrix_to_euler(_ry(-20)), [0, -20, 0], atol=1e-12)
    np.testing.assert_allclose(matrix_to_euler(_rz(45)), [0, 0, 45], atol=1e-12)
    np.testing.assert_allclose(matrix_to_euler(_rz(180)), [0, 0, 180], atol=1e-12)
    locked = matrix_to_euler(euler_to_matrix([10.0, 90.0, 25.0]))
    assert locked[2] == 0.0 and locked[1] == pytest.approx(90.0)
    # the rotation is preserved even if the angles are not
    np.testing.assert_allclose(euler_to_matrix(locked), euler_to_matrix([10.0, 90.0, 25.0]),
                               atol=1e-7)


def test_relative_to_reference_single_axis_is_subtraction():
    angles = np.zeros((4, 3))
    angles[:, 1] = [10.0, 15.0, 5.0, -20.0]
    rel = relative_to_reference(angles, ref_frame=0)
    np.testing.assert_allclose(rel, [[0, 0, 0], [0, 5, 0], [0, -5, 0], [0, -30, 0]], atol=1e-12)
    np.testing.assert_array_equal(relative_to_reference(angles, ref_frame=2)[2], 0.0)


def test_relative_to_reference_is_matrix_composition(rng):
    angles = rng.uniform(-40, 40, size=(6, 3))
    rel = relative_to_reference(angles, ref_frame=3)
    R = euler_to_matrix(angles)
    np.testing.assert_allclose(euler_to_matrix(rel), R @ R[3].T, atol=1e-12)
    # composing back gives the original poses
    np.testing.assert_allclose(matrix_to_euler(euler_to_matrix(rel) @ R[3]), angles, atol=1e-9)


def test_bad_input_messages():
    with pytest.raises(FeatureError, match=r"shape \(n_frames, 3\)"):
        gesture_features(np.zeros((5, 2)))
    with pytest.raises(FeatureError, match="NaN or inf.*frame 1"):
        gesture_features([[0, 0, 0], [np.nan, 0, 0]])
    with pytest.raises(FeatureError, match="no frames"):
        gesture_features(np.zeros((0, 3)))
    with pytest.raises(FeatureError, match="ref_frame=5"):
        relative_to_reference(np.zeros((3, 3)), ref_frame=5)
    with pytest.raises(FeatureError, match=r"\(n_frames, 6\)"):
        angles_from_features(np.zeros((3, 3)))
