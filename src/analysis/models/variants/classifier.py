"""``prosody_classifier``: per-frame gesture-label posteriors from windowed prosody."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from analysis.core.errors import ModelError, ParameterError
from analysis.core.threads import blas_one_thread
from analysis.features.windows import windowed_prosody
from analysis.models.variants.common import (blocked_folds, check_pairs, load_npz, save_npz,
                                             standardiser)


# ------------------------------------------------------------------------------- classifier


@dataclass
class ProsodyClassifier:
    """Per-frame gesture-label posteriors from windowed prosody (``prosody_classifier``).

    Multinomial logistic regression (softmax, L2 penalty) on standardised windowed prosody,
    ``LogisticRegressionCV`` choosing the strength C by cross-validated log-loss.

    Parameters
    ----------
    n_labels : int
        Gesture alphabet (M of Λ_g).
    half_width, stride, lag : int
        Window, as in :class:`ProsodyRegression`.
    Cs : sequence of float
        Inverse strengths tried. Choice: 6 values on 10^−3 .. 10^2.
    n_folds : int
        Choice: 3 contiguous blocks (autocorrelated frames; see :class:`ProsodyRegression`).
    train_stride : int
        Fit on every ``train_stride``-th training frame. Choice: 3 (one frame per 100 ms, the
        window's tap spacing) — adjacent 30 fps frames of a low-passed prosody window are nearly
        duplicates, so this cuts the cost of the 18 CV fits 3× (paper scale, 3 × 7 min: 2.8 s CPU
        with stride 2 on the shared 2-core box) at a negligible loss of information; the prior is
        counted on all frames.

    Attributes
    ----------
    coef_ : ndarray, shape (n_labels, n_features); intercept_ : (n_labels,)
        On standardised inputs. Rows of labels absent from training are zero, and their
        posterior is exactly 0 (``present_``).
    present_ : ndarray of bool, shape (n_labels,)
    prior_ : ndarray, shape (n_labels,)
        Training frequency of every label (the P(ℓ) that turns posteriors into scaled likelihoods).
    C_ : float
    """

    n_labels: int = 5
    half_width: int = 15
    stride: int = 3
    lag: int = 0
    Cs: tuple = tuple(np.logspace(-3, 2, 6).tolist())
    n_folds: int = 3
    train_stride: int = 3
    coef_: np.ndarray | None = None
    intercept_: np.ndarray | None = None
    x_mean_: np.ndarray | None = None
    x_scale_: np.ndarray | None = None
    present_: np.ndarray | None = None
    prior_: np.ndarray | None = None
    C_: float | None = None

    def _X(self, prosody_at_gesture_rate) -> np.ndarray:
        return windowed_prosody(prosody_at_gesture_rate, half_width=self.half_width, stride=self.stride,
                                lag=self.lag)

    def fit(self, prosody_at_gesture_rate: Sequence[np.ndarray], gesture_labels: Sequence[np.ndarray]
            ) -> "ProsodyClassifier":
        """Fit on training recordings: prosody (T, 3) at 30 fps and ℓ^g (T,) of the same frames."""
        from sklearn.linear_model import LogisticRegressionCV

        check_pairs(prosody_at_gesture_rate, gesture_labels, "ProsodyClassifier.fit")
        X = np.concatenate([self._X(p) for p in prosody_at_gesture_rate])
        y = np.concatenate([np.asarray(g, dtype=np.int64) for g in gesture_labels])
        if y.min() < 0 or y.max() >= self.n_labels:
            raise ParameterError(f"gesture labels must lie in 0..{self.n_labels - 1} "
                                 f"(n_labels={self.n_labels}), got {y.min()}..{y.max()}")
        counts = np.bincount(y, minlength=self.n_labels).astype(float)
        self.present_ = counts > 0
        self.prior_ = counts / counts.sum()
        self.x_mean_, self.x_scale_ = standardiser(X)
        Xs = ((X - self.x_mean_) / self.x_scale_)[::self.train_stride]
        ys = y[::self.train_stride]
        F = X.shape[1]
        self.coef_ = np.zeros((self.n_labels, F))
        self.intercept_ = np.zeros(self.n_labels)
        classes = np.unique(ys)
        if classes.size < 2:
            raise ParameterError("ProsodyClassifier.fit: the training gesture labels hold a single "
                                 "label; there is nothing to classify")
        with warnings.catch_warnings(), blas_one_thread():
            warnings.simplefilter("ignore", category=FutureWarning)
            from sklearn.exceptions import ConvergenceWarning
            warnings.simplefilter("ignore", category=ConvergenceWarning)
            try:
                cv = LogisticRegressionCV(Cs=np.asarray(self.Cs), cv=blocked_folds(len(ys), self.n_folds),
                                          scoring="neg_log_loss", max_iter=300, l1_ratios=(0.0,),
                                          use_legacy_attributes=False)
            except TypeError:  # older scikit-learn
                cv = LogisticRegressionCV(Cs=np.asarray(self.Cs),
                                          cv=blocked_folds(len(ys), self.n_folds),
                                          scoring="neg_log_loss", max_iter=300)
            cv.fit(Xs, ys)
            C = float(np.ravel(cv.C_)[0])
        W, b = np.atleast_2d(cv.coef_), np.atleast_1d(cv.intercept_)
        self.C_ = C
        if classes.size == 2:  # binary: one row for the second class
            W = np.vstack([-W / 2, W / 2])
            b = np.array([-b[0] / 2, b[0] / 2])
        self.coef_[classes] = W
        self.intercept_[classes] = b
        return self

    def predict_proba(self, prosody_at_gesture_rate) -> np.ndarray:
        """P(ℓ^g_t = m | prosody window), shape (n_frames, n_labels); rows sum to 1."""
        if self.coef_ is None:
            raise ModelError("ProsodyClassifier is not fitted: call fit() or load()")
        X = self._X(prosody_at_gesture_rate)
        if X.shape[1] != self.coef_.shape[1]:
            raise ParameterError(f"prosody has {X.shape[1]} windowed columns, the classifier "
                                 f"was trained on {self.coef_.shape[1]}")
        z = ((X - self.x_mean_) / self.x_scale_) @ self.coef_.T + self.intercept_
        z[:, ~self.present_] = -np.inf
        z -= z.max(axis=1, keepdims=True)
        p = np.exp(z)
        return p / p.sum(axis=1, keepdims=True)

    def save(self, base) -> None:
        save_npz(Path(base), "ProsodyClassifier",
                  {"coef": self.coef_, "intercept": self.intercept_, "x_mean": self.x_mean_,
                   "x_scale": self.x_scale_, "present": self.present_.astype(np.int8),
                   "prior": self.prior_},
                  {"n_labels": self.n_labels, "half_width": self.half_width, "stride": self.stride,
                   "lag": self.lag, "Cs": list(self.Cs), "n_folds": self.n_folds,
                   "train_stride": self.train_stride, "C": self.C_})

    @classmethod
    def load(cls, base) -> "ProsodyClassifier":
        a, m = load_npz(Path(base), "ProsodyClassifier",
                         {"coef": 2, "intercept": 1, "x_mean": 1, "x_scale": 1, "present": 1,
                          "prior": 1})
        if a["coef"].shape[0] != m["n_labels"]:
            raise ModelError(f"{base}.npz: {a['coef'].shape[0]} coefficient rows for "
                             f"n_labels={m['n_labels']}; retrain")
        return cls(n_labels=m["n_labels"], half_width=m["half_width"], stride=m["stride"],
                   lag=m["lag"], Cs=tuple(m["Cs"]), n_folds=m["n_folds"],
                   train_stride=m["train_stride"], coef_=a["coef"], intercept_=a["intercept"],
                   x_mean_=a["x_mean"], x_scale_=a["x_scale"], present_=a["present"].astype(bool),
                   prior_=a["prior"], C_=m["C"])


