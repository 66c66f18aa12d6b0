"""Parameter sweeps on Dask (analysis.workflow.sweep): a smoke sweep of two cells, run by the CLI
on one worker and killed while its second cell is between notebook 05 and the end of 05b, then
resumed on a 2-worker LocalCluster with a third grid value that fails at run time; sweep.csv/md;
and a cell with the shared demo run's parameters gives that run's ``metrics.json`` byte for byte.

One shared fixture runs everything once: the smoke demo corpus with the default settings,
notebooks 00 and 04 left out (they write nothing ``metrics.json`` depends on: 05 draws its own
syntheses) and no figures drawn (``--no-figures``: the cells tagged ``figure`` are left out), so
that the cell ``train_minutes=0.5`` (the smoke split's whole 0.5 min of training speech) is the
shared run ``analysis run --manifest demo --smoke --seed 0``, figures and all, by another path.
Phase A runs on one worker so that the kill point is certain: the first cell has finished when
the second reaches 05b. sweep.md's mean ± sd over seeds is checked on hand-made cells below (no
run needed), with :mod:`statistics` and scipy's t quantile as the oracle.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import shutil
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.stats
import yaml

from analysis.__main__ import main
from analysis.core.errors import ParameterError, RunError
from analysis.core.layout import RunLayout, SweepLayout
from analysis.evaluation.registry import SYSTEMS
from analysis.workflow.sweep import (DASHBOARD_ADDRESS, Cell, SharedCluster, cell_row, collect,
                                     parse_grid, parse_seeds, plan_sweep, run_sweep, write_reports)

NOTEBOOKS = ("01_prosody_features", "02_stage1_patterns", "03_stage2_joint", "05_evaluation",
             "05b_beyond")


def _checksums(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _in_05b(out: Path) -> list[Path]:
    """Cells past notebook 05 (``metrics.json`` written) but not finished (no ``complete.json``)."""
    return sorted(p.parent for p in out.glob("*/metrics.json")
                  if not RunLayout(p.parent).complete.exists())


def _complete(out: Path) -> list[Path]:
    return sorted(p.parent for p in out.glob("*/complete.json"))


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """Phase A: the CLI sweep (2 cells, 1 worker) in its own process group, killed as soon as one
    cell is complete and the other is between notebook 05 (its ``metrics.json`` is there) and the
    end of 05b (no completion record yet). Phase B: the same sweep resumed in-process on 2 workers
    with a third grid value (train_minutes=2 > the smoke split's 0.5 min, an error only a run can
    find)."""
    root = tmp_path_factory.mktemp("sweep")
    out = root / "runs" / "lc"
    env = {**os.environ, "ANALYSIS_DATA_DIR": str(root / "data"),
           "ANALYSIS_RUNS_DIR": str(root / "runs"),
           "PYTHONPATH": os.pathsep.join([str(Path(__file__).parents[1] / "src"),
                                          os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, "-m", "analysis", "sweep", "--manifest", "demo", "--out", str(out),
           "--grid", "train_minutes=0.25,0.5", "--seeds", "0", "--smoke", "--workers", "1",
           "--skip", "00_corpus", "--skip", "04_synthesis", "--no-progress", "--no-figures"]
    proc = subprocess.Popen(cmd, env=env, start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None:
        if _complete(out) and _in_05b(out):
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    time.sleep(2)  # orphaned kernels notice their parent is gone (ipykernel's parent poller)
    killed = [p.name for p in _in_05b(out)]
    finished_a = [p.name for p in _complete(out)]
    assert killed and finished_a, proc.communicate()[0].decode()[-3000:]
    before = {name: _checksums(out / name) for name in finished_a}
    seen = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ANALYSIS_DATA_DIR", str(root / "data"))
        mp.setenv("ANALYSIS_RUNS_DIR", str(root / "runs"))
        planned = {c.id: c.status for c in plan_sweep(
            "demo", out, ["train_minutes=0.25,0.5"], "0", smoke=True, notebooks=NOTEBOOKS)}
        cells = run_sweep("demo", out, ["train_minutes=0.25,0.5,2"], "0", smoke=True, workers=2,
                          notebooks=NOTEBOOKS, progress_bar=False, on_result=seen.append,
                          figures=False)
        replan = plan_sweep("demo", out, ["train_minutes=0.25,0.5,2"], "0", smoke=True,
                            notebooks=NOTEBOOKS)
        # the finished cells again (copied: the reports above stay as they are), on a shared
        # cluster (notebook 07's): nothing to run, so the cluster is never started
        for cid in GOOD:
            shutil.copytree(out / cid, root / "runs" / "again" / cid)
        shared = SharedCluster(1)
        again = run_sweep("demo", root / "runs" / "again", ["train_minutes=0.25,0.5"], "0",
                          smoke=True,
                          scheduler=shared, notebooks=NOTEBOOKS, progress_bar=False,
                          figures=False)
        shared_started = shared.cluster is not None
        shared.close()
    return {"out": out, "before": before, "finished_a": finished_a, "killed": killed,
            "planned": planned, "cells": {c.id: c for c in cells}, "ran": [c.id for c in seen],
            "replan": {c.id: c.status for c in replan},
            "again": {c.id: c.status for c in again}, "shared_started": shared_started}


GOOD = [f"train_minutes-{m}__seed-0" for m in ("0.25", "0.5")]
BAD = ["train_minutes-2__seed-0"]


def test_interrupted_sweep_resumes_only_the_rest(sweep):
    cells = sweep["cells"]
    assert len(sweep["finished_a"]) == 1 and len(sweep["killed"]) == 1  # killed mid-sweep
    for cid in sweep["finished_a"]:
        assert cells[cid].status == "skipped"
        assert _checksums(sweep["out"] / cid) == sweep["before"][cid]  # not a byte touched
    assert sorted(sweep["ran"]) == sorted(set(GOOD + BAD) - set(sweep["finished_a"]))


def test_a_shared_cluster_starts_only_for_cells_to_run(sweep):
    """Every cell done: run_sweep skips them all and the SharedCluster it was given is never
    started (a started one is notebook 07's, tests/test_notebook_07.py)."""
    assert sweep["again"] == {cid: "skipped" for cid in GOOD}
    assert sweep["shared_started"] is False


def test_cell_killed_in_05b_is_rerun_to_the_end(sweep):
    """A cell killed after notebook 05 wrote metrics.json, before 05b finished, is not done:
    the resumed sweep runs it again, to its completion record and 05b's outputs."""
    out = sweep["out"]
    for cid in sweep["killed"]:
        assert sweep["planned"][cid] == "retry"
        assert cid in sweep["ran"] and sweep["cells"][cid].status == "done", sweep["cells"][cid].error
        files = SweepLayout(out).cell(cid)
        assert json.loads(files.complete.read_text())["notebooks"] == list(NOTEBOOKS)
        assert files.beyond.is_file() and files.table1_beyond.is_file()
        m, beyond = (json.loads(f.read_text()) for f in (files.metrics, files.beyond))
        variants = set(beyond["systems"]) - set(SYSTEMS)
        assert variants and variants <= set(m["systems"])  # 05b's rows reached metrics.json
        # the interrupted attempt is kept beside it, without a completion record
        attempts = [p for p in out.iterdir() if p.name.startswith(cid + ".")]
        assert attempts and all(RunLayout(p).metrics.is_file() and not RunLayout(p).complete.exists()
                                for p in attempts)


def test_good_cells_complete_with_their_parameters(sweep):
    out = sweep["out"]
    for cid in GOOD:
        assert sweep["cells"][cid].status in ("done", "skipped"), sweep["cells"][cid].error
        m = json.loads(SweepLayout(out).cell(cid).metrics.read_text())
        assert m["systems"]["joint_hmm"]["euclidean"]["mean"] > 0
        params = yaml.safe_load(SweepLayout(out).cell(cid).params.read_text())
        assert params["seed"] == 0 and params["train_minutes"] == float(cid.split("-")[1].split("__")[0])
        assert params["smoke"] is True and "n_draws" not in params  # no override: the defaults
    # train_minutes reached the notebooks: 0.25 min = 450 frames = story1 whole + 5 s of story2
    s1 = json.loads(SweepLayout(out).cell("train_minutes-0.25__seed-0").stage1_summary.read_text())
    assert s1["train_seconds"] == {"story1": 10.0, "story2": 5.0}
    s1 = json.loads(SweepLayout(out).cell("train_minutes-0.5__seed-0").stage1_summary.read_text())
    assert s1["train_seconds"] == {"story1": 10.0, "story2": 10.0, "story3": 10.0}
    # an interrupted attempt is kept under a timestamped name, not overwritten
    partial = [p for p in out.iterdir() if p.is_dir() and "." in p.name.split("__")[-1]]
    assert partial and all(not RunLayout(p).complete.exists() for p in partial)


def test_cell_with_the_shared_runs_parameters_gives_its_metrics_byte_for_byte(sweep, request):
    """Same seed, same parameters, another path (a Dask worker, one E-step thread, notebooks 00
    and 04 left out, a resumed sweep): the same ``metrics.json``, byte for byte, as the session's
    shared ``analysis run --manifest demo --smoke --seed 0`` (tests/conftest.py). The shared run
    is asked for here, after the sweep ran, not as an argument: a session fixture would be built
    first and keep this worker from the sweep meanwhile."""
    demo_run = request.getfixturevalue("demo_run")
    cell = SweepLayout(sweep["out"]).cell("train_minutes-0.5__seed-0")
    assert cell.metrics.read_bytes() == RunLayout(demo_run["run"]).metrics.read_bytes()
    # ... though the cell drew no figure (the shared run drew them all)
    assert not (cell.figures_dir.is_dir() and list(cell.figures_dir.glob("*.png")))
    assert list(RunLayout(demo_run["run"]).figures_dir.glob("*.png"))


def test_cells_ran_without_their_figure_cells(sweep):
    """``--no-figures`` (phase A, the CLI) and ``figures=False`` (phase B) reached every cell's
    notebooks: their figure cells hold only the line saying why, and the completion record says
    the run has no figures."""
    for cid in GOOD:
        files = SweepLayout(sweep["out"]).cell(cid)
        assert json.loads(files.complete.read_text())["figures"] is False
        for name in NOTEBOOKS:
            cells = json.loads((files.notebooks_dir / f"{name}.ipynb").read_text())["cells"]
            drawn = [c for c in cells if "figure" in c["metadata"].get("tags", [])]
            assert drawn and all(c["execution_count"] is None and len(c["outputs"]) == 1
                                 and "without figures" in "".join(c["outputs"][0]["text"])
                                 for c in drawn), (cid, name)


def test_failed_cell_reported_and_others_go_on(sweep):
    out = sweep["out"]
    for cid in BAD:
        c = sweep["cells"][cid]
        assert c.status == "failed" and c.notebook == "02_stage1_patterns"
        assert "train_minutes=2 exceeds the training split" in c.error
        rec = json.loads(SweepLayout(out).cell(cid).sweep_cell.read_text())
        assert rec["status"] == "failed" and rec["notebook"] == "02_stage1_patterns"
    status = json.loads(SweepLayout(out).status.read_text())
    assert {c["id"]: c["status"] for c in status["cells"]} == {c.id: c.status for c in sweep["cells"].values()}
    md = SweepLayout(out).report.read_text()
    assert "## Failed cells" in md and "train_minutes-2__seed-0 | 02_stage1_patterns" in md
    # a rerun would retry only the failed cells
    assert sweep["replan"] == {**{c: "done" for c in GOOD}, **{c: "retry" for c in BAD}}


def test_sweep_csv_one_row_per_cell(sweep):
    with open(SweepLayout(sweep["out"]).table) as f:
        rows = list(csv.DictReader(f))
    assert sorted(r["cell"] for r in rows) == sorted(GOOD + BAD)
    by_id = {r["cell"]: r for r in rows}
    for cid in GOOD:
        m = json.loads(SweepLayout(sweep["out"]).cell(cid).metrics.read_text())
        for system, metrics in m["systems"].items():
            for metric, entry in metrics.items():
                assert float(by_id[cid][f"{system}.{metric}"]) == pytest.approx(entry["mean"], rel=1e-12)
        agree = m["stage1_planted_gesture_agreement"]
        assert float(by_id[cid]["stage1_recovery.test"]) == pytest.approx(agree["story4"])
    assert by_id[BAD[0]]["failed_notebook"] == "02_stage1_patterns" and by_id[BAD[0]]["joint_hmm.euclidean"] == ""
    # a sweep without figures (--no-figures, figures=False) draws none of its own curves either
    figures_dir = SweepLayout(sweep["out"]).figures_dir
    assert not (figures_dir.is_dir() and list(figures_dir.glob("*.png")))


def test_sweep_md_reads_each_cell(sweep):
    """One seed per grid point: each entry is that cell's mean, without an interval (n = 1)."""
    out = sweep["out"]
    text = SweepLayout(out).report.read_text()
    for cid in GOOD:
        mean = json.loads(SweepLayout(out).cell(cid).metrics.read_text())["systems"]["joint_hmm"]["euclidean"]["mean"]
        minutes = cid.split("-")[1].split("__")[0]
        line = next(ln for ln in text.splitlines() if ln.startswith(f"| {minutes} | 1 |"))
        assert line.split("|")[3].strip() == f"{mean:.3f}"
    # the reading of the intervals: side-by-side intervals are no test, either way (issue 20)
    assert "comparing two of them is not a test" in text and "paired differences" in text
    assert "has not beaten" not in text


def test_sweep_md_means_over_seeds(tmp_path):
    """mean ± sd [95 % t interval of the mean] per grid point over the seeds that finished,
    recomputed here with :mod:`statistics` and scipy's t quantile from hand-made cells (3 seeds
    at one point, 2 at the other, a failed seed left out of n)."""
    rng = np.random.default_rng(7)
    root = tmp_path / "sw"
    cells, values = [], {}
    for minutes, seeds in ((0.25, (0, 1, 2)), (0.5, (0, 1, 2))):
        for s in seeds:
            cid = f"train_minutes-{minutes}__seed-{s}"
            c = Cell(cid, {"train_minutes": minutes}, s, SweepLayout(root).cell(cid).root,
                     status="failed" if (minutes, s) == (0.5, 2) else "done")
            cells.append(c)
            if c.status == "failed":
                continue
            v = float(rng.uniform(2, 6))
            values.setdefault(minutes, []).append(v)
            c.path.mkdir(parents=True)
            c.layout.metrics.write_text(json.dumps(
                {"test": ["t"], "systems": {"joint_hmm": {"euclidean": {"mean": v, "std": 0.1}}}}))
    drawn = write_reports(root, cells, ["train_minutes"])
    text = SweepLayout(root).report.read_text()
    # the curves of the one metric the cells hold (no recovery numbers: no recovery curve) ...
    assert set(drawn) == {"euclidean_vs_train_minutes"}
    assert drawn["euclidean_vs_train_minutes"].read_bytes()[:4] == b"\x89PNG"
    # ... and without figures the same tables, no curves
    shutil.rmtree(SweepLayout(root).figures_dir)
    assert write_reports(root, cells, ["train_minutes"], figures=False) == {}
    assert not SweepLayout(root).figures_dir.exists()
    assert SweepLayout(root).report.read_text() == text
    for minutes, vals in values.items():
        n, m, sd = len(vals), statistics.mean(vals), statistics.stdev(vals)
        h = scipy.stats.t.ppf(0.975, n - 1) * sd / math.sqrt(n)
        line = next(ln for ln in text.splitlines() if ln.startswith(f"| {minutes} | {n} |"))
        assert line.split("|")[3].strip() == f"{m:.3f} ± {sd:.3f} [{m - h:.3f}, {m + h:.3f}]"
    assert "train_minutes-0.5__seed-2" in text.split("## Failed cells")[1]


# ------------------------------------------------------------------ cheap checks (no run)
def test_parse_seeds_and_grid():
    assert parse_seeds("0-3") == [0, 1, 2, 3] and parse_seeds("5,1-2") == [1, 2, 5]
    for bad in ("3-1", "a", "-1", ""):
        with pytest.raises(ParameterError, match="--seeds"):
            parse_seeds(bad)
    assert parse_grid(["a=1,2", "b=x"]) == {"a": ["1", "2"], "b": ["x"]}
    for bad in (["a"], ["a=1,,2"], ["a=1,1"], ["a=1", "a=2"], ["seed=1,2"]):
        with pytest.raises(ParameterError, match="--grid"):
            parse_grid(bad)


@pytest.mark.parametrize("grid, message", [
    (["gesture_states=4,x"], "gesture_states=x: expected int"),
    (["no_such_param=1"], "no_such_param: unknown parameter"),
])
def test_grid_validated_before_anything_starts(tmp_runs, capsys, grid, message):
    out = tmp_runs / "runs" / "bad"
    assert main(["sweep", "--manifest", "demo", "--out", str(out), "--grid", grid[0],
                 "--smoke", "--no-progress"]) == 2
    assert message in capsys.readouterr().err and not out.exists()


def test_results_made_with_other_parameters_are_refused(tmp_runs):
    from analysis.workflow.pipeline import NOTEBOOKS as ALL

    cells = plan_sweep("demo", "s", ["gesture_states=4"], "0", smoke=True)
    cell = cells[0]
    cell.path.mkdir(parents=True)
    cell.layout.metrics.write_text("{}")
    cell.layout.params.write_text(yaml.safe_dump({**cell.params, "smoke": False}))
    # metrics.json without the completion record: an unfinished attempt, rerun whatever it holds
    assert plan_sweep("demo", "s", ["gesture_states=4"], "0", smoke=True)[0].status == "retry"
    cell.layout.complete.write_text(json.dumps({"notebooks": list(ALL)}))
    with pytest.raises(RunError, match="other parameters .*smoke.*choose another --out"):
        plan_sweep("demo", "s", ["gesture_states=4"], "0", smoke=True)
    cell.layout.params.write_text(yaml.safe_dump(cell.params))
    assert plan_sweep("demo", "s", ["gesture_states=4"], "0", smoke=True)[0].status == "done"
    with pytest.raises(RunError, match="complete run of the notebooks .*--skip"):
        plan_sweep("demo", "s", ["gesture_states=4"], "0", smoke=True, notebooks=NOTEBOOKS)


def test_cell_row_reads_coupling_defensively(tmp_path):
    metrics = {"test": ["t1"], "systems": {"joint_hmm": {"euclidean": {"mean": 1.5, "std": 0.1}}},
               "stage1_planted_gesture_agreement": {"a": 0.8, "b": 0.6, "t1": 0.5},
               "coupling": {"p_value": 0.03, "cca": {"p": 0.2, "observed": 0.4}, "flag": True}}
    RunLayout(tmp_path).metrics.write_text(json.dumps(metrics))
    row = cell_row(Cell("c", {"k": 1}, 0, tmp_path, status="done"))
    assert row["joint_hmm.euclidean"] == 1.5 and row["joint_hmm.euclidean.std"] == 0.1
    assert row["stage1_recovery.train"] == pytest.approx(0.7) and row["stage1_recovery.test"] == 0.5
    assert row["coupling.p_value"] == 0.03 and row["coupling.cca.p"] == 0.2
    assert "coupling.flag" not in row
    del metrics["coupling"]
    RunLayout(tmp_path).metrics.write_text(json.dumps(metrics))
    rows, columns = collect([Cell("c", {"k": 1}, 0, tmp_path, status="done")])
    assert not any(c.startswith("coupling") for c in columns) and columns[:4] == ["cell", "status", "seed", "k"]


def test_fixed_overrides_validated_too(tmp_runs):
    with pytest.raises(ParameterError, match="n_draws=many: expected int"):
        plan_sweep("demo", "s", ["gesture_states=4"], "0", smoke=True, overrides={"n_draws": "many"})
    with pytest.raises(ParameterError, match="both swept"):
        plan_sweep("demo", "s", ["gesture_states=4"], "0", smoke=True, overrides={"gesture_states": 5})


def test_sweep_curves_plot_the_mean_and_sd_over_cells():
    from analysis.plots import sweep_curves

    rows = [{"k": 1, "joint_hmm.euclidean": 2.0, "mean_pose.euclidean": 5.0},
            {"k": 1, "joint_hmm.euclidean": 4.0, "mean_pose.euclidean": 5.0},
            {"k": 3, "joint_hmm.euclidean": 1.0, "mean_pose.euclidean": 5.0}]
    ax = sweep_curves(rows, "k", "euclidean", mark=(21, "paper")).axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines() if not ln.get_label().startswith("_")}
    assert set(lines) == {"joint_hmm", "mean_pose"}
    assert list(lines["joint_hmm"].get_xdata()) == [1.0, 3.0]
    assert list(lines["joint_hmm"].get_ydata()) == [3.0, 1.0]
    v = ax.collections[0].get_paths()[0].vertices  # mean ± sd (ddof 1): 3 ± √2 at k = 1
    band = v[v[:, 0] == 1.0, 1]
    assert band.min() == pytest.approx(3 - 2 ** 0.5) and band.max() == pytest.approx(3 + 2 ** 0.5)
    assert sweep_curves(rows, "k", "recovery") is None


def test_sweep_curves_give_every_system_its_own_line_style():
    """15 systems (a sweep table's count) against a palette of 10: no two drawn lines share
    colour and marker, and the fixed systems keep their palette place in every figure."""
    from matplotlib.colors import to_hex

    from analysis.plots import sweep_curves
    from analysis.plots.common import LABEL_COLORS

    systems = ["joint_hmm", "iohmm", "random_labels", "mean_pose", "oracle_labels"] + [
        f"control_{c}" for c in "abcdefghij"]
    rows = [{"k": k, **{f"{s}.euclidean": float(i + k) for i, s in enumerate(systems)}}
            for k in (1, 2)]
    for subset in (systems, systems[5:] + ["mean_pose"]):
        ax = sweep_curves([{"k": r["k"], **{c: v for c, v in r.items() if c.split(".")[0] in subset}}
                           for r in rows], "k", "euclidean").axes[0]
        lines = {ln.get_label(): ln for ln in ax.get_lines() if not ln.get_label().startswith("_")}
        assert set(lines) == set(subset)
        styles = {(to_hex(ln.get_color()), ln.get_marker()) for ln in lines.values()}
        assert len(styles) == len(subset)  # every line told apart from every other
        assert to_hex(lines["mean_pose"].get_color()) == LABEL_COLORS[3]
    ax = sweep_curves(rows, "k", "euclidean").axes[0]
    assert to_hex(next(ln for ln in ax.get_lines() if ln.get_label() == "joint_hmm").get_color()) \
        == LABEL_COLORS[0]


def test_figures_drawn_on_a_cluster_are_the_serial_ones(tmp_path):
    """write_reports(client=...) draws each curve on the cluster's workers and writes what comes
    back: the same files, byte for byte, under the same names, as drawing them here one after
    another (each metric's curve differs, so a bytes-to-name mix-up fails)."""
    from distributed import Client, LocalCluster

    rng = np.random.default_rng(3)
    root = tmp_path / "sw"
    cells = []
    for states in (4, 6, 8):
        for s in (0, 1):
            cid = f"gesture_states-{states}__seed-{s}"
            c = Cell(cid, {"gesture_states": states}, s, SweepLayout(root).cell(cid).root,
                     status="done")
            c.path.mkdir(parents=True)
            systems = {name: {m: {"mean": float(rng.uniform(1, 6)), "std": 0.1}
                              for m in ("euclidean", "mahalanobis", "jerk")}
                       for name in ("joint_hmm", "mean_pose", "joint_hmm_shifted")}
            c.layout.metrics.write_text(json.dumps({"test": ["t"], "systems": systems}))
            cells.append(c)
    serial = {k: p.read_bytes() for k, p in write_reports(root, cells, ["gesture_states"]).items()}
    assert set(serial) == {f"{m}_vs_gesture_states" for m in ("euclidean", "mahalanobis", "jerk")}
    assert len(set(serial.values())) == 3
    shutil.rmtree(SweepLayout(root).figures_dir)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=DASHBOARD_ADDRESS) as cluster, Client(cluster) as client:
        drawn = write_reports(root, cells, ["gesture_states"], client=client)
    assert {k: p.read_bytes() for k, p in drawn.items()} == serial


def test_cell_kernels_get_glibc_default_malloc_not_the_nanny_tuning(monkeypatch, tmp_path):
    """A Dask nanny sets MALLOC_TRIM_THRESHOLD_ in its worker (its config says so); a cell's
    kernels must not inherit it (it switches glibc's dynamic mmap threshold off: a smoke cell took
    44–49 s instead of 37–39 s), but a value the user chose stays, and the thread caps are set."""
    import dask
    import distributed  # noqa: F401 - loads its configuration, as in every Dask worker

    import analysis.workflow.sweep as sweep_mod
    from analysis.workflow.sweep import THREAD_ENV, cell_environment

    nanny = {k: str(v) for k, v in
             dask.config.get("distributed.nanny.pre-spawn-environ", default={}).items()}
    assert "MALLOC_TRIM_THRESHOLD_" in nanny  # the premise: what a Dask worker's environment holds
    worker = {"PATH": "/bin", "OMP_NUM_THREADS": "8", **nanny}
    env = cell_environment(2, worker)
    assert not {k for k in env if k.startswith("MALLOC_")}
    assert env["PATH"] == "/bin" and all(env[n] == "2" for n in THREAD_ENV)
    assert worker["MALLOC_TRIM_THRESHOLD_"] == nanny["MALLOC_TRIM_THRESHOLD_"]  # not mutated
    mine = cell_environment(1, {**worker, "MALLOC_TRIM_THRESHOLD_": "1048576"})
    assert mine["MALLOC_TRIM_THRESHOLD_"] == "1048576"

    # run_cell starts the pipeline (and so its kernels) under that environment
    seen = {}

    def fake_pipeline(*args, **kwargs):
        seen.update(os.environ)

    for name in THREAD_ENV:
        monkeypatch.setenv(name, "7")
    for name, value in nanny.items():
        monkeypatch.setenv(name, value)
    monkeypatch.setattr(sweep_mod, "run_pipeline", fake_pipeline)
    res = sweep_mod.run_cell("demo", str(tmp_path / "cell"), 0, True, {}, ["05_evaluation"], threads=1)
    assert res["status"] == "done", res
    assert "MALLOC_TRIM_THRESHOLD_" not in seen and all(seen[n] == "1" for n in THREAD_ENV)


_LLVMPIPE_THREADS = """
import os, numpy as np
from analysis.render.frames import HeadRenderer
with HeadRenderer(size=(64, 48)) as r:
    r.render(np.zeros(3))
    names = [open(f"/proc/self/task/{t}/comm").read().strip() for t in os.listdir("/proc/self/task")]
print(sum(n.startswith("llvmpipe") for n in names))
"""


def test_a_cells_renderer_runs_as_many_threads_as_the_cell_is_given(tmp_path):
    """The 3-D head of notebooks 00 and 04 renders through Mesa's llvmpipe, which starts one
    render thread per CPU unless LP_NUM_THREADS says otherwise: a one-thread cell's kernel must
    start one. Oracle: the render threads the OS lists for a process that rendered a frame under
    a cell's environment, against the same process under the worker's own environment."""
    from analysis.workflow.sweep import cell_environment

    if not Path("/proc/self/task").is_dir():
        pytest.skip("no /proc/self/task to count the render threads in")
    worker = {k: v for k, v in os.environ.items() if k != "LP_NUM_THREADS"}

    def render_threads(env) -> int:
        out = subprocess.run([sys.executable, "-c", _LLVMPIPE_THREADS], env=env, cwd=tmp_path,
                             capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr[-2000:]
        return int(out.stdout.strip().splitlines()[-1])

    free = render_threads(worker)
    if free < 2:
        pytest.skip(f"the renderer here starts {free} llvmpipe thread(s) on its own: "
                    "not Mesa's llvmpipe, or one CPU, so a cap of 1 cannot be told apart")
    assert render_threads(cell_environment(1, worker)) == 1
    assert cell_environment(2, worker)["LP_NUM_THREADS"] == "2"


def test_a_local_cluster_leaves_port_8787_alone():
    """The sweep's LocalCluster serves its HTTP routes on a port of the system's choosing on
    loopback: with port 8787 taken (another cluster, another program), distributed warns
    "Port 8787 is already in use" when it falls back from its default (as it did with
    ``dashboard_address=None``), and an address without a host listens on every interface."""
    import socket
    import warnings

    from analysis.workflow.sweep import local_cluster

    blocker = socket.socket()
    try:
        blocker.bind(("127.0.0.1", 8787))
        blocker.listen()
    except OSError:  # taken already: the case under test either way
        blocker.close()
        blocker = None
    try:
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            cluster = local_cluster(1, 1)
            try:
                host, port = cluster.scheduler.http_server.address, cluster.scheduler.http_server.port
            finally:
                cluster.close()
    finally:
        if blocker is not None:
            blocker.close()
    assert not [w for w in seen if "already in use" in str(w.message)], [str(w.message) for w in seen]
    assert port != 8787 and host == "127.0.0.1", (host, port)


def test_a_local_cluster_wakes_its_servers_seldom():
    """The sweep's LocalCluster runs its scheduler, nannies and workers with
    LOCAL_CLUSTER_CONFIG: the event-loop tick every second (distributed's default: 20 ms), the
    memory and host monitors every 1 s and 2 s (100 ms, 500 ms), no task profiler (every 10 ms)
    — read off the periodic callbacks the servers actually run, in this process (scheduler,
    nannies) and in the worker's own process (which gets the settings from its nanny)."""
    from distributed import Client

    from analysis.core import memory
    from analysis.workflow.sweep import local_cluster

    # glibc's thresholds of analysis.core.memory reach the workers (and the kernels they start),
    # in a second cluster of this process too (the first one's nannies wrote Dask's own
    # MALLOC_TRIM_THRESHOLD_ into os.environ)
    want = {k: os.environ.get(k, str(memory.KEEP_BYTES) if memory.batch_env() else None)
            for k in memory.MALLOC_ENV}
    local_cluster(1, 1).close()
    cluster = local_cluster(1, 1)
    try:
        with Client(cluster) as client:
            workers = client.run(lambda dask_worker: {k: pc.callback_time for k, pc
                                                      in dask_worker.periodic_callbacks.items()})
            malloc_env = client.run(lambda: {k: os.environ.get(k) for k in memory.MALLOC_ENV})
        servers = {"scheduler": {k: pc.callback_time for k, pc in cluster.scheduler.periodic_callbacks.items()}}
        servers.update({f"nanny {name}": {k: pc.callback_time for k, pc in nanny.periodic_callbacks.items()}
                        for name, nanny in cluster.workers.items()})
        servers.update({f"worker {addr}": cbs for addr, cbs in workers.items()})
    finally:
        cluster.close()
    assert len(servers) == 3, servers
    for name, cbs in servers.items():
        assert cbs["tick"] == 1000 and cbs["monitor"] == 2000, (name, cbs)
        if name != "scheduler":
            assert cbs["memory_monitor"] == 1000, (name, cbs)
        if name.startswith("worker"):
            assert "profile" not in cbs and "profile-cycle" not in cbs, (name, cbs)
    assert list(malloc_env.values()) == [want], malloc_env
