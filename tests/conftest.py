"""Shared fixtures: a fixed-seed rng, the shared real-data folder, a scratch runs dir, and ONE
smoke demo run of the whole chain shared by every test that only reads it.

CI fails instead of skipping (issue 20): with ``CI=true`` in the environment (``.ci/run`` sets
it), a test that skips — Chromium missing, ``../shared/data`` absent, an optional import that
does not import — fails, with its skip reason, instead of vanishing from the report. A skip that
is right in CI too (the tomllib cross-check on Python < 3.11) says :data:`CI_MAY_SKIP` in its
reason.

The shared demo run under pytest-xdist: a session fixture runs once per *worker*, so
:func:`demo_run` builds the run under ``tmp_path_factory.getbasetemp().parent`` (the folder the
workers share, one per session) behind a :class:`filelock.FileLock`: the first worker builds
it, the others wait and read it (pytest-xdist's documented recipe); without xdist it lives in the
session's own basetemp. Tests must not write into it; a test that
changes a run copies it first (``shutil.copytree``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from analysis.core import config

import _jit_warmup

#: The words a skip reason carries when the skip is legitimate in CI as well.
CI_MAY_SKIP = "(skip allowed in CI)"


def in_ci() -> bool:
    """``CI`` is ``true``/``1``/``yes`` (GitHub Actions, GitLab and .ci/run set it)."""
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Under CI, a skipped test (not an xfail) is reported as failed, naming why it skipped."""
    outcome = yield
    rep = outcome.get_result()
    if not (in_ci() and rep.skipped and not hasattr(rep, "wasxfail")):
        return
    reason = rep.longrepr[2] if isinstance(rep.longrepr, tuple) else str(rep.longrepr)
    if CI_MAY_SKIP in reason:
        return
    rep.outcome = "failed"
    rep.longrepr = (f"CI=true and {item.nodeid} skipped: {reason}\nCI must run every test: "
                    "install what the reason names (.ci/run installs chromium + chromium-driver), "
                    "put ../shared/data beside the clone (or set ANALYSIS_SHARED_DATA), or, if the "
                    f"skip is right in CI too, say {CI_MAY_SKIP!r} in its reason")


#: The slowest test files, longest first (``--durations`` on a 2-core box), run before the rest.
#: pytest-xdist's ``--dist loadfile`` gives whole files to the workers in collection order
#: (the Makefile passes ``--no-loadscope-reorder``, which would otherwise sort the files by their
#: number of tests): long files first, so that the suite does not end on one long file while the
#: other worker idles. The first needs the shared demo run, so that it is built at once; the
#: second asks for it only at its end, so that its worker does not wait on the build's lock.
SLOW_FIRST = ("test_abtest_build.py", "test_sweep.py", "test_notebook_07.py", "test_claims.py",
              "test_pipeline.py", "test_readme.py", "test_coupling_demo.py",
              "test_claims_tracking.py", "test_notebooks_alone.py", "test_exercise_claims.py",
              "test_step3_systems.py",
              "test_notebook_runner.py", "test_hmm_end.py", "test_preview_browser.py",
              "test_frame_rate.py")


def pytest_collection_modifyitems(session, config, items):
    """:data:`SLOW_FIRST`'s files first, in that order; every other file keeps its place, and
    every file its tests' order (a stable sort)."""
    rank = {name: i for i, name in enumerate(SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


#: One thread per xdist worker (the sweep's rule for its cells: analysis.workflow.sweep.THREAD_ENV).
ONE_THREAD_ENV = ("ANALYSIS_HMM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                  "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def pytest_sessionstart(session):
    """Under pytest-xdist on several workers, in the controller before the workers start (they,
    and every kernel and command they start, inherit what is set here):

    * **one thread per worker.** The workers already keep every core busy; a worker's HMM
      E-step on two threads (its default: the CPUs the process may use), or BLAS on two, only
      adds threads that wait for each other. Each :data:`ONE_THREAD_ENV` variable the caller has
      not set is set to 1, as :mod:`analysis.workflow.sweep` does for its cells. Results do not
      depend on it (threads change no result: tests/test_integration_models.py and
      tests/test_hmm_parallel.py give ``n_jobs`` explicitly where the threads are the subject).
      Measured on the shared 2-core box: tests/test_claims.py 80 → 62 CPU s, the same wall time.
    * **a fresh clone: numba's on-disk cache filled** by a process of its own
      (:func:`_jit_warmup.start`), so that the kernels are compiled once instead of by every
      process at once. The workers start meanwhile and collect the tests; each waits for the
      warm-up's marker before its first test (:func:`_numba_cache_filled`). pytest's "passed in"
      clock includes it; the warm-up's own time is printed at the end. Only when the cache looks
      empty; ``ANALYSIS_TEST_JIT_WARMUP=0`` turns it off."""
    workers = getattr(session.config.option, "numprocesses", None)
    if (os.environ.get("PYTEST_XDIST_WORKER") is not None or not isinstance(workers, int)
            or workers < 2):
        return
    for name in ONE_THREAD_ENV:
        os.environ.setdefault(name, "1")
    if (os.environ.get(_jit_warmup.SWITCH, "").strip() == "0" or _jit_warmup.cache_is_warm()):
        return
    import tempfile

    folder = Path(tempfile.mkdtemp(prefix="analysis-jit-warmup-"))
    session.config._jit_warmup = _jit_warmup.start(folder)
    session.config.pluginmanager.get_plugin("terminalreporter").write_line(
        "numba's cache is being filled by a process of its own while the workers start; each "
        "waits for it before its first test (tests/_jit_warmup.py)")


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """The warm-up's own time (controller), or why it failed."""
    started = getattr(config, "_jit_warmup", None)
    if started is None:
        return
    proc, marker = started
    rec = _jit_warmup.wait(marker, timeout_s=0.0)
    if rec is None:
        terminalreporter.write_line("numba warm-up: no record (still running, or it died); the "
                                    "tests compiled as they went")
    elif rec["error"]:
        terminalreporter.write_line(f"numba warm-up failed ({rec['error']}); the tests compiled "
                                    "as they went")
    else:
        terminalreporter.write_line(f"numba's cache was filled in {rec['seconds']:.1f} s, while "
                                    "the workers started (tests/_jit_warmup.py)")


def pytest_unconfigure(config):
    started = getattr(config, "_jit_warmup", None)
    if started is None:
        return
    proc, marker = started
    if proc.poll() is None:  # interrupted: do not leave it behind
        proc.terminate()
    proc.wait(timeout=30)
    import shutil

    shutil.rmtree(marker.parent, ignore_errors=True)


@pytest.fixture(scope="session", autouse=True)
def _numba_cache_filled():
    """An xdist worker of a run whose controller started the warm-up waits for its marker
    before its first test (at most :data:`_jit_warmup.WAIT_S`; then it compiles as it goes)."""
    marker = os.environ.get(_jit_warmup.MARKER)
    if os.environ.get("PYTEST_XDIST_WORKER") is not None and marker:
        _jit_warmup.wait(Path(marker))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def shared_data():
    """``../shared/data`` (or ``$ANALYSIS_SHARED_DATA``), or skip — a failure under CI."""
    path = config.shared_data_dir()
    if path is None:
        pytest.skip("../shared/data is absent (put it beside the checkout or set "
                    "ANALYSIS_SHARED_DATA)")
    return path


@pytest.fixture
def tmp_runs(tmp_path, monkeypatch):
    """Point runs and data dirs at a temporary folder."""
    monkeypatch.setenv("ANALYSIS_RUNS_DIR", str(tmp_path / "runs"))
    monkeypatch.setenv("ANALYSIS_DATA_DIR", str(tmp_path / "data"))
    return tmp_path


def _build_demo_run(root: Path) -> None:
    from analysis.__main__ import main

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ANALYSIS_DATA_DIR", str(root / "data"))
        mp.setenv("ANALYSIS_RUNS_DIR", str(root / "runs"))
        code = main(["run", "--manifest", "demo", "--out", str(root / "runs" / "a"), "--smoke",
                     "--seed", "0", "--no-progress"])
    if code != 0:
        raise RuntimeError(f"the shared smoke demo run failed (exit {code}); see "
                           f"{root / 'runs' / 'a'}")


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory) -> dict[str, Path]:
    """ONE smoke run of the whole chain (``analysis run --manifest demo --smoke --seed 0``),
    shared by the session and by every xdist worker: ``{"root", "run", "data"}`` — the folder,
    the run directory (``<root>/runs/a``, complete) and the demo corpus's data dir. Read only."""
    from filelock import FileLock

    from analysis.workflow.runs import completion

    if os.environ.get("PYTEST_XDIST_WORKER") is None:  # one process: its own basetemp
        root = tmp_path_factory.mktemp("shared-demo-run")
    else:  # the session's folder above every worker's basetemp (pytest-N/popen-gwK)
        root = tmp_path_factory.getbasetemp().parent / "shared-demo-run"
        root.mkdir(exist_ok=True)
    with FileLock(str(root) + ".lock"):
        run = root / "runs" / "a"
        if completion(run) is None:
            if run.exists():  # a worker died half-way: nothing reads an unfinished run
                raise RuntimeError(f"{run} is unfinished (no complete.json): delete "
                                   f"{root} and rerun")
            _build_demo_run(root)
        json.loads((run / "metrics.json").read_text())  # readable, whoever built it
    return {"root": root, "run": run, "data": root / "data"}
