"""The figure cells of the chain notebooks (``figures=False``, ``--no-figures``).

A run without figures leaves out the cells tagged ``figure``
(:mod:`analysis.workflow.notebook_runner`) and promises the same numbers. That holds only if the
tag marks exactly the cells that draw, and if nothing a later cell reads is made in one of them.
Both are checked here on the notebooks' source, with Python's own parser as the oracle: every
name a figure cell binds (assignment, loop variable, import, ``def``) is looked up in each later
cell that is not a figure cell, and any read of it fails. That the numbers are indeed the same
is checked on a run: tests/test_sweep.py's sweep runs without figures and its cell
``train_minutes=0.5`` gives the shared demo run's ``metrics.json`` (made with figures) byte for
byte; the skipping itself is checked below on a one-notebook run.
"""

from __future__ import annotations

import ast
import json

import pytest

from analysis.workflow.notebook_runner import (FIGURE_SKIPPED, FIGURE_TAG, execute_notebook,
                                               notebook_path)
from analysis.workflow.pipeline import NOTEBOOKS

#: names a figure cell may leave behind: what it draws (read again only by later figure cells)
DRAWING = {"fig"}


def _code_cells(name):
    nb = json.loads(notebook_path(name).read_text())
    for c in nb["cells"]:
        if c["cell_type"] == "code":
            text = "".join(c["source"])
            # IPython magics and shell lines are not Python
            text = "\n".join("" if ln.lstrip().startswith(("%", "!")) else ln for ln in text.split("\n"))
            yield FIGURE_TAG in c["metadata"].get("tags", []), text, ast.parse(text)


def _bound(tree) -> set[str]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            out.add(node.id)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            out |= {(a.asname or a.name).split(".")[0] for a in node.names}
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            out.add(node.name)
    return out


def _read(tree) -> set[str]:
    """Names the cell reads before binding them itself (a loop variable or an assignment of its
    own shadows a figure cell's name). A binding counts from where Python makes it: after the
    right-hand side of an assignment, after the iterable of a ``for``."""
    first_store: dict[str, tuple] = {}
    for node in ast.walk(tree):
        if isinstance(node, (ast.Assign, ast.AugAssign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            at = (node.end_lineno, node.end_col_offset) if not isinstance(node, ast.AugAssign) \
                else (node.lineno, node.col_offset)  # x += 1 reads x first
        elif isinstance(node, ast.For):
            targets, at = [node.target], (node.iter.end_lineno, node.iter.end_col_offset)
        elif isinstance(node, (ast.ListComp, ast.SetComp, ast.GeneratorExp, ast.DictComp)):
            # a comprehension's variables are its own (Python 3 scoping)
            targets, at = [g.target for g in node.generators], (node.lineno, node.col_offset)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            for a in node.names:
                name = (a.asname or a.name).split(".")[0]
                first_store[name] = min(first_store.get(name, (node.lineno, 0)), (node.lineno, 0))
            continue
        else:
            continue
        for t in targets:
            for n in ast.walk(t):
                if isinstance(n, ast.Name):
                    first_store[n.id] = min(first_store.get(n.id, at), at)
    loads = [n for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)]
    loads += [n.target for n in ast.walk(tree)
              if isinstance(n, ast.AugAssign) and isinstance(n.target, ast.Name)]  # x += 1 reads x
    return {n.id for n in loads
            if n.id not in first_store or (n.lineno, n.col_offset) <= first_store[n.id]}


def _saves_figure(tree) -> bool:
    return any(isinstance(n, ast.Call) and getattr(n.func, "attr", getattr(n.func, "id", None))
               == "save_figure" for n in ast.walk(tree))


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_exactly_the_cells_that_save_a_figure_are_tagged(name):
    cells = list(_code_cells(name))
    assert any(tagged for tagged, _, _ in cells), f"{name}: no figure cell"
    for tagged, text, tree in cells:
        assert tagged == _saves_figure(tree), (
            f"{name}: a cell that {'does not save' if tagged else 'saves'} a figure is "
            f"{'' if tagged else 'not '}tagged {FIGURE_TAG!r}:\n{text}")


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_no_later_cell_reads_what_a_figure_cell_made(name):
    made: dict[str, str] = {}  # name -> the figure cell that bound it last
    for tagged, text, tree in _code_cells(name):
        if tagged:
            made.update({n: text for n in _bound(tree) - DRAWING})
            continue
        used = _read(tree) & set(made)
        assert not used, (f"{name}: a cell reads {sorted(used)}, made in a figure cell that a run "
                          f"without figures leaves out:\n{made[sorted(used)[0]]}")
        for n in _bound(tree):  # bound again outside a figure cell: no longer the figure's
            made.pop(n, None)


def test_the_bound_and_read_names_are_found():
    """The parser checks above would pass vacuously if they found no names: a cell of known
    content, the oracle written out by hand."""
    tree = ast.parse("import numpy as np\nfrom a.b import c\nfor k, v in d.items():\n"
                     "    x = np.f(v, c)\ndef g():\n    return x\n")
    assert _bound(tree) == {"np", "c", "k", "v", "x", "g"}
    assert _read(tree) == {"d"}  # np, c (imported), k, v, x: bound in the cell before they are read
    shadow = ast.parse("for rec in recs:\n    a = rec.f()\n    b = a + y\nz = z + 1\nw += 1\n"
                       "q = [r for r in q]\n")
    assert _read(shadow) == {"recs", "y", "z", "w", "q"}
    assert _saves_figure(ast.parse("plots.save_figure(fig, p)"))
    assert _saves_figure(ast.parse("run.record(save_figure(fig, p))"))
    assert not _saves_figure(ast.parse("fig.savefig(p)"))


def test_a_run_without_figures_leaves_the_figure_cells_out(tmp_runs):
    """Notebook 00 without figures: no figure file, each figure cell holds the one line that says
    why and no execution count; the other cells ran (the corpus summary is written)."""
    run_dir = tmp_runs / "runs" / "nofig"
    out = execute_notebook("00_corpus", tmp_runs / "out", {"run_dir": str(run_dir), "smoke": True},
                           figures=False)
    cells = [c for c in json.loads(out.read_text())["cells"] if c["cell_type"] == "code"]
    figure_cells = [c for c in cells if FIGURE_TAG in c["metadata"].get("tags", [])]
    assert len(figure_cells) == 4
    for c in figure_cells:
        assert c["execution_count"] is None
        assert ["".join(o.get("text", "")) for o in c["outputs"]] == [FIGURE_SKIPPED]
    assert all(c["execution_count"] for c in cells if c not in figure_cells)
    assert not list(run_dir.glob("figures/*.png"))
    assert json.loads((run_dir / "corpus_summary.json").read_text())["recordings"]
