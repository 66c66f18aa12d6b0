"""Execute the paper's notebooks with papermill (used by the pipeline and by the tests)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any, Mapping

from . import config
from .errors import RunError

KERNEL_NAME = "prosody-head-gesture"


def ensure_kernel() -> str:
    """A Jupyter kernelspec that runs *this* interpreter; returns its name.

    The standard ``python3`` kernel may point at another Python (a user-level kernelspec wins
    over the environment's), so we register one under a project-specific name in
    ``sys.prefix/share/jupyter/kernels`` and fall back to ``python3`` when that is not writable.
    """
    spec_dir = Path(sys.prefix) / "share" / "jupyter" / "kernels" / KERNEL_NAME
    spec = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}",
                 "--IPKernelApp.log_level=ERROR"],
        "display_name": "Python (prosody-head-gesture)",
        "language": "python",
    }
    target = spec_dir / "kernel.json"
    try:
        if not target.is_file() or json.loads(target.read_text()) != spec:
            spec_dir.mkdir(parents=True, exist_ok=True)
            target.write_text(json.dumps(spec, indent=1))
    except OSError:
        return "python3"
    return KERNEL_NAME


def notebook_path(name: str) -> Path:
    """``notebooks/<name>`` (``.ipynb`` added when missing)."""
    if not name.endswith(".ipynb"):
        name += ".ipynb"
    path = config.notebooks_dir() / name
    if not path.is_file():
        raise RunError(f"notebook {path} not found: is ANALYSIS_ROOT pointing at the checkout?")
    return path


def execute_notebook(name: str, out_dir: Path, parameters: Mapping[str, Any], *,
                     progress_bar: bool = False, timeout: int | None = 1800) -> Path:
    """Run notebook ``name`` with ``parameters`` into ``out_dir/<name>.ipynb``.

    Raises
    ------
    RunError
        The notebook failed; the partially executed notebook is kept and named in the message.
    """
    import papermill as pm

    src = notebook_path(name)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / src.name
    # kernels started here inherit ANALYSIS_BATCH=1: interactive views (analysis.render.previews)
    # know that nobody is watching and keep to static figures
    batch_before = os.environ.get("ANALYSIS_BATCH")
    os.environ["ANALYSIS_BATCH"] = "1"
    try:
        pm.execute_notebook(str(src), str(out), parameters=dict(parameters),
                            kernel_name=ensure_kernel(), progress_bar=progress_bar,
                            cwd=str(config.project_root()), execution_timeout=timeout)
    except pm.PapermillExecutionError as exc:
        err = RunError(
            f"notebook {src.name} failed in cell {exc.exec_count}: {exc.ename}: {exc.evalue} "
            f"(the partially executed notebook is kept at {out})")
        err.notebook = src.stem  # read by analysis.sweep to record which notebook failed
        raise err from None
    finally:
        if batch_before is None:
            os.environ.pop("ANALYSIS_BATCH", None)
        else:
            os.environ["ANALYSIS_BATCH"] = batch_before
    return out
