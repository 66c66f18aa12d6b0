"""Exercises (notebooks/exercises.yaml): valid against the notebooks' parameters, rendered into
each notebook's closing cell, answered in notebooks/solutions/, and runnable in smoke mode."""

from __future__ import annotations

import re

import nbformat
import pytest

from analysis.core import config
from analysis.core.errors import ParameterError
from analysis.workflow.pipeline import run_pipeline
from analysis.workflow.teaching import EXERCISE_CELL_ID, exercise_markdown, load_exercises, run_exercise

NOTEBOOKS_WITH_EXERCISES = ["00_corpus", "01_prosody_features", "01b_head_tracking",
                            "02_stage1_patterns", "03_stage2_joint", "04_synthesis", "05_evaluation",
                            "05b_beyond", "06_ab_test", "07_sweeps"]


@pytest.fixture(scope="module")
def exercises():
    return load_exercises()


def test_every_notebook_ends_with_its_exercises(exercises):
    assert sorted(exercises) == NOTEBOOKS_WITH_EXERCISES
    for nb, items in exercises.items():
        assert 2 <= len(items) <= 3, nb
        book = nbformat.read(config.notebooks_dir() / f"{nb}.ipynb", as_version=4)
        last = book.cells[-1]
        assert last.get("id") == EXERCISE_CELL_ID and last.cell_type == "markdown", nb
        assert last.source == exercise_markdown(items), f"{nb}: run python -m analysis.workflow.teaching"


def test_every_exercise_has_an_answer_with_its_figure(exercises):
    for nb, items in exercises.items():
        text = (config.notebooks_dir() / "solutions" / f"{nb}.md").read_text()
        for ex in items:
            section = re.search(rf"^## Exercise {ex.k}\b.*?(?=^## |\Z)", text, re.S | re.M)
            assert section, f"{nb}.md lacks '## Exercise {ex.k}'"
            figure = f"figures/{nb}-{ex.k}.png"
            assert f"]({figure})" in section.group(0), f"{nb}.md exercise {ex.k} does not show {figure}"
            png = config.notebooks_dir() / "solutions" / figure
            assert png.read_bytes()[:4] == b"\x89PNG", png


@pytest.mark.parametrize("item, message", [
    ({"question": "q", "set": {"no_such": 1}, "figure": "f.png"}, "has no parameter 'no_such'"),
    ({"question": "q", "set": {"gesture_states": "3"}, "figure": "f.png"}, "does not fit int"),
    ({"question": "q", "set": {"smoke": False}, "figure": "f.png"}, "set by the runner"),
    ({"question": "q", "set": {"gesture_states": 3}}, "needs exactly question, set and figure"),
])
def test_bad_exercises_are_refused(tmp_path, item, message):
    import yaml

    path = tmp_path / "ex.yaml"
    path.write_text(yaml.safe_dump({"02_stage1_patterns": [item]}))
    with pytest.raises(ParameterError, match=message):
        load_exercises(path)


@pytest.fixture(scope="module")
def base_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("teaching")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ANALYSIS_DATA_DIR", str(root / "data"))
        yield run_pipeline("demo", root / "base", smoke=True, progress_bar=False), root


@pytest.mark.slow
@pytest.mark.parametrize("nb, k", [(nb, ex.k) for nb, items in load_exercises().items() for ex in items])
def test_exercise_runs_in_smoke_mode_and_changes_its_figure(base_run, exercises, nb, k):
    """~25 notebook executions (01b renders a stereo video per exercise: several minutes): slow. The exercise's figure must differ from the
    default run's: an exercise whose parameter changes nothing teaches nothing."""
    base, root = base_run
    ex = exercises[nb][k - 1]
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ANALYSIS_DATA_DIR", str(root / "data"))
        fig = run_exercise(ex, root / f"{nb}-{k}", base)
    executed = nbformat.read(root / f"{nb}-{k}" / "notebooks" / f"{nb}.ipynb", as_version=4)
    assert {key: executed.metadata.papermill.parameters[key] for key in ex.set} == ex.set
    assert fig.read_bytes()[:4] == b"\x89PNG"
    if (base / ex.figure).is_file():
        assert fig.read_bytes() != (base / ex.figure).read_bytes()


@pytest.mark.parametrize("m, n, circles", [(3, 4, 3 * 4 + 2), (5, 10, 5 * 5 + 2), (1, 1, 3)])
def test_parallel_hmm_drawing_has_every_state(m, n, circles):
    """M branches of N states plus s_s and s_e (branches longer than 6 drawn as 4 + ⋯ + last)."""
    from matplotlib.patches import Circle

    from analysis.plots import parallel_hmm_topology

    ax = parallel_hmm_topology(m, n).axes[0]
    assert sum(isinstance(p, Circle) for p in ax.patches) == circles
    labels = [t.get_text() for t in ax.texts]
    assert labels.count(str(n)) == m and sum(t.startswith("branch") for t in labels) == m
    with pytest.raises(ParameterError):
        parallel_hmm_topology(0, 3)


def test_sync_moves_the_exercises_back_to_the_end(tmp_path, monkeypatch):
    """After a merge appends a cell, ``python -m analysis.workflow.teaching`` puts the exercises last again
    and leaves every other cell as it was."""
    import shutil

    from analysis.workflow.teaching import sync_notebooks

    shutil.copytree(config.notebooks_dir(), tmp_path / "notebooks")
    monkeypatch.setenv("ANALYSIS_ROOT", str(tmp_path))
    path = tmp_path / "notebooks" / "02_stage1_patterns.ipynb"
    book = nbformat.read(path, as_version=4)
    extra = nbformat.v4.new_markdown_cell("appended by another branch")
    extra["id"] = "appended"
    book.cells.append(extra)
    nbformat.write(book, path)
    before = [c.source for c in book.cells if c.get("id") != EXERCISE_CELL_ID]
    assert sync_notebooks() == ["02_stage1_patterns"]
    after = nbformat.read(path, as_version=4)
    assert after.cells[-1].get("id") == EXERCISE_CELL_ID and after.cells[-2].get("id") == "appended"
    assert [c.source for c in after.cells[:-1]] == before
    assert sync_notebooks() == []
