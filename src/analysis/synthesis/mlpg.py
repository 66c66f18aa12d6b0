"""Maximum-likelihood parameter generation with delta features (Tokuda et al., ICASSP 2000).

An addition beyond the paper (issue 5, ``method="mlpg"``): given, per frame t, a Gaussian over
the static+delta observation ``o_t = [c_t, Δc_t]`` with mean μ_t and covariance Σ_t (e.g. the
state densities of a Λ_g branch along a state path), find the static trajectory ``c`` that
maximises ``Π_t N(W_t c; μ_t, Σ_t)``, where ``o = W c`` is the linear static→static+delta map.
Setting the gradient to zero gives the normal equations

    Wᵀ P W c = Wᵀ P μ,        P = blockdiag(Σ_t⁻¹),

The delta is the one of :func:`analysis.features.gesture.deltas`: ``Δc_t = c_t − c_{t−1}`` for
t ≥ 1 and ``Δc_0 = 0`` (a constant, so frame 0's delta row of W is zero and only the
static–delta cross precision of frame 0 enters, through the constant term).

With unknowns ordered time-major (index ``t·D + d``) ``Wᵀ P W`` is symmetric positive definite
and banded with half-bandwidth ``2D − 1``; it is assembled directly in LAPACK lower banded
storage and solved with :func:`scipy.linalg.solveh_banded` (banded Cholesky, O(T·D³)).
"""

from __future__ import annotations

import numpy as np
from scipy import linalg

from analysis.core.errors import ParameterError

__all__ = ["mlpg", "mlpg_system"]


def _blocks(x, name: str, T: int, D2: int) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape == (T, D2):
        full = np.zeros((T, D2, D2))
        idx = np.arange(D2)
        full[:, idx, idx] = a
        return full
    if a.shape != (T, D2, D2):
        raise ParameterError(
            f"{name} must have shape (n_frames, {D2}, {D2}) (full) or (n_frames, {D2}) "
            f"(diagonal) to match means of shape ({T}, {D2}); got {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        raise ParameterError(f"{name} contains NaN or inf")
    asym = np.abs(a - np.swapaxes(a, 1, 2)).max(axis=(1, 2))
    tol = 1e-8 * np.abs(a).max(axis=(1, 2)) + 1e-12
    if np.any(asym > tol):
        t = int(np.flatnonzero(asym > tol)[0])
        raise ParameterError(f"{name}[{t}] is not symmetric")
    return a


def _precisions(means, covariances, precisions, states=None):
    """(means, precision rows, index): frame t's precision is ``rows[index[t]]``, or ``rows[t]``
    when index is None."""
    mu = np.asarray(means, dtype=np.float64)
    if mu.ndim != 2 or mu.shape[1] % 2 or mu.shape[0] == 0:
        raise ParameterError(
            f"means must have shape (n_frames, 2·D) = [statics, deltas] with n_frames >= 1, "
            f"got {mu.shape}"
        )
    if not np.all(np.isfinite(mu)):
        raise ParameterError("means contains NaN or inf")
    if (covariances is None) == (precisions is None):
        raise ParameterError("give exactly one of covariances= or precisions=")
    if states is not None:  # one row per state: check the K rows, then index them
        s = np.asarray(states)
        table = np.asarray(covariances if precisions is None else precisions, dtype=np.float64)
        if s.shape != mu.shape[:1] or s.dtype.kind not in "iu" or table.ndim not in (2, 3):
            raise ParameterError(f"states must be integer, shape ({mu.shape[0]},), with a table "
                                 f"of (n_states, ...) rows; got {s.shape} and {table.shape}")
        if s.size and (s.min() < 0 or s.max() >= table.shape[0]):
            raise ParameterError(f"states must index the {table.shape[0]} rows of the table")
        rows = np.zeros((table.shape[0], mu.shape[1]))
        _, P, _ = _precisions(rows, table if precisions is None else None,
                              None if precisions is None else table)
        return mu, P, s
    T, D2 = mu.shape
    if covariances is not None:
        cov = np.asarray(covariances, dtype=np.float64)
        if cov.shape == (T, D2):
            if not np.all(np.isfinite(cov)) or np.any(cov <= 0):
                raise ParameterError("diagonal covariances must be finite and > 0 "
                                     "(use precisions=0 for an unconstrained feature)")
            return mu, _blocks(1.0 / cov, "covariances", T, D2), None
        cov = _blocks(cov, "covariances", T, D2)
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            ok = np.linalg.eigvalsh(cov).min(axis=1) > 0
            t = int(np.flatnonzero(~ok)[0])
            raise ParameterError(f"covariances[{t}] is not positive definite; floor the "
                                 "variances (e.g. add 1e-6·I)") from None
        return mu, np.linalg.inv(cov), None
    prec = _blocks(precisions, "precisions", T, D2)
    # positive semi-definite up to round-off ⇔ P + ε·I has a Cholesky factor (cheaper than eigvalsh)
    eps = 1e-10 * (np.abs(prec).max(axis=(1, 2)) + 1e-300)
    try:
        np.linalg.cholesky(prec + eps[:, None, None] * np.eye(D2))
    except np.linalg.LinAlgError:
        lo = np.linalg.eigvalsh(prec).min(axis=1)
        t = int(np.flatnonzero(lo < -eps)[0])
        raise ParameterError(f"precisions[{t}] is not positive semi-definite") from None
    return mu, prec, None


def mlpg_system(means, covariances=None, *, precisions=None, states=None):
    """The banded normal equations of MLPG.

    Parameters
    ----------
    means, covariances, precisions, states
        As in :func:`mlpg`.

    Returns
    -------
    ab : ndarray, shape (2D, T·D)
        ``Wᵀ P W`` in lower banded storage: ``ab[i − j, j] = A[i, j]`` for i ≥ j.
    rhs : ndarray, shape (T·D,)
        ``Wᵀ P μ``.
    """
    mu, Pt, idx = _precisions(means, covariances, precisions, states)
    # sums of blocks per row of the table, then per frame (with states=: a few dozen rows
    # instead of every frame; the same values as summing frame by frame)
    take = (lambda X: X) if idx is None else (lambda X: X[idx])
    T, D2 = mu.shape
    D = D2 // 2
    P = take(Pt)
    Pss, Psd = P[:, :D, :D], P[:, :D, D:]
    Pds, Pdd = P[:, D:, :D], P[:, D:, D:]
    Tss, Tsd, Tds, Tdd = Pt[:, :D, :D], Pt[:, :D, D:], Pt[:, D:, :D], Pt[:, D:, D:]
    ms, md = mu[:, :D], mu[:, D:]
    ein = np.einsum
    # diagonal blocks: B0ᵀ P_t B0 (+ B1ᵀ P_{t+1} B1 = Pdd_{t+1}); B0 = [I; I] (t ≥ 1), [I; 0] (t = 0)
    diag = take(Tss + Tsd + Tds + Tdd)
    diag[0] = Pss[0]
    diag[:-1] += Pdd[1:]
    # sub-diagonal blocks (t, t−1), t ≥ 1: B0ᵀ P_t B1 with B1 = [0; −I]
    sd = take(Tsd + Tdd)
    sub = -sd[1:]
    # right-hand side: B0ᵀ P_t μ_t + B1ᵀ P_{t+1} μ_{t+1}
    rhs = ein("tij,tj->ti", take(Tss + Tds), ms) + ein("tij,tj->ti", sd, md)
    rhs[0] = Pss[0] @ ms[0] + Psd[0] @ md[0]
    rhs[:-1] -= ein("tij,tj->ti", Pds[1:], ms[1:]) + ein("tij,tj->ti", Pdd[1:], md[1:])

    N = T * D
    ab = np.zeros((2 * D, N))
    base = np.arange(T) * D
    for a in range(D):
        for b in range(a + 1):  # lower triangle of the diagonal block
            ab[a - b, base + b] = diag[:, a, b]
        for b in range(D):  # full sub-diagonal block: row t·D + a, column (t−1)·D + b
            ab[D + a - b, base[:-1] + b] = sub[:, a, b]
    return ab, rhs.reshape(N)


def mlpg(means, covariances=None, *, precisions=None, states=None) -> np.ndarray:
    """Static trajectory maximising the static+delta likelihood (MLPG).

    Parameters
    ----------
    means : array_like, shape (n_frames, 2·D)
        Per-frame means μ_t = ``[static (D), delta (D)]``, e.g. degrees and degrees per frame.
    covariances : array_like, shape (n_frames, 2·D, 2·D) or (n_frames, 2·D), optional
        Full per-frame covariances Σ_t, or their diagonals.
    precisions : array_like, same shapes, optional
        Σ_t⁻¹ instead of Σ_t (exactly one of the two). A zero precision leaves that feature
        unconstrained (e.g. zero delta precision → statics = static means).
    states : array_like of int, shape (n_frames,), optional
        Frame t's covariance (precision) is row ``states[t]`` of ``covariances``
        (``precisions``), then of shape (n_states, 2·D, 2·D) or (n_states, 2·D): the same result
        as passing the rows frame by frame, with the checks made once per state (the states of
        an HMM path: a few dozen matrices for thousands of frames).

    Returns
    -------
    ndarray, shape (n_frames, D)
        The static trajectory ``c`` solving ``Wᵀ P W c = Wᵀ P μ``.

    Raises
    ------
    ParameterError
        Bad shapes, non-finite values, non-positive-definite covariances, or a singular system
        (e.g. zero static precision everywhere, which leaves a constant offset undetermined).
    """
    ab, rhs = mlpg_system(means, covariances, precisions=precisions, states=states)
    D = ab.shape[0] // 2
    try:
        c = linalg.solveh_banded(ab, rhs, lower=True, check_finite=False)
    except linalg.LinAlgError:
        raise ParameterError(
            "MLPG system WᵀPW is singular: the static precisions do not pin the trajectory "
            "down (give every frame a positive-definite static covariance)"
        ) from None
    return c.reshape(-1, D)
