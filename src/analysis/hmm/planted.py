"""Planted parallel-HMM generators of the paper's sizes: known models Λ to sample from, fit and
compare (issue 9's recovery targets; used by the tests and ``bench/bench_hmm.py``).

Two gesture generators (Λ_g: 5 branches × 10 states, 6-D) and one prosody generator (Λ_p: 5 × 5,
3-D), all with diagonal covariances:

* :func:`gesture_phase` — branch m's 6-D mean trajectory is A_m · sin(2π n / N + φ_m) (per
  dimension, random amplitudes and phases): branches differ in amplitude and phase; equal π.
* :func:`gesture_neutral` — every branch leaves from the neutral pose (its first state's mean is 0
  up to an offset of 1.7 noise σ: with an exactly shared pose, which branch a frame at that pose
  belongs to is decided by dwell times alone) and returns towards it (A_m · sin(π n / N) along a
  branch direction, plus a twist), branches drawn with unequal probabilities
  π = (0.36, 0.24, 0.18, 0.13, 0.09): the harder case of issue 9.
* :func:`prosody_phase` — as :func:`gesture_phase`, 5 × 5, 3-D.
* :func:`gesture_rest` — gestures that start and end at rest (issue 21): every branch's mean path
  is a·sin(2πf s)·sin(π s) per dimension, s = n / (N − 1), so the first and the last state of
  **every** branch sit exactly at the neutral pose 0; unequal π (0.40 … 0.08). Variants:
  :func:`gesture_rest_rare` (a rare branch, π = 0.06) and :func:`gesture_rest_dwell` (per-branch
  self-loops from short nods to long turns, ~0.35 … ~0.85, and the rare branch).

The truth is a :class:`~analysis.hmm.parallel.ParallelHMM` built with ``from_params``; :func:`draw`
samples its training and held-out sequences; :func:`branch_labels` gives a fitted model's Viterbi
branch labels beside the true ones, for a matched agreement
(:func:`analysis.evaluation.recovery.matched_agreement`).

Example
-------
>>> truth = prosody_phase(0)
>>> X, states, X_test, states_test = draw(truth, 0, lengths=(300,), held_out=100)
>>> X[0].shape, states_test.shape
((300, 3), (100,))
"""

from __future__ import annotations

import numpy as np

from analysis.core.errors import ModelError
from analysis.hmm.parallel import ParallelHMM

__all__ = ["GENERATORS", "REST_GENERATORS", "branch_labels", "draw", "gesture_neutral", "gesture_phase",
           "gesture_rest", "gesture_rest_dwell", "gesture_rest_rare", "prosody_phase"]


def _selfloops(rng, K, lo=0.55, hi=0.8):
    return rng.uniform(lo, hi, K)


def gesture_phase(seed: int, M: int = 5, N: int = 10, D: int = 6, noise: float = 0.35, **hyper) -> ParallelHMM:
    """The phase generator: M × N states, D-D sinusoidal mean trajectories, equal π.

    Parameters
    ----------
    seed : int
        Draws the amplitudes, phases, variances and self-loops (``default_rng([9, seed])``).
    M, N, D : int
        Branches, states per branch, feature dimensions.
    noise : float
        Standard deviation scale of the (diagonal) noise, in mean units.
    **hyper
        Further ``ParallelHMM`` constructor arguments of the returned truth.
    """
    rng = np.random.default_rng([9, seed])
    amp = rng.uniform(1.0, 3.0, (M, 1, D))
    phase = rng.uniform(0, 2 * np.pi, (M, 1, D))
    n = np.arange(N)[None, :, None]
    means = (amp * np.sin(2 * np.pi * n / N + phase)).reshape(M * N, D)
    var = rng.uniform(0.5, 1.5, (M * N, D)) * noise ** 2
    covars = np.stack([np.diag(v) for v in var])
    return ParallelHMM.from_params(_selfloops(rng, M * N), np.full(M, 1.0 / M), means=means, covars=covars,
                                   n_states=N, **hyper)


def gesture_neutral(seed: int, M: int = 5, N: int = 10, D: int = 6, noise: float = 0.35, **hyper) -> ParallelHMM:
    """The neutral-start generator: out-and-back branches from a (nearly) shared start pose,
    unequal π (``default_rng([10, seed])``; arguments as :func:`gesture_phase`)."""
    rng = np.random.default_rng([10, seed])
    direction = rng.normal(0, 1, (M, 1, D))
    direction /= np.linalg.norm(direction, axis=2, keepdims=True)
    amp = rng.uniform(2.0, 4.0, (M, 1, 1))
    n = np.arange(N)[None, :, None]
    bend = rng.normal(0, 0.8, (M, 1, D)) * np.sin(2 * np.pi * n / N)  # out-and-back with a twist
    start = rng.normal(0, 1, (M, 1, D))  # the start pose: neutral up to 1.7 noise σ per branch
    start *= 1.7 * noise / np.linalg.norm(start, axis=2, keepdims=True)
    means = (amp * direction * np.sin(np.pi * n / N) + bend + start).reshape(M * N, D)
    var = rng.uniform(0.5, 1.5, (M * N, D)) * noise ** 2
    covars = np.stack([np.diag(v) for v in var])
    entry = np.array([0.36, 0.24, 0.18, 0.13, 0.09])[:M]
    return ParallelHMM.from_params(_selfloops(rng, M * N), entry / entry.sum(), means=means, covars=covars,
                                   n_states=N, **hyper)


def prosody_phase(seed: int, **hyper) -> ParallelHMM:
    """The prosody generator: :func:`gesture_phase` with 5 × 5 states, 3-D, noise 0.3."""
    return gesture_phase(seed, M=5, N=5, D=3, noise=0.3, **hyper)


_REST_ENTRY = (0.40, 0.25, 0.15, 0.12, 0.08)
_RARE_ENTRY = (0.40, 0.24, 0.18, 0.12, 0.06)
_REST_FREQS = (0.5, 1.0, 1.5, 2.0)  # f: 0.5 = out and back, 1 = one swing each way, 2 = two swings


def gesture_rest(seed: int, M: int = 5, N: int = 10, D: int = 6, noise: float = 0.35, entry=_REST_ENTRY,
                 selfloop=None, **hyper) -> ParallelHMM:
    """Gestures that leave from rest and come back to it (issue 21; ``default_rng([21, seed])``).

    Branch m's mean path in dimension d is a_md · sin(2π f_md s) · sin(π s) at s = n / (N − 1),
    n = 0..N − 1: zero at both ends, so every branch's first and last state have the same mean,
    the neutral pose 0 (which branch a frame at rest belongs to is then decided by the dwell times
    and π alone). Amplitudes a_md ~ ±U(1.5, 3.5) (random sign), frequencies f_md drawn from
    {0.5, 1, 1.5, 2} (out and back, one swing each way, ... two swings: a nod, a shake); the
    first dimension of every branch has f = 1 or 2 so that no branch is a pure out-and-back.
    Diagonal noise, variances U(0.5, 1.5) · noise², per state.

    Parameters
    ----------
    seed : int
        Draws amplitudes, frequencies, variances and self-loops.
    M, N, D, noise
        As :func:`gesture_phase`.
    entry : sequence of float
        π (normalised; its first M values). Default (0.40, 0.25, 0.15, 0.12, 0.08).
    selfloop : None or sequence of (lo, hi)
        Per-branch ranges of the states' self-loops (U(lo, hi) per state); None: U(0.55, 0.8) for
        every state (as the other generators).
    **hyper
        Further ``ParallelHMM`` constructor arguments of the returned truth.
    """
    rng = np.random.default_rng([21, seed])
    amp = rng.uniform(1.5, 3.5, (M, 1, D)) * rng.choice([-1.0, 1.0], (M, 1, D))
    freq = rng.choice(_REST_FREQS, (M, 1, D))
    freq[:, :, 0] = rng.choice([1.0, 2.0], (M, 1))
    s = (np.arange(N) / (N - 1))[None, :, None]
    means = (amp * np.sin(2 * np.pi * freq * s) * np.sin(np.pi * s)).reshape(M * N, D)
    means[np.abs(means) < 1e-12] = 0.0  # the ends exactly at rest
    var = rng.uniform(0.5, 1.5, (M * N, D)) * noise ** 2
    covars = np.stack([np.diag(v) for v in var])
    if selfloop is None:
        loops = _selfloops(rng, M * N)
    else:
        if len(selfloop) < M:
            raise ModelError(f"gesture_rest: selfloop needs {M} (lo, hi) ranges, got {len(selfloop)}")
        loops = np.concatenate([rng.uniform(lo, hi, N) for lo, hi in list(selfloop)[:M]])
    pi = np.asarray(entry, dtype=float)[:M]
    return ParallelHMM.from_params(loops, pi / pi.sum(), means=means, covars=covars, n_states=N, **hyper)


def gesture_rest_rare(seed: int, **kw) -> ParallelHMM:
    """:func:`gesture_rest` with a rare branch: π = (0.40, 0.24, 0.18, 0.12, 0.06)."""
    kw.setdefault("entry", _RARE_ENTRY)
    return gesture_rest(seed, **kw)


def gesture_rest_dwell(seed: int, **kw) -> ParallelHMM:
    """:func:`gesture_rest` with per-branch dwell times from short to long and the rare branch:
    self-loops U(0.30, 0.40), U(0.45, 0.55), U(0.60, 0.70), U(0.70, 0.80), U(0.80, 0.88) for
    branches 0..4 (mean dwell 1.5 … 6 frames per state; the rare branch, π = 0.06, is the slowest,
    a long turn)."""
    kw.setdefault("entry", _RARE_ENTRY)
    kw.setdefault("selfloop", ((0.30, 0.40), (0.45, 0.55), (0.60, 0.70), (0.70, 0.80), (0.80, 0.88)))
    return gesture_rest(seed, **kw)


#: the rest-to-rest family of issue 21
REST_GENERATORS = {"gesture_rest": gesture_rest, "gesture_rest_rare": gesture_rest_rare,
                   "gesture_rest_dwell": gesture_rest_dwell}
#: name -> generator, as ``bench/bench_hmm.py --recovery`` runs them
GENERATORS = {"gesture_phase": gesture_phase, "gesture_neutral": gesture_neutral, "prosody_phase": prosody_phase,
              **REST_GENERATORS}


def draw(truth: ParallelHMM, seed: int, lengths=(7000, 7000, 7000), held_out: int = 7000):
    """Training sequences, their true states, and one held-out sequence with its states.

    Returns
    -------
    X : list of ndarray, shape (T_i, D)
    states : list of ndarray, shape (T_i,), int64
    X_test : ndarray, shape (held_out, D)
    states_test : ndarray, shape (held_out,), int64
    """
    rng = np.random.default_rng([11, seed])
    train = [truth.sample(n, rng) for n in lengths]
    test = truth.sample(held_out, rng)
    return [x for x, _ in train], [s for _, s in train], test[0], test[1]


def branch_labels(model: ParallelHMM, X, states):
    """``(true, predicted)`` branch labels of every frame, each shape (Σ T_i,), int64: the true
    states' branches and the fitted ``model``'s Viterbi branch labels (eq. 6) of ``X`` (one
    sequence or a list, with its true ``states``), for a matched agreement."""
    seqs = X if isinstance(X, list) else [X]
    sts = states if isinstance(states, list) else [states]
    pred = np.concatenate([model.branch_labels(x) for x in seqs])
    true = np.concatenate(sts) // model.n_states
    return true, pred
