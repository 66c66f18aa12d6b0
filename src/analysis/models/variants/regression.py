"""``prosody_regression``: ridge regression from windowed prosody to f^g (static + delta)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from analysis.core.errors import ModelError, ParameterError
from analysis.core.threads import blas_one_thread
from analysis.features.windows import windowed_prosody
from analysis.models.variants.common import (blocked_folds, check_pairs, load_npz, save_npz,
                                             standardiser)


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
        Choice: 5 contiguous blocks of the concatenated training frames (``RidgeCV(cv=KFold(5))``,
        not the default leave-one-out/GCV, which autocorrelated frames make far too optimistic).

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
        from sklearn.linear_model import RidgeCV

        check_pairs(prosody_at_gesture_rate, gesture_features, "ProsodyRegression.fit")
        X = np.concatenate([self._X(p) for p in prosody_at_gesture_rate])
        Y = np.concatenate([np.asarray(y, dtype=np.float64) for y in gesture_features])
        if len(X) < 2 * self.n_folds:
            raise ParameterError(f"{len(X)} training frames are too few for {self.n_folds}-fold CV")
        self.x_mean_, self.x_scale_ = standardiser(X)
        Xs = (X - self.x_mean_) / self.x_scale_
        model = RidgeCV(alphas=np.asarray(self.alphas), cv=blocked_folds(len(X), self.n_folds))
        with blas_one_thread():
            model.fit(Xs, Y)
        self.coef_ = np.atleast_2d(model.coef_)
        self.intercept_ = np.atleast_1d(model.intercept_)
        self.alpha_ = float(model.alpha_)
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


