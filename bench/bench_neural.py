"""Issue 24's speed target for the neural baseline: training ``neural`` at paper scale (demo
speaker, 3 × 7 min of training speech, as §5) in < 60 s on 2 cores.

    python bench/bench_neural.py [--minutes 7] [--repeats 1] [--threads 1]

Builds the paper-scale demo corpus in a temporary data directory, extracts f^p (not timed),
then times :func:`analysis.models.neural.train_neural` at its defaults (wall and CPU seconds,
epochs run, best epoch) and one prediction of a 7-min test recording. The share of the whole
analysis is in ``bench_pipeline.py``'s ``neural:`` rows (the same training beside every other
step). Prints a markdown table; the machine and its load are noted.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from analysis.corpus.manifest import load_manifest
from analysis.demo import build_demo_corpus
from analysis.features.gesture import gesture_features
from analysis.features.prosody import extract_prosody, to_gesture_rate
from analysis.models.neural import train_neural

sys.path.insert(0, str(Path(__file__).parent))
from _report import cpu_model, scratch_dir  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=7.0)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    tmp = scratch_dir("bench_neural_")
    os.environ["ANALYSIS_DATA_DIR"] = str(tmp / "data")
    corpus = load_manifest(build_demo_corpus(seed=0, duration_s=60.0 * args.minutes))
    recs = corpus.train + corpus.test
    pf = {r.id: extract_prosody(r.audio_path, rng=np.random.default_rng([0, i]))
          for i, r in enumerate(recs)}
    ang = {r.id: r.load_pose()[0] for r in recs}
    p30 = {k: to_gesture_rate(pf[k].features, n_frames=ang[k].shape[0], kind="features")
           for k in ang}
    train = [r.id for r in corpus.train]
    rows = []
    for k in range(args.repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        net = train_neural([p30[i] for i in train], [gesture_features(ang[i]) for i in train],
                           random_state=k, n_threads=args.threads)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        t0 = time.perf_counter()
        net.predict(p30[corpus.test[0].id])
        rows.append((k, wall, cpu, net.history_["epochs"], net.history_["best_epoch"],
                     time.perf_counter() - t0))
    n_frames = sum(ang[i].shape[0] for i in train)
    load = os.getloadavg()[0]
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs ({cpu_model()}), Python "
          f"{platform.python_version()}, torch threads {args.threads}, 1-min load average "
          f"{load:.1f} at the end; training frames {n_frames} ({args.minutes:g} min × "
          f"{len(train)})\n")
    print("| seed | training wall (s) | training CPU (s) | epochs (best) | predict 1 recording (s) |")
    print("|---|---|---|---|---|")
    for k, wall, cpu, ep, best, pred in rows:
        print(f"| {k} | {wall:.1f} | {cpu:.1f} | {ep} ({best}) | {pred:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
