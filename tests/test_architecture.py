"""The house's shape (issue 19, docs/ARCHITECTURE.md): floors, file sizes, no private cross-imports.

The floors are the import-linter contracts in ``pyproject.toml``; the other rules are read from the
source with :mod:`ast`, so a later change that breaks one fails here with the place named.
"""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "analysis"
ROOT = SRC.parents[1]
#: A file a reader can hold in mind (STYLE.md: split well before ~800 lines).
MAX_LINES = 800
#: Function-level imports of the package's own modules allowed outside ``__main__.py`` (each for
#: an optional heavy dependency, commented at the import).
MAX_LATE_IMPORTS = 3


def _modules():
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        yield path, ".".join(parts), ast.parse(path.read_text(encoding="utf-8"))


def test_import_linter_contracts_hold():
    exe = shutil.which("lint-imports", path=str(Path(sys.executable).parent)) or shutil.which("lint-imports")
    if exe is None:
        pytest.fail("lint-imports is missing: install the test extras (pip install -e '.[test]')")
    out = subprocess.run([exe, "--config", str(ROOT / "pyproject.toml")], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert "broken" not in out.stdout.lower().split("contracts:")[-1].split(",")[0]


def test_contracts_catch_an_upside_down_import(tmp_path):
    """The oracle for the test above: a copy of the package with one import from a lower floor
    to a higher one must break the layers contract."""
    copy = tmp_path / "src"
    shutil.copytree(SRC, copy / "analysis", ignore=shutil.ignore_patterns("__pycache__"))
    core_init = copy / "analysis" / "core" / "__init__.py"
    core_init.write_text(core_init.read_text() + "\nimport analysis.workflow.pipeline  # noqa\n")
    exe = shutil.which("lint-imports", path=str(Path(sys.executable).parent)) or shutil.which("lint-imports")
    env = {"PYTHONPATH": str(copy), "PATH": str(Path(sys.executable).parent)}
    out = subprocess.run([exe, "--config", str(ROOT / "pyproject.toml"), "--no-cache"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode != 0
    assert "analysis.core is not allowed to import analysis.workflow" in out.stdout


def test_no_source_file_is_too_long():
    long = {str(p.relative_to(SRC)): n for p, _, _ in _modules()
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert not long, f"split these along their responsibilities: {long}"


def _late_imports(tree: ast.Module):
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for sub in ast.walk(node):
                if isinstance(sub, ast.ImportFrom) and (sub.level or (sub.module or "").split(".")[0] == "analysis"):
                    yield sub.lineno, sub.module
                elif isinstance(sub, ast.Import):
                    for a in sub.names:
                        if a.name.split(".")[0] == "analysis":
                            yield sub.lineno, a.name


def test_few_function_level_imports_of_the_package():
    late = [f"{p.relative_to(SRC)}:{line} {mod}" for p, name, tree in _modules()
            if p.name != "__main__.py" for line, mod in _late_imports(tree)]
    assert len(late) <= MAX_LATE_IMPORTS, "import these at the top (or move the helper down a floor):\n" + "\n".join(late)


def test_no_private_name_crosses_a_module():
    crossing = []
    for p, name, tree in _modules():
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("analysis"):
                if node.module == name:
                    continue
                for a in node.names:
                    if a.name.startswith("_") and not a.name.startswith("__"):
                        crossing.append(f"{p.relative_to(SRC)}:{node.lineno} {node.module}.{a.name}")
    assert not crossing, "make these public (and documented) or keep them in their module:\n" + "\n".join(crossing)


def test_bench_scripts_use_no_private_names():
    crossing = []
    for p in sorted((ROOT / "bench").glob("*.py")):
        tree = ast.parse(p.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("analysis"):
                crossing += [f"{p.name}:{node.lineno} {a.name}" for a in node.names if a.name.startswith("_")]
            if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
                if isinstance(node.value, ast.Name) and node.value.id in {"S", "systems", "table1", "registry"}:
                    crossing.append(f"{p.name}:{node.lineno} {node.value.id}.{node.attr}")
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and "sys.path" in ast.unparse(node.func) and "tests" in ast.unparse(node):
                crossing.append(f"{p.name}:{node.lineno} puts tests/ on sys.path")
    assert not crossing, "\n".join(crossing)


#: What a measurement log is made of: timings, seed counts, speed-ups, "measured".
MEASUREMENT = re.compile(r"\d+(\.\d+)?\s?(ms|s)\b|\b\d+ of 10\b|\d+(\.\d+)?\s?× (hmmlearn|faster|slower)"
                         r"|\bmeasured\b")


def test_class_docstrings_are_not_measurement_logs():
    """Measurement logs belong in bench/README.md (its History): a class docstring may give a
    reason with a figure or two, never a log (issue 19 found a 168-line one)."""
    logs = []
    for p, _, tree in _modules():
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and (doc := ast.get_docstring(node)):
                hits = [m.group(0) for m in MEASUREMENT.finditer(doc)]
                if len(hits) > 4:
                    logs.append(f"{p.relative_to(SRC)}:{node.lineno} {node.name}: {hits[:8]}")
    assert not logs, "move these measurements to bench/README.md:\n" + "\n".join(logs)


def test_measurement_pattern_recognises_a_log():
    """Oracle for the rule above: the ParallelHMM docstring as it was before the re-floor."""
    old = ("3 of 10 single restarts reached matched agreement; restarts converge in 20–56 "
           "iterations (median fit 4.7 / 6.6 / 2.1 s wall on 2 cores); 29 of 30 ... measured "
           "on the planted generator: 0.5 s each, 1.5 s in all")
    assert len(MEASUREMENT.findall(old)) > 4


def _module_graph() -> dict[str, set[str]]:
    """Module → the package modules it imports, anywhere in it (a late import inside a function
    closes a cycle as surely as one at the top: issue 19's stages ↔ step3 was one)."""
    names = {name for _, name, _ in _modules()}
    graph = {}
    for path, name, tree in _modules():
        deps = set()
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        for st in ast.walk(tree):
            if isinstance(st, ast.ImportFrom) and (st.level or (st.module or "").startswith("analysis")):
                base = package.split(".")[: len(package.split(".")) - st.level + 1] if st.level else []
                module = ".".join(base + ([st.module] if st.module else [])) if st.level else st.module
                deps.add(module)
                deps.update(f"{module}.{a.name}" for a in st.names)
            elif isinstance(st, ast.Import):
                deps.update(a.name for a in st.names if a.name.startswith("analysis"))
        graph[name] = {d for d in deps if d in names and d != name}
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state, stack = {}, []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (found := visit(m)):
                return found
        state[n] = 2
        stack.pop()
        return None

    for n in sorted(graph):
        if n not in state and (found := visit(n)):
            return found
    return None


def test_no_import_cycle():
    """A package's __init__ importing its own submodules is not a cycle by itself; a submodule
    importing back through a chain that reaches it is."""
    graph = _module_graph()
    for name, deps in graph.items():  # a package's __init__ and its submodules: edges into the
        pkg = name.rsplit(".", 1)[0]   # package from its own submodules are imports of siblings
        graph[name] = {d for d in deps if not (d == pkg and name.startswith(pkg + "."))}
    assert _cycle(graph) is None, " -> ".join(_cycle(graph))


def test_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None
