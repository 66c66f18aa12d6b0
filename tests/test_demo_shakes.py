"""The demo speaker's shakes swing in synthesis as the planted ones do (issue 21).

The demo's planted shake is yaw A·sin(4πu)·sin(π u) over the gesture (two cycles: three sign
changes). Λ_g fits it as two or three passes of a one-swing branch; step iv used to generate a
run of that branch's label as one pass stretched over the run, i.e. one swing and then yaw held
in the branch's slowest states (``make demo``: about −7° for 1–3 s). The oracle is the planted
pattern itself: the sign changes of the planted yaw over each planted shake of the test
recording. Counted on step iv's trajectory (before the step-v smoothing, which flattens the
lobes of the short shakes, planted or synthesised alike), with a ±1° hysteresis."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.core.labels import runs_to_segments
from analysis.demo.build import generate_recording
from analysis.demo.patterns import GESTURE_PATTERNS
from analysis.features.gesture import gesture_features
from analysis.hmm.parallel import ParallelHMM
from analysis.hmm.sampling import run_path, sample_run_states
from analysis.synthesis.generate import generate_angles

SHAKE = GESTURE_PATTERNS.index("shake")


def sign_changes(y, threshold=1.0) -> int:
    """Sign changes of ``y`` counted between excursions beyond ±threshold (hysteresis)."""
    side, n = 0, 0
    for v in y:
        c = 1 if v > threshold else (-1 if v < -threshold else 0)
        if c and side and c != side:
            n += 1
        if c:
            side = c
    return n


def test_sign_changes_counter():
    u = np.linspace(0, 1, 60)
    assert sign_changes(11 * np.sin(4 * np.pi * u) * np.sin(np.pi * u)) == 3
    assert sign_changes(np.r_[np.zeros(5), np.full(5, 3.0), np.full(5, 0.5), np.full(5, -3.0)]) == 1
    assert sign_changes(np.full(20, -7.0)) == 0


def test_run_path_matches_brute_force():
    """The run sampler against the enumerated path distribution (N = 3, L = 7): every path of
    k ≥ 1 complete passes, weight π^(k−1) Π a^(d−1)(1 − a) (the oracle)."""
    N, L, pi = 3, 7, 0.4
    a = np.array([0.3, 0.6, 0.5])
    weights = {}

    def walk(seq):
        if len(seq) == L:
            if seq[-1] == N - 1:
                w = 1 - a[N - 1]
                for x, y in zip(seq[:-1], seq[1:]):
                    w *= a[x] if x == y else (1 - a[x]) * (pi if x == N - 1 else 1.0)
                weights[tuple(seq)] = w
            return
        walk(seq + [seq[-1]])
        walk(seq + [(seq[-1] + 1) % N])

    walk([0])
    total = sum(weights.values())
    rng = np.random.default_rng(0)
    n = 40000
    counts: dict = {}
    for _ in range(n):
        p = tuple(sample_run_states(np.log(a), np.log1p(-a), np.log(pi), L, rng.random(L)))
        counts[p] = counts.get(p, 0) + 1
    assert set(counts) <= set(weights)
    for p, w in weights.items():
        prob = w / total
        assert abs(counts.get(p, 0) / n - prob) < 4.5 * np.sqrt(prob * (1 - prob) / n) + 1e-4, p
    # no re-entry: one pass, each state visited in order
    one = sample_run_states(np.log(a), np.log1p(-a), -np.inf, L, rng.random(L))
    assert one[0] == 0 and one[-1] == N - 1 and (np.diff(one) >= 0).all()
    sel = np.tile(a, 2)
    path = run_path(sel, np.array([0.5, 0.5]), 1, N, L, rng)
    assert path.min() >= N and path.max() < 2 * N


@pytest.fixture(scope="module")
def demo_shakes():
    """Λ_g (the default fit) on the demo speaker's 3 training recordings (seed 0, 60 s each), and
    the test recording's angles, its Λ_g labels and its planted shakes."""
    recs = [generate_recording(60.0, np.random.default_rng([0, i])) for i in range(4)]
    lam = ParallelHMM(5, 10, max_iter=50, random_state=0).fit(
        [gesture_features(r["angles"]) for r in recs[:3]], fps=30.0)
    test = recs[3]
    shakes = [(a, b) for a, b, g in runs_to_segments(test["gesture"]) if g == SHAKE]
    return lam, test, lam.branch_labels(gesture_features(test["angles"])), shakes


def test_synthesised_shakes_swing_like_the_planted_ones(demo_shakes):
    """Over the test recording's planted shakes, step iv from Λ_g's labels (10 draws): the most
    common number of yaw sign changes per synthesised shake and its median are the planted
    pattern's (3, the oracle from the planted yaw), and under 15 % of the synthesised shakes are
    a single swing (one pass stretched over the run gave one swing in 94–100 %)."""
    lam, test, labels, shakes = demo_shakes
    assert len(shakes) >= 8
    planted = [sign_changes(test["angles"][a:b, 1]) for a, b in shakes]
    assert np.median(planted) == 3
    synth = []
    for rep in range(10):
        raw, _ = generate_angles(lam, labels, np.random.default_rng([21, rep]))
        synth += [sign_changes(raw[a:b, 1]) for a, b in shakes]
    counts = np.bincount(synth, minlength=6)
    assert counts.argmax() == int(np.median(planted)), counts
    assert np.median(synth) == np.median(planted), counts
    assert counts[:2].sum() < 0.15 * len(synth), counts
