"""HMM inference with pomegranate 1.1's ``DenseHMM`` in float64 (the optional CUDA path).

Implements the backend interface of :mod:`analysis.hmm.backends` (one sequence, emissions given in
the log domain, transitions as an edge list) on pomegranate's dense recursions:

* the edge list becomes a dense K×K **log** transition matrix whose structural zeros are ``-inf``;
  duplicated edges (the same ``src → dst`` listed twice) are merged by ``logaddexp`` (one transition
  whose probability is their sum) for forward-backward, whose ξ is still reported per listed edge,
  and by ``max`` for Viterbi (parallel edges are distinct paths there);
* ``log_start`` and ``log_end`` are written into the model's ``starts`` / ``ends`` **log** tensors
  as given. pomegranate 1.1 re-normalises ``ends`` together with each transition row in
  ``from_summaries`` (its M-step) and checks ``0 ≤ ends ≤ 1`` in the constructor; we never call its
  M-step and set the tensors directly, so the end weights enter exactly as the interface defines
  them (any non-positive or positive log weight, ``-inf`` where a sequence may not end);
* emissions are fed through the ``emissions=`` argument of ``DenseHMM.forward``, ``backward`` and
  ``viterbi``; the model's distributions are inert placeholders that are never evaluated;
* everything runs in float64: :func:`float64_default` scopes ``torch.set_default_dtype`` (pomegranate
  takes its dtype from the default dtype at construction) and restores it afterwards.

pomegranate 1.1 pitfalls handled here: its float32 default; ``DenseHMM.forward_backward`` builds a
(T-1)×K×K tensor (≈0.25 GB for a 12.7k-frame sequence at K = 50, plus temporaries) — we call
``forward`` and ``backward`` and form the posteriors ourselves in time chunks, on the E listed edges
only; its ``viterbi`` returns the path but not its probability — the probability is the path's
exact score under the same parameters; a sequence with no admissible path gives NaN rows there — we
raise :class:`~analysis.core.errors.ModelError`; its forward and backward recursions exponentiate
``f − max f`` per frame, so paths more than ~745 nats below a frame's best vanish — where any finite
entry of either table sits > 700 nats below its frame's maximum, or no path survives, both passes are
redone exactly in log space (``torch.logsumexp`` per frame; issue 9: sequences cut mid-branch).
``DenseHMM.predict`` (posterior argmax, not Viterbi) is not used.

Device: ``$ANALYSIS_TORCH_DEVICE`` (default ``"cpu"``; e.g. ``"cuda"`` or ``"cuda:1"``). Asking
for a CUDA device when ``torch.cuda.is_available()`` is false raises :class:`ModelError`.
Results always come back as numpy float64 on the host.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

import numpy as np

from analysis.core.errors import ModelError

#: environment variable naming the torch device of this backend
DEVICE_ENV = "ANALYSIS_TORCH_DEVICE"

#: upper bound on (frames × edges) of one chunk of the ξ accumulation (memory ≈ 8 bytes each)
_CHUNK_ELEMENTS = 1 << 22


def _torch():
    try:
        import torch
    except ImportError as exc:  # pragma: no cover - torch is a hard dependency of pomegranate
        raise ModelError(
            "the 'pomegranate' HMM backend needs torch and pomegranate: install the project's "
            "dependencies, or use backend='numba'"
        ) from exc
    return torch


@contextlib.contextmanager
def float64_default() -> Iterator[None]:
    """Set torch's default dtype to float64 inside the block and restore the previous one after.

    pomegranate 1.1 derives every tensor's dtype from the default dtype at model construction
    (float32 unless changed), so the model must be built — and run — inside this block.
    """
    torch = _torch()
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        yield
    finally:
        torch.set_default_dtype(previous)


def torch_device():
    """The torch device named by ``$ANALYSIS_TORCH_DEVICE`` (default ``"cpu"``).

    Raises
    ------
    ModelError
        If the name is not a torch device, or names CUDA while no CUDA device is available.
    """
    torch = _torch()
    name = os.environ.get(DEVICE_ENV, "cpu").strip() or "cpu"
    try:
        device = torch.device(name)
    except (RuntimeError, ValueError) as exc:
        raise ModelError(
            f"${DEVICE_ENV}={name!r} is not a torch device: use 'cpu' or 'cuda[:index]'"
        ) from exc
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ModelError(
            f"${DEVICE_ENV}={name!r} asks for CUDA but torch.cuda.is_available() is False "
            f"(torch {torch.__version__}): unset {DEVICE_ENV} or install a CUDA build of torch"
        )
    return device


def _validate(log_b, src, dst, log_a, log_start, log_end):
    """Check and convert the interface arguments; return numpy float64 / int64 arrays."""
    log_b = np.asarray(log_b, dtype=np.float64)
    if log_b.ndim != 2 or log_b.shape[0] < 1 or log_b.shape[1] < 1:
        raise ModelError(
            f"log_b must have shape (n_frames >= 1, n_states >= 1), got {log_b.shape}"
        )
    n_states = log_b.shape[1]
    src = np.asarray(src)
    dst = np.asarray(dst)
    log_a = np.asarray(log_a, dtype=np.float64)
    if src.ndim != 1 or src.shape != dst.shape or src.shape != log_a.shape:
        raise ModelError(
            f"src, dst and log_a must be 1-D arrays of one length (the edges), got shapes "
            f"{src.shape}, {dst.shape}, {log_a.shape}"
        )
    if src.size and not (np.issubdtype(src.dtype, np.integer) and np.issubdtype(dst.dtype, np.integer)):
        raise ModelError(f"src and dst must be integer state indices, got {src.dtype} and {dst.dtype}")
    src = src.astype(np.int64)
    dst = dst.astype(np.int64)
    if src.size and (src.min() < 0 or dst.min() < 0 or src.max() >= n_states or dst.max() >= n_states):
        raise ModelError(f"edge endpoints must lie in [0, {n_states}) (log_b has {n_states} states)")
    log_start = np.asarray(log_start, dtype=np.float64)
    log_end = np.asarray(log_end, dtype=np.float64)
    for name, arr in (("log_start", log_start), ("log_end", log_end)):
        if arr.shape != (n_states,):
            raise ModelError(f"{name} must have shape ({n_states},), got {arr.shape}")
    for name, arr in (("log_b", log_b), ("log_a", log_a), ("log_start", log_start), ("log_end", log_end)):
        if np.isnan(arr).any() or np.isposinf(arr).any():
            raise ModelError(
                f"{name} contains NaN or +inf: log probabilities must be finite or -inf "
                "(check the emission parameters for degenerate covariances)"
            )
    return log_b, src, dst, log_a, log_start, log_end


def _dense_log_transitions(n_states, src, dst, log_a, merge=np.logaddexp):
    """K×K log transition matrix, -inf at structural zeros, duplicate edges combined by ``merge``.

    ``np.logaddexp`` (sum of the parallel edges' probabilities) for the forward-backward sums;
    ``np.maximum`` (the best of them) for Viterbi, where parallel edges are distinct paths.
    """
    dense = np.full((n_states, n_states), -np.inf)
    merge.at(dense, (src, dst), log_a)
    return dense


def _placeholder_distributions(n_states):
    from pomegranate.distributions import Exponential

    # never evaluated: every call passes ``emissions=``; DenseHMM only needs initialised nodes
    return [Exponential(scales=[1.0]) for _ in range(n_states)]


def _build_model(log_start, log_end, dense_log_a, device):
    """A float64 ``DenseHMM`` on ``device`` whose log parameters are exactly the given arrays.

    Must be called inside :func:`float64_default`.
    """
    torch = _torch()
    from pomegranate.hmm import DenseHMM

    n_states = log_start.shape[0]
    model = DenseHMM(_placeholder_distributions(n_states), check_data=False)
    # Set the log tensors directly: the constructor would take probabilities, check ends <= 1,
    # and pomegranate's M-step renormalises ends with each row; neither may touch our weights.
    model.edges = torch.nn.Parameter(torch.as_tensor(dense_log_a), requires_grad=False)
    model.starts = torch.nn.Parameter(torch.as_tensor(log_start), requires_grad=False)
    model.ends = torch.nn.Parameter(torch.as_tensor(log_end), requires_grad=False)
    model._initialized = True
    model = model.to(device)
    if model.dtype != torch.float64:  # pragma: no cover - guards a pomegranate behaviour change
        raise ModelError(f"pomegranate built a {model.dtype} model; the backend needs float64")
    return model


def _no_path_error(n_frames):
    return ModelError(
        f"no state path through the topology has non-zero probability for this sequence of "
        f"{n_frames} frames (check log_start/log_end, the transitions, and that the sequence is "
        "at least as long as the shortest start-to-end path)"
    )


#: pomegranate's recursions exponentiate ``f − max f`` per frame; terms this far below the frame's
#: maximum underflow (exp(−708) is float64's smallest normal number) and their paths are lost
_FLUSH = -700.0


def _flushed(m):
    """True when some finite entry of a (T, K) log table sits > 700 nats below its row's maximum."""
    torch = _torch()
    fin = torch.isfinite(m)
    top = torch.where(fin, m, torch.full_like(m, -np.inf)).max(dim=1, keepdim=True).values
    return bool((fin & (m - top < _FLUSH)).any())


def _exact_log_passes(emissions, starts, edges, ends):
    """Exact log-domain forward and backward tables (T, K) with ``torch.logsumexp`` per frame.

    The fallback of :func:`forward_backward` (issue 9) when pomegranate's shifted-exponential
    recursion may have lost paths (see ``_FLUSH``): the same O(T·K²) work, no exponentials that can
    underflow."""
    torch = _torch()
    T, K = emissions.shape
    f = torch.empty((T, K), device=emissions.device)
    b = torch.empty((T, K), device=emissions.device)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # per-frame K×K ops: intra-op threads only add overhead (30× on a loaded 2-core box)
    try:
        f[0] = starts + emissions[0]
        for t in range(1, T):
            f[t] = torch.logsumexp(f[t - 1][:, None] + edges, dim=0) + emissions[t]
        b[T - 1] = ends
        for t in range(T - 2, -1, -1):
            b[t] = torch.logsumexp(edges + (emissions[t + 1] + b[t + 1])[None, :], dim=1)
    finally:
        torch.set_num_threads(threads)
    return f, b


def forward_backward(log_b, src, dst, log_a, log_start, log_end):
    """Posterior statistics of one sequence with pomegranate's forward and backward recursions.

    Parameters
    ----------
    log_b : ndarray, shape (T, K), float64
        log P(x_t | s_t = k); ``-inf`` allowed.
    src, dst : ndarray, shape (E,), int64
        The non-zero transitions ``src[e] → dst[e]``.
    log_a : ndarray, shape (E,), float64
        Their log probabilities.
    log_start : ndarray, shape (K,)
        log P(s_1 = k), ``-inf`` where impossible.
    log_end : ndarray, shape (K,)
        Log weight of ending the sequence in state k, ``-inf`` where it may not end.

    Returns
    -------
    log_lik : float
        log Σ_paths P(path, X), start and end weights included.
    gamma : ndarray, shape (T, K), float64
        Posterior state occupancies P(s_t = k | X).
    xi : ndarray, shape (E,), float64
        Expected transition counts Σ_t P(s_t = src[e], s_{t+1} = dst[e] | X), per listed edge.

    Raises
    ------
    ModelError
        On malformed arguments, or when no path has non-zero probability.
    """
    log_b, src, dst, log_a, log_start, log_end = _validate(log_b, src, dst, log_a, log_start, log_end)
    n_frames, n_states = log_b.shape
    if n_frames > 1 and src.size == 0:
        raise _no_path_error(n_frames)
    torch = _torch()
    device = torch_device()
    with float64_default(), torch.no_grad():
        model = _build_model(log_start, log_end, _dense_log_transitions(n_states, src, dst, log_a), device)
        emissions = torch.as_tensor(log_b, device=device).unsqueeze(0)
        f = model.forward(emissions=emissions)[0]  # (T, K): log P(x_1..x_t, s_t)
        b = model.backward(emissions=emissions)[0]  # (T, K): log P(x_{t+1}..x_T, end | s_t)
        log_lik = torch.logsumexp(f[-1] + model.ends, dim=0)
        if not torch.isfinite(log_lik) or _flushed(f[:-1]) or _flushed(b[1:]):
            # pomegranate may have lost paths (e.g. a sequence cut mid-branch that must still end in
            # a last state, issue 9): redo both passes exactly in log space
            f, b = _exact_log_passes(emissions[0], model.starts, model.edges, model.ends)
            log_lik = torch.logsumexp(f[-1] + model.ends, dim=0)
        if not torch.isfinite(log_lik):
            raise _no_path_error(n_frames)
        # pomegranate's own formulas (DenseHMM.forward_backward), restricted to the listed edges
        # and chunked over time so memory stays O(chunk · E) instead of O(T · K²).
        r = f + b
        gamma = torch.exp(r - torch.logsumexp(r, dim=1, keepdim=True))
        gamma = torch.nan_to_num(gamma, nan=0.0)  # frames whose states are all unreachable: none
        xi = torch.zeros(src.size, device=device)
        if n_frames > 1 and src.size:
            src_t = torch.as_tensor(src, device=device)
            dst_t = torch.as_tensor(dst, device=device)
            edge_t = torch.as_tensor(log_a, device=device)  # per listed edge, duplicates apart
            after = b[1:] + emissions[0, 1:]  # (T-1, K): log P(x_{t+1}, x_{t+2}.., end | s_{t+1})
            step = max(1, _CHUNK_ELEMENTS // src.size)
            for lo in range(0, n_frames - 1, step):
                hi = min(n_frames - 1, lo + step)
                terms = f[lo:hi, src_t] + edge_t + after[lo:hi, dst_t] - log_lik
                xi += torch.exp(terms).sum(dim=0)
        out = (float(log_lik), gamma.cpu().numpy().astype(np.float64), xi.cpu().numpy().astype(np.float64))
    if not (np.isfinite(out[1]).all() and np.isfinite(out[2]).all()):  # pragma: no cover - defensive
        raise ModelError("pomegranate forward-backward produced non-finite posteriors")
    return out


def viterbi(log_b, src, dst, log_a, log_start, log_end):
    """Most probable state path of one sequence (eq. 4) with ``DenseHMM.viterbi(emissions=...)``.

    pomegranate returns only the path; its log probability is the exact score of that path
    (start + transitions + emissions + end) under the same parameters, i.e. the maximum that
    pomegranate's recursion selected. Ties between equally probable paths are broken by
    pomegranate's ``torch.max`` and may differ from other backends.

    Parallel edges (the same ``src → dst`` listed twice, as the §3.1 topology has for N = 1: a
    self-loop and a re-entry into the same branch) are distinct paths here, as distinct segmentations
    are in eq. 4: the best of them is taken, not their sum (which :func:`forward_backward` uses).

    Parameters
    ----------
    log_b, src, dst, log_a, log_start, log_end
        As in :func:`forward_backward`.

    Returns
    -------
    log_prob : float
        log probability of the best path, start and end weights included.
    path : ndarray, shape (T,), int64
        The best state path.

    Raises
    ------
    ModelError
        On malformed arguments, or when no path has non-zero probability.
    """
    log_b, src, dst, log_a, log_start, log_end = _validate(log_b, src, dst, log_a, log_start, log_end)
    n_frames, n_states = log_b.shape
    if n_frames > 1 and src.size == 0:
        raise _no_path_error(n_frames)
    dense = _dense_log_transitions(n_states, src, dst, log_a, merge=np.maximum)
    torch = _torch()
    device = torch_device()
    with float64_default(), torch.no_grad():
        model = _build_model(log_start, log_end, dense, device)
        emissions = torch.as_tensor(log_b, device=device).unsqueeze(0)
        path = model.viterbi(emissions=emissions)[0].cpu().numpy().astype(np.int64)
    log_prob = (
        log_start[path[0]]
        + log_b[np.arange(n_frames), path].sum()
        + dense[path[:-1], path[1:]].sum()
        + log_end[path[-1]]
    )
    if not np.isfinite(log_prob):
        raise _no_path_error(n_frames)
    return float(log_prob), path
