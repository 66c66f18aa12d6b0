import json
from pathlib import Path

import pytest
import yaml

from analysis.core.errors import RunError
from analysis.core.layout import ABTestLayout, RunLayout, SweepLayout
from analysis.demo import build_demo_corpus
from analysis.workflow.runs import completion, mark_complete, new_run, replacing_run, require


def test_new_run_writes_params_and_environment(tmp_runs):
    run = new_run("r1", {"seed": 3, "smoke": True}, seed=3)
    assert yaml.safe_load(run.layout.params.read_text()) == {"seed": 3, "smoke": True}
    env = json.loads(run.layout.environment.read_text())
    assert env["seed"] == 3 and "numpy" in env["packages"]


def test_new_run_refuses_existing_and_keeps_its_files(tmp_runs):
    run = new_run("r1")
    (run.path / "result.txt").write_text("precious")
    with pytest.raises(RunError, match="already exists"):
        new_run("r1")
    assert (run.path / "result.txt").read_text() == "precious"


def test_completion_record_marks_a_finished_run_and_only_that(tmp_runs):
    run = new_run("r1", {"seed": 0})
    run.layout.metrics.write_text("{}")  # an output of 05 does not make the run complete
    assert completion(run) is None
    with pytest.raises(RunError, match="holds an unfinished run.*--force.*--archive-existing"):
        new_run("r1")
    run.layout.complete.write_text('{"notebooks": ["00_c')  # cut short by a kill: still unfinished
    assert completion(run.path) is None
    mark_complete(run, ("00_corpus", "05_evaluation"))
    assert completion(run)["notebooks"] == ["00_corpus", "05_evaluation"]
    assert "complete.json" in json.loads(run.layout.outputs.read_text())
    with pytest.raises(RunError, match="already exists: pass a new name") as err:
        new_run("r1")
    assert "unfinished" not in str(err.value)


def test_archive_existing_keeps_the_old_run(tmp_runs):
    run = new_run("r1")
    (run.path / "result.txt").write_text("precious")
    new_run("r1", archive_existing=True)
    archived = [p for p in run.path.parent.iterdir() if p.name.startswith("r1.")]
    assert len(archived) == 1 and (archived[0] / "result.txt").read_text() == "precious"
    assert not (run.path / "result.txt").exists()


def test_write_json_is_recorded(tmp_runs):
    run = new_run("r2")
    run.write_json("summary.json", {"b": 1, "a": 2})
    assert json.loads((run.path / "outputs.json").read_text()) == ["summary.json"]


# --------------------------------------------------------------------------- --force (issue 8)

def _tree(path):
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


@pytest.fixture
def old_run(tmp_runs):
    run = new_run("r1", {"seed": 1})
    run.layout.metrics.write_text('{"old": true}\n')
    run.writable(run.layout.figure("table1.png")).write_bytes(b"old figure")
    return run.path, _tree(run.path)


def test_replacing_run_success_leaves_only_the_new_outputs(old_run):
    path, _ = old_run
    with replacing_run("r1", {"seed": 2}) as run:
        assert run.path == path and sorted(_tree(path)) == ["environment.json", "params.yaml"]
        run.layout.metrics.write_text('{"new": true}\n')
    assert sorted(_tree(path)) == ["environment.json", "metrics.json", "params.yaml"]
    assert json.loads(RunLayout(path).metrics.read_text()) == {"new": True}
    assert [p.name for p in path.parent.iterdir()] == ["r1"]  # the old run is gone


def test_replacing_run_failure_restores_the_old_run_and_keeps_the_attempt(old_run):
    path, before = old_run
    with pytest.raises(RunError, match=r"(?s)boom.*earlier run is unchanged at .*r1.*failed "
                                       r"attempt is kept at .*r1\.failed-"):
        with replacing_run("r1", {"seed": 2}) as run:
            run.writable(run.layout.features_dir / "new.npz").write_bytes(b"partial")
            raise RunError("boom")
    assert _tree(path) == before  # byte for byte, nothing of the failed attempt mixed in
    failed = [p for p in path.parent.iterdir() if p.name.startswith("r1.failed-")]
    assert len(failed) == 1
    assert sorted(_tree(failed[0])) == ["environment.json", "features/new.npz", "params.yaml"]


def test_replacing_run_restores_on_interrupt_too(old_run):
    path, before = old_run
    with pytest.raises(KeyboardInterrupt):
        with replacing_run("r1"):
            raise KeyboardInterrupt
    assert _tree(path) == before


def test_force_pipeline_failure_leaves_no_stale_outputs(old_run, monkeypatch):
    """run_pipeline(force=True) whose notebook fails: `out` is the earlier run, untouched; the
    failed attempt, kept aside, holds only its own outputs (no earlier metrics.json)."""
    from analysis.workflow import pipeline

    path, before = old_run

    def fake_execute(nb, out_dir, params, progress_bar=False, kernel=None, figures=True):
        files = RunLayout(Path(params["run_dir"]))
        files.features_dir.mkdir(exist_ok=True)
        (files.features_dir / f"{nb}.npz").write_bytes(b"new")
        if nb == "02_stage1_patterns":
            raise RunError(f"notebook {nb}.ipynb failed in cell 3: ModelError: no (the partially "
                           f"executed notebook is kept at {out_dir / (nb + '.ipynb')})")

    monkeypatch.setattr(pipeline, "execute_notebook", fake_execute)
    monkeypatch.setattr(pipeline, "notebook_parameters", lambda nb: {"run_dir": {}})
    manifest = build_demo_corpus(seed=0, duration_s=3.0, n_train=1, n_test=1)
    with pytest.raises(RunError, match="(?s)02_stage1_patterns.*earlier run is unchanged") as info:
        pipeline.run_pipeline(manifest, path, force=True, progress_bar=False)
    assert _tree(path) == before
    failed = next(p for p in path.parent.iterdir() if p.name.startswith("r1.failed-"))
    kept = RunLayout(failed)
    assert f"kept at {kept.notebook('02_stage1_patterns')}" in str(info.value)
    assert not kept.metrics.exists() and not kept.figures_dir.exists()
    assert sorted(p.name for p in kept.features_dir.iterdir()) == [
        "00_corpus.npz", "01_prosody_features.npz", "02_stage1_patterns.npz"]


def test_layout_names_the_files_every_notebook_and_reader_expects():
    """The names are the run's contract with earlier runs, tests and users: pinned here."""
    files = RunLayout(Path("r"))
    names = {files.prosody("s1"): "features/prosody_s1.npz", files.labels("s1"): "labels/s1.npz",
             files.model("lambda_g"): "models/lambda_g", files.bundle: "models/bundle.json",
             files.step3_dir: "models/step3", files.synthesis_csv("s1"): "synthesis/s1.csv",
             files.synthesis_bvh("s1"): "synthesis/s1.bvh", files.video("s1"): "videos/s1.mp4",
             files.tracking("s1"): "tracking/s1.npz", files.figure("a.png"): "figures/a.png",
             files.notebook("00_corpus"): "notebooks/00_corpus.ipynb",
             files.notebook("00_corpus.ipynb"): "notebooks/00_corpus.ipynb",
             files.params: "params.yaml", files.environment: "environment.json",
             files.outputs: "outputs.json", files.metrics: "metrics.json",
             files.table1: "table1.md", files.beyond: "beyond.json",
             files.table1_beyond: "table1_beyond.md", files.corpus_summary: "corpus_summary.json",
             files.prosody_summary: "prosody_summary.json",
             files.tracking_summary: "tracking_summary.json",
             files.stage1_summary: "stage1_summary.json", files.stage2_summary: "stage2_summary.json",
             files.synthesis_summary: "synthesis_summary.json",
             files.abtest_simulated: "abtest_simulated.json",
             files.table2_simulated: "table2_simulated.md", files.sweep_cell: "sweep_cell.json",
             files.abtest_dir: "abtest"}
    assert {files.relative(p): v for p, v in names.items()} == {v: v for v in names.values()}
    assert all(p.parts[0] == "r" for p in names)
    sweep = SweepLayout(Path("s"))
    assert [p.as_posix() for p in (sweep.status, sweep.table, sweep.report, sweep.figure("x.png"),
                                   sweep.learning_curve, sweep.cell("c").metrics)] == [
        "s/sweep.json", "s/sweep.csv", "s/sweep.md", "s/figures/x.png", "s/learning_curve.json",
        "s/c/metrics.json"]
    ab = ABTestLayout(Path("a"))
    assert [p.relative_to("a").as_posix() for p in (ab.page, ab.answer_key, ab.stimuli_key,
                                                    ab.segments, ab.build, ab.sheet_html("s01"),
                                                    ab.sheet_csv("s01"), ab.stimuli_dir)] == [
        "page/index.html", "key/answer_key.csv", "key/stimuli_key.csv", "key/segments.csv",
        "key/build.json", "sheets/s01.html", "sheets/s01.csv", "page/stimuli"]


def test_run_writes_and_records_layout_paths(tmp_runs):
    run = new_run("r1")
    files = run.layout
    run.write_json(files.metrics, {"a": 1})
    run.write_text(files.table1, "| t |\n")
    run.writable(files.labels("s1")).write_bytes(b"x")
    run.record(files.labels("s1"))
    run.record("figures/a.png")
    assert json.loads(files.outputs.read_text()) == ["figures/a.png", "labels/s1.npz",
                                                     "metrics.json", "table1.md"]
    assert files.metrics.read_text() == '{\n  "a": 1\n}\n' and files.table1.read_text() == "| t |\n"
    with pytest.raises(RunError, match="reads labels/s2.npz from"):
        require(run, [files.labels("s1"), files.labels("s2")], notebook="02_stage1_patterns")
