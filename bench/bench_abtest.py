"""Cost of the A-B test's steps at the paper's size (issue 12): protocol, analysis, one stimulus.

* ``segments``: :func:`analysis.abtest.protocol.segments_from_utterances` on a 7-min story with a
  pause every 2–5 s (≈ 120 utterances): the least-squares cut and the choice of 15 segments;
* ``sheets``: :func:`analysis.abtest.protocol.make_answer_key` for 15 subjects (450 pairs);
* ``analysis``: :func:`analysis.abtest.table2.analyse` of 15 subjects' answers (simulated),
  10 000 bootstrap resamples, pooled and per subject;
* ``stimulus``: one 12-s stimulus (360 frames, 640×480, speech muxed in) through
  :func:`analysis.abtest.stimuli.render_stimuli` with :func:`analysis.render.to_video` — a full
  test renders up to 15 × 3 of them once.

Median of ``--repeats`` runs (stimulus: ``--stimulus-repeats``). ``--write-readme`` puts the
table in ``bench/README.md`` under ``## A-B test``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _report import cpu_model, write_readme_section  # noqa: E402

from analysis.abtest.table2 import analyse  # noqa: E402
from analysis.abtest.protocol import Segment, make_answer_key, segments_from_utterances  # noqa: E402
from analysis.abtest.simulate import simulate_panel  # noqa: E402
from analysis.abtest.stimuli import render_stimuli  # noqa: E402


def _story(rng) -> np.ndarray:
    t, utt = 0.0, []
    while t < 420.0:
        d = rng.uniform(1.5, 4.5)
        utt.append((t, min(t + d, 420.0)))
        t += d + rng.uniform(0.25, 0.8)
    return np.array(utt)


def _time(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--stimulus-repeats", type=int, default=3)
    ap.add_argument("--no-stimulus", action="store_true", help="skip the rendering step")
    ap.add_argument("--write-readme", action="store_true")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    utt = _story(rng)
    segs = segments_from_utterances([("story", utt, 420.0)])
    key = make_answer_key(15, [s.id for s in segs], seed=0)
    answers = simulate_panel(key, np.random.default_rng(1))
    rows = {
        "segments (7-min story → 15 × 12 s)": _time(
            lambda: segments_from_utterances([("story", utt, 420.0)]), args.repeats),
        "sheets (15 subjects × 30 pairs)": _time(
            lambda: make_answer_key(15, [s.id for s in segs], seed=0), args.repeats),
        "analysis (15 subjects, 10 000 resamples)": _time(
            lambda: analyse(answers, key, n_boot=10_000), args.repeats),
    }
    if not args.no_stimulus:
        seg = Segment("seg01", "story", 0.0, 12.0)
        angles = {"original": {"story": 10 * np.sin(np.linspace(0, 12, 360))[:, None]
                               * np.array([[1.0, 0.6, 0.3]])}}
        t = np.arange(12 * 16000) / 16000
        audio = {"story": (0.3 * np.sin(2 * np.pi * 150 * t), 16000)}

        def one():
            with tempfile.TemporaryDirectory() as d:
                render_stimuli([("seg01", "original")], [seg], angles, audio, Path(d) / "stimuli",
                               seed=0, writer_kwargs={"size": (640, 480)})
        rows["stimulus (12 s, 640×480, with speech)"] = _time(one, args.stimulus_repeats)
    load = os.getloadavg()[0]
    lines = ["## A-B test", "",
             "`bench/bench_abtest.py` (issue 12): the A-B test's steps at the paper's size "
             "(15 subjects, 15 segments of ≈ 12 s, 30 pairs each). "
             f"Machine: {platform.machine()}, {os.cpu_count()} CPUs ({cpu_model()}), Python "
             f"{platform.python_version()}; a shared, loaded box: load average ≈ {load:.1f} "
             "at the end of the run.", "",
             "| what | median (s) | runs (s) |", "|---|---|---|"]
    for name, ts in rows.items():
        lines.append(f"| {name} | {statistics.median(ts):.3f} | "
                     + ", ".join(f"{x:.3f}" for x in ts) + " |")
    section = "\n".join(lines) + "\n"
    print(section)
    if args.write_readme:
        write_readme_section("A-B test", section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
