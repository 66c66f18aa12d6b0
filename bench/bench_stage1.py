"""Where a paper-scale Stage-I fit spends its time (issue 23): Λ_g (5 × 10) and Λ_p (5 × 5), full
covariance, fitted as ``bench/bench_pipeline.py`` fits them (demo corpus 4 × 7 min, seed 0, the
three training recordings).

    python bench/bench_stage1.py [--repeats 3] [--minutes 7] [--write-readme]

Per model, the median over the repeats of the fit's CPU seconds (all threads) and wall seconds,
then the split of one fit (the last repeat): the restarts' EM, the move candidates' generation
(:func:`analysis.hmm.moves.move_candidates`), the candidates' short runs (their first E-step
included) and the winners' runs to the end, each as CPU seconds and EM iterations, with the
rounds, candidates and winners counted. The split times the package's own functions by wrapping
them (``analysis.hmm.restarts.refine``, ``analysis.hmm.moves.move_candidates``, ``EM.run``,
``EM.start``), so the script runs unchanged on an older checkout (``PYTHONPATH=<checkout>/src``)
for a before/after comparison. CPU seconds are the steadier figure on a shared box.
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import cpu_model, scratch_dir, write_readme_section  # noqa: E402

if "ANALYSIS_DATA_DIR" not in os.environ:  # the demo corpus in a folder removed at exit
    os.environ["ANALYSIS_DATA_DIR"] = str(scratch_dir("bench_stage1_"))

import analysis  # noqa: E402
import analysis.hmm.moves as moves_mod  # noqa: E402
import analysis.hmm.restarts as restarts_mod  # noqa: E402
from analysis import models  # noqa: E402
from analysis.corpus.manifest import load_manifest  # noqa: E402
from analysis.demo import build_demo_corpus  # noqa: E402
from analysis.features.prosody import extract_prosody_many  # noqa: E402
from analysis.hmm.em import EM  # noqa: E402

CLOCK = time.process_time
#: accumulated (CPU seconds, EM iterations, calls) per phase of the fit being timed
PHASES: dict[str, list] = {}
_STATE = {"in_refine": False, "max_iter": None}


def _add(phase, seconds, iters=0):
    acc = PHASES.setdefault(phase, [0.0, 0, 0])
    acc[0] += seconds
    acc[1] += iters
    acc[2] += 1


def _instrument():
    """Wrap the functions whose time is split (once per process)."""
    refine, cands, run, start = restarts_mod.refine, moves_mod.move_candidates, EM.run, EM.start

    def timed_refine(*a, **k):
        _STATE.update(in_refine=True, max_iter=k["max_iter"])
        t0 = CLOCK()
        try:
            return refine(*a, **k)
        finally:
            _add("moves (all)", CLOCK() - t0)
            _STATE["in_refine"] = False

    def timed_cands(*a, **k):
        t0 = CLOCK()
        out = cands(*a, **k)
        _add("candidate generation", CLOCK() - t0)
        PHASES.setdefault("candidates per round", []).append(len(out))
        return out

    def timed_run(self, r, data, bounds, rng, until):
        n0, t0 = len(r["monitor"]), CLOCK()
        out = run(self, r, data, bounds, rng, until)
        if not _STATE["in_refine"]:
            phase = "restarts' EM"
        else:
            phase = "winners' runs to the end" if until == _STATE["max_iter"] else "candidates' short runs"
        _add(phase, CLOCK() - t0, len(out["monitor"]) - n0)
        return out

    def timed_start(self, *a):
        t0 = CLOCK()
        out = start(self, *a)
        _add("restarts' EM" if not _STATE["in_refine"] else "candidates' short runs", CLOCK() - t0)
        return out

    restarts_mod.refine, moves_mod.move_candidates, EM.run, EM.start = timed_refine, timed_cands, timed_run, timed_start


def _split_rows(name, model, n_frames):
    P = PHASES
    rows = []
    for phase in ("restarts' EM", "candidate generation", "candidates' short runs", "winners' runs to the end"):
        sec, its, _ = P.get(phase, [0.0, 0, 0])
        rows.append(f"| {name} | {phase} | {sec:.2f} | {its if phase != 'candidate generation' else ''} |")
    per_round = P.get("candidates per round", [])
    tried = len(getattr(model, "moves_", []))
    won = sum(bool(m.get("accepted")) for m in getattr(model, "moves_", []))
    screened = sum(m.get("screened", 8) >= 8 for m in getattr(model, "moves_", []))
    extra = (f"{name}: {len(per_round)} rounds (candidates per round {per_round}), {tried} candidates run, "
             f"{screened} of them screened in full, {won} accepted "
             f"({', '.join(m['move'] for m in model.moves_ if m.get('accepted')) or '-'}); restarts "
             f"{[r['n_iter'] for r in model.restarts_]} iterations; final LL {model.monitor_[-1]:.1f} "
             f"({model.monitor_[-1] / n_frames:.4f} nats/frame)")
    return rows, extra


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--minutes", type=float, default=7.0, help="minutes per demo recording")
    ap.add_argument("--write-readme", action="store_true", help="write the section to bench/README.md")
    args = ap.parse_args(argv)
    corpus = load_manifest(build_demo_corpus(seed=0, duration_s=60.0 * args.minutes))
    recs = list(corpus.recordings)
    pf = dict(zip([r.id for r in recs], extract_prosody_many(
        [r.audio_path for r in recs], [np.random.default_rng([0, i]) for i in range(len(recs))])))
    ang = [r.load_pose()[0] for r in corpus.train]
    pros = [pf[r.id].features for r in corpus.train]
    fps = models.gesture_rate(corpus.train + corpus.test)
    models.train_gesture_model(ang, fps=fps, random_state=0, max_iter=2)  # numba's first use
    _instrument()
    fits = {"Λ_g (5×10, full)": (lambda: models.train_gesture_model(ang, fps=fps, random_state=0),
                                 sum(len(a) for a in ang)),
            "Λ_p (5×5, full)": (lambda: models.train_prosody_model(pros, random_state=0),
                                sum(len(p) for p in pros))}
    times = {k: [] for k in fits}
    loads = []
    split, extras = [], []
    for rep in range(args.repeats):
        for name, (fit, n_frames) in fits.items():
            PHASES.clear()
            loads.append(os.getloadavg()[0])
            c0, w0 = CLOCK(), time.perf_counter()
            model = fit()
            times[name].append((CLOCK() - c0, time.perf_counter() - w0))
            print(f"  {name} repeat {rep}: CPU {times[name][-1][0]:.2f} s, wall {times[name][-1][1]:.2f} s", flush=True)
            if rep == args.repeats - 1:
                rows, extra = _split_rows(name, model, n_frames)
                split += rows
                extras.append(extra)
    head = ["| fit | CPU (s), median | wall (s), median |", "|---|---|---|"]
    head += [f"| {k} | {statistics.median(t[0] for t in v):.2f} | {statistics.median(t[1] for t in v):.2f} |"
             for k, v in times.items()]
    tab = ["| fit | phase (last repeat) | CPU (s) | EM iterations |", "|---|---|---|---|"] + split
    section = "\n".join([
        "## Stage-I fit time split", "",
        "`bench/bench_stage1.py` (issue 23): the paper-scale Λ_g and Λ_p fits of `bench/bench_pipeline.py` "
        f"(demo corpus 4 × {args.minutes:g} min, seed 0), median of {args.repeats} repeats, then where one fit's "
        "CPU time goes.", "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs ({cpu_model()}), Python {platform.python_version()}; "
        f"load average (1 min) at the fits' starts {min(loads):.1f}–{max(loads):.1f}; package `{Path(analysis.__file__).parent}`.",
        f"Command: `python bench/bench_stage1.py {' '.join(argv if argv is not None else sys.argv[1:])}`", "",
        *head, "", *tab, "", *[f"- {e}" for e in extras], ""])
    print("\n" + section)
    if args.write_readme:
        write_readme_section("Stage-I fit time split", section)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
