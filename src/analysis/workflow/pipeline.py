"""The main job: the notebook chain 00 → 05, 05b executed with papermill into one run directory.

``run_pipeline(manifest, out)`` validates the corpus up front, creates the run (never over an
existing one unless told to), executes each notebook into ``<out>/notebooks/`` with the shared
parameters (``manifest``, ``run_dir``, ``seed``, ``smoke``) plus any ``--set key=value`` overrides
that the notebook declares, and stops at the first failing notebook (the partially executed
notebook is kept and named in the error). Only when every notebook has run does it write the
completion record ``complete.json`` (:func:`analysis.workflow.runs.mark_complete`), last: a run
without it is unfinished (a sweep reruns such a cell; ``analysis run`` into it says so).
"""

from __future__ import annotations

import sys
from contextlib import nullcontext
from pathlib import Path
from typing import Any, Mapping

import analysis.workflow._lean_imports  # noqa: F401  (first: jsonschema without its IRI parser, 1.7 s)
import papermill as pm
import yaml

# the tracker, handed to the corpus's stereo-video format (a manifest may name stereo video)
import analysis.features.stereo_format  # noqa: F401
from analysis.core.errors import ParameterError, RunError
from analysis.corpus.manifest import load_manifest
from analysis.demo import resolve_manifest
from analysis.workflow.notebook_runner import ChainKernel, execute_notebook, notebook_path
from analysis.workflow.runs import mark_complete, new_run, replacing_run

__all__ = ["NOTEBOOKS", "COMMON_PARAMETERS", "notebook_parameters", "split_assignment",
           "fits_declared_type", "parse_overrides", "run_pipeline"]

NOTEBOOKS = ("00_corpus", "01_prosody_features", "02_stage1_patterns", "03_stage2_joint",
             "04_synthesis", "05_evaluation", "05b_beyond")
COMMON_PARAMETERS = ("manifest", "run_dir", "seed", "smoke")

# the annotations a parameters cell uses (papermill's inferred_type_name) and the values they take
_TYPES = {"int": int, "float": (int, float), "bool": bool, "str": str}


def notebook_parameters(name: str) -> dict[str, dict]:
    """The parameters cell of notebook ``name``: {parameter: {"type": ..., "default": ...}}."""
    params = pm.inspect_notebook(str(notebook_path(name)))
    return {k: {"type": v.get("inferred_type_name", "None"), "default": v.get("default"),
                "help": v.get("help", "")} for k, v in params.items()}


def split_assignment(text: str, option: str, form: str = "key=value") -> tuple[str, str]:
    """``"key=value"`` → ``("key", "value")``, the key stripped, the value as written.

    The one parser of the command line's ``key=...`` options (``--set``, and ``--grid`` of
    :mod:`analysis.workflow.sweep`); ``option`` and ``form`` only word the error.

    Raises
    ------
    ParameterError
        No ``=`` in ``text``: ``"<option> '<text>': write <form>"``.
    """
    if "=" not in text:
        raise ParameterError(f"{option} {text!r}: write {form}")
    key, raw = text.split("=", 1)
    return key.strip(), raw


def _declared_type(type_name: str):
    return _TYPES.get(str(type_name).split("[")[0].strip())


def fits_declared_type(value: Any, type_name: str) -> bool:
    """Whether ``value`` fits a parameters cell's annotation (``"int"``, ``"float"``, ``"bool"``,
    ``"str"``; an int fits ``float``, a bool fits only ``bool``; other annotations take anything)."""
    want = _declared_type(type_name)
    if want is None:
        return True
    return isinstance(value, want) and not (isinstance(value, bool) and want is not bool)


def parse_overrides(pairs: list[str] | None, notebooks=NOTEBOOKS) -> dict[str, Any]:
    """``["key=value", ...]`` → typed values, checked against the notebooks' parameters.

    Values are parsed as YAML scalars (``3``, ``0.5``, ``true``, ``text``) and must match the
    type the parameters cell declares. Unknown keys raise :class:`ParameterError` listing the
    known ones.
    """
    known: dict[str, str] = {}
    for nb in notebooks:
        for k, v in notebook_parameters(nb).items():
            known.setdefault(k, v["type"])
    out: dict[str, Any] = {}
    for pair in pairs or []:
        key, raw = split_assignment(pair, "--set")
        if key in COMMON_PARAMETERS:
            raise ParameterError(f"--set {key}=...: use the --{key.replace('_', '-')} option instead")
        if key not in known:
            raise ParameterError(f"--set {key}: unknown parameter; the notebooks take "
                                 f"{', '.join(sorted(k for k in known if k not in COMMON_PARAMETERS))}")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            value = raw
        want = _declared_type(known[key])
        if want is str:
            value = raw
        elif not fits_declared_type(value, known[key]):
            got = "" if isinstance(value, bool) else f", got {type(value).__name__}"
            raise ParameterError(f"--set {key}={raw}: expected {known[key]}{got}")
        if want == (int, float):
            value = float(value)
        out[key] = value
    return out


def run_pipeline(manifest: str | Path, out: str | Path, *, seed: int = 0, smoke: bool = False,
                 overrides: Mapping[str, Any] | None = None, force: bool = False,
                 archive_existing: bool = False, progress_bar: bool = True,
                 notebooks=NOTEBOOKS, gesture_source: str = "csv", one_kernel: bool = True,
                 figures: bool = True) -> Path:
    """Execute the notebook chain; returns the run directory.

    The notebooks run one after the other in one Jupyter kernel, its namespace cleared before
    each (:class:`analysis.workflow.notebook_runner.ChainKernel`: the kernel's start and the
    imports are paid once, not per notebook); ``one_kernel=False`` starts a kernel per notebook.

    ``figures=False`` leaves out the notebooks' figure cells (the cells tagged ``figure``: they
    only draw; :mod:`analysis.workflow.notebook_runner`): every number written is the same, the
    figures are not drawn — for plumbing runs and sweeps. The completion record says which.

    ``gesture_source="video"`` (demo speaker only) takes the head angles from the demo's
    rendered stereo video, tracked by :func:`analysis.features.tracking.track_head`, instead
    of its pose csv files (:func:`analysis.demo.resolve_manifest`).

    Raises
    ------
    ManifestError
        The corpus is invalid (before anything is written).
    ParameterError
        An override names no notebook parameter (before anything is written).
    RunError
        The run directory exists (without ``force``/``archive_existing``) or a notebook failed.
        With ``force``, a failed run never leaves the earlier run's outputs beside its own: the
        earlier run is restored at ``out`` and the failed attempt kept at
        ``<out>.failed-<stamp>`` (:func:`analysis.workflow.runs.replacing_run`).
    """
    overrides = dict(overrides or {})
    manifest_path = resolve_manifest(manifest, seed=seed, smoke=smoke,
                                     gesture_source=gesture_source)
    corpus = load_manifest(manifest_path)  # validate before writing anything
    per_nb = {nb: notebook_parameters(nb) for nb in notebooks}
    declared = {k for p in per_nb.values() for k in p}
    unknown = sorted(set(overrides) - declared)
    if unknown:
        raise ParameterError(f"unknown parameters {unknown}: the notebooks take {sorted(declared)}")
    params = {"manifest": str(manifest_path), "seed": int(seed), "smoke": bool(smoke), **overrides}
    run_params = {**params, "corpus": corpus.name, "gesture_source": gesture_source}
    if force:  # replace the old run only once the new one is complete (analysis.workflow.runs)
        opened = replacing_run(out, run_params, seed=seed)
    else:
        opened = nullcontext(new_run(out, run_params, seed=seed,
                                     archive_existing=archive_existing))
    with opened as run:
        params["run_dir"] = str(run.path)
        nb_dir = run.subdir(run.layout.notebooks_dir)
        with ChainKernel() if one_kernel else nullcontext() as kernel:
            for i, nb in enumerate(notebooks):
                if progress_bar:
                    print(f"[{i + 1}/{len(notebooks)}] {nb}", file=sys.stderr, flush=True)
                execute_notebook(nb, nb_dir, {k: v for k, v in params.items() if k in per_nb[nb]},
                                 progress_bar=progress_bar, kernel=kernel, figures=figures)
        if "05_evaluation" in notebooks and not run.layout.metrics.is_file():
            raise RunError(f"notebook 05_evaluation finished but {run.layout.metrics} is missing")
        mark_complete(run, notebooks, figures=figures)  # last: the run is complete only now
    return run.path
