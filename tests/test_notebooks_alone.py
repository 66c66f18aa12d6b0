"""A notebook opened alone with its defaults stops in its setup cell, naming the notebook to run
first (analysis.workflow.runs.require), instead of a FileNotFoundError half-way down.

The six notebooks run one after the other in one kernel (:class:`ChainKernel`: its namespace
cleared before each, which tests/test_notebook_runner.py holds equal to a kernel of its own), with
one data folder: a kernel and the demo corpus each paid once instead of six times (~15 CPU s).
"""

from __future__ import annotations

import pytest

from analysis.core.errors import RunError
from analysis.core.layout import RunLayout
from analysis.workflow.notebook_runner import ChainKernel, execute_notebook
from analysis.workflow.runs import new_run, require


def test_require_names_the_first_missing_writer(tmp_path):
    run = new_run(tmp_path / "r")
    files = run.layout
    files.models_dir.mkdir()
    files.model("lambda_g").with_suffix(".npz").write_bytes(b"")  # a model saved as .npz + .json
    files.model("lambda_g").with_suffix(".json").write_text("{}")
    files.prosody_summary.write_text("{}")
    assert require(run, {"01_prosody_features": ["prosody_summary.json"],
                         "02_stage1_patterns": ["models/lambda_g"]}) is run
    with pytest.raises(RunError, match=r"reads models/bundle.json, stage2_summary.json from .*"
                                       r"which notebook 03_stage2_joint writes: run 03_stage2_joint"):
        require(run, {"02_stage1_patterns": ["models/lambda_g"],
                      "03_stage2_joint": ["models/bundle.json", "stage2_summary.json"]})
    with pytest.raises(RunError, match="which notebook 01_prosody_features writes"):
        require(str(run.path), ["features/prosody_a.npz", "prosody_summary.json"],
                notebook="01_prosody_features")
    # the layout's paths name the same files (relative in the message, as above)
    with pytest.raises(RunError, match=r"reads features/prosody_a.npz from "):
        require(run, [files.prosody("a"), files.prosody_summary], notebook="01_prosody_features")
    with pytest.raises(RunError, match="notebook="):
        require(run, ["x"])


@pytest.fixture(scope="module")
def alone(tmp_path_factory):
    """One runs/data folder (the environment set before the kernel starts: it inherits it) and
    one chain kernel for the module's notebooks."""
    root = tmp_path_factory.mktemp("alone")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ANALYSIS_RUNS_DIR", str(root / "runs"))
        mp.setenv("ANALYSIS_DATA_DIR", str(root / "data"))
        with ChainKernel() as kernel:
            yield root, kernel


@pytest.mark.parametrize("notebook, first", [
    ("02_stage1_patterns", "01_prosody_features"),
    ("03_stage2_joint", "02_stage1_patterns"),
    ("04_synthesis", "03_stage2_joint"),
    ("05_evaluation", "01_prosody_features"),
    ("05b_beyond", "01_prosody_features"),
    ("06_ab_test", "04_synthesis"),
])
def test_notebook_alone_stops_in_its_setup_cell(alone, notebook, first):
    root, kernel = alone
    run_dir = root / "runs" / f"alone-{notebook}"
    files = RunLayout(run_dir)
    if notebook in ("03_stage2_joint", "06_ab_test"):  # 01 has run, 02 not (06: 01-03, 04 not)
        run_dir.mkdir(parents=True)
        files.prosody_summary.write_text("{}")
    if notebook == "06_ab_test":
        files.models_dir.mkdir()
        files.bundle.write_text("{}")
    with pytest.raises(RunError) as err:
        execute_notebook(notebook, root / "out" / notebook, {"run_dir": str(run_dir)},
                         kernel=kernel)
    msg = str(err.value)
    assert f"which notebook {first} writes: run {first}" in msg and "FileNotFoundError" not in msg
    assert "failed in cell 3:" in msg  # the cell after the parameters (and papermill's injected) cell
