"""Execute the paper's notebooks with papermill (used by the pipeline and by the tests)."""

from __future__ import annotations

import errno
import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Mapping

import papermill as pm
from papermill.exceptions import PapermillExecutionError

from analysis.core import config
from analysis.core.errors import ParameterError, RunError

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
        try:
            current = json.loads(target.read_text())
        except (OSError, ValueError):
            current = None
        if current != spec:
            # written aside and renamed: processes starting kernels at once (pytest-xdist
            # workers, Dask workers) never read a half-written spec
            spec_dir.mkdir(parents=True, exist_ok=True)
            tmp = spec_dir / f"kernel.json.{os.getpid()}.tmp"
            tmp.write_text(json.dumps(spec, indent=1))
            tmp.replace(target)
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


#: Kernel starts tried per notebook before a kernel-start failure is reported (issue 14).
KERNEL_START_ATTEMPTS = 3
#: Seconds waited before retry i (i = 1, 2, ...): ``i · KERNEL_RETRY_WAIT_S``.
KERNEL_RETRY_WAIT_S = 1.0
# RuntimeError messages of jupyter_client's KernelClient.wait_for_ready (jupyter_client/client.py):
# the kernel process exited, or never answered, before its first kernel_info reply
_KERNEL_START_MESSAGES = ("Kernel died before replying to kernel_info", "Kernel didn't respond in")


def is_kernel_start_failure(exc: BaseException) -> bool:
    """Whether ``exc`` (or an exception it was raised from) says a Jupyter kernel failed to start.

    Why kernels fail to start in a concurrent sweep: jupyter_client draws the kernel's five ZMQ
    ports by binding port 0 and releasing it (``write_connection_file``); the kernel process binds
    them a moment later, so two kernels starting at once (Dask workers) can draw the same port. The
    loser's ipykernel raises ``zmq.error.ZMQError`` (errno ``EADDRINUSE``, "Address already in
    use") in the kernel process and exits; papermill's side then sees jupyter_client's
    ``RuntimeError("Kernel died before replying to kernel_info")``, no cause attached (reproduced
    with jupyter_client 8.10 by starting a kernel on a shell port another socket held), or, if the
    kernel hangs, ``"Kernel didn't respond in N seconds"``. Both count, and so does a ``ZMQError``
    / ``OSError`` with errno ``EADDRINUSE`` raised on this side; a cell error
    (``PapermillExecutionError``) and a kernel that died *during* a cell (nbclient's
    ``DeadKernelError("Kernel died")``) do not.
    """
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, PapermillExecutionError):
            return False
        in_use = getattr(exc, "errno", None) == errno.EADDRINUSE
        if in_use and isinstance(exc, (OSError, _zmq_error())):
            return True
        if isinstance(exc, RuntimeError) and str(exc).startswith(_KERNEL_START_MESSAGES):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def _zmq_error() -> type:
    try:  # pyzmq is jupyter_client's dependency, not ours: without it, OSError stands in
        from zmq.error import ZMQError
    except ImportError:  # pragma: no cover - pyzmq comes with jupyter_client
        return OSError
    return ZMQError


def execute_notebook(name: str, out_dir: Path, parameters: Mapping[str, Any], *,
                     progress_bar: bool = False, timeout: int | None = 1800,
                     kernel_attempts: int = KERNEL_START_ATTEMPTS,
                     retry_wait_s: float = KERNEL_RETRY_WAIT_S) -> Path:
    """Run notebook ``name`` with ``parameters`` into ``out_dir/<name>.ipynb``.

    A kernel that fails to *start* (:func:`is_kernel_start_failure`: the ZMQ port race of
    concurrent kernels in a sweep) is started again, up to ``kernel_attempts`` starts in all,
    waiting ``i · retry_wait_s`` seconds before retry i. Choice: 3 starts, 1 s apart then 2 s —
    the clash needs two kernels drawing the same free port within the moment between draw and
    bind, so a second start (new random ports) almost always succeeds; the waits also stagger
    workers that started together. Nothing of the notebook has run when a kernel fails to start,
    so a retry repeats no work and overwrites only papermill's unexecuted copy. A notebook that
    failed in a cell is never retried.

    Raises
    ------
    RunError
        The notebook failed in a cell (the partially executed notebook is kept and named in the
        message), or its kernel failed to start ``kernel_attempts`` times; ``.notebook`` names it.
    """
    if isinstance(kernel_attempts, bool) or not isinstance(kernel_attempts, int) \
            or kernel_attempts < 1:
        raise ParameterError(f"execute_notebook(kernel_attempts={kernel_attempts!r}): give a "
                             "positive integer (kernel starts tried per notebook)")
    src = notebook_path(name)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / src.name
    # kernels started here inherit ANALYSIS_BATCH=1: interactive views (analysis.render.previews)
    # know that nobody is watching and keep to static figures
    batch_before = os.environ.get("ANALYSIS_BATCH")
    os.environ["ANALYSIS_BATCH"] = "1"
    try:
        for attempt in range(1, kernel_attempts + 1):
            try:
                pm.execute_notebook(str(src), str(out), parameters=dict(parameters),
                                    kernel_name=ensure_kernel(), progress_bar=progress_bar,
                                    cwd=str(config.project_root()), execution_timeout=timeout)
                break
            except pm.PapermillExecutionError as exc:
                err = RunError(
                    f"notebook {src.name} failed in cell {exc.exec_count}: {exc.ename}: "
                    f"{exc.evalue} (the partially executed notebook is kept at {out})")
                err.notebook = src.stem  # read by analysis.workflow.sweep to record which notebook failed
                raise err from None
            except Exception as exc:
                if not is_kernel_start_failure(exc):
                    raise
                if attempt == kernel_attempts:
                    err = RunError(
                        f"notebook {src.name}: its Jupyter kernel failed to start {attempt} "
                        f"time(s) ({type(exc).__name__}: {exc}); no cell ran. Concurrent kernels "
                        "can clash on a ZMQ port: rerun (a sweep retries only failed cells) or "
                        "use fewer workers (--workers)")
                    err.notebook = src.stem
                    raise err from exc
                time.sleep(retry_wait_s * attempt)
    finally:
        if batch_before is None:
            os.environ.pop("ANALYSIS_BATCH", None)
        else:
            os.environ["ANALYSIS_BATCH"] = batch_before
    _relink_solutions(out, src.parent)
    return out


def _relink_solutions(out: Path, notebooks: Path) -> None:
    """Point an executed notebook's links to ``solutions/`` (the exercise cells) at the
    checkout's ``notebooks/solutions/``, relative to where the executed copy lives
    (``runs/<run>/notebooks/``), so that they resolve there too."""
    if out.parent.resolve() == notebooks.resolve():
        return
    rel = Path(os.path.relpath(notebooks.resolve() / "solutions", out.parent.resolve())).as_posix()
    text = out.read_text()
    if "](solutions/" in text:
        out.write_text(text.replace("](solutions/", f"]({rel}/"))
