"""Parallel HMMs of §3: Stage-I pattern models Λ_g, Λ_p (Gaussian) and the Stage-II joint model Γ_gp
(categorical, multi-stream).

One class, :class:`ParallelHMM`, covers both stages: M left-to-right branches of N emitting states
between a non-emitting start and end state (§3.1), folded exactly into start/end/transition weights by
:class:`analysis.hmm.topology.ParallelTopology`. Parameters are the per-state self-loop probabilities
and one shared branch-entry distribution π; every other transition is a structural zero and stays
exactly zero through EM. Inference (forward–backward, Viterbi) is delegated to a backend
(:mod:`analysis.hmm.backends`); the emission family is a component of :mod:`analysis.hmm.emissions`
(densities, emission M-step, sampling, arrays); this module owns the topology's EM: restarts and
initialisation, the transition M-step, split-and-merge moves, sampling paths and persistence.

Issue 9 in short: a sequence may end in any state (``end="censored"``, the default; a recording is
cut wherever the speaker happened to be); restarts draw everything from their own seeds and are
recorded in ``restarts_``; every restart runs to the end and split-and-merge moves follow
(``moves_``); ``fit(X, init="given")`` is the public warm start.
"""

from __future__ import annotations

import contextlib
import json
import os
import warnings
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

import numpy as np
from numba import njit
from scipy.cluster.vq import kmeans2

from analysis.core.errors import ModelError
from analysis.core.threads import blas_one_thread as _blas_one_thread
from analysis.hmm.backends import get_backend
from analysis.hmm.emissions import make_emission
from analysis.hmm.backends.numba_backend import ScratchOverwritten
from analysis.hmm.topology import ParallelTopology

__all__ = ["ParallelHMM"]

FORMAT_VERSION = 2  # 2: hyper-parameter ``end``; a version-1 file implies end="final"
_LOADABLE_VERSIONS = (1, 2)
_END_RULES = ("censored", "final")
_MIN_INIT_STAY = 0.2  # floor of the initial self-loops (see _init_params)
_MOVE_ROUNDS = 6  # rounds of split-and-merge moves after convergence (each stops at the first winner)
_DEAD = 1e-3  # a state whose expected occupancy falls below this many frames is re-initialised
_KMEANS_TRIES = 10  # k-means++ runs per initialisation (the lowest within-cluster SSE is kept)
_INIT_METHODS = ("alternate", "chains", "chunks")
_CHAIN_KMEANS_TRIES = 1  # k-means++ runs of the frame clustering of the chain start
_CHAIN_ITERS = 4  # EM iterations of the sparse ergodic K-state HMM of the chain start
_CHAIN_SUCCESSORS = 2  # successors per state of that ergodic HMM, in multiples of M
_CHAIN_MIN_FRAMES_PER_STATE = 100  # below this, "alternate" starts every restart from chunks
_CHAIN_MAX_FRAMES = 25000  # frames the chain start looks at (see _chain_window)


@njit(cache=True, nogil=True)
def _logaddexp(a, b):
    if a == -np.inf:
        return b
    if b == -np.inf:
        return a
    hi = max(a, b)
    return hi + np.log1p(np.exp(min(a, b) - hi))


@njit(cache=True, nogil=True)
def _sample_branch_states(la, L, u):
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
            g[n, r] = _logaddexp(g[n + 1, r - 1], la[n] + g[n, r - 1])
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


def _chain_paths(flow, max_len):
    """Greedy path cover of a transition-flow matrix (``flow[i, j]``, i ≠ j, ≥ 0): links taken
    strongest first by ``flow_ij / √(out_i · in_j)``, each node at most one successor and one
    predecessor, no cycles, no path longer than ``max_len``. Returns the paths (lists of nodes,
    in order), every node in exactly one."""
    K = len(flow)
    out, inn = flow.sum(1), flow.sum(0)
    score = flow / np.sqrt(np.maximum(out[:, None] * inn[None, :], 1e-300))
    np.fill_diagonal(score, 0.0)
    succ, pred = np.full(K, -1), np.full(K, -1)
    size = np.ones(K, dtype=np.int64)  # path length, valid at a path's head
    head = np.arange(K)  # head of each node's path
    for idx in np.argsort(-score, axis=None, kind="stable"):
        i, j = divmod(int(idx), K)
        if score[i, j] <= 0:
            break
        if succ[i] >= 0 or pred[j] >= 0 or head[i] == j or size[head[i]] + size[j] > max_len:
            continue
        succ[i], pred[j] = j, i
        h = head[i]
        size[h] += size[j]
        k = j
        while k >= 0:
            head[k] = h
            k = succ[k]
    paths = []
    for h in np.flatnonzero(pred < 0):
        p = [int(h)]
        while succ[p[-1]] >= 0:
            p.append(int(succ[p[-1]]))
        paths.append(p)
    return paths


def _as_rng(random_state) -> np.random.Generator:
    if isinstance(random_state, np.random.Generator):
        return random_state
    if random_state is None or isinstance(random_state, (int, np.integer)):
        return np.random.default_rng(random_state)
    raise ModelError(f"random_state must be None, an int or a numpy Generator, got {type(random_state).__name__}")


class ParallelHMM:
    """Parallel left-to-right HMM Λ (§3.1) with Gaussian or multi-stream categorical emissions.

    Parameters
    ----------
    n_branches : int
        M, the number of parallel branches (elementary patterns). Paper: 5 for Λ_g and Λ_p, 6 for Γ_gp.
    n_states : int
        N, emitting states per branch (minimum segment length in frames). Paper: 10 / 5 / 4.
    emission : {"gaussian", "categorical"}
        Gaussian densities for Stage I features, or categorical multi-stream labels for Stage II.
    covariance : {"full", "diag"}
        Gaussian covariance form.
    n_symbols : int or sequence of int, optional
        Categorical only: alphabet size of every stream (one int for all streams, or one per stream).
        Choice: when omitted, inferred at fit time as ``max label + 1`` per stream.
    stream_weights : sequence of float, optional
        Categorical only: exponents κ_i of P(x | s) = Π_i P(x_i | s)^κ_i (§3.2); default all 1.
        With κ ≠ 1 the M-step is the usual count ratio, i.e. EM on the tempered model is then a
        heuristic (exact for κ = 1).
    n_init : int
        Restarts from different initialisations, each from its own seed (:meth:`restart_seeds`):
        its own chunk length, chunk phases, k-means++ seeding and dead-state re-seeding; a restart
        whose initial model duplicates an earlier one's is redrawn. By default every restart runs
        to the end and the highest final log-likelihood wins, so ``n_init = k`` never ends below the
        best of its k restarts run alone. ``n_screen < max_iter`` screens them by short runs instead
        (Biernacki, Celeux & Govaert 2003): only the ``n_keep`` best after ``n_screen`` iterations
        continue. Restart i starts as ``init_method`` says (by default even restarts from the chain
        start, odd ones from chunks; ``restarts_[i]["init"]``), so restart i alone is
        ``ParallelHMM(..., n_init=1, random_state=seed_i, init_method=restarts_[i]["init"])``.
        Choice (issue 9, measured on the planted 5 × 10 generator of ``tests/planted_hmm.py``,
        3 × 7000 frames, chunk starts only): 3 of 10 single restarts reached matched agreement
        ≥ 0.95; after 8 screening iterations the leader was not the restart with the best final
        value (4th after 8 iterations); restarts converge in 20–56 iterations, so screening saves at
        most about a third of the work and risks the wrong basin: no screening by default
        (``n_screen = 100 = max_iter``). Default ``n_init = 3`` (chain, chunk, chain starts) with
        the merge–split moves, over the three generators of ``tests/planted_hmm.py`` (10 seeds
        each, each its own truth and data; ``bench/bench_hmm.py --recovery 10``): 10 of 10 seeds
        ≥ 0.95 on the 5 × 10 phase generator, 10 of 10 on the neutral-start one, 10 of 10 on the
        5 × 5, 3-D prosody generator (median fit 4.7 / 6.6 / 2.1 s wall on 2 cores). ``n_init = 4``
        gave the same 30 of 30 at about a third more time; ``n_init = 2`` (one start of each kind)
        29 of 30 (prosody seed 0 at 0.92): 3 is the smallest with every generator at 10 of 10.
        Both kinds of start are needed: with ``n_init = 4``, chain starts alone gave 10 on phase
        but 8 on neutral (two at 0.93–0.94: the shared start pose merged into one cluster); chunk
        starts alone gave 3 on prosody. The optimum is peaked: on most seeds the four
        restarts end at four different log-likelihoods, and the best one is below the truth's by
        up to 0.3 nats per frame even when every branch is recovered (the states within a branch
        aligned differently).
    max_iter : int
        EM iterations (M-steps) of the kept run in all, screening included.
    tol : float
        Convergence threshold on the improvement of the **per-frame** log-likelihood (nats/frame).
    covar_floor : float
        Relative covariance floor: every covariance is constrained to Σ ⪰ covar_floor · diag(σ²_data)
        (eigenvalue clipping in standardised coordinates — the exact constrained M-step, so EM stays
        monotone). A constant feature column (σ = 0) gets σ := 1 data unit, with a warning.
    pseudocount : float
        Categorical only: Dirichlet pseudocount added to every (state, symbol) count (MAP estimate),
        so no symbol has zero probability. With pseudocount > 0 EM increases the posterior, not
        strictly the likelihood (``monitor_`` records the likelihood).
    backend : str
        Inference backend name, ``"numba"`` (default) or ``"pomegranate"``.
    end : {"censored", "final"}
        How a sequence may end. ``"censored"`` (default): a recording is cut wherever the speaker
        happened to be, so the sequence may end in **any** state with weight 1, i.e. its likelihood
        is that of a prefix of a longer run of the model, P(x_1..x_T) = Σ_k α_T(k) (the future is
        summed out; a right-censored observation). The last segment may then be a partial branch,
        and EM counts no exit at the end (only re-entries are exits). ``"final"``: the paper's
        non-emitting end state s_e taken literally: a sequence ends only in a branch's last state,
        with weight exit_m; a sequence cut mid-branch must then rush through the rest of its branch
        in its last frames (and has zero probability where those states cannot emit them, e.g. a
        sparse categorical table). Choice: ``"censored"``, because none of the corpora ends its
        recordings at gesture boundaries; measured on a planted 5 × 10 model (7000-frame sequences
        cut at random frames), the true model scores every cut sequence finitely with either rule,
        but ``"final"`` bends the last segment's Viterbi path and, before issue 9, its scaled forward
        pass underflowed to a ``ModelError``. The numba backend redoes a sequence in log space when
        its scaled pass finds no end mass, so ``"final"`` raises only when no path exists at all.
        Files saved before this option existed (format version 1) load with ``"final"``, their
        behaviour then. The start is not censored: a sequence starts at a branch's first state (§3.1).
    random_state : None, int or numpy.random.Generator
        Seed of the initialisation (k-means, chunking). Same int → identical fit.
    n_jobs : int or None
        Threads of the E-step with the numba backend: the Gaussian densities (fixed 2048-row blocks
        of one product with the M-step design, see ``GaussianEmission.design_log_density``) are
        spread over the threads and the sequences' forward and backward passes run concurrently (numba
        kernels that release the GIL; a sequence's backward pass, with its share of the Gaussian
        M-step product, is queued as soon as its forward pass ends). Results are identical for every
        ``n_jobs`` (per-sequence statistics are summed in sequence order). Choice: ``None`` =
        ``$ANALYSIS_HMM_THREADS`` when set (parameter sweeps run one cell per core with it set to
        1), else ``os.cpu_count()``; other backends always use 1. BLAS is held to one thread during the
        passes and the M-step product (threadpoolctl, when installed).
    n_screen : int
        EM iterations every restart gets before the best are chosen (ignored when ``n_init == 1``);
        also the short run of each move candidate. ``n_screen >= max_iter`` (the default) runs
        every restart to the end and keeps the best final log-likelihood; a restart that converges
        during screening competes with its final value.
    n_keep : int
        With screening: how many of the best screened restarts continue to the end (the best final
        log-likelihood among them wins).
    moves : tuple of {"merge_split", "shift"}
        Moves tried after the kept restart converged (a stronger start where it pays, issue 9):
        ``"merge_split"`` — Ueda et al. (2000)'s split-and-merge at the level of Viterbi segments:
        merge two branches (a nearly empty one first, else the pair whose posterior occupancies
        overlap most: Ueda's J_merge, normalised) and split a third in two (2-means on its
        segments' N-piece means; the branch whose segments that separates most first), refit
        from that hard segmentation; ``n_moves`` candidates per round (ranking in
        :meth:`_move_candidates`), each screened for
        ``n_screen`` iterations (8 when ``n_screen >= max_iter``), the first that beats the current
        model after that continues to the end and replaces it if its final log-likelihood is higher;
        rounds repeat (at most 6) while one wins; ``moves_`` records every candidate. Measured on
        single restarts of the 5 × 10 generator: agreement 0.789 → 1.0, 0.896 → 0.902, 0.712 →
        0.876 and, within a recovered model, log-likelihood −79 700 → −61 365 (states realigned).
        ``"shift"`` — move every branch boundary by one state (a pose shared by all branches put at
        their ends instead of their starts); on a generator whose branches start at exactly the same
        pose it raised the log-likelihood (above the truth's: that pose's owner is decided by dwell
        times alone) and lowered agreement (0.94 → 0.92), so it is not a default.
    n_moves : int
        Merge-split candidates per round, ranked as :meth:`_move_candidates` says. Choice: 4.
        Measured over the three generators × 10 seeds (defaults otherwise): an accepted move was
        always among a round's first 4 candidates (prosody seeds 0 and 4 needed two rounds); 4
        candidates gave the same 30 of 30 recoveries as 5 and 8, each candidate costing 8 EM
        iterations (about 0.35 s on the paper-scale demo's Λ_g, where none is accepted).
        (With chunk starts and the earlier ranking, 8 were needed on the phase generator and the
        prosody one stayed at 3 of 10.)
    init_method : {None, "alternate", "chains", "chunks"}
        How a restart starts. ``"chunks"``: :meth:`_chunk_init` (k-means on chunks of N..2N frames,
        uniform state alignment). ``"chains"`` (Gaussian only): :meth:`_chain_init` (the frames
        clustered into M·N states by a sparse ergodic HMM, its transitions chained into branches).
        ``"alternate"``: chains for even restarts, chunks for odd ones (chunks for all with fewer
        than 100 training frames per state, :meth:`_restart_init`). ``None`` (default):
        ``"alternate"`` for Gaussian emissions, ``"chunks"`` for categorical ones (Γ_gp's few label
        combinations give nothing to cluster). Figures under ``n_init``. Saved with the model; a
        file written before this option loads with the default.

    Attributes
    ----------
    selfloop_ : ndarray, shape (K,)
        Self-loop probability of every state; for last states 1 − exit_m.
    branch_entry_ : ndarray, shape (M,)
        π, shared branch-entry distribution (sequence starts and re-entries, tied).
    means_ : ndarray, shape (K, D)
        Gaussian means in data units.
    covars_ : ndarray, shape (K, D, D)
        Gaussian covariances in data units (full form also for ``covariance="diag"``).
    emissionprob_ : list of ndarray, shape (K, V_i)
        Categorical emission probabilities per stream.
    monitor_ : list of float
        Total log-likelihood after each EM iteration of the kept restart (entry 0 = initial model;
        its screening iterations included).
    converged_ : bool
    n_iter_ : int
    reinit_iterations_ : list of int
        EM iterations (index into ``monitor_``) preceded by a dead-state re-initialisation; only
        across those may ``monitor_`` decrease.
    restarts_ : list of dict
        One entry per restart, in order: ``seed`` (int; ``ParallelHMM(..., n_init=1,
        random_state=seed, init_method=init)`` reruns it alone), ``init`` (its start, "chains" or
        "chunks"; absent from files written before the chain start), ``ll_after_screen`` (total log-likelihood after its
        screening iterations), ``ll_final`` (after the continued run; ``None`` for restarts not
        continued), ``n_iter`` (its EM iterations), ``converged`` and ``kept`` (the returned one).
        Plain data, saved with the model.

    Notes
    -----
    State k = m·N + n is state n of branch m. The dense views ``startprob_``, ``transmat_`` and
    ``endprob_`` are derived from ``selfloop_`` and ``branch_entry_``.
    """

    def __init__(
        self,
        n_branches: int = 5,
        n_states: int = 10,
        emission: str = "gaussian",
        covariance: str = "full",
        n_symbols=None,
        stream_weights=None,
        n_init: int = 3,
        max_iter: int = 100,
        tol: float = 1e-4,
        covar_floor: float = 1e-3,
        pseudocount: float = 0.1,
        backend: str = "numba",
        random_state=None,
        n_screen: int = 100,
        n_jobs: int | None = None,
        end: str = "censored",
        n_keep: int = 1,
        moves=("merge_split",),
        n_moves: int = 4,
        init_method: str | None = None,
    ):
        self.topology = ParallelTopology(n_branches, n_states)
        if init_method is not None and init_method not in _INIT_METHODS:
            raise ModelError(f"init_method must be None or one of {_INIT_METHODS}, got {init_method!r}")
        if init_method in ("chains", "alternate") and emission != "gaussian":
            raise ModelError("init_method='chains' clusters real-valued frames: it needs emission='gaussian' "
                             "(categorical models start from init_method='chunks')")
        self.init_method = init_method
        if emission not in ("gaussian", "categorical"):
            raise ModelError(f"emission must be 'gaussian' or 'categorical', got {emission!r}")
        if end not in _END_RULES:
            raise ModelError(f"end must be one of {_END_RULES}, got {end!r}")
        self.end = end
        if covariance not in ("full", "diag"):
            raise ModelError(f"covariance must be 'full' or 'diag', got {covariance!r}")
        for name, value in (("n_init", n_init), ("max_iter", max_iter), ("n_screen", n_screen), ("n_keep", n_keep)):
            pos = name in ("n_init", "n_keep")
            if not isinstance(value, (int, np.integer)) or value < (1 if pos else 0):
                raise ModelError(f"{name} must be a {'positive' if pos else 'non-negative'} integer, got {value!r}")
        self.n_keep = int(n_keep)
        moves = (moves,) if isinstance(moves, str) else tuple(moves or ())
        if any(m not in ("shift", "merge_split") for m in moves):
            raise ModelError(f"moves must be a subset of ('shift', 'merge_split'), got {moves!r}")
        self.moves = moves
        if not isinstance(n_moves, (int, np.integer)) or n_moves < 0:
            raise ModelError(f"n_moves must be a non-negative integer, got {n_moves!r}")
        self.n_moves = int(n_moves)
        if not (tol >= 0):
            raise ModelError(f"tol must be >= 0, got {tol!r}")
        if not (covar_floor > 0):
            raise ModelError(f"covar_floor must be > 0, got {covar_floor!r}")
        if not (pseudocount >= 0):
            raise ModelError(f"pseudocount must be >= 0, got {pseudocount!r}")
        if emission == "gaussian" and (n_symbols is not None or stream_weights is not None):
            raise ModelError("n_symbols and stream_weights apply to emission='categorical' only")
        self.n_branches = int(n_branches)
        self.n_states = int(n_states)
        self.emission = emission
        self.covariance = covariance
        self.n_symbols = None if n_symbols is None else (
            int(n_symbols) if np.isscalar(n_symbols) else [int(v) for v in n_symbols])
        self.stream_weights = None if stream_weights is None else [float(w) for w in stream_weights]
        self.n_init = int(n_init)
        self.max_iter = int(max_iter)
        self.n_screen = int(n_screen)
        if n_jobs is not None and (not isinstance(n_jobs, (int, np.integer)) or n_jobs < 1):
            raise ModelError(f"n_jobs must be None or a positive integer, got {n_jobs!r}")
        self.n_jobs = None if n_jobs is None else int(n_jobs)
        self.tol = float(tol)
        self.covar_floor = float(covar_floor)
        self.pseudocount = float(pseudocount)
        self.backend = backend
        self.random_state = random_state
        self._backend = get_backend(backend)
        # the emission family's component (analysis.hmm.emissions): densities, M-step, sampling, arrays
        self._emission = make_emission(emission, covariance=covariance, covar_floor=self.covar_floor,
                                       n_symbols=self.n_symbols, stream_weights=self.stream_weights,
                                       pseudocount=self.pseudocount)
        self._fitted = False

    # ================================================================== public dense views
    @property
    def n_total(self) -> int:
        return self.topology.n_total

    @property
    def startprob_(self) -> np.ndarray:
        """shape (K,): π_m at first states, 0 elsewhere."""
        self._check_fitted()
        return self.topology.edge_probs(self.selfloop_, self.branch_entry_)[1]

    @property
    def endprob_(self) -> np.ndarray:
        """shape (K,): the weight of ending a sequence in each state: exit_m at last states and 0
        elsewhere for ``end="final"``; 1 everywhere for ``end="censored"``."""
        self._check_fitted()
        if self.end == "censored":
            return np.ones(self.n_total)
        return self.topology.edge_probs(self.selfloop_, self.branch_entry_)[2]

    def _log_edges(self, selfloop, entry):
        """``(log_a, log_start, log_end)`` of the folded topology under this model's end rule."""
        log_a, log_start, log_end = self.topology.log_edge_probs(selfloop, entry)
        if self.end == "censored":
            log_end = np.zeros_like(log_end)
        return log_a, log_start, log_end

    @property
    def transmat_(self) -> np.ndarray:
        """shape (K, K): dense transition matrix (rows sum to 1; structural zeros are exactly 0)."""
        self._check_fitted()
        return self.topology.dense_transmat(self.selfloop_, self.branch_entry_)

    @property
    def means_(self) -> np.ndarray:
        self._check_fitted("gaussian")
        return self._emission.means

    @property
    def covars_(self) -> np.ndarray:
        self._check_fitted("gaussian")
        return self._emission.covars

    # the emission component's state under the attribute names of the fitted model
    emissionprob_ = property(lambda self: self._emission.B,
                             lambda self, v: setattr(self._emission, "B", v),
                             doc="list of (K, V_s) categorical emission tables")
    feature_mean_ = property(lambda self: self._emission.mean, lambda self, v: setattr(self._emission, "mean", v),
                             doc="(D,) feature means of the standardisation (Gaussian)")
    feature_scale_ = property(lambda self: self._emission.scale, lambda self, v: setattr(self._emission, "scale", v),
                              doc="(D,) feature standard deviations of the standardisation (Gaussian)")
    _mu = property(lambda self: self._emission.mu, lambda self, v: setattr(self._emission, "mu", v))
    _cov = property(lambda self: self._emission.cov, lambda self, v: setattr(self._emission, "cov", v))
    _kappa = property(lambda self: self._emission.kappa, lambda self, v: setattr(self._emission, "kappa", v))
    _V = property(lambda self: self._emission.V, lambda self, v: setattr(self._emission, "V", v))

    @property
    def n_features(self) -> int:
        self._check_fitted()
        return self._n_features

    def edge_list(self):
        """``(src, dst, log_a, log_start, log_end)`` of the fitted model, as the backends take them."""
        self._check_fitted()
        src, dst = self.topology.edges
        return (src, dst, *self._log_edges(self.selfloop_, self.branch_entry_))

    def log_emission(self, X, streams=None) -> np.ndarray:
        """log P(x_t | state k), shape (T, K), for one sequence ``X`` (see :meth:`decode` for ``streams``)."""
        self._check_fitted()
        X, cols = self._validate_one(X, streams)
        return self._log_b(X, cols)

    @classmethod
    def from_params(cls, selfloop, branch_entry, *, means=None, covars=None, emissionprob=None,
                    n_states: int, **hyper) -> "ParallelHMM":
        """A fitted-looking model from given parameters (planted models, tests, hand-built models).

        Parameters
        ----------
        selfloop : ndarray, shape (K,)
            Self-loop probability of every state (K = M·N; last states: 1 − exit_m).
        branch_entry : ndarray, shape (M,)
            π, sums to 1.
        means : ndarray, shape (K, D), optional
            Gaussian means (data units).
        covars : ndarray, shape (K, D, D), optional
            Gaussian covariances (symmetric positive definite; used as given, not floored).
        emissionprob : list of ndarray, shape (K, V_i), optional
            Categorical emission tables, one per stream (rows sum to 1).
        n_states : int
            N; M is ``len(branch_entry)``.
        **hyper
            Further constructor arguments (``covariance``, ``stream_weights``, ...).
        """
        selfloop = np.asarray(selfloop, dtype=np.float64)
        entry = np.asarray(branch_entry, dtype=np.float64)
        gaussian = means is not None
        if gaussian == (emissionprob is not None):
            raise ModelError("give either means= and covars= (Gaussian) or emissionprob= (categorical)")
        model = cls(len(entry), n_states, emission="gaussian" if gaussian else "categorical", **hyper)
        K = model.n_total
        if selfloop.shape != (K,) or (selfloop < 0).any() or (selfloop > 1).any():
            raise ModelError(f"selfloop must be {K} probabilities, got shape {selfloop.shape}")
        if not np.isclose(entry.sum(), 1.0) or (entry < 0).any():
            raise ModelError("branch_entry must be a probability vector (non-negative, sums to 1)")
        params = {"selfloop": selfloop.copy(), "entry": entry.copy()}
        if gaussian:
            means = np.asarray(means, dtype=np.float64)
            covars = np.asarray(covars, dtype=np.float64)
            if means.ndim != 2 or means.shape[0] != K or covars.shape != (K, means.shape[1], means.shape[1]):
                raise ModelError(f"means must be ({K}, D) and covars ({K}, D, D), got {means.shape}, {covars.shape}")
            D = means.shape[1]
            model.feature_mean_, model.feature_scale_ = np.zeros(D), np.ones(D)
            params.update(mu=means.copy(), cov=covars.copy())
        else:
            B = [np.asarray(b, dtype=np.float64) for b in emissionprob]
            if any(b.ndim != 2 or b.shape[0] != K or not np.allclose(b.sum(1), 1.0) for b in B):
                raise ModelError(f"emissionprob must be a list of ({K}, V) row-stochastic tables")
            D = len(B)
            model._V = [b.shape[1] for b in B]
            kappa = [1.0] * D if model.stream_weights is None else model.stream_weights
            if len(kappa) != D:
                raise ModelError(f"stream_weights has {len(kappa)} entries for {D} streams")
            model._kappa = np.array(kappa, dtype=np.float64)
            params["B"] = B
        model._n_features = D
        model._set_params(params)
        model.monitor_, model.converged_, model.n_iter_, model.reinit_iterations_ = [], False, 0, []
        model.restarts_ = []
        model._fitted = True
        return model

    # ================================================================== validation
    def _check_fitted(self, kind=None):
        if not self._fitted:
            raise ModelError("this ParallelHMM is not fitted yet: call fit(sequences) or ParallelHMM.load(path)")
        if kind is not None and self.emission != kind:
            raise ModelError(f"this attribute exists only for emission={kind!r} (model has {self.emission!r})")

    def _to_list(self, X):
        if isinstance(X, np.ndarray):
            return [X]
        if isinstance(X, (list, tuple)):
            if len(X) == 0:
                raise ModelError("no sequences given: pass an array (T, D) or a non-empty list of them")
            return list(X)
        raise ModelError(f"sequences must be an ndarray or a list of ndarrays, got {type(X).__name__}")

    def _validate_seq(self, X, i, n_cols):
        """Shape/type/finite checks of one sequence; returns float64 or int64 2-D array."""
        X = np.asarray(X)
        if X.ndim == 1:
            X = X[:, None]
        if X.ndim != 2:
            raise ModelError(f"sequence {i} must be 2-D (n_frames, n_features), got shape {X.shape}")
        if X.shape[0] < self.n_states:
            raise ModelError(
                f"sequence {i} has {X.shape[0]} frames, fewer than one branch needs (n_states={self.n_states}): "
                "drop it or use fewer states per branch"
            )
        if n_cols is not None and X.shape[1] not in n_cols:
            raise ModelError(
                f"sequence {i} has {X.shape[1]} columns but the model expects {' or '.join(map(str, sorted(set(n_cols))))}"
            )
        X = self._emission.check_values(X, i)
        return X

    def _validate_one(self, X, streams=None):
        """One sequence for inference on a fitted model; returns (X, used stream columns)."""
        if isinstance(X, (list, tuple)):
            X = np.asarray(X)
        if not isinstance(X, np.ndarray):
            raise ModelError(f"X must be an ndarray, got {type(X).__name__}")
        if self.emission == "gaussian":
            if streams is not None:
                raise ModelError("streams= applies to emission='categorical' only")
            X = self._validate_seq(X, 0, [self._n_features])
            return X, None
        S = len(self.emissionprob_)
        if streams is None:
            cols = list(range(S))
        else:
            cols = [int(s) for s in np.atleast_1d(streams)]
            if not cols or min(cols) < 0 or max(cols) >= S or len(set(cols)) != len(cols):
                raise ModelError(f"streams must be distinct stream indices in 0..{S - 1}, got {streams!r}")
        X = self._validate_seq(X, 0, [S, len(cols)])
        if X.shape[1] == S:
            X = X[:, cols]
        for j, s in enumerate(cols):
            V = self.emissionprob_[s].shape[1]
            if X[:, j].max() >= V:
                raise ModelError(f"stream {s} has label {int(X[:, j].max())}, outside 0..{V - 1} (n_symbols={V})")
        return X, cols

    # ================================================================== emissions
    def _log_b(self, X, cols=None, data=None) -> np.ndarray:
        """log P(x_t | k), shape (T, K), from the emission component; ``data`` = fit-time
        precomputations of the same X (Gaussian: the result is written into the fit's buffer
        ``data["_log_b"]``, valid until the next such call)."""
        return self._emission.log_density(X, cols, data, mapper=self._row_mapper())

    def _log_b_rows(self, data, a, b) -> np.ndarray:
        """log P(x_t | k) of the fit's frames a..b−1 under the current parameters, a fresh array."""
        return self._emission.rows(data, a, b)

    def _row_mapper(self):
        """``mapper(fn, T)`` running ``fn((a, b))`` over ``n_jobs`` contiguous row blocks, or None."""
        jobs = self._threads()
        if jobs == 1:
            return None

        def mapper(fn, T):
            cuts = np.linspace(0, T, jobs + 1).astype(np.int64)  # row blocks of out are contiguous
            self._map(fn, list(zip(cuts[:-1], cuts[1:])), jobs)
        return mapper

    def _map(self, fn, items, jobs):
        """``[fn(i) for i in items]`` on ``jobs`` threads (the fit's pool when there is one), in order."""
        if jobs <= 1 or len(items) <= 1:
            return [fn(i) for i in items]
        pool = getattr(self, "_pool", None)
        if pool is not None:
            return list(pool.map(fn, items))
        with ThreadPoolExecutor(jobs) as tmp:
            return list(tmp.map(fn, items))

    def _forward_then_backward(self, fw, spans, jobs, data):
        """Numba backend: forward passes, each sequence's backward pass queued as soon as its forward
        pass is done, so that with more sequences than threads the backward passes fill the threads
        left idle (3 sequences on 2 threads: ≈ 2 F + B instead of 2 (F + B)). In sequence order.

        Gaussian: each backward task also forms its sequence's share γᵀ Z of the M-step product
        (single-threaded BLAS, while the other threads still run passes); results are
        ``(log_lik, gamma, xi, moments or None)``."""
        Z = data.get("Z")  # the Gaussian M-step design (absent for categorical data)

        def backward(state, ab):
            ll, g, x = self._backend.backward_pass(state)
            return ll, g, x, (None if Z is None else g.T @ Z[ab[0]:ab[1]])

        if jobs <= 1 or len(spans) <= 1:
            return [backward(fw(ab), ab) for ab in spans]
        pool = getattr(self, "_pool", None)
        tmp = ThreadPoolExecutor(jobs) if pool is None else None
        ex = pool if pool is not None else tmp
        try:
            fwd = {ex.submit(fw, ab): i for i, ab in enumerate(spans)}
            bwd = [None] * len(spans)
            for fut in as_completed(fwd):
                i = fwd[fut]
                bwd[i] = ex.submit(backward, fut.result(), spans[i])
            return [b.result() for b in bwd]
        finally:
            if tmp is not None:
                tmp.shutdown()

    def _threads(self) -> int:
        if self.backend != "numba":
            return 1
        if self.n_jobs is not None:
            return self.n_jobs
        cap = os.environ.get("ANALYSIS_HMM_THREADS", "").strip()  # set by analysis.workflow.sweep's workers
        return int(cap) if cap.isdigit() and int(cap) > 0 else max(1, os.cpu_count() or 1)

    # ================================================================== fitting
    def fit(self, sequences, init: str = "restarts") -> "ParallelHMM":
        """Train with EM (Baum–Welch over the folded topology) on one array or a list of arrays.

        Parameters
        ----------
        sequences : ndarray, shape (T, D), or list of them
            Gaussian: real features (e.g. f^g in degrees, f^p on a unit scale). Categorical: integer
            labels, shape (T, S), one column per stream (Stage II: [gesture label, prosody label]).
        init : {"restarts", "given"}
            ``"restarts"``: the ``n_init`` screened restarts (see the class docstring).
            ``"given"``: a warm start — one EM run from the model's current parameters (set by
            :meth:`from_params`, :meth:`load` or an earlier ``fit``); ``n_init``, ``n_screen`` and
            ``random_state`` are then unused except for re-seeding dead states. ``restarts_`` holds
            that one run with ``seed = None``.

        Returns
        -------
        self
        """
        seqs = self._to_list(sequences)
        first = self._validate_seq(seqs[0], 0, None)
        seqs = [first] + [self._validate_seq(s, i, [first.shape[1]]) for i, s in enumerate(seqs[1:], 1)]
        lengths = np.array([len(s) for s in seqs])
        n_total = int(lengths.sum())
        K, M, N = self.n_total, self.n_branches, self.n_states
        if n_total < 4 * K:
            raise ModelError(
                f"{n_total} frames cannot support {M} branches × {N} states (need at least 4·M·N = {4 * K}): "
                "use fewer branches/states or more data"
            )
        X = np.concatenate(seqs)
        if init not in ("restarts", "given"):
            raise ModelError(f"init must be 'restarts' or 'given', got {init!r}")
        given = self._given_params(X) if init == "given" else None
        self._setup_emission_data(X)
        data = self._prepare(X)
        bounds = np.concatenate([[0], np.cumsum(lengths)])
        jobs = self._threads()
        self._pool = ThreadPoolExecutor(jobs) if jobs > 1 else None  # one pool for the whole fit
        try:
            if given is None:
                best = self._fit_restarts(X, data, bounds)
            else:
                best = self._fit_given(given, data, bounds)
        finally:
            if self._pool is not None:
                self._pool.shutdown()
            self._pool = None
        self._set_params(best["params"])
        self.monitor_ = best["monitor"]
        self.converged_ = best["converged"]
        self.n_iter_ = len(best["monitor"]) - 1
        self.reinit_iterations_ = best["reinit"]
        self.restarts_ = best["restarts"]
        self._fitted = True
        return self

    def optimum_hits(self) -> int:
        """How many restarts (run to the end) ended at the best final log-likelihood among them,
        within max(1 nat, 1e-5 relative): 1 means the optimum was found once only."""
        finals = [r["ll_final"] for r in getattr(self, "restarts_", []) if r.get("ll_final") is not None]
        if not finals:
            return 0
        best = max(finals)
        return int(sum(best - v <= max(1.0, 1e-5 * abs(best)) for v in finals))

    def restart_seeds(self) -> list[int]:
        """The seeds of the ``n_init`` restarts that :meth:`fit` draws from ``random_state``.

        Each restart draws its chunk length, chunk phases, k-means++ seeding and dead-state
        re-seeding from its own generator ``numpy.random.default_rng(seed)``, so restart i alone is
        ``ParallelHMM(..., n_init=1, random_state=seeds[i])`` (run to the end). With ``n_init == 1``
        and an int ``random_state`` the seed is ``random_state`` itself; otherwise the seeds are
        drawn from ``numpy.random.SeedSequence(random_state).spawn(n_init)`` (a Generator
        ``random_state`` supplies the entropy: the same Generator state gives the same seeds)."""
        r = self.random_state
        if self.n_init == 1 and isinstance(r, (int, np.integer)) and not isinstance(r, bool):
            return [int(r)]
        if isinstance(r, np.random.Generator):
            r = int(r.integers(2 ** 63))
        elif r is not None and not isinstance(r, (int, np.integer)):
            _as_rng(r)  # raises the clear error
        children = np.random.SeedSequence(r).spawn(self.n_init)
        return [int(c.generate_state(1, np.uint64)[0] >> np.uint64(1)) for c in children]

    def _start_key(self, params):
        """A permutation-invariant fingerprint of an initial model (its branches' parameters, sorted)."""
        M, N = self.n_branches, self.n_states
        rows = np.round(np.concatenate([self._emission.blocks(params, M), params["selfloop"].reshape(M, N)],
                                       axis=1), 8)
        return tuple(sorted(r.tobytes() for r in rows))

    def _fit_restarts(self, X, data, bounds):
        """The ``n_init`` restarts: screening, the best ``n_keep`` continued, the best final kept.

        Every restart runs ``n_screen`` EM iterations (or to convergence); the ``n_keep`` with the
        highest log-likelihood after them continue to ``max_iter`` / ``tol``; the highest final
        log-likelihood wins. A restart whose initial model equals an earlier one's (same branches in
        any order) is redrawn from the next seed of its own seed sequence, up to 10 times.
        """
        seeds = self.restart_seeds()
        single = self.n_init == 1
        screen = self.max_iter if single else min(self.n_screen, self.max_iter)
        runs, keys = [], set()
        for i, seed in enumerate(seeds):  # short runs: every restart gets `screen` EM iterations
            method = self._restart_init(i, int(bounds[-1]))
            for attempt in range(10):
                rng = np.random.default_rng(seed)
                params = self._init_params(X, data, bounds, rng, method)
                key = self._start_key(params)
                if key not in keys:
                    break
                seed = int(np.random.SeedSequence([seed, attempt + 1]).generate_state(1, np.uint64)[0] >> np.uint64(1))
            keys.add(key)
            run = self._em(self._em_start(params, data, bounds), data, bounds, rng, screen)
            run.update(seed=seed, rng=rng, ll_after_screen=float(run["monitor"][-1]), init=method)
            runs.append(run)
        order = sorted(range(len(runs)), key=lambda i: -runs[i]["ll_after_screen"])
        # without screening (screen = max_iter) every restart has run to the end: all compete
        keep = order if screen >= self.max_iter else order[:max(1, min(self.n_keep, len(runs)))]
        for i in keep:  # only the best n_keep go on
            runs[i] = self._em(runs[i], data, bounds, runs[i]["rng"], self.max_iter)
        best = max(keep, key=lambda i: (runs[i]["monitor"][-1], -i))
        record = []
        for i, run in enumerate(runs):
            record.append({"seed": run["seed"], "init": run["init"], "ll_after_screen": run["ll_after_screen"],
                           "ll_final": float(run["monitor"][-1]) if i in keep else None,
                           "n_iter": len(run["monitor"]) - 1, "converged": bool(run["converged"]),
                           "kept": i == best})
        out = runs[best]
        out.pop("rng")
        self.moves_ = []
        if self.moves:
            out = self._refine(out, data, bounds, np.random.default_rng(out["seed"] + 1), self.moves_)
        out.pop("stats")
        out["restarts"] = record
        return out

    def _given_params(self, X):
        """The current parameters in data units, checked against the new data (``fit(init="given")``)."""
        if not self._fitted:
            raise ModelError("fit(init='given') needs parameters: build the model with "
                             "ParallelHMM.from_params(...) or load/fit it first")
        if X.shape[1] != self._n_features:
            raise ModelError(f"fit(init='given'): the data has {X.shape[1]} columns, the given model "
                             f"{self._n_features}")
        p = {"selfloop": self.selfloop_.copy(), "entry": self.branch_entry_.copy()}
        if self.emission == "gaussian":
            p.update(means=self.means_.copy(), covars=self.covars_.copy())
        else:
            p["B"] = [b.copy() for b in self.emissionprob_]
            if self.n_symbols is None:  # keep the given alphabets
                self.n_symbols = [b.shape[1] for b in p["B"]]
        return p

    def _fit_given(self, given, data, bounds):
        """One EM run from given parameters (data units → this fit's standardised coordinates)."""
        params = {"selfloop": given["selfloop"], "entry": given["entry"]}
        if self.emission == "gaussian":
            params.update(self._emission.from_data_units(given["means"], given["covars"]))
        else:
            if [b.shape[1] for b in given["B"]] != list(self._V):
                raise ModelError(f"fit(init='given'): the given tables have {[b.shape[1] for b in given['B']]} "
                                 f"symbols per stream, the data needs {list(self._V)}")
            params["B"] = given["B"]
        rng = _as_rng(self.random_state)
        run = self._em(self._em_start(params, data, bounds), data, bounds, rng, self.max_iter)
        run.pop("stats")
        self.moves_ = []
        run["restarts"] = [{"seed": None, "ll_after_screen": float(run["monitor"][-1]),
                            "ll_final": float(run["monitor"][-1]), "n_iter": len(run["monitor"]) - 1,
                            "converged": bool(run["converged"]), "kept": True}]
        return run

    # ---- per-fit data preparation --------------------------------------------------------
    def _setup_emission_data(self, X):
        self._n_features = X.shape[1]
        self._emission.setup(X)

    def _prepare(self, X):
        """Fit-time data in the form the M-step wants (standardised features or one-hot labels)."""
        return self._emission.prepare(X)

    # ---- parameter packing -----------------------------------------------------------------
    def _set_params(self, p):
        self.selfloop_ = p["selfloop"]
        self.branch_entry_ = p["entry"]
        self._emission.set_params(p)

    # ---- initialisation ----------------------------------------------------------------------
    def _chunks(self, bounds, rng, length):
        """Consecutive chunks (start, stop) of about ``length`` frames, random phase per sequence."""
        out = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            T = b - a
            n = max(1, T // length)
            off = int(rng.integers(0, T - n * length + 1)) if T >= length else 0
            edges = a + off + np.arange(n + 1) * min(length, T)
            edges[0], edges[-1] = a, b  # fold the remainder into the first and last chunk
            out += [(int(s), int(e)) for s, e in zip(edges[:-1], edges[1:])]
        return out

    def _chunk_summaries(self, data, pieces):
        """k-means input of the initialisation, one row per chunk, shape (C, N·D) or (C, Σ V_i).

        ``pieces`` (C, N + 1) holds each chunk's piece boundaries (frame indices, increasing, every
        piece non-empty, chunk c ending where chunk c + 1 starts, together tiling all frames).
        Gaussian: the N piece means of the standardised features, concatenated; categorical: the
        chunk's per-stream symbol histograms (fractions) (``summaries`` of the emission component,
        ``np.add.reduceat`` in one pass over the data).
        """
        return self._emission.summaries(data, pieces)

    @property
    def init_method_(self) -> str:
        """The initialisation a restart uses: ``init_method``, or its default for the emission family."""
        if self.init_method is not None:
            return self.init_method
        return "alternate" if self.emission == "gaussian" else "chunks"

    def _restart_init(self, i, n_frames) -> str:
        """Restart i's start: ``"alternate"`` gives even restarts the chain start, odd ones chunks,
        when there are at least ``_CHAIN_MIN_FRAMES_PER_STATE`` training frames per state, else
        chunks for all. Choice: 100. The chain start clusters frames into M·N states, which needs
        many frames per state: on the smoke demo (3 × 300 frames for Λ_g's 50 states, 18 per
        state) its restarts ended at the highest log-likelihood (−1278 against −1586 for the best
        chunk start) with the planted gestures recovered at 0.67–0.83 (chunk starts: 0.94–0.96):
        the extra freedom fits the few frames, not the patterns. The planted checks at 120 frames
        per state and more (the reduced tests) and the paper-size generators (420–840) recover."""
        method = self.init_method_
        if method == "alternate":
            if n_frames < _CHAIN_MIN_FRAMES_PER_STATE * self.n_total:
                return "chunks"
            return "chains" if i % 2 == 0 else "chunks"
        return method

    def _init_params(self, X, data, bounds, rng, method="chunks"):
        """One restart's initial parameters (:meth:`_chain_init` or :meth:`_chunk_init`)."""
        if method == "chains":
            return self._chain_init(X, data, bounds, rng)
        return self._chunk_init(X, data, bounds, rng)

    def _chunk_init(self, X, data, bounds, rng):
        """Topology-aware start: k-means on chunk summaries, uniform state alignment in each chunk.

        Chunks of L ≈ N..2N frames (L drawn per restart; shorter chunks straddle fewer pattern boundaries, which recovered planted branches far more reliably than 2N..4N) are summarised by their N sub-segment means
        (Gaussian: a coarse trajectory; categorical: per-stream symbol histograms of the chunk);
        k-means (``scipy.cluster.vq.kmeans2``, k-means++, best of 10 by SSE) groups them into M branches; each chunk is
        cut uniformly into N pieces assigned to the branch's states in order. Self-loops start at
        max(1 − N/L, 0.2) (dwell ≈ L/N frames per state); π at the share of chunks per branch.
        The floor: a self-loop of exactly 0 is a fixed point of EM (its expected stay count stays 0)
        and makes every branch last exactly N frames, so that only sequence lengths that are sums of
        multiples of N are possible. With L = N (drawn for N = 4 in about one restart in four) this
        made Γ_gp's 606- and 1906-frame label streams impossible: the smoke-mode crash of issue 8.
        """
        M, N, K = self.n_branches, self.n_states, self.n_total
        length = int(round(N * rng.uniform(1.0, 2.0)))
        chunks = self._chunks(bounds, rng, length)
        if len(chunks) < M:
            length = N
            chunks = self._chunks(bounds, rng, length)
        if len(chunks) < M:
            raise ModelError(f"only {len(chunks)} segments of {N} frames in the data, fewer than n_branches={M}: "
                             "use fewer branches or more data")
        starts = np.array([c[0] for c in chunks], dtype=np.int64)
        stops = np.array([c[1] for c in chunks], dtype=np.int64)
        # piece boundaries, row c = np.linspace(start_c, stop_c, N + 1) rounded; the pieces tile the data
        pieces = np.linspace(starts, stops, N + 1, axis=1).round().astype(np.int64)  # (C, N + 1)
        summ = self._chunk_summaries(data, pieces)
        best_sse, lab = np.inf, None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for _ in range(_KMEANS_TRIES):  # cheap next to EM: keep the tightest of several k-means++ runs
                cent, lab_try = kmeans2(summ, M, minit="++", seed=rng)
                sse = ((summ - cent[lab_try]) ** 2).sum()
                if sse < best_sse:
                    best_sse, lab = sse, lab_try
        # empty clusters: give them random chunks
        for m in range(M):
            if not (lab == m).any():
                lab[rng.integers(len(lab))] = m
        state_of_piece = lab[:, None] * N + np.arange(N)  # (C, N)
        state_of_frame = np.repeat(state_of_piece.ravel(), np.diff(pieces, axis=1).ravel())
        R = np.zeros((X.shape[0], K))
        R[np.arange(X.shape[0]), state_of_frame] = 1.0
        selfloop = np.full(K, max(_MIN_INIT_STAY, 1.0 - N / length))
        counts = np.bincount(lab, minlength=M).astype(float)
        entry = counts / counts.sum()
        params = {"selfloop": selfloop, "entry": entry}
        params.update(self._m_step_emission(R, data, shrink=True))
        return params

    def _chain_init(self, X, data, bounds, rng):
        """Structure-finding start (Gaussian): cluster the frames into K = M·N states, learn which
        state follows which with a sparse ergodic HMM, and chain the states into M branches.

        1. k-means (k-means++, one run) of the standardised frames into K clusters.
        2. A K-state ergodic Gaussian HMM, each state allowed its self-loop and its 2M most frequent
           successors in the k-means labels (transitions from those label counts, add-one), run for
           4 EM iterations (the numba backend's passes over this edge list; the densities keep the
           first fit's pooled shrinkage): temporal context cleans the clusters (on the 5 × 5 prosody
           generator, measured with 10 iterations, the states' purity against the planted ones rose
           from 0.78–0.94 for k-means to 0.88–0.96). One k-means run and 4 iterations instead of 3
           and 6 cost nothing in recovery (10 of 10 on all three generators both ways) and halve
           this start's cost (about 0.5 s of CPU for 5 × 10 states and 21 000 frames).
        3. Its expected transition counts ξ_ij (i ≠ j), normalised as ξ_ij / √(out_i · in_j),
           are linked greedily, strongest first, into paths of at most N states (no cycles, each
           state one successor and one predecessor): a branch's inner steps are the strong,
           exclusive links; a branch's last state has M spread successors and so weak links.
        4. The M longest paths (most frames first on ties) become the branches, their states spread
           over the N positions in order; states of the other paths join the chained state with
           the nearest mean. The ergodic model's Viterbi path, read through this map, is the hard
           state assignment of the first fit; self-loops from its runs, π from its branch entries.

        Choice (issue 9, ``tests/planted_hmm.py``, 3 × 7000 training frames, default fits, 10 seeds
        per generator): with the chunk start (:meth:`_chunk_init`) 3 of 10 prosody-generator
        (5 × 5, 3-D) seeds reached agreement ≥ 0.95, every restart ending far below the truth's
        log-likelihood (e.g. −49 225 against −29 389): a chunk of N..2N frames mixes the ends of
        two branches and k-means then groups half-branches. With this start 10 of 10 did (with the
        move ranking of :meth:`_move_candidates`), and on the 5 × 10 gesture generators restarts
        alone recovered the branches before any move. With the true states as clusters (an oracle
        clustering) step 3 returns exactly the planted branches on all 10 prosody seeds: what is
        left to EM and the moves is the clustering's impurity. Categorical models (Γ_gp's few
        label combinations) keep the chunk start.
        """
        M, N, K = self.n_branches, self.n_states, self.n_total
        data, bounds = self._chain_window(data, bounds, rng)
        Xs = data["Xs"]
        T = Xs.shape[0]
        best_sse, z = np.inf, None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for _ in range(_CHAIN_KMEANS_TRIES):
                cent, lab = kmeans2(Xs, K, minit="++", seed=rng)
                sse = ((Xs - cent[lab]) ** 2).sum()
                if sse < best_sse:
                    best_sse, z = sse, lab
        for k in range(K):  # an empty cluster gets a random frame
            if not (z == k).any():
                z[rng.integers(T)] = k
        spans = list(zip(bounds[:-1].tolist(), bounds[1:].tolist()))
        C = np.zeros((K, K))
        for a, b in spans:
            np.add.at(C, (z[a:b - 1], z[a + 1:b]), 1.0)
        off = C.copy()
        np.fill_diagonal(off, -1.0)  # never among the successors below
        L = min(K - 1, _CHAIN_SUCCESSORS * M)
        succ = np.argsort(-off, axis=1, kind="stable")[:, :L]
        src = np.repeat(np.arange(K), L + 1)
        dst = np.concatenate([np.arange(K)[:, None], succ], axis=1).ravel()

        def normalised(w):
            return w / np.bincount(src, weights=w, minlength=K)[src]

        trans = normalised(C[src, dst] + 1.0)
        R = np.zeros((T, K))
        R[np.arange(T), z] = 1.0
        em = self._emission.m_step(R, data, shrink=True)
        log_start, log_end = np.full(K, -np.log(K)), np.zeros(K)
        jobs = self._threads()
        for _ in range(_CHAIN_ITERS):
            self._emission.set_params(em)
            log_b = self._log_b(data["X"], data=data)
            log_a = np.log(trans)
            res = self._map(lambda ab: self._backend.forward_backward(
                log_b[ab[0]:ab[1]], src, dst, log_a, log_start, log_end), spans, jobs)
            gamma = np.concatenate([g for _, g, _ in res])
            xi = np.sum([x for _, _, x in res], axis=0)
            em = self._emission.m_step(gamma, data, shrink=True)
            trans = normalised(xi + 1e-3)
        self._emission.set_params(em)
        log_b = self._log_b(data["X"], data=data)
        log_a = np.log(trans)
        z = np.concatenate(self._map(lambda ab: self._backend.viterbi(
            log_b[ab[0]:ab[1]], src, dst, log_a, log_start, log_end)[1], spans, jobs))
        flow = np.zeros((K, K))
        np.add.at(flow, (src, dst), xi)
        np.fill_diagonal(flow, 0.0)
        paths = _chain_paths(flow, N)
        frames = np.bincount(z, minlength=K)
        paths.sort(key=lambda p: (-len(p), -int(frames[p].sum())))
        slot = np.full(K, -1)
        for m, path in enumerate(paths[:M]):
            pos = np.round(np.linspace(0, N - 1, len(path))).astype(np.int64) if len(path) > 1 else [0]
            slot[path] = m * N + np.asarray(pos)
        chained = np.flatnonzero(slot >= 0)
        mu = em["mu"]
        for k in np.flatnonzero(slot < 0):
            slot[k] = slot[chained[np.argmin(((mu[chained] - mu[k]) ** 2).sum(1))]]
        state = slot[z]
        return self._params_from_states(state, spans, data)

    def _chain_window(self, data, bounds, rng):
        """At most ``_CHAIN_MAX_FRAMES`` frames for the chain start: from every sequence one window,
        its share of the budget long, at a random offset (each restart its own). The start's
        parameters come from these frames; EM then runs on all of them. Choice: 25 000 frames
        (about 14 min at 30 fps), above the planted generators' 21 000 (their recoveries are the
        window-free ones) and two thirds of the paper-scale demo's 37 800 (its chain start
        0.7–0.8 s → about 0.5 s; the sparse ergodic passes cost about four E-steps of the parallel
        HMM each). A 15 000-frame window cost recoveries (prosody generator 8 of 10, neutral 9 of
        10 with ``n_init = 3``). Returns ``(data, bounds)`` of the window (the arrays themselves when it holds
        every frame)."""
        total = int(bounds[-1])
        if total <= _CHAIN_MAX_FRAMES:
            return data, bounds
        idx, new_bounds = [], [0]
        for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist()):
            w = max(2 * self.n_states, int(np.ceil((b - a) * _CHAIN_MAX_FRAMES / total)))
            w = min(w, b - a)
            off = a + int(rng.integers(0, b - a - w + 1))
            idx.append(np.arange(off, off + w))
            new_bounds.append(new_bounds[-1] + w)
        idx = np.concatenate(idx)
        window = {k: v[idx] for k, v in data.items()
                  if not k.startswith("_") and isinstance(v, np.ndarray) and len(v) == total}
        return window, np.array(new_bounds)

    def _params_from_states(self, state, spans, data):
        """First-fit parameters from a hard state path over all frames (``spans`` = sequences):
        emissions by the component's first fit, self-loops from the runs, π from branch entries."""
        M, N, K = self.n_branches, self.n_states, self.n_total
        T = len(state)
        R = np.zeros((T, K))
        R[np.arange(T), state] = 1.0
        stay = np.zeros(K)
        entries = np.zeros(M)
        for a, b in spans:
            s = state[a:b]
            same = s[1:] == s[:-1]
            np.add.at(stay, s[:-1][same], 1.0)
            br = s // N
            np.add.at(entries, br[np.r_[True, br[1:] != br[:-1]]], 1.0)
        occ = np.bincount(state, minlength=K).astype(float)
        selfloop = np.clip(stay / np.maximum(occ, 1.0), _MIN_INIT_STAY, 0.95)
        entry = (entries + 1.0) / (entries + 1.0).sum()
        params = {"selfloop": selfloop, "entry": entry}
        params.update(self._m_step_emission(R, data, shrink=True))
        return params

    # ---- moves after convergence (issue 9: a stronger start where it pays) -----------------
    def _viterbi_segments(self, params, data, bounds):
        """Viterbi segments ``(start, stop, branch)`` (global frame indices) and the state path."""
        self._set_params(params)
        src, dst = self.topology.edges
        log_a, log_start, log_end = self._log_edges(params["selfloop"], params["entry"])
        segs, paths = [], []
        for a, b in zip(bounds[:-1], bounds[1:]):
            lb = self._log_b_rows(data, a, b)
            path = self._backend.viterbi(lb, src, dst, log_a, log_start, log_end)[1]
            paths.append(path)
            segs.append([(s + a, e + a, m) for s, e, m in self.path_segments(path)])
        return segs, np.concatenate(paths)

    def _params_from_segments(self, segs, data, n_frames):
        """Initial parameters from a hard segmentation: each segment cut uniformly into N pieces
        assigned to its branch's states in order (as :meth:`_init_params` does with chunks)."""
        M, N, K = self.n_branches, self.n_states, self.n_total
        state = np.empty(n_frames, dtype=np.int64)
        pieces = np.zeros(K)
        counts = np.zeros(M)
        for seq in segs:
            for s, e, m in seq:
                cut = np.linspace(s, e, N + 1).round().astype(np.int64)
                for n in range(N):
                    state[cut[n]:cut[n + 1]] = m * N + n
                    pieces[m * N + n] += cut[n + 1] > cut[n]
                counts[m] += 1
        R = np.zeros((n_frames, K))
        R[np.arange(n_frames), state] = 1.0
        occ = R.sum(0)
        selfloop = np.clip(1.0 - pieces / np.maximum(occ, 1.0), _MIN_INIT_STAY, 0.98)
        entry = (counts + 1e-3) / (counts + 1e-3).sum()
        params = {"selfloop": selfloop, "entry": entry}
        params.update(self._m_step_emission(R, data, shrink=True))
        return params

    def _shift_move(self, segs, path, direction):
        """Move every branch boundary by one state: ``+1`` gives each segment's last-state frames to
        the next segment, ``-1`` each segment's first-state frames to the previous one (a model that
        put a pose shared by all branches at their ends instead of their starts, or vice versa)."""
        N = self.n_states
        out = []
        for seq in segs:
            seq = [list(x) for x in seq]
            for i in range(len(seq) - 1):
                a, b = seq[i], seq[i + 1]
                if direction > 0:
                    cut = b[0]
                    while cut - 1 > a[0] and path[cut - 1] % N == N - 1:
                        cut -= 1
                else:
                    cut = a[1]
                    while cut + 1 < b[1] and path[cut] % N == 0:
                        cut += 1
                a[1] = b[0] = cut
            out.append([tuple(x) for x in seq])
        return out

    def _merge_split_move(self, segs, data, i, j, k, rng):
        """Merge branch j into branch i and split branch k in two (k and j) by 2-means on its
        segments' summaries (Ueda et al. 2000's split-and-merge, at the level of segments)."""
        flat = [(s, e, m) for seq in segs for (s, e, m) in seq]
        mine = [c for c, (s, e, m) in enumerate(flat) if m == k]
        if len(mine) < 2:
            return None
        N = self.n_states
        pieces = np.array([np.linspace(flat[c][0], flat[c][1], N + 1).round() for c in mine], dtype=np.int64)
        pieces = np.maximum.accumulate(pieces, axis=1)
        ok = (np.diff(pieces, axis=1) > 0).all(1)
        if ok.sum() < 2:
            return None
        summ = np.zeros((len(mine), 1))
        summ_ok = self._chunk_summaries_any(data, pieces[ok])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _, lab = kmeans2(summ_ok, 2, minit="++", seed=rng)
        side = np.zeros(len(mine), dtype=np.int64)
        side[ok] = lab
        new_of = {c: (j if side[q] else k) for q, c in enumerate(mine)}
        out, c = [], 0
        for seq in segs:
            row = []
            for s, e, m in seq:
                row.append((s, e, new_of.get(c, i if m == j else m)))
                c += 1
            out.append(row)
        if not any(m == j for seq in out for _, _, m in seq):
            return None
        del summ
        return out

    def _segment_summaries(self, segs, data, m):
        """N-piece summaries of branch m's segments (those of at least N frames)."""
        N = self.n_states
        rows = [np.linspace(s, e, N + 1).round().astype(np.int64)
                for seq in segs for s, e, b in seq if b == m and e - s >= N]
        return None if len(rows) < 3 else self._chunk_summaries_any(data, np.array(rows))

    def _split_gain(self, segs, data, m, rng):
        """Scatter of branch m's segment summaries that 2-means removes (0 if too few segments).

        Absolute, not the fraction of the branch's scatter: a branch that holds two patterns has
        about twice the segments of one that holds one, and on the prosody generator (seed 9) the
        fraction ranked such a double branch last of five (0.30 against 0.37–0.61) while the
        absolute scatter removed ranked it first (738 against 383–581)."""
        summ = self._segment_summaries(segs, data, m)
        if summ is None:
            return 0.0
        sse1 = ((summ - summ.mean(0)) ** 2).sum()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cent, lab = kmeans2(summ, 2, minit="++", seed=rng)
        sse2 = ((summ - cent[lab]) ** 2).sum()
        return float(sse1 - sse2)

    def _chunk_summaries_any(self, data, pieces):
        """:meth:`_chunk_summaries` for pieces that need not tile the data."""
        return self._emission.loose_summaries(data, pieces)

    def _move_candidates(self, params, gamma, segs, path, data, bounds, rng):
        """Candidate restarts from the converged model's segmentation, most promising first.

        Merge–split ranking (issue 9): a pair holding a nearly empty branch (under a quarter of its
        fair share of the frames) ranks first, the empty one re-used for the split; then pairs by
        Ueda's posterior overlap. Every branch (but nearly empty ones) is a split candidate, ranked
        by :meth:`_split_gain`; the (split, pair) combinations are tried in order of rank sum, so the
        best pairs of several splits come before the worse pairs of the first. Measured on the 5 × 5
        prosody generator (4 chain-start restarts, 10 seeds): 8 of 10 recovered with the earlier
        order (the two best splits, each with all its pairs), 10 of 10 with this one."""
        cands = []
        if "shift" in self.moves:
            cands += [("shift+1", self._shift_move(segs, path, +1)), ("shift-1", self._shift_move(segs, path, -1))]
        if "merge_split" in self.moves and self.n_branches >= 3:
            M, N = self.n_branches, self.n_states
            # Ueda's merge criterion: the overlap of the two branches' posterior occupancies
            # (normalised), from the converged model's last E-step
            G = gamma.reshape(len(gamma), M, N).sum(2)
            J = G.T @ G
            d = np.sqrt(np.maximum(np.diag(J), 1e-300))
            J = J / d[:, None] / d[None, :]
            # a branch with under a quarter of its fair share of the frames is nearly empty: merging
            # it away costs nothing, so its pairs rank first (issue 9: on the 5 × 5 prosody generator a
            # converged fit held two true branches in one model branch beside a branch of 7 frames,
            # and the free "merge the empty branch, split the double one" was never tried because
            # the 8 candidates went to the first split's pairs)
            share = G.sum(0) / max(G.sum(), 1e-300)
            tiny = share < 0.25 / M
            # (a, b): b is merged into a and then re-used for the split, so b is the nearly empty one
            pairs = sorted(((not (tiny[a] or tiny[b]), -J[a, b]) + ((b, a) if tiny[a] and not tiny[b] else (a, b))
                            for a in range(M) for b in range(a + 1, M)))
            # split criterion: the branch whose segments fall most clearly into two groups (the SSE
            # that 2-means on its segments' N-piece summaries removes): a branch that holds two patterns
            gains = np.array([self._split_gain(segs, data, m, rng) for m in range(M)])
            splits = [int(m) for m in np.argsort(-gains, kind="stable") if not tiny[m]]
            # candidates ranked by (split rank + pair rank): the best pairs of several splits come
            # before the worse pairs of the first
            combos = sorted((si + pi, si, pi) for si, kk in enumerate(splits)
                            for pi, (_, _, a, b) in enumerate(p for p in pairs if kk not in p[2:]))
            tried = 0
            for _, si, pi in combos:
                if tried >= self.n_moves:
                    break
                kk = splits[si]
                _, _, a, b = [p for p in pairs if kk not in p[2:]][pi]
                new = self._merge_split_move(segs, data, a, b, kk, rng)
                if new is not None:
                    cands.append((f"merge{a}{b}-split{kk}", new))
                    tried += 1
        return cands

    def _refine(self, run, data, bounds, rng, log):
        """Greedy moves after convergence: each candidate runs ``n_screen`` EM iterations; one that
        then beats the current model continues to the end and replaces it if its final
        log-likelihood is higher. Rounds repeat until no candidate wins (at most 6).

        Not done (measured, issue 9): dropping a candidate early when it trails the current model by
        more than its last EM gain times the screening iterations left halved the moves' cost on
        the paper-scale demo but lost an accepted move on the prosody generator (seed 6: agreement
        0.86 instead of 1.0) — a candidate's gains can grow while EM re-sorts its branches."""
        n_frames = int(bounds[-1])
        screen = 8 if self.n_screen >= self.max_iter else max(1, self.n_screen)
        for _ in range(_MOVE_ROUNDS):
            current = run["monitor"][-1]
            segs, path = self._viterbi_segments(run["params"], data, bounds)
            won = False
            gamma = run["stats"]["gamma"]
            for name, new in self._move_candidates(run["params"], gamma, segs, path, data, bounds, rng):
                cand = self._em_start(self._params_from_segments(new, data, n_frames), data, bounds)
                cand = self._em(cand, data, bounds, rng, screen)
                entry = {"move": name, "ll_after_screen": float(cand["monitor"][-1]), "ll_final": None}
                if cand["monitor"][-1] > current:
                    cand = self._em(cand, data, bounds, rng, self.max_iter)
                    entry["ll_final"] = float(cand["monitor"][-1])
                log.append(entry)
                entry["n_iter"] = len(cand["monitor"]) - 1
                if cand["monitor"][-1] > current + self.tol * n_frames:
                    run, won = cand, True
                    entry["accepted"] = True
                    break
            if not won:
                break
        return run

    # ---- EM ------------------------------------------------------------------------------------
    def _e_step(self, params, data, bounds):
        self._set_params(params)
        src, dst = self.topology.edges
        log_a, log_start, log_end = self._log_edges(params["selfloop"], params["entry"])
        log_b = self._log_b(data["X"], data=data)
        T, K = log_b.shape
        gamma = np.empty((T, K))
        xi = np.zeros(len(src))
        start = np.zeros(K)
        end = np.zeros(K)
        total = 0.0
        spans = list(zip(bounds[:-1], bounds[1:]))
        if self.backend == "numba":
            # γ straight into its rows of the (T, K) array; log_b, dead after the forward pass,
            # is the scratch space (no further (T, K) allocation)
            def fw(ab):
                try:
                    return self._backend.forward_pass(
                        log_b[ab[0]:ab[1]], src, dst, log_a, log_start, log_end,
                        out=gamma[ab[0]:ab[1]], work=log_b[ab[0]:ab[1]])
                except ScratchOverwritten:  # rare: the log-space fallback needs this sequence's log_b again
                    fresh = self._log_b_rows(data, ab[0], ab[1])
                    return self._backend.forward_pass(fresh, src, dst, log_a, log_start, log_end,
                                                      out=gamma[ab[0]:ab[1]])
            with _blas_one_thread():
                results = self._forward_then_backward(fw, spans, self._threads(), data)
        else:
            fb = lambda ab: (*self._backend.forward_backward(log_b[ab[0]:ab[1]], src, dst, log_a, log_start,
                                                              log_end), None)
            results = self._map(fb, spans, self._threads())
        moments = None
        for (a, b), (ll, g, x, mom) in zip(spans, results):  # summed in sequence order: same for any n_jobs
            if mom is not None:
                moments = mom if moments is None else moments + mom
            total += ll
            if self.backend != "numba":
                gamma[a:b] = g
            xi += x
            start += g[0]
            end += g[-1]
        # the parameters are kept for the rare dead-state re-initialisation (it recomputes log_b)
        return total, {"gamma": gamma, "xi": xi, "start": start, "end": end, "params": params,
                       "moments": moments}

    def _m_step_trans(self, params, stats):
        topo = self.topology
        M, K = self.n_branches, self.n_total
        xi = stats["xi"]
        stay = xi[:K]
        leave = np.zeros(K)
        leave[~topo.is_last] = xi[topo.advance_slice]
        R = xi[topo.reentry_slice].reshape(M, M)
        leave[topo.last_states] = R.sum(1) + (stats["end"][topo.last_states] if self.end == "final" else 0.0)
        den = stay + leave
        selfloop = np.where(den > 0, stay / np.where(den > 0, den, 1.0), params["selfloop"])
        entry_counts = stats["start"][topo.first_states] + R.sum(0)
        entry = entry_counts / entry_counts.sum() if entry_counts.sum() > 0 else params["entry"]
        return selfloop, entry

    def _m_step_emission(self, R, data, shrink=False, stats=None):
        """Emission M-step from responsibilities R (T, K) (the component's ``m_step``); ``shrink``
        blends in pooled statistics (first fit from a hard assignment). ``stats``, when given,
        supplies the E-step's Gaussian moments and receives ``stats["Nk"]`` (for :meth:`_reinit_dead`)."""
        return self._emission.m_step(R, data, shrink=shrink, stats=stats)

    def _reinit_dead(self, params, stats, data, rng):
        """Re-seed states with < _DEAD expected frames from the worst-explained frames; returns count."""
        Nk = stats["Nk"] if "Nk" in stats else stats["gamma"].sum(0)
        dead = np.flatnonzero(Nk < _DEAD)
        if dead.size == 0:
            return 0
        self._set_params(stats["params"])  # the E-step's model: how well it explained each frame
        best_fit = self._log_b(data["X"], data=data).max(1)
        worst = np.argsort(best_fit)[: max(len(dead), len(best_fit) // 100)]
        picks = rng.choice(worst, size=len(dead), replace=len(worst) < len(dead))
        init_stay = float(np.median(params["selfloop"]))
        for k, t in zip(dead, picks):
            params["selfloop"][k] = init_stay
            self._emission.reseed(params, k, t, data, rng)
        # a branch blocked by a self-loop of exactly 1 would keep the states behind it dead
        params["selfloop"] = np.minimum(params["selfloop"], 1.0 - 1e-6)
        return len(dead)

    def _em_start(self, params, data, bounds):
        """A restart's EM state after the E-step of its initial model (``monitor`` entry 0)."""
        ll, stats = self._e_step(params, data, bounds)
        return {"params": params, "stats": stats, "monitor": [ll], "converged": False, "reinit": []}

    def _em(self, run, data, bounds, rng, until):
        """Continue EM on ``run`` (in place) until ``until`` M-steps in all or convergence."""
        n_frames = bounds[-1]
        params, stats, monitor = run["params"], run["stats"], run["monitor"]
        for it in range(len(monitor), until + 1):
            if run["converged"]:
                break
            selfloop, entry = self._m_step_trans(params, stats)
            params = {"selfloop": selfloop, "entry": entry}
            params.update(self._m_step_emission(stats["gamma"], data, stats=stats))
            revived = self._reinit_dead(params, stats, data, rng)
            if revived:
                run["reinit"].append(it)
            ll, stats = self._e_step(params, data, bounds)
            monitor.append(ll)
            if not revived and (monitor[-1] - monitor[-2]) < self.tol * n_frames:
                run["converged"] = True
        run["params"], run["stats"] = params, stats
        return run

    # ================================================================== inference
    def score(self, X) -> float:
        """Total log-likelihood log P(X | Λ) (forward algorithm), summed over sequences.

        Parameters
        ----------
        X : ndarray, shape (T, D) (or (T, S) labels), or list of them
        """
        self._check_fitted()
        src, dst, log_a, log_start, log_end = self.edge_list()
        total = 0.0
        for x in self._to_list(X):
            x, cols = self._validate_one(x)
            total += self._backend.forward_backward(self._log_b(x, cols), src, dst, log_a, log_start, log_end)[0]
        return float(total)

    def decode(self, X, streams=None):
        """Viterbi state path (eq. 4) of one sequence.

        Parameters
        ----------
        X : ndarray, shape (T, D) features, or (T, S) integer labels
        streams : sequence of int, optional
            Categorical only: decode with the emissions of these streams only (the other streams are
            marginalised: their factors sum to 1). ``X`` may then hold all S columns (the others are
            ignored) or exactly ``len(streams)`` columns in the order of ``streams``.

        Returns
        -------
        log_prob : float
            log P(best path, X).
        state_path : ndarray, shape (T,), int64
            States k = m·N + n.
        """
        self._check_fitted()
        X, cols = self._validate_one(X, streams)
        src, dst, log_a, log_start, log_end = self.edge_list()
        return self._backend.viterbi(self._log_b(X, cols), src, dst, log_a, log_start, log_end)

    def branch_labels(self, X, streams=None) -> np.ndarray:
        """Frame labels ℓ_t (eq. 6): the branch of the Viterbi state at each frame, shape (T,), int64."""
        return self.decode(X, streams)[1] // self.n_states

    def path_segments(self, path) -> list[tuple[int, int, int]]:
        """Segments ``(start, stop, branch)`` (stop exclusive) of a state path.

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

    def segments(self, X, streams=None) -> list[tuple[int, int, int]]:
        """Viterbi segmentation of one sequence into ``(start, stop, branch)`` (stop exclusive)."""
        return self.path_segments(self.decode(X, streams)[1])

    def most_likely_symbols(self, state_path, stream: int = 0) -> np.ndarray:
        """argmax_v P(x_stream = v | s_t) along a state path (synthesis step iii), shape (T,), int64."""
        self._check_fitted("categorical")
        if not 0 <= int(stream) < len(self.emissionprob_):
            raise ModelError(f"stream must be in 0..{len(self.emissionprob_) - 1}, got {stream!r}")
        path = np.asarray(state_path, dtype=np.int64)
        if path.size and (path.min() < 0 or path.max() >= self.n_total):
            raise ModelError(f"state_path holds states outside 0..{self.n_total - 1}")
        return np.argmax(self.emissionprob_[int(stream)], axis=1)[path]

    # ================================================================== sampling
    def _emit(self, states, rng):
        return self._emission.sample(states, rng)

    def sample_branch(self, m: int, n_frames: int, rng: np.random.Generator):
        """A path through branch m with exactly ``n_frames`` frames, and emissions along it (§4 iv).

        The dwell times d_1..d_N ≥ 1 (Σ d_n = n_frames) are drawn from the product of the states'
        geometric dwell distributions conditioned on the total, P(d) ∝ Π_n a_n^(d_n − 1), exactly:
        a backward table g(n, r) = g(n+1, r−1) + a_n g(n, r−1) (total weight of finishing states
        n..N−1 in r frames, log domain) lets each frame choose "stay" or "advance" with its exact
        conditional probability.

        Parameters
        ----------
        m : int
            Branch index 0..M−1.
        n_frames : int
            Exact length L ≥ N.
        rng : numpy.random.Generator

        Returns
        -------
        states : ndarray, shape (L,), int64
            Non-decreasing states m·N .. m·N + N − 1, each visited at least once.
        emissions : ndarray, shape (L, D) float (Gaussian, data units) or (L, S) int (categorical)
        """
        self._check_fitted()
        if not 0 <= int(m) < self.n_branches:
            raise ModelError(f"branch m must be in 0..{self.n_branches - 1}, got {m!r}")
        N, L = self.n_states, int(n_frames)
        if L < N:
            raise ModelError(f"n_frames={n_frames} is shorter than a branch (n_states={N}): need n_frames >= {N}")
        with np.errstate(divide="ignore"):
            la = np.log(self.selfloop_[m * N:(m + 1) * N])
        states = m * N + _sample_branch_states(la, L, rng.random(L))
        return states, self._emit(states, rng)

    def sample(self, n_frames: int, rng: np.random.Generator):
        """Free-running sample of ``n_frames`` frames (the end constraint is ignored: the last segment
        may be cut short).

        Returns
        -------
        X : ndarray, shape (n_frames, D) or (n_frames, S)
        states : ndarray, shape (n_frames,), int64
        """
        self._check_fitted()
        if int(n_frames) < 1:
            raise ModelError(f"n_frames must be >= 1, got {n_frames!r}")
        N = self.n_states
        states = np.empty(int(n_frames), dtype=np.int64)
        k = N * int(rng.choice(self.n_branches, p=self.branch_entry_))
        for t in range(len(states)):
            states[t] = k
            if rng.random() >= self.selfloop_[k]:
                k = k + 1 if k % N != N - 1 else N * int(rng.choice(self.n_branches, p=self.branch_entry_))
        return self._emit(states, rng), states

    # ================================================================== persistence
    def _hyper(self):
        return {
            "n_branches": self.n_branches, "n_states": self.n_states, "emission": self.emission,
            "covariance": self.covariance, "n_symbols": self.n_symbols, "stream_weights": self.stream_weights,
            "n_init": self.n_init, "max_iter": self.max_iter, "n_screen": self.n_screen, "n_jobs": self.n_jobs,
            "n_keep": self.n_keep, "moves": list(self.moves), "n_moves": self.n_moves,
            "tol": self.tol, "covar_floor": self.covar_floor,
            "pseudocount": self.pseudocount, "backend": self.backend,
            "random_state": self.random_state if isinstance(self.random_state, (int, type(None))) else None,
            "end": self.end, "init_method": self.init_method,
        }

    def save(self, path) -> None:
        """Write ``<path>.npz`` (arrays) and ``<path>.json`` (hyper-parameters, version, shapes); no pickle."""
        self._check_fitted()
        path = Path(path)
        arrays = {"selfloop": self.selfloop_, "branch_entry": self.branch_entry_,
                  "monitor": np.asarray(self.monitor_, dtype=np.float64)}
        arrays.update(self._emission.to_arrays())
        meta = {
            "class": "ParallelHMM", "version": FORMAT_VERSION, "hyper_parameters": self._hyper(),
            "n_features": int(self._n_features), "converged": bool(self.converged_),
            "reinit_iterations": [int(i) for i in self.reinit_iterations_],
            "restarts": getattr(self, "restarts_", []),
            "shapes": {k: list(v.shape) for k, v in arrays.items()},
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path.with_name(path.name + ".npz"), **arrays)
        path.with_name(path.name + ".json").write_text(json.dumps(meta, indent=2))

    @classmethod
    def load(cls, path) -> "ParallelHMM":
        """Read a model written by :meth:`save`; validates class, version and every array's shape."""
        path = Path(path)
        jpath, npath = path.with_name(path.name + ".json"), path.with_name(path.name + ".npz")
        for p in (jpath, npath):
            if not p.is_file():
                raise ModelError(f"model file {p} is missing: save(path) writes {jpath.name} and {npath.name}")
        try:
            meta = json.loads(jpath.read_text())
        except json.JSONDecodeError as exc:
            raise ModelError(f"{jpath} is not valid JSON: {exc}") from exc
        if meta.get("class") != "ParallelHMM" or meta.get("version") not in _LOADABLE_VERSIONS:
            raise ModelError(f"{jpath} holds {meta.get('class')!r} version {meta.get('version')!r}, "
                             f"expected 'ParallelHMM' version {' or '.join(map(str, _LOADABLE_VERSIONS))}")
        try:
            hyper = dict(meta["hyper_parameters"])
            if meta["version"] == 1:
                hyper.setdefault("end", "final")  # version 1 knew only the final-state end
            model = cls(**hyper)
        except (TypeError, KeyError) as exc:
            raise ModelError(f"{jpath}: bad hyper_parameters ({exc})") from exc
        with np.load(npath, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        shapes = meta.get("shapes", {})
        if set(shapes) != set(arrays) or any(list(arrays[k].shape) != shapes[k] for k in arrays):
            raise ModelError(f"{npath} does not match the shapes recorded in {jpath}: the files are out of step")
        K, M, D = model.n_total, model.n_branches, int(meta["n_features"])
        for k, shp in {"selfloop": (K,), "branch_entry": (M,)}.items():
            if k not in arrays or arrays[k].shape != shp:
                raise ModelError(f"{npath}: array {k!r} should have shape {shp}, "
                                 f"got {None if k not in arrays else arrays[k].shape}")
        model._n_features = D
        params = {"selfloop": arrays["selfloop"], "entry": arrays["branch_entry"]}
        params.update(model._emission.from_arrays(arrays, K, D, npath))
        model._set_params(params)
        model.monitor_ = arrays["monitor"].tolist()
        model.converged_ = bool(meta.get("converged", False))
        model.n_iter_ = len(model.monitor_) - 1
        model.reinit_iterations_ = list(meta.get("reinit_iterations", []))
        model.restarts_ = list(meta.get("restarts", []))
        model._fitted = True
        return model
