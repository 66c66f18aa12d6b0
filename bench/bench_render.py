"""Speed of the 3-D head renderer and of mp4 writing (issue 10, "Speed").

* ``render``: :class:`analysis.render.HeadRenderer` frames per second at 640×480 (front and
  three-quarter cameras), one Plotter reused, only the head's transform changes per frame —
  what :func:`render_frames` and :func:`to_video` do. Wall clock and process CPU time (Mesa's
  llvmpipe renders with threads, so CPU can exceed wall).
* ``mp4``: :func:`analysis.render.to_video` of a 10 s motion with a 10 s 16 kHz speech wav,
  rendering + H.264/AAC encoding together (ffmpeg runs as a child process beside the
  renderer), as frames per second of video written; and ``encode only``: pre-rendered frames
  piped through the same ffmpeg settings.

Median of ``--repeats`` runs after a warm-up. Target: ≥ 30 fps rendering on 2 cores (real
time: a 1-minute clip renders in < 1 minute).

Run ``.venv/bin/python bench/bench_render.py``; ``--write-readme`` puts the table in
``bench/README.md`` under ``## Render``; ``--smoke`` renders a few small frames to check the script.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import wave
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _report import cpu_model, write_readme_section  # noqa: E402

from analysis.render import HeadRenderer, to_video  # noqa: E402
from analysis.render.video import ffmpeg_exe  # noqa: E402

TARGET_FPS = 30.0
SEED = 20070415


def motion(n: int, rng: np.random.Generator) -> np.ndarray:
    """Nod/shake/tilt mixtures of a talking head (±20°), smooth."""
    t = np.arange(n) / 30.0
    a = np.zeros((n, 3))
    for j, amp in enumerate((12.0, 20.0, 8.0)):
        for _ in range(3):
            a[:, j] += amp / 3 * np.sin(2 * np.pi * rng.uniform(0.2, 1.5) * t + rng.uniform(0, 6.3))
    return a


def _cpu() -> float:
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def time_render(camera: str, size, angles) -> tuple[float, float, float]:
    t0 = time.perf_counter()
    with HeadRenderer(size, camera) as r:
        setup = time.perf_counter() - t0
        r.render(angles[0])
        w0, c0 = time.perf_counter(), _cpu()
        for p in angles:
            r.render(p)
        return setup, time.perf_counter() - w0, _cpu() - c0


def time_mp4(angles, size, wav: Path, out: Path) -> tuple[float, float]:
    w0, c0 = time.perf_counter(), _cpu()
    to_video(angles, out, audio=wav, size=size, overwrite=True)
    return time.perf_counter() - w0, _cpu() - c0


def time_encode(frames: np.ndarray, out: Path) -> float:
    n, h, w, _ = frames.shape
    cmd = [ffmpeg_exe(), "-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo",
           "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", "30", "-i", "-", "-c:v", "libx264",
           "-preset", "veryfast", "-crf", "18", "-pix_fmt", "yuv420p", str(out)]
    w0 = time.perf_counter()
    subprocess.run(cmd, input=frames.tobytes(), check=True)
    return time.perf_counter() - w0


def write_wav(path: Path, seconds: float, rng: np.random.Generator, sr: int = 16000) -> Path:
    x = rng.normal(0, 0.05, int(sr * seconds)) * np.sin(np.pi * np.arange(int(sr * seconds)) / sr) ** 2
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(sr)
        w.writeframes((x * 32767).astype(np.int16).tobytes())
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=10.0, help="clip length (s)")
    ap.add_argument("--write-readme", action="store_true")
    ap.add_argument("--smoke", action="store_true")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(SEED)
    size = (160, 120) if args.smoke else (640, 480)  # --smoke: the verdict is about 160×120
    n = 10 if args.smoke else int(round(args.seconds * 30))
    repeats = 1 if args.smoke else args.repeats
    angles = motion(n, rng)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        wav = write_wav(tmp / "speech.wav", n / 30, rng)
        for camera in ("front", "three_quarter"):
            time_render(camera, size, angles[:5])  # warm-up
            runs = [time_render(camera, size, angles) for _ in range(repeats)]
            setup = statistics.median(r[0] for r in runs)
            wall = statistics.median(r[1] for r in runs)
            cpu = statistics.median(r[2] for r in runs)
            rows.append((f"render, {camera}", n, n / wall, n / cpu, f"set-up {setup:.2f} s"))
        runs = [time_mp4(angles, size, wav, tmp / "m.mp4") for _ in range(repeats)]
        wall = statistics.median(r[0] for r in runs)
        cpu = statistics.median(r[1] for r in runs)
        rows.append(("to_video (render + H.264/AAC), front", n, n / wall, n / cpu,
                     f"{(tmp / 'm.mp4').stat().st_size / 1e6:.2f} MB for {n / 30:.0f} s"))
        with HeadRenderer(size, "front") as r:
            frames = np.stack([r.render(p) for p in angles])
        enc = statistics.median(time_encode(frames, tmp / "e.mp4") for _ in range(repeats))
        rows.append(("encode only (pre-rendered frames → libx264)", n, n / enc, float("nan"), ""))
    load = os.getloadavg()[0]
    head = (f"`bench/bench_render.py` (issue 10, \"Speed\"): {size[0]}×{size[1]} frames of the "
            f"procedural head, {n} frames ({n / 30:.0f} s at 30 fps) of a smooth nod/shake/tilt "
            f"motion, median of {repeats} runs after a warm-up. fps = frames / time; CPU fps "
            "counts all threads (llvmpipe) and the ffmpeg child. Machine: "
            f"{platform.machine()}, {os.cpu_count()} CPUs ({cpu_model()}), Python "
            f"{platform.python_version()}, Mesa llvmpipe via EGL; 1-min load average {load:.1f} "
            "at the end (a shared machine: other engineers' jobs ran beside it).\n"
            f"Command: `.venv/bin/python bench/bench_render.py --repeats {repeats}"
            f"{' --smoke' if args.smoke else ''} --write-readme`\n")
    table = ["| what | frames | fps (wall) | fps (CPU) | note |", "|---|---|---|---|---|"]
    for what, nn, fw, fc, note in rows:
        table.append(f"| {what} | {nn} | {fw:.1f} | {'' if np.isnan(fc) else f'{fc:.1f}'} | {note} |")
    ok, ok_cpu = rows[0][2] >= TARGET_FPS, rows[0][3] >= TARGET_FPS
    verdict = (f"\nTarget ≥ {TARGET_FPS:.0f} fps rendering at 640×480 (front): wall clock "
               f"{'met' if ok else 'not met'} ({rows[0][2]:.1f} fps at load {load:.1f}); CPU time "
               f"{'met' if ok_cpu else 'not met'} ({rows[0][3]:.1f} frames per CPU-second, all "
               "threads together; on an otherwise idle machine the wall-clock rate should be at "
               "least this, since a frame is CPU work that llvmpipe spreads over both cores — "
               "inferred, not measured: the box was never idle).\n")
    section = "## Render\n\n" + head + "\n" + "\n".join(table) + "\n" + verdict
    print(section)
    if args.write_readme and not args.smoke:
        write_readme_section("Render", section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
