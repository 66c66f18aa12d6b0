"""The 3-D head as a stimulus (issue 22, item 10): plain skin, framed larger, a jaw that opens
with the speech, seeded blinks — and rotations exactly as in the tracking renders.

Oracles: landmark markers against ``CameraSpec.project`` (numpy pinhole, independent of VTK);
the tracking render for skin texture and framing; planted audio (silence / tone at known
levels) for the jaw; the closed-form blink statistics of a renewal process.
"""

from __future__ import annotations

import wave

import numpy as np
import pytest

from analysis.core.errors import RenderError
from analysis.render import (MARKER_COLOURS, CameraSpec, HeadRenderer, blinks, landmarks_world,
                             mouth_opening, render_frames)
from analysis.render.camera import resolve_camera

SIZE = (160, 120)


def marker_centroid(img, name):
    colour = np.asarray(MARKER_COLOURS[name], dtype=int)
    mask = (np.abs(img.astype(int) - colour) <= 10).all(axis=-1)
    assert mask.sum() >= 3, f"marker {name} not visible"
    v, u = np.nonzero(mask)
    return np.array([u.mean(), v.mean()])


CAMERAS = ["front", "three_quarter",
           CameraSpec.look_at(SIZE, (0.3, 0.15, 0.9), (0.0, 0.06, 0.02), fx=420.0)]


@pytest.mark.parametrize("camera", CAMERAS, ids=["front", "three_quarter", "custom"])
def test_stimulus_rotations_are_exact_for_every_camera(camera):
    with HeadRenderer(SIZE, camera, markers=True, style="stimulus") as r:
        cam = r.camera
        for pose, name in (((0, 0, 0), "nose_tip"), ((0, 25, 0), "nose_tip"),
                           ((18, -10, 0), "nose_tip"), ((0, 0, 20), "forehead")):
            img = r.render(pose, mouth=0.7)
            want = cam.project(landmarks_world(pose, [name])[0])
            np.testing.assert_allclose(marker_centroid(img, name), want, atol=0.6)
    if isinstance(camera, CameraSpec):
        assert cam == camera  # an explicit camera is used as given


def test_stimulus_frames_the_head_larger():
    for preset in ("three_quarter", "front"):
        track, stim = resolve_camera(preset, SIZE), resolve_camera(preset, SIZE, close=True)
        eyes = landmarks_world((0, 0, 0), ["eye_left", "eye_right"])
        gap = [np.linalg.norm(np.subtract(*c.project(eyes))) for c in (track, stim)]
        assert gap[1] > 1.2 * gap[0]
    a = render_frames(np.zeros((1, 3)), size=SIZE)[0]
    b = render_frames(np.zeros((1, 3)), size=SIZE, style="stimulus")[0]
    fg = [(np.abs(x.astype(int) - 128) > 3).any(-1) for x in (a, b)]
    rows = [np.flatnonzero(f.any(1)) for f in fg]
    # the head reaches from near the top to the bottom of the frame, the crown still inside
    eye_row = [int(round(c.project(eyes[0])[1])) for c in (track, stim)]
    width = [np.ptp(np.flatnonzero(f[r])) for f, r in zip(fg, eye_row)]  # the head at eye level
    assert width[1] > 1.15 * width[0] and rows[1][0] > 2  # larger, the crown still inside


def _patch(img, cam, name, half=5):
    u, v = np.round(cam.project(landmarks_world((0, 0, 0), [name])[0])).astype(int)
    return img[v - half:v + half + 1, u - half:u + half + 1].astype(float)


def test_stimulus_skin_is_plain_and_tracking_skin_is_not():
    def cheek_roughness(style):
        with HeadRenderer(SIZE, "front", style=style) as r:
            img = r.render((0, 0, 0)).astype(float).mean(-1)
            eye, mouth = r.camera.project(landmarks_world((0, 0, 0), ["eye_left", "mouth"]))
        u, v = np.round(0.55 * eye + 0.45 * mouth + [4, 0]).astype(int)  # the speaker's left cheek
        patch = img[v - 3:v + 4, u - 3:u + 4]
        return np.abs(np.diff(patch, axis=1)).mean()  # pixel-to-pixel change: texture, not shading

    rough, plain = cheek_roughness("tracking"), cheek_roughness("stimulus")
    assert rough > 8.0 and plain < 0.4 * rough


def test_jaw_opens_and_eyes_close():
    with HeadRenderer(SIZE, "front", style="stimulus") as r:
        cam = r.camera
        shut, open_, blink = (r.render((0, 0, 0), mouth=0.0), r.render((0, 0, 0), mouth=1.0),
                              r.render((0, 0, 0), eyes_closed=True))
        posed = r.render((5, 15, 0), mouth=1.0)

    def dark(img, name, half):  # the mouth's inside (52, 20, 24) is darker than any shaded lip
        return int((_patch(img, cam, name, half).max(-1) < 60).sum())

    def iris(img):  # blue-grey iris pixels (70, 105, 140): skin, lids and brows are redder
        return [int((np.diff(_patch(img, cam, e, 4)[..., [0, 2]], axis=-1) > 15).sum())
                for e in ("eye_left", "eye_right")]

    assert dark(open_, "mouth", 8) >= dark(shut, "mouth", 8) + 15
    assert min(iris(shut)) >= 4 and iris(blink) == [0, 0]
    # the mouth turns with the head: the dark opening stays next to the posed mouth landmark
    u, v = cam.project(landmarks_world((5, 15, 0), ["mouth"])[0])
    vv, uu = np.nonzero(posed.max(-1) < 60)
    near = (np.abs(uu - u) < 12) & (np.abs(vv - v) < 8)
    assert near.sum() >= 10


def test_face_controls_are_checked():
    with pytest.raises(RenderError, match="style"):
        HeadRenderer(SIZE, style="cartoon")
    with HeadRenderer(SIZE) as r:
        with pytest.raises(RenderError, match="style='stimulus'"):
            r.render((0, 0, 0), mouth=0.5)
    with pytest.raises(RenderError, match=r"\[0, 1\]"):
        render_frames(np.zeros((1, 3)), size=SIZE, style="stimulus", mouth=[1.5])
    with pytest.raises(RenderError, match="one value per frame"):
        render_frames(np.zeros((2, 3)), size=SIZE, style="stimulus", mouth=[0.5])


def test_mouth_opening_follows_planted_levels():
    sr, fps = 16000, 30.0
    t = np.arange(3 * sr) / sr
    tone = np.sin(2 * np.pi * 180 * t)
    gain = np.select([t < 1, t < 2], [0.0, 0.5], 0.5 * 10 ** (-12.5 / 20))  # 0, loud, −12.5 dB
    m = mouth_opening(gain * tone, sr, 90, fps, smooth_frames=1)
    assert m[:29].max() == 0.0                      # silence: shut
    np.testing.assert_allclose(m[31:59], 1.0, atol=0.02)  # the loudest speech: fully open
    np.testing.assert_allclose(m[61:], 0.5, atol=0.03)    # 12.5 of 25 dB below: half open
    # the gain of the recording does not matter; frames past the audio are shut
    np.testing.assert_allclose(mouth_opening(7 * gain * tone, sr, 90, fps), mouth_opening(gain * tone, sr, 90, fps))
    assert mouth_opening(tone[:sr], sr, 45, fps)[31:].max() == 0.0
    assert not mouth_opening(np.zeros(sr), sr, 30, fps).any()


def test_blinks_are_seeded_and_look_like_blinks():
    fps, n = 30.0, int(600 * 30)
    a, b, c = blinks(n, fps, seed=3), blinks(n, fps, seed=3), blinks(n, fps, seed=4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    onsets = np.flatnonzero(np.diff(a.astype(int)) == 1) + 1
    lengths = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], a.astype(int), [0]]))))[::2]
    assert set(lengths.tolist()) == {round(0.15 * fps)}
    assert np.diff(onsets).min() >= 1.5 * fps - 1
    # renewal process: mean interval 4 s → ~150 blinks in 10 min (± 4 σ of ~ 2.5 √150 / 4)
    assert abs(len(onsets) - 150) < 4 * np.sqrt(150) * 2.5 / 4
    with pytest.raises(RenderError, match="duration_s"):
        blinks(10, fps, duration_s=2.0)


def _wav(path, x, sr):
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(sr)
        w.writeframes(np.round(np.clip(x, -1, 1) * 32767).astype("<i2").tobytes())
    return path


def test_stimulus_video_speaks_with_its_audio(tmp_path):
    import cv2

    from analysis.render import to_video

    sr, fps = 16000, 30.0
    t = np.arange(int(1.2 * sr)) / sr
    wav = _wav(tmp_path / "s.wav", np.where(t >= 0.6, 0.5 * np.sin(2 * np.pi * 180 * t), 0.0), sr)
    out = to_video(np.zeros((36, 3)), tmp_path / "s.mp4", audio=wav, fps=fps, size=SIZE,
                   style="stimulus", seed=0)
    cap = cv2.VideoCapture(str(out))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f[:, :, ::-1])
    cap.release()
    assert len(frames) == 36
    cam = resolve_camera("front", SIZE, close=True)
    dark = [int((_patch(f, cam, "mouth", 8).max(-1) < 60).sum()) for f in frames]
    assert min(dark[22:]) >= max(dark[:15]) + 12  # silent first half shut, the tone opens it


def test_abtest_stimuli_ask_the_writer_for_the_stimulus_head(tmp_path, monkeypatch):
    import shutil

    from analysis.abtest import stimuli
    from analysis.abtest.protocol import Segment
    from analysis.abtest.stimuli import render_stimuli

    # these writers write no real mp4: copy instead of remuxing without metadata
    monkeypatch.setattr(stimuli, "strip_metadata", lambda src, dst: shutil.copy(src, dst))

    calls = []

    def writer(angles, path, *, audio=None, fps=30.0, size=None, style="tracking"):
        calls.append(style)
        path.write_bytes(b"x")

    def old_writer(angles, path, audio=None, fps=30.0):  # no style: not passed
        calls.append("old")
        path.write_bytes(b"x")

    seg = Segment("s1", "rec", 0.0, 1.0)
    args = dict(segments=[seg], angles={"A": {"rec": np.zeros((30, 3))}},
                audio={"rec": (np.zeros(16000), 16000)}, seed=0)
    render_stimuli([("s1", "A")], out_dir=tmp_path / "a", writer=writer, **args)
    render_stimuli([("s1", "A")], out_dir=tmp_path / "b", writer=old_writer, **args)
    render_stimuli([("s1", "A")], out_dir=tmp_path / "c", writer=writer,
                   writer_kwargs={"style": "tracking"}, **args)
    assert calls == ["stimulus", "old", "tracking"]
