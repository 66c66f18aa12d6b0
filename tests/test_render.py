"""analysis.render: camera model vs rendered pixels, determinism, mp4 contents, bad input.

Oracle for the geometry tests: the landmark's expected pixel is computed independently of VTK
(``euler_to_matrix`` → ``CameraSpec.project``, a pinhole model in numpy) and compared with
the centroid of the pure-colour marker that VTK actually rasterised.
"""

from __future__ import annotations

import wave

import numpy as np
import pytest

from analysis.errors import AnalysisError, RenderError
from analysis.render import (MARKER_COLOURS, CameraSpec, HeadRenderer, landmarks_world,
                             probe_video, render_frames, to_video)

SIZE = (160, 120)


@pytest.fixture(scope="module")
def front():
    with HeadRenderer(SIZE, "front", markers=True) as r:
        yield r


def marker_centroid(img: np.ndarray, name: str) -> np.ndarray:
    """(u, v) centroid of pixels of exactly the marker's colour (±10 per channel)."""
    colour = np.asarray(MARKER_COLOURS[name], dtype=int)
    mask = (np.abs(img.astype(int) - colour) <= 10).all(axis=-1)
    assert mask.sum() >= 3, f"marker {name} not visible"
    v, u = np.nonzero(mask)
    return np.array([u.mean(), v.mean()])


def expected(camera: CameraSpec, pose, name: str) -> np.ndarray:
    return camera.project(landmarks_world(pose, [name])[0])


@pytest.mark.parametrize("pose, name, direction", [
    ((0, 30, 0), "nose_tip", (+1, 0)),     # +yaw: nose to the viewer's right
    ((0, -30, 0), "nose_tip", (-1, 0)),
    ((20, 0, 0), "nose_tip", (0, +1)),     # +pitch: nose down (v grows downwards)
    ((-20, 0, 0), "nose_tip", (0, -1)),
    ((0, 0, 20), "forehead", (-1, 0)),     # +roll: top of the head to the viewer's left
    ((0, 0, -20), "forehead", (+1, 0)),
])
def test_landmark_moves_where_the_camera_model_says(front, pose, name, direction):
    cam = front.camera
    rest = marker_centroid(front.render((0, 0, 0)), name)
    moved = marker_centroid(front.render(pose), name)
    np.testing.assert_allclose(rest, expected(cam, (0, 0, 0), name), atol=0.6)
    np.testing.assert_allclose(moved, expected(cam, pose, name), atol=0.6)
    shift = moved - rest
    axis = int(np.argmax(np.abs(direction)))
    assert np.sign(shift[axis]) == direction[axis]
    assert abs(shift[axis]) > 5.0  # a 20–30° turn is plainly visible even at 160×120


def test_three_quarter_and_custom_intrinsics_agree_with_projection():
    cam = CameraSpec.look_at(SIZE, (0.15, 0.1, 0.9), fx=300.0, fy=330.0, cx=70.0, cy=65.0)
    for camera in ("three_quarter", cam):
        with HeadRenderer(SIZE, camera, markers=True) as r:
            for pose in ((0, 0, 0), (10, -15, 5)):
                img = r.render(pose)
                got = marker_centroid(img, "nose_tip")
                np.testing.assert_allclose(got, expected(r.camera, pose, "nose_tip"), atol=0.6)


def test_stereo_pair_disparity_matches_depth():
    left, right = CameraSpec.front(SIZE).stereo_pair(0.1)
    pose = (0, 0, 0)
    ims = [render_frames([pose], camera=c, markers=True)[0] for c in (left, right)]
    ul, ur = (marker_centroid(im, "nose_tip") for im in ims)
    z = left.to_camera(landmarks_world(pose, ["nose_tip"])[0])[2]
    assert abs(ul[1] - ur[1]) < 0.5                       # rectified: same row
    assert abs((ul[0] - ur[0]) - left.fx * 0.1 / z) < 1.0  # d = f B / Z


def test_identical_angles_identical_frames():
    a = np.array([[0, 0, 0], [5, 10, -3], [5, 10, -3]], float)
    f1 = render_frames(a, size=SIZE)
    f2 = render_frames(a, size=SIZE)
    assert f1.shape == (3, 120, 160, 3) and f1.dtype == np.uint8
    np.testing.assert_array_equal(f1, f2)
    np.testing.assert_array_equal(f1[1], f1[2])
    assert not np.array_equal(f1[0], f1[1])


@pytest.mark.parametrize("bad, match", [
    (np.zeros((4, 2)), "shape"),
    (np.array([[0, 0, 0], [np.nan, 0, 0]]), "NaN.*frame 1"),
    (np.zeros((0, 3)), "no frames"),
])
def test_bad_angles_raise(bad, match):
    with pytest.raises(RenderError, match=match):
        render_frames(bad, size=SIZE)


def _wav(path, seconds, sr=16000):
    x = (0.1 * np.sin(2 * np.pi * 200 * np.arange(int(round(sr * seconds))) / sr) * 32767)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(sr)
        w.writeframes(x.astype(np.int16).tobytes())
    return path


@pytest.fixture(scope="module")
def motion():
    t = np.arange(36) / 30
    return np.stack([8 * np.sin(2 * np.pi * t), 20 * np.sin(np.pi * t), 0 * t], axis=1)


def test_mp4_frames_rate_and_audio(tmp_path, motion):
    wav = _wav(tmp_path / "speech.wav", 36 / 30)
    out = to_video(motion, tmp_path / "m.mp4", audio=wav, fps=30, size=SIZE)
    info = probe_video(out)
    assert info["n_frames"] == 36 and info["fps"] == 30.0
    assert (info["width"], info["height"]) == SIZE
    assert info["has_audio"] and abs(info["audio_duration"] - 1.2) <= 1 / 30
    import imageio_ffmpeg
    n_dec = sum(1 for _ in imageio_ffmpeg.read_frames(str(out))) - 1  # first item is metadata
    assert n_dec == 36


def test_side_by_side_labels_and_no_overwrite(tmp_path, motion):
    out = to_video(motion, tmp_path / "ab.mp4", side_by_side=-motion, size=SIZE)
    info = probe_video(out)
    assert (info["width"], info["height"]) == (2 * SIZE[0], SIZE[1]) and not info["has_audio"]
    before = out.read_bytes()
    with pytest.raises(RenderError, match="exists.*overwrite=True"):
        to_video(motion, out, size=SIZE)
    assert out.read_bytes() == before
    to_video(motion[:3], out, size=SIZE, overwrite=True)
    assert probe_video(out)["n_frames"] == 3
    assert not list(tmp_path.glob(".*partial*"))


def test_video_bad_input(tmp_path, motion):
    with pytest.raises(RenderError, match="lasts 2.000 s.*pad='hold'"):
        to_video(motion, tmp_path / "x.mp4", audio=_wav(tmp_path / "long.wav", 2.0), size=SIZE)
    with pytest.raises(RenderError, match="does not exist"):
        to_video(motion, tmp_path / "nodir" / "x.mp4", size=SIZE)
    with pytest.raises(RenderError, match="does not exist"):
        to_video(motion, tmp_path / "x.mp4", audio=tmp_path / "missing.wav", size=SIZE)
    with pytest.raises(RenderError, match="side_by_side has 10 frames"):
        to_video(motion, tmp_path / "x.mp4", side_by_side=motion[:10], size=SIZE)
    assert not list(tmp_path.glob("*.mp4"))
    assert issubclass(RenderError, AnalysisError)


def test_pad_hold_extends_motion_to_the_audio(tmp_path, motion):
    wav = _wav(tmp_path / "long.wav", 2.0)
    out = to_video(motion, tmp_path / "h.mp4", audio=wav, size=SIZE, pad="hold")
    info = probe_video(out)
    assert info["n_frames"] == 60 and abs(info["audio_duration"] - 2.0) <= 1 / 30


def test_missing_ffmpeg_is_a_clear_error(tmp_path, motion, monkeypatch):
    monkeypatch.setenv("IMAGEIO_FFMPEG_EXE", str(tmp_path / "no-ffmpeg"))
    monkeypatch.setattr("imageio_ffmpeg.get_ffmpeg_exe", lambda: str(tmp_path / "no-ffmpeg"))
    with pytest.raises(RenderError, match="ffmpeg"):
        to_video(motion, tmp_path / "x.mp4", size=SIZE)
