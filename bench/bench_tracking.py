"""Speed and accuracy of stereo head tracking (issue 13, "Speed"): frames per second at 640×480.

Input: the demo speaker's smoke test recording (10 s, 300 frames) rendered from the demo's
rectified pair (:func:`analysis.demo.build_demo_stereo`, 640×480, baseline 0.08 m; built
into the data cache if missing), decoded once into memory, then tracked with
:func:`analysis.features.tracking.track_head` (defaults; Haar ellipse). Timed:

* ``arrays``: ``track_head`` on the decoded (T, H, W, 3) arrays — the tracker alone;
* ``video``: ``track_head`` on the two FFV1 video files — decoding included.

Frames per second = stereo frames / wall-clock time, median of ``--repeats`` runs (≥ 3) after
one warm-up. CPU time (all threads of the process) is reported beside it: OpenCV parallelises
SGBM internally, the rest is single-threaded. Accuracy against the rendered truth (relative to
the reference frame): MAE with 95 % moving-block bootstrap CIs, correlation, and the still-head
control (angles ≡ 0).

Run ``.venv/bin/python bench/bench_tracking.py``; ``--write-readme`` puts the table in
``bench/README.md`` under ``## Tracking``; ``--smoke`` times 60 frames once, to check the script.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _report import cpu_model, write_readme_section  # noqa: E402

from analysis.demo import SMOKE_DURATION_S, build_demo_stereo
from analysis.corpus.io import read_pose_csv
from analysis.corpus.manifest import load_manifest
from analysis.features.gesture import relative_to_reference
from analysis.features.tracking import StereoCalibration, track_head, tracking_accuracy

TARGET_FPS = 30.0
RECORDING = "story4"


def decode(path) -> np.ndarray:
    import cv2
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f[:, :, ::-1])
    cap.release()
    return np.stack(frames)


def timed(fn, repeats: int):
    fn()                                                     # warm-up
    wall, cpu, out = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu), wall, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--write-readme", action="store_true")
    args = ap.parse_args(argv)
    import cv2

    m = build_demo_stereo(0, SMOKE_DURATION_S, recordings=[RECORDING])
    rec = load_manifest(m)[RECORDING]
    calib = StereoCalibration.load(rec.pose_options["calibration"])
    left, right = decode(rec.pose_path), decode(rec.pose_options["right"])
    truth, _, _ = read_pose_csv(m.parent.parent.parent / "pose" / f"{RECORDING}.csv")
    n = 60 if args.smoke else len(left)
    repeats = 1 if args.smoke else max(3, args.repeats)
    left, right, truth = left[:n], right[:n], truth[:n]
    rows = []
    w_arr, c_arr, runs_arr, track = timed(
        lambda: track_head(left, right, calib, rng=np.random.default_rng(0)), repeats)
    rows.append(("arrays", w_arr, c_arr, runs_arr))
    if not args.smoke:
        w_vid, c_vid, runs_vid, _ = timed(
            lambda: track_head(rec.pose_path, rec.pose_options["right"], calib,
                               rng=np.random.default_rng(0)), repeats)
        rows.append(("video", w_vid, c_vid, runs_vid))
    acc = tracking_accuracy(track.angles, relative_to_reference(truth, 0),
                            rng=np.random.default_rng(1), n_boot=1000)
    h, w = left.shape[1:3]
    load = os.getloadavg()[0]
    lines = [
        "## Tracking",
        "",
        f"`bench/bench_tracking.py` (issue 13): `track_head` on the demo speaker's smoke test "
        f"recording ({n} stereo frames, {w}×{h}, rendered by `analysis.render`, baseline "
        f"{calib.baseline:g} m). Machine: {cpu_model()}, {os.cpu_count()} cores, shared by "
        f"several engineers and loaded during the runs; Python {platform.python_version()}, "
        f"OpenCV {cv2.__version__} ({cv2.getNumThreads()} threads). Median of {repeats} runs "
        f"after a warm-up; 1-min load average {load:.1f} at the end. Target ≥ "
        f"{TARGET_FPS:g} fps. CPU time per frame is the machine's cost of the tracker "
        f"(1000 / ms = fps an idle core would give); wall-clock fps counts other processes' "
        f"turns too.",
        "",
        "| input | fps (wall) | CPU s per frame | runs (s) |",
        "|---|---|---|---|",
    ]
    for name, wall, cpu, runs in rows:
        lines.append(f"| {name} | {n / wall:.1f} | {cpu / n * 1000:.1f} ms | "
                     f"{', '.join(f'{r:.2f}' for r in runs)} |")
    lines += ["", "Accuracy against the rendered truth (degrees; 95 % moving-block bootstrap CI, "
              "1 s blocks; control = still head, angles ≡ 0):", "",
              "| axis | MAE | MAE 95 % CI | corr | control MAE |", "|---|---|---|---|---|"]
    for axis, a in acc.items():
        lines.append(f"| {axis} | {a['mae']:.3f} | {a['mae_ci'][0]:.3f}–{a['mae_ci'][1]:.3f} | "
                     f"{a['corr']:.4f} | {a['control_mae']:.3f} |")
    lines += ["", f"Valid frames: {track.valid.mean():.3f}; reference points: "
              f"{track.n_reference_points}; median RANSAC inliers "
              f"{np.median(track.n_inliers):.0f}; median reprojection RMS "
              f"{np.nanmedian(track.reprojection_error):.2f} px.", ""]
    section = "\n".join(lines) + "\n"
    print(section)
    if args.write_readme and not args.smoke:
        write_readme_section("Tracking", section)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
