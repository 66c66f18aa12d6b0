"""analysis.core.threads.available_cpus: the least of cpu_count, affinity and cgroup quota."""

from __future__ import annotations

import os

import pytest

from analysis.core import threads
from analysis.hmm.em import thread_count


def test_cgroup_quota_files(tmp_path):
    v2 = tmp_path / "v2"
    v2.mkdir()
    (v2 / "cpu.max").write_text("150000 100000\n")
    assert threads.cgroup_cpus(v2) == pytest.approx(1.5)
    (v2 / "cpu.max").write_text("max 100000\n")
    assert threads.cgroup_cpus(v2) is None
    v1 = tmp_path / "v1"
    (v1 / "cpu").mkdir(parents=True)
    (v1 / "cpu" / "cpu.cfs_quota_us").write_text("400000\n")
    (v1 / "cpu" / "cpu.cfs_period_us").write_text("100000\n")
    assert threads.cgroup_cpus(v1) == pytest.approx(4.0)
    (v1 / "cpu" / "cpu.cfs_quota_us").write_text("-1\n")
    assert threads.cgroup_cpus(v1) is None
    assert threads.cgroup_cpus(tmp_path / "absent") is None


@pytest.mark.parametrize("count, affinity, quota, want", [
    (64, 64, 2.0, 2),      # a 2-CPU container on a 64-core host: cpu_count says 64
    (64, 4, None, 4),      # taskset / cpuset
    (8, 8, 1.5, 2),        # a fractional quota rounds up
    (2, 2, None, 2),
    (None, 1, None, 1),
])
def test_available_cpus(monkeypatch, count, affinity, quota, want):
    monkeypatch.setattr(os, "cpu_count", lambda: count)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(affinity)), raising=False)
    monkeypatch.setattr(threads, "cgroup_cpus", lambda root="/sys/fs/cgroup": quota)
    assert threads.available_cpus() == want
    monkeypatch.delenv("ANALYSIS_HMM_THREADS", raising=False)
    assert thread_count("numba", None) == want
    monkeypatch.setenv("ANALYSIS_HMM_THREADS", "3")
    assert thread_count("numba", None) == 3
