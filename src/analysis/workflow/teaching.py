"""Teaching material: the exercises at the end of every notebook, kept machine-readable.

``notebooks/exercises.yaml`` maps each notebook to its exercises — a question, the parameter
change that answers it (``set``) and the figure it produces. This module

* validates the file against the notebooks' parameters cells (:func:`load_exercises`);
* renders each notebook's closing "Exercises" markdown cell from it (:func:`exercise_markdown`,
  written by :func:`sync_notebooks`, which touches only that one cell);
* runs one exercise in smoke mode (:func:`run_exercise`): notebooks of the main chain are
  executed on a copy of a finished smoke run with the changed parameters, so an exercise costs one
  notebook, and the run it starts from is never modified (``06_ab_test`` too, which reads such a
  run); ``01b_head_tracking`` and ``07_sweeps`` run into a fresh folder.

``python -m analysis.workflow.teaching`` rewrites the exercise cells after an edit of the yaml;
``python -m analysis.workflow.teaching --figures`` reruns every exercise and copies the figures into
``notebooks/solutions/figures/`` (``<notebook>-<k>.png``), where the answers show them
(``--work DIR`` keeps the runs there for a look at their numbers).
It sits above :mod:`analysis.workflow.pipeline` and :mod:`analysis.workflow.sweep`.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import analysis.workflow._lean_imports  # noqa: F401  (first: jsonschema without its IRI parser, 1.7 s)
import nbformat
import yaml

from analysis.core import config
from analysis.core.errors import ParameterError
from analysis.core.layout import RunLayout
from analysis.workflow.notebook_runner import execute_notebook, notebook_path
from analysis.workflow.pipeline import NOTEBOOKS, fits_declared_type, notebook_parameters, run_pipeline

__all__ = ["Exercise", "load_exercises", "exercise_markdown", "sync_notebooks", "run_exercise",
           "EXERCISE_CELL_ID", "NEEDS_RUN"]

#: Cell id of the "Exercises" cell at the end of every notebook.
EXERCISE_CELL_ID = "exercises"
#: Notebooks that read a finished run: an exercise of one of them runs on a copy of a smoke run.
#: (``06_ab_test`` is not part of ``analysis run`` but reads notebooks 00–04's outputs; ``01b`` and
#: ``07`` build what they need themselves.)
NEEDS_RUN = tuple(nb for nb in NOTEBOOKS if nb != "00_corpus") + ("06_ab_test",)


@dataclass
class Exercise:
    """One exercise: ``notebook``, its number ``k`` (from 1), ``question``, ``set``, ``figure``."""

    notebook: str
    k: int
    question: str
    set: dict[str, Any]
    figure: str

    def command(self) -> str:
        """The shell command that runs it."""
        name = f"ex{self.notebook[:3].rstrip('_')}-{self.k}"
        if self.notebook in NOTEBOOKS:
            opts = " ".join(f"--seed {v}" if key == "seed" else f"--set {key}={_cli(v)}"
                            for key, v in self.set.items())
            return f"python -m analysis run --manifest demo --out runs/{name} --smoke {opts}"
        opts = " ".join(f"-p {key} {_cli(v)}" for key, v in self.set.items())
        first = (f"python -m analysis run --manifest demo --out runs/{name} --smoke && "
                 if self.notebook in NEEDS_RUN else "")
        return (f"{first}papermill notebooks/{self.notebook}.ipynb runs/{name}.ipynb "
                f"-p run_dir runs/{name} {opts}")


def _cli(v: Any) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    s = str(v)
    return f'"{s}"' if any(ch in s for ch in " ,") else s


def exercises_path() -> Path:
    return config.notebooks_dir() / "exercises.yaml"


def load_exercises(path: str | Path | None = None) -> dict[str, list[Exercise]]:
    """Read and validate ``notebooks/exercises.yaml``.

    Raises
    ------
    ParameterError
        A notebook that does not exist, a key its parameters cell does not declare, a value of
        the wrong type, a missing field — naming the notebook and exercise.
    """
    path = Path(path) if path else exercises_path()
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ParameterError(f"{path}: cannot read the exercises ({exc})") from None
    if not isinstance(raw, dict):
        raise ParameterError(f"{path}: expected a mapping notebook → list of exercises")
    out: dict[str, list[Exercise]] = {}
    for nb, items in raw.items():
        notebook_path(nb)  # RunError if the notebook does not exist
        declared = notebook_parameters(nb)
        if not isinstance(items, list) or not items:
            raise ParameterError(f"{path}: {nb}: give a list of exercises")
        out[nb] = []
        for k, item in enumerate(items, 1):
            where = f"{path}: {nb} exercise {k}"
            if not isinstance(item, dict) or set(item) != {"question", "set", "figure"}:
                raise ParameterError(f"{where}: needs exactly question, set and figure")
            for key, value in (item["set"] or {}).items():
                if key not in declared:
                    raise ParameterError(f"{where}: {nb} has no parameter {key!r}; it takes "
                                         f"{', '.join(sorted(declared))}")
                if key in ("run_dir", "manifest", "smoke") or not fits_declared_type(
                        value, declared[key]["type"]):
                    raise ParameterError(f"{where}: {key}={value!r} does not fit "
                                         f"{declared[key]['type']} (run_dir/manifest/smoke are set by the runner)")
            out[nb].append(Exercise(nb, k, " ".join(str(item["question"]).split()),
                                    dict(item["set"] or {}), str(item["figure"])))
    return out


def exercise_markdown(exercises: list[Exercise]) -> str:
    """The notebook's closing "Exercises" cell."""
    nb = exercises[0].notebook
    lines = ["## Exercises", "",
             "Each exercise is one parameter change: predict the answer first, then edit the "
             "parameters cell (or run the command shown) and compare. Answers, with the figure each "
             f"one produces: [`solutions/{nb}.md`](solutions/{nb}.md).", ""]
    for ex in exercises:
        change = ", ".join(f"`{k}={_cli(v)}`" for k, v in ex.set.items())
        lines += [f"{ex.k}. **{change}** — {ex.question}",
                  f"   Run: `{ex.command()}` · look at `{ex.figure}`.", ""]
    return "\n".join(lines).rstrip() + "\n"


def sync_notebooks(exercises: dict[str, list[Exercise]] | None = None) -> list[str]:
    """Write each notebook's "Exercises" cell as its last cell; returns the notebooks changed.

    Run it after editing ``exercises.yaml`` or after merging a branch that appended cells to a
    notebook (the exercises move back to the end; no other cell is touched)."""
    changed = []
    for nb, items in (exercises or load_exercises()).items():
        path = notebook_path(nb)
        book = nbformat.read(path, as_version=4)
        text = exercise_markdown(items)
        cells = [c for c in book.cells if c.get("id") == EXERCISE_CELL_ID]
        if cells and cells[0].source == text and book.cells[-1] is cells[0]:
            continue
        if cells:  # updated, and moved back to the end if cells were appended after it
            cell = cells[0]
            cell.source = text
            book.cells.remove(cell)
        else:
            cell = nbformat.v4.new_markdown_cell(text)
            cell["id"] = EXERCISE_CELL_ID
        book.cells.append(cell)
        nbformat.write(book, path)
        changed.append(nb)
    return changed


def run_exercise(ex: Exercise, work: str | Path, base_run: str | Path | None = None) -> Path:
    """Run ``ex`` in smoke mode into ``work`` and return the figure it produces.

    Parameters
    ----------
    work : Path
        A new folder: ``work/run`` (the run) and ``work/notebooks`` (the executed notebook).
    base_run : Path, optional
        A finished smoke run of the whole chain (``python -m analysis run --smoke``) to start from,
        copied first (needed for every notebook of the chain but ``00_corpus``).
    """
    work = Path(work)
    run = RunLayout(work / "run")
    if ex.notebook in NEEDS_RUN:
        if base_run is None:
            raise ParameterError(f"{ex.notebook} exercise {ex.k}: pass base_run, a finished smoke run")
        # 05b loads models/step3 when it exists: drop it, so its training parameters take effect
        skip = (run.notebooks_dir.name,) + ((run.step3_dir.name,) if ex.notebook == "05b_beyond"
                                            else ())
        shutil.copytree(base_run, run.root, ignore=shutil.ignore_patterns(*skip))
    params = {"run_dir": str(run.root), "smoke": True, **ex.set}
    if ex.notebook not in NOTEBOOKS:
        params.setdefault("workers", 2)
    if "seed" in ex.set and ex.notebook in NOTEBOOKS and ex.notebook != "00_corpus":  # 06: its own seed
        raise ParameterError(f"{ex.notebook} exercise {ex.k}: a seed change needs the whole chain")
    execute_notebook(ex.notebook, work / "notebooks", {k: v for k, v in params.items()
                                                       if k in notebook_parameters(ex.notebook)})
    return run.root / ex.figure  # ``figures/<name>.png`` (a sweep's own figures for 07)


def _main(argv: list[str]) -> int:
    if "--figures" not in argv:
        print("exercise cells rewritten in:", ", ".join(sync_notebooks()) or "none (up to date)")
        return 0
    target = config.notebooks_dir() / "solutions" / "figures"
    target.mkdir(parents=True, exist_ok=True)
    keep = argv[argv.index("--work") + 1] if "--work" in argv else None
    with tempfile.TemporaryDirectory() as tmp:
        d = keep or tmp
        base = run_pipeline("demo", Path(d) / "base", smoke=True, progress_bar=False)
        for nb, items in load_exercises().items():
            for ex in items:
                fig = run_exercise(ex, Path(d) / f"{nb}-{ex.k}", base)
                shutil.copyfile(fig, target / f"{nb}-{ex.k}.png")
                print(f"{nb} exercise {ex.k}: {target / f'{nb}-{ex.k}.png'}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
