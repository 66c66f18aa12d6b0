"""Speed of Stage-I parallel-HMM EM at paper scale (issue 4, "Speed").

Synthetic data sampled from planted parallel HMMs of the paper's sizes:

* gesture model Λ_g: M = 5 branches × N = 10 states (K = 50), 6-D, full covariance,
  3 sequences totalling ≈ 38k frames (≈ 21 min at 30 fps);
* prosody model Λ_p: M = 5 × N = 5 (K = 25), 3-D, full covariance, ≈ 126k frames (≈ 21 min at 100 Hz).

Timed, from identical starting parameters (the planted model perturbed, fixed seed):

* ``ParallelHMM(backend="numba")`` and ``ParallelHMM(backend="pomegranate")`` — one EM iteration and a
  full fit of ``--fit-iter`` iterations (see :func:`run_parallel` for how the bench starts its EM
  from given parameters; tol = 0 there and -inf for hmmlearn, so each runs every iteration unless
  the log-likelihood stops increasing);
* hmmlearn ``GaussianHMM`` with the same structure (transmat with the structural zeros,
  ``init_params=""``, ``params="stmc"``).

Median of ``--repeats`` runs after a warm-up (numba compilation, torch import). pomegranate is about
50× slower than numba, so its full fit is timed ``--pomegranate-fit-repeats`` times (default 1).

Checks printed before the table (one EM E-step from the same parameters):

* numba vs pomegranate log-likelihood per frame, equal to 1e-6 relative;
* numba backend with uniform end weights (hmmlearn has no end state: ``log_end = 0``) vs hmmlearn's
  log-likelihood, equal to 1e-6 relative. The parallel HMM itself lets a sequence end only in a
  branch's last state with weight exit_m, so its log-likelihood differs from hmmlearn's by those end
  terms (a few nats over ~10⁴ frames), which is why its own row shows a different LL/frame.

Run ``.venv/bin/python bench/bench_hmm.py`` (≈ 15 min on 2 cores); ``--write-readme`` puts the table in
``bench/README.md`` under ``## HMM``; ``--smoke`` runs tiny sizes to check the script.
``--recovery 10`` adds issue 9's planted-recovery targets (default fits on the generators of
:mod:`analysis.hmm.planted`, 10 seeds each; section ``## HMM recovery``), ``--recovery-only`` runs only those.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _report import cpu_model, write_readme_section  # noqa: E402

from analysis.core.config import shared_data_dir
from analysis.corpus.formats import read_pose
from analysis.demo.build import generate_recording
from analysis.evaluation.recovery import matched_agreement
from analysis.features.gesture import gesture_features
from analysis.hmm.backends import get_backend
from analysis.hmm.parallel import ParallelHMM
from analysis.hmm.planted import GENERATORS, branch_labels, draw
from analysis.hmm.topology import ParallelTopology

README = Path(__file__).resolve().parent / "README.md"
SEED = 20070415


# ----------------------------------------------------------------------------- problems


@dataclass
class Problem:
    name: str
    topology: ParallelTopology
    X: list  # of ndarray (T_i, D)
    means: np.ndarray  # (K, D) starting parameters, identical for every implementation
    covars: np.ndarray  # (K, D, D)
    selfloop: np.ndarray  # (K,)
    entry: np.ndarray  # (M,)

    @property
    def n_frames(self) -> int:
        return sum(len(x) for x in self.X)


def _random_covariance(rng, n_dim, scale):
    factor = rng.normal(0.0, scale, (n_dim, n_dim))
    return factor @ factor.T + scale**2 * np.eye(n_dim)


def _sample_sequence(rng, topology, selfloop, entry, means, chol, n_target):
    """Whole-branch segments (start at a first state, end at a last state) until ≥ n_target frames."""
    n = topology.n_states
    states = []
    while len(states) < n_target:
        m = rng.choice(topology.n_branches, p=entry)
        for k in range(m * n, (m + 1) * n):
            stay = 1 + rng.geometric(1.0 - selfloop[k]) - 1
            states.extend([k] * stay)
    states = np.asarray(states)
    noise = rng.normal(size=(len(states), means.shape[1]))
    return means[states] + np.einsum("tij,tj->ti", chol[states], noise)


def make_problem(name, n_branches, n_states, n_dim, lengths, rng) -> Problem:
    """A planted parallel HMM, data sampled from it, and perturbed starting parameters."""
    topology = ParallelTopology(n_branches, n_states)
    k = topology.n_total
    means = rng.normal(0.0, 2.0, (k, n_dim))
    covars = np.stack([_random_covariance(rng, n_dim, 0.6) for _ in range(k)])
    selfloop = rng.uniform(0.6, 0.9, k)
    entry = rng.dirichlet(np.full(n_branches, 5.0))
    chol = np.linalg.cholesky(covars)
    X = [_sample_sequence(rng, topology, selfloop, entry, means, chol, n) for n in lengths]
    return Problem(
        name=name, topology=topology, X=X,
        means=means + rng.normal(0.0, 0.5, means.shape),
        covars=covars * 1.5,
        selfloop=np.full(k, 0.75),
        entry=np.full(n_branches, 1.0 / n_branches),
    )


def problems(smoke: bool, rng) -> list[Problem]:
    if smoke:
        return [make_problem("gesture K=50 (smoke)", 5, 10, 6, [800, 700, 700], rng),
                make_problem("prosody K=25 (smoke)", 5, 5, 3, [1000, 1000, 1000], rng)]
    return [make_problem("gesture K=50, 6-D full", 5, 10, 6, [12700, 12700, 12600], rng),
            make_problem("prosody K=25, 3-D full", 5, 5, 3, [42000, 42000, 42000], rng)]


# ----------------------------------------------------------------------------- E-step reference


def gaussian_log_b(X, means, covars):
    """log N(x_t; μ_k, Σ_k), shape (T, K), by Cholesky solves."""
    chol = np.linalg.cholesky(covars)
    out = np.empty((len(X), len(means)))
    for k in range(len(means)):
        z = np.linalg.solve(chol[k], (X - means[k]).T)
        out[:, k] = -0.5 * (z * z).sum(axis=0) - np.log(np.diag(chol[k])).sum() \
            - 0.5 * X.shape[1] * np.log(2 * np.pi)
    return out


def backend_log_lik(problem: Problem, backend: str, uniform_end: bool) -> float:
    """Σ_sequences log P(X) at the starting parameters through a backend directly."""
    src, dst = problem.topology.edges
    log_a, log_start, log_end = problem.topology.log_edge_probs(problem.selfloop, problem.entry)
    if uniform_end:
        log_end = np.zeros_like(log_end)
    fb = get_backend(backend).forward_backward
    return sum(fb(gaussian_log_b(x, problem.means, problem.covars), src, dst, log_a, log_start, log_end)[0]
               for x in problem.X)


# ----------------------------------------------------------------------------- implementations


def run_parallel(problem: Problem, backend: str, max_iter: int):
    """``ParallelHMM`` EM from the problem's starting parameters; return (seconds, LL history).

    The public warm start: ``ParallelHMM.from_params(...)`` with the starting parameters, then
    ``fit(X, init="given")`` with ``max_iter`` M-steps and ``tol = 0`` (``max_iter + 1`` E-steps, the
    last one scoring the final model). ``end="final"`` (a sequence ends in a branch's last state),
    as the backend checks below assume. ``max_iter == 1`` is thus one M-step between two E-steps.
    """
    top = problem.topology
    model = ParallelHMM.from_params(problem.selfloop, problem.entry, means=problem.means,
                                    covars=problem.covars, n_states=top.n_states, covariance="full",
                                    backend=backend, max_iter=max_iter, tol=0.0, random_state=SEED,
                                    end="final")
    start = time.perf_counter()
    model.fit(problem.X, init="given")
    return time.perf_counter() - start, list(model.monitor_)


def agreement(model, X, states) -> float:
    """Matched branch agreement of a fitted model's Viterbi labels with the true branches."""
    return matched_agreement(*branch_labels(model, X, states), model.n_branches, model.n_branches)[0]


def run_recovery(n_seeds: int, lengths, held_out: int, names=None):
    """Default ``ParallelHMM`` fits on the planted generators of :mod:`analysis.hmm.planted` (issue 9).

    Per generator and seed: the truth ``gen(seed)``, its sampled training and held-out sequences,
    one default fit (``random_state = seed``): fit seconds, the restarts' final log-likelihoods,
    accepted split-and-merge moves, matched agreement on training and held-out frames."""
    rows = []
    for name, gen in GENERATORS.items():
        if names and name not in names:
            continue
        for seed in range(n_seeds):
            truth = gen(seed)
            X, S, Xt, St = draw(truth, seed, lengths, held_out)
            start, cpu = time.perf_counter(), time.process_time()
            model = ParallelHMM(truth.n_branches, truth.n_states, random_state=seed).fit(X)
            sec, cpu = time.perf_counter() - start, time.process_time() - cpu
            n_frames = sum(len(x) for x in X)
            row = {"generator": name, "seed": seed, "fit_s": sec, "cpu_s": cpu, "ll_true": truth.score(X),
                   "ll_fit": model.monitor_[-1], "restarts": [r["ll_final"] for r in model.restarts_],
                   "hits": model.optimum_hits(),
                   "accepted": [m["move"] for m in model.moves_ if m.get("accepted")],
                   "moves": sum(bool(m.get("accepted")) for m in model.moves_), "n_moves": len(model.moves_),
                   "train": agreement(model, X, S), "held_out": agreement(model, Xt, St)}
            row["gap"] = (row["ll_fit"] - row["ll_true"]) / n_frames
            row["gap_held_out"] = (model.score(Xt) - truth.score(Xt)) / len(Xt)
            rows.append(row)
            print(f"  {name} seed {seed}: gap {row['gap']:+.4f} nats/frame (held out {row['gap_held_out']:+.4f}),"
                  f" moves {', '.join(row['accepted']) or '-'}", flush=True)
            print(f"  {name} seed {seed}: {sec:.1f} s (CPU {cpu:.1f} s), LL {row['ll_fit']:.0f} (true {row['ll_true']:.0f}), "
                  f"agreement {row['train']:.3f} / {row['held_out']:.3f}, moves {row['moves']}/{row['n_moves']}",
                  flush=True)
    return rows


def recovery_section(rows, argv, lengths, held_out, heading="HMM recovery") -> str:
    lines = ["| generator | seed | fit wall (s) | fit CPU (s) | restarts' final LL (at the best) | moves accepted / tried | "
             "LL fit (true) | LL gap (nats/frame) train / held-out | agreement train | held-out |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lls = ", ".join("—" if v is None else f"{v:.0f}" for v in r["restarts"])  # —: screened out
        lines.append(f"| {r['generator']} | {r['seed']} | {r['fit_s']:.1f} | {r['cpu_s']:.1f} | {lls} ({r['hits']}) | "
                     f"{r['moves']} / {r['n_moves']} | {r['ll_fit']:.0f} ({r['ll_true']:.0f}) | "
                     f"{r['gap']:+.4f} / {r['gap_held_out']:+.4f} | {r['train']:.3f} | {r['held_out']:.3f} |")
    summary = []
    for name in dict.fromkeys(r["generator"] for r in rows):
        mine = [r for r in rows if r["generator"] == name]
        ok = sum(r["train"] >= 0.95 and r["held_out"] >= 0.95 for r in mine)
        gaps = sorted(r["gap"] for r in mine)
        summary.append(f"- {name}: {ok} of {len(mine)} seeds ≥ 0.95 (train and held-out); LL gap median "
                       f"{statistics.median(gaps):+.4f} nats/frame (min {gaps[0]:+.4f}, max {gaps[-1]:+.4f}, "
                       f"{sum(g >= -0.02 for g in gaps)} of {len(gaps)} ≥ −0.02); median fit "
                       f"{statistics.median(r['fit_s'] for r in mine):.1f} s wall, "
                       f"{statistics.median(r['cpu_s'] for r in mine):.1f} s CPU")
    return (f"## {heading}\n\n"
            "`bench/bench_hmm.py --recovery` (issues 9 and 21, targets): default `ParallelHMM(M, N, random_state=seed)` "
            "fits on the planted generators of `analysis.hmm.planted` (training "
            f"{' + '.join(map(str, lengths))} frames, {held_out} held out), matched branch agreement "
            "(`analysis.evaluation.recovery.matched_agreement`) and the LL gap (fit − planted truth, "
            "training frames, per frame; a maximum-likelihood fit scores at or above the truth). Targets (issue 21): "
            ">= 0.95 for >= 9 of 10 seeds, median LL gap >= −0.02 nats/frame, per generator. \"restarts' final LL\": "
            "each restart's (— where the restart stopped after the screening iterations: since issue 23 only the "
            "best after 8 iterations runs to the end), in brackets how many ended at the best of them "
            "(`ParallelHMM.optimum_hits`).\n\n"
            f"Machine: {machine()}.\n"
            f"Command: `.venv/bin/python bench/bench_hmm.py {' '.join(argv if argv is not None else sys.argv[1:])}`\n\n"
            + "\n".join(lines) + "\n\n" + "\n".join(summary) + "\n")


def real_pose_sets():
    """The real and demo pose sets of the restarts' bench: ``(name, feature sequences)``: the andrew
    3DMM clips of the shared data (both clips, when present) and the demo speaker's 3 training
    recordings (seed 0, 60 s each, the default ``make demo`` speaker)."""
    sets = []
    shared = shared_data_dir()
    root = (shared or Path("/nonexistent")) / "styletalk-samples" / "3DMM"
    clips = [root / f"andrew_clip_{i}.mat" for i in (1, 2)]
    if all(c.is_file() for c in clips):
        sets.append(("andrew 3DMM (2 clips, 1560 frames)",
                     [gesture_features(read_pose(c, "deep3dface-mat").angles) for c in clips]))
    else:
        print(f"  (andrew clips absent under {root}: skipped)")
    demo = [gesture_features(generate_recording(60.0, np.random.default_rng([0, i]))["angles"]) for i in range(3)]
    sets.append(("demo speaker (3 × 60 s, 5400 frames)", demo))
    return sets


def run_real_pose(n_seeds: int, n_init: int):
    """Λ_g's default fit (``train_gesture_model``'s settings: 5 × 10, full, max_iter 50) on real and
    demo pose, ``n_seeds`` seeds with ``n_init`` restarts each: every restart's final LL, how many
    reached the best of them, and the fit's final LL after the moves. Every restart runs to the end
    here (``n_screen = max_iter``; the default screens them, issue 23), so that the spread is seen."""
    rows = []
    for name, feats in real_pose_sets():
        n = sum(len(f) for f in feats)
        for seed in range(n_seeds):
            cpu = time.process_time()
            model = ParallelHMM(5, 10, n_init=n_init, max_iter=50, n_screen=50, random_state=seed).fit(feats, fps=30.0)
            cpu = time.process_time() - cpu
            finals = [r["ll_final"] for r in model.restarts_]
            rows.append({"set": name, "seed": seed, "frames": n, "finals": finals, "hits": model.optimum_hits(),
                         "final": model.monitor_[-1], "cpu": cpu,
                         "accepted": [m["move"] for m in model.moves_ if m.get("accepted")]})
            print(f"  {name} seed {seed}: restarts {', '.join(f'{v:.0f}' for v in finals)} "
                  f"(best reached by {rows[-1]['hits']}), after the moves {model.monitor_[-1]:.0f}, "
                  f"CPU {cpu:.1f} s", flush=True)
    lines = ["| pose | seed | restarts' final LL | spread (nats/frame) | at the best | after the moves (gain, nats/frame) | moves accepted | CPU (s) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        best = max(r["finals"])
        lines.append(f"| {r['set']} | {r['seed']} | {', '.join(f'{v:.0f}' for v in r['finals'])} | "
                     f"{(best - min(r['finals'])) / r['frames']:.4f} | {r['hits']} of {len(r['finals'])} | "
                     f"{r['final']:.0f} ({(r['final'] - best) / r['frames']:+.4f}) | "
                     f"{', '.join(r['accepted']) or '-'} | {r['cpu']:.1f} |")
    return rows, "\n".join(lines)


def run_hmmlearn(problem: Problem, max_iter: int, implementation: str = "scaling"):
    from hmmlearn.hmm import GaussianHMM

    top = problem.topology
    startprob = np.zeros(top.n_total)
    startprob[top.first_states] = problem.entry
    model = GaussianHMM(n_components=top.n_total, covariance_type="full", init_params="",
                        params="stmc", n_iter=max_iter, tol=-np.inf,
                        implementation=implementation)
    model.startprob_ = startprob
    model.transmat_ = top.dense_transmat(problem.selfloop, problem.entry)
    model.means_ = problem.means.copy()
    model.covars_ = problem.covars.copy()
    X = np.concatenate(problem.X)
    lengths = [len(x) for x in problem.X]
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.fit(X, lengths)
    # history holds the log-likelihood before each M-step; append a NaN-free marker of the count
    return time.perf_counter() - start, list(model.monitor_.history)


def timed(fn, repeats):
    runs = [fn() for _ in range(repeats)]
    return statistics.median(r[0] for r in runs), runs[0][1]


# ----------------------------------------------------------------------------- report


def machine() -> str:
    cpu = cpu_model()
    import numba
    import torch
    return (f"{os.cpu_count()} cores (nproc {len(os.sched_getaffinity(0))}), {cpu}; "
            f"Python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}, "
            f"torch {torch.__version__}; load average at the end {os.getloadavg()[0]:.1f} "
            "(a shared machine: other jobs ran beside the bench)")


def write_readme(section: str) -> None:
    write_readme_section("HMM", section, README)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats (median reported)")
    parser.add_argument("--fit-iter", type=int, default=20, help="EM iterations of a full fit")
    parser.add_argument("--pomegranate-repeats", type=int, default=5,
                        help="timed repeats of pomegranate's one EM iteration")
    parser.add_argument("--pomegranate-fit-repeats", type=int, default=1,
                        help="timed repeats of pomegranate's full fit (0: skip it, reported n/a)")
    parser.add_argument("--hmmlearn-implementation", default="scaling", choices=["scaling", "log"],
                        help="hmmlearn's forward-backward: 'scaling' (its faster one) or 'log'")
    parser.add_argument("--smoke", action="store_true", help="tiny sizes, to check the script")
    parser.add_argument("--write-readme", action="store_true", help="write the table to bench/README.md")
    parser.add_argument("--recovery", type=int, default=0, metavar="SEEDS",
                        help="also run the planted-recovery targets for this many seeds per generator")
    parser.add_argument("--recovery-only", action="store_true", help="only the recovery targets")
    parser.add_argument("--recovery-generators", default="", help="comma-separated generator names (default all)")
    parser.add_argument("--real-pose", type=int, default=0, metavar="SEEDS",
                        help="only the restarts' spread on real and demo pose (issue 21), SEEDS seeds")
    parser.add_argument("--real-pose-restarts", type=int, default=3, help="restarts per fit of --real-pose")
    args = parser.parse_args(argv)

    if args.real_pose:
        _, table = run_real_pose(args.real_pose, args.real_pose_restarts)
        section = ("## HMM restarts on real pose\n\n"
                   "`bench/bench_hmm.py --real-pose` (issue 21): Λ_g's default fit (5 × 10, full, "
                   "max_iter 50, as `train_gesture_model`) on real and demo pose; \"spread\" = (best − worst "
                   "restart) / frames; \"at the best\": restarts that ended within max(1 nat, 1e-5 relative) "
                   "of the best (`ParallelHMM.optimum_hits`).\n\n"
                   f"Machine: {machine()}.\n"
                   f"Command: `.venv/bin/python bench/bench_hmm.py {' '.join(argv if argv is not None else sys.argv[1:])}`\n\n"
                   + table + "\n")
        print("\n" + section)
        if args.write_readme:
            write_readme_section("HMM restarts on real pose", section)
        return 0

    if args.recovery or args.recovery_only:
        lengths, held = ((2000, 2000), 2000) if args.smoke else ((7000, 7000, 7000), 5000)
        names = [n for n in args.recovery_generators.split(",") if n]
        heading = "HMM recovery" + (f" ({', '.join(names)})" if names else "")
        rec = run_recovery(args.recovery or 1, lengths, held, names)
        section = recovery_section(rec, argv, lengths, held, heading)
        print("\n" + section)
        if args.write_readme:
            write_readme_section(heading, section)
        if args.recovery_only:
            return 0

    rng = np.random.default_rng(SEED)
    rows, checks = [], []
    for problem in problems(args.smoke, rng):
        T = problem.n_frames
        print(f"\n== {problem.name}: {len(problem.X)} sequences, {T} frames", flush=True)
        # warm-up: numba compilation (cached), torch/pomegranate import
        short = Problem(problem.name, problem.topology, [x[:500] for x in problem.X[:1]], problem.means,
                        problem.covars, problem.selfloop, problem.entry)
        for backend in ("numba", "pomegranate"):
            run_parallel(short, backend, 1)
        run_hmmlearn(short, 1)

        # identical starting parameters: E-step log-likelihoods must agree
        ll_numba = backend_log_lik(problem, "numba", uniform_end=False)
        ll_pome = backend_log_lik(problem, "pomegranate", uniform_end=False)
        ll_uniform = backend_log_lik(problem, "numba", uniform_end=True)
        print("  E-step checks computed", flush=True)
        results = {}
        for label, fn, reps in [
            ("numba", lambda it: run_parallel(problem, "numba", it), (args.repeats, args.repeats)),
            ("pomegranate", lambda it: run_parallel(problem, "pomegranate", it),
             (args.pomegranate_repeats, args.pomegranate_fit_repeats)),
            ("hmmlearn", lambda it: run_hmmlearn(problem, it, args.hmmlearn_implementation),
             (args.repeats, args.repeats)),
        ]:
            one, hist1 = timed(lambda: fn(1), reps[0])
            if reps[1] > 0:
                full, hist = timed(lambda: fn(args.fit_iter), reps[1])
            else:
                full, hist = float("nan"), [float("nan")]
            # ParallelHMM's monitor: initial LL + one per M-step; hmmlearn's: one per M-step
            n_steps = len(hist) if label == "hmmlearn" else len(hist) - 1
            results[label] = (one, full, hist1[0], hist[-1], n_steps if reps[1] > 0 else 0)
            print(f"  {label:12s} 1 iter {one:8.3f} s   {args.fit_iter} iter {full:8.2f} s   "
                  f"LL/frame start {hist1[0] / T:.6f} final {hist[-1] / T:.6f} "
                  f"({results[label][4]} M-steps)", flush=True)

        def rel(a, b):
            return abs(a - b) / abs(b)

        for what, a, b in [
            ("ParallelHMM numba vs backend E-step", results["numba"][2], ll_numba),
            ("ParallelHMM numba vs pomegranate", results["numba"][2], results["pomegranate"][2]),
            ("backend numba vs pomegranate", ll_numba, ll_pome),
            ("numba (log_end = 0) vs hmmlearn", ll_uniform, results["hmmlearn"][2]),
        ]:
            ok = rel(a, b) <= 1e-6
            checks.append(f"{problem.name}: {what}: {a / T:.9f} vs {b / T:.9f} LL/frame, "
                          f"rel diff {rel(a, b):.1e} {'OK' if ok else 'FAIL'}")
            print("  check " + checks[-1], flush=True)
        speedup = results["hmmlearn"][0] / results["numba"][0]
        for label in ("numba", "pomegranate", "hmmlearn"):
            one, full, ll0, ll_end, n_steps = results[label]
            full_s = "n/a" if np.isnan(full) else f"{full:.2f} ({n_steps})"
            end_s = "n/a" if np.isnan(ll_end) else f"{ll_end / T:.6f}"
            h_full, h_steps = results["hmmlearn"][1], results["hmmlearn"][4]
            per_step = full / n_steps if n_steps else float("nan")
            per_step_s = "n/a" if np.isnan(per_step) else f"{per_step:.3f}"
            fit_speedup = (h_full / h_steps) / per_step if n_steps and h_steps else float("nan")
            fit_speedup_s = "n/a" if np.isnan(fit_speedup) else f"{fit_speedup:.1f}×"
            rows.append(f"| {problem.name} | {T} | {label} | {one:.3f} | {full_s} | {per_step_s} | "
                        f"{ll0 / T:.6f} | {end_s} | "
                        f"{results['hmmlearn'][0] / one:.1f}× | {fit_speedup_s} |")
        print(f"  numba speed-up per EM iteration vs hmmlearn: {speedup:.1f}×", flush=True)

    header = ("| model | frames | implementation | 1 EM iter (s) | "
              f"fit, ≤ {args.fit_iter} EM iter (s) (M-steps run) | per EM iter in the fit (s) | "
              "LL/frame at start | LL/frame after fit | "
              "speed-up vs hmmlearn (1 iter) | speed-up vs hmmlearn (per iter in the fit) |"
              "\n|---|---|---|---|---|---|---|---|---|---|")
    table = header + "\n" + "\n".join(rows)
    print("\n" + table)
    section = (
        "## HMM\n\n"
        "`bench/bench_hmm.py` (issue 4, \"Speed\"): Stage-I parallel HMM EM on synthetic data of the "
        "paper's sizes, all implementations from identical starting parameters. Median of "
        f"{args.repeats} runs after a warm-up (pomegranate: {args.pomegranate_repeats} runs of one "
        f"iteration, {args.pomegranate_fit_repeats} of the full fit, n/a = not run); full fit = "
        f"{args.fit_iter} EM "
        "iterations (ParallelHMM EM from the given parameters: `ParallelHMM.from_params(...)` then `fit(X, init=\"given\")`, see `run_parallel`; its \"1 EM iter\" is one M-step between two E-steps). hmmlearn has no end state, so its LL/frame counts every state as a "
        "possible end with weight 1 (its LL after the fit is the E-step before its last M-step); "
        f"hmmlearn implementation={args.hmmlearn_implementation!r}. The parallel HMM ends only in a branch's last state with weight "
        "exit_m. The checks compare like with like. \"1 EM iter\" is a whole one-iteration fit from "
        "the given parameters, one-time set-up (standardising the data, buffers) included; \"per EM "
        "iter in the fit\" divides the full fit by its M-steps (ParallelHMM runs one E-step more "
        "than M-steps, counted against it).\n\n"
        f"Machine: {machine()}.\n"
        f"Command: `.venv/bin/python bench/bench_hmm.py {' '.join(argv if argv is not None else sys.argv[1:])}`"
        "\n\n" + table + "\n\nChecks (one E-step from the same parameters, 1e-6 relative):\n\n"
        + "\n".join(f"- {c}" for c in checks) + "\n"
    )
    if args.write_readme:
        write_readme(section)
        print(f"\nwrote {README}")
    return 0 if all(c.endswith("OK") for c in checks) else 1


if __name__ == "__main__":
    sys.exit(main())
