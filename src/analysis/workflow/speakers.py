"""The per-speaker summary of a sweep (the end of ``sweep.md``): does prosody drive the head?

For every speaker (corpus) × grid point, over the cells that finished:

* the coupling diagnostic's p-values (:func:`analysis.evaluation.coupling.coupling_diagnostic`,
  ``metrics.json["coupling"]``): the label mutual information of the training split (pooled, at
  lag 0 and at the best lag of the profile, the look-elsewhere effect paid) and the continuous
  prosody-motion canonical correlation on the test split, each against its circular-shift null;
  one cell: the value; several: ``median (min–max)`` over the seeds (p-values are not averaged);
* each prosody-driven system ``V`` against its own shifted-prosody control, ``V − V_shifted``
  on ε_e and ε_m (``metrics.json["differences_vs_shifted"]``, negative = the prosody's timing
  helps): one cell: its moving-block bootstrap estimate and 95 % interval; several: the mean over
  seeds and its 95 % Student-t interval, followed by ``k/n`` = the cells whose own bootstrap
  interval lies below 0.

Verdict (choice, conservative): ``V`` beats its shifted control on a speaker when every finished
cell's bootstrap interval of ``V − V_shifted`` lies below 0 on both ε_e and ε_m; the column
lists those systems, or says plainly that none did. The spread over seeds is over model training
and synthesis draws (and, for the demo speaker, over speakers); the bootstrap interval is over
the test frames.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

from scipy.stats import t as student_t

__all__ = ["speaker_summary", "COUPLING_P_VALUES"]

#: ``sweep.csv`` columns of the coupling p-values shown, with their headings.
COUPLING_P_VALUES = (
    ("coupling.labels.pooled.p_value", "p MI(ℓ^g; ℓ^p)"),
    ("coupling.labels.pooled.lag_profile.max_p_value", "p MI best lag"),
    ("coupling.continuous.p_value", "p CCA (test)"),
)
DIFF_METRICS = (("euclidean", "ε_e"), ("mahalanobis", "ε_m"))


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and \
        math.isfinite(float(v)) else None


def _p_cell(vals: list[float]) -> str:
    if not vals:
        return "–"
    if len(vals) == 1:
        return f"{vals[0]:.3g}"
    s = sorted(vals)
    mid = len(s) // 2
    med = s[mid] if len(s) % 2 else 0.5 * (s[mid - 1] + s[mid])
    return f"{med:.3g} ({s[0]:.3g}–{s[-1]:.3g})"


def _diff_cell(rows: list[dict], col: str) -> tuple[str, bool]:
    """Text of one ``V − V_shifted`` entry and whether every cell's bootstrap CI is below 0."""
    means = [(_num(r.get(col)), _num(r.get(col + ".ci_high")), _num(r.get(col + ".ci_low")))
             for r in rows]
    means = [m for m in means if m[0] is not None]
    if not means:
        return "–", False
    below = sum(hi is not None and hi < 0 for _, hi, _ in means)
    all_below = below == len(means) and len(means) == len(rows)
    if len(means) == 1:
        m, hi, lo = means[0]
        ci = f" [{lo:+.3f}, {hi:+.3f}]" if lo is not None and hi is not None else ""
        return f"{m:+.3f}{ci}", all_below
    vals = [m for m, _, _ in means]
    n = len(vals)
    mean = sum(vals) / n
    sd = math.sqrt(sum((v - mean) ** 2 for v in vals) / (n - 1))
    h = float(student_t.ppf(0.975, n - 1)) * sd / math.sqrt(n)
    return f"{mean:+.3f} [{mean - h:+.3f}, {mean + h:+.3f}] {below}/{n}", all_below


def speaker_summary(rows: Sequence[dict], keys: Sequence[str]) -> str:
    """Markdown of the per-speaker section from ``sweep.csv`` rows (empty if nothing finished).

    Parameters
    ----------
    rows : list of dict
        :func:`analysis.workflow.sweep.cell_row` rows (``corpus``, ``status``, the swept keys,
        ``coupling.*`` and ``vs_shifted.<V>.<metric>[.ci_low|.ci_high|.p_value]``).
    keys : list of str
        The swept parameters (one table row per speaker × grid point).
    """
    finished = [r for r in rows if r.get("status") in ("done", "skipped")]
    if not finished:
        return ""
    order = ("joint_hmm", "iohmm")  # the paper's system and its baseline first, then the rest
    systems = sorted({c.split(".")[1] for r in finished for c in r
                      if c.startswith("vs_shifted.") and c.count(".") == 2},
                     key=lambda v: (order.index(v) if v in order else len(order), v))
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r.get("corpus") or "",) + tuple(r.get(k) for k in keys), []).append(r)
    head = (["corpus"] + list(keys) + ["n"] + [h for _, h in COUPLING_P_VALUES]
            + [f"{v} − shifted, {m}" for v in systems for _, m in DIFF_METRICS]
            + ["beats its shifted control"])
    lines = ["## Per speaker: does prosody drive the head?", "",
             "Coupling p-values (circular-shift nulls; one cell: the value, several: median "
             "(min–max) over seeds) and, for each prosody-driven system V, V − V_shifted (its "
             "own prosody circularly shifted by ≥ 10 s; negative = the prosody's timing lowers "
             "the error): one cell: bootstrap estimate [95 % interval]; several: mean over seeds "
             "[95 % Student-t interval] k/n = cells whose own bootstrap interval is below 0. "
             "A system beats its shifted control on a speaker only when every finished cell's "
             "interval is below 0 on ε_e and ε_m.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for point, members in groups.items():
        done = [r for r in members if r.get("status") in ("done", "skipped")]
        cells = [point[0] or "–"] + [str(v) for v in point[1:]] + [str(len(done))]
        cells += [_p_cell([v for v in (_num(r.get(c)) for r in done) if v is not None])
                  for c, _ in COUPLING_P_VALUES]
        winners = []
        for v in systems:
            ok = bool(done)
            for metric, _ in DIFF_METRICS:
                text, below = _diff_cell(done, f"vs_shifted.{v}.{metric}")
                cells.append(text)
                ok = ok and below
            if ok:
                winners.append(v)
        cells.append(", ".join(winners) if winners else
                     ("none: not shown on this speaker" if done else "–"))
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)
