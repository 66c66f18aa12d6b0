"""The simulated listener panel: seeded, and its planted preferences are found back."""

from __future__ import annotations

import numpy as np

from analysis.abtest.table2 import analyse
from analysis.abtest.protocol import make_answer_key
from analysis.abtest.simulate import simulate_panel

SEGS = [f"seg{k:02d}" for k in range(1, 16)]


def test_seeded_and_planted_signs_recovered():
    key = make_answer_key(40, SEGS, seed=0)
    a = simulate_panel(key, np.random.default_rng(0))
    assert a == simulate_panel(key, np.random.default_rng(0)) and len(a) == len(key)
    pref = {"original-joint_hmm": -1.0, "original-iohmm": 0.0, "joint_hmm-iohmm": 1.0}
    res = analyse(simulate_panel(key, np.random.default_rng(1), preference=pref, noise_sd=0.5,
                                 side_bias_sd=0.5), key, n_boot=1000)
    p = res["pooled"]
    assert p["original-joint_hmm"]["ci_high"] < 0 < p["joint_hmm-iohmm"]["ci_low"]
    assert p["original-iohmm"]["ci_low"] < 0 < p["original-iohmm"]["ci_high"]
