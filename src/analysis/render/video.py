"""H.264 mp4 of head motion with the speech muxed in (imageio-ffmpeg's bundled ffmpeg).

Choices (where the issue is silent)
-----------------------------------
* Video: libx264, ``-preset veryfast -crf 18``, yuv420p (plays everywhere, browsers included),
  ``+faststart`` (the A-B test page streams it). yuv420p needs even sizes: an odd width or
  height is padded by one pixel of the edge colour.
* Audio: AAC 128 kb/s, resampled by ffmpeg as needed; the output lasts exactly
  ``n_frames / fps`` seconds (``-t``).
* Length check: the audio may differ from the motion by at most one frame (1/fps s), which
  is trimmed or padded with silence. A larger mismatch is an error unless ``pad="hold"``:
  then a motion shorter than the audio holds its last pose to the audio's end, and audio
  shorter than the motion is padded with silence.
* ``max_s`` (a bounded render): only the first ``max_s`` seconds of the motions and of the
  speech are rendered — the length check still compares the whole motion with the whole audio,
  then both are cut (ffmpeg's ``-t`` cuts the audio) — so that a long recording costs a clip,
  not ~27 000 frames per 15 min. ``None`` renders everything.
* ``style="stimulus"`` (the A-B test's clips): the head of ``HeadRenderer(style="stimulus")``,
  its jaw opening with the intensity of ``audio`` (:func:`analysis.render.face.mouth_opening`)
  and blinking by ``seed`` (:func:`analysis.render.face.blinks`), the same in both panels.
* The file is written to a temporary name beside the target and moved into place only when
  ffmpeg succeeded, so a failed run leaves nothing half-written and an existing file is never
  replaced unless ``overwrite=True``.
"""

from __future__ import annotations

import os
import re
import subprocess
import tempfile
import wave
from fractions import Fraction
from pathlib import Path

import numpy as np

from analysis.core.errors import RenderError
from analysis.render.face import blinks, mouth_opening
from analysis.render.frames import STYLES, HeadRenderer, check_angles

__all__ = ["to_video", "ffmpeg_exe", "audio_duration", "probe_video", "label_frame",
           "read_audio_mono"]


def ffmpeg_exe() -> str:
    """Path of imageio-ffmpeg's bundled ffmpeg (or ``$IMAGEIO_FFMPEG_EXE``)."""
    try:
        import imageio_ffmpeg
    except ImportError:
        raise RenderError("imageio-ffmpeg is not installed: `pip install imageio-ffmpeg` "
                          "(its wheel ships ffmpeg), or run `make bootstrap`") from None
    try:
        exe = imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError as exc:
        raise RenderError(f"no ffmpeg found ({exc}); reinstall imageio-ffmpeg from its PyPI "
                          "wheel or point IMAGEIO_FFMPEG_EXE at an ffmpeg binary") from None
    if not Path(exe).is_file() or not os.access(exe, os.X_OK):
        raise RenderError(f"ffmpeg at {exe} is missing or not executable; reinstall "
                          "imageio-ffmpeg or set IMAGEIO_FFMPEG_EXE to a working ffmpeg")
    return exe


_DURATION = re.compile(r"Duration:\s*(\d+):(\d+):(\d+(?:\.\d+)?)")


def audio_duration(path) -> float:
    """Duration of an audio file in seconds (exact for PCM wav; ffmpeg's header otherwise)."""
    path = Path(path)
    if not path.is_file():
        raise RenderError(f"audio file {path} does not exist; pass the speech wav of this motion")
    try:
        with wave.open(str(path), "rb") as w:
            if w.getnframes() == 0:
                raise RenderError(f"audio file {path} has no samples; pass the speech recording")
            return w.getnframes() / float(w.getframerate())
    except (wave.Error, EOFError):
        pass
    out = subprocess.run([ffmpeg_exe(), "-hide_banner", "-i", str(path)], capture_output=True,
                         text=True)
    m = _DURATION.search(out.stderr)
    if m is None or "Audio:" not in out.stderr:
        raise RenderError(f"cannot read audio from {path} (ffmpeg: "
                          f"{out.stderr.strip().splitlines()[-1] if out.stderr.strip() else '?'}); "
                          "pass a wav/mp3/flac file with an audio stream")
    h, mi, s = m.groups()
    return int(h) * 3600 + int(mi) * 60 + float(s)


def read_audio_mono(path, sr: int = 16000) -> tuple[np.ndarray, int]:
    """The speech of ``path`` as mono float samples in ±1 and its rate.

    A PCM wav is read directly (8-bit unsigned, 16/24/32-bit signed; channels averaged, at its
    own rate); anything else is decoded by the bundled ffmpeg at ``sr`` Hz.
    """
    path = Path(path)
    if not path.is_file():
        raise RenderError(f"audio file {path} does not exist; pass the speech wav of this motion")
    try:
        with wave.open(str(path), "rb") as w:
            width, ch, rate = w.getsampwidth(), w.getnchannels(), w.getframerate()
            raw = w.readframes(w.getnframes())
        if width == 1:
            x = (np.frombuffer(raw, np.uint8).astype(np.float64) - 128.0) / 128.0
        elif width == 3:
            b = np.frombuffer(raw, np.uint8).reshape(-1, 3).astype(np.int32)
            v = b[:, 0] | (b[:, 1] << 8) | (b[:, 2] << 16)
            x = np.where(v >= 1 << 23, v - (1 << 24), v) / float(1 << 23)
        else:
            x = np.frombuffer(raw, {2: "<i2", 4: "<i4"}[width]).astype(np.float64)
            x /= float(1 << (8 * width - 1))
        return x.reshape(-1, ch).mean(axis=1), int(rate)
    except (wave.Error, EOFError, KeyError):
        pass
    out = subprocess.run([ffmpeg_exe(), "-hide_banner", "-loglevel", "error", "-i", str(path),
                          "-f", "f32le", "-ac", "1", "-ar", str(int(sr)), "-"], capture_output=True)
    if out.returncode != 0:
        raise RenderError(f"cannot decode audio {path} with ffmpeg: "
                          f"{out.stderr.decode(errors='replace').strip()[-300:]}")
    return np.frombuffer(out.stdout, "<f4").astype(np.float64), int(sr)


def label_frame(frame: np.ndarray, text: str) -> np.ndarray:
    """Draw ``text`` near the top-left corner on a dark box (in place; returns the frame).

    The box keeps a margin (2 % of the height, ≥ 2 px) from the frame's edges, and the text is
    scaled down until the whole box fits inside the frame, so a caption is never cut at the
    edge (of a side-by-side panel, or of the video).
    """
    import cv2

    h, w = frame.shape[:2]
    margin = max(2, int(round(0.02 * h)))
    scale = max(0.4, h / 480 * 0.9)
    while True:
        thick = max(1, int(round(scale * 2)))
        (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
        pad = max(3, int(6 * scale))
        box_w, box_h = tw + 2 * pad, th + base + 2 * pad
        if (box_w + 2 * margin <= w and box_h + 2 * margin <= h) or scale < 0.15:
            break
        scale *= 0.9
    x0, y0 = margin, margin
    x1, y1 = min(w - 1 - margin, x0 + box_w), min(h - 1 - margin, y0 + box_h)
    cv2.rectangle(frame, (x0, y0), (x1, y1), (30, 30, 30), -1)
    cv2.putText(frame, text, (x0 + pad, y0 + pad + th), cv2.FONT_HERSHEY_SIMPLEX, scale,
                (255, 255, 255), thick, cv2.LINE_AA)
    return frame


def _check_output(path: Path, overwrite: bool) -> None:
    if path.suffix.lower() != ".mp4":
        raise RenderError(f"output {path} must end in .mp4 (H.264 video)")
    if path.is_dir():
        raise RenderError(f"{path} is a directory; give a file name ending in .mp4")
    if path.exists() and not overwrite:
        raise RenderError(f"{path} exists: choose another path or pass overwrite=True "
                          "(--force on the command line) to replace it")
    parent = path.parent
    if not parent.is_dir():
        raise RenderError(f"cannot write {path}: its folder {parent} does not exist; create it first")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RenderError(f"cannot write {path}: no write permission in {parent}; "
                          "choose a writable location")


def _hold(a: np.ndarray, n: int) -> np.ndarray:
    if a.shape[0] >= n:
        return a[:n]
    return np.concatenate([a, np.repeat(a[-1:], n - a.shape[0], axis=0)])


def to_video(angles, path, *, audio=None, fps: float = 30.0, side_by_side=None, labels=None,
             size=None, camera="front", pad: str | None = None, overwrite: bool = False,
             seed: int = 0, crf: int = 18, style: str = "tracking",
             max_s: float | None = None) -> Path:
    """Write head motion as an H.264 mp4, with the speech muxed in as AAC.

    Parameters
    ----------
    angles : array_like, shape (T, 3), degrees
        ``[pitch, yaw, roll]`` per frame (project convention, see :func:`render_frames`).
    path : str or Path
        Output ``.mp4``. Its folder must exist; an existing file is kept unless ``overwrite``.
    audio : str or Path, optional
        Speech of this motion (wav, or anything ffmpeg reads). Must last ``T / fps`` seconds
        within one frame, unless ``pad="hold"``.
    fps : float
        Frame rate of ``angles`` and of the video.
    side_by_side : array_like, shape (T, 3), optional
        A second motion of the same speech, rendered to the right of the first.
    labels : str or (str, str), optional
        Captions drawn in each panel's corner. Default: ``("A", "B")`` side by side, none for
        one motion; ``()`` for none.
    size : (width, height), optional
        Size of each panel; default 640×480 (or the CameraSpec's).
    camera : "front", "three_quarter" or CameraSpec
    pad : None or "hold"
        What to do when the motions and the audio differ in length by more than one frame:
        ``None`` raises; ``"hold"`` holds the last pose of a shorter motion and pads shorter
        audio with silence.
    overwrite : bool
        Replace an existing ``path``.
    seed : int
        Texture seed of the head.
    crf : int
        x264 constant rate factor (0 lossless … 51 worst; 18 is visually lossless).
    style : "tracking" or "stimulus"
        ``"stimulus"`` for clips a viewer judges (the A-B test): plain shaded skin, the head
        framed larger, the jaw opening with ``audio``'s intensity, seeded blinks (``seed``);
        see :class:`analysis.render.HeadRenderer`. Default: the tracking head, unchanged.
    max_s : float, optional, seconds
        Render only the first ``max_s`` seconds (motions and speech, module docstring); the
        video then has ``min(n_frames, round(max_s · fps))`` frames. Default ``None``: all.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    RenderError
        Bad angles (NaN, wrong shape), length mismatches, an existing or unwritable output,
        unreadable audio, a missing ffmpeg — each naming the file or parameter and the fix.
    """
    a = check_angles(angles)
    if not np.isfinite(fps) or fps <= 0:
        raise RenderError(f"fps must be a positive frame rate, got {fps!r}")
    if pad not in (None, "hold"):
        raise RenderError(f"pad must be None or 'hold', got {pad!r}")
    if style not in STYLES:
        raise RenderError(f"style must be one of {STYLES}, got {style!r}")
    if max_s is not None and not (np.isfinite(max_s) and max_s * fps >= 1):
        raise RenderError(f"max_s={max_s!r}: give the seconds to render (at least one frame, "
                          f"{1 / fps:.3g} s), or None for the whole motion")
    path = Path(path).expanduser()
    _check_output(path, overwrite)
    motions = [a]
    if side_by_side is not None:
        b = check_angles(side_by_side, "side_by_side")
        if abs(b.shape[0] - a.shape[0]) > 1 and pad != "hold":
            raise RenderError(f"side_by_side has {b.shape[0]} frames but angles has {a.shape[0]}: "
                              "two motions of one speech must be equally long (within one frame); "
                              "trim them, or pass pad='hold' to hold the shorter one's last pose")
        motions.append(b)
    n = max(m.shape[0] for m in motions)
    exe = ffmpeg_exe()
    adur = None
    if audio is not None:
        audio = Path(audio).expanduser()
        adur = audio_duration(audio)
        n_audio = int(round(adur * fps))
        if abs(adur - n / fps) > 1.0 / fps + 1e-9:
            if pad != "hold":
                raise RenderError(
                    f"audio {audio} lasts {adur:.3f} s but the motion has {n} frames = "
                    f"{n / fps:.3f} s at {fps:g} fps (more than one frame apart): pass the "
                    "matching speech, trim one of them, or pass pad='hold' to hold the last pose "
                    "/ pad the audio with silence")
            n = max(n, n_audio)
    if max_s is not None:
        n = min(n, int(round(max_s * fps)))
    motions = [_hold(m, n) for m in motions]
    if labels is None:
        labels = ("A", "B") if len(motions) == 2 else ()
    elif isinstance(labels, str):
        labels = (labels,)
    labels = tuple(labels)
    if labels and len(labels) != len(motions):
        raise RenderError(f"labels must give one caption per panel ({len(motions)}), got {labels!r}")

    mouth, eyes = np.zeros(n), np.zeros(n, dtype=bool)
    if style == "stimulus":
        if audio is not None:
            x, sr = read_audio_mono(audio)
            mouth = mouth_opening(x, sr, n, fps)
        eyes = blinks(n, fps, seed=seed)
    renderers = [HeadRenderer(size, camera, seed=seed, style=style) for _ in motions]
    try:
        w, h = renderers[0].camera.size
        W, H = w * len(motions), h
        W2, H2 = W + W % 2, H + H % 2
        rate = Fraction(fps).limit_denominator(1001)
        cmd = [exe, "-hide_banner", "-loglevel", "error", "-y",
               "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{W2}x{H2}",
               "-r", f"{rate.numerator}/{rate.denominator}", "-i", "-"]
        if audio is not None:
            cmd += ["-i", str(audio), "-map", "0:v:0", "-map", "1:a:0",
                    "-c:a", "aac", "-b:a", "128k", "-af", "apad"]
        cmd += ["-c:v", "libx264", "-preset", "veryfast", "-crf", str(int(crf)),
                "-pix_fmt", "yuv420p", "-movflags", "+faststart",
                "-t", f"{n / float(rate):.6f}"]
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".partial.mp4", dir=path.parent)
        os.close(fd)
        tmp = Path(tmp)
        errf = tempfile.TemporaryFile()
        ok = False
        proc = None
        try:
            proc = subprocess.Popen(cmd + [str(tmp)], stdin=subprocess.PIPE, stderr=errf)
            frame = np.empty((H2, W2, 3), dtype=np.uint8)
            try:
                for k in range(n):
                    for i, (r, m) in enumerate(zip(renderers, motions)):
                        panel = r.render(m[k], mouth=float(mouth[k]), eyes_closed=bool(eyes[k]))
                        if labels:
                            label_frame(panel, labels[i])
                        frame[:H, i * w:(i + 1) * w] = panel
                    if W2 > W:
                        frame[:H, W:] = frame[:H, W - 1:W]
                    if H2 > H:
                        frame[H:] = frame[H - 1:H]
                    proc.stdin.write(frame.tobytes())
                proc.stdin.close()
            except BrokenPipeError:
                pass
            rc = proc.wait()
            if rc != 0:
                errf.seek(0)
                msg = errf.read().decode(errors="replace").strip()[-800:]
                raise RenderError(f"ffmpeg failed writing {path} (exit {rc}): {msg}")
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)  # mkstemp made it private
            if overwrite:
                os.replace(tmp, path)
            else:
                try:
                    os.link(tmp, path)
                except FileExistsError:
                    raise RenderError(f"{path} appeared while rendering; it was kept. Choose "
                                      "another path or pass overwrite=True") from None
                except OSError:  # file systems without hard links
                    if path.exists():
                        raise RenderError(f"{path} appeared while rendering; it was kept") from None
                    os.replace(tmp, path)
            ok = True
        finally:
            if proc is not None and proc.poll() is None:  # interrupted while rendering
                proc.kill()
                proc.wait()
            errf.close()
            if tmp.exists() and (not ok or tmp != path):
                tmp.unlink(missing_ok=True)
    finally:
        for r in renderers:
            r.close()
    return path


_STREAM_FPS = re.compile(r"Stream #\S+.*Video:.*?(\d+(?:\.\d+)?) fps")
_TIME = re.compile(r"time=(\d+):(\d+):(\d+(?:\.\d+)?)")
_FRAME = re.compile(r"frame=\s*(\d+)")
_SIZE = re.compile(r"Video:.*?, (\d{2,5})x(\d{2,5})")


def probe_video(path) -> dict:
    """What an mp4 holds, read with the bundled ffmpeg (decodes the streams).

    Returns
    -------
    dict
        ``n_frames`` (decoded video frames), ``fps`` (stream rate), ``width``, ``height``,
        ``has_audio``, ``audio_duration`` (s, decoded; None without audio).
    """
    path = Path(path)
    if not path.is_file():
        raise RenderError(f"video {path} does not exist")
    exe = ffmpeg_exe()
    v = subprocess.run([exe, "-hide_banner", "-i", str(path), "-map", "0:v:0", "-f", "null", "-"],
                       capture_output=True, text=True)
    if v.returncode != 0:
        raise RenderError(f"ffmpeg cannot read {path}: {v.stderr.strip()[-300:]}")
    frames = _FRAME.findall(v.stderr)
    fps = _STREAM_FPS.search(v.stderr)
    size = _SIZE.search(v.stderr)
    has_audio = "Audio:" in v.stderr
    adur = None
    if has_audio:
        a = subprocess.run([exe, "-hide_banner", "-i", str(path), "-map", "0:a:0", "-f", "null",
                            "-"], capture_output=True, text=True)
        t = _TIME.findall(a.stderr)
        if t:
            h, m, s = t[-1]
            adur = int(h) * 3600 + int(m) * 60 + float(s)
    return {"n_frames": int(frames[-1]) if frames else 0,
            "fps": float(fps.group(1)) if fps else None,
            "width": int(size.group(1)) if size else None,
            "height": int(size.group(2)) if size else None,
            "has_audio": has_audio, "audio_duration": adur}
