"""Pipeline benchmark (issue 5): the demo main job, synthesis from 60 s of speech, and the full
analysis on a paper-scale demo corpus (3 × 7 min train + 1 × 7 min test, like §5); issue 23's
scale rows.

    python bench/bench_pipeline.py [--repeats 3] [--skip-demo] [--paper-minutes 7]
    python bench/bench_pipeline.py --skip-demo --skip-paper --scale 7,14,28 [--rounds 4] \
        [--vary-seed] [--interleave] [--raw-out F] [--hour] [--synth-minutes 10]
    python bench/bench_pipeline.py --from-raw bench/raw/session15_scale_wall.json --clock wall
    python bench/bench_pipeline.py --from-raw A.json,B.json   # two runs' rounds pooled

Prints the environment first (CPUs the process may use, cgroup quota, SIMD flags, the BLAS
libraries and the kernel each chose, thread variables, numba's threads / threading layer / target
CPU / cache: :func:`_report.environment`), so that two boxes' timings can be told apart, then a
markdown table (median of the repeats). Scale rows (issue 23):

* ``--scale M1,M2,...``: the analysis of :func:`analyse` (every step, the coupling's shift null
  and the bootstrap included) on the demo at 4 × Mi minutes, each size in a fresh process (peak
  RSS per size, ``ru_maxrss``), one run per size; then the time ratio per doubling of every step
  (target ≤ 2.2: linear cost). A step shorter than 3 s (:data:`REPEAT_BELOW_S`) at the smallest
  size (its first run, or its second where the first is longer: first calls) is rerun within the run at every size, ``--step-repeats`` (5) runs in all, and its row is
  the fastest of them (the median until session 21): one sample of a sub-second step on a shared
  box moves by ±25 %, so its ratio per doubling was noise; and this box's speed switches between
  two levels ~1.5× apart from one run of a few seconds to the next, so that the median of five
  runs at one size could sit at one level and the next size's at the other (session 21: the
  evaluation of ``prosody_regression`` at 28 min, 0.70 / 1.05 / 0.70 / 1.00 s in four rounds).
  The fastest run is the code's cost with the least interference (as ``timeit`` advises). The set of rerun steps is chosen once, so that a step is measured the same
  way at every size (a one-time cost, such as sklearn's import in a variant's first training, is
  one run of five, outside the median, at every size). The whole-analysis rows leave the reruns
  out. ``--rounds 4`` runs the sizes four times, ascending, then descending (``--order
  alternate``, the default; ``ascending``: sessions 8–14's order), and reports each figure's
  median over the rounds and each ratio per doubling as the median of the rounds' own ratios
  (:func:`paired_ratios`: what a round shares, the box's speed that quarter of an hour and the
  speaker, cancels in its ratios); ``--raw-out F`` keeps every round's figures. ``--vary-seed``:
  round r analyses the demo speaker of seed r (corpus and analysis seed), so that each size's
  median is over three speakers' data rather than three runs of one: an EM fit's iteration count
  and early stopping's epochs are properties of the data (one corpus per size is one draw of
  them), and a ratio per doubling of one draw each measures the draws as much as the cost's
  growth. Before every run the box speed probe (``_report.box_speed_ms``: one fixed fit) is taken;
  its row's ratios are the box's drift between the runs a step's ratio compares. The paper-scale
  table runs every step once (what a user pays, first calls included). ``7,14,28`` gives the
  issue's 28, 56 and 112 minutes of speech; a step that grows faster shows at ``1,2,4`` already.
  Γ_gp and the IOHMM are fitted side by side (``models.train_stage2``, as notebook 03), Λ_g and
  Λ_p too (``models.train_stage1``, notebook 02); Γ_gp's EM iterations (restarts and move
  candidates) are counted, and Γ_gp is fitted once more on its own, outside the total, for its
  time per iteration: the count varies with the data, the cost per iteration is what must be
  linear. Λ_g and Λ_p get the same row (a warm start of the fitted model, :data:`PER_ITER_N`
  iterations, outside the total, on the E-step threads the pipeline gives each:
  :func:`stage1_per_iteration`), ``joint_hmm_lag``'s training its E-steps and ms per E-step
  (:func:`step3_variants`), and ``neural`` its ms per epoch (early stopping decides the epochs).
  ``--interleave`` runs each round as one process that holds the sizes side by side and runs
  every step at each size in turn before the next step (:func:`interleaved_sizes`, the order of
  :func:`step_order`): a step's runs at the three sizes then lie seconds to a minute apart, not
  a quarter of an hour, so a box whose speed drifts 2× between runs (session 19) puts less of
  that into the ratios; no peak RSS per size there (run without it for those). After the
  verdict, each time row's ratios with a 95 % interval (:func:`median_interval`, a percentile
  bootstrap of the median over the rounds, seeded): a row whose interval lies above 2.2 grows
  faster on this evidence, one whose interval crosses 2.2 is not decided by these rounds (one
  8-round run of session 25 moved a median ratio by 0.38 against session 23's on the same
  seeds and the same EM iterations).
* ``--hour``: ``run_pipeline`` (notebooks 00 → 05, what ``analysis run`` does) on the demo at
  4 × 15 min, wall time and the kernels' peak RSS (target < 5 min on 2 cores), then each
  notebook's wall and CPU seconds (its kernel's, ffmpeg included) and the slowest cells.
* ``--synth-minutes 10``: ``python -m analysis synthesize`` on 10 min of speech as a fresh process
  (start, imports, model loading, prosody and synthesis included), real-time factor and peak RSS
  (targets ≥ 50× real time, < 1 GB), with models trained at 4 × 1 min.

Times are wall seconds with the CPU seconds of the process beside them (on a shared box the CPU
time is the steadier figure). The prosody row runs as notebook 01 does, one recording per CPU in
worker processes from 10 min of audio on (:func:`~analysis.features.prosody.extract_prosody_many`);
``--clock cpu`` counts their CPU seconds too. The demo corpora are built in a temporary data
directory (removed at exit), so the project's cache is not touched.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from analysis import models
from analysis.corpus.manifest import load_manifest
from analysis.demo import build_demo_corpus
from analysis.evaluation.beyond import beyond_systems
from analysis.evaluation.coupling import coupling_diagnostic
from analysis.evaluation.registry import system_names
from analysis.evaluation.table1 import (HeldOutRecording, collect_system_draws, differences,
                                        evaluate_systems, fit_fixed_cca_weights)
from analysis.features.gesture import gesture_features
from analysis.features.prosody import ProsodyFeatures, extract_prosody_many, to_gesture_rate
from analysis.models.variants import VARIANTS, train_step3
from analysis.synthesis.generate import synthesize
from analysis.workflow.pipeline import run_pipeline

sys.path.insert(0, str(Path(__file__).parent))
from _report import (CompileTimer, EStepTimer, box_speed_ms, cpu_model, cpu_share, cpu_times,  # noqa: E402
                     environment, malloc_setup, probe_line, scratch_dir)

#: numba's compilations in this process (started by :func:`main`): a cold cache's cost shows as
#: its own row of :func:`analyse`, instead of hiding in the first steps that call a kernel
COMPILES = CompileTimer()


def _cpu_with_workers() -> float:
    """CPU seconds of this process plus its finished children (the prosody step's workers)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + r.ru_utime + r.ru_stime


#: the clock of the per-step rows: wall (default) or CPU seconds (``--clock cpu``: this process's
#: threads and its finished worker processes)
CLOCKS = {"wall": time.perf_counter, "cpu": _cpu_with_workers}
_CLOCK = ["wall"]


def _now() -> float:
    return CLOCKS[_CLOCK[0]]()


#: runs of a rerun step: 1 (the paper-scale table: what a user pays, first calls included) or
#: ``--step-repeats`` in the ``--scale`` children
_REPEATS = [1]
#: in the ``--scale`` rows the smallest size reruns every step shorter than this (seconds on the
#: step clock); the larger sizes rerun the same steps (their keys, passed in this variable), so a
#: step is measured the same way at every size. 3 s since session 22 (2 s before): the evaluation
#: of the 7 systems (2.4 s at 28 minutes) and Γ_gp + IOHMM (2.5 s) ran once per size, and the
#: evaluation on one test recording of 28 minutes per recording read 6.02, 9.00 and 9.26 s in
#: three runs of one process (the same bundle; 1.73–2.21 s and 3.21–3.93 s at 7 and 14 minutes)
REPEAT_BELOW_S = 3.0
_REPEAT_ENV = "BENCH_PIPELINE_RERUN_STEPS"
#: wall and CPU seconds spent in reruns (taken out of a size's whole-analysis figures), and the
#: keys of the steps rerun
_RERUNS = [0.0, 0.0]
_RERUN_KEYS: list[str] = []
#: whether each step is rerun, as its first run in this process decided (without
#: ``_REPEAT_ENV``): the sizes of an ``--interleave`` child rerun the same steps
_DECIDED: dict[str, bool] = {}
#: the size running now over the smallest size of this process (an ``--interleave`` child sets
#: it before each size's step; 1 elsewhere): a step decided at a larger size, which ran it
#: first, compares its run with :data:`REPEAT_BELOW_S` times this, the threshold's equivalent
#: for a linear cost. Since session 23: in its first run a step that ran the sizes descending
#: (Γ_gp + IOHMM: 2.1 s at 28 min, 9.1 s at 112) was decided at 112 minutes, and ran once.
_SIZE_SCALE = [1.0]


#: what a rerun step's row reports of its runs (recorded with every result: the raw files of
#: sessions 15–20 hold medians)
RERUN_ESTIMATE = "fastest"


def _timed(key: str, fn):
    """``(fn(), seconds)`` of the step ``key`` on the step clock. A rerun step (see
    :data:`REPEAT_BELOW_S`) is run ``_REPEATS`` times in all and the fastest run is reported
    (:data:`RERUN_ESTIMATE`; the module docstring says why); the first run's result is returned
    (every step is seeded: the reruns compute the same).

    Which steps are rerun is the parent's list (``_REPEAT_ENV``) or, without it, decided by the
    step's first size in this process: rerun if its first run is under the threshold, and where
    it is not, if a second run is (since session 23: a first run pays first calls, imports and
    numba's cache loads, and in session 22 that put the 7 systems' evaluation, 2.1 s at 28
    minutes, and Γ_gp + IOHMM, 2.3 s, over 3 s, so that they ran once per size). The threshold
    is for the smallest size; where a larger one decides (``--interleave`` runs some steps'
    sizes descending), it is scaled by the sizes' ratio (:data:`_SIZE_SCALE`)."""
    t0 = _now()
    out = fn()
    runs = [_now() - t0]
    if _REPEATS[0] <= 1:
        return out, runs[0]
    w0, c0 = time.perf_counter(), _cpu_with_workers()
    chosen = os.environ.get(_REPEAT_ENV)
    if chosen is not None:
        rerun = key in json.loads(chosen)
    elif key in _DECIDED:  # decided at an earlier size of this process
        rerun = _DECIDED[key]
    else:  # decided here, for every size that runs in this process, on the step's steady cost
        limit = REPEAT_BELOW_S * _SIZE_SCALE[0]
        if runs[0] >= limit:  # a first run pays first calls: decide on a second
            t0 = _now()
            fn()
            runs.append(_now() - t0)
        rerun = _DECIDED[key] = runs[-1] < limit
    if rerun:
        if key not in _RERUN_KEYS:
            _RERUN_KEYS.append(key)
        while len(runs) < _REPEATS[0]:
            t0 = _now()
            fn()
            runs.append(_now() - t0)
    _RERUNS[0] += time.perf_counter() - w0
    _RERUNS[1] += _cpu_with_workers() - c0
    # a step not rerun reports its first run, as at every other size (a deciding second run is
    # left out of the row and, as a rerun, of the whole-analysis figures)
    return out, (min(runs) if rerun else runs[0])


def _machine() -> str:
    return (f"{platform.machine()}, {os.cpu_count()} CPUs ({cpu_model()}), "
            f"Python {platform.python_version()}")


def analyse(corpus, seed: int = 0, n_draws: int = 10) -> dict[str, float]:
    """The computations of notebooks 01–05 as library calls; seconds per step."""
    t: dict = {}
    for _ in analysis_steps(corpus, t, seed=seed, n_draws=n_draws):
        pass
    return t


def em_iterations(model) -> int:
    """EM iterations a fitted :class:`~analysis.hmm.parallel.ParallelHMM` ran: its restarts'
    and its move candidates' (public records ``restarts_`` and ``moves_``; 0 where absent)."""
    return (sum(int(r["n_iter"]) for r in getattr(model, "restarts_", []))
            + sum(int(m.get("n_iter", 0)) for m in getattr(model, "moves_", [])))


def moves_won(model) -> int:
    """Merge–split move candidates a fitted :class:`~analysis.hmm.parallel.ParallelHMM` accepted
    (public record ``moves_``; 0 where absent). Each one won adds a round of candidates and its
    own EM run to the fit: in session 24, Λ_p on seed 22 won none at 14 minutes per recording and
    5 at 28, and its EM iterations went 130 → 288."""
    return sum(bool(m.get("accepted")) for m in getattr(model, "moves_", []))


def analysis_steps(corpus, t: dict, seed: int = 0, n_draws: int = 10, per_iteration=None):
    """:func:`analyse` one step at a time: a generator that fills ``t`` (seconds per step, as
    :func:`analyse` returns it) and yields after each step, so that ``--interleave`` can run the
    sizes' analyses side by side, step by step. ``per_iteration``: called as
    ``per_iteration(t, Λ_g, Λ_p, f^g, f^p)`` to fill Λ_g's and Λ_p's per-iteration rows
    (:class:`SideBySideStage1`); None: :func:`stage1_per_iteration` here."""
    compiled0 = (COMPILES.seconds, COMPILES.count)
    recs = list(corpus.recordings)  # as notebook 01: one recording per CPU from 10 min of audio
    feats, t["prosody features"] = _timed("prosody", lambda: extract_prosody_many(
        [r.audio_path for r in recs], [np.random.default_rng([seed, i]) for i in range(len(recs))]))
    pf = dict(zip([r.id for r in recs], feats))
    ang = {r.id: r.load_pose()[0] for r in corpus.train + corpus.test}
    yield
    fps = models.gesture_rate(corpus.train + corpus.test)
    # as notebook 02: Λ_g and Λ_p side by side (train_stage1), the same models as in a row
    (lg, lp), t["Λ_g + Λ_p side by side (5×10, 5×5, full)"] = _timed("stage1", lambda: models.train_stage1(
        [ang[r.id] for r in corpus.train], [pf[r.id].features for r in corpus.train], fps=fps,
        gesture=dict(random_state=seed), prosody_model=dict(random_state=seed)))
    yield
    lab, t["Stage-I labels"] = _timed("labels", lambda: {
        r.id: (lg.branch_labels(gesture_features(ang[r.id])),
               models.prosody_labels_at_gesture_rate(lp, pf[r.id].features, ang[r.id].shape[0],
                                                     fps=fps))
        for r in corpus.train + corpus.test})
    yield
    # as notebook 03: Γ_gp and the IOHMM side by side (train_stage2), the same models as in a row
    (gg, io), t["Γ_gp (6×4) + IOHMM (24) side by side"] = _timed("stage2", lambda: models.train_stage2(
        [models.joint_label_stream(*lab[r.id]) for r in corpus.train],
        [lab[r.id][1] for r in corpus.train], [lab[r.id][0] for r in corpus.train],
        n_gesture=5, n_prosody=5, joint=dict(random_state=seed), iohmm=dict(random_state=seed)))
    yield
    # EM iterations of the restarts and of the move candidates (public records): the fit's cost
    # is iterations × cost per iteration, and only the second must be linear in the frames
    gg_iter = em_iterations(gg)
    bundle = models.ModelBundle(
        lg, lp, gg, io, {}, fps, np.concatenate([ang[r.id] for r in corpus.train]).mean(0).tolist(),
        models.label_statistics([lab[r.id][0] for r in corpus.train], 5))
    held = {r.id: HeldOutRecording(r.id, ang[r.id], pf[r.id].features, pf[r.id].rate,
                                   pf[r.id].active) for r in corpus.train + corpus.test}
    train, tests = [held[r.id] for r in corpus.train], [held[r.id] for r in corpus.test]
    res, sec = _timed("evaluation", lambda: evaluate_systems(bundle, tests, train=train,
                                                             n_draws=n_draws, seed=seed))
    t[f"evaluation ({len(res['systems'])} systems × {n_draws} draws, with bootstrap)"] = sec
    yield
    t["total"] = sum(t.values())
    t["Γ_gp: EM iterations (restarts + moves)"] = float(gg_iter)
    # Λ_g's and Λ_p's too: their fit runs once per size, so its seconds carry these counts (in
    # session 23's second run its 28 → 56 ratios were 1.56–3.60 with each iteration linear)
    t["Λ_g: EM iterations (restarts + moves)"] = float(em_iterations(lg))
    t["Λ_p: EM iterations (restarts + moves)"] = float(em_iterations(lp))
    t["Λ_g: moves won"] = float(moves_won(lg))
    t["Λ_p: moves won"] = float(moves_won(lp))
    t["IOHMM: EM iterations"] = float(len(io.monitor_) - 1)
    # Γ_gp once more on its own (outside the total): its time per EM iteration, the figure whose
    # growth with the frames must be linear (the iteration count varies with the data)
    _, sec = _timed("gamma_gp_alone", lambda: models.train_joint_model(
        [models.joint_label_stream(*lab[r.id]) for r in corpus.train], n_gesture=5, n_prosody=5,
        random_state=seed))
    t["Γ_gp alone: ms per EM iteration"] = 1e3 * sec / max(1, gg_iter)
    yield
    # Λ_g and Λ_p: their cost per EM iteration on their own (outside the total), as Γ_gp's: a
    # warm start from the fitted model, a fixed number of iterations, no moves
    fg1, fp1 = [gesture_features(ang[r.id]) for r in corpus.train], [pf[r.id].features for r in corpus.train]
    if per_iteration is None:
        t.update(stage1_per_iteration(lg, lp, fg1, fp1))
    else:
        per_iteration(t, lg, lp, fg1, fp1)
    del fg1, fp1
    yield
    t.update(coupling_and_bootstrap(bundle, lab, held, corpus, seed, n_draws))
    yield
    t.update(step3_variants(bundle, lab, held, corpus, seed, n_draws))
    yield
    t.update(neural_baseline(bundle, held, corpus, seed, n_draws, total=t["total"]))
    yield
    # inside the steps above (outside the total): a cold cache (fresh clone, new container,
    # unwritable cache folder) puts seconds of compilation into the first repeat's fits
    t["numba: compiling within the steps (cache misses), s"] = COMPILES.seconds - compiled0[0]
    t["numba: kernels compiled (cache misses)"] = float(COMPILES.count - compiled0[1])
    t["_bundle"] = bundle  # type: ignore[assignment]
    t["_prosody"] = pf     # type: ignore[assignment]


#: EM iterations of each warm-started fit in :func:`stage1_per_iteration`
PER_ITER_N = 6
#: warm starts per model in :func:`stage1_per_iteration`, of which the median is the row: one
#: warm start of Λ_p on 112 minutes (~2 s) took 267–516 ms per iteration in runs a minute apart,
#: and two back to back at 56 minutes 123 and 235 ms (session 17, the Zen 5 box)
PER_ITER_REPEATS = 5


def stage1_per_iteration(lg, lp, feats_g, feats_p) -> dict:
    """ms per EM iteration of Λ_g and of Λ_p, each on its own with the E-step threads the
    pipeline gives it (:func:`analysis.models.stage1.train_stage1` fits the two side by side,
    Λ_g on ``threads − threads // 2`` and Λ_p on ``threads // 2`` of the E-step's threads; all of
    them when there is one): a copy of the fitted model warm-started (``fit(init="given")``) for
    :data:`PER_ITER_N` iterations, never converging, without moves, :data:`PER_ITER_REPEATS`
    times (a fresh copy each), the median of their ms per iteration. The fits' iteration counts
    vary with the data (restarts, move candidates, convergence); the cost per iteration is what
    must be linear in the frames. (On both threads Λ_p's iteration grows faster between 28 and
    56 min on this 2-core box, 2.43 at session 11: two sequences' passes then leave the L3 cache;
    ``bench_estep.py`` measures any thread count.) One size: :func:`stage1_per_iteration_sizes`."""
    return stage1_per_iteration_sizes({0: (lg, lp, feats_g, feats_p)})[0][0]


def _stage1_threads() -> dict[str, int]:
    from analysis.hmm.em import thread_count

    threads = thread_count("numba", None)
    return ({"Λ_g": threads - threads // 2, "Λ_p": threads // 2} if threads >= 2
            else {"Λ_g": threads, "Λ_p": threads})


def stage1_per_iteration_sizes(fits: dict, rnd: int = 0) -> tuple[dict, dict]:
    """:func:`stage1_per_iteration` for several sizes at once, their warm starts in turn.

    ``fits``: ``{size: (Λ_g, Λ_p, f^g list, f^p list)}``. For each model, warm start i is run at
    every size before warm start i + 1, the sizes ascending and descending in turn
    (:func:`step_order`, from round ``rnd``): the sizes' warm starts then lie seconds apart, not
    the minute that a step of ``--interleave`` takes at three sizes. This box's speed switches
    between two levels ~1.5× apart from one run of a few seconds to the next (session 21: the
    pipeline's own Λ_g at 28 min per recording, 844–1525 ns per frame in consecutive E-steps;
    steadily the slow level with the other core busy), and a minute apart one size can sit at
    one level and the next at the other. Returns ``({size: rows}, {size: (wall s, CPU s) of its
    warm starts})``; the rows' keys are :func:`stage1_per_iteration`'s."""
    from analysis.hmm.parallel import ParallelHMM

    share = _stage1_threads()
    sizes = sorted(fits)
    rows = {m: {} for m in sizes}
    spent = {m: [0.0, 0.0] for m in sizes}
    for j, name in enumerate(("Λ_g", "Λ_p")):
        per_iter = {m: [] for m in sizes}
        with tempfile.TemporaryDirectory() as d:  # copies (the model holds its backend module)
            for i, m in enumerate(sizes):
                fits[m][j].save(Path(d) / f"m{i}")
            for rep in range(PER_ITER_REPEATS):
                for m in step_order(sizes, rep, rnd):
                    model = ParallelHMM.load(Path(d) / f"m{sizes.index(m)}")
                    model.max_iter, model.tol, model.moves = PER_ITER_N, -np.inf, ()
                    model.n_jobs = share[name]
                    w0, c0, t0 = time.perf_counter(), _cpu_with_workers(), _now()
                    model.fit(fits[m][2 + j], init="given")
                    per_iter[m].append(1e3 * (_now() - t0) / max(1, model.n_iter_))
                    spent[m][0] += time.perf_counter() - w0
                    spent[m][1] += _cpu_with_workers() - c0
        n = share[name]
        for m in sizes:
            rows[m][f"{name} alone: ms per EM iteration ({n} E-step thread{'s' if n > 1 else ''}, "
                    f"as in the pipeline; median of {PER_ITER_REPEATS} warm starts)"] = \
                statistics.median(per_iter[m])
    return rows, {m: tuple(v) for m, v in spent.items()}


class SideBySideStage1:
    """The ``per_iteration`` hook of :func:`analysis_steps` under ``--interleave``: each size's
    generator hands its fitted Λ_g and Λ_p over; when the last size has, the warm starts of all
    sizes run in turn (:func:`stage1_per_iteration_sizes`) and every size's rows go into its
    ``t``. ``moved``: the wall and CPU seconds of the other sizes' warm starts, spent inside the
    last size's step, for :func:`interleaved_sizes` to give back to them."""

    def __init__(self, n_sizes: int, rnd: int = 0):
        self.n_sizes, self.rnd = n_sizes, rnd
        self.pending: list = []
        self.moved: dict[int, tuple[float, float]] = {}

    def __call__(self, t: dict, lg, lp, feats_g, feats_p) -> None:
        self.pending.append((t, (lg, lp, feats_g, feats_p)))
        if len(self.pending) < self.n_sizes:
            return
        # the sizes' frame counts order them (a size's key must sort as its length does)
        order = sorted(self.pending, key=lambda e: sum(len(x) for x in e[1][2]))
        rows, spent = stage1_per_iteration_sizes({i: e[1] for i, e in enumerate(order)}, self.rnd)
        for i, (tk, _) in enumerate(order):
            tk.update(rows[i])
            if tk is not t:
                self.moved[id(tk)] = spent[i]
        self.pending = []


def step3_variants(bundle, lab, held, corpus, seed: int, n_draws: int) -> dict:
    """Issue 11's speed rows: what each step-iii variant adds to the analysis — its training on
    the training split, plus its evaluation (the variant and its shifted control × ``n_draws``,
    with the bootstrap of V − V_shifted). Target: each < 10 % of the paper-scale total.
    ``joint_hmm_lag`` also gets its training's E-steps (:meth:`analysis.hmm.em.EM.e_step` calls,
    counted while it trains: one per EM iteration of its warm starts, their first E-steps
    included) and the ms per E-step (the E-steps' own time, ``_report.EStepTimer``), the figure
    that must be linear in the frames. (Until session 19 the row divided the whole training by
    the E-steps, so its setup, spread over 8 E-steps at 112 minutes and 20 at 56, grew the row
    2.4× per doubling.) Since session 22 the row is the median E-step of a training, the fastest
    such median over the step's reruns (as the step's own row), and where the lag of strongest
    coupling is 0 — Γ_gp is then reused and no EM runs: the row was nan, in two of four rounds
    at 112 minutes in session 21, so that its ratio came from one round — the E-steps of an
    extra warm start at a lag of 1 frame, outside the step's timing: an E-step's work does not
    depend on the lag (T − lag frames per recording)."""
    tr = [r.id for r in corpus.train]
    pros_g = [to_gesture_rate(held[k].prosody, n_frames=held[k].angles.shape[0],
                              dst_rate=bundle.fps, kind="features") for k in tr]
    fg = [gesture_features(held[k].angles) for k in tr]
    t, parts = {}, {}
    for v in VARIANTS:
        timers = []  # one per training run; the last one's E-steps are the row's

        def train(v=v):
            timers.append(EStepTimer())
            with timers[-1]:
                return train_step3(
                    [lab[k][0] for k in tr], [lab[k][1] for k in tr], pros_g, fg, n_gesture=5,
                    n_prosody=5, variants=(v,), random_state=seed,
                    gamma_gp=bundle.gamma_gp)  # Γ_gp_lag warm-started (issue 11)

        parts[v], train_s = _timed(f"{v}: training", train)
        n_e = len(timers[-1].ms)
        if v == "joint_hmm_lag" and parts[v].lag == 0:  # no EM ran: a warm start at lag 1
            timers = [EStepTimer()]
            with timers[0]:
                train_step3([lab[k][0] for k in tr], [lab[k][1] for k in tr], pros_g, fg,
                            n_gesture=5, n_prosody=5, variants=(v,), random_state=seed,
                            gamma_gp=bundle.gamma_gp, lag=1)
        e_ms = min((statistics.median(tm.ms) for tm in timers if tm.ms), default=float("nan"))
        bundle.step3 = parts[v]
        _, eval_s = _timed(f"{v}: evaluation", lambda: evaluate_systems(
            bundle, [held[r.id] for r in corpus.test], train=[held[k] for k in tr],
            n_draws=n_draws, seed=seed, systems=beyond_systems((v,), paper=False)))
        t[f"{v}: training"] = train_s
        t[f"{v}: evaluation (+ shifted, × {n_draws} draws)"] = eval_s
        t[f"{v}: **added in all** (target < 10 % of total)"] = train_s + eval_s
        if v == "joint_hmm_lag":
            # its warm starts' iteration counts vary with the data (as Γ_gp's): the cost per
            # E-step must be linear (at lag 0 a lag-1 warm start's, see the docstring)
            t[f"{v}: training, E-steps"] = float(n_e)
            t[f"{v}: training, ms per E-step (median; at lag 0 a lag-1 warm start's)"] = e_ms
    bundle.step3 = None
    return t


# ---------------------------------------------------------------- issue 24: the neural baseline


def neural_baseline(bundle, held, corpus, seed: int, n_draws: int, total: float | None = None
                    ) -> dict:
    """Issue 24's speed rows: training ``neural`` on the training split (wall and CPU seconds;
    target < 60 s at paper scale on 2 cores), its evaluation (``neural`` + ``neural_shifted`` ×
    ``n_draws``, with the bootstrap), and the share of both in the paper-scale analysis
    (``total``: the analysis' total without the issue-8/11 extras). The bundle is left without
    the network."""
    from analysis.models.neural import train_neural  # this bench's rows only: keeps its imports

    tr = [r.id for r in corpus.train]
    pros_g = [to_gesture_rate(held[k].prosody, n_frames=held[k].angles.shape[0],
                              dst_rate=bundle.fps, kind="features") for k in tr]
    fg = [gesture_features(held[k].angles) for k in tr]
    t = {}
    t0, c0 = time.perf_counter(), time.process_time()
    net = train_neural(pros_g, fg, random_state=seed)
    t["neural: training (target < 60 s)"] = time.perf_counter() - t0
    t["neural: training, CPU s"] = time.process_time() - c0
    t["neural: epochs run (early stopping)"] = float(net.history_["epochs"])
    # early stopping decides the epochs; the cost per epoch is what must be linear in the frames
    t["neural: ms per epoch"] = 1e3 * t["neural: training (target < 60 s)"] / max(1.0, t["neural: epochs run (early stopping)"])
    bundle.neural = net
    _, t[f"neural: evaluation (+ shifted, × {n_draws} draws)"] = _timed(
        "neural: evaluation", lambda: evaluate_systems(
            bundle, [held[r.id] for r in corpus.test], train=[held[k] for k in tr],
            n_draws=n_draws, seed=seed, systems=beyond_systems(("neural",), paper=False)))
    added = t["neural: training (target < 60 s)"] + t[f"neural: evaluation (+ shifted, × {n_draws} draws)"]
    t["neural: **added in all**"] = added
    if total:
        t["neural: share of the analysis' total (%)"] = 100.0 * added / total
    bundle.neural = None
    return t


# ---------------------------------------------------------------- end of issue 24's rows


def coupling_and_bootstrap(bundle, lab, held, corpus, seed: int, n_draws: int) -> dict:
    """Issue 8's speed row: the coupling diagnostic (500 shifts) and the bootstrap of the paired
    differences (1000 replicates, every system), timed apart from the synthesis they follow."""
    def inp(r):
        h = held[r.id]
        return {"id": r.id, "gesture_labels": lab[r.id][0], "prosody_labels": lab[r.id][1],
                "angles": h.angles, "prosody": h.prosody, "active": h.active}

    t = {}
    _, t["coupling diagnostic (500 shifts)"] = _timed("coupling", lambda: coupling_diagnostic(
        [inp(r) for r in corpus.train], [inp(r) for r in corpus.test], fps=bundle.fps,
        n_shifts=500, seed=seed))
    systems = system_names(default_only=True)
    weights = fit_fixed_cca_weights([held[r.id] for r in corpus.train], fps=bundle.fps)
    collected = [collect_system_draws(bundle, held[r.id], index=i, weights=weights,
                                      systems=systems, n_draws=n_draws, seed=seed)
                 for i, r in enumerate(corpus.test)]
    _, t["bootstrap of the paired differences (1000 replicates)"] = _timed(
        "bootstrap", lambda: differences(collected, systems, n_boot=1000, fps=bundle.fps, seed=seed))
    t["coupling diagnostic + bootstrap (issue 8 target < 5 s)"] = sum(t.values())
    return t


def _peak_rss_mb() -> float:
    """This process's peak RSS (MB): ``VmHWM`` of /proc/self/status. Not ``ru_maxrss``: Linux
    carries the parent's resident size at fork into a child's ``ru_maxrss`` (the bench process
    held 2.4 GB when it started ``synthesize``, which then reported 2487 MB for a 537 MB run)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: kB


#: the row of :func:`warm_neural`'s seconds in a scale child's results
WARM_ROW = "neural: torch's import and a first training (once per process, before the steps), s"


def warm_neural() -> float:
    """Import torch and train a tiny ``neural`` model (2 × 600 frames of noise, 1 epoch), once,
    before a scale child's timed steps; returns its wall seconds (:data:`WARM_ROW`).

    ``neural``'s training imports torch late (``analysis.models.neural``), and torch's first
    training in a process pays its set-up once (~1 s here, besides the import's ~1.5 s). Under
    ``--interleave`` that fell on whichever size ran the step first, 4 × 28 minutes in rounds 2, 4,
    6 and 8 and 4 × 112 in rounds 1, 3, 5 and 7 (:func:`step_order`): in session 22's first run
    the ms per epoch grew 2.20–2.61 from 56 to 112 minutes in the odd rounds and 1.60–2.04 in the
    even ones, and the training's row 2.63 (28 → 56: 1.43). A once-per-process cost is not a cost
    of the speech's length; the paper-scale table (:func:`analyse`) still pays it in its step,
    as a user's run does."""
    from analysis.models.neural import train_neural

    t0 = time.perf_counter()
    r = np.random.default_rng(0)
    train_neural([r.standard_normal((600, 3)) for _ in range(2)],
                 [r.standard_normal((600, 6)) for _ in range(2)], random_state=0, max_epochs=1)
    return time.perf_counter() - t0


def one_size(minutes: float, seed: int = 0, n_draws: int = 10) -> dict:
    """The analysis at 4 × ``minutes`` in this (fresh) process: seconds per step, peak RSS
    (torch warmed up first, :func:`warm_neural`)."""
    corpus = load_manifest(build_demo_corpus(seed=seed, duration_s=60.0 * minutes))
    warm = warm_neural()
    w0, c0 = time.perf_counter(), _cpu_with_workers()
    t = analyse(corpus, seed=seed, n_draws=n_draws)
    steps = {k: v for k, v in t.items() if not k.startswith("_")}
    steps[WARM_ROW] = warm
    return {"minutes": 4 * minutes, "steps": steps,
            "wall": time.perf_counter() - w0 - _RERUNS[0],
            "cpu": _cpu_with_workers() - c0 - _RERUNS[1], "peak_rss_mb": _peak_rss_mb(),
            "step_repeats": _REPEATS[0], "rerun": _RERUN_KEYS, "rerun_estimate": RERUN_ESTIMATE}


def step_order(sizes: list[float], step: int, rnd: int) -> list[float]:
    """The sizes' order for step ``step`` (0-based) of an ``--interleave`` child of round
    ``rnd``: ascending and descending in turn from step to step, round 1 starting ascending and
    round 2 descending, and so on. Each size then runs first, in the middle and last as often as
    the others over the steps, so a steady drift of the box within the child falls on the
    sizes alike."""
    up = sorted(sizes)
    return up if (step + rnd) % 2 == 0 else up[::-1]


def interleaved_sizes(sizes: list[float], seed: int = 0, n_draws: int = 10, rnd: int = 0
                      ) -> list[dict]:
    """The analysis at 4 × every size of ``sizes`` in this (fresh) process, side by side: each
    step at every size in turn (:func:`step_order`), then the next step. A step's runs at the
    sizes lie seconds to a minute apart, not a quarter of an hour as in a round of per-size
    processes, so the box's drift weighs less in its ratios. Results as :func:`one_size`'s, one per
    size, without a peak RSS (the sizes share the process: nan); a size's wall and CPU seconds
    are those of its own steps, reruns left out. Λ_g's and Λ_p's per-iteration warm starts go
    further: the sizes' in turn, warm start by warm start (:class:`SideBySideStage1`), each
    size's seconds counted to it. torch is warmed up first (:func:`warm_neural`), its seconds
    every size's :data:`WARM_ROW`."""
    sizes = sorted(sizes)
    corpora = {m: load_manifest(build_demo_corpus(seed=seed, duration_s=60.0 * m)) for m in sizes}
    warm = warm_neural()  # torch's once-per-process set-up, before any size's steps
    t = {m: {} for m in sizes}
    stage1 = SideBySideStage1(len(sizes), rnd)  # Λ_g's and Λ_p's warm starts: the sizes in turn
    gens = {m: analysis_steps(corpora[m], t[m], seed=seed, n_draws=n_draws, per_iteration=stage1)
            for m in sizes}
    size_of = {id(t[m]): m for m in sizes}
    wall = dict.fromkeys(sizes, 0.0)
    cpu = dict.fromkeys(sizes, 0.0)
    live, step = set(sizes), 0
    while live:
        for m in step_order(sizes, step, rnd):
            if m not in live:
                continue
            r0, w0, c0 = list(_RERUNS), time.perf_counter(), _cpu_with_workers()
            _SIZE_SCALE[0] = m / sizes[0]  # a step decided here: its threshold at this size
            try:
                next(gens[m])
            except StopIteration:
                live.discard(m)
            finally:
                _SIZE_SCALE[0] = 1.0
            wall[m] += time.perf_counter() - w0 - (_RERUNS[0] - r0[0])
            cpu[m] += _cpu_with_workers() - c0 - (_RERUNS[1] - r0[1])
            for key, (w, c) in stage1.moved.items():  # other sizes' warm starts, run in m's step
                wall[size_of[key]] += w
                cpu[size_of[key]] += c
                wall[m] -= w
                cpu[m] -= c
            stage1.moved.clear()
        step += 1
    return [{"minutes": 4 * m, "steps": {**{k: v for k, v in t[m].items() if not k.startswith("_")},
                                         WARM_ROW: warm},
             "wall": wall[m], "cpu": cpu[m], "peak_rss_mb": float("nan"),
             "step_repeats": _REPEATS[0], "rerun": list(_RERUN_KEYS),
             "rerun_estimate": RERUN_ESTIMATE} for m in sizes]


#: a fresh Python process that runs ``body`` and reports its peak RSS on stderr: its own VmHWM
#: or a child's (a notebook kernel) ru_maxrss, whichever is larger (a kernel's ru_maxrss starts
#: from this small process's size at fork, see :func:`_peak_rss_mb`)
_WRAP = ("import resource, runpy, sys\ntry:\n    {body}\nfinally:\n"
         "    hwm = [int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM:')]\n"
         "    r = max(hwm + [resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss])\n"
         "    print(f'PEAK_RSS_KB {r}', file=sys.stderr)\n")


#: CPU seconds (user + system) of the last :func:`_child` and its descendants
_CHILD_CPU = [float("nan")]


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _child(body: str, args: list[str]) -> tuple[subprocess.CompletedProcess, float, float]:
    """Run ``body`` (Python) in a fresh process with ``args``: wall seconds, peak RSS in MB (its
    CPU seconds go to ``_CHILD_CPU``)."""
    cmd = [sys.executable, "-c", _WRAP.replace("{body}", body), *args]
    t0, c0 = time.perf_counter(), _children_cpu()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    _CHILD_CPU[0] = _children_cpu() - c0
    if proc.returncode:
        raise SystemExit(f"{body} {' '.join(args)} failed:\n{proc.stdout[-2000:]}\n"
                         f"{proc.stderr[-4000:]}")
    kb = [ln.split()[1] for ln in proc.stderr.splitlines() if ln.startswith("PEAK_RSS_KB")]
    return proc, wall, int(kb[-1]) / 1024 if kb else float("nan")


def _median_round(runs: list[dict]) -> dict:
    """One size's rounds as one result: every step's median, wall and CPU medians, peak RSS the
    largest."""
    out = dict(runs[0])
    keys = dict.fromkeys(k for r in runs for k in r["steps"])  # a row a round lacks is left out
    out["steps"] = {k: statistics.median(r["steps"][k] for r in runs if k in r["steps"]) for k in keys}
    out["wall"] = statistics.median(r["wall"] for r in runs)
    out["cpu"] = statistics.median(r["cpu"] for r in runs)
    out["peak_rss_mb"] = max(r["peak_rss_mb"] for r in runs)
    out["probe_ms"] = _median_finite(r.get("probe_ms", float("nan")) for r in runs)
    return out


def size_order(sizes: list[float], rnd: int, order: str) -> list[float]:
    """The sizes of round ``rnd`` (0-based) in the order they run: ``ascending`` every round, or
    ``alternate`` (ascending in even rounds, descending in odd ones). Over an even number of
    alternating rounds every size sits at the same mean position in the run, so a drift of the
    box's speed that is linear in time falls on every size alike instead of on the largest."""
    sizes = sorted(sizes)
    if order not in ("ascending", "alternate"):
        raise ValueError(f"order={order!r}: ascending or alternate")
    return sizes[::-1] if order == "alternate" and rnd % 2 else sizes


def _per_doubling(a: float, b: float, ma: float, mb: float) -> float:
    """Ratio per doubling of the speech from ``a`` at ``ma`` minutes to ``b`` at ``mb``."""
    if not (a > 0 and math.isfinite(a) and math.isfinite(b)):
        return float("nan")
    return (b / a) ** (1 / max(1e-9, math.log2(mb / ma)))


def _median_finite(vals) -> float:
    vals = [v for v in vals if math.isfinite(v)]
    return statistics.median(vals) if vals else float("nan")


#: the scale table's rows that are counts or shares, not times: printed with their ratios, left
#: out of the verdict (an EM fit's iterations, early stopping's epochs and the share of the total
#: are the data's, not the cost's growth; since session 23)
COUNT_ROWS = ("Γ_gp: EM iterations (restarts + moves)", "IOHMM: EM iterations",
              "Λ_g: EM iterations (restarts + moves)", "Λ_p: EM iterations (restarts + moves)",
              "Λ_g: moves won", "Λ_p: moves won",
              "numba: kernels compiled (cache misses)", "neural: epochs run (early stopping)",
              "neural: share of the analysis' total (%)")


def is_count_row(name: str) -> bool:
    """Whether the scale table's row ``name`` is a count or a share (:data:`COUNT_ROWS`, and the
    step-iii variants' ``…: training, E-steps``), not seconds."""
    return name in COUNT_ROWS or name.endswith(": training, E-steps")


def paired_ratios(per_size: dict[float, list[dict]], get) -> tuple[list[float], float]:
    """Ratios per doubling of ``get(run)`` between neighbouring sizes, and over the whole span,
    each the median over the rounds of that round's own ratio.

    A round's sizes ran minutes apart on the same speaker (``--vary-seed``) and in the same state
    of the box; rounds ran a quarter of an hour apart and this box's speed differs between them
    by up to 40 % (session 14: the 28-minute analysis 55.1, 57.3 and 79.6 s). The ratio of the
    sizes' medians (what sessions 8–14 reported) can take its two medians from different rounds
    and put that difference into the ratio; the paired ratio cancels whatever is common to a
    round. ``per_size[m][r]`` is round r's result at m minutes; ``get`` returns a figure or nan
    (a step a round lacks)."""
    steps, overall = round_ratios(per_size, get)
    return [_median_finite(k) for k in steps], _median_finite(overall)


def round_ratios(per_size: dict[float, list[dict]], get) -> tuple[list[list[float]], list[float]]:
    """Every round's own ratio per doubling of ``get(run)``: one list over the rounds per pair of
    neighbouring sizes, and one over the whole span (nan where a round lacks the figure); what
    :func:`paired_ratios` takes the medians of and :func:`paired_ratio_intervals` resamples."""
    sizes = sorted(per_size)
    n = min(len(per_size[m]) for m in sizes)
    val = {m: [get(per_size[m][r]) for r in range(n)] for m in sizes}
    steps = [[_per_doubling(val[a][r], val[b][r], a, b) for r in range(n)]
             for a, b in zip(sizes, sizes[1:])]
    overall = ([_per_doubling(val[sizes[0]][r], val[sizes[-1]][r], sizes[0], sizes[-1])
                for r in range(n)] if len(sizes) > 1 else [])
    return steps, overall


#: the confidence of :func:`paired_ratio_intervals` and its resamples (fixed, so that a kept raw
#: file gives the same intervals every time it is read)
INTERVAL_LEVEL, INTERVAL_RESAMPLES, INTERVAL_SEED = 0.95, 9999, 0


def median_interval(values) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of the median of ``values`` (the rounds' own ratios;
    nan left out), by :func:`scipy.stats.bootstrap` with a fixed seed; (nan, nan) for fewer
    than 3 values.

    Choice: the rounds are resampled, not the runs within a round, because a round's sizes share
    its speaker and its state of the box (:func:`paired_ratios`); the percentile method, because
    the median of a few rounds takes only a few values and BCa's corrections are unstable there.
    With 8 rounds the interval runs between about the 2nd and the 7th smallest ratio: it says how
    far another run of as many rounds on other speakers could land, which is what one run's
    median ratio must be read against."""
    from scipy.stats import bootstrap

    vals = np.array([v for v in values if math.isfinite(v)], dtype=float)
    if vals.size < 3:
        return float("nan"), float("nan")
    if np.all(vals == vals[0]):  # no spread: the interval is the value (scipy warns otherwise)
        return float(vals[0]), float(vals[0])
    res = bootstrap((vals,), np.median, confidence_level=INTERVAL_LEVEL, method="percentile",
                    n_resamples=INTERVAL_RESAMPLES, vectorized=True,
                    random_state=np.random.default_rng(INTERVAL_SEED))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def paired_ratio_intervals(per_size: dict[float, list[dict]], get
                           ) -> tuple[list[tuple[float, float]], tuple[float, float]]:
    """:func:`median_interval` of each median :func:`paired_ratios` reports: per pair of
    neighbouring sizes, and over the whole span."""
    steps, overall = round_ratios(per_size, get)
    return [median_interval(k) for k in steps], median_interval(overall)


def scale_table(per_size: dict[float, list[dict]], clock: str, step_repeats: int,
                description: str) -> list[str]:
    """Issue 23's scale table from every round's result at every size (``per_size[m][r]``, as
    :func:`one_size` returns them, keyed by 4 × the per-recording minutes): each figure the median
    over the rounds, each ratio per doubling the median over the rounds of that round's own ratio
    (:func:`paired_ratios`), then the verdict (target ≤ 2.2 for every step over 50 ms and every
    doubling) and, for comparison with sessions 8–14, the steps whose ratio of the sizes' medians
    is over 2.2."""
    per_size = {m: runs for m, runs in sorted(per_size.items()) if runs}
    sizes = list(per_size)
    results = [_median_round(per_size[m]) for m in sizes]
    head = " | ".join(f"{m:g} min" for m in sizes)
    ratio_head = " | ".join(f"{a:g}→{b:g}" for a, b in zip(sizes, sizes[1:]))
    lines = [f"| step ({clock} s) | {head} | ratio {ratio_head} | overall per doubling |",
             "|---|" + "---|" * (len(sizes) + max(1, len(sizes) - 1) + 1)]
    worst, unpaired = [], []
    above, across, interval_rows = [], [], []  # the intervals' reading (paired_ratio_intervals)
    steps = list(dict.fromkeys(k for r in results for k in r["steps"]))  # a step absent at a size: nan

    def row(name, get, fmt, check=None):
        vals = [get(r) for r in results]
        ratios, overall = paired_ratios(per_size, get)
        if check is not None:
            spans, _ = paired_ratio_intervals(per_size, get)
            cells = []
            for (ma, mb), (a, b), k, (lo, hi) in zip(zip(sizes, sizes[1:]), zip(vals, vals[1:]),
                                                     ratios, spans):
                if a >= 0.05 and k > 2.2:  # below 50 ms a ratio is timer noise
                    worst.append((name, ma, mb, k))
                k_med = _per_doubling(a, b, ma, mb)
                if a >= 0.05 and k_med > 2.2:
                    unpaired.append((name, ma, mb, k_med))
                cells.append(f"{k:.2f} [{lo:.2f}, {hi:.2f}]" if a >= 0.05 else "(under 50 ms)")
                if a >= 0.05 and lo > 2.2:
                    above.append((name, ma, mb, lo, hi))
                elif a >= 0.05 and not hi <= 2.2:  # nan (under 3 rounds): not decided either
                    across.append((name, ma, mb, lo, hi))
            interval_rows.append(f"| {name} | " + " | ".join(cells) + " |")
        lines.append(f"| {name} | " + " | ".join(fmt.format(v) for v in vals) + " | "
                     + " | ".join(f"{k:.2f}" for k in ratios) + f" | {overall:.2f} |")

    for step in steps:
        row(step, lambda r, step=step: r["steps"].get(step, float("nan")), "{:.2f}",
            check=None if is_count_row(step) else True)
    row("whole analysis, wall s", lambda r: r["wall"], "{:.1f}")
    row("whole analysis, CPU s", lambda r: r["cpu"], "{:.1f}")
    if any(math.isfinite(r["peak_rss_mb"]) for r in results):  # not for --interleave's rounds
        row("peak RSS, MB", lambda r: r["peak_rss_mb"], "{:.0f}")
    probed = any(math.isfinite(r.get("probe_ms", float("nan"))) for r in results)
    if probed:  # runs of session 18 on; older raw files have no probe
        row("box speed probe just before the run, ms (fixed work: a ratio ≠ 1 is the box)",
            lambda r: r.get("probe_ms", float("nan")), "{:.1f}")
    fmt = lambda w: "; ".join(f"{s} ({a:g}→{b:g} min: {k:.2f})" for s, a, b, k in w)  # noqa: E731
    lines += ["", description + "; every figure is the median over the rounds (peak RSS: the "
              "largest), every ratio the median over the rounds of that round's own ratio "
              "(`paired_ratios`).",
              "", f"Steps under {REPEAT_BELOW_S:g} s ({clock} clock) at {sizes[0]:g} min, "
              f"at every size: the {results[0].get('rerun_estimate', 'median')} of {step_repeats} "
              "runs in the same process "
              f"({', '.join(results[0]['rerun']) or 'none'}); the whole-analysis rows leave the "
              "reruns out.",
              "", "Ratio per doubling of the speech (target ≤ 2.2 for every step and doubling, steps "
              "over 50 ms, the count and share rows left out; an EM fit's iteration count varies "
              "with the data, so one doubling can exceed it where the overall growth is linear: "
              "read both columns): "
              + ("**met**" if not worst else "**not met** by " + fmt(worst)),
              "", "For comparison, the ratio of the sizes' medians (sessions 8–14's figure): "
              + ("≤ 2.2 for every step" if not unpaired else "over 2.2 for " + fmt(unpaired))]
    n_rounds = min(len(v) for v in per_size.values())
    span = lambda w: "; ".join(f"{s} ({a:g}→{b:g} min: [{lo:.2f}, {hi:.2f}])"  # noqa: E731
                               for s, a, b, lo, hi in w)
    lines += ["", f"The time rows' ratios per doubling with their {INTERVAL_LEVEL:.0%} intervals "
              f"(percentile bootstrap of the median over the {n_rounds} rounds, "
              f"`median_interval`): how far the median of as many rounds on other speakers "
              "could land.", "",
              "| step | " + " | ".join(f"{a:g}→{b:g} [interval]" for a, b in zip(sizes, sizes[1:]))
              + " |", "|---|" + "---|" * max(1, len(sizes) - 1), *interval_rows, "",
              "By the intervals: shown to grow faster than 2.2 per doubling (the interval above "
              "2.2): " + (span(above) if above else "**none**") + "; not decided by these rounds "
              "(the interval across 2.2): " + (span(across) if across else "none")
              + "; every other time row over 50 ms shown ≤ 2.2 (the interval below it)."]
    if probed:
        lines += ["", "The box speed probe (`_report.box_speed_ms`) does the same work before every "
                  "run: its ratio between two sizes of a round is the box's drift between those "
                  "runs, which the steps' ratios of that round carry too."]
    return lines


def table_from_raw(path: str, clock: str, step_repeats: int) -> list[str]:
    """:func:`scale_table` of a ``--raw-out`` file: every round's figures as the run wrote them
    (keyed by the minutes of speech), so that a kept run's table can be read again or recomputed
    another way without rerunning it. ``clock`` and ``step_repeats`` only label the table: give
    the run's own. Several files, comma-separated: their rounds pooled, file by file in the order
    given (each round keeps its own paired ratios; a size's round r of one file goes with the
    other sizes' round r of the same file), for a run continued on other speakers
    (``--first-seed``)."""
    per_size: dict[float, list[dict]] = {}
    n_rounds = 0
    for one in path.split(","):
        try:
            raw = json.loads(Path(one).read_text())
            runs = {float(m): list(v) for m, v in raw.items()}
        except (OSError, ValueError, AttributeError) as exc:
            raise SystemExit(f"{one}: not a --raw-out file of bench_pipeline.py --scale ({exc})")
        if per_size and set(runs) != set(per_size):
            raise SystemExit(f"{one}: sizes {sorted(runs)} differ from the first file's "
                             f"{sorted(per_size)}; pool runs of the same --scale")
        n = min(len(v) for v in runs.values())  # a file's last round may lack a size (stopped)
        for m, v in runs.items():
            per_size.setdefault(m, []).extend(v[:n])
        n_rounds += len({r.get("round") for v in runs.values() for r in v[:n]})
    seeds = sorted({r.get("seed") for v in per_size.values() for r in v if r.get("seed") is not None})
    what = (f"From {path}: {n_rounds} rounds at each size, as the run kept them" if "," not in path
            else f"From {path} pooled: {n_rounds} rounds at each size (seeds "
                 f"{', '.join(map(str, seeds))}), as the runs kept them")
    return scale_table(per_size, clock, step_repeats, what)


def scale_rows(sizes: list[float], clock: str, step_repeats: int = 5, rounds: int = 1,
               vary_seed: bool = False, order: str = "alternate",
               raw_out: str | None = None, interleave: bool = False, first_seed: int = 0
               ) -> list[str]:
    """Issue 23: every step at 4 × each size (fresh process each; a step under
    :data:`REPEAT_BELOW_S` as the fastest of ``step_repeats`` runs), ratio per doubling, peak RSS
    (:func:`scale_table`).

    ``rounds`` > 1 runs the sizes that many times, in the order of :func:`size_order`
    (``alternate``: 28, 56, 112, then 112, 56, 28, …; ``ascending``: sessions 8–14's 28, 56, 112
    every round): this box's speed drifts by ±20 % within minutes (the same E-step 7.0 and
    12.2 ms in runs a minute apart), and one run per size, the sizes one after the other, puts
    that drift into the ratios per doubling. ``vary_seed``: round r on the demo speaker of seed r
    (the module's ``--vary-seed``; seed ``first_seed`` + r with ``--first-seed``), else every
    round on seed ``first_seed`` (0). ``raw_out``: every round's
    result as JSON, so that any figure of the table can be recomputed. ``interleave``: each
    round one process running the sizes side by side, step by step (:func:`interleaved_sizes`),
    for ratios with less of the box's drift in them; no peak RSS per size."""
    sizes = sorted(sizes)
    per_size: dict[float, list[dict]] = {m: [] for m in sizes}
    os.environ.pop(_REPEAT_ENV, None)  # the smallest size's first run chooses the rerun steps
    try:
        for rnd in range(rounds):
            seed = first_seed + (rnd if vary_seed else 0)
            if interleave:
                for m in sizes:
                    build_demo_corpus(seed=seed, duration_s=60.0 * m)  # outside the timed process
                probe = box_speed_ms()
                proc, wall, rss = _child(
                    "sys.argv = sys.argv[1:]; runpy.run_path(sys.argv[0], run_name='__main__')",
                    [__file__, "--interleaved-sizes", ",".join(f"{m:g}" for m in sizes), "--clock",
                     clock, "--step-repeats", str(step_repeats), "--seed", str(seed),
                     "--round", str(rnd)])
                for res in json.loads(proc.stdout.strip().splitlines()[-1]):
                    res.update(round=rnd, seed=seed, probe_ms=probe)
                    per_size[res["minutes"] / 4].append(res)
                if _REPEAT_ENV not in os.environ:
                    os.environ[_REPEAT_ENV] = json.dumps(res["rerun"])
                print(f"round {rnd + 1}/{rounds}, seed {seed}, the sizes side by side: wall "
                      f"{wall:.1f} s, RSS {rss:.0f} MB, box speed probe before it {probe:.1f} ms",
                      file=sys.stderr, flush=True)
                if raw_out:
                    Path(raw_out).write_text(json.dumps({f"{4 * k:g}": v for k, v in per_size.items()},
                                                        indent=1))
                continue
            for m in size_order(sizes, rnd, order):
                build_demo_corpus(seed=seed, duration_s=60.0 * m)  # built outside the timed process
                probe = box_speed_ms()  # the box's speed just before this run
                proc, _, _ = _child("sys.argv = sys.argv[1:]; runpy.run_path(sys.argv[0], run_name='__main__')",
                                    [__file__, "--one-size", str(m), "--clock", clock,
                                     "--step-repeats", str(step_repeats), "--seed", str(seed)])
                res = json.loads(proc.stdout.strip().splitlines()[-1])
                res.update(round=rnd, seed=seed, probe_ms=probe)
                per_size[m].append(res)
                if _REPEAT_ENV not in os.environ:
                    os.environ[_REPEAT_ENV] = json.dumps(res["rerun"])
                print(f"round {rnd + 1}/{rounds}, seed {seed}, size {4 * m:g} min: wall {res['wall']:.1f} s, "
                      f"RSS {res['peak_rss_mb']:.0f} MB, box speed probe before it {probe:.1f} ms",
                      file=sys.stderr, flush=True)
                if raw_out:
                    Path(raw_out).write_text(json.dumps({f"{4 * k:g}": v for k, v in per_size.items()},
                                                        indent=1))
    finally:
        os.environ.pop(_REPEAT_ENV, None)
    if interleave:
        description = (f"{rounds} round(s), each one process running the sizes side by side "
                       "(`--interleave`): every step at each size in turn, the sizes ascending and "
                       "descending from step to step (round 1 starting ascending, round 2 "
                       "descending, …), so a step's runs at the sizes lie seconds to a minute "
                       "apart; no peak RSS per size (one process)"
                       + (f"; round r on the demo speaker of seed {first_seed} + r (seeds "
                          f"{first_seed}–{first_seed + rounds - 1})" if vary_seed
                          else f"; every round on seed {first_seed}"))
    elif rounds > 1:
        description = (f"Each size run {rounds} times, "
                       + ("the sizes ascending in even rounds and descending in odd ones"
                          if order == "alternate" else "the sizes ascending every round")
                       + (f", round r on the demo speaker of seed {first_seed} + r (seeds "
                          f"{first_seed}–{first_seed + rounds - 1}, corpus and analysis)"
                          if vary_seed else f", every round on seed {first_seed}"))
    else:
        description = ("Each size run once (`--rounds 1`): the sizes one after the other, so the "
                       "box's drift over the run is in the ratios")
    return scale_table({4 * m: runs for m, runs in per_size.items()}, clock, step_repeats,
                       description)


def _kernel_cpu(kernel) -> float:
    """CPU seconds of the chain's kernel process so far, its reaped children (ffmpeg) included
    (``/proc/<pid>/stat``: utime + stime + cutime + cstime); 0 without a chain kernel."""
    pid = None if kernel is None else kernel.pid
    if pid is None:
        return 0.0
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return sum(int(v) for v in fields[11:15]) / os.sysconf("SC_CLK_TCK")


def hour_child(out: str) -> dict:
    """The ``--hour`` child: ``run_pipeline`` with each notebook's wall and CPU seconds and the
    slowest cells' wall seconds (papermill's ``duration`` of each cell). A notebook's CPU: the
    growth, across the notebook, of the chain kernel's CPU (:func:`_kernel_cpu`; the notebooks
    share one kernel, :class:`analysis.workflow.notebook_runner.ChainKernel`) plus that of
    ``RUSAGE_CHILDREN`` (a kernel of its own, reaped when its notebook ends)."""
    import nbformat

    from analysis.workflow import pipeline

    per_nb: dict[str, dict] = {}
    inner = pipeline.execute_notebook

    def timed(nb, *a, **kw):
        kernel = kw.get("kernel")
        t0, c0 = time.perf_counter(), _children_cpu() + _kernel_cpu(kernel)
        try:
            return inner(nb, *a, **kw)
        finally:
            per_nb[nb] = {"wall": time.perf_counter() - t0,
                          "cpu": _children_cpu() + _kernel_cpu(kernel) - c0}

    pipeline.execute_notebook = timed
    run_pipeline(str(build_demo_corpus(seed=0, duration_s=900.0)), out, seed=0,
                 progress_bar=False)
    cells = []
    for path in sorted(Path(os.environ["ANALYSIS_RUNS_DIR"], out, "notebooks").glob("*.ipynb")):
        for k, c in enumerate(nbformat.read(path, 4).cells):
            d = c.get("metadata", {}).get("papermill", {}).get("duration")
            if c.cell_type == "code" and d:
                cells.append((float(d), path.stem, k, c.source.strip().splitlines()[0][:60]))
    cells.sort(reverse=True)
    return {"notebooks": per_nb, "cells": cells[:12]}


def hour_row() -> tuple[str, float, float, dict]:
    """``run_pipeline`` (= ``analysis run``) on the demo at 4 × 15 min in a fresh process, with
    the per-notebook and per-cell times of :func:`hour_child`."""
    build_demo_corpus(seed=0, duration_s=900.0)  # built outside the timed process
    proc, wall, rss = _child("sys.argv = sys.argv[1:]; runpy.run_path(sys.argv[0], run_name='__main__')",
                             [__file__, "--hour-child", "hour"])
    detail = json.loads(proc.stdout.strip().splitlines()[-1])
    return "`run_pipeline` (notebooks 00→05) on the demo at 4 × 15 min = 1 h", wall, rss, detail


def synth_row(minutes: float, tmp: Path) -> tuple[str, float, float, float]:
    """``python -m analysis synthesize`` on ``minutes`` of speech, as a fresh process."""
    corpus = load_manifest(build_demo_corpus(seed=0, duration_s=60.0))
    bundle = analyse(corpus, n_draws=2)["_bundle"]
    models_dir = bundle.save(tmp / "synth_models")
    speech = load_manifest(build_demo_corpus(seed=1, duration_s=60.0 * minutes, n_train=1))
    audio = speech.synth[0].audio_path
    _, wall, rss = _child("sys.argv[0] = 'analysis'; runpy.run_module('analysis', "
                          "run_name='__main__', alter_sys=True)",
                          ["synthesize", "--models", str(models_dir), "--audio", str(audio),
                           "--out", str(tmp / "synth.csv"), "--force"])
    return (f"`python -m analysis synthesize`, {minutes:g} min of speech (process start "
            "included)", wall, speech.synth[0].duration / wall, rss)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-demo", action="store_true", help="skip timing the demo main job")
    ap.add_argument("--paper-minutes", type=float, default=7.0)
    ap.add_argument("--skip-paper", action="store_true", help="stop after the issue-23 rows "
                    "(no demo job, paper-scale rows or 60 s synthesis)")
    ap.add_argument("--scale", help="per-recording minutes, e.g. 7,14,28 (issue 23's rows)")
    ap.add_argument("--clock", choices=tuple(CLOCKS), default="wall",
                    help="clock of the per-step rows (cpu: the process's CPU seconds, all threads, and "
                    "its worker processes'; steadier on a shared box)")
    ap.add_argument("--hour", action="store_true", help="time `analysis run` on 4 × 15 min")
    ap.add_argument("--synth-minutes", type=float, help="time `analysis synthesize` on this "
                    "much speech (issue 23: 10)")
    ap.add_argument("--step-repeats", type=int, default=5,
                    help=f"--scale: runs of each step under {REPEAT_BELOW_S:g} s (the fastest reported)")
    ap.add_argument("--rounds", type=int, default=1,
                    help="--scale: run the sizes in turn this many times, medians reported "
                    "(4, the order alternating: what session 15 judged the ratios per doubling on)")
    ap.add_argument("--vary-seed", action="store_true",
                    help="--scale: round r on the demo speaker of seed r (medians over speakers)")
    ap.add_argument("--first-seed", type=int, default=0,
                    help="--scale: the first round's demo speaker (with --vary-seed round r is on "
                    "seed FIRST_SEED + r): a run continued on other speakers, pooled with the "
                    "first by --from-raw A,B")
    ap.add_argument("--order", choices=("alternate", "ascending"), default="alternate",
                    help="--scale: the sizes' order in each round (alternate: ascending, then "
                    "descending, ...; ascending: sessions 8-14's)")
    ap.add_argument("--raw-out", help="--scale: write every round's result to this JSON file")
    ap.add_argument("--interleave", action="store_true",
                    help="--scale: each round one process running the sizes side by side, step by "
                         "step (ratios with less drift; no peak RSS per size)")
    ap.add_argument("--round", type=int, default=0, help=argparse.SUPPRESS)  # the --interleave child's
    ap.add_argument("--interleaved-sizes", help=argparse.SUPPRESS)  # the --interleave child
    ap.add_argument("--glibc-malloc", action="store_true",
                    help="glibc's malloc defaults, not python -m analysis's (analysis.core.memory)")
    ap.add_argument("--corpus-cache", help="build the demo corpora in this folder and keep them "
                    "for the next run (default: a scratch folder removed at exit; a --scale run "
                    "with --vary-seed builds 1.9 GB, ~2–5 minutes a round)")
    ap.add_argument("--from-raw", help="print the scale table of a --raw-out file (no timing)")
    ap.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)  # the --scale child's
    ap.add_argument("--one-size", type=float, help=argparse.SUPPRESS)  # the --scale child
    ap.add_argument("--hour-child", help=argparse.SUPPRESS)  # the --hour child
    args = ap.parse_args(argv)
    if args.from_raw:  # the table of a kept run, recomputed (bench/raw/ keeps session 15's)
        print("\n".join(table_from_raw(args.from_raw, args.clock, args.step_repeats)))
        return 0
    malloc = malloc_setup(args.glibc_malloc)  # children inherit it through the environment
    COMPILES.start()
    _CLOCK[0] = args.clock  # the step rows of --scale and of the paper-scale table
    if args.one_size is not None:
        _REPEATS[0] = max(1, args.step_repeats)
        print(json.dumps(one_size(args.one_size, seed=args.seed)))
        return 0
    if args.interleaved_sizes is not None:
        _REPEATS[0] = max(1, args.step_repeats)
        print(json.dumps(interleaved_sizes([float(m) for m in args.interleaved_sizes.split(",")],
                                           seed=args.seed, rnd=args.round)))
        return 0
    if args.hour_child is not None:  # the parent set the data and runs dirs
        print(json.dumps(hour_child(args.hour_child)))
        return 0
    tmp = scratch_dir("bench_pipeline_")  # removed at exit: a scale run builds 1.9 GB
    os.environ["ANALYSIS_DATA_DIR"] = str(Path(args.corpus_cache).expanduser().resolve()
                                          if args.corpus_cache else tmp / "data")
    os.environ["ANALYSIS_RUNS_DIR"] = str(tmp / "runs")  # read by core.config at each call

    rows = []
    print("\n".join(environment() + [malloc]), flush=True)
    stat0 = cpu_times()
    if args.scale or args.hour or args.synth_minutes:
        print("\n## Pipeline at scale (issue 23)\n")
    if args.scale:
        print("\n".join(scale_rows([float(m) for m in args.scale.split(",")], args.clock,
                                    args.step_repeats, max(1, args.rounds),
                                    vary_seed=args.vary_seed, order=args.order,
                                    raw_out=args.raw_out, interleave=args.interleave,
                                    first_seed=args.first_seed)) + "\n",
              flush=True)
    if args.hour or args.synth_minutes:
        print("| what | wall s | CPU s | peak RSS MB |\n|---|---|---|---|", flush=True)
    if args.hour:
        name, wall, rss, detail = hour_row()
        print(f"| {name} (target < 300 s) | {wall:.1f} | {_CHILD_CPU[0]:.1f} | {rss:.0f} |",
              flush=True)
        hour_lines = ["", "Per notebook (the kernel's CPU includes the ffmpeg it ran):", "",
                      "| notebook | wall s | CPU s |", "|---|---|---|"]
        hour_lines += [f"| {nb} | {t['wall']:.1f} | {t['cpu']:.1f} |"
                       for nb, t in detail["notebooks"].items()]
        hour_lines += ["", "Slowest cells (wall s):", "", "| notebook | cell | wall s | first line |",
                       "|---|---|---|---|"]
        hour_lines += [f"| {nb} | {k} | {d:.1f} | `{line}` |" for d, nb, k, line in detail["cells"]]
        print("\n".join(hour_lines) + "\n", flush=True)
    if args.synth_minutes:
        name, wall, rt, rss = synth_row(args.synth_minutes, tmp)
        print(f"| {name}: {rt:.0f}× real time on the wall clock, {60 * args.synth_minutes / _CHILD_CPU[0]:.0f}× "
              f"per CPU second (target ≥ 50×, < 1024 MB) | {wall:.1f} | {_CHILD_CPU[0]:.1f} | "
              f"{rss:.0f} |", flush=True)
    if args.skip_paper:
        print(f"\nthe box's CPU time during the bench: {cpu_share(stat0, cpu_times())}")
        print(probe_line("at the end"))
        return 0
    if not args.skip_demo:
        build_demo_corpus(seed=0)  # built once, outside the timing
        times = []
        for k in range(args.repeats):
            t0 = time.perf_counter()
            run_pipeline("demo", f"demo{k}", seed=0, progress_bar=False)
            times.append(time.perf_counter() - t0)
        rows.append(("demo main job (notebooks 00→05, 4 × 60 s)", times))
    # paper-scale analysis
    corpus = load_manifest(build_demo_corpus(seed=0, duration_s=60.0 * args.paper_minutes))
    per_step: dict[str, list[float]] = {}
    last = None
    for _ in range(args.repeats):
        last = analyse(corpus)
        for k, v in last.items():
            if not k.startswith("_"):
                per_step.setdefault(k, []).append(v)
    for k, v in per_step.items():
        rows.append((f"paper scale ({args.paper_minutes:g} min × 4): {k}", v))
    # synthesis from 60 s of speech, features excluded
    bundle, pf = last["_bundle"], last["_prosody"]
    rec = corpus.test[0]
    feats = pf[rec.id]
    n60 = 6000
    cut = ProsodyFeatures(features=feats.features[:n60], rate=feats.rate, active=feats.active[:n60],
                          pitch_hz=feats.pitch_hz[:n60], intensity_db=feats.intensity_db[:n60],
                          params=feats.params, utterances=feats.utterances)
    times = []
    for k in range(max(5, args.repeats)):
        t0 = time.perf_counter()
        synthesize(None, bundle, rng=k, prosody=cut)
        times.append(time.perf_counter() - t0)
    rows.append(("synthesis from 60 s of speech (features given)", times))
    print(f"\nthe box's CPU time during the bench: {cpu_share(stat0, cpu_times())}")
    print(probe_line("at the end"))
    print(f"\nper-step rows: {args.clock} seconds")
    print("\n| what | median (s) | runs (s) |\n|---|---|---|")
    for name, v in rows:
        print(f"| {name} | {statistics.median(v):.2f} | {', '.join(f'{x:.2f}' for x in v)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
