"""Fill numba's on-disk cache once, while pytest-xdist starts its workers (issue 20).

The package's compiled kernels (``@njit(cache=True)``) are cached beside their sources, in
``src/analysis/**/__pycache__``. A fresh clone (CI's) starts with that cache empty, and then every
process that reaches a kernel before the cache holds it compiles it for itself: both xdist
workers, the shared demo run's kernel, the Dask workers of the sweep tests, the CLI subprocesses —
several at once, on two cores. Measured on the 2-core box (session 9): the default suite from a
clean clone took 466 s wall and 811 CPU s with the cache empty, 427 s and 743 CPU s with it full;
one process compiles the lot in about 11 s.

How (tests/conftest.py): the xdist controller starts this file as a process of its own
(:func:`start`) and lets the workers start at once; they import and collect the tests meanwhile
(~10 s of CPU each, which needs no compiled kernel), and each waits for the warm-up's marker file
(:func:`wait`) before its first test. The warm-up used one core of two for its ~15 s, before the
workers started; now it shares them with the collection.

:func:`warm` runs the package's real code paths once, on a tiny demo corpus, so that the kernels
are compiled with the argument types the suite uses and written to the cache: the demo's audio,
Stage-I and Stage-II fits (Gaussian and categorical forward–backward, Viterbi, the IOHMM's
E-step), and Table 1's evaluation (label sampling, smoothing, the moving-block bootstrap).
A kernel it misses is compiled as before by the first test that needs it: the warm-up changes
when compilation happens, never what is computed. :func:`cache_is_warm` skips it when every
module with cached kernels already has index files newer than its source (a used checkout).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import analysis

#: the environment variable that turns the warm-up off (``0``)
SWITCH = "ANALYSIS_TEST_JIT_WARMUP"
#: the environment variable naming the marker file the workers wait for (set by :func:`start`)
MARKER = "ANALYSIS_TEST_JIT_WARMUP_DONE"
#: how long a worker waits for the marker before it starts its tests anyway (seconds)
WAIT_S = 600.0


def kernel_modules() -> list[Path]:
    """The package's source files that hold numba kernels cached on disk."""
    root = Path(analysis.__file__).parent
    return sorted(p for p in root.rglob("*.py") if "cache=True" in p.read_text(encoding="utf-8"))


def cache_is_warm() -> bool:
    """Every kernel module has a numba index file (``__pycache__/<stem>.*.nbi``) at least as new
    as its source (a kernel not run since its module last changed keeps an older one). ``NUMBA_CACHE_DIR`` set elsewhere: False (the check only knows the default
    place). A wrong answer costs time only: numba itself checks each index against its source."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return False
    for src in kernel_modules():
        index = list((src.parent / "__pycache__").glob(f"{src.stem}.*.nbi"))
        if not index or max(p.stat().st_mtime for p in index) < src.stat().st_mtime:
            return False
    return True


def warm() -> float:
    """Compile the kernels by running a tiny analysis (2 training stories and 1 test story of
    10 s, 2 EM iterations, 1 draw, 100 bootstrap replicates); returns the seconds it took."""
    from analysis.corpus.manifest import load_manifest
    from analysis.demo import build_demo_corpus
    from analysis.evaluation.crossval import train_bundle
    from analysis.evaluation.table1 import HeldOutRecording, evaluate_systems
    from analysis.features.prosody import extract_prosody

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="jit-warmup-") as tmp:
        corpus = load_manifest(build_demo_corpus(seed=0, duration_s=10.0, n_train=2, n_test=1,
                                                 root=Path(tmp)))
        held = []
        for i, rec in enumerate(corpus.train + corpus.test):
            p = extract_prosody(rec.audio_path, rng=np.random.default_rng(i))
            held.append(HeldOutRecording(rec.id, rec.load_pose()[0], p.features, p.rate, p.active))
        bundle = train_bundle({h.id: h.angles for h in held}, {h.id: h.prosody for h in held},
                              [h.id for h in held[:2]], stage1=dict(n_init=1, max_iter=2),
                              stage2=dict(n_init=1, max_iter=2), seed=0, fps=30.0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a 2-iteration fit on 20 s warns; nothing is read
            evaluate_systems(bundle, held[2:], train=held[:2], n_draws=1, seed=0, n_boot=100,
                             block_s=3.0)
    return time.perf_counter() - t0


def start(folder: Path) -> tuple[subprocess.Popen, Path]:
    """Run :func:`warm` in a process of its own (this interpreter, this environment), writing
    ``folder/done.json`` when it ends (``{"seconds": ..., "error": null or the message}``) and
    its output to ``folder/warmup.log``; sets :data:`MARKER` in this process's environment, so
    that processes started from here on (the xdist workers) find the marker."""
    folder.mkdir(parents=True, exist_ok=True)
    marker = folder / "done.json"
    log = open(folder / "warmup.log", "wb")
    proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), str(marker)],
                            stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    log.close()
    os.environ[MARKER] = str(marker)
    return proc, marker


def wait(marker: Path, timeout_s: float = WAIT_S) -> dict | None:
    """Block until the warm-up's marker exists (its record), or ``None`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        if marker.is_file():  # written whole, by a rename
            return json.loads(marker.read_text())
        if time.monotonic() >= deadline:
            return None
        time.sleep(0.1)


def _main(marker: str) -> int:
    error = None
    t0 = time.perf_counter()
    try:
        warm()
    except Exception as exc:  # noqa: BLE001 - the tests that reach the failing code report it
        error = f"{type(exc).__name__}: {exc}"
    tmp = Path(marker).with_suffix(".partial")
    tmp.write_text(json.dumps({"seconds": time.perf_counter() - t0, "error": error}))
    os.replace(tmp, marker)
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1]))
