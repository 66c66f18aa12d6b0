"""Inference backends for HMMs over a sparse transition structure.

Every backend implements the same two functions on **one** sequence, with emissions already
evaluated in the log domain, so that models (:mod:`analysis.hmm.parallel`) own the parameters and
the M-step while backends own the recursions:

``forward_backward(log_b, src, dst, log_a, log_start, log_end) -> (log_lik, gamma, xi)``
    log_b : ndarray, shape (T, K), float64 — log P(x_t | state k)
    src, dst : ndarray, shape (E,), int64 — the non-zero transitions src[e] → dst[e]
    log_a : ndarray, shape (E,), float64 — their log probabilities
    log_start : ndarray, shape (K,) — log P(s_1 = k) (``-inf`` where impossible)
    log_end : ndarray, shape (K,) — log weight of ending the sequence in state k
        (``-inf`` where a sequence may not end; the parallel HMM's exit probability of each
        branch's last state, §3.1)
    returns
        log_lik : float — log Σ_paths P(path, X) including start and end weights
        gamma : ndarray, shape (T, K) — posterior state occupancies
        xi : ndarray, shape (E,) — expected transition counts Σ_t P(s_t=src[e], s_{t+1}=dst[e] | X)

``viterbi(log_b, src, dst, log_a, log_start, log_end) -> (log_prob, path)``
    log_prob : float — log probability of the best path (start, transitions, emissions, end)
    path : ndarray, shape (T,), int64 — the best state path (eq. 4 of the paper)

Both raise :class:`analysis.core.errors.ModelError` when no path has non-zero probability.

Backends are looked up by name with :func:`get_backend`; ``"numba"`` is the default CPU backend
(cost O(T·E)), ``"pomegranate"`` wraps pomegranate's ``DenseHMM`` in float64 (O(T·K²), optional CUDA).
"""

from __future__ import annotations

import importlib
from types import ModuleType

from analysis.core.errors import ModelError

#: name -> module path implementing ``forward_backward`` and ``viterbi``
_BACKENDS = {
    "numba": "analysis.hmm.backends.numba_backend",
    "pomegranate": "analysis.hmm.backends.pomegranate_backend",
}

DEFAULT_BACKEND = "numba"


def available_backends() -> tuple[str, ...]:
    return tuple(_BACKENDS)


def get_backend(name: str | None = None) -> ModuleType:
    """The backend module called ``name`` (default ``"numba"``)."""
    name = DEFAULT_BACKEND if name is None else name
    if name not in _BACKENDS:
        raise ModelError(f"unknown HMM backend {name!r}: choose one of {sorted(_BACKENDS)}")
    return importlib.import_module(_BACKENDS[name])
