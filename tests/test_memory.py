"""analysis.core.memory: glibc keeps freed arrays in the process (issue 23).

The oracle is the kernel's own accounting: a process's resident size (``/proc/self/statm``)
after it frees a 256 MB array. glibc's defaults hand such an array back at once (``munmap``),
so the resident size falls back; with the thresholds raised it stays. Each case runs in a fresh
interpreter, since glibc's thresholds are the process's for good.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import textwrap

import pytest

from analysis.core import memory

GLIBC = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"
needs_glibc = pytest.mark.skipif(not GLIBC, reason="glibc's malloc only")

#: a fresh process: optionally keep_freed_memory(), then the resident MB kept after a 256 MB
#: array is written and freed, the environment it leaves, and the same figure in a process it
#: starts (which sees only the environment)
_PROBE = textwrap.dedent("""
    import json, os, subprocess, sys
    import numpy as np

    def kept_mb():
        page = os.sysconf("SC_PAGE_SIZE")
        rss = lambda: int(open("/proc/self/statm").read().split()[1]) * page / 2**20
        before = rss()
        a = np.ones(256 * 2**20 // 8)
        del a
        return rss() - before

    if sys.argv[1] == "child":
        print(json.dumps(kept_mb()))
        raise SystemExit
    if sys.argv[1] == "keep":
        from analysis.core.memory import keep_freed_memory
        took = keep_freed_memory()
    else:
        took = None
    mb = kept_mb()
    child = subprocess.run([sys.executable, "-c", sys.argv[2], "child"],  # this script again
                           capture_output=True, text=True, check=True)
    env = {k: os.environ.get(k) for k in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")}
    print(json.dumps({"took": took, "kept_mb": mb, "child_kept_mb": json.loads(child.stdout),
                      "env": env}))
""")


def _probe(mode: str, env_extra: dict | None = None) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in (*memory.MALLOC_ENV, memory.OPT_OUT)}
    env.update(env_extra or {})
    proc = subprocess.run([sys.executable, "-c", _PROBE, mode, _PROBE],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@needs_glibc
def test_defaults_give_a_freed_array_back_and_keep_freed_memory_holds_it():
    plain = _probe("plain")
    assert plain["kept_mb"] < 32, plain  # glibc's default: the 256 MB went back at free
    assert plain["child_kept_mb"] < 32, plain
    assert plain["env"] == {"MALLOC_MMAP_THRESHOLD_": None, "MALLOC_TRIM_THRESHOLD_": None}

    kept = _probe("keep")
    assert kept["took"] is True
    assert kept["kept_mb"] > 200, kept  # held for the next array
    # a process it starts reads the thresholds from the environment at its start
    assert kept["env"] == {k: str(memory.KEEP_BYTES) for k in memory.MALLOC_ENV}
    assert kept["child_kept_mb"] > 200, kept


@needs_glibc
def test_a_threshold_the_user_set_is_left_alone():
    small = str(64 * 2**10)  # the user's own: arrays of 64 kB and up mmapped, trimmed at 64 kB
    out = _probe("keep", {k: small for k in memory.MALLOC_ENV})
    assert out["env"] == {k: small for k in memory.MALLOC_ENV}
    assert out["kept_mb"] < 32, out  # glibc applied the user's thresholds, not ours
    assert out["child_kept_mb"] < 32, out


def _clear(monkeypatch):
    """The variables unset for the test, and put back as they were after it (a bare delenv of
    an unset variable would not undo what the code under test sets)."""
    for k in (*memory.MALLOC_ENV, memory.OPT_OUT):
        monkeypatch.setenv(k, "")
        monkeypatch.delenv(k)


def test_off_glibc_it_does_nothing(monkeypatch):
    monkeypatch.setattr(memory.platform, "libc_ver", lambda: ("musl", "1.2"))
    _clear(monkeypatch)
    assert memory.keep_freed_memory() is False
    assert not any(k in os.environ for k in memory.MALLOC_ENV)


@pytest.mark.parametrize("bad", [0, -1, 2 ** 31, 1.5e9, "1G", True])
def test_a_limit_mallopt_cannot_take_is_refused(bad):
    with pytest.raises(ValueError, match="limit_bytes"):
        memory.keep_freed_memory(bad)


@needs_glibc
def test_the_opt_out_leaves_glibc_alone():
    out = _probe("keep", {memory.OPT_OUT: "0"})
    assert out["took"] is False
    assert out["env"] == {"MALLOC_MMAP_THRESHOLD_": None, "MALLOC_TRIM_THRESHOLD_": None}
    assert out["kept_mb"] < 32 and out["child_kept_mb"] < 32, out


@needs_glibc
def test_batch_env_passes_on_what_the_user_set(monkeypatch):
    _clear(monkeypatch)
    assert memory.batch_env(1 << 28) == {k: str(1 << 28) for k in memory.MALLOC_ENV}
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "4096")  # the user's, passed on as it is
    assert memory.batch_env() == {"MALLOC_MMAP_THRESHOLD_": str(memory.KEEP_BYTES),
                                  "MALLOC_TRIM_THRESHOLD_": "4096"}
    monkeypatch.setenv(memory.OPT_OUT, "0")
    assert memory.batch_env() == {}
