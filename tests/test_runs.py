import json

import pytest
import yaml

from analysis.errors import RunError
from analysis.runs import new_run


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
