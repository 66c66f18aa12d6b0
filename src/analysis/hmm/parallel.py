"""Parallel HMMs of §3: Stage-I pattern models Λ_g, Λ_p (Gaussian) and the Stage-II joint model Γ_gp
(categorical, multi-stream).

One class, :class:`ParallelHMM`, covers both stages: M left-to-right branches of N emitting states
between a non-emitting start and end state (§3.1), folded exactly into start/end/transition weights by
:class:`analysis.hmm.topology.ParallelTopology`. Parameters are the per-state self-loop probabilities
and one shared branch-entry distribution π; every other transition is a structural zero and stays
exactly zero through EM. The pieces, one module each:

- inference (forward–backward, Viterbi): a backend of :mod:`analysis.hmm.backends`;
- the emission family (densities, emission M-step, sampling, arrays): a component of
  :mod:`analysis.hmm.emissions`;
- the E- and M-step over (parameters, data, bounds): :mod:`analysis.hmm.em`;
- the starts (chunks, chains): :mod:`analysis.hmm.init`; the merge–split moves:
  :mod:`analysis.hmm.moves`; the restarts and their records: :mod:`analysis.hmm.restarts`;
- state paths for synthesis: :mod:`analysis.hmm.sampling`.

This module owns the estimator: hyper-parameters, the fit that wires the pieces together,
decoding, sampling and persistence.

Issue 9 in short: a sequence may end in any state (``end="censored"``, the default; a recording is
cut wherever the speaker happened to be); restarts draw everything from their own seeds and are
recorded in ``restarts_``; split-and-merge moves follow (``moves_``; since issue 23 the restarts
are screened by short runs and only the best runs to the end); ``fit(X, init="given")`` is the public warm start. Issue 21: moves at the level of
states (within-branch merge–split, rest frames shared at branch boundaries) can follow too, so that
the fit reaches the planted truth's basin, not only its branches (the default ``moves``).
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from analysis.core.errors import ModelError
from analysis.hmm import restarts as _restarts
from analysis.hmm.backends import get_backend
from analysis.hmm.em import EM, log_edges, row_mapper, thread_count
from analysis.hmm.emissions import make_emission
from analysis.hmm.init import INIT_METHODS
from analysis.hmm.moves import MOVES
from analysis.hmm.sampling import free_path, segment_paths
from analysis.hmm.topology import ParallelTopology

__all__ = ["ParallelHMM"]

FORMAT_VERSION = 2  # 2: hyper-parameter ``end``; a version-1 file implies end="final"
_LOADABLE_VERSIONS = (1, 2)
_END_RULES = ("censored", "final")


class ParallelHMM:
    """Parallel left-to-right HMM Λ (§3.1) with Gaussian or multi-stream categorical emissions.

    Λ = {π, a_k, b_k}: M branches λ_1..λ_M of N left-to-right states each, between a non-emitting
    start state (which enters branch m with probability π_m) and a non-emitting end state (reached
    from a branch's last state, whose exit re-enters a branch through the same π). Stage I fits
    one Λ per modality (Λ_g on head-motion features f^g, Λ_p on prosody features f^p, Gaussian
    b_k); a branch is then an elementary pattern and its Viterbi segments are the frame labels
    (eq. 6). Stage II fits Γ_gp on the two label streams (multi-stream categorical b_k, §3.2).
    EM on Λ has many local optima, so a fit runs several restarts from two kinds of start and
    then tries split-and-merge moves (issue 9; the measurements behind every default are in
    ``bench/README.md``, HMM history).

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
        whose initial model duplicates an earlier one's is redrawn. By default the restarts are
        screened by short runs (Biernacki, Celeux & Govaert 2003): only the ``n_keep`` best after
        ``n_screen`` iterations continue to the end, and the moves follow from the best of those.
        ``n_screen >= max_iter`` runs every restart to the end instead (the highest final
        log-likelihood wins, so ``n_init = k`` never ends below the best of its k restarts run
        alone). Restart i starts as ``init_method`` says (by default even restarts from the chain
        start, odd ones from chunks; ``restarts_[i]["init"]``), so restart i alone is
        ``ParallelHMM(..., n_init=1, random_state=seed_i, init_method=restarts_[i]["init"])``.
        Choice: screening by default since issue 23 (``n_screen = 8``, ``n_keep = 1``): the moves
        after the kept restart do most of the work; a short run's leader was usually the best final
        restart, and where it was not, the fit after the moves ended as often above as below the
        fit with every restart run to the end; the planted recovery held; it saves about two
        thirds of the restarts' iterations (``bench/README.md``, "Stage-I fit: issue 23's
        choices"). The price: ``restarts_`` holds one final log-likelihood, so
        :meth:`optimum_hits` says little; ``n_screen >= max_iter`` to see the spread. ``n_init = 3``
        (chain, chunk, chain starts) with the merge–split moves is the smallest that recovers
        the planted generators of :mod:`analysis.hmm.planted`, and both kinds of start are needed.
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
        recordings at gesture boundaries, and ``"final"`` bends the last segment's Viterbi path.
        The numba backend redoes a sequence in log space when its scaled pass finds no end mass,
        so ``"final"`` raises only when no path exists at all. Files saved before this option
        existed (format version 1) load with ``"final"``, their behaviour then. The start is not
        censored: a sequence starts at a branch's first state (§3.1).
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
        1), else the CPUs the process may use (:func:`analysis.core.threads.available_cpus`); other
        backends always use 1. BLAS is held to one thread during the passes and the M-step
        product (threadpoolctl, when installed).
    n_screen : int
        EM iterations every restart gets before the best are chosen (ignored when ``n_init == 1``);
        also the short run of each move candidate (8 when ``n_screen >= max_iter``). Default 8
        (see ``n_init``). ``n_screen >= max_iter`` runs every restart to the end and keeps the best
        final log-likelihood; a restart that converges during screening competes with its final
        value.
    n_keep : int
        With screening: how many of the best screened restarts continue to the end (the best final
        log-likelihood among them wins).
    moves : tuple of {"states", "rest_states", "merge_split", "shift"}
        Moves tried after the kept restart converged (:mod:`analysis.hmm.moves`), candidates of a
        round in this order (whatever the order of the tuple): ``"merge_split"`` (below), then
        ``"states"`` (Gaussian only, issue 21) — in every branch, merge two
        neighbouring states and split another in time where that raises the hard log-likelihood
        of the Viterbi path (:func:`analysis.hmm.moves.state_move`; EM cannot move a state past
        its neighbours, and a fit from a hard segmentation ends with states squeezed to one frame
        beside states spanning several planted ones); ``"rest_states"`` (Gaussian, two states per branch or more) — four
        candidates that move the frames at branch boundaries between the branch that ends and the
        one that starts (half or all of a boundary's first- or last-state run,
        :func:`analysis.hmm.moves.rest_state_move`): a model that keeps the rest pose of gestures
        that leave from and return to it at one end of its branches only. Both start EM from the
        new state path. Choice: all three by default (issue 21): they reach the planted truth's
        likelihood on gestures that start and end at rest (``bench/README.md``, HMM recovery);
        after a state-level winner a round tries only state-level candidates, then the
        branch-level ones once more, which keeps the paper-scale Λ_g fit within its budget.
        ``"merge_split"`` — Ueda et al. (2000)'s split-and-merge at the level of Viterbi segments:
        merge two branches and split a third in two, refit from that hard segmentation;
        ``n_moves`` candidates per round (ranking in :func:`analysis.hmm.moves.move_candidates`),
        each screened for ``n_screen`` iterations (8 when ``n_screen >= max_iter``), the first that
        beats the current model after that continues to the end and replaces it if its final
        log-likelihood is higher; rounds repeat (at most 6, 10 with the state-level moves) while one wins; ``moves_`` records
        every candidate. ``"shift"`` — move every branch boundary by one state (a pose shared by
        all branches put at their ends instead of their starts); not a default: where branches
        share a start pose, that pose's owner is decided by dwell times alone, and the shift raised
        the likelihood while lowering the agreement with the planted branches.
    n_moves : int
        Merge-split candidates per round. Choice: 4 (an accepted move was always among a round's
        first 4 candidates; more cost 8 EM iterations each and recovered nothing more).
    init_method : {None, "alternate", "chains", "chunks"}
        How a restart starts (:mod:`analysis.hmm.init`). ``"chunks"``: k-means on chunks of N..2N
        frames, uniform state alignment. ``"chains"`` (Gaussian only): the frames clustered into
        M·N states by a sparse ergodic HMM, its transitions chained into branches.
        ``"alternate"``: chains for even restarts, chunks for odd ones (chunks for all with fewer
        than 100 training frames per state). ``None`` (default): ``"alternate"`` for Gaussian
        emissions, ``"chunks"`` for categorical ones (Γ_gp's few label combinations give nothing
        to cluster). Saved with the model; a file written before this option loads with the default.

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
    fps_ : float or None
        The frame rate of the training sequences (frames per second), as given to
        :meth:`fit` (``fps=``); None when not given (and for files saved before it existed).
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
    moves_ : list of dict
        The move candidates tried after the kept restart (see ``moves``); not saved.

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
        n_screen: int = 8,
        n_jobs: int | None = None,
        end: str = "censored",
        n_keep: int = 1,
        moves=("merge_split", "states", "rest_states"),
        n_moves: int = 4,
        init_method: str | None = None,
    ):
        self.topology = ParallelTopology(n_branches, n_states)
        if init_method is not None and init_method not in INIT_METHODS:
            raise ModelError(f"init_method must be None or one of {INIT_METHODS}, got {init_method!r}")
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
        if any(m not in MOVES for m in moves):
            raise ModelError(f"moves must be a subset of {MOVES}, got {moves!r}")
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
        self.n_branches = int(n_branches)
        self.n_states = int(n_states)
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
        # the emission family's component (analysis.hmm.emissions): densities, M-step, sampling, arrays
        self._emission = make_emission(emission, covariance=covariance, covar_floor=self.covar_floor,
                                       n_symbols=self.n_symbols, stream_weights=self.stream_weights,
                                       pseudocount=self.pseudocount)
        if init_method in ("chains", "alternate") and not self._emission.clusters_frames:
            raise ModelError("init_method='chains' clusters real-valued frames: it needs emission='gaussian' "
                             "(categorical models start from init_method='chunks')")
        self.init_method = init_method
        self.emission = emission
        self.backend = backend
        self.random_state = random_state
        self._backend = get_backend(backend)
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

    @property
    def n_features(self) -> int:
        self._check_fitted()
        return self._n_features

    @property
    def init_method_(self) -> str:
        """The initialisation a restart uses: ``init_method``, or its default for the emission family."""
        return self.init_method if self.init_method is not None else self._emission.default_init

    def edge_list(self):
        """``(src, dst, log_a, log_start, log_end)`` of the fitted model, as the backends take them."""
        self._check_fitted()
        src, dst = self.topology.edges
        return (src, dst, *log_edges(self.topology, self.end, self.selfloop_, self.branch_entry_))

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
        emission, model._n_features = model._emission.from_user(K, means=means, covars=covars,
                                                                emissionprob=emissionprob)
        params.update(emission)
        model._set_params(params)
        model.monitor_, model.converged_, model.n_iter_, model.reinit_iterations_ = [], False, 0, []
        model.restarts_ = []
        model.fps_ = None
        model._fitted = True
        return model

    # ================================================================== validation
    def _check_fitted(self, kind=None):
        if not self._fitted:
            raise ModelError("this ParallelHMM is not fitted yet: call fit(sequences) or ParallelHMM.load(path)")
        if kind is not None and self._emission.kind != kind:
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
        return self._emission.inference_view(X, streams, self._n_features,
                                             lambda x, n_cols: self._validate_seq(x, 0, n_cols))

    def _log_b(self, X, cols=None) -> np.ndarray:
        """log P(x_t | k), shape (T, K), of one sequence (inference on a fitted model)."""
        return self._emission.log_density(X, cols, None, mapper=row_mapper(self._threads()))

    def _threads(self) -> int:
        return thread_count(self.backend, self.n_jobs)

    def _engine(self, pool=None) -> EM:
        """The E- and M-step of this model's topology, emission component, backend and end rule."""
        return EM(self.topology, self._emission, self._backend, backend_name=self.backend, end=self.end,
                  tol=self.tol, jobs=self._threads(), pool=pool)

    # ================================================================== fitting
    def fit(self, sequences, init: str = "restarts", *, fps=None) -> "ParallelHMM":
        """Train with EM (Baum–Welch over the folded topology) on one array or a list of arrays.

        Parameters
        ----------
        sequences : ndarray, shape (T, D), or list of them
            Gaussian: real features (e.g. f^g in degrees, f^p on a unit scale). Categorical: integer
            labels, shape (T, S), one column per stream (Stage II: [gesture label, prosody label]).
        init : {"restarts", "given"}
            ``"restarts"``: the ``n_init`` restarts (see the class docstring).
            ``"given"``: a warm start — one EM run from the model's current parameters (set by
            :meth:`from_params`, :meth:`load` or an earlier ``fit``); ``n_init``, ``n_screen`` and
            ``random_state`` are then unused except for re-seeding dead states. ``restarts_`` holds
            that one run with ``seed = None``.
        fps : float, optional
            The frame rate of ``sequences`` (frames per second), recorded as ``fps_`` (and saved
            with the model) so that users of the model can check that their frames have the rate
            it was trained at. EM itself counts frames and does not use it. None: ``fps_ = None``.

        Returns
        -------
        self
        """
        if fps is not None:
            try:
                fps = float(fps)
            except (TypeError, ValueError):
                raise ModelError(f"fit(fps={fps!r}): fps must be a number (frames per second)") from None
            if not (np.isfinite(fps) and fps > 0):
                raise ModelError(f"fit(fps={fps!r}): fps must be a positive frame rate")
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
        self._n_features = X.shape[1]
        self._emission.setup(X)
        data = self._emission.prepare(X)
        bounds = np.concatenate([[0], np.cumsum(lengths)])
        jobs = self._threads()
        pool = ThreadPoolExecutor(jobs) if jobs > 1 else None  # one pool for the whole fit
        em = self._engine(pool)
        self.moves_ = []
        try:
            if given is None:
                best = _restarts.fit_restarts(
                    em, data, bounds, self.restart_seeds(), self.init_method_, max_iter=self.max_iter,
                    n_screen=self.n_screen, n_keep=self.n_keep, moves=self.moves, n_moves=self.n_moves,
                    moves_log=self.moves_)
            else:
                params = {"selfloop": given["selfloop"], "entry": given["entry"]}
                params.update(self._emission.from_given(given))
                best = _restarts.fit_given(em, params, data, bounds, self.random_state, max_iter=self.max_iter)
        finally:
            if pool is not None:
                pool.shutdown()
        self._set_params(best["params"])
        self.monitor_ = best["monitor"]
        self.converged_ = best["converged"]
        self.n_iter_ = len(best["monitor"]) - 1
        self.reinit_iterations_ = best["reinit"]
        self.restarts_ = best["restarts"]
        self.fps_ = fps
        self._fitted = True
        return self

    def optimum_hits(self) -> int:
        """How many restarts (run to the end) ended at the best final log-likelihood among them,
        within max(1 nat, 1e-5 relative): 1 means the optimum was found once only."""
        return _restarts.optimum_hits(getattr(self, "restarts_", []))

    def restart_seeds(self) -> list[int]:
        """The seeds of the ``n_init`` restarts that :meth:`fit` draws from ``random_state``.

        Each restart draws its chunk length, chunk phases, k-means++ seeding and dead-state
        re-seeding from its own generator ``numpy.random.default_rng(seed)``, so restart i alone is
        ``ParallelHMM(..., n_init=1, random_state=seeds[i])`` (run to the end). With ``n_init == 1``
        and an int ``random_state`` the seed is ``random_state`` itself; otherwise the seeds are
        drawn from ``numpy.random.SeedSequence(random_state).spawn(n_init)`` (a Generator
        ``random_state`` supplies the entropy: the same Generator state gives the same seeds)."""
        return _restarts.restart_seeds(self.random_state, self.n_init)

    def _given_params(self, X):
        """The current parameters in data units, checked against the new data (``fit(init="given")``)."""
        if not self._fitted:
            raise ModelError("fit(init='given') needs parameters: build the model with "
                             "ParallelHMM.from_params(...) or load/fit it first")
        if X.shape[1] != self._n_features:
            raise ModelError(f"fit(init='given'): the data has {X.shape[1]} columns, the given model "
                             f"{self._n_features}")
        p = {"selfloop": self.selfloop_.copy(), "entry": self.branch_entry_.copy()}
        p.update(self._emission.given_params())
        self.n_symbols = self._emission.fitted_n_symbols(self.n_symbols)  # categorical: keep the alphabets
        return p

    def _set_params(self, p):
        self.selfloop_ = p["selfloop"]
        self.branch_entry_ = p["entry"]
        self._emission.set_params(p)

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
        """Segments ``(start, stop, branch)`` (stop exclusive) of a state path
        (:meth:`analysis.hmm.topology.ParallelTopology.path_segments`): a new segment starts wherever
        the path re-enters a first state from a last state."""
        return self.topology.path_segments(path)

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
        return self.sample_runs([(0, n_frames, m)], rng, one_pass=True)

    def sample_run(self, m: int, n_frames: int, rng: np.random.Generator):
        """A path for a run of ``n_frames`` frames labelled branch m, and emissions along it (§4 iv):
        k ≥ 1 complete passes of branch m (each re-entry weighted π_m), passes and dwell times
        drawn exactly from the model given that every frame belongs to branch m
        (:func:`analysis.hmm.sampling.run_path`). A run of equal Viterbi labels holds every
        consecutive pass of its branch, so a run twice a pass long is mostly two passes, not one
        pass stretched in its slowest states (issue 21). Returns ``(states, emissions)`` as
        :meth:`sample_branch`."""
        return self.sample_runs([(0, n_frames, m)], rng)

    def sample_runs(self, segments, rng: np.random.Generator, one_pass: bool = False):
        """Runs ``(start, stop, m)`` (stop exclusive) each drawn as :meth:`sample_run` (``one_pass``:
        :meth:`sample_branch`) draws it, in order from one ``rng``: bit-identical to those calls, run by
        run. A run's draws (path uniforms, then emission noise) do not depend on what is drawn: they come
        first, then the paths and emissions in one pass each (synthesis draws thousands of runs a minute)."""
        self._check_fitted()
        seg = np.asarray(segments, dtype=np.int64).reshape(-1, 3)
        lengths, branches, N = (seg[:, 1] - seg[:, 0]).tolist(), seg[:, 2], self.n_states
        for m, L in zip(branches.tolist(), lengths):
            if not 0 <= m < self.n_branches:
                raise ModelError(f"branch m must be in 0..{self.n_branches - 1}, got {m!r}")
            if L < N:
                raise ModelError(f"n_frames={L} is shorter than a branch (n_states={N}): need n_frames >= {N}")
        if not lengths:
            raise ModelError("sample_runs needs at least one segment (start, stop, branch)")
        u, z = [], []
        for L in lengths:  # the draws in the order of the run-by-run calls
            u.append(rng.random(L))
            z.append(self._emission.noise(L, rng))
        states = segment_paths(self.selfloop_, self.branch_entry_, N, branches, lengths, np.concatenate(u),
                               one_pass=one_pass)
        return states, self._emission.from_noise(states, np.concatenate(z))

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
        states = free_path(self.selfloop_, self.branch_entry_, self.n_states, int(n_frames), rng)
        return self._emission.sample(states, rng), states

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
            "fps": getattr(self, "fps_", None),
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
        model.fps_ = meta.get("fps")  # files written before fit(fps=...) existed: None
        model._fitted = True
        return model
