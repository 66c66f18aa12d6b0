"""Issue 24 on real speech: every system against its shifted-prosody control on the speech-timing
metrics, on the andrew clips of ``../shared/data/styletalk-samples`` (3DMM pose + speech).

The two clips (25 s and 27 s, one speaker, Deep3DFaceRecon pose at 30 fps: corpus format
``deep3dface-mat``) are read through a manifest written to a temporary folder; two folds (train
on one clip, test on the other), pooled by :func:`analysis.evaluation.table1.evaluate_folds`
(each fold's own models). Per fold: Λ_g, Λ_p (§3.1), Γ_gp and the IOHMM (§3.2, §5), the
step-iii variants (issue 11) and the neural baseline (issue 24), all on that fold's training
clip; then every prosody-driven system and its ``*_shifted`` control, ``n_draws`` draws each,
intervals from the moving-block bootstrap.

Prints one table: for every prosody-driven system V, ``V − V_shifted`` on ``speech_speed_gap``
(↓), ``speech_speed_gap_pitch`` (↓), ``beat_align`` (↑), ε_e and ε_m, mean [95 % CI], and the
verdicts on ``speech_speed_gap`` and ``speech_speed_gap_all`` (all frames, pauses silent); ``--out`` also writes the result json. Not a timed bench: the
result is the table (figures go to bench/README.md).

Run:  [ANALYSIS_SHARED_DATA=/path/to/shared/data] PYTHONPATH=src python bench/bench_real_speech.py [--n-draws 10] [--n-init 3] [--out x.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from analysis import models
from analysis.core import config
from analysis.core.jsonable import to_jsonable
from analysis.corpus.manifest import load_manifest
from analysis.evaluation.beyond import BEYOND, beyond_systems
from analysis.evaluation.registry import REGISTRY
from analysis.evaluation.table1 import Fold, HeldOutRecording, evaluate_folds
from analysis.features.gesture import gesture_features
from analysis.features.prosody import extract_prosody, to_gesture_rate
from analysis.models.neural import train_neural
from analysis.models.variants import train_step3

CLIPS = ("andrew_clip_1", "andrew_clip_2")
COLUMNS = ("speech_speed_gap", "speech_speed_gap_all", "speech_speed_gap_pitch", "beat_align",
           "euclidean", "mahalanobis")


def andrew_manifest(folder: Path) -> Path:
    root = config.shared_data_dir()
    if root is None or not (root / "styletalk-samples" / "3DMM").is_dir():
        sys.exit("../shared/data/styletalk-samples is absent (set ANALYSIS_SHARED_DATA to the "
                 "folder holding it): nothing to run")
    src = root / "styletalk-samples"
    recs = [{"id": c, "split": s, "audio": str(src / "wav" / f"{c}.wav"),
             "pose": {"path": str(src / "3DMM" / f"{c}.mat"), "format": "deep3dface-mat"}}
            for c, s in zip(CLIPS, ("train", "test"))]
    m = folder / "andrew.yaml"
    m.write_text(yaml.safe_dump({"name": "andrew", "license": "MIT (styletalk samples)",
                                 "recordings": recs}))
    return m


def train_fold(ang, pf, train, *, n_init, max_iter, seed):
    """Every model of one fold on its training clips; returns the bundle and the seconds each
    part took (CPU)."""
    t = {}
    c0 = time.process_time()
    lg = models.train_gesture_model([ang[k] for k in train], fps=30.0, random_state=seed,
                                    n_init=n_init, max_iter=max_iter)
    lp = models.train_prosody_model([pf[k].features for k in train], random_state=seed,
                                    n_init=n_init, max_iter=max_iter)
    t["stage1"] = time.process_time() - c0
    lab = {k: (lg.branch_labels(gesture_features(ang[k])),
               models.prosody_labels_at_gesture_rate(lp, pf[k].features, ang[k].shape[0],
                                                     fps=30.0)) for k in train}
    c0 = time.process_time()
    gg = models.train_joint_model([models.joint_label_stream(*lab[k]) for k in train],
                                  n_gesture=5, n_prosody=5, random_state=seed, n_init=n_init,
                                  max_iter=max_iter)
    io = models.train_iohmm([lab[k][1] for k in train], [lab[k][0] for k in train], n_prosody=5,
                            n_gesture=5, random_state=seed, n_init=n_init, max_iter=max_iter)
    t["stage2"] = time.process_time() - c0
    p30 = [to_gesture_rate(pf[k].features, n_frames=ang[k].shape[0], kind="features")
           for k in train]
    fg = [gesture_features(ang[k]) for k in train]
    c0 = time.process_time()
    s3 = train_step3([lab[k][0] for k in train], [lab[k][1] for k in train], p30, fg,
                     n_gesture=5, n_prosody=5, random_state=seed, gamma_gp=gg, n_init=n_init,
                     max_iter=max_iter)
    t["step3"] = time.process_time() - c0
    c0 = time.process_time()
    net = train_neural(p30, fg, random_state=seed)
    t["neural"] = time.process_time() - c0
    bundle = models.ModelBundle(
        lg, lp, gg, io, fps=30.0, mean_pose=np.concatenate([ang[k] for k in train]).mean(0).tolist(),
        label_stats=models.label_statistics([lab[k][0] for k in train], 5), step3=s3, neural=net)
    return bundle, t


def _verdict(d: dict) -> str:
    if d["ci_high"] < 0:
        return "beats its control"
    return "LOSES to its control" if d["ci_low"] > 0 else "does not beat its control"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n-draws", type=int, default=10)
    ap.add_argument("--n-boot", type=int, default=1000)
    ap.add_argument("--n-init", type=int, default=3)
    ap.add_argument("--max-iter", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        corpus = load_manifest(andrew_manifest(Path(tmp)))
        recs = {r.id: r for r in corpus.recordings}
        pf = {k: extract_prosody(recs[k].audio_path, rng=np.random.default_rng([args.seed, i]))
              for i, k in enumerate(CLIPS)}
        ang = {k: recs[k].load_pose()[0] for k in CLIPS}
    n = {k: min(ang[k].shape[0], int(pf[k].features.shape[0] * 30 / pf[k].rate)) for k in CLIPS}
    ang = {k: ang[k][:n[k]] for k in CLIPS}
    held = {k: HeldOutRecording(k, ang[k], pf[k].features, pf[k].rate, pf[k].active)
            for k in CLIPS}
    folds, times = [], []
    for test in CLIPS:
        train = [k for k in CLIPS if k != test]
        bundle, t = train_fold(ang, pf, train, n_init=args.n_init, max_iter=args.max_iter,
                               seed=args.seed)
        times.append(t)
        folds.append(Fold(bundle, [held[k] for k in train], [held[test]], name=f"test_{test}"))
    systems = beyond_systems(BEYOND, paper=True)
    res = evaluate_folds(folds, n_draws=args.n_draws, seed=args.seed, systems=systems,
                         n_boot=args.n_boot)
    ref = res["reference"]["original"]
    print(f"andrew, 2 folds (train one clip, test the other), {args.n_draws} draws; original: "
          f"speed–intensity r {ref['speech_speed_corr']:+.3f}, speed–pitch r "
          f"{ref['speech_speed_corr_pitch']:+.3f}, speed–intensity r over all frames (pauses "
          f"silent) {ref['speech_speed_corr_all']:+.3f}, beat alignment {ref['beat_align']:.3f}\n")
    print("| system | r (speed–intensity) | r (all frames) | " + " | ".join(f"{c}: V − V_shifted" for c in COLUMNS)
          + " | verdict (speech_speed_gap) |")
    print("|---|---|---|" + "---|" * len(COLUMNS) + "---|")
    for v, row in res["differences_vs_shifted"].items():
        cells = [f"{row[c]['mean']:+.3f} [{row[c]['ci_low']:+.3f}, {row[c]['ci_high']:+.3f}]"
                 for c in COLUMNS]
        verdict = "; ".join(f"{g}: " + _verdict(row[g]) for g in ("speech_speed_gap",
                                                                  "speech_speed_gap_all"))
        r = res["systems"][v]["speech_speed_corr"]["mean"]
        ra = res["systems"][v]["speech_speed_corr_all"]["mean"]
        print(f"| {v} | {r:+.3f} | {ra:+.3f} | " + " | ".join(cells) + f" | {verdict} |")
    others = [s for s in systems if not REGISTRY[s].prosody_driven and not REGISTRY[s].shifted_of]
    for g in ("speech_speed_gap", "speech_speed_gap_all"):
        print(f"\nControls without prosody ({g}, mean ± std over draws): " + ", ".join(
            f"{s} {res['systems'][s][g]['mean']:.3f} ± {res['systems'][s][g]['std']:.3f}"
            for s in others))
    print("Training CPU seconds per fold: " + "; ".join(
        ", ".join(f"{k} {v:.1f}" for k, v in t.items()) for t in times))
    if args.out:
        args.out.write_text(json.dumps({"result": res, "train_cpu_s": times}, indent=1,
                                       default=to_jsonable) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
