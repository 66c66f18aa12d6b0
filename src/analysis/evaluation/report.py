"""Table 1 in words: the markdown of ``table1.md`` and the plain verdicts beside it.

Everything here reads the result dict of :func:`analysis.evaluation.table1.evaluate_folds`
(``metrics.json``) and computes nothing new: the paper's Table 1 beside ours (mean ± std over
draws), the original motion's reference values, the paired differences with their 95 %
intervals, and one sentence per comparison (:func:`verdicts`, the "In words" section).
"""

from __future__ import annotations

import numpy as np

from analysis.evaluation.table1 import DIFFERENCE_METRICS, METRICS

__all__ = ["PAPER_TABLE1", "verdicts", "format_table1"]

#: Table 1 of the paper (MVGL-MASAL corpus, one test story).
PAPER_TABLE1 = {"joint_hmm": {"euclidean": 12.518, "mahalanobis": 1.798},
                "iohmm": {"euclidean": 13.287, "mahalanobis": 1.857}}

_LABELS = {"euclidean": "ε_e (deg) ↓", "mahalanobis": "ε_m ↓",
           "cca": "CCA with prosody (fixed weights; compare with original)",
           "cca_gap": "\\|CCA − CCA original\\| ↓", "jerk": "mean jerk (deg/s³)",
           "velocity_hellinger": "velocity Hellinger ↓", "frechet": "pose-window Fréchet ↓"}


#: short column heads of the systems table (the full names are listed under it)
_COLUMNS = {"euclidean": "ε_e (deg) ↓", "mahalanobis": "ε_m ↓", "cca": "CCA",
            "cca_gap": "CCA gap ↓", "jerk": "jerk (deg/s³)", "velocity_hellinger": "vel. Hellinger ↓",
            "frechet": "Fréchet (deg²) ↓"}


def _excludes_zero(d: dict) -> bool:
    return bool(np.isfinite(d["ci_low"]) and (d["ci_low"] > 0 or d["ci_high"] < 0))


def verdicts(result: dict, metrics=("euclidean", "mahalanobis")) -> list[str]:
    """One plain sentence per comparison of the paper's distances: does ``joint_hmm`` (or V)
    beat the control, lose to it, or neither, judged by the 95 % interval."""
    out = []
    names = {"euclidean": "ε_e", "mahalanobis": "ε_m", "cca_gap": "the CCA gap"}
    pairs = [("joint_hmm", c, d) for c, d in result.get("differences", {}).items()]
    pairs += [(v, f"{v}'s shifted control", d)
              for v, d in result.get("differences_vs_shifted", {}).items() if v != "joint_hmm"]
    for a, c, row in pairs:
        for m in metrics:
            d = row[m]
            if d["ci_high"] < 0:
                verdict = "beats"
            elif d["ci_low"] > 0:
                verdict = "LOSES to"
            else:
                verdict = "does NOT beat (interval includes 0)"
            out.append(f"{a} {verdict} {c} on {names[m]}: {d['mean']:+.3f} "
                       f"[{d['ci_low']:+.3f}, {d['ci_high']:+.3f}]")
    return out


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
             "", "## This run, with controls", "",
             "| system | " + " | ".join(_COLUMNS[m] for m in METRICS) + " |",
             "|---|" + "---|" * len(METRICS)]
    orig = {"euclidean": "0", "mahalanobis": "0", "cca_gap": "0", "velocity_hellinger": "0",
            "frechet": "0"}
    if "cca" in ref:
        orig["cca"] = f"{ref['cca']:.3f}"
    if "jerk" in ref:
        orig["jerk"] = f"{ref['jerk']:.1f} raw / {ref.get('jerk_smoothed', float('nan')):.1f} smoothed"
    for s in systems:  # one row per system: a table of many systems still reads in a terminal
        cells = []
        for m in METRICS:
            e = result["systems"][s][m]
            star = "*" if m in diffs.get(s, {}) and _excludes_zero(diffs[s][m]) else ""
            cells.append(f"{e['mean']:.3f} ± {e['std']:.3f}{star}")
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    lines.append("| original | " + " | ".join(orig.get(m, "") for m in METRICS) + " |")
    lines += ["", "Columns: " + "; ".join(f"{_COLUMNS[m]} = {_LABELS[m]}" for m in METRICS
                                          if _COLUMNS[m] != _LABELS[m]) + "."]
    lines += ["", "`*`: the 95 % interval of `joint_hmm` − that system excludes 0 (below).", ""]
    for title, block in (("joint_hmm − control", diffs),
                         ("system − its shifted-prosody control",
                          result.get("differences_vs_shifted", {}))):
        if not block:
            continue
        lines += [f"## Paired differences: {title} (mean [95 % CI], p)", "",
                  "| | " + " | ".join(DIFFERENCE_METRICS) + " |",
                  "|---|" + "---|" * len(DIFFERENCE_METRICS)]
        for s, row in block.items():
            cells = []
            for m in DIFFERENCE_METRICS:
                d = row[m]
                mark = " **≠0**" if _excludes_zero(d) else ""
                cells.append(f"{d['mean']:+.3f} [{d['ci_low']:+.3f}, {d['ci_high']:+.3f}], "
                             f"p={d['p_value']:.3f}{mark}")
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
              "the prosody. `mean_pose` is a motionless head (it wins on ε_e by construction); "
              "`oracle_labels` uses the test recording's own Stage-I labels (an upper bound for "
              "step iii); `random_labels` ignores prosody. The original's jerk is given raw and "
              "after the systems' step-v smoothing."]
    return "\n".join(lines) + "\n"
