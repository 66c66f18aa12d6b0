"""bench/bench_estep.py --per-estep: each E-step of a warm start timed, the medians tabled."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import bench_estep  # noqa: E402


def test_per_estep_table_is_the_median_of_each_estep_over_the_rounds():
    """Planted E-step times, three rounds of three E-steps at two sizes: row i holds the
    medians of the rounds' i-th E-steps and their ratio (worked out by hand)."""
    steps = {("Λ_p", 7.0): [[10.0, 20.0, 30.0], [12.0, 18.0, 31.0], [11.0, 40.0, 29.0]],
             ("Λ_p", 14.0): [[22.0, 90.0, 60.0], [20.0, 80.0, 62.0], [24.0, 10.0, 58.0]]}
    lines = bench_estep.per_estep_tables(["Λ_p"], [7.0, 14.0], steps)
    rows = [ln for ln in lines if ln.startswith("| ") and not ln.startswith("| E-step")]
    assert rows == ["| 0 (the initial model's, `EM.start`) | 11.0 | 22.0 | 2.00 |",
                    "| 1 (the first of `EM.run`) | 20.0 | 80.0 | 4.00 |",
                    "| 2 | 30.0 | 60.0 | 2.00 |"]
    assert "126000 frames" in lines[0] and "252000 frames" in lines[0]  # 3 × 6000/min × 7, 14


def test_one_fit_per_estep_times_every_estep_and_restores_the_method(tmp_path):
    """A warm start of 4 EM iterations runs 5 E-steps (the initial model's, then one per
    iteration): 5 times, all positive; EM.e_step is the plain method again afterwards."""
    from analysis.core.errors import ModelError
    from analysis.hmm.em import EM
    from analysis.hmm.planted import prosody_phase

    plain = EM.e_step
    prosody_phase(0).save(tmp_path / "m")
    seqs = [prosody_phase(0).sample(600, np.random.default_rng(s))[0] for s in range(3)]
    times = bench_estep.one_fit_per_estep(tmp_path / "m", seqs, iters=4, threads=1)
    assert len(times) == 5 and all(t > 0 for t in times)
    assert EM.e_step is plain
    with pytest.raises(ModelError):  # a failing fit restores it too
        bench_estep.one_fit_per_estep(tmp_path / "m", None, iters=1, threads=1)
    assert EM.e_step is plain
