"""Stimuli of the A-B test: one video per (segment, system), the 3-D head with the speech.

Each stimulus is the segment's frames of a system's Euler angles (original = the test recording's
own angles) rendered by :func:`analysis.render.to_video` with the segment's samples of the speech
muxed in. A stimulus is rendered once and shared by every subject (and both sides of an
identical pair). Nothing a subject receives names a system or a segment:

* **file names** are neutral numbers (``page/stimuli/017.mp4``) in a random order drawn from the
  build's seed (:func:`stimulus_names`) — no hash of a guessable salt (the run's name and seed
  once made ``sha256`` names a subject could recompute), no order that follows the systems; the
  mapping is ``key/stimuli_key.csv``, an experimenter's file like ``key/answer_key.csv``;
* **mp4 metadata**: the writer's output is remuxed (stream copy, no re-encode) with the bundled
  ffmpeg, dropping every global, stream and chapter tag (``-map_metadata -1``) and the muxer's
  encoder tag (``-fflags +bitexact``), so the clip carries no title, comment or file name a
  writer may have put there; the temporary file the writer wrote is named neutrally too.

Choices: the video and audio of a segment are cut on the 30 fps grid — frames
``[round(start·fps), round(stop·fps))`` and samples ``[round(f0·sr/fps), round(f1·sr/fps))`` —
so picture and sound have the same length to the sample; a system whose motion ends before a
segment does (the synthesised motion has ``floor(duration·fps)`` frames, the pose file may differ by
a frame) is refused if it lacks more than one frame, and otherwise the segment is shortened to the
frames every system has.
"""

from __future__ import annotations

import csv
import inspect
import subprocess
import tempfile
import wave
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from analysis.core.errors import ABTestError, RunError
from analysis.abtest.protocol import Segment
from analysis.render import to_video

__all__ = ["stimulus_names", "strip_metadata", "segment_clip", "render_stimuli",
           "default_writer"]


def stimulus_names(needed: Iterable[tuple[str, str]], seed: int = 0) -> dict[tuple[str, str], str]:
    """Neutral file names ``001.mp4`` … for every (segment, system), numbered in a random order.

    The order is a permutation drawn from ``default_rng(SeedSequence(seed, spawn_key=(1,)))`` —
    a stream of its own, apart from the sheets' ``default_rng([seed, k])`` — of the sorted
    (segment, system) pairs, so a name says nothing about either. Same seed → same names.
    """
    todo = sorted(set(needed))
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(1,)))
    width = max(3, len(str(len(todo))))
    return {item: f"{int(k) + 1:0{width}d}.mp4"
            for item, k in zip(todo, rng.permutation(len(todo)))}


def strip_metadata(src: str | Path, dst: str | Path) -> Path:
    """Copy the mp4 ``src`` to ``dst`` without any metadata (stream copy, bundled ffmpeg).

    Drops global, per-stream and chapter tags and the muxer's encoder tag; the pictures and
    the sound are the same bytes. ``dst`` must not exist.
    """
    import imageio_ffmpeg  # the ffmpeg binary bundled with the PyPI wheel (a package dependency)

    dst = Path(dst)
    if dst.exists():
        raise ABTestError(f"{dst} exists: stimuli are never overwritten")
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-nostdin", "-v", "error", "-i", str(src),
           "-map", "0", "-c", "copy", "-map_metadata", "-1", "-map_metadata:s", "-1",
           "-map_chapters", "-1", "-fflags", "+bitexact", "-flags:v", "+bitexact",
           "-flags:a", "+bitexact", "-f", "mp4", str(dst)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0 or not dst.is_file():
        dst.unlink(missing_ok=True)
        raise RunError(f"ffmpeg could not copy {src} without its metadata: {r.stderr.strip()}")
    return dst


def default_writer() -> Callable:
    """The video writer used when none is given: :func:`analysis.render.to_video`."""
    return to_video


def segment_clip(segment: Segment, angles: np.ndarray, audio: np.ndarray, sr: int,
                 fps: float = 30.0, system: str = "") -> tuple[np.ndarray, np.ndarray]:
    """The segment's angles ``(n, 3)`` and its audio samples ``(n · sr / fps,)``."""
    f0, f1 = segment.frames(fps)
    angles = np.asarray(angles, dtype=np.float64)
    if angles.shape[0] < f1 - 1:
        raise ABTestError(f"segment {segment.id} ({segment.recording}, {segment.start_s:.2f}–"
                          f"{segment.stop_s:.2f} s) needs frames {f0}–{f1 - 1} but the {system} "
                          f"motion has {angles.shape[0]} frames: re-run notebook 04, or use "
                          "shorter segments")
    f1 = min(f1, angles.shape[0])
    s0, s1 = int(round(f0 * sr / fps)), int(round(f1 * sr / fps))
    if s1 > audio.shape[0] + int(np.ceil(sr / fps)):
        raise ABTestError(f"segment {segment.id} ends at {s1 / sr:.2f} s, past the end of the "
                          f"audio of {segment.recording} ({audio.shape[0] / sr:.2f} s)")
    clip = np.zeros(s1 - s0, dtype=np.float64)
    got = audio[s0:s1]
    clip[:got.shape[0]] = got
    return angles[f0:f1], clip


def _write_wav(path: Path, x: np.ndarray, sr: int) -> Path:
    pcm = np.clip(np.round(np.asarray(x) * 32767.0), -32768, 32767).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(int(sr))
        w.writeframes(pcm.tobytes())
    return path


def render_stimuli(needed: Iterable[tuple[str, str]], segments: Sequence[Segment],
                   angles: Mapping[str, Mapping[str, np.ndarray]],
                   audio: Mapping[str, tuple[np.ndarray, int]], out_dir: str | Path, *,
                   names: Mapping[tuple[str, str], str] | None = None, seed: int = 0,
                   fps: float = 30.0, writer: Callable | None = None,
                   writer_kwargs: Mapping | None = None, progress: bool = False,
                   relative_to: str | Path | None = None) -> list[dict]:
    """Render every needed (segment, system) once into ``out_dir``.

    Parameters
    ----------
    needed : iterable of (segment id, system)
    segments : sequence of Segment
    angles : {system: {recording: ndarray (n_frames, 3), degrees}}
    audio : {recording: (samples float ±1, sr)}
    out_dir : path
        ``stimuli/``; an existing file is never replaced.
    names : {(segment id, system): file name}, optional
        Default :func:`stimulus_names` of ``needed`` with ``seed``.
    writer : callable, optional
        ``writer(angles, path, audio=wav_path, fps=fps, **writer_kwargs)``; default
        :func:`analysis.render.to_video`. Extra ``writer_kwargs`` (e.g. ``size``) are passed only
        when the writer accepts them; ``style="stimulus"`` (the head a subject should judge:
        plain skin, framed larger, speaking and blinking) is passed unless they set ``style``.
        Its file is then copied without metadata (:func:`strip_metadata`).
    relative_to : path, optional
        The ``file`` column is relative to this folder (the A-B test folder); default
        ``stimuli/<name>``.

    Returns
    -------
    list of dict
        ``{"file", "segment", "system", "recording", "start_s", "stop_s", "n_frames"}``.
    """
    writer = writer or default_writer()
    kwargs = {"style": "stimulus", **dict(writer_kwargs or {})}  # plain skin, speaking, blinking head
    try:
        accepted = inspect.signature(writer).parameters
        if not any(p.kind is p.VAR_KEYWORD for p in accepted.values()):
            kwargs = {k: v for k, v in kwargs.items() if k in accepted}
    except (TypeError, ValueError):  # pragma: no cover - builtins
        pass
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    by_id = {s.id: s for s in segments}
    rows = []
    todo = sorted(set(needed))
    names = dict(names) if names is not None else stimulus_names(todo, seed)
    with tempfile.TemporaryDirectory(prefix="abtest-") as tmp:
        for k, (sid, system) in enumerate(todo):
            seg = by_id[sid]
            if system not in angles or seg.recording not in angles[system]:
                raise ABTestError(f"no {system} motion for recording {seg.recording}")
            x, sr = audio[seg.recording]
            clip_angles, clip_audio = segment_clip(seg, angles[system][seg.recording], x, sr, fps,
                                                   system)
            name = names[(sid, system)]
            target = out_dir / name
            if target.exists():
                raise ABTestError(f"{target} exists: stimuli are never overwritten")
            wav = _write_wav(Path(tmp) / "speech.wav", clip_audio, sr)
            raw = Path(tmp) / f"clip{k}.mp4"
            if progress:
                print(f"[{k + 1}/{len(todo)}] {sid} {system} → {name}", flush=True)
            writer(clip_angles, raw, audio=wav, fps=fps, **kwargs)
            if not raw.is_file():
                raise RunError(f"the video writer returned without writing {raw}")
            strip_metadata(raw, target)
            raw.unlink()
            wav.unlink()
            rel = (target.relative_to(relative_to).as_posix() if relative_to is not None
                   else f"{out_dir.name}/{name}")
            rows.append({"file": rel, "segment": sid, "system": system,
                         "recording": seg.recording, "start_s": seg.start_s,
                         "stop_s": seg.start_s + clip_angles.shape[0] / fps,
                         "n_frames": int(clip_angles.shape[0])})
    return rows


def write_stimuli_key(path: str | Path, rows: Sequence[dict]) -> Path:
    """``stimuli_key.csv``: which file shows which (segment, system). An operator file."""
    path = Path(path)
    cols = ("file", "segment", "system", "recording", "start_s", "stop_s", "n_frames")
    with path.open("x", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{r[k]:.4f}" if isinstance(r[k], float) else r[k]) for k in cols})
    return path
