"""Cost per EM iteration of the parallel HMMs as the recordings grow, split by function (issue 23).

    python bench/bench_estep.py [--minutes 7,14,28] [--rounds 3] [--threads 1] [--iters 6]
    python bench/bench_estep.py --per-estep [--models Λ_p] ...

Three recordings of each length (minutes per recording; ``7,14,28`` are the training recordings
of ``bench/bench_pipeline.py --scale 7,14,28``, i.e. 28, 56 and 112 minutes of speech), for the
three fits of the pipeline:

* Γ_gp: 6 × 4 states, two label streams of 5 symbols at 30 fps (sticky random labels: a
  label changes with probability 0.07 per frame, uniformly), warm-started from a 2-iteration fit;
* Λ_g: 5 × 10 states, 6-D features at 30 fps, drawn from the planted phase generator
  (:func:`analysis.hmm.planted.gesture_phase`) and warm-started from it;
* Λ_p: 5 × 5 states, 3-D features at 100 Hz (:func:`analysis.hmm.planted.prosody_phase`).

Each fit is a warm start (``fit(init="given")``) of ``--iters`` EM iterations that never
converge, without moves, on ``--threads`` E-step threads, under cProfile. The sizes and models
run in turn, ``--rounds`` times (7, 14, 28, 7, 14, 28, …), and every figure is the median over
the rounds: this box's speed drifts by ±20 % within minutes, and alternating spreads the drift
over every size. Printed per model: ms per EM iteration and the functions' own time (cProfile's
``tottime``, ms per iteration) at each size, with the ratio per doubling. cProfile sees the main
thread only: with ``--threads`` > 1 the passes run on the pool's threads and show as lock waits,
so the split is meaningful on one thread (the default); the per-iteration total on any.

``--per-estep`` times each E-step of the warm starts instead (no cProfile): row i is the i-th
E-step of a fit (0: the initial model's, in ``EM.start``; 1: the first of ``EM.run``), the median
over the rounds. It shows what the whole iteration averages away: an E-step that writes into an
array new to the fit costs more than one that writes over an earlier one where first writes to
new memory are dear (``_report.new_memory_ms_per_mb``; session 19).

The script uses only the package's public fitting API (and, with ``--per-estep``, the
``analysis.hmm.em.EM.e_step`` method it wraps), so it runs unchanged on an older
checkout (``PYTHONPATH=<checkout>/src``) for a before/after comparison.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import platform
import pstats
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import EStepTimer, cpu_model, malloc_setup, scratch_dir  # noqa: E402

import analysis  # noqa: E402
from analysis.hmm.parallel import ParallelHMM  # noqa: E402
from analysis.hmm.planted import gesture_phase, prosody_phase  # noqa: E402

#: frames per minute of each model's features
RATE = {"Γ_gp": 1800, "Λ_g": 1800, "Λ_p": 6000}


def sticky_labels(n: int, rng, n_symbols: int = 5, stay: float = 0.93) -> np.ndarray:
    """A label stream that keeps its symbol with probability ``stay`` per frame."""
    change = rng.random(n) > stay
    new = rng.integers(n_symbols, size=n)
    idx = np.maximum.accumulate(np.where(change, np.arange(n), 0))
    first = rng.integers(n_symbols)
    out = new[idx]
    out[idx == 0] = first if not change[0] else new[0]
    return out


def sequences(name: str, minutes: float, seed: int = 0) -> list[np.ndarray]:
    """Three recordings of ``minutes`` each for model ``name``."""
    n = int(round(RATE[name] * minutes))
    rng = np.random.default_rng([seed, int(minutes * 10)])
    if name == "Γ_gp":
        return [np.stack([sticky_labels(n, rng), sticky_labels(n, rng)], 1) for _ in range(3)]
    truth = gesture_phase(0) if name == "Λ_g" else prosody_phase(0)
    return [truth.sample(n, rng)[0] for _ in range(3)]


def start_model(name: str, seqs, threads: int) -> ParallelHMM:
    """The model each warm start begins from (saved and reloaded per fit: a fresh copy)."""
    if name == "Γ_gp":
        return ParallelHMM(6, 4, emission="categorical", n_symbols=[5, 5], stream_weights=[1.0, 1.0],
                           n_init=1, max_iter=2, tol=0.0, moves=(), random_state=0,
                           n_jobs=threads).fit(seqs)
    return gesture_phase(0) if name == "Λ_g" else prosody_phase(0)


def one_fit(path: Path, seqs, iters: int, threads: int):
    """(ms per iteration, {function: own ms per iteration}) of one warm start under cProfile."""
    m = ParallelHMM.load(path)
    m.max_iter, m.tol, m.moves, m.n_jobs = iters, -np.inf, (), threads
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    m.fit(seqs, init="given")
    prof.disable()
    wall = time.perf_counter() - t0
    n = max(1, m.n_iter_)
    own = {}
    for (f, line, fn), (_, _, tt, _, _) in pstats.Stats(prof).stats.items():
        key = f"{Path(f).name}:{fn}" if f != "~" else fn
        own[key] = own.get(key, 0.0) + 1e3 * tt / n
    return 1e3 * wall / n, own


def one_fit_per_estep(path: Path, seqs, iters: int, threads: int) -> list[float]:
    """ms of each E-step of one warm start, in order (``_report.EStepTimer``)."""
    m = ParallelHMM.load(path)
    m.max_iter, m.tol, m.moves, m.n_jobs = iters, -np.inf, (), threads
    with EStepTimer() as timer:
        m.fit(seqs, init="given")
    return timer.ms


def per_estep_tables(names, sizes, steps) -> list[str]:
    """One table per model: the median ms of E-step i over the rounds, per size, and the ratios."""
    heads = " | ".join(f"{m:g} min" for m in sizes)
    ratio_heads = " | ".join(f"{a:g}→{b:g}" for a, b in zip(sizes, sizes[1:]))
    out = []
    for nm in names:
        frames = [3 * int(round(RATE[nm] * m)) for m in sizes]
        out += [f"### {nm}, ms per E-step ({', '.join(f'{f} frames' for f in frames)})", "",
                f"| E-step of the warm start | {heads} | ratio {ratio_heads} |",
                "|---|" + "---|" * (2 * len(sizes) - 1)]
        n = min(len(r) for m in sizes for r in steps[nm, m])
        for i in range(n):
            vals = [statistics.median(r[i] for r in steps[nm, m]) for m in sizes]
            ratios = " | ".join(f"{b / a:.2f}" if a > 0 else "–" for a, b in zip(vals, vals[1:]))
            label = {0: "0 (the initial model's, `EM.start`)", 1: "1 (the first of `EM.run`)"}.get(i, str(i))
            out.append(f"| {label} | " + " | ".join(f"{v:.1f}" for v in vals) + f" | {ratios} |")
        out.append("")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", default="7,14,28", help="minutes per recording, e.g. 7,14,28")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1, help="E-step threads (1: the split is exact)")
    ap.add_argument("--iters", type=int, default=6, help="EM iterations per warm start")
    ap.add_argument("--models", default="Γ_gp,Λ_g,Λ_p")
    ap.add_argument("--top", type=int, default=8, help="functions shown per model")
    ap.add_argument("--per-estep", action="store_true",
                    help="time each E-step of the warm starts (no cProfile)")
    ap.add_argument("--glibc-malloc", action="store_true",
                    help="glibc's malloc defaults, not python -m analysis's (analysis.core.memory)")
    args = ap.parse_args(argv)
    malloc = malloc_setup(args.glibc_malloc)
    sizes = sorted(float(m) for m in args.minutes.split(","))
    names = args.models.split(",")
    tmp = scratch_dir("bench_estep_")
    data = {(nm, m): sequences(nm, m) for nm in names for m in sizes}
    for nm in names:  # the start models (and numba's kernels) before any timing
        start_model(nm, data[nm, sizes[0]], args.threads).save(tmp / nm)
        one_fit(tmp / nm, [s[:2000] for s in data[nm, sizes[0]]], 1, args.threads)
    totals = {(nm, m): [] for nm in names for m in sizes}
    owns = {(nm, m): [] for nm in names for m in sizes}
    loads = []
    for _ in range(args.rounds):
        for m in sizes:
            for nm in names:
                loads.append(os.getloadavg()[0])
                if args.per_estep:
                    owns[nm, m].append(one_fit_per_estep(tmp / nm, data[nm, m], args.iters, args.threads))
                    continue
                total, own = one_fit(tmp / nm, data[nm, m], args.iters, args.threads)
                totals[nm, m].append(total)
                owns[nm, m].append(own)
    print(f"Machine: {platform.machine()}, {os.cpu_count()} CPUs ({cpu_model()}), Python "
          f"{platform.python_version()}, numpy {np.__version__}; load average (1 min) at the fits' "
          f"starts {min(loads):.1f}–{max(loads):.1f}; package `{Path(analysis.__file__).parent}`.")
    print(f"Command: `python bench/bench_estep.py {' '.join(argv if argv is not None else sys.argv[1:])}`"
          f"; {args.iters} EM iterations per warm start, {args.threads} E-step thread(s), median of "
          f"{args.rounds} rounds; {malloc}.\n")
    if args.per_estep:
        print("\n".join(per_estep_tables(names, sizes, owns)))
        return 0
    heads = " | ".join(f"{m:g} min" for m in sizes)
    ratio_heads = " | ".join(f"{a:g}→{b:g}" for a, b in zip(sizes, sizes[1:]))
    for nm in names:
        frames = [3 * int(round(RATE[nm] * m)) for m in sizes]
        print(f"### {nm} ({', '.join(f'{f} frames' for f in frames)})\n")
        print(f"| ms per EM iteration | {heads} | ratio {ratio_heads} |")
        print("|---|" + "---|" * (2 * len(sizes) - 1))

        def row(label, vals):
            ratios = " | ".join(f"{b / a:.2f}" if a > 0 else "–" for a, b in zip(vals, vals[1:]))
            return f"| {label} | " + " | ".join(f"{v:.1f}" for v in vals) + f" | {ratios} |"

        print(row("**whole iteration**", [statistics.median(totals[nm, m]) for m in sizes]))
        med = {m: {} for m in sizes}
        for m in sizes:
            keys = set().union(*owns[nm, m])
            med[m] = {k: statistics.median(o.get(k, 0.0) for o in owns[nm, m]) for k in keys}
        top = sorted(med[sizes[-1]], key=lambda k: -med[sizes[-1]][k])[:args.top]
        for k in top:
            print(row(f"`{k}`", [med[m].get(k, 0.0) for m in sizes]))
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
