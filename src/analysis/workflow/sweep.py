"""Parameter sweeps on Dask: every cell of a grid × seeds is one ordinary run.

::

    python -m analysis sweep --manifest demo --out runs/lc --grid train_minutes=0.5,1,2,3 \\
        --grid gesture_states=6,10 --seeds 0-4 [--workers 2 | --scheduler tcp://host:8786] [--smoke]

Each cell runs :func:`analysis.workflow.pipeline.run_pipeline` — the same notebooks through papermill, the
same parameter validation — into ``runs/<sweep>/<cell-id>/`` with its ``params.yaml``. The sweep
sits above the pipeline: it schedules runs and reads their ``metrics.json``, it does not know
what is inside them.

Scheduling (no home-made pool)
    By default a :class:`distributed.LocalCluster` with ``n_workers`` = the cores this process may
    use (:func:`analysis.core.threads.available_cpus`), one thread per worker, worker processes (a
    notebook kernel is a process anyway). Each cell caps the threads of everything below it to one: ``ANALYSIS_HMM_THREADS=1``
    (the numba E-step's threads, :class:`analysis.hmm.parallel.ParallelHMM` ``n_jobs``),
    ``NUMBA_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS`` and
    ``LP_NUM_THREADS`` (the offscreen renderer's, Mesa llvmpipe; :data:`THREAD_ENV`) = 1,
    set in the worker before its kernels start (they inherit the environment), so ``n`` workers use
    ``n`` cores. ``threads_per_cell`` changes the cap (e.g. 4 workers × 4 threads on a 16-core node).
    When the cells have ended, the sweep's own figures are drawn on the same workers, side by
    side, before the cluster closes (:func:`write_reports` ``client=``).

    The kernels do not inherit the glibc ``malloc`` tuning a Dask nanny gives its worker
    (``distributed.nanny.pre-spawn-environ``: ``MALLOC_TRIM_THRESHOLD_=65536``), which is meant
    for the worker's own memory: setting that variable at all switches off glibc's dynamic
    ``mmap`` threshold, so every array over 128 kB is mapped fresh and faulted in page by page,
    and a smoke cell took 44–49 s instead of 37–39 s (session 12, the 2-core box). A value the
    user set themselves (any other value) is kept: :func:`cell_environment`.

    The LocalCluster's own servers wake up less often than distributed's defaults
    (:data:`LOCAL_CLUSTER_CONFIG`: the event-loop tick, the task profiler, the memory and host
    monitors): at their defaults an idle 2-worker cluster used 8 % of one core, taken from the
    cells' kernels.

    ``--scheduler tcp://host:8786`` (``scheduler=``) sends the cells to an existing Dask cluster
    instead. Its workers must import this package and see the same files: the same checkout
    (``ANALYSIS_ROOT``), corpus and ``runs/`` on a shared file system. On Slurm/PBS/SGE
    (dask-jobqueue)::

        from dask_jobqueue import SLURMCluster
        cluster = SLURMCluster(cores=1, processes=1, memory="4GB", walltime="02:00:00",
                               job_script_prologue=["source /path/to/checkout/.venv/bin/activate"])
        cluster.scale(jobs=20)
        print(cluster.scheduler_address)   # pass it as --scheduler

    On Kubernetes (dask-kubernetes): ``KubeCluster(name="sweep", image=<an image with the
    package>, n_workers=20)`` with the checkout and ``runs/`` on a shared volume; pass its
    ``scheduler_address``. Use one thread per worker (``--nthreads 1``) as locally. Or in Python:
    ``run_sweep(..., scheduler=cluster.scheduler_address)``; a ``distributed.Client`` is accepted too.

Resuming
    A cell is done only when its run is complete: its completion record ``complete.json``
    (written last by the pipeline, :func:`analysis.workflow.runs.completion`) exists, names the
    sweep's notebooks, and its ``params.yaml`` matches the cell's parameters; such a cell is
    skipped. A cell directory without the record (a failed or interrupted attempt — one killed in
    05b already holds 05's ``metrics.json``) is run again; the old attempt is first renamed to
    ``<cell-id>.<UTC timestamp>`` (nothing written is lost; those folders are not cells of the
    sweep). A cell whose complete run was made with *other* parameters (another manifest,
    ``--smoke``, ``--set``) or other notebooks stops the sweep before anything runs: choose
    another ``--out``. A failed cell is recorded — its error and the notebook that failed — in
    ``<cell>/sweep_cell.json`` and ``sweep.json``; the other cells go on. Rerunning the same
    command retries only failed, unfinished or missing cells.

Outputs in ``runs/<sweep>/``
    ``sweep.json`` (the plan and every cell's status), ``sweep.csv`` (one row per cell: id, status,
    seed, each swept parameter, every metric of every system as ``<system>.<metric>`` (mean over
    synthesis draws) and ``<system>.<metric>.std``, Stage-I/II recovery of planted labels where
    the corpus has them, and every number under ``metrics.json["coupling"]`` as
    ``coupling.<path>`` — the coupling test's p-value among them), ``sweep.md`` (mean ± standard
    deviation over seeds per cell of the grid, controls beside the model) and ``figures/``: each
    metric against each swept parameter, one line per system with a ±1 sd band over seeds
    (:func:`analysis.plots.sweep_curves`; none in a sweep without figures, ``--no-figures``).
    These four are summaries derived from the cells and are rewritten by every invocation; the
    cells' own files are never rewritten.

Several speakers
    ``--manifest a.yaml --manifest b.yaml`` (``manifest=[...]``): one cell per speaker × grid ×
    seed, ids prefixed ``corpus-<name>__`` (the manifest's ``name``; for ``demo``, one speaker
    per seed, the word ``demo``), two manifests with one name are refused. ``sweep.csv`` has the
    corpus name in every row (column ``corpus``, one manifest included), the tables of ``sweep.md``
    group by speaker first, figures are drawn per speaker (``..._<corpus>.png``), and ``sweep.md``
    ends with a per-speaker summary (:mod:`analysis.workflow.speakers`): the coupling diagnostic's
    p-values and each prosody-driven system against its shifted control with intervals, so a user
    sees on which speakers prosody drives the head. With one manifest the ids are unchanged.

Seeds: a cell's seed is the run's ``--seed``, so with ``--manifest demo`` it draws the demo speaker
(its recordings) as well as the models' initialisation and the synthesis draws; the spread over
seeds is then over speakers and training runs. With a real corpus only the latter vary.

Choices: cell ids are ``key-value`` pairs in grid order joined by ``__``, then ``seed-<n>`` (values
made file-name safe); the spread over seeds is the sample standard deviation (ddof = 1), blank
for one seed; a cell counts in ``sweep.md`` only when it finished.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import itertools
import json
import math
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml
from scipy.stats import t as student_t
from tqdm.auto import tqdm

from analysis import plots
from analysis.core.errors import ParameterError, RunError
from analysis.core.layout import RunLayout, SweepLayout
from analysis.core.memory import batch_env
from analysis.core.threads import available_cpus
from analysis.corpus.manifest import load_manifest
from analysis.demo import resolve_manifest
from analysis.workflow.pipeline import NOTEBOOKS, parse_overrides, run_pipeline, split_assignment
from analysis.workflow.runs import completion, run_path
from analysis.workflow.speakers import speaker_summary

__all__ = ["Cell", "parse_grid", "parse_seeds", "plan_sweep", "run_sweep", "collect",
           "write_reports", "SharedCluster", "THREAD_ENV", "cell_environment", "local_cluster",
           "LOCAL_CLUSTER_CONFIG"]

#: Environment every cell runs under (``{n}``: threads per cell); ``LP_NUM_THREADS``: the offscreen
#: renderer's (Mesa llvmpipe: one per CPU by default; bench/README.md, ``## Sweep``, session 25).
THREAD_ENV = ("ANALYSIS_HMM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS",
              "OMP_NUM_THREADS", "MKL_NUM_THREADS", "LP_NUM_THREADS")
SWEEP_VERSION = 1
#: Where a LocalCluster's scheduler serves HTTP (its health and metrics routes; the dashboard
#: itself needs bokeh, which is not installed): loopback, a port the system picks. distributed
#: serves those routes even with ``dashboard_address=None``, then on its default port 8787, so a
#: second cluster on the box (two sweeps at once, a test beside notebook 07's) moved to another
#: port with a ``Port 8787 is already in use`` warning; ``":0"`` alone would listen on every
#: interface.
DASHBOARD_ADDRESS = "127.0.0.1:0"
#: Dask settings of the sweep's own LocalCluster (:func:`local_cluster`), for a few long tasks on
#: a small box rather than distributed's many short ones. Its defaults wake every server 50 times
#: a second to time its event loop (``admin.tick``), sample the worker's task thread 100 times a
#: second for the dashboard's profile, poll each worker's memory 10 times a second from its
#: nanny and the host's counters twice a second in every server: 1.7 CPU s per 20 s of an idle
#: 2-worker cluster on the 2-core box, 0.25 with these (session 17, ``bench/README.md`` ``##
#: Sweep``), CPU the cells' kernels lose while they run. A cell's task thread only waits on its
#: notebook kernel (a process of its own, which the nanny does not watch), so its profile is
#: empty anyway; the nanny still ends a worker over its memory limit, within a second instead of
#: 0.1 s; an event loop blocked for over ``admin.tick.limit`` (3 s) is still reported. A cluster
#: given with ``--scheduler``/``scheduler=`` keeps its own configuration.
LOCAL_CLUSTER_CONFIG = {
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.worker.profile.enabled": False,
}


@dataclass
class Cell:
    """One cell of a sweep: its id, overrides, seed and where it runs."""

    id: str
    overrides: dict[str, Any]
    seed: int
    path: Path
    params: dict[str, Any] = field(default_factory=dict)  # what params.yaml must hold
    status: str = "missing"  # missing | done | retry, then done | skipped | failed
    error: str | None = None
    notebook: str | None = None
    seconds: float | None = None
    corpus: str = ""  # the speaker's corpus name (several manifests: part of the id)

    @property
    def layout(self) -> RunLayout:
        """The files of the cell's run directory."""
        return RunLayout(self.path)


# ------------------------------------------------------------------------- parsing
def parse_grid(items: Sequence[str] | Mapping[str, Sequence]) -> dict[str, list[str]]:
    """``["key=v1,v2", ...]`` (or ``{key: [values]}``) → ``{key: [raw values]}`` in the given order."""
    if isinstance(items, Mapping):
        grid = {str(k): [str(v).lower() if isinstance(v, bool) else str(v) for v in vals]
                for k, vals in items.items()}
    else:
        grid = {}
        for item in items:
            key, raw = split_assignment(item, "--grid", "key=v1,v2,...")
            if key in grid:
                raise ParameterError(f"--grid {key}: given twice; list all its values in one --grid")
            grid[key] = [v.strip() for v in raw.split(",")]
    for key, vals in grid.items():
        if not vals or any(v == "" for v in vals):
            raise ParameterError(f"--grid {key}={','.join(vals)}: empty value; write key=v1,v2,...")
        if len(set(vals)) != len(vals):
            raise ParameterError(f"--grid {key}: repeated value in {','.join(vals)}")
        if key == "seed":
            raise ParameterError("--grid seed=...: use --seeds (e.g. --seeds 0-9)")
    return grid


def parse_seeds(spec: str | int | Sequence[int]) -> list[int]:
    """``"0-9"``, ``"0,3,7"``, ``"0-4,10"``, an int or a list → sorted unique seeds."""
    if isinstance(spec, int) and not isinstance(spec, bool):
        return [spec]
    if not isinstance(spec, str):
        return sorted({int(s) for s in spec})
    seeds: set[int] = set()
    for part in spec.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m or (m.group(2) is not None and int(m.group(2)) < int(m.group(1))):
            raise ParameterError(f"--seeds {spec!r}: write e.g. 0-9, 0,3,7 or 0-4,10 "
                                 "(non-negative integers, ranges low-high)")
        lo = int(m.group(1))
        seeds.update(range(lo, int(m.group(2) or lo) + 1))
    return sorted(seeds)


def _id_value(v: Any) -> str:
    s = repr(v) if isinstance(v, float) else str(v).lower() if isinstance(v, bool) else str(v)
    if isinstance(v, float) and s.endswith(".0"):
        s = s[:-2]
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", s)


def cell_id(overrides: Mapping[str, Any], seed: int) -> str:
    """``key-value__key-value__seed-n`` (file-name safe)."""
    return "__".join([f"{k}-{_id_value(v)}" for k, v in overrides.items()] + [f"seed-{seed}"])


# ------------------------------------------------------------------------- planning
def _read_params(path: Path) -> dict | None:
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        return None
    return data if isinstance(data, dict) else None


def plan_sweep(manifest: str | Path, out: str | Path, grid, seeds, *, smoke: bool = False,
               overrides: Mapping[str, Any] | None = None, notebooks=NOTEBOOKS) -> list[Cell]:
    """Validate everything and list the cells with their state on disk; runs nothing.

    Every grid key and value goes through :func:`analysis.workflow.pipeline.parse_overrides` (unknown keys
    and ill-typed values are refused, naming the parameter); the manifest is resolved and
    validated for every seed (the demo speaker is built once per seed here, not by the workers).

    Raises
    ------
    ParameterError
        A bad grid, seed list or override.
    ManifestError
        The corpus is invalid.
    RunError
        A cell's finished results were made with other parameters.
    """
    grid = parse_grid(grid)
    seeds = parse_seeds(seeds)
    if not seeds:
        raise ParameterError("--seeds: no seed given")
    fixed = dict(overrides or {})
    clash = sorted(set(fixed) & set(grid))
    if clash:
        raise ParameterError(f"{clash}: both swept (--grid) and fixed (--set); give each once")
    for k, v in fixed.items():  # the same check as --set (the CLI has parsed them already)
        parse_overrides([f"{k}={str(v).lower() if isinstance(v, bool) else v}"], notebooks)
    typed_grid = {k: [parse_overrides([f"{k}={v}"], notebooks)[k] for v in vals]
                  for k, vals in grid.items()}
    for k, vals in typed_grid.items():
        if len(set(map(repr, vals))) != len(vals):
            raise ParameterError(f"--grid {k}: values {grid[k]} repeat once parsed ({vals})")
    root = run_path(out)
    corpora = _corpora(manifest, seeds, smoke)
    cells = []
    for label, manifests in corpora.items():
        prefix = f"corpus-{_id_value(label)}__" if len(corpora) > 1 else ""
        for combo in itertools.product(*typed_grid.values()):
            over = dict(zip(typed_grid, combo))
            for s in seeds:
                cid = prefix + cell_id(over, s)
                # what run_pipeline writes into params.yaml (its gesture_source is the default csv)
                params = {"manifest": str(manifests[s]), "seed": int(s), "smoke": bool(smoke),
                          "gesture_source": "csv", **fixed, **over}
                cells.append(Cell(cid, {**fixed, **over}, int(s),
                                  SweepLayout(root).cell(cid).root, params, corpus=label))
    ids = [c.id for c in cells]
    if len(set(ids)) != len(ids):
        raise ParameterError(f"grid values give the same cell id once made file-name safe: {ids}")
    for c in cells:
        c.status = _disk_state(c, notebooks)
    return cells


def manifest_specs(manifest) -> list:
    """``manifest`` as a list of specs (one path or ``"demo"``, or a list/tuple of them)."""
    specs = list(manifest) if isinstance(manifest, (list, tuple)) else [manifest]
    if not specs:
        raise ParameterError("--manifest: give at least one corpus manifest (or 'demo')")
    return specs


def _corpora(manifest, seeds: Sequence[int], smoke: bool) -> dict[str, dict[int, Path]]:
    """``{corpus name: {seed: manifest path}}``, every manifest validated (built for ``demo``).

    The name is the manifest's ``name``; a spec that gives another corpus per seed (``demo``)
    is named by the spec itself."""
    out: dict[str, dict[int, Path]] = {}
    for spec in manifest_specs(manifest):
        paths: dict[int, Path] = {}
        names = set()
        for s in seeds:
            mpath = resolve_manifest(spec, seed=s, smoke=smoke)
            if mpath not in paths.values():
                names.add(load_manifest(mpath).name)  # validate before anything runs
            paths[s] = mpath
        label = names.pop() if len(set(paths.values())) == 1 else str(spec).strip().lower()
        if label in out:
            raise ParameterError(f"--manifest {spec}: corpus name {label!r} is given twice "
                                 "(the same manifest, or two with one `name:`); give each "
                                 "speaker's manifest its own name")
        out[label] = paths
    return out


def _disk_state(cell: Cell, notebooks: Sequence[str] = NOTEBOOKS) -> str:
    """``missing`` (no folder), ``done`` (its run is complete, made with these parameters and
    notebooks) or ``retry`` (anything else: an attempt that failed or was interrupted)."""
    if not cell.path.exists():
        return "missing"
    have = _read_params(cell.layout.params)
    record = completion(cell.path)
    if record is not None:
        if list(record["notebooks"]) != list(notebooks):
            raise RunError(f"{cell.path} holds a complete run of the notebooks "
                           f"{record['notebooks']}, this sweep runs {list(notebooks)}: choose "
                           "another --out, or the same --skip options as before")
        have = {k: v for k, v in (have or {}).items() if k != "corpus"}
        if have != cell.params:
            diff = sorted(k for k in set(have) | set(cell.params) if have.get(k) != cell.params.get(k))
            raise RunError(f"{cell.path} holds results made with other parameters ({', '.join(diff)}: "
                           f"{ {k: have.get(k) for k in diff} } there, "
                           f"{ {k: cell.params.get(k) for k in diff} } now): choose another --out")
        return "done"
    return "retry"


# ------------------------------------------------------------------------- one cell (on a worker)
def _archive(path: Path) -> Path:
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    target, n = path.with_name(f"{path.name}.{stamp}"), 1
    while target.exists():
        target, n = path.with_name(f"{path.name}.{stamp}-{n}"), n + 1
    path.rename(target)
    return target


def _nanny_malloc_env() -> dict[str, str]:
    """The ``MALLOC_*`` variables a Dask nanny sets in its worker (distributed's configuration;
    none where ``distributed`` is not imported: no nanny started this process)."""
    if "distributed" not in sys.modules:
        return {}
    import dask

    cfg = dask.config.get("distributed.nanny.pre-spawn-environ", default={}) or {}
    return {k: str(v) for k, v in cfg.items() if k.startswith("MALLOC_")}


def cell_environment(threads: int, environ: Mapping[str, str]) -> dict[str, str]:
    """The environment a cell's kernels start with, from the worker's ``environ``.

    Every :data:`THREAD_ENV` variable is ``threads``; a ``MALLOC_*`` variable whose value is the
    one Dask's nanny sets (``distributed.nanny.pre-spawn-environ``) is dropped, so the kernels
    get glibc's default allocator behaviour, as a run outside Dask does (see the module's
    *Scheduling*); one with any other value (the user's own) is kept.
    """
    env = dict(environ)
    for name, value in _nanny_malloc_env().items():
        if env.get(name) == value:
            del env[name]
    env.update({name: str(threads) for name in THREAD_ENV})
    return env


def run_cell(manifest: str, out: str, seed: int, smoke: bool, overrides: dict, notebooks: Sequence[str],
             threads: int = 1, figures: bool = True) -> dict:
    """Run one cell (on a Dask worker): the pipeline into ``out``; never raises.

    Returns ``{"status": "done" | "failed", "error", "notebook", "seconds", "archived"}``; a
    failure is also written to the cell's ``sweep_cell.json`` (:attr:`RunLayout.sweep_cell`).
    """
    env = cell_environment(threads, os.environ)
    for name in set(os.environ) - set(env):
        del os.environ[name]
    os.environ.update(env)
    t0 = time.perf_counter()
    out_path = Path(out)
    result: dict[str, Any] = {"status": "done", "error": None, "notebook": None, "archived": None}
    try:
        if out_path.exists():
            result["archived"] = str(_archive(out_path))
        run_pipeline(manifest, out_path, seed=seed, smoke=smoke, overrides=overrides,
                     progress_bar=False, notebooks=tuple(notebooks), figures=figures)
    except Exception as exc:  # noqa: BLE001 - a failed cell is data, the sweep goes on
        result.update(status="failed", error=f"{type(exc).__name__}: {exc}",
                      notebook=getattr(exc, "notebook", None))
    result["seconds"] = round(time.perf_counter() - t0, 3)
    if result["status"] == "failed" or out_path.is_dir():
        out_path.mkdir(parents=True, exist_ok=True)
        RunLayout(out_path).sweep_cell.write_text(json.dumps(result, indent=2, sort_keys=True)
                                                  + "\n")
    return result


# ------------------------------------------------------------------------- the sweep
def _client(scheduler, workers: int | None, threads: int):
    # distributed is imported only where cells run: it costs ~1 s, which planning, resuming a
    # finished sweep and the reports do not need
    from distributed import Client

    if isinstance(scheduler, SharedCluster):  # started here if no sweep has started it yet
        return Client(scheduler.start()), None, True
    if scheduler is not None:
        if isinstance(scheduler, Client):
            return scheduler, None, False
        try:
            return Client(scheduler, timeout="30s"), None, True
        except (OSError, TimeoutError) as exc:
            raise RunError(f"--scheduler {scheduler}: cannot reach a Dask scheduler there ({exc}); "
                           "check the address, or leave --scheduler out for a LocalCluster") from None
    cluster = local_cluster(workers, threads)
    return Client(cluster), cluster, True


class SharedCluster:
    """A Dask ``LocalCluster`` shared by several :func:`run_sweep` calls (``scheduler=`` it),
    started by the first that has cells to run, closed by :meth:`close`.

    Why: a LocalCluster's start and its worker processes' imports cost ~3 CPU s (measured on the
    shared 2-core box); notebook 07's two sweeps pay them once, and a rerun with nothing left to
    do (every cell done) starts none. ``workers`` processes (default ``available_cpus() //
    threads_per_cell``), one cell at a time each, every :data:`THREAD_ENV` variable set to
    ``threads_per_cell`` in them — what :func:`run_sweep` starts without a ``scheduler``.
    """

    def __init__(self, workers: int | None = None, threads_per_cell: int = 1):
        if workers is not None and workers < 1:
            raise ParameterError(f"--workers {workers}: give at least 1")
        self.workers, self.threads_per_cell = workers, threads_per_cell
        self.cluster = None

    def start(self):
        """The cluster, started on the first call."""
        if self.cluster is None:
            self.cluster = local_cluster(self.workers, self.threads_per_cell)
        return self.cluster

    def close(self) -> None:
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None


def local_cluster(workers: int | None, threads: int, config: Mapping[str, Any] | None = None):
    """The sweep's LocalCluster: ``workers`` processes (default ``available_cpus() // threads``),
    one task thread each, ``threads`` in every :data:`THREAD_ENV` variable and glibc's thresholds
    of :func:`analysis.core.memory.batch_env` in their environment, with ``config``
    (default :data:`LOCAL_CLUSTER_CONFIG`; ``{}``: distributed's own settings, which
    ``bench/bench_sweep.py`` measures beside the sweep's)."""
    from distributed import LocalCluster  # ~1 s to import: only where cells run

    n = workers or max(1, available_cpus() // max(1, threads))
    if n < 1:
        raise ParameterError(f"--workers {workers}: give at least 1")
    env = {name: str(threads) for name in THREAD_ENV}
    import dask

    # glibc's thresholds too: the workers, and the kernels their cells start, keep the arrays
    # they free (analysis.core.memory). Also as the nannies' pre-spawn environment, which they
    # write into this process's os.environ (by default MALLOC_TRIM_THRESHOLD_=65536: a second
    # cluster here would take that for the user's own).
    malloc = batch_env()
    env.update(malloc)
    cfg = dict(LOCAL_CLUSTER_CONFIG if config is None else config)
    if malloc:
        cfg["distributed.nanny.pre-spawn-environ"] = {
            **dask.config.get("distributed.nanny.pre-spawn-environ", default={}), **malloc}
    # read by the scheduler, the nannies and (passed on by them) the workers as they start
    with dask.config.set(cfg):
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, env=env,
                            dashboard_address=DASHBOARD_ADDRESS, silence_logs=40)


def run_sweep(manifest: str | Path, out: str | Path, grid, seeds="0", *, smoke: bool = False,
              overrides: Mapping[str, Any] | None = None, scheduler=None, workers: int | None = None,
              threads_per_cell: int = 1, notebooks=NOTEBOOKS, progress_bar: bool = True,
              on_result=None, figures: bool = True) -> list[Cell]:
    """Plan, run the cells not yet done on Dask, then write ``sweep.json/csv/md`` and the plots.

    Parameters
    ----------
    manifest, smoke, overrides
        As :func:`analysis.workflow.pipeline.run_pipeline` (``overrides``: fixed ``--set`` values).
    out : str or Path
        The sweep folder (a bare name goes under ``runs/``).
    grid : list of "key=v1,v2" or {key: [values]}
    seeds : "0-9", "0,3", int or list of int
    scheduler : str, distributed.Client or SharedCluster, optional
        An existing cluster (a :class:`SharedCluster`: started here if not yet); default a
        LocalCluster of ``workers`` processes, started only when some cell is to run.
    workers : int, optional
        LocalCluster size; default ``available_cpus() // threads_per_cell`` (the CPUs this process
        may use: :func:`analysis.core.threads.available_cpus`).
    notebooks : sequence of str
        The notebooks each cell runs (default all; ``04_synthesis`` writes only the synthesis
        files and may be left out, since ``05_evaluation`` synthesises its own draws).
    on_result : callable(Cell), optional
        Called in the client as each cell ends.
    figures : bool
        False: the cells' notebooks leave out their figure cells (the same numbers, no figures:
        :func:`~analysis.workflow.pipeline.run_pipeline`; a cell is done either way), and the
        sweep draws none of its own curves (:func:`write_reports`): a sweep without figures.

    Returns
    -------
    list of Cell
        Every cell with its status for this invocation: ``skipped`` (done before), ``done``,
        ``failed`` (with ``error`` and ``notebook``).
    """
    from distributed import as_completed  # ~1 s to import: only when cells run (see _client)

    cells = plan_sweep(manifest, out, grid, seeds, smoke=smoke, overrides=overrides,
                       notebooks=notebooks)
    root = cells[0].path.parent
    root.mkdir(parents=True, exist_ok=True)
    for c in cells:
        if c.status == "done":
            c.status = "skipped"
    todo = [c for c in cells if c.status != "skipped"]
    specs = manifest_specs(manifest)
    meta = {"manifest": str(specs[0]) if len(specs) == 1 else [str(m) for m in specs],
            "corpora": sorted({c.corpus for c in cells}), "smoke": bool(smoke), "grid": parse_grid(grid),
            "seeds": parse_seeds(seeds), "overrides": dict(overrides or {}),
            "notebooks": list(notebooks), "figures": bool(figures)}
    _write_status(root, meta, cells)
    if todo:
        client, cluster, own = _client(scheduler, workers, threads_per_cell)
        try:
            futures = {client.submit(run_cell, c.params["manifest"], str(c.path), c.seed, smoke,
                                     c.overrides, list(notebooks), threads_per_cell, figures,
                                     key=f"sweep-{root.name}-{c.id}", pure=False): c for c in todo}
            bar = tqdm(total=len(cells), initial=len(cells) - len(todo), desc=f"sweep {root.name}",
                       unit="cell", disable=not progress_bar, file=sys.stderr)
            for fut in as_completed(futures):
                c = futures[fut]
                try:
                    res = fut.result()
                except Exception as exc:  # noqa: BLE001 - e.g. the worker died
                    res = {"status": "failed", "error": f"{type(exc).__name__}: {exc}",
                           "notebook": None, "seconds": None}
                c.status, c.error, c.notebook, c.seconds = (res["status"], res["error"],
                                                            res["notebook"], res["seconds"])
                bar.update(1)
                if c.status == "failed":
                    bar.write(f"cell {c.id} failed"
                              + (f" in {c.notebook}" if c.notebook else "") + f": {c.error}")
                _write_status(root, meta, cells)
                if on_result is not None:
                    on_result(c)
            bar.close()
            # the figures on the cluster's workers while it is up (write_reports)
            write_reports(root, cells, list(parse_grid(grid)), figures=figures, client=client)
        finally:
            if own:
                client.close()
            if cluster is not None:
                cluster.close()
    else:
        write_reports(root, cells, list(parse_grid(grid)), figures=figures)
    return cells


def _write_status(root: Path, meta: dict, cells: Sequence[Cell]) -> None:
    data = {"version": SWEEP_VERSION, **meta, "cells": [
        {"id": c.id, "corpus": c.corpus, "seed": c.seed, "overrides": c.overrides, "status": c.status, "error": c.error,
         "notebook": c.notebook, "seconds": c.seconds} for c in cells]}
    target = SweepLayout(root).status
    tmp = target.with_name(target.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True, default=str) + "\n")
    tmp.replace(target)


# ------------------------------------------------------------------------- results
def _numbers(obj, prefix: str) -> dict[str, float]:
    """Every finite number under ``obj`` as ``{prefix.path: value}`` (bools skipped)."""
    out: dict[str, float] = {}
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            out.update(_numbers(v, f"{prefix}.{k}"))
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        out[prefix] = float(obj)
    return out


def _mean(values) -> float | None:
    vals = [float(v) for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
    return sum(vals) / len(vals) if vals else None


def cell_row(cell: Cell) -> dict[str, Any]:
    """One ``sweep.csv`` row from the cell's ``metrics.json`` (status/params only if absent)."""
    row: dict[str, Any] = {"cell": cell.id, "status": cell.status, "seed": cell.seed, **cell.overrides,
                           "corpus": cell.corpus}
    mfile = cell.layout.metrics
    if cell.status == "failed" or not mfile.is_file():
        row["error"] = cell.error
        row["failed_notebook"] = cell.notebook
        return row
    m = json.loads(mfile.read_text())
    for system, metrics in (m.get("systems") or {}).items():
        for metric, entry in metrics.items():
            row[f"{system}.{metric}"] = entry.get("mean")
            row[f"{system}.{metric}.std"] = entry.get("std")
    tests = set(m.get("test") or [])
    agree = m.get("stage1_planted_gesture_agreement") or {}
    if agree:
        row["stage1_recovery.train"] = _mean(v for k, v in agree.items() if k not in tests)
        row["stage1_recovery.test"] = _mean(v for k, v in agree.items() if k in tests)
    joint = m.get("stage2_planted_joint_agreement") or {}
    if joint:
        row["stage2_recovery.train"] = _mean(joint.values())
    for system, metrics in (m.get("differences_vs_shifted") or {}).items():
        for metric, entry in (metrics or {}).items():
            for part in ("mean", "ci_low", "ci_high", "p_value"):
                if isinstance(entry, Mapping) and isinstance(entry.get(part), (int, float)):
                    row[f"vs_shifted.{system}.{metric}" + ("" if part == "mean" else f".{part}")] = \
                        float(entry[part])
    coupling = m.get("coupling")
    if isinstance(coupling, Mapping):
        row.update(_numbers(coupling, "coupling"))
    elif isinstance(coupling, (int, float)) and not isinstance(coupling, bool):
        row["coupling"] = float(coupling)
    return row


def collect(cells: Sequence[Cell]) -> tuple[list[dict], list[str]]:
    """Rows of ``sweep.csv`` and its columns (fixed ones first, then metrics sorted)."""
    rows = [cell_row(c) for c in cells]
    head = ["cell", "status", "seed"] + [k for k in cells[0].overrides] + ["corpus"] if cells else []
    rest = sorted({k for r in rows for k in r} - set(head) - {"error", "failed_notebook"})
    return rows, head + rest + ["error", "failed_notebook"]


def _summary(rows: list[dict], keys: list[str], columns: list[str]):
    """Per grid point: n finished seeds and (mean, sd) of every metric column."""
    metric_cols = [c for c in columns if "." in c and not c.endswith(".std")]
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r.get(k) for k in keys), []).append(r)
    out = []
    for point, members in groups.items():
        done = [r for r in members if r["status"] in ("done", "skipped")]
        stats = {}
        for c in metric_cols:
            vals = [float(r[c]) for r in done if isinstance(r.get(c), (int, float))]
            m = sum(vals) / len(vals) if vals else math.nan
            sd = (math.sqrt(sum((v - m) ** 2 for v in vals) / (len(vals) - 1))
                  if len(vals) > 1 else math.nan)
            stats[c] = (m, sd, len(vals))
        out.append({"point": dict(zip(keys, point)), "n": len(done), "n_cells": len(members),
                    "stats": stats})
    return out


def _fmt(m: float, sd: float, n: int = 0) -> str:
    """``mean ± sd [95 % CI of the mean]`` (Student t over the n seeds; no CI for n < 2)."""
    if math.isnan(m):
        return "–"
    if math.isnan(sd) or n < 2:
        return f"{m:.3f}"
    h = float(student_t.ppf(0.975, n - 1)) * sd / math.sqrt(n)
    return f"{m:.3f} ± {sd:.3f} [{m - h:.3f}, {m + h:.3f}]"


def _figure_png(rows: list[dict], key: str, metric: str) -> bytes | None:
    """One sweep curve (:func:`analysis.plots.sweep_curves`) as PNG bytes; None when no row has
    the metric. Module-level so that a Dask worker can draw it (:func:`write_reports`)."""
    fig = plots.sweep_curves(rows, key, metric)
    if fig is None:
        return None
    buf = io.BytesIO()
    fig.savefig(buf, dpi=100, format="png")
    return buf.getvalue()


def write_reports(root: Path, cells: Sequence[Cell], keys: Sequence[str], *,
                  figures: bool = True, client=None) -> dict[str, Path]:
    """``sweep.csv``, ``sweep.md`` and (``figures``) ``figures/sweep_<metric>.png`` from the
    cells' results. ``figures=False`` (a sweep without figures, ``--no-figures``) draws no curves:
    at about 0.3 s a figure, they were most of a finished smoke sweep's report time.

    ``client`` (a ``distributed.Client``, optional): the figures are drawn on its workers, side by
    side, and come back as PNG bytes that this process writes (so a cluster on other machines
    works too) — what :func:`run_sweep` does before it closes the cluster: one after another the
    15 curves of a smoke sweep took ~5 s, ~4 % of a 6-cell sweep on 2 workers. The bytes are
    the same either way (the test suite compares them)."""
    files = SweepLayout(root)
    rows, columns = collect(cells)
    keys = list(keys)
    with open(files.table, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in columns})
    corpora = sorted({c.corpus for c in cells})
    group_keys = (["corpus"] if len(corpora) > 1 else []) + keys  # several speakers: by speaker
    summary = _summary(rows, group_keys, columns)
    files.report.write_text(_markdown(root, summary, group_keys, cells)
                            + "\n" + speaker_summary(rows, keys))
    drawn: dict[str, Path] = {}
    if not figures:
        return drawn
    finished = [r for r in rows if r["status"] in ("done", "skipped")]
    metrics = sorted({c.split(".", 1)[1] for c in columns if c.count(".") == 1
                      and not c.startswith(("coupling", "stage1", "stage2"))})
    jobs = []  # (name, rows, key, metric)
    for corpus in corpora if len(corpora) > 1 else [None]:
        these = [r for r in finished if corpus is None or r.get("corpus") == corpus]
        tag = "" if corpus is None else f"_{_id_value(corpus)}"
        for key in keys:
            if len({repr(r.get(key)) for r in these}) < 2:
                continue
            jobs += [(f"{metric}_vs_{key}{tag}", these, key, metric)
                     for metric in metrics + ["recovery"]]
    if client is not None and len(jobs) > 1:
        pngs = client.gather([client.submit(_figure_png, these, key, metric, pure=False)
                              for _, these, key, metric in jobs])
    else:
        pngs = [_figure_png(these, key, metric) for _, these, key, metric in jobs]
    for (name, *_), png in zip(jobs, pngs):
        if png is None:
            continue
        path = files.figure(f"sweep_{name}.png")
        path.parent.mkdir(exist_ok=True)
        path.write_bytes(png)
        drawn[name] = path
    return drawn


def _markdown(root: Path, summary, keys: list[str], cells: Sequence[Cell]) -> str:
    n_failed = sum(c.status == "failed" for c in cells)
    lines = [f"# Sweep {root.name}", "",
             f"{len(cells)} cells ({len(summary)} grid points × seeds); "
             f"{sum(c.status in ('done', 'skipped') for c in cells)} finished, {n_failed} failed. "
             "Each entry: mean ± sample standard deviation over the seeds that finished "
             "[95 % confidence interval of the mean, Student t] (n = finished seeds). Every system stands beside the controls (`random_labels`: "
             "no prosody; `mean_pose`: no motion; `oracle_labels`: the test recording's own "
             "Stage-I labels); lower ε is better. Each interval is about one system's mean "
             "over seeds; comparing two of them is not a test: intervals that overlap can "
             "still belong to systems that differ, and intervals that do not overlap are no "
             "paired test either. Whether a system beats a control is read from each cell's "
             "paired differences (Table 1's `joint_hmm − X` rows with their intervals, "
             "`differences` in metrics.json).", ""]
    metric_blocks = [("ε_e (euclidean, deg)", "euclidean"), ("ε_m (mahalanobis)", "mahalanobis")]
    order = ("joint_hmm", "iohmm", "random_labels", "mean_pose", "oracle_labels")
    systems = sorted({c.split(".")[0] for s in summary for c in s["stats"]
                      if c.endswith(".euclidean") and c.count(".") == 1},
                     key=lambda name: (order.index(name) if name in order else len(order), name))
    for title, metric in metric_blocks:
        lines += [f"## {title}", "", "| " + " | ".join(keys + ["n"] + systems) + " |",
                  "|" + "---|" * (len(keys) + 1 + len(systems))]
        for s in summary:
            vals = [_fmt(*s["stats"].get(f"{sys_}.{metric}", (math.nan, math.nan, 0)))
                    for sys_ in systems]
            lines.append("| " + " | ".join([str(s["point"][k]) for k in keys] + [str(s["n"])] + vals) + " |")
        lines.append("")
    extra = sorted({c for s in summary for c in s["stats"]
                    if c.startswith(("stage1", "stage2", "coupling"))})
    if extra:
        lines += ["## Recovery of planted patterns and coupling", "",
                  "| " + " | ".join(keys + ["n"] + extra) + " |",
                  "|" + "---|" * (len(keys) + 1 + len(extra))]
        for s in summary:
            vals = [_fmt(*s["stats"].get(c, (math.nan, math.nan, 0))) for c in extra]
            lines.append("| " + " | ".join([str(s["point"][k]) for k in keys] + [str(s["n"])] + vals) + " |")
        lines.append("")
    failed = [c for c in cells if c.status == "failed"]
    if failed:
        lines += ["## Failed cells", "", "| cell | notebook | error |", "|---|---|---|"]
        for c in failed:
            err = (c.error or "").replace("|", "\\|").replace("\n", " ")
            lines.append(f"| {c.id} | {c.notebook or '–'} | {err[:300]} |")
        lines.append("")
    return "\n".join(lines)
