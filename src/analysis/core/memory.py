"""Memory the batch entry points keep: glibc's malloc holds on to freed arrays for reuse.

Why (issue 23, measured on a 2-core Firecracker/KVM guest): on a virtual machine whose kernel
reports free pages to the host (``virtio_balloon`` free page reporting; DAMON's ``pageout``
schemes do the same to idle memory), a page the process gives back is handed to the host a
couple of seconds later, and the next first write to it faults it back in from the host: ~3.5 ms
per MB there, ~50× the cost of writing memory the process already holds. glibc's ``malloc``
serves every array of 32 MB or more (its largest dynamic ``mmap`` threshold) with a fresh
``mmap`` and gives it back with ``munmap`` as soon as it is freed. At 4 × 28 minutes of speech
the E-step's (T, K) responsibilities, its log-densities and the ridge designs are all past that
size, so each step paid for its memory again, and the steps grew 2.2–2.7× per doubling of the
recordings where their arithmetic grows 2×. Below 32 MB the same arrays come from the heap and
are reused, so the smaller sizes never paid.

:func:`keep_freed_memory` raises glibc's ``mmap`` and trim thresholds (``mallopt``) to
:data:`KEEP_BYTES`: arrays up to that size come from the heap, and freed ones stay in the process
for the next array instead of going back to the kernel.

Choices:

* Only the batch entry points call it (``python -m analysis run|sweep|synthesize|render|abtest``
  and the benches' timed processes), never an import: a notebook kernel a user opens, or a
  program that imports :mod:`analysis`, keeps glibc's defaults.
* It also sets ``MALLOC_MMAP_THRESHOLD_`` and ``MALLOC_TRIM_THRESHOLD_`` in ``os.environ``, so
  that the processes the entry point starts start with the same thresholds: glibc reads them
  when a process starts. The batch processes the package starts itself (the notebooks' Jupyter
  kernels, where ``analysis run`` does its work, and a sweep's Dask workers) get them from
  :func:`batch_env` whoever calls :func:`~analysis.workflow.pipeline.run_pipeline` or
  :func:`~analysis.workflow.sweep.run_sweep`, a notebook included.
* A value the user has already set in either variable is left as it is, for this process too.
* The cost: after its largest step, the process holds on to what that step used (its resident
  size stays near its peak until it exits, up to :data:`KEEP_BYTES` of free memory at the top of
  the heap); the peak itself does not grow (``bench/bench_pipeline.py`` prints it per size).
* Off glibc (macOS, musl, Windows) it does nothing and returns False.
* ``ANALYSIS_KEEP_FREED_MEMORY=0`` in the environment turns it off (glibc's defaults
  everywhere); ``bench/bench_pipeline.py --glibc-malloc`` uses it to time the difference.
"""

from __future__ import annotations

import ctypes
import os
import platform

__all__ = ["KEEP_BYTES", "MALLOC_ENV", "OPT_OUT", "batch_env", "keep_freed_memory"]

#: glibc's ``mmap`` and trim thresholds set by :func:`keep_freed_memory` (bytes): an array up to
#: this size comes from the heap, and up to this much freed memory stays at the heap's top
KEEP_BYTES = 1 << 30

#: the environment variables glibc reads at a process's start, with their ``mallopt`` parameters
#: (malloc.h: ``M_TRIM_THRESHOLD`` -1, ``M_MMAP_THRESHOLD`` -3)
MALLOC_ENV = {"MALLOC_MMAP_THRESHOLD_": -3, "MALLOC_TRIM_THRESHOLD_": -1}

#: set to ``0``: :func:`keep_freed_memory` and :func:`batch_env` leave glibc's defaults alone
OPT_OUT = "ANALYSIS_KEEP_FREED_MEMORY"


def _mallopt():
    """glibc's ``mallopt``, or None where the C library is not glibc."""
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return None
    try:
        fn = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # pragma: no cover - a glibc without mallopt
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int]
    fn.restype = ctypes.c_int
    return fn


def _check(limit_bytes) -> None:
    if isinstance(limit_bytes, bool) or not isinstance(limit_bytes, int) \
            or not 0 < limit_bytes < 2 ** 31:
        raise ValueError(f"keep_freed_memory: limit_bytes={limit_bytes!r}; give a positive "
                         "number of bytes below 2**31 (mallopt takes a C int)")


def batch_env(limit_bytes: int = KEEP_BYTES) -> dict[str, str]:
    """The environment a batch process this one starts (a notebook's Jupyter kernel, a sweep's
    Dask worker) needs for its glibc to keep freed arrays up to ``limit_bytes`` from its start:
    every variable of :data:`MALLOC_ENV`, with the value already set here where there is one
    (the user's own choice, passed on as it is), else ``limit_bytes``. ``{}`` off glibc or with
    ``ANALYSIS_KEEP_FREED_MEMORY=0``.

    Why the values already set too: Dask's nanny starts its workers with
    ``MALLOC_TRIM_THRESHOLD_=65536`` (its ``distributed.nanny.pre-spawn-environ``, meant to give
    freed memory back at once) unless told otherwise, so the sweep passes this whole mapping on."""
    _check(limit_bytes)
    if os.environ.get(OPT_OUT, "").strip() == "0" or _mallopt() is None:
        return {}
    return {name: os.environ.get(name, str(limit_bytes)) for name in MALLOC_ENV}


def keep_freed_memory(limit_bytes: int = KEEP_BYTES) -> bool:
    """Let this process, and the processes it starts, keep freed arrays up to ``limit_bytes``
    for reuse (see the module's docstring for why and at what cost).

    Returns True where glibc took the thresholds for this process (a threshold already set in
    the environment counts as taken), False off glibc or with ``ANALYSIS_KEEP_FREED_MEMORY=0``.

    Raises
    ------
    ValueError
        ``limit_bytes`` is not a positive int of at most 2**31 - 1 (``mallopt`` takes a C int).
    """
    _check(limit_bytes)
    mallopt = _mallopt()
    if mallopt is None or os.environ.get(OPT_OUT, "").strip() == "0":
        return False
    ok = True
    for name, param in MALLOC_ENV.items():
        if name in os.environ:  # the user's own choice: glibc applied it when this process started
            continue
        os.environ[name] = str(limit_bytes)
        ok = bool(mallopt(param, limit_bytes)) and ok
    return ok
