"""Stereo head tracking (issue 13, §2.1): geometric oracles, then the tracker on a ray-cast head.

Oracles: noiseless 3-D points (Kabsch exact, triangulation round trip), planted outliers
(RANSAC), a closed-form signal (Kalman), and an independently ray-cast stereo scene whose
head angles are known (tests/_stereo_scene.py, not analysis.render).
"""

from __future__ import annotations


import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from analysis.core.errors import FeatureError
from analysis.features.gesture import gesture_features
from analysis.core.rotations import euler_to_matrix, matrix_to_euler
from analysis.features.tracking import (CV_TO_PROJECT, StereoCalibration, detect_head_ellipse, kabsch, kalman_smooth, project, ransac_rigid, track_head, tracking_accuracy, triangulate)

import _stereo_scene as scene

CAL = StereoCalibration(fx=500.0, fy=510.0, cx=159.5, cy=119.5, baseline=0.1)


def head_cloud(n, rng):
    """Points on the front of an ellipsoid 0.75 m in front of the camera (OpenCV axes)."""
    v = rng.normal(size=(n, 3))
    v[:, 2] = -np.abs(v[:, 2])            # the half facing the camera (−z in OpenCV)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v * [0.08, 0.11, 0.095] + [0.0, 0.0, 0.75]


# --------------------------------------------------------------------------- geometry

def test_kabsch_exact_on_noiseless_points(rng):
    P = rng.normal(size=(40, 3))
    R = Rotation.random(random_state=1).as_matrix()
    t = np.array([0.1, -0.2, 0.3])
    R_hat, t_hat = kabsch(P, P @ R.T + t)
    np.testing.assert_allclose(R_hat, R, atol=1e-12)
    np.testing.assert_allclose(t_hat, t, atol=1e-12)
    # batch form, and a mirrored target: still a proper rotation
    Rb = Rotation.random(5, random_state=2).as_matrix()
    Rh, _ = kabsch(np.broadcast_to(P, (5, 40, 3)), np.einsum("bij,nj->bni", Rb, P))
    np.testing.assert_allclose(Rh, Rb, atol=1e-12)
    Rm, _ = kabsch(P, P * [1, 1, -1])
    assert np.isclose(np.linalg.det(Rm), 1.0)


def test_triangulation_round_trip(rng):
    X = head_cloud(100, rng)
    uv, ur = project(X, CAL)
    np.testing.assert_allclose(triangulate(uv, uv[:, 0] - ur, CAL), X, atol=1e-12)
    with pytest.raises(FeatureError, match="disparities must be positive"):
        triangulate(uv[:2], [1.0, -1.0], CAL)


def test_ransac_recovers_pose_despite_planted_outliers(rng):
    X = head_cloud(120, rng)
    a = np.array([7.0, -12.0, 4.0])                      # project angles, degrees
    R_cv = CV_TO_PROJECT @ euler_to_matrix(a) @ CV_TO_PROJECT
    c = np.array([0.0, 0.0, 0.75])
    uv, ur = project((X - c) @ R_cv.T + c, CAL)
    bad = rng.random(len(X)) < 0.4                        # 40 % gross mismatches
    uv[bad] += rng.uniform(8, 30, (bad.sum(), 2)) * rng.choice([-1, 1], (bad.sum(), 2))
    fit = ransac_rigid(X, uv, ur, CAL, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(fit.inliers, ~bad)
    np.testing.assert_allclose(matrix_to_euler(CV_TO_PROJECT @ fit.R @ CV_TO_PROJECT), a,
                               atol=1e-6)
    assert fit.rms_px < 1e-6
    again = ransac_rigid(X, uv, ur, CAL, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(again.R, fit.R)          # seeded: same result


def test_convention_yaw_moves_nose_to_viewers_right():
    """+yaw (project) turns the nose (the point nearest the camera) to the image's right."""
    c = np.array([0.0, 0.0, 0.75])
    nose = c + [0.0, 0.0, -0.1]
    for a, axis, sign in (([0, 10, 0], 0, +1), ([10, 0, 0], 1, +1)):   # +pitch: nose down
        R_cv = CV_TO_PROJECT @ euler_to_matrix(np.array(a, float)) @ CV_TO_PROJECT
        (uv0,), _ = project(nose[None], CAL)
        (uv1,), _ = project(((nose - c) @ R_cv.T + c)[None], CAL)
        assert np.sign(uv1[axis] - uv0[axis]) == sign       # image v grows downwards


def test_kalman_on_known_signal():
    r = np.random.default_rng(4)
    k = np.arange(300)
    truth = 8 * np.sin(2 * np.pi * k / 60)
    z = truth + r.normal(0, 0.5, k.size)
    s = kalman_smooth(z, measurement_std=0.5, acceleration_std=0.05)
    rmse = lambda x: float(np.sqrt(np.mean((x - truth) ** 2)))
    assert rmse(s) < 0.5 * rmse(z)
    # a ramp with a gap: bridged along the line, not zero
    ramp = 0.3 * k.astype(float)
    valid = np.ones(k.size, bool)
    valid[100:130] = False
    zr = ramp.copy()
    zr[~valid] = np.nan
    sr = kalman_smooth(zr, valid)
    assert np.all(np.isfinite(sr))
    np.testing.assert_allclose(sr[100:130], ramp[100:130], atol=0.05)
    with pytest.raises(FeatureError, match="no valid measurement"):
        kalman_smooth(np.zeros(5), np.zeros(5, bool))


# --------------------------------------------------------------------------- calibration

def test_calibration_load_and_bad_input(tmp_path):
    p = tmp_path / "cal.yaml"
    p.write_text("fx: 500\nfy: 510\ncx: 159.5\ncy: 119.5\nbaseline: 0.1\n")
    assert StereoCalibration.load(p) == CAL
    q = tmp_path / "raw.yaml"
    q.write_text("fx: 500\nfy: 510\ncx: 159.5\ncy: 119.5\nbaseline: 0.1\nR: [1, 0, 0]\n")
    with pytest.raises(FeatureError, match=r"raw\.yaml has key\(s\) R.*[Rr]ectify"):
        StereoCalibration.load(q)
    z = tmp_path / "zero.yaml"
    z.write_text("fx: 0\nfy: 510\ncx: 159.5\ncy: 119.5\nbaseline: 0.1\n")
    with pytest.raises(FeatureError, match=r"zero\.yaml.*focal length fx=0.0 must be positive"):
        StereoCalibration.load(z)
    with pytest.raises(FeatureError, match="baseline"):
        StereoCalibration(500, 500, 100, 100, -0.1)


def test_calibration_from_projections():
    K = np.array([[500.0, 0, 159.5], [0, 510.0, 119.5], [0, 0, 1]])
    P1 = np.hstack([K, np.zeros((3, 1))])
    P2 = np.hstack([K, [[-50.0], [0], [0]]])
    assert StereoCalibration.from_projections(P1, P2) == CAL
    P2_bad = P2.copy()
    P2_bad[1, 3] = 3.0                                   # vertical offset: not rectified
    with pytest.raises(FeatureError, match="not rectified"):
        StereoCalibration.from_projections(P1, P2_bad)


# --------------------------------------------------------------------------- the tracker

T_CLIP = 45


@pytest.fixture(scope="module")
def clip():
    """A ray-cast stereo clip: nod, shake and tilt at demo-like amplitudes and speeds."""
    cal = scene.calibration(240, 180)
    k = np.arange(T_CLIP)
    angles = np.column_stack([8 * np.sin(2 * np.pi * k / 40), 12 * np.sin(2 * np.pi * k / 30),
                              6 * np.sin(2 * np.pi * k / 45)])
    left, right = scene.render_pair(angles, cal, 240, 180)
    return cal, angles, left, right


def test_track_head_recovers_planted_angles(clip):
    cal, truth, left, right = clip
    tr = track_head(left, right, cal, ellipse=scene.head_ellipse(cal),
                    rng=np.random.default_rng(0))
    assert tr.angles.shape == (T_CLIP, 3) and tr.features.shape == (T_CLIP, 6)
    assert tr.valid.all()
    mae = np.abs(tr.angles - truth).mean(axis=0)
    assert np.all(mae < 1.0), mae
    for j in range(3):
        assert np.corrcoef(tr.angles[:, j], truth[:, j])[0, 1] > 0.99
    np.testing.assert_allclose(tr.features, gesture_features(tr.angles))
    assert np.all(tr.n_inliers <= tr.n_tracked) and np.all(tr.n_inliers >= 12)
    assert np.nanmax(tr.reprojection_error) < 2.0
    again = track_head(left, right, cal, ellipse=scene.head_ellipse(cal),
                       rng=np.random.default_rng(0))
    np.testing.assert_array_equal(again.angles, tr.angles)


def test_track_head_bridges_failed_frames(clip):
    """Frames where the view is blank are invalid and bridged by the smoother, never zero."""
    cal, truth, left, right = clip
    left = left.copy()
    left[20:24] = 128                                      # lost view (e.g. occlusion)
    tr = track_head(left, right, cal, ellipse=scene.head_ellipse(cal))
    assert not tr.valid[20:24].any() and tr.valid[:20].all()
    assert np.isnan(tr.raw_angles[20:24]).all()
    gap = tr.angles[20:24]
    assert np.all(np.isfinite(gap)) and np.abs(gap - truth[20:24]).max() < 3.0
    assert tr.valid[30:].all() and np.abs(tr.angles[30:] - truth[30:]).mean() < 1.0
    assert any("invalid" in n for n in tr.notes)


def test_track_head_bad_input(clip, tmp_path):
    cal, truth, left, right = clip
    with pytest.raises(FeatureError, match=r"differ in length \(45 vs 44"):
        track_head(left, right[:-1], cal, ellipse=scene.head_ellipse(cal))
    with pytest.raises(FeatureError, match="differ in size"):
        track_head(left[:, :-2], right[:, :-2, :-2], cal, ellipse=scene.head_ellipse(cal))
    with pytest.raises(FeatureError, match="no face found.*ellipse="):
        track_head(left[:3], right[:3], cal)
    bad = tmp_path / "left.mp4"
    bad.write_bytes(b"not a video")
    with pytest.raises(FeatureError, match=r"left\.mp4 cannot be read"):
        track_head(bad, right, cal, ellipse=(1, 1, 1, 1))
    with pytest.raises(FeatureError, match="uint8"):
        track_head(left.astype(float), right, cal, ellipse=(1, 1, 1, 1))
    flat = np.full_like(left[:3], 100)
    with pytest.raises(FeatureError, match="trackable points inside the head ellipse"):
        track_head(flat, flat, cal, ellipse=scene.head_ellipse(cal))
    # swapped cameras: no positive disparities
    with pytest.raises(FeatureError, match="swapped"):
        track_head(right[:3], left[:3], cal, ellipse=scene.head_ellipse(cal))


def test_haar_detector_finds_a_real_face(shared_data):
    import cv2
    path = shared_data / "styletalk-samples" / "video" / "KristiNoem.mp4"
    if not path.is_file():
        pytest.skip("styletalk sample video absent")
    cap = cv2.VideoCapture(str(path))
    ok, frame = cap.read()
    cap.release()
    assert ok
    e = detect_head_ellipse(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY))
    assert e is not None
    cx, cy, hw, hh = e
    h, w = frame.shape[:2]                                 # a 256×256 face crop
    assert abs(cx - w / 2) < 0.2 * w and abs(cy - h / 2) < 0.25 * h and hw > 0.15 * w


def test_tracking_accuracy_on_planted_errors():
    k = np.arange(300)
    truth = np.column_stack([5 * np.sin(k / 10), 3 * np.cos(k / 7), np.linspace(-2, 2, 300)])
    est = truth + [0.5, -0.25, 0.0]
    acc = tracking_accuracy(est, truth, rng=np.random.default_rng(0), n_boot=200)
    assert acc["pitch"]["mae"] == pytest.approx(0.5) and acc["yaw"]["mae"] == pytest.approx(0.25)
    assert acc["roll"]["mae"] == 0.0 and acc["pitch"]["corr"] == pytest.approx(1.0)
    assert acc["yaw"]["control_mae"] == pytest.approx(np.abs(truth[:, 1]).mean())
    lo, hi = acc["pitch"]["mae_ci"]
    assert lo == pytest.approx(0.5) and hi == pytest.approx(0.5)   # constant error: no spread
