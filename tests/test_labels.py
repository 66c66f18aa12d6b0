"""analysis.core.labels (issue 9: runs_to_segments moved below stages and synthesis)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from analysis.core.errors import ParameterError
from analysis.core.labels import runs_to_segments


def test_runs_to_segments_against_a_frame_loop(rng):
    lab = np.repeat(rng.integers(0, 3, 40), rng.integers(1, 5, 40))
    segs = runs_to_segments(lab)
    rebuilt = np.concatenate([[m] * (b - a) for a, b, m in segs])
    np.testing.assert_array_equal(rebuilt, lab)
    assert all(segs[i][2] != segs[i + 1][2] for i in range(len(segs) - 1))
    # plain Python ints in tuples (the segments go to JSON and to numba-free loops)
    assert all(type(s) is tuple and all(type(v) is int for v in s) for s in segs)
    # brute force: a new segment wherever the label changes, scanning the frames
    brute, start = [], 0
    for i in range(1, lab.size + 1):
        if i == lab.size or lab[i] != lab[start]:
            brute.append((start, i, int(lab[start])))
            start = i
    assert segs == brute
    assert runs_to_segments([7]) == [(0, 1, 7)]
    assert runs_to_segments([]) == []
    with pytest.raises(ParameterError, match="1-D"):
        runs_to_segments(np.zeros((2, 2)))


def test_synthesis_reexports_the_same_function():
    from analysis.synthesis import runs_to_segments as a
    from analysis.synthesis.segments import runs_to_segments as b
    assert a is runs_to_segments and b is runs_to_segments


def test_stages_imports_nothing_from_synthesis():
    code = ("import sys, analysis.models; "
            "print(sorted(m for m in sys.modules if m.startswith('analysis.synthesis')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
