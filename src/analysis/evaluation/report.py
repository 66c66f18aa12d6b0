"""Table 1 in words: the markdown of ``table1.md`` and the plain verdicts beside it.

Everything here reads the result dict of :func:`analysis.evaluation.table1.evaluate_folds`
(``metrics.json``) and computes nothing new: the paper's Table 1 beside ours (mean ± std over
draws), the original motion's reference values, the paired differences with their 95 %
intervals, and one sentence per comparison (:func:`verdicts`, the "In words" section).
"""

from __future__ import annotations

import numpy as np

from analysis.evaluation.registry import REGISTRY
from analysis.evaluation.stats import format_p
from analysis.evaluation.table1 import DIFFERENCE_METRICS, METRICS

__all__ = ["PAPER_TABLE1", "DISTRIBUTION_METRICS", "verdicts", "format_table1"]

#: Table 1 of the paper (MVGL-MASAL corpus, one test story).
PAPER_TABLE1 = {"joint_hmm": {"euclidean": 12.518, "mahalanobis": 1.798},
                "iohmm": {"euclidean": 13.287, "mahalanobis": 1.857}}

_LABELS = {"euclidean": "ε_e (deg) ↓", "mahalanobis": "ε_m ↓",
           "cca": "CCA with prosody (fixed weights; compare with original)",
           "cca_gap": "\\|CCA − CCA original\\| ↓", "jerk": "mean jerk (deg/s³)",
           "velocity_hellinger": "velocity Hellinger ↓", "frechet": "pose-window Fréchet ↓",
           "speech_speed_corr": "speed–intensity correlation (1 s windows, active frames; compare "
                                "with original)",
           "speech_speed_gap": "\\|speed–intensity r − original\\| ↓",
           "speech_speed_corr_pitch": "speed–pitch correlation (1 s windows, active frames; "
                                      "compare with original)",
           "speech_speed_gap_pitch": "\\|speed–pitch r − original\\| ↓",
           "beat_align": "beat alignment (BEAT) ↑",
           "speech_speed_corr_all": "speed–intensity correlation, all frames with pauses silent",
           "speech_speed_gap_all": "\\|speed–intensity r (all frames) − original\\| ↓"}


#: short column heads of the systems table (the full names are listed under it)
_COLUMNS = {"euclidean": "ε_e (deg) ↓", "mahalanobis": "ε_m ↓", "cca": "CCA",
            "cca_gap": "CCA gap ↓", "jerk": "jerk (deg/s³)", "velocity_hellinger": "vel. Hellinger ↓",
            "frechet": "Fréchet (deg²) ↓",
            "speech_speed_corr": "speed–I r", "speech_speed_gap": "speed–I gap ↓",
            "speech_speed_corr_pitch": "speed–P r", "speech_speed_gap_pitch": "speed–P gap ↓",
            "beat_align": "beat align ↑", "speech_speed_corr_all": "speed–I r (all)",
            "speech_speed_gap_all": "speed–I gap (all) ↓"}
#: the speech-timing metrics of issue 24: their own systems table and differences table
_TIMING = ("speech_speed_corr", "speech_speed_gap", "speech_speed_corr_pitch",
           "speech_speed_gap_pitch", "beat_align", "speech_speed_corr_all", "speech_speed_gap_all")


def _excludes_zero(d: dict) -> bool:
    """The interval excludes 0 — the same as ``p_value < 0.05`` (the one rule of
    :mod:`analysis.evaluation.stats`)."""
    return bool(np.isfinite(d["ci_low"]) and (d["ci_low"] > 0 or d["ci_high"] < 0))


#: The distribution metrics (lower is better, no bootstrap interval in ``differences``): "In
#: words" compares their means and says that it has no interval.
DISTRIBUTION_METRICS = ("velocity_hellinger", "frechet")


def verdicts(result: dict, metrics=("euclidean", "mahalanobis", "cca_gap")) -> list[str]:
    """One plain sentence per comparison: does ``joint_hmm`` (or V) beat the control, lose to
    it, or neither — judged by the 95 % interval on the metrics of ``metrics`` that have one
    (ε_e, ε_m, the CCA gap), and by the means, said so, on :data:`DISTRIBUTION_METRICS`
    (velocity Hellinger, Fréchet) where the run has them."""
    out = []
    names = {"euclidean": "ε_e", "mahalanobis": "ε_m", "cca_gap": "the CCA gap",
             "velocity_hellinger": "velocity Hellinger", "frechet": "pose-window Fréchet"}
    systems = result.get("systems", {})
    pairs = [("joint_hmm", c, c, d) for c, d in result.get("differences", {}).items()]
    pairs += [(v, f"{v}'s shifted control", next((t for t in systems if t in REGISTRY
                                                  and REGISTRY[t].shifted_of == v), None), d)
              for v, d in result.get("differences_vs_shifted", {}).items() if v != "joint_hmm"]
    for a, c, control, row in pairs:
        for m in metrics:
            if m not in row:
                continue
            d = row[m]
            if d["ci_high"] < 0:
                verdict = "beats"
            elif d["ci_low"] > 0:
                verdict = "LOSES to"
            else:
                verdict = "does NOT beat (interval includes 0)"
            out.append(f"{a} {verdict} {c} on {names[m]}: {d['mean']:+.3f} "
                       f"[{d['ci_low']:+.3f}, {d['ci_high']:+.3f}]")
        for m in DISTRIBUTION_METRICS:
            try:
                va, vc = systems[a][m]["mean"], systems[control][m]["mean"]
            except KeyError:
                continue
            if not (np.isfinite(va) and np.isfinite(vc)):
                continue
            side = "lower (better) than" if va < vc else "higher (worse) than" if va > vc else "equal to"
            out.append(f"{a} is {side} {c} on {names[m]}: {va:.3f} vs {vc:.3f} "
                       "(means over draws; no interval)")
    return out


def _mean_pose_note(result: dict) -> str:
    """The footnote on ``mean_pose``, as this run's ε_e interval says (not as expected)."""
    d = result.get("differences", {}).get("mean_pose", {}).get("euclidean")
    what = "`mean_pose` is a motionless head at the training mean pose"
    if d is None or not np.isfinite(d["ci_low"]):
        return what + "."
    if d["ci_low"] > 0:
        return (what + "; in this run it beats `joint_hmm` on ε_e (a still head at the average "
                "pose is close to any motion under a frame-wise distance), which is why ε_e alone "
                "does not rank systems.")
    if d["ci_high"] < 0:
        return what + "; in this run `joint_hmm` beats it even on ε_e."
    return what + "; in this run `joint_hmm` and it do not differ on ε_e (the interval holds 0)."


def format_table1(result: dict, corpus_name: str = "") -> str:
    """Markdown: the paper's Table 1 beside ours (mean ± std over draws), the originals, and
    the paired differences with their 95 % intervals. ``*`` after a control's value: the
    interval of ``joint_hmm − control`` on that metric excludes 0. The systems table has one
    row per system (and the original last), one column per metric: with the step-iii variants
    (``table1_beyond.md``, 14 systems) it stays 8 columns wide."""
    systems = list(result["systems"])
    diffs = result.get("differences", {})
    ref = result.get("reference", {}).get("original", {})
    lines = ["# Table 1 — distances between original and synthesised Euler angles",
             "", f"Corpus: {corpus_name or '?'}; test recordings: {', '.join(result['test'])}; "
             f"{result['n_draws']} synthesis draws per system (mean ± std over draws); "
             f"generation method: {result['method']}.", "",
             "## The paper (MVGL-MASAL, one Turkish speaker)", "",
             "| | Γ_gp | IOHMM |", "|---|---|---|",
             f"| ε_e | {PAPER_TABLE1['joint_hmm']['euclidean']} | {PAPER_TABLE1['iohmm']['euclidean']} |",
             f"| ε_m | {PAPER_TABLE1['joint_hmm']['mahalanobis']} | {PAPER_TABLE1['iohmm']['mahalanobis']} |",
             "", "## This run, with controls", ""]
    orig = {"euclidean": "0", "mahalanobis": "0", "cca_gap": "0", "velocity_hellinger": "0",
            "frechet": "0", "speech_speed_gap": "0", "speech_speed_gap_pitch": "0",
            "speech_speed_gap_all": "0"}
    for key in ("cca", "speech_speed_corr", "speech_speed_corr_pitch", "beat_align",
                "speech_speed_corr_all"):
        if key in ref:
            orig[key] = f"{ref[key]:.3f}"
    if "jerk" in ref:
        orig["jerk"] = f"{ref['jerk']:.1f} raw / {ref.get('jerk_smoothed', float('nan')):.1f} smoothed"
    have = result["systems"][systems[0]] if systems else {}
    for title, group in (("", [m for m in METRICS if m not in _TIMING]),
                         ("### Speech timing: does the head move when the speech does?", _TIMING)):
        group = [m for m in group if m in have]   # a metrics.json from before a metric existed
        if not group:
            continue
        lines += ([title, ""] if title else []) + [
            "| system | " + " | ".join(_COLUMNS[m] for m in group) + " |",
            "|---|" + "---|" * len(group)]
        for s in systems:  # one row per system: a table of many systems still reads in a terminal
            cells = []
            for m in group:
                e = result["systems"][s][m]
                star = "*" if m in diffs.get(s, {}) and _excludes_zero(diffs[s][m]) else ""
                cells.append(f"{e['mean']:.3f} ± {e['std']:.3f}{star}")
            lines.append(f"| {s} | " + " | ".join(cells) + " |")
        lines.append("| original | " + " | ".join(orig.get(m, "") for m in group) + " |")
        lines += ["", "Columns: " + "; ".join(f"{_COLUMNS[m]} = {_LABELS[m]}" for m in group
                                              if _COLUMNS[m] != _LABELS[m]) + ".", ""]
    lines += ["`*`: the 95 % interval of `joint_hmm` − that system excludes 0 (below).", ""]
    for title, block in (("joint_hmm − control", diffs),
                         ("system − its shifted-prosody control",
                          result.get("differences_vs_shifted", {}))):
        if not block:
            continue
        lines += [f"## Paired differences: {title} (mean [95 % CI], p)", ""]
        for part in ([m for m in DIFFERENCE_METRICS if m not in _TIMING],
                     [m for m in DIFFERENCE_METRICS if m in _TIMING]):
            part = [m for m in part if any(m in row for row in block.values())]
            if not part:
                continue
            lines += ["| | " + " | ".join(part) + " |", "|---|" + "---|" * len(part)]
            for s, row in block.items():
                cells = []
                for m in part:
                    if m not in row:          # a metrics.json from before the metric existed
                        cells.append("—")
                        continue
                    d = row[m]
                    mark = " **≠0**" if _excludes_zero(d) else ""
                    cells.append(f"{d['mean']:+.3f} [{d['ci_low']:+.3f}, {d['ci_high']:+.3f}], "
                                 f"p={format_p(d['p_value'])}{mark}")
                lines.append(f"| {s} | " + " | ".join(cells) + " |")
            lines.append("")
    words = verdicts(result)
    if words:
        lines += ["## In words", ""] + [f"- {w}" for w in words] + [""]
    b = result.get("bootstrap", {})
    lines += [f"Intervals: moving-block bootstrap over time (blocks of {b.get('block_s', 5):g} s) "
              f"and draws, {b.get('n_boot', '?')} replicates. Negative is better for ε_e, ε_m "
              "and the CCA gap. `shifted_prosody` is `joint_hmm` fed its own speech shifted by "
              "≥ 10 s: where `joint_hmm` does not beat it, the model does not use the timing of "
              f"the prosody. {_mean_pose_note(result)} "
              "`oracle_labels` uses the test recording's own Stage-I labels (an upper bound for "
              "step iii); `random_labels` ignores prosody. The original's jerk is given raw and "
              "after the systems' step-v smoothing."]
    return "\n".join(lines) + "\n"
