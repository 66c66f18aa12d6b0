"""Pipeline benchmark (issue 5): the demo main job, synthesis from 60 s of speech, and the full
analysis on a paper-scale demo corpus (3 × 7 min train + 1 × 7 min test, like §5).

    python bench/bench_pipeline.py [--repeats 3] [--skip-demo] [--paper-minutes 7]

Prints a markdown table (median of the repeats, machine noted). The demo corpora are built in a
temporary data directory, so the project's cache is not touched.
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

from analysis import models
from analysis.corpus.manifest import load_manifest
from analysis.demo import build_demo_corpus
from analysis.evaluation.beyond import beyond_systems
from analysis.evaluation.coupling import coupling_diagnostic
from analysis.evaluation.registry import system_names
from analysis.evaluation.table1 import (HeldOutRecording, collect_system_draws, differences,
                                        evaluate_systems, fit_fixed_cca_weights)
from analysis.features.gesture import gesture_features
from analysis.features.prosody import ProsodyFeatures, extract_prosody, to_gesture_rate
from analysis.models.variants import VARIANTS, train_step3
from analysis.synthesis.generate import synthesize
from analysis.workflow.pipeline import run_pipeline

sys.path.insert(0, str(Path(__file__).parent))
from _report import cpu_model  # noqa: E402


def _machine() -> str:
    return (f"{platform.machine()}, {os.cpu_count()} CPUs ({cpu_model()}), "
            f"Python {platform.python_version()}")


def analyse(corpus, seed: int = 0, n_draws: int = 10) -> dict[str, float]:
    """The computations of notebooks 01–05 as library calls; seconds per step."""
    t = {}
    t0 = time.perf_counter()
    pf = {r.id: extract_prosody(r.audio_path, rng=np.random.default_rng([seed, i]))
          for i, r in enumerate(corpus.recordings)}
    t["prosody features"] = time.perf_counter() - t0
    ang = {r.id: r.load_pose()[0] for r in corpus.train + corpus.test}
    fps = models.gesture_rate(corpus.train + corpus.test)
    t0 = time.perf_counter()
    lg = models.train_gesture_model([ang[r.id] for r in corpus.train], fps=fps, random_state=seed)
    t["Λ_g (5×10, full)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    lp = models.train_prosody_model([pf[r.id].features for r in corpus.train], random_state=seed)
    t["Λ_p (5×5, full)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    lab = {r.id: (lg.branch_labels(gesture_features(ang[r.id])),
                  models.prosody_labels_at_gesture_rate(lp, pf[r.id].features, ang[r.id].shape[0],
                                                       fps=fps))
           for r in corpus.train + corpus.test}
    t["Stage-I labels"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    gg = models.train_joint_model([models.joint_label_stream(*lab[r.id]) for r in corpus.train],
                                  n_gesture=5, n_prosody=5, random_state=seed)
    t["Γ_gp (6×4)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    io = models.train_iohmm([lab[r.id][1] for r in corpus.train], [lab[r.id][0] for r in corpus.train],
                            n_prosody=5, n_gesture=5, random_state=seed)
    t["IOHMM (24)"] = time.perf_counter() - t0
    bundle = models.ModelBundle(
        lg, lp, gg, io, {}, fps, np.concatenate([ang[r.id] for r in corpus.train]).mean(0).tolist(),
        models.label_statistics([lab[r.id][0] for r in corpus.train], 5))
    held = {r.id: HeldOutRecording(r.id, ang[r.id], pf[r.id].features, pf[r.id].rate,
                                   pf[r.id].active) for r in corpus.train + corpus.test}
    train, tests = [held[r.id] for r in corpus.train], [held[r.id] for r in corpus.test]
    t0 = time.perf_counter()
    res = evaluate_systems(bundle, tests, train=train, n_draws=n_draws, seed=seed)
    t[f"evaluation ({len(res['systems'])} systems × {n_draws} draws, with bootstrap)"] = (
        time.perf_counter() - t0)
    t["total"] = sum(t.values())
    t.update(coupling_and_bootstrap(bundle, lab, held, corpus, seed, n_draws))
    t.update(step3_variants(bundle, lab, held, corpus, seed, n_draws))
    t.update(neural_baseline(bundle, held, corpus, seed, n_draws, total=t["total"]))
    t["_bundle"] = bundle  # type: ignore[assignment]
    t["_prosody"] = pf     # type: ignore[assignment]
    return t


def step3_variants(bundle, lab, held, corpus, seed: int, n_draws: int) -> dict:
    """Issue 11's speed rows: what each step-iii variant adds to the analysis — its training on
    the training split, plus its evaluation (the variant and its shifted control × ``n_draws``,
    with the bootstrap of V − V_shifted). Target: each < 10 % of the paper-scale total."""
    tr = [r.id for r in corpus.train]
    pros_g = [to_gesture_rate(held[k].prosody, n_frames=held[k].angles.shape[0],
                              dst_rate=bundle.fps, kind="features") for k in tr]
    fg = [gesture_features(held[k].angles) for k in tr]
    t, parts = {}, {}
    for v in VARIANTS:
        t0 = time.perf_counter()
        parts[v] = train_step3([lab[k][0] for k in tr], [lab[k][1] for k in tr], pros_g, fg,
                               n_gesture=5, n_prosody=5, variants=(v,), random_state=seed,
                               gamma_gp=bundle.gamma_gp)  # Γ_gp_lag warm-started (issue 11)
        train_s = time.perf_counter() - t0
        bundle.step3 = parts[v]
        t0 = time.perf_counter()
        evaluate_systems(bundle, [held[r.id] for r in corpus.test],
                         train=[held[k] for k in tr], n_draws=n_draws, seed=seed,
                         systems=beyond_systems((v,), paper=False))
        eval_s = time.perf_counter() - t0
        t[f"{v}: training"] = train_s
        t[f"{v}: evaluation (+ shifted, × {n_draws} draws)"] = eval_s
        t[f"{v}: **added in all** (target < 10 % of total)"] = train_s + eval_s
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
    bundle.neural = net
    t0 = time.perf_counter()
    evaluate_systems(bundle, [held[r.id] for r in corpus.test], train=[held[k] for k in tr],
                     n_draws=n_draws, seed=seed, systems=beyond_systems(("neural",), paper=False))
    t[f"neural: evaluation (+ shifted, × {n_draws} draws)"] = time.perf_counter() - t0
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
    t0 = time.perf_counter()
    coupling_diagnostic([inp(r) for r in corpus.train], [inp(r) for r in corpus.test],
                        fps=bundle.fps, n_shifts=500, seed=seed)
    t["coupling diagnostic (500 shifts)"] = time.perf_counter() - t0
    systems = system_names(default_only=True)
    weights = fit_fixed_cca_weights([held[r.id] for r in corpus.train], fps=bundle.fps)
    collected = [collect_system_draws(bundle, held[r.id], index=i, weights=weights,
                                      systems=systems, n_draws=n_draws, seed=seed)
                 for i, r in enumerate(corpus.test)]
    t0 = time.perf_counter()
    differences(collected, systems, n_boot=1000, fps=bundle.fps, seed=seed)
    t["bootstrap of the paired differences (1000 replicates)"] = time.perf_counter() - t0
    t["coupling diagnostic + bootstrap (issue 8 target < 5 s)"] = sum(t.values())
    return t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-demo", action="store_true", help="skip timing the demo main job")
    ap.add_argument("--paper-minutes", type=float, default=7.0)
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="bench_pipeline_"))
    os.environ["ANALYSIS_DATA_DIR"] = str(tmp / "data")
    os.environ["ANALYSIS_RUNS_DIR"] = str(tmp / "runs")  # read by core.config at each call

    rows = []
    print(f"machine: {_machine()}", flush=True)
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
    print("\n| what | median (s) | runs (s) |\n|---|---|---|")
    for name, v in rows:
        print(f"| {name} | {statistics.median(v):.2f} | {', '.join(f'{x:.2f}' for x in v)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
