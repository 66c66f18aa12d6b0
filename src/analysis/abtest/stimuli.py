"""Stimuli of the A-B test: one video per (segment, system), the 3-D head with the speech.

Each stimulus is the segment's frames of a system's Euler angles (original = the test recording's
own angles) rendered by :func:`analysis.render.to_video` with the segment's samples of the speech
muxed in. A stimulus is rendered once and shared by every subject (and both sides of an
identical pair). File names are opaque (``stimuli/<12 hex>.mp4``, a hash of the build's salt,
segment and system) so that the page never tells a subject which system a clip shows; the mapping
is ``stimuli_key.csv``, an operator file like ``answer_key.csv``.

Choices: the video and audio of a segment are cut on the 30 fps grid — frames
``[round(start·fps), round(stop·fps))`` and samples ``[round(f0·sr/fps), round(f1·sr/fps))`` —
so picture and sound have the same length to the sample; a system whose motion ends before a
segment does (the synthesised motion has ``floor(duration·fps)`` frames, the pose file may differ by
a frame) is refused if it lacks more than one frame, and otherwise the segment is shortened to the
frames every system has.
"""

from __future__ import annotations

import csv
import hashlib
import inspect
import tempfile
import wave
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from analysis.core.errors import ABTestError, RunError
from analysis.abtest.protocol import Segment
from analysis.render import to_video

__all__ = ["stimulus_name", "segment_clip", "render_stimuli", "default_writer"]


def stimulus_name(salt: str, segment: str, system: str) -> str:
    """Opaque, stable file name of a stimulus: ``<12 hex>.mp4``."""
    h = hashlib.sha256(f"{salt}\0{segment}\0{system}".encode()).hexdigest()[:12]
    return f"{h}.mp4"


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
                   salt: str, fps: float = 30.0, writer: Callable | None = None,
                   writer_kwargs: Mapping | None = None, progress: bool = False) -> list[dict]:
    """Render every needed (segment, system) once into ``out_dir``.

    Parameters
    ----------
    needed : iterable of (segment id, system)
    segments : sequence of Segment
    angles : {system: {recording: ndarray (n_frames, 3), degrees}}
    audio : {recording: (samples float ±1, sr)}
    out_dir : path
        ``stimuli/``; an existing file is never replaced.
    salt : str
        Makes the file names opaque (:func:`stimulus_name`).
    writer : callable, optional
        ``writer(angles, path, audio=wav_path, fps=fps, **writer_kwargs)``; default
        :func:`analysis.render.to_video`. Extra ``writer_kwargs`` (e.g. ``size``) are passed only
        when the writer accepts them; ``style="stimulus"`` (the head a subject should judge:
        plain skin, framed larger, speaking and blinking) is passed unless they set ``style``.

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
    with tempfile.TemporaryDirectory(prefix="abtest-audio-") as tmp:
        for k, (sid, system) in enumerate(todo):
            seg = by_id[sid]
            if system not in angles or seg.recording not in angles[system]:
                raise ABTestError(f"no {system} motion for recording {seg.recording}")
            x, sr = audio[seg.recording]
            clip_angles, clip_audio = segment_clip(seg, angles[system][seg.recording], x, sr, fps,
                                                   system)
            name = stimulus_name(salt, sid, system)
            target = out_dir / name
            if target.exists():
                raise ABTestError(f"{target} exists: stimuli are never overwritten")
            wav = _write_wav(Path(tmp) / f"{sid}.wav", clip_audio, sr)
            if progress:
                print(f"[{k + 1}/{len(todo)}] {sid} {system} → {name}", flush=True)
            writer(clip_angles, target, audio=wav, fps=fps, **kwargs)
            if not target.is_file():
                raise RunError(f"the video writer returned without writing {target}")
            rows.append({"file": f"{out_dir.name}/{name}", "segment": sid, "system": system,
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
