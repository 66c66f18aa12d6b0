"""``prosody_regression``: ridge regression from windowed prosody to f^g (static + delta)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from analysis.core.errors import ModelError, ParameterError
from analysis.core.threads import blas_one_thread
from analysis.features.windows import windowed_prosody
from analysis.models.variants.common import (block_bounds, check_pairs, load_npz, save_npz,
                                             standardiser)


# ------------------------------------------------------------------------------- blocked CV

#: rows per chunk of the fold predictions (all strengths at once: chunk × 6·n_alphas floats)
_PRED_CHUNK = 4096


def blocked_ridge_cv(X: np.ndarray, Y: np.ndarray, alphas, n_folds: int) -> np.ndarray:
    """Mean held-out R² of ridge regression (with intercept) for every strength in ``alphas``,
    over ``n_folds`` contiguous blocks of the rows (``KFold(n_folds, shuffle=False)``): what
    ``RidgeCV(alphas, cv=KFold(n_folds))`` ranks, computed from the folds' sufficient statistics.

    Each fold's training Gram matrix is the total minus the fold's own (one pass over ``X``), so
    the cost is linear in the frames and independent of the number of strengths; sklearn's grid
    search refits ``Ridge`` once per strength and fold (65 passes that centre and copy the
    training rows, and fall out of cache on an hour of speech: bench/README.md, issue 23). The
    held-out predictions of all strengths are formed directly from the fold's rows, and R² is
    sklearn's ``r2_score`` (uniform average over the outputs; an output constant on the fold
    scores 1 if predicted exactly, else 0).

    Parameters
    ----------
    X : ndarray, shape (n, p)
    Y : ndarray, shape (n, q)
    alphas : sequence of float, positive
    n_folds : int, 2 <= n_folds <= n

    Returns
    -------
    ndarray, shape (len(alphas),)
        Mean held-out R² per strength (``argmax``: the strength ``RidgeCV`` chooses).
    """
    X = np.asarray(X, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    if Y.ndim == 1:
        Y = Y[:, None]
    a = np.asarray(alphas, dtype=np.float64).ravel()
    n, p = X.shape
    q = Y.shape[1]
    bounds = block_bounds(n, n_folds)
    # per-fold raw moments, Y centred on its overall mean (ridge with an intercept does not see
    # the shift; it keeps Σxyᵀ free of cancellation)
    Yc = Y - Y.mean(axis=0)
    sx = np.empty((n_folds, p))
    sy = np.empty((n_folds, q))
    gxx = np.empty((n_folds, p, p))
    gxy = np.empty((n_folds, p, q))
    for f, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:])):
        xf, yf = X[lo:hi], Yc[lo:hi]
        sx[f], sy[f] = xf.sum(axis=0), yf.sum(axis=0)
        gxx[f], gxy[f] = xf.T @ xf, xf.T @ yf
    scores = np.zeros((n_folds, a.size))
    eye = np.eye(p)
    for f, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:])):
        m = n - (hi - lo)
        mx = (sx.sum(axis=0) - sx[f]) / m
        my = (sy.sum(axis=0) - sy[f]) / m
        cxx = gxx.sum(axis=0) - gxx[f] - m * np.outer(mx, mx)
        cxy = gxy.sum(axis=0) - gxy[f] - m * np.outer(mx, my)
        # coefficients (p, q) and intercepts (q,) of every strength, side by side
        B = np.concatenate([np.linalg.solve(cxx + al * eye, cxy) for al in a], axis=1)
        b0 = np.tile(my, a.size) - mx @ B
        yt = Y[lo:hi]      # raw, as r2_score sees it (a constant output has ss_tot == 0)
        ss_res = np.zeros(a.size * q)
        for c in range(lo, hi, _PRED_CHUNK):
            e = min(hi, c + _PRED_CHUNK)
            r = np.tile(Yc[c:e], a.size) - (X[c:e] @ B + b0)
            ss_res += np.einsum("ij,ij->j", r, r)
        ss_tot = ((yt - yt.mean(axis=0)) ** 2).sum(axis=0)
        ss_res = ss_res.reshape(a.size, q)
        with np.errstate(divide="ignore", invalid="ignore"):
            r2 = np.where(ss_tot > 0, 1.0 - ss_res / ss_tot, np.where(ss_res == 0, 1.0, 0.0))
        scores[f] = r2.mean(axis=1)
    return scores.mean(axis=0)


# ------------------------------------------------------------------------------- regression


@dataclass
class ProsodyRegression:
    """Ridge regression from windowed prosody to the gesture features f^g (``prosody_regression``).

    Parameters
    ----------
    half_width, stride, lag : int
        Window of :func:`analysis.features.windows.windowed_prosody` (frames at 30 fps).
    alphas : sequence of float
        Ridge strengths tried on standardised inputs. Choice: 13 values on 10^−2 .. 10^4.
    n_folds : int
        Choice: 5 contiguous blocks of the concatenated training frames (what
        ``RidgeCV(cv=KFold(5))`` scores, not the default leave-one-out/GCV, which autocorrelated
        frames make far too optimistic), scored by :func:`blocked_ridge_cv`; the final fit on all
        frames is sklearn's ``Ridge`` at the chosen strength, as ``RidgeCV`` refits.

    Attributes
    ----------
    coef_ : ndarray, shape (6, n_features) — on standardised inputs
    intercept_ : ndarray, shape (6,)
    x_mean_, x_scale_ : ndarray, shape (n_features,)
    alpha_ : float — the strength CV chose
    residual_cov_ : ndarray, shape (6, 6)
        Covariance of the training residuals f^g − prediction (degrees², degrees²/frame², …):
        the per-frame Gaussian MLPG generates from (:mod:`analysis.synthesis.beyond`).
    """

    half_width: int = 15
    stride: int = 3
    lag: int = 0
    alphas: tuple = tuple(np.logspace(-2, 4, 13).tolist())
    n_folds: int = 5
    coef_: np.ndarray | None = None
    intercept_: np.ndarray | None = None
    x_mean_: np.ndarray | None = None
    x_scale_: np.ndarray | None = None
    alpha_: float | None = None
    residual_cov_: np.ndarray | None = None

    def _X(self, prosody_at_gesture_rate) -> np.ndarray:
        return windowed_prosody(prosody_at_gesture_rate, half_width=self.half_width, stride=self.stride,
                                lag=self.lag)

    def fit(self, prosody_at_gesture_rate: Sequence[np.ndarray], gesture_features: Sequence[np.ndarray]
            ) -> "ProsodyRegression":
        """Fit on training recordings: prosody (T, 3) at 30 fps, f^g (T, 6) of the same frames."""
        from sklearn.linear_model import Ridge  # late: sklearn costs ~2 s to import

        check_pairs(prosody_at_gesture_rate, gesture_features, "ProsodyRegression.fit")
        X = np.concatenate([self._X(p) for p in prosody_at_gesture_rate])
        Y = np.concatenate([np.asarray(y, dtype=np.float64) for y in gesture_features])
        if len(X) < 2 * self.n_folds:
            raise ParameterError(f"{len(X)} training frames are too few for {self.n_folds}-fold CV")
        self.x_mean_, self.x_scale_ = standardiser(X)
        Xs = (X - self.x_mean_) / self.x_scale_
        with blas_one_thread():
            self.alpha_ = float(self.alphas[int(np.argmax(blocked_ridge_cv(
                Xs, Y, self.alphas, self.n_folds)))])
            model = Ridge(alpha=self.alpha_, fit_intercept=True, solver="auto").fit(Xs, Y)
        self.coef_ = np.atleast_2d(model.coef_)
        self.intercept_ = np.atleast_1d(model.intercept_)
        R = Y - self.predict_features_std(Xs)
        self.residual_cov_ = np.atleast_2d(np.cov(R, rowvar=False))
        return self

    def predict_features_std(self, Xs: np.ndarray) -> np.ndarray:
        return Xs @ self.coef_.T + self.intercept_

    def predict(self, prosody_at_gesture_rate) -> np.ndarray:
        """Conditional mean of f^g, shape (n_frames, 6), for prosody (n_frames, 3) at 30 fps."""
        if self.coef_ is None:
            raise ModelError("ProsodyRegression is not fitted: call fit() or load()")
        X = self._X(prosody_at_gesture_rate)
        if X.shape[1] != self.coef_.shape[1]:
            raise ParameterError(f"prosody has {X.shape[1]} windowed columns, the regression "
                                 f"was trained on {self.coef_.shape[1]}")
        return self.predict_features_std((X - self.x_mean_) / self.x_scale_)

    def save(self, base) -> None:
        save_npz(Path(base), "ProsodyRegression",
                  {"coef": self.coef_, "intercept": self.intercept_, "x_mean": self.x_mean_,
                   "x_scale": self.x_scale_, "residual_cov": self.residual_cov_},
                  {"half_width": self.half_width, "stride": self.stride, "lag": self.lag,
                   "alphas": list(self.alphas), "n_folds": self.n_folds, "alpha": self.alpha_})

    @classmethod
    def load(cls, base) -> "ProsodyRegression":
        a, m = load_npz(Path(base), "ProsodyRegression",
                         {"coef": 2, "intercept": 1, "x_mean": 1, "x_scale": 1, "residual_cov": 2})
        return cls(half_width=m["half_width"], stride=m["stride"], lag=m["lag"],
                   alphas=tuple(m["alphas"]), n_folds=m["n_folds"], coef_=a["coef"],
                   intercept_=a["intercept"], x_mean_=a["x_mean"], x_scale_=a["x_scale"],
                   alpha_=m["alpha"], residual_cov_=a["residual_cov"])


