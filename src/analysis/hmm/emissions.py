"""Emission families of the parallel HMMs (§3): one small component per family, one interface.

:class:`analysis.hmm.parallel.ParallelHMM` holds the topology and EM; the emission family is a
component chosen by its ``emission`` parameter (issue 9: the ``if emission == ...`` ladder of the
model class split into these classes). Both components have the same methods:

``check_values(X, i)``
    sequence i's values in the family's dtype (float64 features / int64 labels), or ModelError.
``setup(X)``
    per-fit constants derived from the training data (Gaussian: the standardisation; categorical:
    the alphabets and stream weights).
``prepare(X) -> data``
    fit-time precomputations of the training frames (standardised features and the M-step design;
    one-hot labels).
``set_params(p)`` / ``params()``
    the emission parameters as plain arrays in a dict (Gaussian: ``mu``, ``cov`` in standardised
    coordinates; categorical: ``B``, a list of (K, V_s) tables).
``log_density(X, cols=None, data=None, mapper=None) -> (T, K)``
    batch log-densities log P(x_t | state k) of the current parameters.
``m_step(R, data, shrink=False, stats=None) -> dict``
    parameters from responsibilities R (T, K); ``first_fit(R, data)`` is the first fit from a hard
    assignment (R one-hot; pooled statistics blended in).
``reseed(params, k, t, data, rng)``
    re-seed state k's parameters from frame t (dead-state re-initialisation).
``summaries(data, pieces)``
    per-chunk summaries for the k-means initialisation.
``sample(states, rng)``
    emissions along a state path, in data units.
``to_arrays()`` / ``from_arrays(arrays, K, D, where)``
    plain-data persistence (``.npz`` arrays; ``where`` names the file in error messages).
``inference_view(X, streams, n_features, validate)``
    one sequence checked for inference on a fitted model: ``(X, used stream columns or None)``.
``from_user(K, ...)``
    emission parameters given by hand (``ParallelHMM.from_params``): ``(params, n_features)``.
``given_params()`` / ``from_given(given)``
    the fitted parameters in data units, and back in this fit's coordinates (the warm start
    ``fit(init="given")``); ``fitted_n_symbols(n_symbols)`` the alphabets a warm start keeps.
``default_init`` / ``clusters_frames``
    the family's default ``init_method`` and whether the chain start (frame clustering) applies.
"""

from __future__ import annotations

import warnings

import numpy as np
from numba import njit

from analysis.core.threads import blas_one_thread
from analysis.core.errors import AnalysisWarning, ModelError

__all__ = ["GaussianEmission", "CategoricalEmission", "make_emission", "dirichlet_map"]

_LOG_2PI = np.log(2.0 * np.pi)
_DESIGN_BLOCK = 2048  # rows per product of :meth:`GaussianEmission.design_log_density`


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
    """(Xs, Z): Xs = (X − mean) / scale, shape (T, D); Z = [1, Xs, (x_i x_j)_{i ≤ j}] per row, the
    products of the upper triangle row by row, shape (T, 1 + D + D(D+1)/2) (``full``), or [1, Xs, Xs²],
    shape (T, 1 + 2D): the design of the Gaussian M-step's single matrix product R.T @ Z (counts,
    first and second moments) and of the fit's log-densities Z @ W. Only the triangle: both products
    are a third cheaper than with the full Xs ⊗ Xs (D = 6: 28 columns instead of 43)."""
    T, D = X.shape
    W = 1 + D + (D * (D + 1) // 2 if full else D)
    Xs = np.empty((T, D))
    Z = np.empty((T, W))
    for t in range(T):
        Z[t, 0] = 1.0
        for i in range(D):
            v = (X[t, i] - mean[i]) / scale[i]
            Xs[t, i] = v
            Z[t, 1 + i] = v
        if full:
            c = 1 + D
            for i in range(D):
                for j in range(i, D):
                    Z[t, c] = Xs[t, i] * Xs[t, j]
                    c += 1
        else:
            for i in range(D):
                Z[t, 1 + D + i] = Xs[t, i] * Xs[t, i]
    return Xs, Z


@njit(cache=True, nogil=True)
def _categorical_log_density(X, W, out):
    """out[t, k] = Σ_s W[s, X[t, s], k], summed onto 0.0 in stream order: with W[s] = κ_s log B_sᵀ
    the bits of ``zeros + κ_0 log B_0[:, x_0] + κ_1 log B_1[:, x_1] + …`` (no fused multiply-add:
    the products are numpy's, the kernel only adds). One pass writing ``out``; the labels are
    trusted to lie in 0..V_s − 1 (checked by :meth:`CategoricalEmission.setup`)."""
    T, S = X.shape
    K = out.shape[1]
    for t in range(T):
        row = out[t]
        for k in range(K):
            row[k] = 0.0
        for s in range(S):
            w = W[s, X[t, s]]
            for k in range(K):
                row[k] += w[k]


def dirichlet_map(counts, pseudocount: float) -> np.ndarray:
    """MAP categorical table(s) from expected counts: ``(counts + pseudocount)`` normalised along the
    last axis (a symmetric Dirichlet prior of concentration 1 + pseudocount); a row whose total is
    zero becomes uniform. Shared by :class:`CategoricalEmission` and the IOHMM's M-step."""
    c = np.asarray(counts, dtype=np.float64) + pseudocount
    s = c.sum(axis=-1, keepdims=True)
    out = np.empty_like(c)
    np.divide(c, s, out=out, where=s > 0)
    np.copyto(out, 1.0 / c.shape[-1], where=np.broadcast_to(s <= 0, c.shape))
    return out


class GaussianEmission:
    """Gaussian densities N(μ_k, Σ_k) (Stage I: f^g, f^p), fitted in standardised coordinates.

    Parameters
    ----------
    covariance : {"full", "diag"}
    covar_floor : float
        Σ ⪰ covar_floor · diag(σ²_data): eigenvalue clipping in standardised coordinates (the exact
        constrained M-step, so EM stays monotone).
    """

    kind = "gaussian"
    default_init = "alternate"  # chain starts for even restarts, chunk starts for odd ones
    clusters_frames = True  # real-valued frames: the chain start can cluster them

    def __init__(self, covariance: str = "full", covar_floor: float = 1e-3):
        self.covariance = covariance
        self.covar_floor = float(covar_floor)
        self.mean = self.scale = None
        self.mu = self.cov = None

    # ---- the estimator's per-family steps
    def inference_view(self, X, streams, n_features, validate):
        """``(validate(X, [n_features]), None)``; ``streams`` applies to categorical models only."""
        if streams is not None:
            raise ModelError("streams= applies to emission='categorical' only")
        return validate(X, [n_features]), None

    def from_user(self, K, means=None, covars=None, **_):
        """Parameters from given means (K, D) and covariances (K, D, D), data units (identity
        standardisation); returns ``(params, D)``."""
        means = np.asarray(means, dtype=np.float64)
        covars = np.asarray(covars, dtype=np.float64)
        if means.ndim != 2 or means.shape[0] != K or covars.shape != (K, means.shape[1], means.shape[1]):
            raise ModelError(f"means must be ({K}, D) and covars ({K}, D, D), got {means.shape}, {covars.shape}")
        D = means.shape[1]
        self.mean, self.scale = np.zeros(D), np.ones(D)
        return {"mu": means.copy(), "cov": covars.copy()}, D

    def given_params(self):
        return {"means": self.means.copy(), "covars": self.covars.copy()}

    def fitted_n_symbols(self, n_symbols):
        return n_symbols

    def from_given(self, given):
        return self.from_data_units(given["means"], given["covars"])

    def check_values(self, X, i):
        """Sequence ``i`` as float64; ModelError for non-real or non-finite values."""
        if not np.issubdtype(X.dtype, np.number) or np.iscomplexobj(X):
            raise ModelError(f"sequence {i} must hold real numbers, got dtype {X.dtype}")
        X = X.astype(np.float64)
        if not np.isfinite(X).all():
            bad = np.argwhere(~np.isfinite(X))[0]
            raise ModelError(f"sequence {i} has NaN or inf (first at frame {bad[0]}, column {bad[1]}): "
                             "interpolate or drop those frames")
        return X

    # ---- per fit
    def setup(self, X):
        Xt = np.ascontiguousarray(X.T)  # row reductions: ~2x faster than axis-0 on (T, few)
        mean = Xt.mean(1)
        std = Xt.std(1)
        const = ~(std > 1e-12 * np.maximum(1.0, np.abs(mean)))
        if const.any():
            warnings.warn(
                f"feature column(s) {np.flatnonzero(const).tolist()} are constant: their variance is "
                f"floored at covar_floor={self.covar_floor} (scale 1 data unit); consider dropping them",
                AnalysisWarning, stacklevel=4)
            std = np.where(const, 1.0, std)
        self.mean, self.scale = mean, std

    def prepare(self, X):
        Xs, Z = _standardise(np.ascontiguousarray(X, dtype=np.float64), self.mean, self.scale,
                             self.covariance == "full")
        return {"X": X, "Xs": Xs, "Z": Z}

    # ---- parameters
    def set_params(self, p):
        self.mu, self.cov = p["mu"], p["cov"]

    def params(self):
        return {"mu": self.mu, "cov": self.cov}

    @property
    def means(self):
        return self.mu * self.scale + self.mean

    @property
    def covars(self):
        s = self.scale
        return self.cov * s[None, :, None] * s[None, None, :]

    def from_data_units(self, means, covars):
        s = self.scale
        return {"mu": (means - self.mean) / s, "cov": covars / s[None, :, None] / s[None, None, :]}

    # ---- densities
    def log_density(self, X, cols=None, data=None, mapper=None):
        """log N(x_t; μ_k, Σ_k) in data units, (T, K). With ``data`` (fit time) the result goes into
        the fit's buffer ``data["_log_b"]`` (valid until the next such call) and comes from the
        M-step design (:meth:`design_log_density`); ``mapper(fn, n)`` runs blocks on threads."""
        if data is None:
            return self.std_log_density((X - self.mean) / self.scale, mapper=mapper)
        out = data.get("_log_b")
        if out is None:
            out = data["_log_b"] = np.empty((data["Z"].shape[0], self.mu.shape[0]))
        return self.design_log_density(data["Z"], out=out, mapper=mapper)

    def rows(self, data, a, b):
        """Fit-time log-densities of frames a..b−1 (fresh array), as :meth:`log_density` gives them."""
        return self.design_log_density(data["Z"][a:b])

    def design_weights(self) -> np.ndarray:
        """W, shape (W, K), with log N(x; μ_k, Σ_k) (data units) = z(x) · W[:, k] for the M-step
        design row z(x) = [1, x, (x_i x_j)_{i≤j}] (full) or [1, x, x²] (diag) of standardised x: the
        Gaussian's exponent expanded, −½ (x − μ)ᵀ P (x − μ) = −½ μᵀPμ + xᵀPμ − ½ Σ_i P_ii x_i² −
        Σ_{i<j} P_ij x_i x_j, P = Σ⁻¹."""
        K, D = self.mu.shape
        if self.covariance == "diag":
            var = np.diagonal(self.cov, axis1=1, axis2=2)
            logdet_half = 0.5 * np.log(var).sum(1)
            P_mu = self.mu / var
            quad = -0.5 / var  # (K, D)
        else:
            try:
                L = np.linalg.cholesky(self.cov)
            except np.linalg.LinAlgError as exc:  # pragma: no cover - the floor keeps Σ positive definite
                raise ModelError("a covariance is not positive definite: raise covar_floor") from exc
            logdet_half = np.log(np.diagonal(L, axis1=1, axis2=2)).sum(1)
            Linv = np.linalg.inv(L)
            P = np.einsum("kji,kjl->kil", Linv, Linv)  # Σ⁻¹ = L⁻ᵀ L⁻¹
            P_mu = np.einsum("kij,kj->ki", P, self.mu)
            iu, ju = np.triu_indices(D)  # the design's x_i x_j, i <= j: off-diagonal P_ij counted twice
            quad = np.where(iu == ju, -0.5, -1.0) * 0.5 * (P[:, iu, ju] + P[:, ju, iu])
        const = (-0.5 * D * _LOG_2PI - logdet_half - float(np.log(self.scale).sum())
                 - 0.5 * np.einsum("ki,ki->k", self.mu, P_mu))
        return np.ascontiguousarray(np.concatenate([const[:, None], P_mu, quad], axis=1).T)

    def design_log_density(self, Z, out=None, mapper=None):
        """log N in data units from the M-step design ``Z`` (T, W): one matrix product Z @ W
        (:meth:`design_weights`), in fixed blocks of ``_DESIGN_BLOCK`` rows on single-threaded BLAS.

        Choice (issue 9, the fit's E-step): this product replaces the Cholesky kernel
        (:meth:`std_log_density`) at fit time, where the design is in memory for the M-step anyway
        (about 2.5× faster; timings in ``bench/README.md``). The expanded form loses at most
        ~1e-16 · (μᵀPμ + xᵀPx) to cancellation, i.e. < 1e-9 nats even for standardised values of
        30 under the covariance floor (P ≤ 1000); tested against the kernel. The blocks are fixed (not one per thread), so every row is the same product whatever
        ``n_jobs`` is: a fit is identical on any number of threads. Decoding, scoring and sampling
        keep the kernel, so bundles give the labels they gave."""
        W = self.design_weights()
        T = Z.shape[0]
        out = np.empty((T, W.shape[1])) if out is None else out
        cuts = list(range(0, T, _DESIGN_BLOCK)) + [T]

        def run(ij):
            for c in range(ij[0], ij[1]):
                np.matmul(Z[cuts[c]:cuts[c + 1]], W, out=out[cuts[c]:cuts[c + 1]])
        with blas_one_thread():
            if mapper is None or len(cuts) <= 2:
                run((0, len(cuts) - 1))
            else:
                mapper(run, len(cuts) - 1)
        return out

    def std_log_density(self, Xs, out=None, mapper=None):
        """log N in data units of standardised rows ``Xs``: Cholesky factors once (numpy), then a
        numba kernel writes −½ D log 2π − Σ_i log L_k,ii − ½ zᵀz − Σ_d log σ_d into ``out``."""
        if self.covariance == "diag":
            L = np.zeros_like(self.cov)
            idx = np.arange(self.cov.shape[1])
            L[:, idx, idx] = np.sqrt(np.diagonal(self.cov, axis1=1, axis2=2))
        else:
            try:
                L = np.linalg.cholesky(self.cov)
            except np.linalg.LinAlgError as exc:  # pragma: no cover - the floor keeps Σ positive definite
                raise ModelError("a covariance is not positive definite: raise covar_floor") from exc
        diag = np.diagonal(L, axis1=1, axis2=2)
        D = L.shape[1]
        const = -0.5 * D * _LOG_2PI - np.log(diag).sum(1) - float(np.log(self.scale).sum())
        T = Xs.shape[0]
        out = np.empty((T, L.shape[0])) if out is None else out
        args = (np.ascontiguousarray(self.mu.T), np.ascontiguousarray(L.transpose(1, 2, 0)),
                np.ascontiguousarray((1.0 / diag).T), const)
        Xs = np.ascontiguousarray(Xs, dtype=np.float64)
        if mapper is None or T < 4096:
            _gauss_logpdf_chol(Xs, *args, out)
            return out
        mapper(lambda ab: _gauss_logpdf_chol(Xs[ab[0]:ab[1]], *args, out[ab[0]:ab[1]]), T)
        return out

    # ---- M-step
    def m_step(self, R, data, shrink=False, stats=None):
        """Counts and moments from one product ``R.T @ Z`` (or the E-step's ``stats["moments"]``);
        ``shrink`` blends in pooled statistics (first fit); ``stats["Nk"]`` receives the counts."""
        moments = None if stats is None else stats.get("moments")
        if moments is None:
            with blas_one_thread():
                moments = R.T @ data["Z"]
        Nk = moments[:, 0].copy()
        if stats is not None:
            stats["Nk"] = Nk
        D = data["Xs"].shape[1]
        safe = np.maximum(Nk, 1e-300)[:, None]
        mu = moments[:, 1:1 + D] / safe
        if self.covariance == "full":
            iu, ju = np.triu_indices(D)
            second = np.empty((len(Nk), D, D))
            second[:, iu, ju] = moments[:, 1 + D:]
            second[:, ju, iu] = moments[:, 1 + D:]
            S = second - Nk[:, None, None] * mu[:, :, None] * mu[:, None, :]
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

    def first_fit(self, R, data):
        return self.m_step(R, data, shrink=True)

    def reseed(self, params, k, t, data, rng):
        params["mu"][k] = data["Xs"][t]
        params["cov"][k] = np.eye(params["mu"].shape[1]) * max(0.5, self.covar_floor)

    def summaries(self, data, pieces):
        """The N piece means of the standardised features, concatenated, (C, N·D) (pieces tile)."""
        N = pieces.shape[1] - 1
        sizes = np.diff(pieces, axis=1)  # (C, N)
        sums = np.add.reduceat(data["Xs"], pieces[:, :N].ravel(), axis=0)  # (C·N, D)
        return (sums / sizes.reshape(-1, 1)).reshape(len(pieces), -1)

    def loose_summaries(self, data, pieces):
        """The N piece means of each row of ``pieces`` (C, N + 1), concatenated, (C, N·D), for
        pieces that need not tile (the segments of one branch, in the moves). Each mean is
        ``Xs[a:b].mean(0)`` as numpy computes it (the sum of the rows in order, then divided by
        ``b - a``), called without ``mean``'s per-call overhead: a paper-scale fit takes tens of
        thousands of them. ``np.add.reduceat`` sums in another order (other bits)."""
        N = pieces.shape[1] - 1
        Xs, total = data["Xs"], np.add.reduce
        rows = [[total(Xs[p[n]:p[n + 1]], 0) / (p[n + 1] - p[n]) for n in range(N)] for p in pieces.tolist()]
        return np.array(rows).reshape(len(rows), N * Xs.shape[1])

    def blocks(self, params, M):
        """Per-branch parameter rows (M, ...) — for fingerprints and merge criteria."""
        return params["mu"].reshape(M, -1)

    # ---- sampling and persistence
    def sample(self, states, rng):
        return self.from_noise(states, self.noise(len(states), rng))

    def noise(self, n, rng):
        """The draws :meth:`sample` makes for ``n`` frames: N(0, 1), shape (n, D) (their number
        does not depend on the states, so many segments' draws can be made first)."""
        return rng.standard_normal((n, self.mu.shape[1]))

    def from_noise(self, states, z):
        """Emissions of ``states`` from :meth:`noise`'s draws ``z``: μ_k + L_k z (frame by frame,
        so one call over concatenated segments equals one call per segment)."""
        means, L = self._sampler()
        return means[states] + np.einsum("tij,tj->ti", L[states], z)

    def _sampler(self):
        """(means, Cholesky factors of the covariances) in data units, computed once per parameter
        set: synthesis samples one short branch segment at a time (thousands of calls per minute of
        speech), and refactoring all K covariances per call was a quarter of a system's synthesis.
        Keyed by the identity of the parameter arrays: ``set_params``, ``setup`` and a fit replace
        them (nothing modifies a model's current arrays in place)."""
        key = (self.mu, self.cov, self.mean, self.scale)
        cached = getattr(self, "_sampler_cache", None)
        if cached is None or any(a is not b for a, b in zip(cached[0], key)):
            cached = self._sampler_cache = (key, (self.means, np.linalg.cholesky(self.covars)))
        return cached[1]

    def to_arrays(self):
        return {"mu": self.mu, "cov": self.cov, "feature_mean": self.mean, "feature_scale": self.scale}

    def from_arrays(self, arrays, K, D, where):
        expect = dict(mu=(K, D), cov=(K, D, D), feature_mean=(D,), feature_scale=(D,))
        for k, shp in expect.items():
            if k not in arrays or arrays[k].shape != shp:
                raise ModelError(f"{where}: array {k!r} should have shape {shp}, "
                                 f"got {None if k not in arrays else arrays[k].shape}")
        self.mean, self.scale = arrays["feature_mean"], arrays["feature_scale"]
        return {"mu": arrays["mu"], "cov": arrays["cov"]}


class CategoricalEmission:
    """Multi-stream categorical emissions Π_s P(x_s | k)^κ_s (Stage II Γ_gp, §3.2).

    Parameters
    ----------
    n_symbols : None, int or list of int
        Alphabet sizes (None: ``max label + 1`` per stream at fit time).
    stream_weights : None or list of float
        κ_s (default all 1).
    pseudocount : float
        Dirichlet pseudocount of every (state, symbol) count (MAP estimate).
    """

    kind = "categorical"
    default_init = "chunks"  # Γ_gp's few label combinations give the chain start nothing to cluster
    clusters_frames = False

    def __init__(self, n_symbols=None, stream_weights=None, pseudocount: float = 0.1):
        self.n_symbols = n_symbols
        self.stream_weights = stream_weights
        self.pseudocount = float(pseudocount)
        self.V = self.kappa = None
        self.B = None

    # ---- the estimator's per-family steps
    def inference_view(self, X, streams, n_features, validate):
        """Labels of all S streams or of ``streams`` only (the others marginalised): ``X`` may hold
        all S columns or exactly ``len(streams)``; returns ``(X[:, used], used)``."""
        S = len(self.B)
        if streams is None:
            cols = list(range(S))
        else:
            cols = [int(s) for s in np.atleast_1d(streams)]
            if not cols or min(cols) < 0 or max(cols) >= S or len(set(cols)) != len(cols):
                raise ModelError(f"streams must be distinct stream indices in 0..{S - 1}, got {streams!r}")
        X = validate(X, [S, len(cols)])
        if X.shape[1] == S:
            X = X[:, cols]
        for j, s in enumerate(cols):
            V = self.B[s].shape[1]
            if X[:, j].max() >= V:
                raise ModelError(f"stream {s} has label {int(X[:, j].max())}, outside 0..{V - 1} (n_symbols={V})")
        return X, cols

    def from_user(self, K, emissionprob=None, **_):
        """Parameters from given tables, one (K, V_s) row-stochastic table per stream; returns
        ``(params, S)``."""
        B = [np.asarray(b, dtype=np.float64) for b in emissionprob]
        if any(b.ndim != 2 or b.shape[0] != K or not np.allclose(b.sum(1), 1.0) for b in B):
            raise ModelError(f"emissionprob must be a list of ({K}, V) row-stochastic tables")
        D = len(B)
        self.V = [b.shape[1] for b in B]
        kappa = [1.0] * D if self.stream_weights is None else self.stream_weights
        if len(kappa) != D:
            raise ModelError(f"stream_weights has {len(kappa)} entries for {D} streams")
        self.kappa = np.array(kappa, dtype=np.float64)
        return {"B": B}, D

    def given_params(self):
        return {"B": [b.copy() for b in self.B]}

    def fitted_n_symbols(self, n_symbols):
        """A warm start keeps the given alphabets when ``n_symbols`` was not set."""
        return [b.shape[1] for b in self.B] if n_symbols is None else n_symbols

    def from_given(self, given):
        if [b.shape[1] for b in given["B"]] != list(self.V):
            raise ModelError(f"fit(init='given'): the given tables have {[b.shape[1] for b in given['B']]} "
                             f"symbols per stream, the data needs {list(self.V)}")
        return {"B": given["B"]}

    def check_values(self, X, i):
        """Sequence ``i`` as int64 labels; ModelError for non-integer or negative labels."""
        if X.dtype.kind == "f":
            if not np.isfinite(X).all() or (X != np.round(X)).any():
                raise ModelError(f"sequence {i} must hold integer labels, got non-integer values")
        elif X.dtype.kind not in "iu":
            raise ModelError(f"sequence {i} must hold integer labels, got dtype {X.dtype}")
        X = X.astype(np.int64)
        if (X < 0).any():
            raise ModelError(f"sequence {i} has negative labels: labels must be 0..n_symbols-1")
        return X

    def setup(self, X):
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
        self.V = V
        kappa = [1.0] * S if self.stream_weights is None else list(self.stream_weights)
        if len(kappa) != S or min(kappa) < 0:
            raise ModelError(f"stream_weights must be {S} non-negative numbers, got {self.stream_weights!r}")
        self.kappa = np.array(kappa)

    def prepare(self, X):
        return {"X": X, "onehot": [np.eye(V)[X[:, s]] for s, V in enumerate(self.V)]}

    def set_params(self, p):
        self.B = p["B"]

    def params(self):
        return {"B": self.B}

    def log_density(self, X, cols=None, data=None, mapper=None):
        """Σ_s κ_s log B_s[k, x_ts] over the streams ``cols``, (T, K). With ``data`` (fit time) the
        result goes into the fit's buffer ``data["_log_b"]`` (valid until the next such call), in
        one pass of :func:`_categorical_log_density` over row blocks (``mapper``: the fit's
        threads), each row summed onto zeros in stream order from the weighted tables
        κ_s log B_sᵀ (V_s × K, numpy's products): the bits of the inference path below.

        Why (issue 23): a fit's EM iterations then allocate no (T, K) array and pass over one.
        A fresh array costs more per MB the larger it is — beyond the cache, and above glibc's
        mmap threshold (at most 32 MB) it is faulted in and zeroed again: for Γ_gp (24 states)
        0.45 ms at 7.3 MB (the training split of 28 minutes of speech), 13 ms at 39 MB
        (``bench/_report.py``'s ``fresh_array_ms``). The gather of before (zeros, then per stream
        ``np.take`` into a term buffer, scaled and added: five passes over (T, K) for two
        streams) also grew faster than the frames once the arrays left the cache: 3.0× from 7 to
        14 minutes per recording (bench/README.md, "E-step at scale")."""
        cols = list(range(len(self.B))) if cols is None else cols
        if data is None:
            out = np.zeros((X.shape[0], self.B[0].shape[0]))
            with np.errstate(divide="ignore"):
                for j, s in enumerate(cols):
                    out += self.kappa[s] * np.log(self.B[s]).T[X[:, j]]
            return out
        X = data["X"]
        K = self.B[0].shape[0]
        out = _fit_buffer(data, "_log_b", (X.shape[0], K))
        W = np.zeros((len(cols), max(self.B[s].shape[1] for s in cols), K))
        with np.errstate(divide="ignore"):
            for j, s in enumerate(cols):
                W[j, :self.B[s].shape[1]] = self.kappa[s] * np.log(self.B[s]).T
        Xc = np.ascontiguousarray(X[:, :len(cols)], dtype=np.int64)  # column j: stream cols[j], as above
        if mapper is None:
            _categorical_log_density(Xc, W, out)
        else:
            mapper(lambda ab: _categorical_log_density(Xc[ab[0]:ab[1]], W, out[ab[0]:ab[1]]), len(out))
        return out

    def rows(self, data, a, b):
        return self.log_density(data["X"][a:b])

    def m_step(self, R, data, shrink=False, stats=None):
        if stats is not None:
            stats["Nk"] = R.sum(0)
        extra = 1.0 if shrink else 0.0  # (counts + pseudocount) + extra: the summation order of before
        return {"B": [dirichlet_map(R.T @ oh + self.pseudocount, extra) for oh in data["onehot"]]}

    def first_fit(self, R, data):
        return self.m_step(R, data, shrink=True)

    def reseed(self, params, k, t, data, rng):
        for s, oh in enumerate(data["onehot"]):
            p = oh.mean(0) + self.pseudocount + oh[t] + rng.uniform(0, 0.1, oh.shape[1])
            params["B"][s][k] = p / p.sum()

    def summaries(self, data, pieces):
        """Per-stream symbol histograms (fractions) of each chunk, (C, Σ V_s)."""
        N = pieces.shape[1] - 1
        starts, stops = pieces[:, 0], pieces[:, N]
        return np.concatenate([np.add.reduceat(oh, starts, axis=0) / (stops - starts)[:, None]
                               for oh in data["onehot"]], axis=1)

    def loose_summaries(self, data, pieces):
        N = pieces.shape[1] - 1
        return np.stack([np.concatenate([oh[p[0]:p[N]].mean(0) for oh in data["onehot"]]) for p in pieces])

    def blocks(self, params, M):
        return np.concatenate([b.reshape(M, -1) for b in params["B"]], axis=1)

    def sample(self, states, rng):
        return self.from_noise(states, self.noise(len(states), rng))

    def noise(self, n, rng):
        """The draws :meth:`sample` makes for ``n`` frames: one ``rng.random(n)`` per stream,
        shape (n, S)."""
        return np.stack([rng.random(n) for _ in self.B], axis=1)

    def from_noise(self, states, u):
        """Symbols of ``states`` from :meth:`noise`'s uniforms (inverse CDF per stream)."""
        out = np.empty((len(states), len(self.B)), dtype=np.int64)
        for s, B in enumerate(self.B):
            cdf = np.cumsum(B[states], axis=1)
            out[:, s] = np.minimum((u[:, s][:, None] > cdf).sum(1), B.shape[1] - 1)
        return out

    def to_arrays(self):
        out = {f"emissionprob_{s}": B for s, B in enumerate(self.B)}
        out["kappa"] = self.kappa
        return out

    def from_arrays(self, arrays, K, D, where):
        if "kappa" not in arrays or arrays["kappa"].shape != (D,):
            raise ModelError(f"{where}: array 'kappa' should have shape {(D,)}, "
                             f"got {None if 'kappa' not in arrays else arrays['kappa'].shape}")
        missing = [s for s in range(D) if f"emissionprob_{s}" not in arrays]
        if missing:
            raise ModelError(f"{where}: emission tables {missing} are missing")
        B = [arrays[f"emissionprob_{s}"] for s in range(D)]
        if any(b.ndim != 2 or b.shape[0] != K for b in B):
            raise ModelError(f"{where}: emission tables must have {K} rows")
        self.kappa = arrays["kappa"]
        self.V = [b.shape[1] for b in B]
        return {"B": B}


def _fit_buffer(data, name, shape):
    """The float64 array ``data[name]`` of ``shape``, made on first use (a fit's scratch space)."""
    buf = data.get(name)
    if buf is None or buf.shape != shape:
        buf = data[name] = np.empty(shape)
    return buf


def make_emission(emission, *, covariance="full", covar_floor=1e-3, n_symbols=None, stream_weights=None,
                  pseudocount=0.1):
    """The component of an ``emission`` name (``"gaussian"`` or ``"categorical"``)."""
    if emission == "gaussian":
        if n_symbols is not None or stream_weights is not None:
            raise ModelError("n_symbols and stream_weights apply to emission='categorical' only")
        return GaussianEmission(covariance, covar_floor)
    if emission == "categorical":
        return CategoricalEmission(n_symbols, stream_weights, pseudocount)
    raise ModelError(f"emission must be 'gaussian' or 'categorical', got {emission!r}")
