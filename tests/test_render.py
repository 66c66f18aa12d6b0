"""analysis.render: camera model vs rendered pixels, determinism, mp4 contents, bad input.

Oracle for the geometry tests: the landmark's expected pixel is computed independently of VTK
(``euler_to_matrix`` → ``CameraSpec.project``, a pinhole model in numpy) and compared with
the centroid of the pure-colour marker that VTK actually rasterised.
"""

from __future__ import annotations

import wave

import numpy as np
import pytest

from analysis.core.errors import AnalysisError, RenderError
from analysis.render import (MARKER_COLOURS, CameraSpec, HeadRenderer, landmarks_world, probe_video, render_frames, to_video)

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
    from analysis.render import render_stereo

    pose = (0, 0, 0)
    L, Rr, (left, right) = render_stereo([pose], baseline=0.1, size=SIZE, markers=True)
    ul, ur = marker_centroid(L[0], "nose_tip"), marker_centroid(Rr[0], "nose_tip")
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


def test_preview_strip_key_frames_match_render_frames(motion):
    from analysis.render.previews import key_frames, preview

    fig = preview(motion, fps=30, n_key=4, size=SIZE, interactive=False)
    idx = key_frames(len(motion), 4)
    assert idx.tolist() == [0, 12, 23, 35]
    axes = fig.axes
    assert len(axes) == 4
    expected_frames = render_frames(motion[idx], size=SIZE)
    for ax, want, k in zip(axes, expected_frames, idx):
        np.testing.assert_array_equal(ax.images[0].get_array(), want)
        assert ax.get_title().startswith(f"{k / 30:.2f} s")
    two = preview(motion, n_key=3, size=SIZE, side_by_side=-motion, interactive=False)
    assert len(two.axes) == 6 and two.axes[0].get_ylabel() == "A"


def test_preview_falls_back_to_the_strip_with_a_note(motion, capsys, monkeypatch):
    from analysis.render import preview as mod_preview
    import analysis.render.previews as pv_mod

    monkeypatch.setattr(pv_mod, "trame_available", lambda: False)
    fig = mod_preview(motion[:5], n_key=2, size=SIZE)
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and "trame" in out and len(fig.axes) == 2


def test_interactive_slider_poses_the_head(motion):
    from analysis.core.rotations import euler_to_matrix
    from analysis.render import interactive_plotter

    pl, set_time = interactive_plotter(motion, fps=30, size=SIZE)
    try:
        set_time(0.4)  # frame 12
        head = [a for a in pl.renderer.actors.values() if hasattr(a, "user_matrix")][0]
        np.testing.assert_allclose(np.asarray(head.user_matrix)[:3, :3], euler_to_matrix(motion[12]))
    finally:
        pl.close()


def test_render_cli_pose_csv_to_mp4(tmp_path, motion, capsys):
    from analysis.__main__ import main
    from analysis.corpus.io import write_pose_csv

    csv = tmp_path / "motion.csv"
    write_pose_csv(csv, motion, 30.0)
    wav = _wav(tmp_path / "speech.wav", len(motion) / 30)
    out = tmp_path / "motion.mp4"
    args = ["render", "--pose", str(csv), "--audio", str(wav), "--out", str(out),
            "--size", "160x120"]
    assert main(args) == 0
    info = probe_video(out)
    assert info["n_frames"] == len(motion) and info["has_audio"]
    assert main(args) == 2 and "--force" in capsys.readouterr().err  # no silent overwrite
    assert main(args[:-2] + ["--size", "160x120", "--side-by-side", str(csv), "--force"]) == 0
    assert probe_video(out)["width"] == 320
    assert main(["render", "--pose", str(csv), "--out", str(out), "--size", "big"]) == 2


def test_make_lab_runs_jupyterlab_from_the_venv():
    """README's `make lab` exists and the environment has JupyterLab and the trame backend."""
    import re
    import sys
    from pathlib import Path

    from analysis.core import config
    from analysis.render.previews import trame_available

    make = (config.project_root() / "Makefile").read_text()
    m = re.search(r"^lab: \$\(STAMP\)\n((?:\t.*\n)+)", make, re.M)
    assert m and "jupyter lab" in m.group(1) and "/lab/tree/notebooks" in m.group(1)
    assert "make lab" in (config.project_root() / "README.md").read_text()
    import jupyterlab  # noqa: F401

    assert (Path(sys.executable).parent / "jupyter-lab").exists() and trame_available()


def test_skin_texture_is_trackable_and_seeded():
    """The texture gives optical flow something to hold on to: many good corners on the head,
    and pyramidal Lucas–Kanade tracks them through a 3° turn with sub-pixel forward–backward
    error; the texture is a function of its seed."""
    import cv2

    a = render_frames([(0, 0, 0), (1, 3, 0)], size=(320, 240))
    g0, g1 = (cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in a)
    head = np.zeros_like(g0)
    head[20:170, 100:220] = 255  # the face and skull in the preset front view
    pts = cv2.goodFeaturesToTrack(g0, 400, 0.01, 3, mask=head)
    assert pts is not None and len(pts) >= 250  # the same head untextured: 141
    fwd, st1, _ = cv2.calcOpticalFlowPyrLK(g0, g1, pts, None)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(g1, g0, fwd, None)
    ok = (st1[:, 0] == 1) & (st2[:, 0] == 1)
    fb = np.linalg.norm((back - pts)[:, 0], axis=1)[ok]
    assert ok.mean() > 0.9 and np.median(fb) < 0.2
    assert np.median(np.linalg.norm((fwd - pts)[:, 0], axis=1)[ok]) > 1.0  # it did move
    other = render_frames([(0, 0, 0)], size=(320, 240), seed=1)[0]
    assert not np.array_equal(other, a[0])
    np.testing.assert_array_equal(render_frames([(0, 0, 0)], size=(320, 240), seed=1)[0], other)
