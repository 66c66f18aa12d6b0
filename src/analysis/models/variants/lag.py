"""``joint_hmm_lag``: Γ_gp on the prosody labels delayed by the lag of strongest label coupling."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from analysis.core.errors import ParameterError
from analysis.core.labels import label_stream, mutual_information_from_counts
from analysis.hmm.parallel import ParallelHMM

#: Lags searched by default, frames at 30 fps (−1 s .. +1 s, the coupling issue's range).
DEFAULT_MAX_LAG = 30
#: Positions of a frame inside its prosody segment (:func:`positional_symbols`).
N_POSITIONS = 3


# ------------------------------------------------------------------------------- label coupling


def label_lag_profile(gesture_labels: Sequence[np.ndarray], prosody_labels: Sequence[np.ndarray],
                      n_gesture: int, n_prosody: int, max_lag: int = DEFAULT_MAX_LAG
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Pooled plug-in MI between ℓ^g_t and ℓ^p_{t−lag} for lag = −max_lag..max_lag.

    A small stand-in for :func:`analysis.evaluation.coupling.lag_profile` (issue 8) with the same
    sign convention (positive lag: gestures follow prosody). Frames whose partner falls outside
    the recording are dropped (no edge replication, which would inflate MI at long lags).

    How (session 23): each lag's joint counts are the ``np.bincount`` of the pair codes
    ``ℓ^g · K_p + ℓ^p`` of the overlapping frames, summed over the recordings, and the MI of
    all lags is one call of :func:`~analysis.core.labels.mutual_information_from_counts`. Before,
    every lag concatenated the recordings' overlaps and counted them with ``np.add.at``: 0.50 s
    for 3 recordings of 28 minutes, 0.10 s at 7 minutes (2.65× from 7 to 14 minutes). The
    tables are K_g × K_p with K = max(``n_*``, largest label + 1) over all recordings (before,
    over one lag's frames: the same MI, zero rows add nothing).

    Returns
    -------
    lags : ndarray of int, shape (2·max_lag + 1,)
    mi : ndarray, shape (2·max_lag + 1,), nats
    """
    if not isinstance(max_lag, (int, np.integer)) or max_lag < 0:
        raise ParameterError(f"max_lag={max_lag!r} must be a non-negative integer (frames)")
    lags = np.arange(-int(max_lag), int(max_lag) + 1)
    pairs = []
    for i, (g, p) in enumerate(zip(gesture_labels, prosody_labels)):
        g, p = np.asarray(g), np.asarray(p)
        if g.shape != p.shape:
            raise ParameterError(f"gesture and prosody labels differ in length ({g.size} vs "
                                 f"{p.size}): bring prosody labels to the gesture rate first")
        if g.size:  # an empty recording has no frame at any lag
            pairs.append((label_stream(g, f"gesture labels of recording {i}"),
                          label_stream(p, f"prosody labels of recording {i}")))
    if not any(g.size > max_lag for g, _ in pairs):  # the longest lags would have no frame
        raise ParameterError(f"max_lag={max_lag} is longer than every recording")
    n_g = max([int(n_gesture)] + [int(g.max()) + 1 for g, _ in pairs])
    n_p = max([int(n_prosody)] + [int(p.max()) + 1 for _, p in pairs])
    codes = [(g * n_p, p) for g, p in pairs]
    counts = np.zeros((lags.size, n_g * n_p), dtype=np.int64)
    for i, L in enumerate(lags.tolist()):
        for gc, p in codes:
            T = gc.size
            if abs(L) >= T:
                continue
            pair = gc[L:] + p[:T - L] if L >= 0 else gc[:T + L] + p[-L:]
            counts[i] += np.bincount(pair, minlength=n_g * n_p)
    return lags, mutual_information_from_counts(counts.reshape(lags.size, n_g, n_p))


def positional_symbols(prosody_labels, n_positions: int = N_POSITIONS) -> np.ndarray:
    """ℓ^p with each frame's position inside its prosody run: symbol ``n_positions·ℓ^p + pos``.

    ``pos`` = 0 (start), 1 (middle), 2 (end): the run of length L is cut into thirds at
    ``floor(3·i/L)`` for frame i of the run (a 1- or 2-frame run has only start / start+end
    positions' worth of frames). Alphabet size ``n_positions · n_prosody``.

    >>> positional_symbols(np.array([1, 1, 1, 0, 0, 0, 0, 0, 0])).tolist()
    [3, 4, 5, 0, 0, 1, 1, 2, 2]
    """
    lab = np.asarray(prosody_labels, dtype=np.int64)
    if lab.ndim != 1 or lab.size == 0:
        raise ParameterError(f"prosody labels must be a non-empty 1-D stream, got {lab.shape}")
    starts = np.concatenate([[0], np.flatnonzero(lab[1:] != lab[:-1]) + 1])
    lengths = np.diff(np.concatenate([starts, [lab.size]]))
    run_start = np.repeat(starts, lengths)
    run_len = np.repeat(lengths, lengths)
    pos = (n_positions * (np.arange(lab.size) - run_start)) // run_len
    return n_positions * lab + pos



def check_gamma_gp(gamma_gp, n_gesture: int, n_prosody: int) -> None:
    """ParameterError unless ``gamma_gp`` is a fitted two-stream categorical Γ_gp of these
    alphabets."""
    ok = (isinstance(gamma_gp, ParallelHMM) and gamma_gp.emission == "categorical"
          and getattr(gamma_gp, "_fitted", False))
    widths = [b.shape[1] for b in gamma_gp.emissionprob_] if ok else None
    if not ok or widths != [n_gesture, n_prosody]:
        raise ParameterError(
            f"train_step3(gamma_gp=...): expected the fitted Γ_gp of these training labels "
            f"(categorical, symbol tables of widths [{n_gesture}, {n_prosody}]), got "
            f"{type(gamma_gp).__name__} with widths {widths}: pass the bundle's gamma_gp "
            "(analysis.models.train_joint_model on the same labels) or gamma_gp=None")


def _prosody_table_from_gesture_paths(gamma_gp: ParallelHMM, lagged_streams, n_symbols: int
                                      ) -> np.ndarray:
    """A starting prosody table for Γ_gp_lag, shape (K, n_symbols): the lagged ℓ^p's symbol
    frequencies in each Γ_gp state, the states read off Γ_gp's Viterbi paths of the gesture
    column alone (which the lag leaves unchanged), plus Γ_gp's pseudocount."""
    counts = np.full((gamma_gp.n_total, n_symbols), float(gamma_gp.pseudocount))
    for X in lagged_streams:
        _, path = gamma_gp.decode(X[:, :1], streams=[0])
        np.add.at(counts, (path, X[:, 1]), 1.0)
    return counts / counts.sum(axis=1, keepdims=True)


def warm_start_gamma_gp_lag(gamma_gp: ParallelHMM, lagged_streams: Sequence[np.ndarray], *,
                            lag: int, max_iter: int = 100, tol: float = 1e-4,
                            random_state=0) -> tuple[ParallelHMM, str]:
    """Γ_gp_lag warm-started from the trained Γ_gp (no positional symbols): ``(model, how)``.

    ``how`` is ``"reused"`` when ``lag == 0`` — the lagged stream is then the very stream Γ_gp
    was trained on, so Γ_gp_lag *is* ``gamma_gp`` (the same object, no refit) — and ``"warm"``
    otherwise: Γ_gp's parameters copied (:meth:`ParallelHMM.from_params`), then one EM run on the
    lagged streams (``fit(lagged_streams, init="given")``, which keeps the given alphabets and
    checks the column count; no restarts, no merge-split moves). Its EM settings are
    ``max_iter`` / ``tol`` / ``random_state`` (the last only re-seeds dead states); what defines
    the model (stream weights, pseudocount, end rule, backend) is Γ_gp's.

    Why a warm start is legitimate: the lagged training stream is the same two label streams with
    ℓ^p delayed by a few frames (≤ ``DEFAULT_MAX_LAG``, 1 s): the gesture column, its segments and
    the prosody runs' lengths are unchanged, only the prosody runs move against the gestures, so
    the lagged data's optimum lies near Γ_gp and EM from Γ_gp climbs to it (EM never lowers the
    likelihood — up to the pseudocount's smoothing — so it ends at least near Γ_gp's own
    likelihood of the lagged data). What moves is the prosody-given-state table; so EM starts
    twice and the higher final log-likelihood is kept:
    (a) Γ_gp's tables as they are, (b) Γ_gp's prosody table re-estimated on the lagged stream with
    the states of Γ_gp's Viterbi paths of the gesture column alone (which the lag does not change;
    :func:`_prosody_table_from_gesture_paths`). Choice: both, measured on the demo speaker with a
    planted 6-frame lag (3 × 30 s train, EM ≤ 100 iterations, seeds 0, 1): either one alone ended
    up to 0.043 nats/frame below the other; two EM runs cost little next to the restarts.
    What the warm start gives up is the restarts' and moves' search for a distant optimum:
    final log-likelihood warm − from scratch, nats/frame, on 3 × 30 s seeds 0, 1, 2: −0.020,
    +0.028, +0.044; at paper scale (3 × 7 min, seed 0): +0.054 (see :func:`train_step3`).
    """
    if lag == 0:
        return gamma_gp, "reused"
    streams = [np.asarray(X, dtype=np.int64) for X in lagged_streams]
    copied = [np.array(b, dtype=np.float64) for b in gamma_gp.emissionprob_]
    starts = (copied, [copied[0], _prosody_table_from_gesture_paths(gamma_gp, streams,
                                                                    copied[1].shape[1])])
    best = None
    for tables in starts:
        model = ParallelHMM.from_params(
            gamma_gp.selfloop_, gamma_gp.branch_entry_, emissionprob=tables,
            n_states=gamma_gp.n_states, n_symbols=[t.shape[1] for t in tables],
            stream_weights=gamma_gp.stream_weights, pseudocount=gamma_gp.pseudocount,
            backend=gamma_gp.backend, end=gamma_gp.end, n_jobs=gamma_gp.n_jobs, n_init=1,
            max_iter=max_iter, tol=tol, random_state=random_state).fit(streams, init="given")
        if best is None or model.monitor_[-1] > best.monitor_[-1]:
            best = model
    return best, "warm"


