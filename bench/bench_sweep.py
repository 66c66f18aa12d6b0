"""Sweep benchmark (issues 14, 23): a 6-cell smoke sweep on a 2-worker LocalCluster against the
same 6 cells run one after another, and the per-cell overhead of Dask and papermill.

    python bench/bench_sweep.py [--repeats 3] [--workers 2] [--write-readme]

The cells: ``gesture_states=6,10`` × seeds 0–2 on the smoke demo corpus, every notebook
(00 → 05b), default parameters otherwise: one repeat (both ways) takes about 7 min on a quiet
2-core box (issue 14's 12 cells took 15 min, too long to repeat). The speed-up is the median over
``--repeats`` (default 3; one repeat is not a measurement) of each repeat's sequential / sweep
time, the order of the two phases alternating between repeats (the load drifts); every repeat is
listed with its 1-min load averages and the CPU seconds of each phase (this process and its
children: the kernels, and the Dask workers once the cluster is closed) and the box speed
probe taken just before each phase (``_report.box_speed_ms``: the same fixed fit every time, so
that a repeat whose phases began on a slower or faster box shows as such; this guest's sequential
phase took 149, 179 and 228 s within 15 minutes in session 18), as measured — the section is
written by the bench, unedited. "One after another" is what a user does by hand:
``run_pipeline`` per cell in this process, with the HMM's default threads (all cores). The sweep
caps each cell to one thread, one cell per worker (:mod:`analysis.workflow.sweep`).

Overheads, measured apart:

* papermill: executing a notebook holding only a parameters cell and ``pass`` (parameter
  injection, execution, writing the output notebook), median of 5: in a kernel of its own (its
  start included) and in a chain's kernel after its reset; a cell pays one kernel start and a
  reset per further notebook (its notebooks share a kernel:
  :class:`~analysis.workflow.notebook_runner.ChainKernel`);
* Dask: the sweep's own cluster (its settings, ``LOCAL_CLUSTER_CONFIG``): start-up, the round
  trip of a no-op task through the 2-worker cluster (submit → result), median of 20, and the
  CPU its servers burn per second while no task runs (10 s), and the same with distributed's
  default settings.

Demo corpora and runs go to a temporary folder; the project's cache is not touched.
"""

from __future__ import annotations

import argparse
import os
import resource
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _report import (box_speed_ms, cpu_model, cpu_times, environment, malloc_setup,  # noqa: E402
                     others_cpu, write_readme_section)

from analysis.core.layout import SweepLayout  # noqa: E402
from analysis.workflow.notebook_runner import CHAIN_ENGINE, ChainKernel, ensure_kernel  # noqa: E402
from analysis.workflow.pipeline import NOTEBOOKS  # noqa: E402
from analysis.workflow.pipeline import run_pipeline  # noqa: E402
from analysis.workflow.sweep import plan_sweep, run_sweep  # noqa: E402

GRID = ["gesture_states=6,10"]
SEEDS = "0-2"


def _noop(x):
    return x


def papermill_overhead(tmp: Path, repeats: int = 5) -> tuple[float, float]:
    """Seconds to execute a notebook holding only a parameters cell and ``pass``: in a kernel of
    its own (kernel start included), and in a chain's kernel after its reset (what each further
    notebook of a cell pays, :class:`~analysis.workflow.notebook_runner.ChainKernel`); medians."""
    import nbformat
    import papermill as pm

    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("seed: int = 0  # a parameter")
    cell.metadata["tags"] = ["parameters"]
    nb.cells = [cell, nbformat.v4.new_code_cell("pass")]
    nb.metadata["kernelspec"] = {"name": ensure_kernel(), "language": "python", "display_name": "Python"}
    nb.metadata["language_info"] = {"name": "python"}
    src = tmp / "empty.ipynb"
    nbformat.write(nb, src)
    alone, chained = [], []
    for i in range(repeats):
        t0 = time.perf_counter()
        pm.execute_notebook(str(src), str(tmp / f"empty_out{i}.ipynb"), parameters={"seed": i},
                            kernel_name=ensure_kernel(), progress_bar=False)
        alone.append(time.perf_counter() - t0)
    with ChainKernel() as kernel:
        for i in range(repeats):
            t0 = time.perf_counter()
            kernel.reset()
            pm.execute_notebook(str(src), str(tmp / f"empty_chain{i}.ipynb"), parameters={"seed": i},
                                kernel_name=ensure_kernel(), progress_bar=False,
                                engine_name=CHAIN_ENGINE, km=kernel.km)
            chained.append(time.perf_counter() - t0)
    return statistics.median(alone), statistics.median(chained)


def _own_cpu_s() -> float:
    """CPU seconds of the calling process alone (run on a Dask worker by ``client.run``)."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    return me.ru_utime + me.ru_stime


def dask_overhead(workers: int, repeats: int = 20, idle_s: float = 10.0,
                  config=None) -> tuple[float, float, float]:
    """The sweep's own LocalCluster (:func:`analysis.workflow.sweep.local_cluster`, its Dask
    settings included; ``config={}``: distributed's defaults instead): seconds to start it, the
    median round trip of a no-op task, and the CPU seconds per second its servers burn while no
    task runs (scheduler, nannies and client in this process, plus the workers), over
    ``idle_s`` — CPU the cells' kernels lose in a sweep."""
    from distributed import Client

    from analysis.workflow.sweep import local_cluster

    t0 = time.perf_counter()
    cluster = local_cluster(workers, 1, config=config)
    client = Client(cluster)
    client.submit(_noop, -1, pure=False).result()
    start = time.perf_counter() - t0
    trips = []
    for i in range(repeats):
        t0 = time.perf_counter()
        client.submit(_noop, i, pure=False).result()
        trips.append(time.perf_counter() - t0)
    w0, m0, t0 = client.run(_own_cpu_s), _own_cpu_s(), time.perf_counter()
    time.sleep(idle_s)
    w1, m1, t1 = client.run(_own_cpu_s), _own_cpu_s(), time.perf_counter()
    idle = (sum(w1[k] - w0[k] for k in w0) + m1 - m0) / (t1 - t0)
    client.close()
    cluster.close()
    return start, statistics.median(trips), idle


def _cpu_s() -> float:
    """CPU seconds of this process and of its waited-for children (kernels, Dask workers)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def one_repeat(tmp: Path, workers: int, sweep_first: bool) -> dict[str, float]:
    """Both ways once; ``sweep_first`` alternates the order between repeats (load drifts)."""
    cells = plan_sweep("demo", tmp / "plan", GRID, SEEDS, smoke=True)  # builds the demo corpora
    out: dict[str, float] = {"n": len(cells)}

    def sequential():
        out["probe_seq"] = box_speed_ms()  # the box's speed just before the phase
        t0, l0, c0 = time.perf_counter(), os.getloadavg()[0], _cpu_s()
        for c in cells:
            run_pipeline(c.params["manifest"], SweepLayout(tmp / "seq").cell(c.id).root, seed=c.seed, smoke=True,
                         overrides=dict(c.overrides), progress_bar=False)
        out.update(sequential=time.perf_counter() - t0, load_seq=(l0 + os.getloadavg()[0]) / 2,
                   cpu_seq=_cpu_s() - c0)

    def swept():
        out["probe_sweep"] = box_speed_ms()
        t0, l0, c0 = time.perf_counter(), os.getloadavg()[0], _cpu_s()
        done = run_sweep("demo", tmp / "sweep", GRID, SEEDS, smoke=True, workers=workers,
                         progress_bar=False)
        out.update(sweep=time.perf_counter() - t0, load_sweep=(l0 + os.getloadavg()[0]) / 2,
                   cpu_sweep=_cpu_s() - c0)
        failed = [c.id for c in done if c.status != "done"]
        if failed:
            raise SystemExit(f"cells failed: {failed}")
        out["cell_median"] = statistics.median(c.seconds for c in done)

    for step in ((swept, sequential) if sweep_first else (sequential, swept)):
        step()
    out["order"] = "sweep first" if sweep_first else "sequential first"
    out["speedup"] = out["sequential"] / out["sweep"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--write-readme", action="store_true")
    ap.add_argument("--glibc-malloc", action="store_true",
                    help="glibc's malloc defaults, not python -m analysis's (analysis.core.memory)")
    args = ap.parse_args()
    malloc = malloc_setup(args.glibc_malloc)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        os.environ["ANALYSIS_DATA_DIR"] = str(tmp / "data")
        os.environ["ANALYSIS_RUNS_DIR"] = str(tmp / "runs")
        load0 = os.getloadavg()[0]
        stat0, own0 = cpu_times(), _cpu_s()
        env_lines = environment() + [malloc]
        pm_s, chain_s = papermill_overhead(tmp)
        n_nb = len(NOTEBOOKS)
        per_cell = pm_s + (n_nb - 1) * chain_s  # one kernel per cell, reset before each notebook
        start_s, trip_s, idle_cpu = dask_overhead(args.workers)
        idle_default = dask_overhead(args.workers, repeats=1, config={})[2]
        reps = []
        for r in range(args.repeats):
            rt = tmp / f"r{r}"
            rt.mkdir()
            reps.append(one_repeat(rt, args.workers, sweep_first=bool(r % 2)))
            print(reps[-1], file=sys.stderr, flush=True)
        load1 = os.getloadavg()[0]
        others = others_cpu(stat0, cpu_times(), _cpu_s() - own0)
    seq = statistics.median(r["sequential"] for r in reps)
    par = statistics.median(r["sweep"] for r in reps)
    n = reps[0]["n"]
    cell = statistics.median(r["cell_median"] for r in reps)
    speedup = statistics.median(r["speedup"] for r in reps)
    load_seq = statistics.median(r["load_seq"] for r in reps)
    load_sweep = statistics.median(r["load_sweep"] for r in reps)
    machine = (f"{platform.machine()}, {os.cpu_count()} CPUs ({cpu_model()}), "
               f"Python {platform.python_version()}")
    lines = [
        "## Sweep", "",
        f"`bench/bench_sweep.py` (issues 14, 23): {n} smoke cells (`--grid {GRID[0]} --seeds {SEEDS}`, "
        f"notebooks 00 → 05, defaults otherwise), median of {len(reps)} repeat(s). Machine: "
        f"{machine}; 1-min load average {load0:.1f} at the start, {load1:.1f} at the end (the "
        f"bench's own workers count in it); over the bench, {others}.",
        f"Command: `.venv/bin/python bench/bench_sweep.py --repeats {len(reps)} --workers {args.workers} --write-readme`",
        "", *[f"- {ln}" for ln in env_lines], "",
        "| what | seconds |", "|---|---|",
        f"| {n} cells one after another (`run_pipeline`, HMM threads = all cores) | {seq:.1f} |",
        f"| the same {n} cells as a sweep on {args.workers} Dask workers (1 thread each), "
        f"cluster start included | {par:.1f} |",
        f"| 1-min load average during the sequential / sweep phase (mean of start and end) | "
        f"{load_seq:.1f} / {load_sweep:.1f} |",
        f"| one cell inside the sweep (median) | {cell:.1f} |",
        f"| papermill, a 2-cell notebook in a kernel of its own (kernel start included, median of 5) | {pm_s:.2f} |",
        f"| papermill, the same in a cell's chain kernel after its reset (median of 5) | {chain_s:.2f} |",
        f"| papermill, per cell ({n_nb} notebooks: one kernel start, {n_nb - 1} resets) | {per_cell:.1f} |",
        f"| Dask LocalCluster start ({args.workers} workers) | {start_s:.2f} |",
        f"| Dask round trip of a no-op task (median of 20) | {trip_s * 1000:.1f} ms |",
        f"| Dask's own CPU with no task running (scheduler, nannies, workers; the sweep's settings) | "
        f"{idle_cpu * 100:.1f} % of one core |",
        f"| the same with distributed's default settings (`LOCAL_CLUSTER_CONFIG` left out) | "
        f"{idle_default * 100:.1f} % of one core |",
        "",
        "| repeat | order | sequential s (CPU s) | sweep s (CPU s) | speed-up | 1-min load seq / sweep "
        "| box speed probe before seq / sweep, ms |",
        "|---|---|---|---|---|---|---|",
        *[f"| {i + 1} | {r['order']} | {r['sequential']:.1f} ({r['cpu_seq']:.0f}) | {r['sweep']:.1f} "
          f"({r['cpu_sweep']:.0f}) | {r['speedup']:.2f}× | {r['load_seq']:.1f} / {r['load_sweep']:.1f} "
          f"| {r['probe_seq']:.1f} / {r['probe_sweep']:.1f} |"
          for i, r in enumerate(reps)],
        "",
        f"Speed-up (median of the {len(reps)} repeats' ratios) {speedup:.2f}× on {args.workers} "
        "workers (target ≥ 1.7×: "
        f"{'met' if speedup >= 1.7 else 'not met'}). Per-cell overhead: papermill "
        f"{per_cell:.1f} s of the cell's {cell:.1f} s ({100 * per_cell / cell:.0f} %), Dask "
        f"{trip_s * 1000:.0f} ms per cell plus {start_s / n:.2f} s of cluster start per cell. "
        "The box speed probe (`_report.box_speed_ms`, the same fixed fit before every phase) "
        "says how fast the box ran one fixed piece of the analysis's hot code as each phase "
        "began; it does not see a change of speed during the phase.", "",
    ]
    text = "\n".join(lines)
    print(text)
    if args.write_readme:
        write_readme_section("Sweep", text + "\n")


if __name__ == "__main__":
    main()
