"""State paths drawn from a parallel HMM Λ (§3.1, synthesis step iv of §4).

* :func:`branch_path` — a path through one branch with an exact number of frames, the dwell times
  drawn exactly from the product of the states' geometric dwell distributions conditioned on the
  total;
* :func:`free_path` — a free-running path (branch entries from π, re-entries after each exit).

Emissions along a path come from the emission component (``emission.sample(states, rng)``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from analysis.hmm.backends.kernels import logaddexp

__all__ = ["branch_path", "free_path", "sample_branch_states"]


@njit(cache=True, nogil=True)
def sample_branch_states(la, L, u):
    """State offsets 0..N−1 (non-decreasing, each visited) of an exactly-L-frame branch path.

    ``la`` (N,) log self-loop probabilities, ``u`` (L,) uniforms on [0, 1). The backward table
    g[n, r] = log total weight of spending exactly r frames in states n..N−1 gives each frame
    the exact conditional probability of staying, ``a_n g(n, r−1) / g(n, r)``.
    """
    N = la.shape[0]
    g = np.full((N + 1, L + 1), -np.inf)
    g[N, 0] = 0.0
    for n in range(N - 1, -1, -1):
        for r in range(1, L + 1):
            g[n, r] = logaddexp(g[n + 1, r - 1], la[n] + g[n, r - 1])
    out = np.empty(L, dtype=np.int64)
    n, r = 0, L
    for t in range(L):
        out[t] = n
        if r == 1:
            break
        log_stay, log_adv = la[n] + g[n, r - 1], g[n + 1, r - 1]
        p_stay = 0.0 if log_stay == -np.inf else 1.0 / (1.0 + np.exp(log_adv - log_stay))
        if n < N - 1 and not u[t] < p_stay:
            n += 1
        r -= 1
    return out


def branch_path(selfloop, m: int, n_states: int, n_frames: int, rng: np.random.Generator) -> np.ndarray:
    """States m·N .. m·N + N − 1 (non-decreasing, each visited) of an ``n_frames``-frame path
    through branch m; ``selfloop`` (K,) the self-loop probabilities. Draws ``n_frames`` uniforms."""
    N, L = n_states, int(n_frames)
    with np.errstate(divide="ignore"):
        la = np.log(selfloop[m * N:(m + 1) * N])
    return m * N + sample_branch_states(la, L, rng.random(L))


def free_path(selfloop, entry, n_states: int, n_frames: int, rng: np.random.Generator) -> np.ndarray:
    """A free-running state path of ``n_frames`` frames: the first branch and every re-entry drawn
    from π = ``entry`` (M,), each frame stays with its state's self-loop probability."""
    N, M = n_states, len(entry)
    states = np.empty(int(n_frames), dtype=np.int64)
    k = N * int(rng.choice(M, p=entry))
    for t in range(len(states)):
        states[t] = k
        if rng.random() >= selfloop[k]:
            k = k + 1 if k % N != N - 1 else N * int(rng.choice(M, p=entry))
    return states
