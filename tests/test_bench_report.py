"""bench/_report.py: the numba compile timer and the warnings the benches print to tell a slow box apart."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import _report  # noqa: E402
from _report import CompileTimer, box_speed_ms, numba_cache_state  # noqa: E402


def test_compile_timer_counts_compilations_not_calls(tmp_path):
    timer = CompileTimer().start()
    assert timer.start() is timer  # idempotent: one listener

    @njit
    def inner(x):
        return x + 1.0

    @njit
    def outer(x):
        return inner(x) * 2.0

    assert outer(1.0) == 4.0
    assert timer.count == 1 and timer.seconds > 0  # inner compiled inside outer's compilation
    seconds = timer.seconds
    assert outer(2.0) == 6.0 and outer(3.0) == 8.0  # compiled: calls are not compilations
    assert timer.count == 1 and timer.seconds == seconds
    assert outer(1) == 4.0  # a new signature is a compilation
    assert timer.count == 2 and timer.seconds > seconds


def test_cache_state_counts_the_cached_kernels(tmp_path, monkeypatch):
    from numba.core import config

    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path / "cache"))
    assert numba_cache_state() == "writable, 0 cached kernel files"  # not made yet: its parent
    for name in ("a/k-1.py311.1.nbc", "a/k-1.py311.nbi", "b/j-9.py311.2.nbc"):
        (tmp_path / "cache" / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / "cache" / name).write_bytes(b"")
    assert numba_cache_state() == "writable, 2 cached kernel files"  # the .nbc files, not the index


def test_diagnose_warns_when_a_malloc_variable_fixes_the_mmap_threshold(monkeypatch):
    """mallopt(3): setting any of M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD or M_MMAP_MAX
    switches glibc's dynamic mmap threshold off; MALLOC_ARENA_MAX_ does not."""
    from _report import diagnose

    for name in ("MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_", "MALLOC_MMAP_THRESHOLD_",
                 "MALLOC_MMAP_MAX_", "MALLOC_ARENA_MAX"):
        monkeypatch.delenv(name, raising=False)
    quiet = [w for w in diagnose([]) if "MALLOC" in w]
    assert quiet == []
    monkeypatch.setenv("MALLOC_ARENA_MAX", "2")
    assert [w for w in diagnose([]) if "MALLOC" in w] == []
    for name in ("MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_"):
        monkeypatch.setenv(name, "65536")
        warned = [w for w in diagnose([]) if "MALLOC" in w]
        assert len(warned) == 1 and f"{name}=65536" in warned[0]
        monkeypatch.delenv(name)
    # analysis.core.memory's thresholds fix it too, but above every array's size: no warning
    for name in ("MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_"):
        monkeypatch.setenv(name, str(1 << 30))
    assert [w for w in diagnose([]) if "MALLOC" in w] == []
    monkeypatch.setenv("MALLOC_MMAP_THRESHOLD_", str(4 << 20))  # fixed below 32 MB: warned
    assert len([w for w in diagnose([]) if "MALLOC" in w]) == 1


def test_readme_section_ends_at_a_heading_outside_code_fences(tmp_path):
    """A quoted bench output inside the section may hold its own ``## `` lines: the section runs
    to the next heading outside fences, and only the first section of that name is replaced."""
    from _report import write_readme_section

    readme = tmp_path / "README.md"
    readme.write_text("# Benchmarks\n\n## A\n\nold a\n\n## Split\n\nold text\n\n```text\n"
                      "## Split\nprinted\n```\n\nmore old\n\n## B\n\nb\n\n## Split\n\nsecond\n")
    write_readme_section("Split", "## Split\n\nnew\n\n", readme)
    assert readme.read_text() == ("# Benchmarks\n\n## A\n\nold a\n\n## Split\n\nnew\n\n## B\n\nb\n\n"
                                  "## Split\n\nsecond\n")
    write_readme_section("C", "## C\n\nc\n", readme)  # absent: appended
    assert readme.read_text().endswith("## Split\n\nsecond\n\n## C\n\nc\n")
    write_readme_section("A", "## A\n\n| t |\n|---|\n| 1 |\n", readme)  # a table, one newline
    assert "## A\n\n| t |\n|---|\n| 1 |\n\n## Split\n\nnew\n\n## B" in readme.read_text()


def test_scratch_dir_is_removed_when_the_process_exits(tmp_path):
    """A bench's demo corpora (1.9 GB for a scale run) go when it ends, by an exception too."""
    import subprocess

    bench = Path(__file__).resolve().parents[1] / "bench"
    for body, rc in (("pass", 0), ("raise RuntimeError('bench failed')", 1)):
        code = (f"import sys; sys.path.insert(0, {str(bench)!r}); from _report import scratch_dir\n"
                f"d = scratch_dir('bench_test_'); (d / 'corpus.wav').write_bytes(b'x' * 1000)\n"
                f"print(d, flush=True)\n{body}\n")
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              env={"TMPDIR": str(tmp_path), "PATH": "/usr/bin:/bin"})
        assert proc.returncode == rc, proc.stderr
        made = Path(proc.stdout.strip())
        assert made.parent == tmp_path and made.name.startswith("bench_test_")
        assert not made.exists()
    assert list(tmp_path.iterdir()) == []


def test_others_cpu_is_the_boxs_busy_time_less_the_benchs_own():
    """Planted /proc/stat deltas (closed form), a bench that used more than the box counted (no
    negative others), and the kernel's own accounting: a process the bench does not count, which
    burns ~0.6 CPU s, shows up among the others."""
    import resource
    import subprocess
    import sys

    from _report import cpu_times, others_cpu

    before = [0] * 10
    after = [300, 0, 100, 500, 0, 0, 0, 0, 0, 0]  # user, nice, system, idle, ... (in ticks)
    assert others_cpu(before, after, 3.0, tick=0.01) == (
        "the box's busy CPU time 4.0 s, this bench's processes 3.0 s, others 1.0 s (25 %)")
    assert others_cpu(before, after, 9.0, tick=0.01).endswith("others 0.0 s (0 %)")
    assert others_cpu(None, after, 1.0) == "unknown (no /proc/stat)"

    def own():
        me = resource.getrusage(resource.RUSAGE_SELF)
        return me.ru_utime + me.ru_stime

    stat0, own0 = cpu_times(), own()
    burn = subprocess.run([sys.executable, "-c", "import time\nt = time.process_time()\n"
                           "while time.process_time() - t < 0.6: pass\n"
                           "print(time.process_time())"], capture_output=True, text=True, check=True)
    child_cpu = float(burn.stdout)
    line = others_cpu(stat0, cpu_times(), own() - own0)
    others_s = float(line.split("others ")[1].split(" s")[0])
    assert others_s >= 0.8 * child_cpu, (line, child_cpu)


def test_box_speed_probe_is_the_median_ms_per_iteration_of_its_fixed_fit():
    """A planted clock: the untimed first warm start, then five of 3 EM iterations taking 0.03,
    0.09, 0.06, 0.12 and 0.045 s, i.e. 10, 30, 20, 40 and 15 ms per iteration: median 20 ms.
    The fit must run exactly its 3 iterations (a converging or shorter fit gives another figure)."""
    ticks = iter([0.0, 0.5] + [t for i, d in enumerate([0.03, 0.09, 0.06, 0.12, 0.045])
                               for t in (10.0 * (i + 1), 10.0 * (i + 1) + d)])
    assert box_speed_ms(repeats=5, iters=3, clock=lambda: next(ticks)) == pytest.approx(20.0)
    assert next(ticks, None) is None  # every timed warm start read the clock twice, no more


def test_new_memory_probe_times_first_writes_then_second_writes_per_mb():
    """A planted clock: three first writes of 2 MB taking 8, 2 and 6 ms (4, 1, 3 ms per MB:
    median 3), then three second writes taking 0.2, 0.6 and 0.4 ms (median 0.2 ms per MB); the
    arrays are all held until the second writes (each first write is into new memory)."""
    from _report import new_memory_ms_per_mb

    ticks = iter([0.0, 0.008, 1.0, 1.002, 2.0, 2.006, 3.0, 3.0002, 4.0, 4.0006, 5.0, 5.0004])
    first, again = new_memory_ms_per_mb(mb=2.0, n=3, clock=lambda: next(ticks))
    assert first == pytest.approx(3.0) and again == pytest.approx(0.2)
    assert next(ticks, None) is None


def test_estep_timer_times_each_estep_of_a_fit_and_restores_the_method():
    """A warm start of 3 EM iterations makes 4 E-steps (the initial model's, one per
    iteration), each inside the fit's wall time; EM.e_step is the plain method again after the
    block, and after a fit that fails in it."""
    import time

    import numpy as np

    from analysis.core.errors import ModelError
    from analysis.hmm.em import EM
    from analysis.hmm.planted import prosody_phase
    from _report import EStepTimer

    plain = EM.e_step
    x = [prosody_phase(0).sample(500, np.random.default_rng(s))[0] for s in range(2)]
    m = prosody_phase(0)
    m.max_iter, m.tol, m.moves, m.n_jobs = 3, -np.inf, (), 1
    t0 = time.perf_counter()
    with EStepTimer() as timer:
        m.fit(x, init="given")
    wall_ms = 1e3 * (time.perf_counter() - t0)
    assert len(timer.ms) == m.n_iter_ + 1 == 4 and 0 < sum(timer.ms) < wall_ms
    assert EM.e_step is plain
    with pytest.raises(ModelError), EStepTimer():
        prosody_phase(0).fit(None, init="given")
    assert EM.e_step is plain


def test_malloc_setup_glibc_defaults_reach_the_children(monkeypatch):
    """--glibc-malloc: the opt-out goes into the environment the bench's children inherit, so
    neither they nor the kernels and workers the package starts get the thresholds."""
    from analysis.core import memory

    for k in (*memory.MALLOC_ENV, memory.OPT_OUT):  # set, then deleted: undone after the test
        monkeypatch.setenv(k, "")
        monkeypatch.delenv(k)
    line = _report.malloc_setup(glibc_defaults=True)
    assert os.environ[memory.OPT_OUT] == "0" and memory.batch_env() == {}
    assert not any(k in os.environ for k in memory.MALLOC_ENV)
    assert line.startswith("malloc: glibc's defaults")
