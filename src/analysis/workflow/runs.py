"""Run directories: ``runs/<name>/`` with the parameters and environment that made them.

A run is never deleted and never silently overwritten:

* ``new_run(name)`` refuses when ``runs/<name>`` already exists;
* ``new_run(name, exist_ok=True)`` reuses it (files written again are replaced);
* ``new_run(name, archive_existing=True)`` first renames the old run to
  ``runs/<name>.<UTC timestamp>`` so that nothing already written is lost;
* ``replacing_run(name)`` (CLI ``--force``) replaces a run without ever mixing the two: the old
  run is moved aside to ``runs/<name>.previous-<stamp>``, the new one is built in a fresh
  ``runs/<name>``; on success the old one is deleted, on any failure (an exception, Ctrl-C) the
  failed attempt is moved to ``runs/<name>.failed-<stamp>`` and the old run is moved back, so
  ``runs/<name>`` always holds one complete run's outputs, never stale files of the earlier run
  beside new ones. Renames stay inside one folder (atomic on POSIX); if the process is killed
  outright, the old run is still there under ``.previous-<stamp>``.

``new_run(name, exist_ok=True)`` writes into an existing directory and keeps its other files:
use it only for a run you are extending step by step (a notebook's ``run_dir``), not to redo one.

Finished means finished: a run is complete only when its whole chain has run. ``analysis run``
writes the completion record ``complete.json`` (:attr:`RunLayout.complete`, via
:func:`mark_complete`) as its very last step, naming the notebooks that ran; a folder without
it — a run killed in notebook 05b, say, which already holds 05's ``metrics.json`` — is
unfinished (:func:`completion` returns ``None``), a sweep reruns it, and ``new_run`` refuses to
write into it with a message that says it is unfinished and how to go on.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Mapping

import yaml

from analysis.core import config
from analysis.core.errors import AnalysisError, RunError
from analysis.core.jsonable import to_jsonable
from analysis.core.layout import RunLayout
from analysis.core.provenance import environment_info

@dataclass
class Run:
    """An open run directory.

    Attributes
    ----------
    path : Path
        ``runs/<name>/``.
    layout : RunLayout
        Where each of its files lives (:class:`analysis.core.layout.RunLayout`).
    """

    path: Path

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def layout(self) -> RunLayout:
        return RunLayout(self.path)

    def subdir(self, name: str | Path) -> Path:
        """``<run>/<name>/`` (a name, or a folder of :attr:`layout`), created if missing."""
        p = self.path / name
        p.mkdir(parents=True, exist_ok=True)
        return p

    def writable(self, path: str | Path) -> Path:
        """``path`` (a file of this run, e.g. ``run.layout.labels(id)``) with its folder created."""
        target = self.path / self.layout.relative(path)
        target.parent.mkdir(parents=True, exist_ok=True)
        return target

    def write_json(self, relpath: str | Path, obj: Any) -> Path:
        """Write ``obj`` as indented, key-sorted json (byte-stable for the same input).

        ``relpath``: relative to the run, or a path inside it (``run.layout.metrics``).
        """
        relpath = self.layout.relative(relpath)
        target = self.writable(relpath)
        target.write_text(json.dumps(obj, indent=2, sort_keys=True, default=to_jsonable) + "\n")
        self._record_step(relpath)
        return target

    def write_text(self, relpath: str | Path, text: str) -> Path:
        """Write ``text`` (a markdown table, say) and record it as one of the run's outputs."""
        relpath = self.layout.relative(relpath)
        target = self.writable(relpath)
        target.write_text(text)
        self._record_step(relpath)
        return target

    def _record_step(self, relpath: str) -> None:
        index = self.layout.outputs
        entries = json.loads(index.read_text()) if index.is_file() else []
        if relpath not in entries:
            entries.append(relpath)
            index.write_text(json.dumps(sorted(entries), indent=2) + "\n")

    def record(self, relpath: str | Path) -> None:
        """Note that ``relpath`` (written by the caller; relative, or a path inside the run) is
        one of the run's outputs."""
        self._record_step(self.layout.relative(relpath))


def run_path(name: str | Path, root: Path | None = None) -> Path:
    """Where run ``name`` lives: a bare name goes under :func:`analysis.core.config.runs_dir`."""
    p = Path(name)
    if p.is_absolute() or len(p.parts) > 1:
        return p.resolve()
    return (root or config.runs_dir()) / p


def new_run(name: str | Path, params: Mapping[str, Any] | None = None, *, seed: int | None = None,
            exist_ok: bool = False, archive_existing: bool = False,
            root: Path | None = None) -> Run:
    """Create (or, if told to, reuse or archive) a run directory.

    Parameters
    ----------
    name : str or Path
        A bare name (``"demo"`` → ``runs/demo``) or a path.
    params : mapping, optional
        Written to ``params.yaml``.
    seed : int, optional
        Recorded in ``environment.json``.
    exist_ok : bool
        Reuse an existing run directory (files written again are replaced).
    archive_existing : bool
        Rename an existing run to ``<name>.<timestamp>`` first.

    Raises
    ------
    RunError
        The run exists and neither ``exist_ok`` nor ``archive_existing`` was given.
    """
    path = run_path(name, root)
    if path.exists():
        if not path.is_dir():
            raise RunError(f"run path {path} exists and is not a directory: choose another --out")
        if archive_existing:
            path.rename(_sibling(path, ""))
        elif not exist_ok:
            if completion(path) is None and RunLayout(path).params.is_file():
                ran = sorted(p.stem for p in RunLayout(path).notebooks_dir.glob("*.ipynb"))
                raise RunError(
                    f"run directory {path} already exists and holds an unfinished run (no "
                    f"{RunLayout(path).complete.name}: its chain was interrupted or failed"
                    + (f"; executed notebooks there: {', '.join(ran)}" if ran else "")
                    + "): rerun the same command with --force to redo it (the unfinished run is "
                    "kept until the new one succeeds), or with --archive-existing to keep it "
                    "under a timestamped name, or pass a new --out")
            raise RunError(
                f"run directory {path} already exists: pass a new name, or replace it with "
                "replacing_run (CLI: --force; the old run is kept until the new one succeeds), or "
                "archive_existing=True (CLI: --archive-existing) to keep it under a timestamped name")
    path.mkdir(parents=True, exist_ok=True)
    run = Run(path)
    run.layout.params.write_text(yaml.safe_dump(dict(params or {}), sort_keys=True))
    run.layout.environment.write_text(
        json.dumps(environment_info(seed), indent=2, sort_keys=True) + "\n")
    return run


def _sibling(path: Path, tag: str) -> Path:
    """A free ``<name>.<tag><UTC stamp>[-n]`` next to ``path``."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    target = path.with_name(f"{path.name}.{tag}{stamp}")
    n = 1
    while target.exists():
        target = path.with_name(f"{path.name}.{tag}{stamp}-{n}")
        n += 1
    return target


@contextmanager
def replacing_run(name: str | Path, params: Mapping[str, Any] | None = None, *,
                  seed: int | None = None, root: Path | None = None) -> Iterator[Run]:
    """A fresh run at ``name`` that replaces an existing one only if the body succeeds.

    Design (module docstring): the old run is moved to ``<name>.previous-<stamp>``; the body
    writes into a new, empty ``<name>`` (so paths recorded inside the run name its final place);
    on success the old run is deleted; on failure the attempt goes to ``<name>.failed-<stamp>``
    and the old run is moved back to ``<name>`` untouched, and the failure is re-raised (as a
    :class:`RunError` naming both folders when it was an :class:`~analysis.core.errors.AnalysisError`).

    Yields
    ------
    Run
        The new run (``params.yaml`` and ``environment.json`` written).
    """
    path = run_path(name, root)
    if path.exists() and not path.is_dir():
        raise RunError(f"run path {path} exists and is not a directory: choose another --out")
    previous = None
    if path.exists():
        previous = _sibling(path, "previous-")
        path.rename(previous)
    try:
        run = new_run(path, params, seed=seed)
        yield run
    except BaseException as exc:
        if previous is None:
            raise  # nothing to restore: the failed run stays where it is, as without --force
        failed = _sibling(path, "failed-")
        if path.exists():
            path.rename(failed)
        previous.rename(path)
        if isinstance(exc, AnalysisError):
            # paths inside the attempt (e.g. the partial notebook) now live under `failed`
            msg = str(exc).replace(f"{path}{os.sep}", f"{failed}{os.sep}")
            raise RunError(f"{msg}\n--force run failed: the earlier run is unchanged at {path}; "
                           f"the failed attempt is kept at {failed} (delete it when done)"
                           ) from exc
        raise
    if previous is not None:
        shutil.rmtree(previous)


def mark_complete(run: Run, notebooks, *, figures: bool = True) -> Path:
    """Write the completion record ``complete.json``: the notebooks that ran, in order, whether
    their figure cells ran (``figures``), and the UTC time. Call it last, after every notebook of
    the chain has finished and its outputs are checked; nothing may be written into the run after
    it."""
    return run.write_json(run.layout.complete, {
        "notebooks": list(notebooks), "figures": bool(figures),
        "finished_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")})


def completion(run: Run | str | Path) -> dict | None:
    """The completion record of a run (``{"notebooks": [...], "finished_utc": ...}``), or
    ``None`` when the run is unfinished: no ``complete.json``, or one that cannot be read or
    names no notebooks (a record cut short by a kill counts as absent)."""
    path = run.path if isinstance(run, Run) else Path(run)
    try:
        data = json.loads(RunLayout(path).complete.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("notebooks"), list):
        return None
    return data


def open_run(name: str | Path, root: Path | None = None) -> Run:
    """Open an existing run (e.g. from a notebook given ``run_dir``), creating it if missing."""
    path = run_path(name, root)
    path.mkdir(parents=True, exist_ok=True)
    return Run(path)


def require(run: Run | str | Path, needs: Mapping[str, Any] | Any, *, notebook: str | None = None,
            root: Path | None = None) -> Run:
    """Check that a run holds what a notebook reads; else stop, naming the notebook to run first.

    Called in one line in each notebook's setup cell, so a notebook opened alone stops at once
    with a readable message instead of a ``FileNotFoundError`` half-way down.

    Parameters
    ----------
    run : Run, str or Path
        The run (or its ``run_dir``).
    needs : {notebook: [paths]} or list of paths
        What each earlier notebook writes that this one reads, in notebook order: paths relative
        to the run or inside it (``run.layout.prosody(id)``); a path without a suffix also
        matches ``<path>.npz`` / ``<path>.json`` (saved models, ``run.layout.model("lambda_g")``).
        With a plain list, pass ``notebook=`` (the notebook that writes them).

    Returns
    -------
    Run

    Raises
    ------
    RunError
        Something is missing: the message names the first notebook (in the given order) whose
        outputs are missing, the run directory and the first missing files.

    Examples
    --------
    >>> import tempfile
    >>> run = new_run(Path(tempfile.mkdtemp()) / "r")
    >>> require(run, ["features/prosody_story1.npz"], notebook="01_prosody_features")
    Traceback (most recent call last):
    ...
    analysis.core.errors.RunError: this notebook reads features/prosody_story1.npz from ...
    """
    if not isinstance(run, Run):
        run = Run(run_path(run, root))
    if not isinstance(needs, Mapping):
        if notebook is None:
            raise RunError("require(run, paths): say which notebook writes them (notebook=...)")
        needs = {notebook: list(needs)}
    for writer, paths in needs.items():
        missing = [rel for rel in map(run.layout.relative, paths) if not _present(run.path / rel)]
        if missing:
            shown = ", ".join(missing[:3]) + (f" and {len(missing) - 3} more" if len(missing) > 3 else "")
            raise RunError(
                f"this notebook reads {shown} from {run.path}, which notebook {writer} writes: run "
                f"{writer} (and the notebooks before it) with run_dir={str(run.path)!r} first, or the "
                f"whole chain at once: python -m analysis run --manifest demo --out {run.path} --smoke")
    return run


def _present(p: Path) -> bool:
    if p.exists():
        return True
    return not p.suffix and any(p.with_suffix(s).is_file() for s in (".npz", ".json"))
