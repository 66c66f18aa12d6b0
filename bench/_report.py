"""Shared bits of the benchmark scripts: the CPU's name, the environment and the box's speed
(:func:`box_speed_ms`), a scratch folder removed at exit and writing one section of
bench/README.md."""

from __future__ import annotations

import atexit
import re
import shutil
import tempfile
import time
from pathlib import Path

README = Path(__file__).with_name("README.md")


def scratch_dir(prefix: str) -> Path:
    """A fresh temporary folder for a bench's demo corpora and runs, removed when the process
    exits (normally or by an exception; not when it is killed).

    Why: a scale run of bench_pipeline.py builds 12 demo corpora, 1.9 GB of audio and pose; the
    benches left theirs behind and 16 GB of them had filled this box's disk to 99 % by session 15."""
    path = Path(tempfile.mkdtemp(prefix=prefix))
    atexit.register(shutil.rmtree, path, True)
    return path


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo ("unknown CPU" elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def write_readme_section(heading: str, section: str, readme: Path = README) -> None:
    """Replace the first ``## <heading>`` section of bench/README.md (or append it) with
    ``section``.

    A section runs from its heading line to the next ``## `` heading line or the end. Lines inside
    fenced code blocks (a bench's printed output quoted in the README, which may hold its own
    ``## `` lines) are neither headings nor ends: the old pattern match took such a line for the
    end of the section and left the rest of the quoted block behind. A blank line separates the
    section from the heading after it (a bench's text that ended in one newline ran into it)."""
    text = readme.read_text() if readme.exists() else "# Benchmarks\n"
    lines = text.splitlines(keepends=True)
    start = end = None
    fenced = False
    for i, line in enumerate(lines):
        if line.startswith("```"):
            fenced = not fenced
            continue
        if fenced or not line.startswith("## "):
            continue
        if start is None:
            if line.rstrip("\n") == f"## {heading}":
                start = i
        else:
            end = i
            break
    if start is None:
        readme.write_text(text.rstrip("\n") + "\n\n" + section)
        return
    end = len(lines) if end is None else end
    if end < len(lines):  # a blank line before the next heading, whatever the bench's text ends with
        section = section.rstrip("\n") + "\n\n"
    readme.write_text("".join(lines[:start]) + section + "".join(lines[end:]))


def cpu_flags(wanted=("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_vnni", "amx_tile")) -> str:
    """Which of the SIMD flags that BLAS and LLVM kernels choose by the CPU has (/proc/cpuinfo)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                have = set(line.split(":", 1)[1].split())
                return " ".join(f for f in wanted if f in have) or "none of " + " ".join(wanted)
    except OSError:
        pass
    return "unknown"


def cpu_quota() -> str:
    """The cgroup CPU limit (v2 ``cpu.max`` or v1 ``cfs_quota_us``), e.g. "2.0 CPUs" or "none"."""
    for path, parse in (("/sys/fs/cgroup/cpu.max", lambda s: s.split()),
                        ("/sys/fs/cgroup/cpu/cpu.cfs_quota_us", None)):
        try:
            text = Path(path).read_text().strip()
        except OSError:
            continue
        if parse is not None:
            quota, period = parse(text)
        else:
            quota = text
            period = Path("/sys/fs/cgroup/cpu/cpu.cfs_period_us").read_text().strip()
        if quota in ("max", "-1"):
            return "none"
        return f"{int(quota) / int(period):.1f} CPUs"
    return "unknown"


def cpu_times() -> list[int] | None:
    """The ``cpu`` line of /proc/stat (user nice system idle iowait irq softirq steal ...)."""
    try:
        return [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    except (OSError, ValueError, IndexError):
        return None


def cpu_share(before: list[int] | None, after: list[int] | None) -> str:
    """The box's CPU time between two :func:`cpu_times` samples: busy / idle / steal shares.
    Steal is time the hypervisor gave this VM's CPUs to another guest: a VM that looks quiet
    by its load average can still run slowly."""
    if not before or not after:
        return "unknown (no /proc/stat)"
    d = [b - a for a, b in zip(before, after)]
    total = sum(d[:8]) or 1
    busy = d[0] + d[1] + d[2] + d[5] + d[6]
    return (f"busy {100 * busy / total:.0f} %, idle {100 * (d[3] + d[4]) / total:.0f} %, "
            f"steal {100 * d[7] / total:.1f} %")


def others_cpu(before: list[int] | None, after: list[int] | None, own_s: float,
               tick: float | None = None) -> str:
    """Whether other processes ran beside a bench: the box's busy CPU seconds between two
    :func:`cpu_times` samples (user, nice, system, irq, softirq) against ``own_s``, the CPU
    seconds of the bench's own processes (itself and its waited-for descendants) over the same
    span. ``tick``: seconds per /proc/stat unit (``1 / SC_CLK_TCK``, default from ``os``).

    The difference is the others' CPU time (the kernel's own threads included, so a quiet box
    shows a few per cent). A load average cannot tell this: a bench's own workers raise it."""
    import os

    if not before or not after:
        return "unknown (no /proc/stat)"
    if tick is None:
        tick = 1.0 / os.sysconf("SC_CLK_TCK")
    d = [b - a for a, b in zip(before, after)]
    busy = (d[0] + d[1] + d[2] + d[5] + d[6]) * tick
    others = max(0.0, busy - own_s)
    share = 100 * others / busy if busy > 0 else 0.0
    return (f"the box's busy CPU time {busy:.1f} s, this bench's processes {own_s:.1f} s, others "
            f"{others:.1f} s ({share:.0f} %)")


def smt_siblings() -> str:
    """cpu0's hardware-thread siblings: "0" = a core of its own, "0-1" / "0,1" = two vCPUs that
    are one core's two hyperthreads (two busy threads then get ~1.2× one core, not 2×)."""
    try:
        return Path("/sys/devices/system/cpu/cpu0/topology/thread_siblings_list").read_text().strip()
    except OSError:
        return "unknown"


def cpu_mhz() -> str:
    try:
        vals = [float(ln.split(":")[1]) for ln in Path("/proc/cpuinfo").read_text().splitlines()
                if ln.startswith("cpu MHz")]
        return f"{min(vals):.0f}–{max(vals):.0f} MHz" if vals else "unknown"
    except (OSError, ValueError):
        return "unknown"


def transparent_hugepages() -> str:
    """The kernel's transparent-huge-page modes, e.g. "enabled madvise, defrag madvise"."""
    out = []
    for name in ("enabled", "defrag"):
        try:
            text = Path(f"/sys/kernel/mm/transparent_hugepage/{name}").read_text()
        except OSError:
            return "unknown"
        m = re.search(r"\[([^\]]+)\]", text)
        out.append(f"{name} {m.group(1) if m else text.strip()}")
    return ", ".join(out)


def fresh_array_ms(mb: float, reps: int = 7) -> float:
    """Milliseconds (median of ``reps``) to allocate a float64 array of ``mb`` MB, write it once
    and free it. The cost per MB grows with the size: beyond the cache the write goes to memory,
    and above glibc's mmap threshold (dynamic, at most 32 MB) a freed array's memory is not
    reused: every allocation is a fresh mapping whose pages the kernel faults in and zeroes
    (huge pages, where numpy may ask for them, make that cheaper). The HMM's E-step works on
    T × K arrays: for Γ_gp (24 states) 7.3 MB on the training split of 28 minutes of speech,
    29 MB on that of 112 minutes. Measured on the 2-core box (session 9), a (T × 24) array zeroed,
    touched and added to once: 0.45 ms at 7.3 MB, 5–6 ms at 29 MB, 13 ms at 38.7 MB, and 43–48 ms
    at 38.7 MB with numpy's huge-page advice turned off — what a box without transparent huge
    pages pays."""
    import time

    import numpy as np

    n = int(mb * 1e6 / 8)
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        a = np.empty(n)
        a.fill(1.0)
        del a
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def new_memory_ms_per_mb(mb: float = 64.0, n: int = 3, clock=time.perf_counter) -> tuple[float, float]:
    """Milliseconds per MB to write memory new to this process, and to write it again: ``n``
    float64 arrays of ``mb`` MB made and written once each, all held (so each one is memory the
    process has not had), then each written again; the medians per MB. The process's footprint
    grows by ``n × mb`` MB for the probe, so it reads the first time it runs in a process only.

    Why (session 19): on the Firecracker guests of these benches the first write into memory new
    to a process cost ~3.5 ms per MB (a 100 MB array 340–390 ms, the same array written again
    6 ms, a freed one reused 10 ms): the host backs the guest's memory as it is first touched.
    A step whose arrays outgrow what the process has held before pays that; on a box where
    this reads ~0.1 ms per MB it does not. ``clock`` is for the tests."""
    import statistics

    import numpy as np

    size = int(mb * 1e6 / 8)
    held, first, again = [], [], []
    for _ in range(n):
        t = clock()
        a = np.empty(size)
        a.fill(1.0)
        first.append((clock() - t) * 1e3 / mb)
        held.append(a)
    for a in held:
        t = clock()
        a.fill(2.0)
        again.append((clock() - t) * 1e3 / mb)
    return statistics.median(first), statistics.median(again)


class EStepTimer:
    """``with EStepTimer() as t:`` — every :meth:`analysis.hmm.em.EM.e_step` call inside is
    timed (``t.ms``: milliseconds of each, in order; any thread), the plain method restored on
    exit, a failing fit included. What a fit spends in its E-steps, apart from the rest of its
    training (setup, M-steps, anything else the step does)."""

    def __init__(self, clock=time.perf_counter):
        self.clock, self.ms = clock, []

    def __enter__(self):
        from analysis.hmm import em as em_module

        self._cls, self._plain = em_module.EM, em_module.EM.e_step
        plain, clock, ms = self._plain, self.clock, self.ms

        def timed(em_self, *a, **kw):
            t0 = clock()
            try:
                return plain(em_self, *a, **kw)
            finally:
                ms.append(1e3 * (clock() - t0))

        self._cls.e_step = timed
        return self

    def __exit__(self, *exc):
        self._cls.e_step = self._plain
        return False


def memory_line() -> str:
    """Transparent huge pages, glibc, the malloc variables and the fresh-array probe."""
    import os
    import platform

    mall = [f"{k}={v}" for k, v in os.environ.items() if k.startswith("MALLOC_")]
    libc = " ".join(platform.libc_ver()).strip() or "unknown libc"
    return (f"memory: transparent huge pages {transparent_hugepages()}; {libc}; "
            f"{', '.join(mall) or 'no MALLOC_* variables'}; a fresh float64 array written once: "
            f"7.3 MB {fresh_array_ms(7.3):.2f} ms, 29 MB {fresh_array_ms(29.0):.2f} ms, "
            f"38.7 MB {fresh_array_ms(38.7):.2f} ms; memory new to the process "
            "{:.2f} ms per MB, written again {:.2f} ms per MB (3 × 64 MB held, "
            "`_report.new_memory_ms_per_mb`)".format(*new_memory_ms_per_mb()))


#: Frames of the box-speed probe's fixed fit: one 7-minute recording of Λ_p's 100 Hz features.
PROBE_FRAMES = 42000


def box_speed_ms(repeats: int = 5, iters: int = 3, clock=time.perf_counter) -> float:
    """The box's speed now: milliseconds per EM iteration of one fixed fit, the median of
    ``repeats`` warm starts of ``iters`` iterations (after one untimed warm start, which loads
    numba's kernels).

    The fit: Λ_p's model (the planted 5 × 5-state prosody phase,
    :func:`analysis.hmm.planted.prosody_phase`) warm-started on :data:`PROBE_FRAMES` frames drawn
    from it with seed 0, no moves, never converging, on 1 E-step thread — the hot code of the
    analysis, on arrays that fit this box's L3 (8 MB), in about 0.4 s.

    Why: this guest's speed drifts while its code and work stay the same — the paper-scale
    analysis took 24.4 s at 13:36 and 12.8 s at 14:41 (session 16), the sweep's six sequential
    cells 149, 179 and 228 s within 15 minutes (session 18) — and a guest does not see the host's
    other load (no steal shows). This figure, taken beside a bench's own, says whether a slower
    figure came with a slower box. Its work and data never change; it runs the package's current
    kernels, so across commits it compares the boxes only where those kernels did not change.
    ``clock`` is for the tests."""
    import statistics

    import numpy as np

    from analysis.hmm.planted import prosody_phase

    x = prosody_phase(0).sample(PROBE_FRAMES, np.random.default_rng(0))[0]

    def warm_start(n_iter: int) -> float:
        m = prosody_phase(0)
        m.max_iter, m.tol, m.moves, m.n_jobs = n_iter, -np.inf, (), 1
        t0 = clock()
        m.fit([x], init="given")
        return 1e3 * (clock() - t0) / max(1, m.n_iter_)

    warm_start(1)
    return statistics.median(warm_start(iters) for _ in range(repeats))


def probe_line(when: str) -> str:
    """The probe's line in a bench's output (:func:`box_speed_ms`)."""
    return (f"box speed probe ({when}): {box_speed_ms():.1f} ms per EM iteration of a fixed fit "
            "(Λ_p's planted model on 7 min of its features, 1 E-step thread, median of 5 warm "
            "starts; `_report.box_speed_ms`)")


def malloc_setup(glibc_defaults: bool = False) -> str:
    """Set this bench's malloc as ``python -m analysis`` sets its own
    (:func:`analysis.core.memory.keep_freed_memory`: glibc keeps freed arrays for reuse, in this
    process and in those it starts), or, with ``glibc_defaults`` (the benches'
    ``--glibc-malloc``), leave glibc's defaults everywhere (``ANALYSIS_KEEP_FREED_MEMORY=0``,
    inherited by the children) to time the difference. Returns the header line that says which."""
    import os

    from analysis.core import memory

    if glibc_defaults:
        os.environ[memory.OPT_OUT] = "0"
        return ("malloc: glibc's defaults (--glibc-malloc): an array of 32 MB or more goes back to "
                "the kernel when freed")
    took = memory.keep_freed_memory()
    return (f"malloc: freed arrays up to {memory.KEEP_BYTES >> 20} MB kept for reuse, as "
            "python -m analysis does (analysis.core.memory)" if took else
            "malloc: not glibc, or its thresholds not taken: the C library's defaults")


def environment() -> list[str]:
    """What tells two boxes apart for the numerical code: CPUs the process may use, SIMD flags,
    the BLAS libraries loaded and the kernel each chose (threadpoolctl), the thread variables,
    numba's threads, threading layer, the CPU LLVM targets and where its cache lives."""
    import os
    import platform

    import numpy as np  # noqa: F401  (loads numpy's OpenBLAS for threadpoolctl)
    import scipy.linalg  # noqa: F401  (and scipy's)

    lines = [f"machine: {platform.machine()}, {cpu_model()}, Python {platform.python_version()}, "
             f"numpy {np.__version__}",
             f"CPUs: os.cpu_count() {os.cpu_count()}, affinity "
             f"{len(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else '?'}, "
             f"cgroup quota {cpu_quota()}, 1-min load {os.getloadavg()[0]:.1f}",
             f"CPU flags: {cpu_flags()}; cpu0's SMT siblings {smt_siblings()}; clock {cpu_mhz()}",
             memory_line()]
    env = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
           "MKL_NUM_THREADS", "NUMBA_NUM_THREADS", "NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES",
           "NUMBA_CACHE_DIR", "NUMBA_THREADING_LAYER", "ANALYSIS_HMM_THREADS",
           "MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "ANALYSIS_KEEP_FREED_MEMORY")
    lines.append("env: " + ", ".join(f"{k}={os.environ[k]}" for k in env if k in os.environ)
                 if any(k in os.environ for k in env) else "env: none of " + ", ".join(env))
    try:
        import threadpoolctl
        for i in threadpoolctl.threadpool_info():
            lines.append(f"threadpool: {i.get('internal_api')} {i.get('version')} "
                         f"{i.get('architecture') or ''} threads={i.get('num_threads')} "
                         f"({Path(i.get('filepath', '')).name})")
    except ImportError:
        lines.append("threadpool: threadpoolctl not installed")
    try:
        import llvmlite.binding as ll
        import numba
        from numba.core import config as nconfig

        layer = nconfig.THREADING_LAYER
        try:
            layer = numba.threading_layer()  # only known after a parallel kernel ran
        except ValueError:
            pass
        lines.append(f"numba {numba.__version__}: threads {numba.config.NUMBA_NUM_THREADS}, "
                     f"threading layer {layer}, LLVM host CPU {ll.get_host_cpu_name()}, "
                     f"target CPU {nconfig.CPU_NAME or 'host'}, cache dir "
                     f"{nconfig.CACHE_DIR or '__pycache__ beside the sources'} ({numba_cache_state()})")
    except ImportError:
        lines.append("numba: not installed")
    from analysis.core.threads import available_cpus
    from analysis.hmm.em import thread_count
    lines.append(f"HMM E-step threads (default): {thread_count('numba', None)}; available_cpus() "
                 f"{available_cpus()}")
    lines += diagnose(lines)
    lines.append(probe_line("at the start"))
    return lines


def numba_cache_state() -> str:
    """Whether numba can keep its compiled kernels: the cache folder of the HMM backend's kernels
    (``NUMBA_CACHE_DIR`` or ``__pycache__`` beside the sources) writable or not, and how many
    cached kernel files it holds. Where it cannot be written, numba falls back to a per-user
    folder; where it is empty (a fresh clone, a new container), every process pays the
    compilation (:class:`CompileTimer` measures it)."""
    import os

    import analysis.hmm.backends.numba_backend as nb
    from numba.core import config as nconfig

    src = Path(nb.__file__).parent
    where = Path(nconfig.CACHE_DIR) if nconfig.CACHE_DIR else src / "__pycache__"
    probe = where if where.exists() else where.parent
    files = list(where.rglob("*.nbc")) if where.exists() else []
    return (f"{'writable' if os.access(probe, os.W_OK) else 'NOT writable'}, "
            f"{len(files)} cached kernel files")


class CompileTimer:
    """Seconds and count of numba's compilations (cache misses; loading a cached kernel is not
    one) in this process from :meth:`start` on, through numba's ``numba:compile`` events. A
    nested compilation (a kernel's callees) counts once, inside its caller's. Other processes
    (the prosody step's workers, notebook kernels) are not seen."""

    def __init__(self):
        self.seconds, self.count, self._depth, self._t0 = 0.0, 0, 0, 0.0
        self._listener = None

    def start(self) -> "CompileTimer":
        """Listen from now on (a second call changes nothing)."""
        from numba.core import event

        if self._listener is not None:
            return self

        class _Listener(event.Listener):
            def on_start(inner, ev):
                if self._depth == 0:
                    self._t0 = time.perf_counter()
                self._depth += 1

            def on_end(inner, ev):
                self._depth -= 1
                if self._depth == 0:
                    self.seconds += time.perf_counter() - self._t0
                    self.count += 1

        self._listener = _Listener()
        event.register("numba:compile", self._listener)
        return self


#: OpenBLAS kernels without AVX2/FMA (what OPENBLAS_CORETYPE=Nehalem, Prescott, ... select)
OLD_BLAS_KERNELS = ("katmai", "coppermine", "northwood", "prescott", "banias", "yonah", "core2",
                    "penryn", "dunnington", "nehalem", "sandybridge", "atom", "opteron",
                    "opteron_sse3", "barcelona", "bobcat", "athlon", "bulldozer", "piledriver")


#: glibc tunables whose presence in the environment switches its dynamic mmap threshold off
#: (mallopt(3): M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD, M_MMAP_MAX)
MALLOC_FIXING = ("MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_", "MALLOC_MMAP_THRESHOLD_",
                 "MALLOC_MMAP_MAX_")


def diagnose(lines: list[str]) -> list[str]:
    """Warnings for the settings that make the same code slower on one box than another: a BLAS
    kernel older than the CPU (OPENBLAS_CORETYPE), transparent huge pages off, a cold or
    unwritable numba cache, glibc's dynamic mmap threshold switched off by a ``MALLOC_*``
    variable, more CPUs counted than may be used."""
    import os

    out = []
    fixed = [k for k in MALLOC_FIXING if k in os.environ]
    try:
        mmap_at = int(os.environ.get("MALLOC_MMAP_THRESHOLD_", 128 * 1024))
    except ValueError:
        mmap_at = 0
    # analysis.core.memory's own setting fixes the threshold high (arrays from the heap, kept):
    # only a fixed threshold below glibc's largest dynamic one (32 MB) maps the arrays fresh
    if fixed and mmap_at < 32 * 2**20:
        out.append(f"WARNING: {', '.join(f'{k}={os.environ[k]}' for k in fixed)} is set: glibc "
                   f"then keeps its mmap threshold fixed at {mmap_at} bytes, so every array above "
                   "it is mapped fresh and faulted in page by page at each allocation; a smoke "
                   "demo run took 44–49 s instead of 37–39 s with MALLOC_TRIM_THRESHOLD_=65536, "
                   "which a Dask nanny sets in its workers (session 12): unset it for this command "
                   "(python -m analysis sets both to 1 GiB: analysis.core.memory)")
    flags = cpu_flags().split()
    for ln in lines:
        if ln.startswith("threadpool: openblas") and "numpy.libs" not in ln and \
                "scipy_openblas64_" not in ln and "scipy_openblas-" not in ln:
            continue  # another package's copy (OpenCV's), not used by numpy / scipy
        arch = ln.split()[3].lower() if ln.startswith("threadpool: openblas") else ""
        if arch in OLD_BLAS_KERNELS and "avx2" in flags and "fma" in flags:
            out.append(f"WARNING: numpy/scipy's OpenBLAS runs its {arch} kernels on a CPU with "
                       "AVX2 and FMA (OPENBLAS_CORETYPE="
                       f"{os.environ.get('OPENBLAS_CORETYPE', '?')}): the HMM's matrix products "
                       "run ~2.3× slower; a current numpy does not need it: unset "
                       "OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE for this command")
            break
    if "never" in transparent_hugepages().split(",")[0]:
        out.append("WARNING: transparent huge pages are off (enabled never): every fresh array "
                   "above glibc's 32 MB mmap threshold is faulted in 4 KB pages, ~4× the cost "
                   "with huge pages (fresh_array_ms); Γ_gp's E-step arrays on the training "
                   "split of 112 minutes of speech are 29 MB, Λ_p's 100 MB")
    for ln in lines:
        if ln.startswith("numba ") and ("NOT writable" in ln or " 0 cached kernel files" in ln):
            out.append("WARNING: numba's cache folder is empty or cannot be written: this process "
                       "compiles every kernel it calls (about 9 s at paper scale on a 2-core EPYC), "
                       "inside the first repeat's steps; the 'numba: compiling within the steps' "
                       "row says how much")
    from analysis.core.threads import available_cpus
    if (os.cpu_count() or 1) > available_cpus():
        out.append(f"WARNING: os.cpu_count() {os.cpu_count()} > available_cpus() "
                   f"{available_cpus()}: libraries that size their pools by cpu_count "
                   "(OpenBLAS, numba) oversubscribe; set OPENBLAS_NUM_THREADS and NUMBA_NUM_THREADS "
                   f"to {available_cpus()}")
    return out
