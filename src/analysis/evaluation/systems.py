"""Table 1 of §5 with honest controls: every system on every test recording, many draws.

Systems
-------
``joint_hmm``
    The paper's method: Γ_gp decodes the prosody labels (§4 iii).
``iohmm``
    The paper's baseline: IOHMM labels replace step iii.
``random_labels``
    Gesture labels drawn from the training segment statistics, no prosody: the control that
    shows whether prosody helps at all.
``mean_pose``
    The constant training mean pose: the motionless head the Euclidean metric favours.
``oracle_labels``
    The true Stage-I gesture labels of the test recording (Λ_g's Viterbi labels of its own
    motion): an upper bound for step iii.

Every stochastic system is synthesised ``n_draws`` times (seeds derived from ``seed``, the
recording index and the draw); each metric is averaged over test recordings per draw, then its
mean and standard deviation over draws are reported. ``reference.original`` gives the
distribution metrics of the true motion itself (its CCA with prosody, its jerk), for scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..features.gesture import gesture_features
from ..features.prosody import to_gesture_rate
from ..stages import ModelBundle, prosody_labels_at_gesture_rate
from ..synthesis.generate import (predict_gesture_labels, random_gesture_labels,
                                  synthesize_from_labels)
from .metrics import cca, evaluate, mean_jerk

__all__ = ["SYSTEMS", "HeldOutRecording", "evaluate_systems", "format_table1", "PAPER_TABLE1"]

SYSTEMS = ("joint_hmm", "iohmm", "random_labels", "mean_pose", "oracle_labels")
METRICS = ("euclidean", "mahalanobis", "cca", "jerk", "velocity_hellinger", "frechet")
#: Table 1 of the paper (MVGL-MASAL corpus, one test story).
PAPER_TABLE1 = {"joint_hmm": {"euclidean": 12.518, "mahalanobis": 1.798},
                "iohmm": {"euclidean": 13.287, "mahalanobis": 1.857}}


@dataclass
class HeldOutRecording:
    """One test recording: its id, true angles (n_frames, 3) at 30 fps and prosody f^p at 100 Hz."""

    id: str
    angles: np.ndarray
    prosody: np.ndarray
    prosody_rate: float = 100.0


def _system_motion(system: str, models: ModelBundle, rec_labels: dict, n_frames: int,
                   rng: np.random.Generator, method: str) -> np.ndarray:
    if system == "mean_pose":
        return np.tile(np.asarray(models.mean_pose, dtype=float), (n_frames, 1))
    if system == "oracle_labels":
        lg = rec_labels["oracle"]
    elif system == "random_labels":
        lg = random_gesture_labels(models.label_stats, n_frames, rng.spawn(1)[0])
    else:
        lg = rec_labels[system]
    return synthesize_from_labels(models, lg, rng, method=method, system=system).angles


def evaluate_systems(models: ModelBundle, recordings: list[HeldOutRecording], *, n_draws: int = 10,
                     seed: int = 0, method: str = "sample", systems=SYSTEMS,
                     keep_draws: bool = False) -> dict:
    """Evaluate every system; returns the ``systems`` part of ``metrics.json`` and more.

    Returns
    -------
    dict with keys
        ``systems``: {system: {metric: {"mean", "std"}}},
        ``per_recording``: {system: {recording id: {metric: mean over draws}}},
        ``reference``: {"original": {"cca", "jerk"}},
        ``n_draws``, ``method``, ``test``.
    """
    if not recordings:
        raise ParameterError("no test recordings to evaluate: the manifest needs a `split: test` one")
    unknown = [s for s in systems if s not in SYSTEMS]
    if unknown:
        raise ParameterError(f"unknown systems {unknown}: choose from {list(SYSTEMS)}")
    if n_draws < 1:
        raise ParameterError(f"n_draws={n_draws} must be at least 1")
    # draws[system][draw][rec] = metrics dict
    draws = {s: [[None] * len(recordings) for _ in range(n_draws)] for s in systems}
    reference = []
    for r, rec in enumerate(recordings):
        n_frames = rec.angles.shape[0]
        pros30 = to_gesture_rate(rec.prosody, n_frames=n_frames, src_rate=rec.prosody_rate,
                                 dst_rate=models.fps, kind="features")
        lp = prosody_labels_at_gesture_rate(models.lambda_p, rec.prosody, n_frames,
                                            prosody_rate=rec.prosody_rate, fps=models.fps)
        labels = {"oracle": models.lambda_g.branch_labels(gesture_features(rec.angles))}
        for s in ("joint_hmm", "iohmm"):
            if s in systems:
                labels[s] = predict_gesture_labels(models, lp, system=s)
        cov = np.cov(rec.angles, rowvar=False)
        reference.append({"cca": cca(pros30, rec.angles), "jerk": mean_jerk(rec.angles, models.fps)})
        for si, s in enumerate(SYSTEMS):
            if s not in systems:
                continue
            for d in range(n_draws):
                rng = np.random.default_rng([seed, r, d, si])
                motion = _system_motion(s, models, labels, n_frames, rng, method)
                draws[s][d][r] = evaluate(rec.angles, motion, prosody=pros30, fps=models.fps,
                                          cov=cov)
    out = {"systems": {}, "per_recording": {}, "n_draws": n_draws, "method": method,
           "test": [rec.id for rec in recordings]}
    for s in systems:
        per_draw = {m: np.array([[draws[s][d][r][m] for r in range(len(recordings))]
                                 for d in range(n_draws)]) for m in METRICS}
        out["systems"][s] = {m: {"mean": float(v.mean(axis=1).mean()),
                                 "std": float(v.mean(axis=1).std(ddof=1)) if n_draws > 1 else 0.0}
                             for m, v in per_draw.items()}
        out["per_recording"][s] = {rec.id: {m: float(per_draw[m][:, r].mean()) for m in METRICS}
                                   for r, rec in enumerate(recordings)}
    out["reference"] = {"original": {k: float(np.mean([x[k] for x in reference]))
                                     for k in ("cca", "jerk")}}
    return out


_LABELS = {"euclidean": "ε_e (deg) ↓", "mahalanobis": "ε_m ↓", "cca": "CCA with prosody ↑",
           "jerk": "mean jerk (deg/s³)", "velocity_hellinger": "velocity Hellinger ↓",
           "frechet": "pose-window Fréchet ↓"}


def format_table1(result: dict, corpus_name: str = "") -> str:
    """Markdown: the paper's Table 1 beside ours, every system and metric (mean ± std over draws)."""
    systems = list(result["systems"])
    lines = [f"# Table 1 — distances between original and synthesised Euler angles",
             "", f"Corpus: {corpus_name or '?'}; test recordings: {', '.join(result['test'])}; "
             f"{result['n_draws']} synthesis draws per system (mean ± std over draws); "
             f"generation method: {result['method']}.", "",
             "## The paper (MVGL-MASAL, one Turkish speaker)", "",
             "| | Γ_gp | IOHMM |", "|---|---|---|",
             f"| ε_e | {PAPER_TABLE1['joint_hmm']['euclidean']} | {PAPER_TABLE1['iohmm']['euclidean']} |",
             f"| ε_m | {PAPER_TABLE1['joint_hmm']['mahalanobis']} | {PAPER_TABLE1['iohmm']['mahalanobis']} |",
             "", "## This run, with controls", "",
             "| metric | " + " | ".join(systems) + " | original |",
             "|---|" + "---|" * (len(systems) + 1)]
    ref = result.get("reference", {}).get("original", {})
    for m in METRICS:
        cells = [f"{result['systems'][s][m]['mean']:.3f} ± {result['systems'][s][m]['std']:.3f}"
                 for s in systems]
        orig = {"euclidean": "0", "mahalanobis": "0", "velocity_hellinger": "0", "frechet": "0"}
        o = f"{ref[m]:.3f}" if m in ref else orig.get(m, "")
        lines.append(f"| {_LABELS[m]} | " + " | ".join(cells) + f" | {o} |")
    lines += ["", "`mean_pose` is a motionless head: it wins on the Euclidean metric by construction, "
              "which is why the distribution metrics (CCA, jerk, velocity Hellinger, Fréchet) "
              "stand beside it. `oracle_labels` uses the test recording's own Stage-I labels "
              "(an upper bound for step iii); `random_labels` ignores prosody."]
    return "\n".join(lines) + "\n"
