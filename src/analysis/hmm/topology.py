"""The parallel-HMM topology of §3.1 folded into start, end and transition weights.

Λ has a non-emitting start state s_s, a non-emitting end state s_e and, between them, M parallel
left-to-right branches λ_1..λ_M of N emitting states each. Emitting state k = m·N + n is state n of
branch m. Folding the two non-emitting states away gives an ordinary HMM over K = M·N states with

* start: P(s_1 = m·N) = π_m (a sequence starts only at a first state), zero elsewhere;
* inside a branch: state n stays with probability a_k (self-loop) and advances to n + 1 with 1 − a_k;
* the last state of branch m stays with a_k and leaves with exit_m = 1 − a_k; leaving re-enters the
  first state of branch m′ with probability exit_m · π_m′ (the single start state implies one shared
  branch-entry distribution π);
* end: a sequence may end only in a last state, with weight exit_m.

The model is parameterised by the self-loop probabilities ``selfloop`` (K,) and ``entry`` = π (M,);
every other transition is a structural zero and is simply not in the edge list.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.core.errors import ModelError

__all__ = ["ParallelTopology"]


@dataclass(frozen=True)
class ParallelTopology:
    """Edge list of a parallel HMM with ``n_branches`` (M) branches of ``n_states`` (N) states.

    Attributes
    ----------
    src, dst : ndarray, shape (E,), int64
        Edges, ordered as: K self-loops (edge k is k → k), then the K − M within-branch advances,
        then the M² re-entries (last state of m → first state of m′, row-major in (m, m′)).
    """

    n_branches: int
    n_states: int

    def __post_init__(self):
        for name in ("n_branches", "n_states"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ModelError(f"{name} must be a positive integer, got {value!r}")

    # ---- sizes and index sets -------------------------------------------------------------
    @property
    def n_total(self) -> int:
        """K = M·N emitting states."""
        return self.n_branches * self.n_states

    @property
    def first_states(self) -> np.ndarray:
        """shape (M,): m·N."""
        return np.arange(self.n_branches, dtype=np.int64) * self.n_states

    @property
    def last_states(self) -> np.ndarray:
        """shape (M,): m·N + N − 1."""
        return self.first_states + self.n_states - 1

    @property
    def is_last(self) -> np.ndarray:
        """shape (K,) bool: True for each branch's last state."""
        out = np.zeros(self.n_total, dtype=bool)
        out[self.last_states] = True
        return out

    @property
    def n_edges(self) -> int:
        M, K = self.n_branches, self.n_total
        return K + (K - M) + M * M

    @property
    def advance_slice(self) -> slice:
        K = self.n_total
        return slice(K, 2 * K - self.n_branches)

    @property
    def reentry_slice(self) -> slice:
        return slice(2 * self.n_total - self.n_branches, self.n_edges)

    @property
    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """(src, dst), each shape (E,), int64, in the order documented on the class."""
        K = self.n_total
        self_src = np.arange(K, dtype=np.int64)
        adv_src = np.flatnonzero(~self.is_last).astype(np.int64)
        re_src = np.repeat(self.last_states, self.n_branches)
        re_dst = np.tile(self.first_states, self.n_branches)
        src = np.concatenate([self_src, adv_src, re_src])
        dst = np.concatenate([self_src, adv_src + 1, re_dst])
        return src, dst

    # ---- parameters -> weights --------------------------------------------------------------
    def edge_probs(self, selfloop: np.ndarray, entry: np.ndarray):
        """Linear-domain weights of the folded model.

        Parameters
        ----------
        selfloop : ndarray, shape (K,)
            Self-loop probability a_k of every state (for last states, 1 − exit_m).
        entry : ndarray, shape (M,)
            Branch-entry distribution π (sums to 1).

        Returns
        -------
        a : ndarray, shape (E,)
        start : ndarray, shape (K,)
        end : ndarray, shape (K,)
        """
        selfloop = np.asarray(selfloop, dtype=np.float64)
        entry = np.asarray(entry, dtype=np.float64)
        if selfloop.shape != (self.n_total,) or entry.shape != (self.n_branches,):
            raise ModelError(
                f"selfloop must have shape ({self.n_total},) and entry ({self.n_branches},), "
                f"got {selfloop.shape} and {entry.shape}"
            )
        leave = 1.0 - selfloop
        exit_ = leave[self.last_states]
        a = np.concatenate([selfloop, leave[~self.is_last], (exit_[:, None] * entry[None, :]).ravel()])
        start = np.zeros(self.n_total)
        start[self.first_states] = entry
        end = np.zeros(self.n_total)
        end[self.last_states] = exit_
        return a, start, end

    def log_edge_probs(self, selfloop, entry):
        """``(log_a, log_start, log_end)`` of :meth:`edge_probs` (``-inf`` for zeros)."""
        a, start, end = self.edge_probs(selfloop, entry)
        with np.errstate(divide="ignore"):
            return np.log(a), np.log(start), np.log(end)

    def dense_transmat(self, selfloop, entry) -> np.ndarray:
        """Dense K×K transition matrix (rows sum to 1; structural zeros exactly 0)."""
        a, _, _ = self.edge_probs(selfloop, entry)
        src, dst = self.edges
        out = np.zeros((self.n_total, self.n_total))
        np.add.at(out, (src, dst), a)
        return out

    def shortest_path(self) -> int:
        """Frames needed to traverse one branch: N."""
        return self.n_states

    def path_segments(self, path) -> list[tuple[int, int, int]]:
        """Segments ``(start, stop, branch)`` (stop exclusive) of a state path, shape (T,).

        A new segment starts wherever the path re-enters a first state from a last state, so two
        consecutive passes through the same branch are two segments. Choice: with N = 1 a re-entry
        into the same branch cannot be told from a self-loop and is merged.
        """
        path = np.asarray(path, dtype=np.int64)
        if path.ndim != 1 or path.size == 0:
            raise ModelError(f"path must be a non-empty 1-D state sequence, got shape {path.shape}")
        N = self.n_states
        new = np.flatnonzero((path[1:] % N == 0) & (path[:-1] % N == N - 1) & (path[1:] != path[:-1])) + 1
        starts = np.concatenate([[0], new])
        stops = np.concatenate([new, [path.size]])
        return [(int(a), int(b), int(path[a] // N)) for a, b in zip(starts, stops)]
