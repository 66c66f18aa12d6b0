"""Notebook 01b's claim, held in the default suite: the stereo tracker's error lies well below the
still-head control on the demo speaker's motion, on most speakers (tests/test_claims.py's rule:
≥ 4 of 5 seeds).

CLAIM (notebook 01b, "Error over the whole recording" and its summary: "the stereo front end is
useful where its error on every angle lies well below the still-head control's";
solutions/01b_head_tracking.md: "an order of magnitude below the control" on its run).

Size, reasoned. The notebook films the demo head with :mod:`analysis.render` at 640 × 480, which
costs 0.15–0.6 s per stereo frame (tests/test_notebook_01b.py's demo run is ``slow``). The claim
is about the tracker, so here the demo speaker's true angles — one whole smoke test story, 300
frames (10 s) — are filmed by the independent ray-cast head of tests/_stereo_scene.py at
240 × 180 (≈ 3 s of CPU per clip): the renderer is the oracle, not the thing under test, and a
tracker that only works on analysis.render's head would fail here. "Well below" is written as:
the upper end of the MAE's 95 % block-bootstrap interval (1 s blocks, 200 replicates) under half
the control's MAE, on every axis. Measured when written (seeds 0–4): the largest ratio was 0.44
(roll of seed 4, where the head barely rolls: control 0.29°).
"""

from __future__ import annotations

import numpy as np
import pytest

from analysis.corpus.manifest import load_manifest
from analysis.demo import SMOKE_DURATION_S, build_demo_corpus
from analysis.features.gesture import relative_to_reference
from analysis.features.tracking import track_head, tracking_accuracy

import _stereo_scene as scene

SEEDS = (0, 1, 2, 3, 4)
MOST = 4
WIDTH, HEIGHT = 240, 180


@pytest.fixture(scope="module")
def accuracy(tmp_path_factory):
    root = tmp_path_factory.mktemp("claims-tracking")
    cal = scene.calibration(WIDTH, HEIGHT)
    out = {}
    for seed in SEEDS:
        corpus = load_manifest(build_demo_corpus(seed=seed, duration_s=SMOKE_DURATION_S,
                                                 n_train=1, n_test=1, root=root / f"s{seed}"))
        angles = corpus.test[0].load_pose()[0]
        angles = angles - angles[0]  # the scene's neutral head is the clip's first frame
        left, right = scene.render_pair(angles, cal, WIDTH, HEIGHT)
        track = track_head(left, right, cal, ellipse=scene.head_ellipse(cal),
                           rng=np.random.default_rng(seed))
        truth = relative_to_reference(angles, track.ref_frame)
        out[seed] = tracking_accuracy(track.angles, truth, rng=np.random.default_rng(seed),
                                      n_boot=200)
    return out


def test_whole_clip_is_tracked_well_below_the_still_head_control(accuracy):
    assert all(a["control_mae"] > 0.2 for acc in accuracy.values() for a in acc.values())
    ok = {seed: all(a["mae_ci"][1] < a["control_mae"] / 2 for a in acc.values())
          for seed, acc in accuracy.items()}
    assert sum(ok.values()) >= MOST, {seed: {axis: (round(a["mae_ci"][1], 3),
                                                    round(a["control_mae"], 3))
                                             for axis, a in acc.items()}
                                      for seed, acc in accuracy.items()}
    for acc in accuracy.values():  # the interval holds its point estimate
        assert all(a["mae_ci"][0] <= a["mae"] <= a["mae_ci"][1] for a in acc.values())
