"""Execute the paper's notebooks with papermill (used by the pipeline and by the tests).

A notebook runs in a fresh Jupyter kernel of its own (:func:`execute_notebook`), or, in a chain
(``analysis run``, a sweep cell), in the chain's one kernel (:class:`ChainKernel`): started once,
its namespace cleared before each notebook.

Runs without figures (``figures=False``; ``analysis run/sweep --no-figures``): the cells tagged
:data:`FIGURE_TAG` are not executed; each keeps one line of output saying so. A figure cell only
draws and saves (it defines nothing a later cell reads: ``tests/test_notebook_figures.py``), so
every number the run writes is the same as with figures, and a plumbing run — a sweep cell of
notebook 07's smoke mode, the test suite's sweeps — saves the drawing, about half of a smoke
notebook's time.
"""

from __future__ import annotations

import errno
import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Mapping

import analysis.workflow._lean_imports  # noqa: F401  (first: jsonschema without its IRI parser, 1.7 s)
import nbformat
import papermill as pm
from jupyter_client.manager import KernelManager
from papermill.clientwrap import PapermillNotebookClient
from papermill.engines import NBClientEngine, papermill_engines
from papermill.exceptions import PapermillExecutionError
from papermill.log import logger as papermill_logger
from papermill.utils import merge_kwargs, remove_args

from analysis.core import config
from analysis.core.errors import ParameterError, RunError
from analysis.core.memory import batch_env

__all__ = ["CHAIN_ENGINE", "FIGURE_TAG", "FIGURE_SKIPPED", "ChainKernel", "KERNEL_NAME", "KERNEL_RETRY_WAIT_S", "KERNEL_START_ATTEMPTS",
           "ensure_kernel", "execute_notebook", "is_kernel_start_failure", "notebook_path"]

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


#: the cell tag of a figure cell: it only draws and saves figures (skipped by ``figures=False``)
FIGURE_TAG = "figure"
#: the one output line a skipped figure cell keeps
FIGURE_SKIPPED = ("(figure not drawn: this run was made without figures, --no-figures; "
                  "the numbers are the same)\n")


class _SkippingClient(PapermillNotebookClient):
    """papermill's notebook client that leaves out the code cells tagged with one of
    ``skip_tags`` (none by default), their outputs replaced by :data:`FIGURE_SKIPPED`."""

    skip_tags: frozenset = frozenset()

    def execute_cell(self, cell, cell_index, *args, **kwargs):
        if cell.cell_type == "code" and self.skip_tags & set(cell.metadata.get("tags", ())):
            cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text=FIGURE_SKIPPED)]
            cell.execution_count = None
            return cell
        return super().execute_cell(cell, cell_index, *args, **kwargs)


class _ChainEngine(NBClientEngine):
    """papermill's nbclient engine on a kernel that outlives the notebook (:class:`ChainKernel`),
    or on a kernel of its own (no ``km``), that can leave out tagged cells (``skip_tags``).

    nbclient leaves a kernel it does not own running, and with it the notebook's kernel client:
    this engine closes the client's channels (five ZMQ sockets and a heartbeat thread) when the
    notebook ends, so a long sweep does not pile them up; the kernel stays for the next notebook."""

    @classmethod
    def execute_managed_notebook(cls, nb_man, kernel_name, log_output=False, stdout_file=None,
                                 stderr_file=None, start_timeout=60, execution_timeout=None,
                                 skip_tags=(), **kwargs):
        kwargs = remove_args(["input_path"], **kwargs)
        safe_kwargs = remove_args(["timeout", "startup_timeout"], **kwargs)
        final = merge_kwargs(safe_kwargs, timeout=execution_timeout or kwargs.get("timeout"),
                             startup_timeout=start_timeout, kernel_name=kernel_name,
                             log=papermill_logger, log_output=log_output,
                             stdout_file=stdout_file, stderr_file=stderr_file)
        client = _SkippingClient(nb_man, **final)
        client.skip_tags = frozenset(skip_tags)
        try:
            return client.execute()
        finally:
            if client.kc is not None:
                client.kc.stop_channels()


#: papermill's ``engine_name`` for a notebook in a :class:`ChainKernel` (with ``km=kernel.km``)
CHAIN_ENGINE = "analysis-chain"
papermill_engines.register(CHAIN_ENGINE, _ChainEngine)

#: Run in the chain's kernel before each notebook, silently: the user namespace cleared, the
#: memory it held returned, and the execution count back at 1, so that each executed notebook
#: reads (In [1], In [2], ...) as if it had run alone. ``%reset -f`` clears ``__main__``'s dict
#: (IPython's user namespace) including the module attributes a fresh kernel has there
#: (``__name__``, ``__spec__``, ``__builtins__``, ...): those are put back, or
#: ``multiprocessing``'s spawn start (``extract_prosody_many`` in notebook 01 from 10 min of audio
#: on) fails on ``__main__.__spec__``. The output cache's ``_``, ``__``, ``___`` are not kept.
_RESET = """
def __analysis_chain_reset(ip=get_ipython()):
    import gc
    keep = {k: v for k, v in ip.user_ns.items()
            if k.startswith("__") and k.endswith("__") and k.strip("_")}
    ip.run_line_magic("reset", "-f")
    for k, v in keep.items():
        ip.user_ns.setdefault(k, v)
    gc.collect()
    ip.execution_count = 1
__analysis_chain_reset()  # its own name goes with the rest of the namespace
"""


class ChainKernel:
    """One Jupyter kernel for a chain of notebooks: ``with ChainKernel() as k:`` then
    ``execute_notebook(name, ..., kernel=k)`` for each.

    Why: a fresh kernel per notebook pays the process start and the package's imports (numpy,
    scipy, numba, matplotlib: ~2.5 s on a 2-core box) before every notebook, a third of a smoke
    notebook's time; a chain of 7 pays them once. What a notebook sees is still what it would
    see alone: before each notebook the kernel's user namespace is cleared (``%reset -f``), the
    garbage collected and the execution count set back to 1. What survives is the imported
    modules; the package's module-level state is caches of pure functions (prosody filters, the
    demo's audio, the head mesh), so no result depends on what ran before — tests/
    test_notebook_runner.py checks that a notebook's outputs are the same in a chain's kernel,
    after another notebook, as in a kernel of its own.

    The kernel starts as :func:`execute_notebook`'s do: this interpreter's kernelspec
    (:func:`ensure_kernel`), the checkout as its working directory, ``ANALYSIS_BATCH=1`` in its
    environment, and a start that fails (the ZMQ port race, :func:`is_kernel_start_failure`) is
    tried again, ``attempts`` starts in all, ``i · retry_wait_s`` seconds before retry i.

    Raises
    ------
    RunError
        The kernel failed to start ``attempts`` times.
    """

    def __init__(self, *, attempts: int | None = None, retry_wait_s: float | None = None,
                 startup_timeout: float = 60.0):
        self.attempts = KERNEL_START_ATTEMPTS if attempts is None else attempts
        self.retry_wait_s = KERNEL_RETRY_WAIT_S if retry_wait_s is None else retry_wait_s
        self.startup_timeout = startup_timeout
        self.km: KernelManager | None = None

    def __enter__(self) -> "ChainKernel":
        for attempt in range(1, self.attempts + 1):
            km = KernelManager(kernel_name=ensure_kernel())
            try:
                with _batch_env():
                    km.start_kernel(cwd=str(config.project_root()))
                kc = km.client()
                kc.start_channels()
                try:
                    kc.wait_for_ready(timeout=self.startup_timeout)
                finally:
                    kc.stop_channels()
                self.km = km
                return self
            except Exception as exc:
                _shutdown(km)
                if not is_kernel_start_failure(exc):
                    raise
                if attempt == self.attempts:
                    raise RunError(f"the notebook chain's Jupyter kernel failed to start {attempt} "
                                   f"time(s) ({type(exc).__name__}: {exc}); no notebook ran. "
                                   "Concurrent kernels can clash on a ZMQ port: rerun (a sweep "
                                   "retries only failed cells) or use fewer workers (--workers)"
                                   ) from exc
                time.sleep(self.retry_wait_s * attempt)
        raise AssertionError("unreachable")  # pragma: no cover

    def __exit__(self, *exc) -> None:
        if self.km is not None:
            _shutdown(self.km)
            self.km = None

    @property
    def pid(self) -> int | None:
        """The kernel's process id (None when not started): e.g. to read its CPU time."""
        proc = getattr(getattr(self.km, "provisioner", None), "process", None)
        return None if proc is None else proc.pid

    def reset(self) -> None:
        """Clear the kernel's namespace before the next notebook (see the class docstring)."""
        if self.km is None:
            raise RunError("ChainKernel.reset(): the kernel is not started (use it in a with block)")
        kc = self.km.client()
        kc.start_channels()
        try:
            reply = kc.execute_interactive(_RESET, silent=True, store_history=False,
                                           timeout=self.startup_timeout)
        finally:
            kc.stop_channels()
        if reply["content"].get("status") != "ok":
            raise RunError(f"the notebook chain's kernel could not be reset before the next "
                           f"notebook: {reply['content'].get('ename')}: "
                           f"{reply['content'].get('evalue')}")


def _shutdown(km: KernelManager) -> None:
    try:
        if km.has_kernel:
            km.shutdown_kernel(now=True)
    finally:
        km.cleanup_resources()


class _batch_env:
    """``ANALYSIS_BATCH=1``, and glibc's thresholds of :func:`analysis.core.memory.batch_env`,
    while kernels start (they inherit them). With the first, interactive views (see
    :mod:`analysis.render.previews`) know that nobody is watching and keep to static figures;
    with the others the kernel, where the analysis runs, keeps the arrays it frees for its next
    ones instead of paying for fresh memory each time (issue 23). What was set before is put
    back after."""

    def __enter__(self):
        self.env = {"ANALYSIS_BATCH": "1", **batch_env()}
        self.before = {k: os.environ.get(k) for k in self.env}
        os.environ.update(self.env)

    def __exit__(self, *exc):
        for k, v in self.before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def execute_notebook(name: str, out_dir: Path, parameters: Mapping[str, Any], *,
                     progress_bar: bool = False, timeout: int | None = 1800,
                     kernel_attempts: int = KERNEL_START_ATTEMPTS,
                     retry_wait_s: float = KERNEL_RETRY_WAIT_S,
                     kernel: ChainKernel | None = None, figures: bool = True) -> Path:
    """Run notebook ``name`` with ``parameters`` into ``out_dir/<name>.ipynb``.

    In a kernel of its own, or in ``kernel``'s (a started :class:`ChainKernel`, reset first; its
    start was retried when it was started, so ``kernel_attempts`` does not apply).
    ``figures=False``: the cells tagged :data:`FIGURE_TAG` are left out (module docstring).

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
    # kernels started here inherit ANALYSIS_BATCH=1 (see _batch_env)
    with _batch_env():
        for attempt in range(1, kernel_attempts + 1):
            try:
                engine = {} if figures else {"engine_name": CHAIN_ENGINE,
                                             "skip_tags": (FIGURE_TAG,)}
                if kernel is not None:
                    kernel.reset()
                    engine.update(engine_name=CHAIN_ENGINE, km=kernel.km)
                pm.execute_notebook(str(src), str(out), parameters=dict(parameters),
                                    kernel_name=ensure_kernel(), progress_bar=progress_bar,
                                    cwd=str(config.project_root()), execution_timeout=timeout,
                                    **engine)
                break
            except pm.PapermillExecutionError as exc:
                err = RunError(
                    f"notebook {src.name} failed in cell {exc.exec_count}: {exc.ename}: "
                    f"{exc.evalue} (the partially executed notebook is kept at {out})")
                err.notebook = src.stem  # read by analysis.workflow.sweep to record which notebook failed
                raise err from None
            except Exception as exc:
                if kernel is not None or not is_kernel_start_failure(exc):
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
