"""Parallel HMMs of §3: Stage-I pattern models Λ_g, Λ_p (Gaussian) and the Stage-II joint model Γ_gp
(categorical, multi-stream).

One class, :class:`ParallelHMM`, covers both stages: M left-to-right branches of N emitting states
between a non-emitting start and end state (§3.1), folded exactly into start/end/transition weights by
:class:`analysis.hmm.topology.ParallelTopology`. Parameters are the per-state self-loop probabilities
and one shared branch-entry distribution π; every other transition is a structural zero and stays
exactly zero through EM. Inference (forward–backward, Viterbi) is delegated to a backend
(:mod:`analysis.hmm.backends`); this module owns the emissions, the initialisation and the M-step.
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

from ..errors import AnalysisWarning, ModelError
from .backends import get_backend
from .topology import ParallelTopology

__all__ = ["ParallelHMM"]

FORMAT_VERSION = 1
_LOG_2PI = np.log(2.0 * np.pi)
_DEAD = 1e-3  # a state whose expected occupancy falls below this many frames is re-initialised
_KMEANS_TRIES = 10  # k-means++ runs per initialisation (the lowest within-cluster SSE is kept)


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


@njit(cache=True, fastmath=False, nogil=True)
def _gauss_logpdf_chol(Xs, muT, LT, inv_diagT, const, out):
    """out[t, k] = const[k] − ½ |L_k⁻¹ (x_t − μ_k)|² by forward substitution.

    Xs (T, D); state-last layouts so that the innermost loops run over the states (contiguous, SIMD):
    muT (D, K) = μᵀ, LT (D, D, K) with LT[i, j, k] = L_k[i, j] (lower Cholesky factors),
    inv_diagT (D, K) = 1 / L_k[i, i]; const (K,); out (T, K) written in place.
    """
    T, D = Xs.shape
    K = muT.shape[1]
    z = np.empty((D, K))
    q = np.empty(K)
    for t in range(T):
        for k in range(K):
            q[k] = 0.0
        for i in range(D):
            x = Xs[t, i]
            for k in range(K):
                z[i, k] = x - muT[i, k]
            for j in range(i):
                for k in range(K):
                    z[i, k] -= LT[i, j, k] * z[j, k]
            for k in range(K):
                z[i, k] *= inv_diagT[i, k]
                q[k] += z[i, k] * z[i, k]
        for k in range(K):
            out[t, k] = const[k] - 0.5 * q[k]


@njit(cache=True, nogil=True)
def _standardise(X, mean, scale, full):
    """(Xs, Z): Xs = (X − mean) / scale, shape (T, D); Z = [1, Xs, Xs ⊗ Xs] per row, shape
    (T, 1 + D + D²) (``full``) or [1, Xs, Xs²], shape (T, 1 + 2D): the design of the Gaussian
    M-step's single matrix product R.T @ Z (counts, first and second moments)."""
    T, D = X.shape
    W = 1 + D + (D * D if full else D)
    Xs = np.empty((T, D))
    Z = np.empty((T, W))
    for t in range(T):
        Z[t, 0] = 1.0
        for i in range(D):
            v = (X[t, i] - mean[i]) / scale[i]
            Xs[t, i] = v
            Z[t, 1 + i] = v
        if full:
            for i in range(D):
                for j in range(D):
                    Z[t, 1 + D + i * D + j] = Xs[t, i] * Xs[t, j]
        else:
            for i in range(D):
                Z[t, 1 + D + i] = Xs[t, i] * Xs[t, i]
    return Xs, Z


_BLAS = []  # lazily: [threadpoolctl controller] or [None] when threadpoolctl is not installed


def _blas_one_thread():
    """Context in which BLAS runs on the calling thread only (threadpoolctl; a no-op without it).

    Choice: the M-step's products run single-threaded. Multi-threaded OpenBLAS leaves its worker
    threads spinning for a while after each call, and on a small machine they then compete with the
    E-step's own threads (measured on 2 cores: ~25% slower EM iterations); the products lose ~1 ms.
    """
    if not _BLAS:
        try:
            from threadpoolctl import ThreadpoolController
            _BLAS.append(ThreadpoolController())
        except ImportError:  # pragma: no cover - optional
            _BLAS.append(None)
    return contextlib.nullcontext() if _BLAS[0] is None else _BLAS[0].limit(limits=1, user_api="blas")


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
        Restarts from different initialisations. They are screened by short runs (Biernacki, Celeux
        & Govaert 2003, "short runs" strategy): each restart runs ``n_screen`` EM iterations, and only
        the one with the highest log-likelihood after them continues to ``max_iter`` / ``tol``.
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
    random_state : None, int or numpy.random.Generator
        Seed of the initialisation (k-means, chunking). Same int → identical fit.
    n_jobs : int or None
        Threads of the E-step with the numba backend: the Gaussian densities are computed in
        ``n_jobs`` row blocks and the sequences' forward and backward passes run concurrently (numba
        kernels that release the GIL; a sequence's backward pass, with its share of the Gaussian
        M-step product, is queued as soon as its forward pass ends). Results are identical for every
        ``n_jobs`` (per-sequence statistics are summed in sequence order). Choice: ``None`` =
        ``$ANALYSIS_HMM_THREADS`` when set (parameter sweeps run one cell per core with it set to
        1), else ``os.cpu_count()``; other backends always use 1. BLAS is held to one thread during the
        passes and the M-step product (threadpoolctl, when installed).
    n_screen : int
        EM iterations every restart gets before the best is chosen (ignored when ``n_init == 1``).
        Choice: default 8, so ``n_init`` restarts cost about ``n_init · n_screen + max_iter`` EM
        iterations instead of ``n_init · max_iter`` (2.4× fewer for 3 × 50). ``n_screen >= max_iter``
        runs every restart to the end and keeps the best final log-likelihood (the behaviour before
        screening existed); a restart that converges during screening competes with its final value.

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
    ):
        self.topology = ParallelTopology(n_branches, n_states)
        if emission not in ("gaussian", "categorical"):
            raise ModelError(f"emission must be 'gaussian' or 'categorical', got {emission!r}")
        if covariance not in ("full", "diag"):
            raise ModelError(f"covariance must be 'full' or 'diag', got {covariance!r}")
        for name, value in (("n_init", n_init), ("max_iter", max_iter), ("n_screen", n_screen)):
            if not isinstance(value, (int, np.integer)) or value < (1 if name == "n_init" else 0):
                raise ModelError(f"{name} must be a {'positive' if name == 'n_init' else 'non-negative'} integer, got {value!r}")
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
        """shape (K,): exit_m at last states, 0 elsewhere (end weight)."""
        self._check_fitted()
        return self.topology.edge_probs(self.selfloop_, self.branch_entry_)[2]

    @property
    def transmat_(self) -> np.ndarray:
        """shape (K, K): dense transition matrix (rows sum to 1; structural zeros are exactly 0)."""
        self._check_fitted()
        return self.topology.dense_transmat(self.selfloop_, self.branch_entry_)

    @property
    def means_(self) -> np.ndarray:
        self._check_fitted("gaussian")
        return self._mu * self.feature_scale_ + self.feature_mean_

    @property
    def covars_(self) -> np.ndarray:
        self._check_fitted("gaussian")
        s = self.feature_scale_
        return self._cov * s[None, :, None] * s[None, None, :]

    @property
    def n_features(self) -> int:
        self._check_fitted()
        return self._n_features

    def edge_list(self):
        """``(src, dst, log_a, log_start, log_end)`` of the fitted model, as the backends take them."""
        self._check_fitted()
        src, dst = self.topology.edges
        return (src, dst, *self.topology.log_edge_probs(self.selfloop_, self.branch_entry_))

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
        if self.emission == "gaussian":
            if not np.issubdtype(X.dtype, np.number) or np.iscomplexobj(X):
                raise ModelError(f"sequence {i} must hold real numbers, got dtype {X.dtype}")
            X = X.astype(np.float64)
            if not np.isfinite(X).all():
                bad = np.argwhere(~np.isfinite(X))[0]
                raise ModelError(f"sequence {i} has NaN or inf (first at frame {bad[0]}, column {bad[1]}): "
                                 "interpolate or drop those frames")
        else:
            if X.dtype.kind == "f":
                if not np.isfinite(X).all() or (X != np.round(X)).any():
                    raise ModelError(f"sequence {i} must hold integer labels, got non-integer values")
            elif X.dtype.kind not in "iu":
                raise ModelError(f"sequence {i} must hold integer labels, got dtype {X.dtype}")
            X = X.astype(np.int64)
            if (X < 0).any():
                raise ModelError(f"sequence {i} has negative labels: labels must be 0..n_symbols-1")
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
        """log P(x_t | k), shape (T, K); ``data`` = fit-time precomputations of the same X.

        With ``data`` (Gaussian), the result is written into the fit's buffer ``data["_log_b"]``,
        so it is valid until the next such call."""
        if self.emission == "gaussian":
            if data is None:
                Xs, out = (X - self.feature_mean_) / self.feature_scale_, None
            else:  # fit time: one (T, K) buffer per fit (log_b is dead after each E-step)
                Xs, out = data["Xs"], data.get("_log_b")
                if out is None:
                    out = data["_log_b"] = np.empty((Xs.shape[0], self.n_total))
            return self._gauss_logpdf(Xs, shift=np.log(self.feature_scale_).sum(), out=out)
        cols = list(range(len(self.emissionprob_))) if cols is None else cols
        out = np.zeros((X.shape[0], self.n_total))
        with np.errstate(divide="ignore"):
            for j, s in enumerate(cols):
                out += self._kappa[s] * np.log(self.emissionprob_[s]).T[X[:, j]]
        return out

    def _gauss_logpdf(self, Xs, shift=0.0, out=None) -> np.ndarray:
        """log N(x; μ_k, Σ_k) − ``shift`` in standardised coordinates, shape (T, K).

        Each state's Cholesky factor Σ_k = L_k L_kᵀ is computed once (numpy); a numba kernel then
        solves L_k z = x_t − μ_k by forward substitution for every frame and state and writes
        −½ D log 2π − Σ_i log L_k,ii − ½ zᵀz − shift straight into the (T, K) output (no (T, K, D)
        temporaries). ``shift`` = Σ_d log σ_d turns the density into data units. ``out`` (T, K),
        C-contiguous float64: where to write (default: a new array).
        """
        if self.covariance == "diag":
            L = np.zeros_like(self._cov)
            idx = np.arange(self._cov.shape[1])
            L[:, idx, idx] = np.sqrt(np.diagonal(self._cov, axis1=1, axis2=2))
        else:
            try:
                L = np.linalg.cholesky(self._cov)
            except np.linalg.LinAlgError as exc:  # pragma: no cover - the floor keeps Σ positive definite
                raise ModelError("a covariance is not positive definite: raise covar_floor") from exc
        diag = np.diagonal(L, axis1=1, axis2=2)
        D = L.shape[1]
        const = -0.5 * D * _LOG_2PI - np.log(diag).sum(1) - float(shift)
        T = Xs.shape[0]
        out = np.empty((T, L.shape[0])) if out is None else out
        args = (np.ascontiguousarray(self._mu.T), np.ascontiguousarray(L.transpose(1, 2, 0)),
                np.ascontiguousarray((1.0 / diag).T), const)
        Xs = np.ascontiguousarray(Xs, dtype=np.float64)
        jobs = self._threads()
        if jobs == 1 or T < 4096:
            _gauss_logpdf_chol(Xs, *args, out)
            return out
        cuts = np.linspace(0, T, jobs + 1).astype(np.int64)  # row blocks of out are contiguous
        self._map(lambda ab: _gauss_logpdf_chol(Xs[ab[0]:ab[1]], *args, out[ab[0]:ab[1]]),
                  list(zip(cuts[:-1], cuts[1:])), jobs)
        return out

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
        Z = data.get("Z") if self.emission == "gaussian" else None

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
        cap = os.environ.get("ANALYSIS_HMM_THREADS", "").strip()  # set by analysis.sweep's workers
        return int(cap) if cap.isdigit() and int(cap) > 0 else max(1, os.cpu_count() or 1)

    # ================================================================== fitting
    def fit(self, sequences) -> "ParallelHMM":
        """Train with EM (Baum–Welch over the folded topology) on one array or a list of arrays.

        Parameters
        ----------
        sequences : ndarray, shape (T, D), or list of them
            Gaussian: real features (e.g. f^g in degrees, f^p on a unit scale). Categorical: integer
            labels, shape (T, S), one column per stream (Stage II: [gesture label, prosody label]).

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
        rng = _as_rng(self.random_state)
        self._setup_emission_data(X)
        data = self._prepare(X)
        bounds = np.concatenate([[0], np.cumsum(lengths)])
        jobs = self._threads()
        self._pool = ThreadPoolExecutor(jobs) if jobs > 1 else None  # one pool for the whole fit
        try:
            best = self._fit_restarts(X, data, bounds, rng)
        finally:
            if self._pool is not None:
                self._pool.shutdown()
            self._pool = None
        self._set_params(best["params"])
        self.monitor_ = best["monitor"]
        self.converged_ = best["converged"]
        self.n_iter_ = len(best["monitor"]) - 1
        self.reinit_iterations_ = best["reinit"]
        self._fitted = True
        return self

    def _fit_restarts(self, X, data, bounds, rng):
        """Short-run screening of the ``n_init`` restarts, then the best one continued to the end."""
        best = None
        screen = min(self.n_screen, self.max_iter) if self.n_init > 1 else self.max_iter
        for _ in range(self.n_init):  # short runs: every restart gets `screen` EM iterations
            run = self._em(self._em_start(self._init_params(X, data, bounds, rng), data, bounds),
                           data, bounds, rng, screen)
            if best is None or run["monitor"][-1] > best["monitor"][-1]:
                best = run
        best = self._em(best, data, bounds, rng, self.max_iter)  # only the best one goes on
        best.pop("stats")
        return best

    # ---- per-fit data preparation --------------------------------------------------------
    def _setup_emission_data(self, X):
        self._n_features = X.shape[1]
        if self.emission == "gaussian":
            Xt = np.ascontiguousarray(X.T)  # row reductions: ~2x faster than axis-0 on (T, few)
            mean = Xt.mean(1)
            std = Xt.std(1)
            const = ~(std > 1e-12 * np.maximum(1.0, np.abs(mean)))
            if const.any():
                warnings.warn(
                    f"feature column(s) {np.flatnonzero(const).tolist()} are constant: their variance is "
                    f"floored at covar_floor={self.covar_floor} (scale 1 data unit); consider dropping them",
                    AnalysisWarning, stacklevel=3)
                std = np.where(const, 1.0, std)
            self.feature_mean_, self.feature_scale_ = mean, std
            return
        S = X.shape[1]
        if self.n_symbols is None:
            V = [int(X[:, s].max()) + 1 for s in range(S)]
        elif isinstance(self.n_symbols, int):
            V = [self.n_symbols] * S
        else:
            V = list(self.n_symbols)
            if len(V) != S:
                raise ModelError(f"n_symbols has {len(V)} entries but the data has {S} streams")
        for s in range(S):
            if V[s] < 1 or X[:, s].max() >= V[s]:
                raise ModelError(f"stream {s} has label {int(X[:, s].max())}, outside 0..{V[s] - 1} (n_symbols={V[s]})")
        self._V = V
        kappa = [1.0] * S if self.stream_weights is None else list(self.stream_weights)
        if len(kappa) != S or min(kappa) < 0:
            raise ModelError(f"stream_weights must be {S} non-negative numbers, got {self.stream_weights!r}")
        self._kappa = np.array(kappa)

    def _prepare(self, X):
        """Fit-time data in the form the M-step wants (standardised features or one-hot labels)."""
        if self.emission == "gaussian":
            Xs, Z = _standardise(np.ascontiguousarray(X, dtype=np.float64), self.feature_mean_,
                                 self.feature_scale_, self.covariance == "full")
            return {"X": X, "Xs": Xs, "Z": Z}
        onehot = [np.eye(V)[X[:, s]] for s, V in enumerate(self._V)]
        return {"X": X, "onehot": onehot}

    # ---- parameter packing -----------------------------------------------------------------
    def _set_params(self, p):
        self.selfloop_ = p["selfloop"]
        self.branch_entry_ = p["entry"]
        if self.emission == "gaussian":
            self._mu, self._cov = p["mu"], p["cov"]
        else:
            self.emissionprob_ = p["B"]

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
        chunk's per-stream symbol histograms (fractions). Computed with ``np.add.reduceat`` in one
        pass over the data; equal to ``Xs[a:b].mean(0)`` per piece up to the summation order
        (a last-bit difference at most, on long pieces).
        """
        N = pieces.shape[1] - 1
        if self.emission == "gaussian":
            sizes = np.diff(pieces, axis=1)  # (C, N)
            sums = np.add.reduceat(data["Xs"], pieces[:, :N].ravel(), axis=0)  # (C·N, D)
            return (sums / sizes.reshape(-1, 1)).reshape(len(pieces), -1)
        starts, stops = pieces[:, 0], pieces[:, N]
        return np.concatenate([np.add.reduceat(oh, starts, axis=0) / (stops - starts)[:, None]
                               for oh in data["onehot"]], axis=1)

    def _init_params(self, X, data, bounds, rng):
        """Topology-aware start: k-means on chunk summaries, uniform state alignment in each chunk.

        Chunks of L ≈ N..2N frames (L drawn per restart; shorter chunks straddle fewer pattern boundaries, which recovered planted branches far more reliably than 2N..4N) are summarised by their N sub-segment means
        (Gaussian: a coarse trajectory; categorical: per-stream symbol histograms of the chunk);
        k-means (``scipy.cluster.vq.kmeans2``, k-means++, best of 10 by SSE) groups them into M branches; each chunk is
        cut uniformly into N pieces assigned to the branch's states in order. Self-loops start at
        1 − N/L (dwell ≈ L/N frames per state); π at the share of chunks per branch.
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
        selfloop = np.full(K, max(0.0, 1.0 - N / length))
        counts = np.bincount(lab, minlength=M).astype(float)
        entry = counts / counts.sum()
        params = {"selfloop": selfloop, "entry": entry}
        params.update(self._m_step_emission(R, data, shrink=True))
        return params

    # ---- EM ------------------------------------------------------------------------------------
    def _e_step(self, params, data, bounds):
        self._set_params(params)
        src, dst = self.topology.edges
        log_a, log_start, log_end = self.topology.log_edge_probs(params["selfloop"], params["entry"])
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
            fw = lambda ab: self._backend.forward_pass(
                log_b[ab[0]:ab[1]], src, dst, log_a, log_start, log_end,
                out=gamma[ab[0]:ab[1]], work=log_b[ab[0]:ab[1]])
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
        leave[topo.last_states] = R.sum(1) + stats["end"][topo.last_states]
        den = stay + leave
        selfloop = np.where(den > 0, stay / np.where(den > 0, den, 1.0), params["selfloop"])
        entry_counts = stats["start"][topo.first_states] + R.sum(0)
        entry = entry_counts / entry_counts.sum() if entry_counts.sum() > 0 else params["entry"]
        return selfloop, entry

    def _m_step_emission(self, R, data, shrink=False, stats=None):
        """Emission M-step from responsibilities R (T, K); ``shrink`` blends in pooled statistics (init).

        Gaussian: the counts N_k and the first and second moments come from one matrix product
        ``R.T @ Z`` (``data["Z"]``, see :func:`_standardise`), or from ``stats["moments"]`` when the
        E-step formed it already (R is then that E-step's γ). ``stats``, when given, receives
        ``stats["Nk"]`` (for :meth:`_reinit_dead`).
        """
        if self.emission == "gaussian":
            moments = None if stats is None else stats.get("moments")
            if moments is None:
                with _blas_one_thread():
                    moments = R.T @ data["Z"]
            Nk = moments[:, 0].copy()
        else:
            Nk = R.sum(0)
        if stats is not None:
            stats["Nk"] = Nk
        if self.emission == "categorical":
            B = []
            for oh in data["onehot"]:
                c = R.T @ oh + self.pseudocount + (1.0 if shrink else 0.0)
                B.append(c / c.sum(1, keepdims=True))
            return {"B": B}
        D = data["Xs"].shape[1]
        safe = np.maximum(Nk, 1e-300)[:, None]
        mu = moments[:, 1:1 + D] / safe
        if self.covariance == "full":
            S = moments[:, 1 + D:].reshape(-1, D, D) - Nk[:, None, None] * mu[:, :, None] * mu[:, None, :]
            if shrink:
                pooled = S.sum(0) / Nk.sum()
                nu = D + 2.0
                cov = (S + nu * pooled) / (Nk + nu)[:, None, None]
            else:
                cov = S / safe[:, :, None]
            cov = 0.5 * (cov + cov.transpose(0, 2, 1))
            w, v = np.linalg.eigh(cov)
            w = np.maximum(w, self.covar_floor)
            cov = np.einsum("kij,kj,klj->kil", v, w, v)
        else:
            S = moments[:, 1 + D:] - Nk[:, None] * mu ** 2
            if shrink:
                nu = 2.0
                var = (S + nu * S.sum(0) / Nk.sum()) / (Nk + nu)[:, None]
            else:
                var = S / safe
            var = np.maximum(var, self.covar_floor)
            cov = np.zeros((len(Nk), D, D))
            cov[:, np.arange(D), np.arange(D)] = var
        return {"mu": mu, "cov": cov}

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
            if self.emission == "gaussian":
                params["mu"][k] = data["Xs"][t]
                params["cov"][k] = np.eye(params["mu"].shape[1]) * max(0.5, self.covar_floor)
            else:
                for s, oh in enumerate(data["onehot"]):
                    p = oh.mean(0) + self.pseudocount + oh[t] + rng.uniform(0, 0.1, oh.shape[1])
                    params["B"][s][k] = p / p.sum()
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
        if self.emission == "gaussian":
            L = np.linalg.cholesky(self.covars_)
            z = rng.standard_normal((len(states), self._n_features))
            return self.means_[states] + np.einsum("tij,tj->ti", L[states], z)
        out = np.empty((len(states), len(self.emissionprob_)), dtype=np.int64)
        for s, B in enumerate(self.emissionprob_):
            cdf = np.cumsum(B[states], axis=1)
            u = rng.random(len(states))[:, None]
            out[:, s] = np.minimum((u > cdf).sum(1), B.shape[1] - 1)
        return out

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
            "tol": self.tol, "covar_floor": self.covar_floor,
            "pseudocount": self.pseudocount, "backend": self.backend,
            "random_state": self.random_state if isinstance(self.random_state, (int, type(None))) else None,
        }

    def save(self, path) -> None:
        """Write ``<path>.npz`` (arrays) and ``<path>.json`` (hyper-parameters, version, shapes); no pickle."""
        self._check_fitted()
        path = Path(path)
        arrays = {"selfloop": self.selfloop_, "branch_entry": self.branch_entry_,
                  "monitor": np.asarray(self.monitor_, dtype=np.float64)}
        if self.emission == "gaussian":
            arrays.update(mu=self._mu, cov=self._cov, feature_mean=self.feature_mean_,
                          feature_scale=self.feature_scale_)
        else:
            arrays.update({f"emissionprob_{s}": B for s, B in enumerate(self.emissionprob_)})
            arrays["kappa"] = self._kappa
        meta = {
            "class": "ParallelHMM", "version": FORMAT_VERSION, "hyper_parameters": self._hyper(),
            "n_features": int(self._n_features), "converged": bool(self.converged_),
            "reinit_iterations": [int(i) for i in self.reinit_iterations_],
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
        if meta.get("class") != "ParallelHMM" or meta.get("version") != FORMAT_VERSION:
            raise ModelError(f"{jpath} holds {meta.get('class')!r} version {meta.get('version')!r}, "
                             f"expected 'ParallelHMM' version {FORMAT_VERSION}")
        try:
            model = cls(**meta["hyper_parameters"])
        except (TypeError, KeyError) as exc:
            raise ModelError(f"{jpath}: bad hyper_parameters ({exc})") from exc
        with np.load(npath, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        shapes = meta.get("shapes", {})
        if set(shapes) != set(arrays) or any(list(arrays[k].shape) != shapes[k] for k in arrays):
            raise ModelError(f"{npath} does not match the shapes recorded in {jpath}: the files are out of step")
        K, M, D = model.n_total, model.n_branches, int(meta["n_features"])
        expect = {"selfloop": (K,), "branch_entry": (M,)}
        if model.emission == "gaussian":
            expect.update(mu=(K, D), cov=(K, D, D), feature_mean=(D,), feature_scale=(D,))
        else:
            expect["kappa"] = (D,)
        for k, shp in expect.items():
            if k not in arrays or arrays[k].shape != shp:
                raise ModelError(f"{npath}: array {k!r} should have shape {shp}, "
                                 f"got {None if k not in arrays else arrays[k].shape}")
        model._n_features = D
        params = {"selfloop": arrays["selfloop"], "entry": arrays["branch_entry"]}
        if model.emission == "gaussian":
            model.feature_mean_, model.feature_scale_ = arrays["feature_mean"], arrays["feature_scale"]
            params.update(mu=arrays["mu"], cov=arrays["cov"])
        else:
            B = [arrays[f"emissionprob_{s}"] for s in range(D)]
            if any(b.ndim != 2 or b.shape[0] != K for b in B):
                raise ModelError(f"{npath}: emission tables must have {K} rows")
            model._kappa = arrays["kappa"]
            model._V = [b.shape[1] for b in B]
            params["B"] = B
        model._set_params(params)
        model.monitor_ = arrays["monitor"].tolist()
        model.converged_ = bool(meta.get("converged", False))
        model.n_iter_ = len(model.monitor_) - 1
        model.reinit_iterations_ = list(meta.get("reinit_iterations", []))
        model._fitted = True
        return model
