"""Several speakers in one sweep (issue 23), without running cells: the plan (ids, corpus
names, refusals), sweep.csv's corpus and vs-shifted columns, and sweep.md's per-speaker summary
recomputed here from hand-made metrics.json files (scipy's t interval as the oracle)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

from analysis.__main__ import main
from analysis.core.errors import ParameterError
from analysis.core.layout import SweepLayout
from analysis.demo import build_demo_corpus
from analysis.workflow.speakers import speaker_summary
from analysis.workflow.sweep import Cell, collect, plan_sweep, write_reports


@pytest.fixture
def two_speakers(tmp_runs):
    return [build_demo_corpus(seed=s, duration_s=3.0) for s in (1, 2)]


def test_plan_one_cell_per_speaker_grid_seed(two_speakers, tmp_runs):
    a, b = two_speakers
    cells = plan_sweep([a, b], tmp_runs / "runs" / "sp", ["train_minutes=0.02,0.04"], "0-1")
    assert len(cells) == 2 * 2 * 2
    assert {c.corpus for c in cells} == {"demo-speaker-seed1", "demo-speaker-seed2"}
    ids = {c.id for c in cells}
    assert "corpus-demo-speaker-seed1__train_minutes-0.02__seed-0" in ids
    assert "corpus-demo-speaker-seed2__train_minutes-0.04__seed-1" in ids
    for c in cells:
        assert c.params["manifest"] == str(a if c.corpus.endswith("1") else b)
    one = plan_sweep(a, tmp_runs / "runs" / "sp1", ["train_minutes=0.02"], "0")
    assert [c.id for c in one] == ["train_minutes-0.02__seed-0"]  # one manifest: ids unchanged
    assert one[0].corpus == "demo-speaker-seed1"


def test_same_corpus_twice_is_refused(two_speakers, tmp_runs, capsys):
    a, _ = two_speakers
    with pytest.raises(ParameterError, match="corpus name 'demo-speaker-seed1' is given twice"):
        plan_sweep([a, a], tmp_runs / "runs" / "x", ["train_minutes=0.02"], "0")
    code = main(["sweep", "--manifest", str(a), "--manifest", str(a), "--out",
                 str(tmp_runs / "runs" / "y"), "--grid", "train_minutes=0.02", "--no-progress"])
    assert code == 2 and "given twice" in capsys.readouterr().err


def _fake_metrics(path: Path, rng: np.random.Generator) -> dict:
    """A metrics.json with the parts the sweep reads: systems, differences_vs_shifted, coupling."""
    d = {}
    for v in ("joint_hmm", "iohmm"):
        d[v] = {}
        for m in ("euclidean", "mahalanobis"):
            mean = float(rng.normal(-0.5 if v == "joint_hmm" else 0.1, 0.1))
            d[v][m] = {"mean": mean, "ci_low": mean - 0.2, "ci_high": mean + 0.2, "p_value": 0.01}
    m = {"systems": {s: {"euclidean": {"mean": float(rng.uniform(3, 5)), "std": 0.1},
                         "mahalanobis": {"mean": float(rng.uniform(1, 2)), "std": 0.1}}
                     for s in ("joint_hmm", "iohmm", "random_labels", "shifted_prosody")},
         "differences_vs_shifted": d, "test": ["story4"],
         "coupling": {"labels": {"pooled": {"mi": 0.1, "p_value": float(rng.uniform(0, 0.1)),
                                            "lag_profile": {"max_p_value": 0.02}}},
                      "continuous": {"rho_test": 0.3, "p_value": float(rng.uniform(0, 0.1))}}}
    path.mkdir(parents=True, exist_ok=True)
    (path / "metrics.json").write_text(json.dumps(m))
    return m


def test_csv_and_per_speaker_summary(tmp_path):
    rng = np.random.default_rng(5)
    root = tmp_path / "sweep"
    cells, metrics = [], {}
    for corpus in ("spk-a", "spk-b"):
        for s in (0, 1, 2):
            cid = f"corpus-{corpus}__train_minutes-1__seed-{s}"
            c = Cell(cid, {"train_minutes": 1.0}, s, SweepLayout(root).cell(cid).root,
                     status="done", corpus=corpus)
            metrics[cid] = _fake_metrics(c.path, rng)
            cells.append(c)
    rows, columns = collect(cells)
    assert columns[:5] == ["cell", "status", "seed", "train_minutes", "corpus"]
    assert {"vs_shifted.joint_hmm.euclidean", "vs_shifted.joint_hmm.euclidean.ci_high",
            "coupling.continuous.p_value"} <= set(columns)
    write_reports(root, cells, ["train_minutes"])
    with open(SweepLayout(root).table) as f:
        got = list(csv.DictReader(f))
    assert {r["corpus"] for r in got} == {"spk-a", "spk-b"}
    md = SweepLayout(root).report.read_text()
    assert "| spk-a | 1.0 | 3 |" in md and "| spk-b | 1.0 | 3 |" in md  # grouped by speaker
    assert "## Per speaker: does prosody drive the head?" in md
    line = next(ln for ln in md.splitlines()[md.splitlines().index(
        "## Per speaker: does prosody drive the head?"):] if ln.startswith("| spk-a |"))
    # oracle: scipy's t interval of the mean of the three seeds' differences
    vals = [metrics[c.id]["differences_vs_shifted"]["joint_hmm"]["euclidean"]["mean"]
            for c in cells if c.corpus == "spk-a"]
    lo, hi = scipy.stats.t.interval(0.95, 2, loc=np.mean(vals), scale=scipy.stats.sem(vals))
    assert f"{np.mean(vals):+.3f} [{lo:+.3f}, {hi:+.3f}]" in line
    below = sum(v + 0.2 < 0 for v in vals)
    assert f"] {below}/3" in line
    p = sorted(metrics[c.id]["coupling"]["continuous"]["p_value"] for c in cells if c.corpus == "spk-a")
    assert f"{p[1]:.3g} ({p[0]:.3g}–{p[2]:.3g})" in line
    # verdict: every cell's bootstrap interval below 0 on both metrics, recomputed here
    for corpus in ("spk-a", "spk-b"):
        ln = next(x for x in md.splitlines()[md.splitlines().index(
            "## Per speaker: does prosody drive the head?"):] if x.startswith(f"| {corpus} |"))
        for v in ("joint_hmm", "iohmm"):
            wins = all(metrics[c.id]["differences_vs_shifted"][v][m]["ci_high"] < 0
                       for c in cells if c.corpus == corpus for m in ("euclidean", "mahalanobis"))
            verdict = ln.rstrip(" |").rsplit("|", 1)[1]
            assert (v in verdict) == wins, (v, ln)
    figs = {p.name for p in SweepLayout(root).figures_dir.glob("*.png")} \
        if SweepLayout(root).figures_dir.is_dir() else set()
    assert not figs  # one grid value: no curves


def test_one_cell_shows_its_bootstrap_interval_and_says_none():
    rows = [{"corpus": "s", "status": "done", "k": 1, "vs_shifted.joint_hmm.euclidean": 0.05,
             "vs_shifted.joint_hmm.euclidean.ci_low": -0.1, "vs_shifted.joint_hmm.euclidean.ci_high": 0.2,
             "vs_shifted.joint_hmm.mahalanobis": -0.3, "vs_shifted.joint_hmm.mahalanobis.ci_low": -0.5,
             "vs_shifted.joint_hmm.mahalanobis.ci_high": -0.1, "coupling.continuous.p_value": 0.4},
            {"corpus": "s", "status": "failed", "k": 1}]
    md = speaker_summary(rows, ["k"])
    line = next(x for x in md.splitlines() if x.startswith("| s |"))
    assert "+0.050 [-0.100, +0.200]" in line and "| 0.4 |" in line
    # its ε_e interval straddles 0: no verdict for joint_hmm (the failed cell is not counted in n)
    assert line.endswith("none: not shown on this speaker |")
    assert speaker_summary([{"corpus": "s", "status": "failed"}], []) == ""
