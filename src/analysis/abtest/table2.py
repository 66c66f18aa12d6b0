"""Table 2 of §5: mean A-B preference per comparison set, with confidence intervals and tests.

Every answer is first brought to its comparison's orientation: for ``first-second`` a score
< 0 means ``first`` was preferred. A pair shown as (A = first, B = second) keeps its score; a pair
shown reversed (A = second) has its sign flipped. Identical-algorithm pairs keep the raw score (it
measures a bias towards side A or B; ideally 0). Start-up pairs are dropped.

Choices where the paper is silent (it reports bare means, 15 subjects):

* **Confidence intervals**: 95 % percentile bootstrap of the mean, ``n_boot = 10 000``
  resamples from ``default_rng(seed)``. Pooled over subjects the resampling unit is the
  *subject* (a cluster bootstrap: all of a resampled subject's answers go in together), because
  one listener's answers are not independent of each other; with a single subject it falls back
  to resampling answers. Per subject, answers are resampled.
* **Test** (the verdict): ``p_value`` comes from the same bootstrap replicates as the interval,
  by the one inference rule of :mod:`analysis.evaluation.stats`
  (:func:`~analysis.evaluation.stats.inference`), so "the 95 % interval excludes 0" ⇔
  "p < 0.05" and the verdict is the interval's. When every answer is 0 there is no evidence of a preference and ``p = 1``.
* **Rank tests beside it** (not the verdict): ``p_wilcoxon``, the Wilcoxon signed-rank test of
  the oriented scores against 0 over all pooled answers (as the paper pooled its answers;
  :func:`scipy.stats.wilcoxon`, two-sided, ``zero_method="wilcox"``: "no preference" answers
  carry no sign and are dropped, the standard treatment; exact null distribution without ties,
  else the normal approximation with the tie correction — see :func:`wilcoxon_p`), and
  ``p_value_subject_means``, the same test on the per-subject means (subjects as the unit, the
  conservative reading). They answer other questions (answers as independent, or subjects as
  the unit) and may disagree with the interval; the table prints them apart from the verdict.
* **Power**: every row shows its n (answers and subjects). With fewer subjects than the
  paper's 15 (:data:`PAPER_SUBJECTS`) a line under the table says that the verdicts are not yet
  powered — a cluster bootstrap over a handful of listeners, or one listener's answers, says
  little about listeners in general — and each verdict carries "(not yet powered)";
  ``table2.json`` records ``powered``.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
from scipy.stats import wilcoxon

from analysis.core.errors import ABTestError, ParameterError
from analysis.abtest.protocol import COMPARISONS, IDENTICAL, STARTUP, Pair
from analysis.abtest.sheets import Response, read_answer_key, read_responses
from analysis.evaluation.stats import format_p, inference
from analysis.plots import abtest_scores

__all__ = ["PAPER_TABLE2", "ROWS", "oriented_scores", "analyse", "format_table2", "table2_json",
           "write_table2",
           "bootstrap_ci", "bootstrap_means", "wilcoxon_p", "PAPER_SUBJECTS"]

#: Subjects of the paper's test (§5); fewer and the verdicts are flagged as not yet powered.
PAPER_SUBJECTS = 15

#: Table 2 of the paper: mean preference per comparison (15 subjects).
PAPER_TABLE2 = {"original-joint_hmm": -0.23, "original-iohmm": -0.83, "joint_hmm-iohmm": -0.56,
                IDENTICAL: 0.04}
#: Rows of Table 2, in the paper's order.
ROWS = COMPARISONS + (IDENTICAL,)
_LABELS = {"original-joint_hmm": "Original – Γ_gp", "original-iohmm": "Original – IOHMM",
           "joint_hmm-iohmm": "Γ_gp – IOHMM", IDENTICAL: "identical pairs"}


def _as_responses(responses) -> list[Response]:
    out = []
    for i, r in enumerate(responses):
        if isinstance(r, Response):
            out.append(r)
        elif isinstance(r, dict):
            out.append(Response(r.get("subject"), r.get("pair"), r.get("score"), f"response {i}"))
        else:
            r = tuple(r)
            out.append(Response(r[0], r[1], r[2], r[3] if len(r) > 3 else f"response {i}"))
    return out


def oriented_scores(responses: Iterable, answer_key: Sequence[Pair]
                    ) -> dict[str, dict[str, list[int]]]:
    """``{comparison: {subject: [oriented scores]}}`` after every consistency check.

    Parameters
    ----------
    responses : iterable of Response, (subject, pair, score) or dicts
    answer_key : sequence of Pair

    Raises
    ------
    ABTestError
        Unknown subject, a pair not in the subject's sheet, a score that is not an integer in
        −2..2, a duplicated (subject, pair), or a subject with unanswered pairs — naming the row.
    """
    key = {(p.subject, int(p.pair)): p for p in answer_key}
    subjects = {p.subject for p in answer_key}
    seen: dict[tuple[str, int], str] = {}
    out: dict[str, dict[str, list[int]]] = defaultdict(lambda: defaultdict(list))
    for r in _as_responses(responses):
        where = r.where or "response"
        subject = str(r.subject)
        if subject not in subjects:
            raise ABTestError(f"{where}: unknown subject {subject!r}; the answer key has "
                              f"{', '.join(sorted(subjects))}")
        if isinstance(r.pair, bool) or not isinstance(r.pair, (int, np.integer)):
            raise ABTestError(f"{where}: pair={r.pair!r} is not an integer")
        pair = int(r.pair)
        if (subject, pair) not in key:
            n = sum(1 for s, _ in key if s == subject)
            raise ABTestError(f"{where}: subject {subject} has no pair {pair} (pairs 1–{n})")
        if (subject, pair) in seen:
            raise ABTestError(f"{where}: subject {subject} pair {pair} is answered twice "
                              f"(first at {seen[subject, pair]})")
        seen[subject, pair] = where
        s = r.score
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or not -2 <= s <= 2:
            raise ABTestError(f"{where}: subject {subject} pair {pair}: score {s!r} is outside "
                              "the scale −2..2 (integers: A much better −2 … B much better 2)")
        p = key[subject, pair]
        if p.comparison == STARTUP:
            continue
        if p.comparison == IDENTICAL:
            out[IDENTICAL][subject].append(int(s))
            continue
        first, _, second = p.comparison.partition("-")
        sign = 1 if (p.system_a, p.system_b) == (first, second) else -1
        out[p.comparison][subject].append(sign * int(s))
    answered = {s for s, _ in seen}
    for subject in sorted(answered):
        missing = sorted(n for s, n in key if s == subject and (s, n) not in seen)
        if missing:
            raise ABTestError(f"subject {subject} has no answer for pair(s) "
                              f"{', '.join(map(str, missing))}: every pair of a sheet needs a score")
    if not seen:
        raise ABTestError("no responses given")
    return {c: dict(v) for c, v in out.items()}


def bootstrap_ci(groups: Sequence[Sequence[float]], rng: np.random.Generator, n_boot: int = 10_000,
                 level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap CI of the mean of all values, resampling whole groups.

    With one group its values are resampled (ordinary bootstrap of the mean). The interval is
    that of :func:`analysis.evaluation.stats.inference` on :func:`bootstrap_means`.
    """
    lo, hi, _ = inference(bootstrap_means(groups, rng, n_boot), level)
    return lo, hi


def bootstrap_means(groups: Sequence[Sequence[float]], rng: np.random.Generator,
                    n_boot: int = 10_000) -> np.ndarray:
    """The bootstrap replicates of the mean of all values, resampling whole groups (one group:
    its values); empty when there are no values."""
    groups = [np.asarray(g, dtype=np.float64) for g in groups if len(g)]
    if not groups:
        return np.empty(0)
    if len(groups) == 1:
        x = groups[0]
        means = x[rng.integers(0, x.size, (n_boot, x.size))].mean(axis=1)
    else:
        sums = np.array([g.sum() for g in groups])
        counts = np.array([g.size for g in groups], dtype=np.float64)
        idx = rng.integers(0, len(groups), (n_boot, len(groups)))
        means = sums[idx].sum(axis=1) / counts[idx].sum(axis=1)
    return means


def wilcoxon_p(x: Sequence[float]) -> float:
    """Two-sided Wilcoxon signed-rank p-value against 0 (``nan`` without data, 1 if all zero).

    Zeros are dropped (``zero_method="wilcox"``). Without ties among the remaining values and
    for at most 50 of them the exact null distribution is used; otherwise (the usual case on a
    5-point scale) the normal approximation with the tie correction (``method="approx"``, no
    continuity correction). scipy's own ``method="auto"`` would fall back on a random-permutation
    test for small tied samples: unseeded, and ~0.2 s per call.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return float("nan")
    nz = x[x != 0]
    if nz.size == 0:
        return 1.0
    exact = nz.size <= 50 and np.unique(np.abs(nz)).size == nz.size
    return float(wilcoxon(nz, zero_method="wilcox", alternative="two-sided",
                          method="exact" if exact else "approx").pvalue)


def _summary(groups: dict[str, list[int]], rng, n_boot: int) -> dict:
    values = [v for g in groups.values() for v in g]
    lo, hi, p = inference(bootstrap_means(list(groups.values()), rng, n_boot))
    subject_means = [float(np.mean(g)) for g in groups.values() if g]
    return {"mean": float(np.mean(values)) if values else float("nan"), "ci_low": lo,
            "ci_high": hi, "p_value": p, "p_wilcoxon": wilcoxon_p(values), "n": len(values),
            "n_subjects": len(subject_means),
            "p_value_subject_means": wilcoxon_p(subject_means) if len(subject_means) > 1
            else float("nan"),
            "histogram": {str(s): int(sum(1 for v in values if v == s)) for s in range(-2, 3)}}


def analyse(responses: Iterable, answer_key: Sequence[Pair], *, seed: int = 0,
            n_boot: int = 10_000) -> dict:
    """Table 2: pooled and per-subject preference per comparison set and for identical pairs.

    Parameters
    ----------
    responses : iterable of Response, (subject, pair, score) or dicts
    answer_key : sequence of Pair
    seed : int
        Seeds the bootstrap (same seed → same intervals).
    n_boot : int

    Returns
    -------
    dict
        ``pooled``: {comparison: {mean, ci_low, ci_high, p_value, p_wilcoxon, n, n_subjects,
        p_value_subject_means, histogram}}; ``per_subject``: {subject: {comparison: {...}}};
        ``paper``: :data:`PAPER_TABLE2`; ``subjects``; ``seed``; ``n_boot``; ``scores``: the
        oriented scores {comparison: {subject: [...]}}.
    """
    if isinstance(n_boot, bool) or not isinstance(n_boot, (int, np.integer)) or n_boot < 100:
        raise ParameterError(f"n_boot={n_boot!r}: give an integer ≥ 100")
    scores = oriented_scores(responses, answer_key)
    rows = [r for r in ROWS if r in scores] + sorted(set(scores) - set(ROWS))
    rng = np.random.default_rng(int(seed))
    pooled = {c: _summary(scores[c], rng, n_boot) for c in rows}
    subjects = sorted({s for c in scores.values() for s in c})
    per_subject = {s: {c: _summary({s: scores[c].get(s, [])}, rng, n_boot) for c in rows}
                   for s in subjects}
    return {"pooled": pooled, "per_subject": per_subject, "paper": dict(PAPER_TABLE2),
            "subjects": subjects, "seed": int(seed), "n_boot": int(n_boot), "scores": scores}


def _verdict(comp: str, r: dict) -> str:
    if not np.isfinite(r["p_value"]) or r["p_value"] >= 0.05:
        return "no significant preference" if comp != IDENTICAL else "no side bias detected"
    if comp == IDENTICAL:
        return f"listeners favour side {'A' if r['mean'] < 0 else 'B'}"
    first, _, second = comp.partition("-")
    return f"{first if r['mean'] < 0 else second} preferred"


def _fmt(x: float, nd: int = 2) -> str:
    return "–" if not np.isfinite(x) else f"{x:+.{nd}f}"


def format_table2(result: dict, title: str = "", note: str = "") -> str:
    """Markdown: pooled Table 2 beside the paper's values, then one line per subject."""
    lines = [f"## Table 2 — A-B preference{(' — ' + title) if title else ''}", ""]
    if note:
        lines += [note, ""]
    lines += ["Score < 0 favours the first system of a comparison (the paper's scale: −2 A much "
              "better … +2 B much better, oriented per comparison). Start-up pairs dropped. "
              f"95 % cluster-bootstrap CI over subjects ({result['n_boot']} resamples, seed "
              f"{result['seed']}); p: from the same bootstrap replicates, so the interval "
              "excludes 0 exactly when p < 0.05 (the verdict). Beside it, not the verdict: "
              "Wilcoxon signed-rank tests against 0 over all answers (W) and over per-subject "
              "means (W subj.).", "",
              "| comparison | mean | 95 % CI | p | W | W subj. | n answers | subjects | paper | verdict |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    n_subj = len(result["subjects"])
    powered = n_subj >= PAPER_SUBJECTS
    for comp, r in result["pooled"].items():
        paper = result["paper"].get(comp)
        verdict = _verdict(comp, r) + ("" if powered else " (not yet powered)")
        lines.append(f"| {_LABELS.get(comp, comp)} | {_fmt(r['mean'])} | "
                     f"[{_fmt(r['ci_low'])}, {_fmt(r['ci_high'])}] | {format_p(r['p_value'])} | "
                     f"{r['p_wilcoxon']:.3g} | {r['p_value_subject_means']:.3g} | {r['n']} | {r['n_subjects']} | "
                     f"{_fmt(paper) if paper is not None else '–'} | {verdict} |")
    if not powered:
        lines += ["", f"**Not yet powered: {n_subj} subject(s), the paper had {PAPER_SUBJECTS}.** "
                  "These verdicts describe these listeners only; collect answers from at least "
                  f"{PAPER_SUBJECTS} subjects before reading them as a result."]
    lines += ["", "Identical pairs are the control: a comparison's mean means little unless it "
              "stands clear of the identical pairs' mean and CI.", "",
              "### Per subject (mean, 95 % bootstrap CI over that subject's answers, p, n answers)",
              "",
              "| subject | " + " | ".join(_LABELS.get(c, c) for c in result["pooled"]) + " |",
              "|---|" + "---|" * len(result["pooled"])]
    for s, rows in result["per_subject"].items():
        cells = [f"{_fmt(r['mean'])} [{_fmt(r['ci_low'])}, {_fmt(r['ci_high'])}] "
                 f"p={format_p(r['p_value'])} n={r['n']}" for r in rows.values()]
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def table2_json(result: dict) -> dict:
    """The ``table2.json`` content: per comparison ``mean, ci_low, ci_high, p_value, n`` (+ extras)."""
    def clean(d):
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                for k, v in d.items()}
    return {"pooled": {c: clean(r) for c, r in result["pooled"].items()},
            "per_subject": {s: {c: clean(r) for c, r in rows.items()}
                            for s, rows in result["per_subject"].items()},
            "paper": result["paper"], "subjects": result["subjects"], "seed": result["seed"],
            "n_boot": result["n_boot"], "n_subjects_paper": PAPER_SUBJECTS,
            "powered": len(result["subjects"]) >= PAPER_SUBJECTS}


def write_table2(key_path, responses_path, out, *, seed: int = 0, n_boot: int = 10_000,
                 title: str = "", note: str = ""):
    """Read an answer key and responses, write ``table2.md``, ``table2.json`` and the score
    distributions ``table2_scores.png`` (:func:`analysis.plots.abtest_scores`) beside it.

    Never replaces an existing file (:class:`ABTestError` naming it).

    Returns
    -------
    (Path, Path)
        The markdown and json files.
    """
    out = Path(out)
    js = out.with_suffix(".json")
    png = out.with_name(out.stem + "_scores.png")
    for p in (out, js, png):
        if p.exists():
            raise ABTestError(f"{p} exists: choose another --out; nothing already written is "
                              "replaced")
    result = analyse(read_responses(responses_path), read_answer_key(key_path), seed=seed,
                     n_boot=n_boot)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("x", encoding="utf-8") as fh:
        fh.write(format_table2(result, title=title, note=note))
    with js.open("x", encoding="utf-8") as fh:
        fh.write(json.dumps(table2_json(result), indent=2, sort_keys=True) + "\n")
    abtest_scores(result, title=title).savefig(png, dpi=100)
    return out, js
