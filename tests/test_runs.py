import json
from pathlib import Path

import pytest
import yaml

from analysis.core.errors import RunError
from analysis.demo import build_demo_corpus
from analysis.workflow.runs import new_run, replacing_run


def test_new_run_writes_params_and_environment(tmp_runs):
    run = new_run("r1", {"seed": 3, "smoke": True}, seed=3)
    assert yaml.safe_load((run.path / "params.yaml").read_text()) == {"seed": 3, "smoke": True}
    env = json.loads((run.path / "environment.json").read_text())
    assert env["seed"] == 3 and "numpy" in env["packages"]


def test_new_run_refuses_existing_and_keeps_its_files(tmp_runs):
    run = new_run("r1")
    (run.path / "result.txt").write_text("precious")
    with pytest.raises(RunError, match="already exists"):
        new_run("r1")
    assert (run.path / "result.txt").read_text() == "precious"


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
    (run.path / "metrics.json").write_text('{"old": true}\n')
    (run.path / "figures").mkdir()
    (run.path / "figures" / "table1.png").write_bytes(b"old figure")
    return run.path, _tree(run.path)


def test_replacing_run_success_leaves_only_the_new_outputs(old_run):
    path, _ = old_run
    with replacing_run("r1", {"seed": 2}) as run:
        assert run.path == path and sorted(_tree(path)) == ["environment.json", "params.yaml"]
        (run.path / "metrics.json").write_text('{"new": true}\n')
    assert sorted(_tree(path)) == ["environment.json", "metrics.json", "params.yaml"]
    assert json.loads((path / "metrics.json").read_text()) == {"new": True}
    assert [p.name for p in path.parent.iterdir()] == ["r1"]  # the old run is gone


def test_replacing_run_failure_restores_the_old_run_and_keeps_the_attempt(old_run):
    path, before = old_run
    with pytest.raises(RunError, match=r"(?s)boom.*earlier run is unchanged at .*r1.*failed "
                                       r"attempt is kept at .*r1\.failed-"):
        with replacing_run("r1", {"seed": 2}) as run:
            (run.path / "features").mkdir()
            (run.path / "features" / "new.npz").write_bytes(b"partial")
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

    def fake_execute(nb, out_dir, params, progress_bar=False):
        (Path(params["run_dir"]) / "features").mkdir(exist_ok=True)
        (Path(params["run_dir"]) / "features" / f"{nb}.npz").write_bytes(b"new")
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
    assert f"kept at {failed / 'notebooks' / '02_stage1_patterns.ipynb'}" in str(info.value)
    assert not (failed / "metrics.json").exists() and not (failed / "figures").exists()
    assert sorted(p.name for p in (failed / "features").iterdir()) == [
        "00_corpus.npz", "01_prosody_features.npz", "02_stage1_patterns.npz"]
