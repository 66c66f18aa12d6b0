"""Learned step-iii variants (issue 11): models that read the prosody the label streams discard.

The paper's step iii (§4) maps the prosody label stream ℓ^p to gesture labels ℓ^g through Γ_gp,
frame by frame. On a real speaker the frame-aligned mutual information between ℓ^g and ℓ^p was at
the level of its shift null, while a windowed-prosody CCA with the gesture features was not:
the information is there, the five-label, frame-aligned representation throws it away. The
variants here change **only step iii** (which gesture label, when — or, for the regression, the
6-D gesture-feature trajectory itself), so steps iv–v and every control stay those of the paper
and Table 1 compares like with like. The paper's method (``joint_hmm``) is untouched.

This module trains and stores the variants (same layer as :mod:`analysis.models`); how they are
turned into motion (the hybrid Viterbi, MLPG) lives in :mod:`analysis.synthesis.beyond`.

``joint_hmm_lag``
    Γ_gp trained and decoded on ℓ^p delayed by the lag that maximises the training split's label
    coupling (:func:`label_lag_profile`), optionally with each prosody symbol carrying its
    position in its prosody segment (:func:`positional_symbols`).
``prosody_classifier``
    :class:`ProsodyClassifier`: per-frame gesture-label posteriors from windowed prosody
    (multinomial logistic regression, strength by blocked cross-validation).
``prosody_regression``
    :class:`ProsodyRegression`: ridge regression from windowed prosody to f^g (static + delta),
    strength by blocked cross-validation, residual covariance for generation.

All models are saved as plain data (npz + json), never pickle; scikit-learn is used for fitting
only, and the fitted coefficients are what is stored.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from analysis.core.errors import ModelError, ParameterError
from analysis.core.labels import mutual_information
from analysis.core.threads import blas_one_thread
from analysis.features.windows import delayed, windowed_prosody
from analysis.hmm.parallel import ParallelHMM
from analysis.models.stage2 import train_joint_model

__all__ = ["VARIANTS", "STEP3_VERSION", "label_lag_profile",
           "positional_symbols", "warm_start_gamma_gp_lag",
           "ProsodyRegression", "ProsodyClassifier", "Step3Models",
           "train_step3"]

#: The step-iii variants of issue 11.
VARIANTS = ("joint_hmm_lag", "prosody_classifier", "prosody_regression")
STEP3_VERSION = 1
#: Lags searched by default, frames at 30 fps (−1 s .. +1 s, the coupling issue's range).
DEFAULT_MAX_LAG = 30
#: Positions of a frame inside its prosody segment (:func:`positional_symbols`).
N_POSITIONS = 3


# ------------------------------------------------------------------------------- label coupling


def label_lag_profile(gesture_labels: Sequence[np.ndarray], prosody_labels: Sequence[np.ndarray],
                      n_gesture: int, n_prosody: int, max_lag: int = DEFAULT_MAX_LAG
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Pooled plug-in MI between ℓ^g_t and ℓ^p_{t−lag} for lag = −max_lag..max_lag.

    A small stand-in for :func:`analysis.evaluation.coupling.lag_profile` (issue 8) with the same
    sign convention (positive lag: gestures follow prosody). Frames whose partner falls outside
    the recording are dropped (no edge replication, which would inflate MI at long lags).

    Returns
    -------
    lags : ndarray of int, shape (2·max_lag + 1,)
    mi : ndarray, shape (2·max_lag + 1,), nats
    """
    if not isinstance(max_lag, (int, np.integer)) or max_lag < 0:
        raise ParameterError(f"max_lag={max_lag!r} must be a non-negative integer (frames)")
    lags = np.arange(-int(max_lag), int(max_lag) + 1)
    mi = np.empty(lags.size)
    for i, L in enumerate(lags):
        ga, pa = [], []
        for g, p in zip(gesture_labels, prosody_labels):
            g, p = np.asarray(g), np.asarray(p)
            if g.shape != p.shape:
                raise ParameterError(f"gesture and prosody labels differ in length ({g.size} vs "
                                     f"{p.size}): bring prosody labels to the gesture rate first")
            T = g.size
            if abs(L) >= T:
                continue
            ga.append(g[L:] if L >= 0 else g[:T + L])
            pa.append(p[:T - L] if L >= 0 else p[-L:])
        if not ga:
            raise ParameterError(f"max_lag={max_lag} is longer than every recording")
        mi[i] = mutual_information(np.concatenate(ga), np.concatenate(pa), n_gesture, n_prosody)
    return lags, mi


def positional_symbols(prosody_labels, n_positions: int = N_POSITIONS) -> np.ndarray:
    """ℓ^p with each frame's position inside its prosody run: symbol ``n_positions·ℓ^p + pos``.

    ``pos`` = 0 (start), 1 (middle), 2 (end): the run of length L is cut into thirds at
    ``floor(3·i/L)`` for frame i of the run (a 1- or 2-frame run has only start / start+end
    positions' worth of frames). Alphabet size ``n_positions · n_prosody``.

    >>> positional_symbols(np.array([1, 1, 1, 0, 0, 0, 0, 0, 0])).tolist()
    [3, 4, 5, 0, 0, 1, 1, 2, 2]
    """
    lab = np.asarray(prosody_labels, dtype=np.int64)
    if lab.ndim != 1 or lab.size == 0:
        raise ParameterError(f"prosody labels must be a non-empty 1-D stream, got {lab.shape}")
    starts = np.concatenate([[0], np.flatnonzero(lab[1:] != lab[:-1]) + 1])
    lengths = np.diff(np.concatenate([starts, [lab.size]]))
    run_start = np.repeat(starts, lengths)
    run_len = np.repeat(lengths, lengths)
    pos = (n_positions * (np.arange(lab.size) - run_start)) // run_len
    return n_positions * lab + pos


# ------------------------------------------------------------------------------- helpers


def _blocked_folds(n: int, n_folds: int):
    """Contiguous-block K-fold over ``n`` frames (no shuffling: frames are autocorrelated)."""
    from sklearn.model_selection import KFold
    return KFold(n_splits=n_folds, shuffle=False)


def _standardiser(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mean = X.mean(axis=0)
    scale = X.std(axis=0)
    scale[scale < 1e-12] = 1.0
    return mean, scale


def _check_pairs(xs, ys, what: str) -> None:
    if len(xs) != len(ys) or not xs:
        raise ParameterError(f"{what}: give one prosody stream per training recording "
                             f"({len(xs)} prosody vs {len(ys)} targets)")
    for i, (x, y) in enumerate(zip(xs, ys)):
        if np.asarray(x).shape[0] != np.asarray(y).shape[0]:
            raise ParameterError(f"{what}: recording {i} has {np.asarray(x).shape[0]} prosody "
                                 f"frames but {np.asarray(y).shape[0]} gesture frames; resample "
                                 "prosody to the gesture rate (to_gesture_rate) first")


def _save_npz(base: Path, kind: str, arrays: dict, meta: dict) -> None:
    base.parent.mkdir(parents=True, exist_ok=True)
    np.savez(base.with_name(base.name + ".npz"), **arrays)
    meta = {"class": kind, "version": STEP3_VERSION, **meta,
            "shapes": {k: list(np.shape(v)) for k, v in arrays.items()}}
    base.with_name(base.name + ".json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")


def _load_npz(base: Path, kind: str, expect: dict) -> tuple[dict, dict]:
    jpath, npath = base.with_name(base.name + ".json"), base.with_name(base.name + ".npz")
    for p in (jpath, npath):
        if not p.is_file():
            raise ModelError(f"model file {p} is missing: rerun the step-iii training "
                             "(analysis.models.variants.train_step3, notebook 05b)")
    try:
        meta = json.loads(jpath.read_text())
    except json.JSONDecodeError as exc:
        raise ModelError(f"{jpath} is not valid JSON ({exc}): retrain the step-iii models") from exc
    if meta.get("class") != kind or meta.get("version") != STEP3_VERSION:
        raise ModelError(f"{jpath} holds {meta.get('class')!r} version {meta.get('version')!r}, "
                         f"expected {kind!r} version {STEP3_VERSION}: retrain with this version")
    try:
        with np.load(npath, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:  # zipfile.BadZipFile, ValueError, OSError ...
        raise ModelError(f"{npath} is truncated or corrupt ({type(exc).__name__}): retrain the "
                         "step-iii models of this run") from None
    for k, ndim in expect.items():
        if k not in arrays or arrays[k].ndim != ndim:
            raise ModelError(f"{npath}: array {k!r} is missing or has the wrong shape; retrain")
    if meta.get("shapes") != {k: list(v.shape) for k, v in arrays.items()}:
        raise ModelError(f"{npath} does not match the shapes recorded in {jpath}: the files are "
                         "out of step; retrain")
    return arrays, meta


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

    def _X(self, prosody30) -> np.ndarray:
        return windowed_prosody(prosody30, half_width=self.half_width, stride=self.stride,
                                lag=self.lag)

    def fit(self, prosody30: Sequence[np.ndarray], gesture_features: Sequence[np.ndarray]
            ) -> "ProsodyRegression":
        """Fit on training recordings: prosody (T, 3) at 30 fps, f^g (T, 6) of the same frames."""
        from sklearn.linear_model import RidgeCV

        _check_pairs(prosody30, gesture_features, "ProsodyRegression.fit")
        X = np.concatenate([self._X(p) for p in prosody30])
        Y = np.concatenate([np.asarray(y, dtype=np.float64) for y in gesture_features])
        if len(X) < 2 * self.n_folds:
            raise ParameterError(f"{len(X)} training frames are too few for {self.n_folds}-fold CV")
        self.x_mean_, self.x_scale_ = _standardiser(X)
        Xs = (X - self.x_mean_) / self.x_scale_
        model = RidgeCV(alphas=np.asarray(self.alphas), cv=_blocked_folds(len(X), self.n_folds))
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

    def predict(self, prosody30) -> np.ndarray:
        """Conditional mean of f^g, shape (n_frames, 6), for prosody (n_frames, 3) at 30 fps."""
        if self.coef_ is None:
            raise ModelError("ProsodyRegression is not fitted: call fit() or load()")
        X = self._X(prosody30)
        if X.shape[1] != self.coef_.shape[1]:
            raise ParameterError(f"prosody has {X.shape[1]} windowed columns, the regression "
                                 f"was trained on {self.coef_.shape[1]}")
        return self.predict_features_std((X - self.x_mean_) / self.x_scale_)

    def save(self, base) -> None:
        _save_npz(Path(base), "ProsodyRegression",
                  {"coef": self.coef_, "intercept": self.intercept_, "x_mean": self.x_mean_,
                   "x_scale": self.x_scale_, "residual_cov": self.residual_cov_},
                  {"half_width": self.half_width, "stride": self.stride, "lag": self.lag,
                   "alphas": list(self.alphas), "n_folds": self.n_folds, "alpha": self.alpha_})

    @classmethod
    def load(cls, base) -> "ProsodyRegression":
        a, m = _load_npz(Path(base), "ProsodyRegression",
                         {"coef": 2, "intercept": 1, "x_mean": 1, "x_scale": 1, "residual_cov": 2})
        return cls(half_width=m["half_width"], stride=m["stride"], lag=m["lag"],
                   alphas=tuple(m["alphas"]), n_folds=m["n_folds"], coef_=a["coef"],
                   intercept_=a["intercept"], x_mean_=a["x_mean"], x_scale_=a["x_scale"],
                   alpha_=m["alpha"], residual_cov_=a["residual_cov"])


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

    def _X(self, prosody30) -> np.ndarray:
        return windowed_prosody(prosody30, half_width=self.half_width, stride=self.stride,
                                lag=self.lag)

    def fit(self, prosody30: Sequence[np.ndarray], gesture_labels: Sequence[np.ndarray]
            ) -> "ProsodyClassifier":
        """Fit on training recordings: prosody (T, 3) at 30 fps and ℓ^g (T,) of the same frames."""
        from sklearn.linear_model import LogisticRegressionCV

        _check_pairs(prosody30, gesture_labels, "ProsodyClassifier.fit")
        X = np.concatenate([self._X(p) for p in prosody30])
        y = np.concatenate([np.asarray(g, dtype=np.int64) for g in gesture_labels])
        if y.min() < 0 or y.max() >= self.n_labels:
            raise ParameterError(f"gesture labels must lie in 0..{self.n_labels - 1} "
                                 f"(n_labels={self.n_labels}), got {y.min()}..{y.max()}")
        counts = np.bincount(y, minlength=self.n_labels).astype(float)
        self.present_ = counts > 0
        self.prior_ = counts / counts.sum()
        self.x_mean_, self.x_scale_ = _standardiser(X)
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
                cv = LogisticRegressionCV(Cs=np.asarray(self.Cs), cv=_blocked_folds(len(ys), self.n_folds),
                                          scoring="neg_log_loss", max_iter=300, l1_ratios=(0.0,),
                                          use_legacy_attributes=False)
            except TypeError:  # older scikit-learn
                cv = LogisticRegressionCV(Cs=np.asarray(self.Cs),
                                          cv=_blocked_folds(len(ys), self.n_folds),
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

    def predict_proba(self, prosody30) -> np.ndarray:
        """P(ℓ^g_t = m | prosody window), shape (n_frames, n_labels); rows sum to 1."""
        if self.coef_ is None:
            raise ModelError("ProsodyClassifier is not fitted: call fit() or load()")
        X = self._X(prosody30)
        if X.shape[1] != self.coef_.shape[1]:
            raise ParameterError(f"prosody has {X.shape[1]} windowed columns, the classifier "
                                 f"was trained on {self.coef_.shape[1]}")
        z = ((X - self.x_mean_) / self.x_scale_) @ self.coef_.T + self.intercept_
        z[:, ~self.present_] = -np.inf
        z -= z.max(axis=1, keepdims=True)
        p = np.exp(z)
        return p / p.sum(axis=1, keepdims=True)

    def save(self, base) -> None:
        _save_npz(Path(base), "ProsodyClassifier",
                  {"coef": self.coef_, "intercept": self.intercept_, "x_mean": self.x_mean_,
                   "x_scale": self.x_scale_, "present": self.present_.astype(np.int8),
                   "prior": self.prior_},
                  {"n_labels": self.n_labels, "half_width": self.half_width, "stride": self.stride,
                   "lag": self.lag, "Cs": list(self.Cs), "n_folds": self.n_folds,
                   "train_stride": self.train_stride, "C": self.C_})

    @classmethod
    def load(cls, base) -> "ProsodyClassifier":
        a, m = _load_npz(Path(base), "ProsodyClassifier",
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


# ------------------------------------------------------------------------------- all variants


@dataclass
class Step3Models:
    """The trained step-iii variants of one run, saved as ``<run>/models/step3/``.

    Attributes
    ----------
    lag : int
        Frames by which gestures follow prosody on the training split (argmax of
        :func:`label_lag_profile`); used by all three variants.
    lag_profile : dict
        ``{"lags": [...], "mi": [...]}`` it was chosen from.
    positions : bool
        Whether ``gamma_gp_lag``'s prosody stream carries segment positions.
    gamma_gp_lag : ParallelHMM or None
    gamma_gp_lag_init : str
        How Γ_gp_lag was trained: ``"restarts"`` (from scratch), ``"warm"`` (warm start from Γ_gp)
        or ``"reused"`` (lag 0, no positions: Γ_gp itself); see :func:`train_step3`.
    classifier : ProsodyClassifier or None
    regression : ProsodyRegression or None
    """

    lag: int = 0
    lag_profile: dict = field(default_factory=dict)
    positions: bool = False
    gamma_gp_lag: ParallelHMM | None = None
    classifier: ProsodyClassifier | None = None
    regression: ProsodyRegression | None = None
    gamma_gp_lag_init: str = "restarts"

    def lagged_prosody_symbols(self, prosody_labels) -> np.ndarray:
        """The prosody stream ``gamma_gp_lag`` reads: ℓ^p delayed by ``lag`` (and positions)."""
        lp = np.asarray(prosody_labels, dtype=np.int64)
        if self.positions:
            lp = positional_symbols(lp)
        return delayed(lp, self.lag)

    def available(self) -> tuple[str, ...]:
        have = {"joint_hmm_lag": self.gamma_gp_lag, "prosody_classifier": self.classifier,
                "prosody_regression": self.regression}
        return tuple(k for k in VARIANTS if have[k] is not None)

    def save(self, directory) -> Path:
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        if self.gamma_gp_lag is not None:
            self.gamma_gp_lag.save(d / "gamma_gp_lag")
        if self.classifier is not None:
            self.classifier.save(d / "classifier")
        if self.regression is not None:
            self.regression.save(d / "regression")
        meta = {"version": STEP3_VERSION, "lag": int(self.lag), "positions": bool(self.positions),
                "lag_profile": self.lag_profile, "variants": list(self.available()),
                "gamma_gp_lag_init": self.gamma_gp_lag_init}
        (d / "step3.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        return d

    @classmethod
    def load(cls, directory) -> "Step3Models":
        d = Path(directory)
        path = d / "step3.json"
        if not path.is_file():
            raise ModelError(f"{path} is missing: {d} holds no step-iii variants; train them "
                             "(analysis.models.variants.train_step3, notebook 05b)")
        try:
            meta = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ModelError(f"{path} is not valid JSON ({exc}): retrain the step-iii variants") from exc
        if meta.get("version") != STEP3_VERSION:
            raise ModelError(f"{path} has version {meta.get('version')}, this code reads "
                             f"{STEP3_VERSION}: retrain the step-iii variants")
        have = set(meta.get("variants", []))
        return cls(lag=int(meta["lag"]), lag_profile=meta.get("lag_profile", {}),
                   positions=bool(meta.get("positions", False)),
                   gamma_gp_lag_init=str(meta.get("gamma_gp_lag_init", "restarts")),
                   gamma_gp_lag=_load_hmm(d / "gamma_gp_lag") if "joint_hmm_lag" in have else None,
                   classifier=ProsodyClassifier.load(d / "classifier") if "prosody_classifier" in have else None,
                   regression=ProsodyRegression.load(d / "regression") if "prosody_regression" in have else None)


def _load_hmm(base: Path) -> ParallelHMM:
    try:
        return ParallelHMM.load(base)
    except ModelError:
        raise
    except Exception as exc:  # zipfile.BadZipFile, ValueError, OSError, KeyError ...
        raise ModelError(f"{base}.npz is truncated or corrupt ({type(exc).__name__}): retrain the "
                         "step-iii variants of this run (delete models/step3, rerun notebook 05b)"
                         ) from None


def _check_gamma_gp(gamma_gp, n_gesture: int, n_prosody: int) -> None:
    """ParameterError unless ``gamma_gp`` is a fitted two-stream categorical Γ_gp of these
    alphabets."""
    ok = (isinstance(gamma_gp, ParallelHMM) and gamma_gp.emission == "categorical"
          and getattr(gamma_gp, "_fitted", False))
    widths = [b.shape[1] for b in gamma_gp.emissionprob_] if ok else None
    if not ok or widths != [n_gesture, n_prosody]:
        raise ParameterError(
            f"train_step3(gamma_gp=...): expected the fitted Γ_gp of these training labels "
            f"(categorical, symbol tables of widths [{n_gesture}, {n_prosody}]), got "
            f"{type(gamma_gp).__name__} with widths {widths}: pass the bundle's gamma_gp "
            "(analysis.models.train_joint_model on the same labels) or gamma_gp=None")


def _prosody_table_from_gesture_paths(gamma_gp: ParallelHMM, lagged_streams, n_symbols: int
                                      ) -> np.ndarray:
    """A starting prosody table for Γ_gp_lag, shape (K, n_symbols): the lagged ℓ^p's symbol
    frequencies in each Γ_gp state, the states read off Γ_gp's Viterbi paths of the gesture
    column alone (which the lag leaves unchanged), plus Γ_gp's pseudocount."""
    counts = np.full((gamma_gp.n_total, n_symbols), float(gamma_gp.pseudocount))
    for X in lagged_streams:
        _, path = gamma_gp.decode(X[:, :1], streams=[0])
        np.add.at(counts, (path, X[:, 1]), 1.0)
    return counts / counts.sum(axis=1, keepdims=True)


def warm_start_gamma_gp_lag(gamma_gp: ParallelHMM, lagged_streams: Sequence[np.ndarray], *,
                            lag: int, max_iter: int = 100, tol: float = 1e-4,
                            random_state=0) -> tuple[ParallelHMM, str]:
    """Γ_gp_lag warm-started from the trained Γ_gp (no positional symbols): ``(model, how)``.

    ``how`` is ``"reused"`` when ``lag == 0`` — the lagged stream is then the very stream Γ_gp
    was trained on, so Γ_gp_lag *is* ``gamma_gp`` (the same object, no refit) — and ``"warm"``
    otherwise: Γ_gp's parameters copied (:meth:`ParallelHMM.from_params`), then one EM run on the
    lagged streams (``fit(lagged_streams, init="given")``, which keeps the given alphabets and
    checks the column count; no restarts, no merge-split moves). Its EM settings are
    ``max_iter`` / ``tol`` / ``random_state`` (the last only re-seeds dead states); what defines
    the model (stream weights, pseudocount, end rule, backend) is Γ_gp's.

    Why a warm start is legitimate: the lagged training stream is the same two label streams with
    ℓ^p delayed by a few frames (≤ ``DEFAULT_MAX_LAG``, 1 s): the gesture column, its segments and
    the prosody runs' lengths are unchanged, only the prosody runs move against the gestures, so
    the lagged data's optimum lies near Γ_gp and EM from Γ_gp climbs to it (EM never lowers the
    likelihood — up to the pseudocount's smoothing — so it ends at least near Γ_gp's own
    likelihood of the lagged data). What moves is the prosody-given-state table; so EM starts
    twice and the higher final log-likelihood is kept:
    (a) Γ_gp's tables as they are, (b) Γ_gp's prosody table re-estimated on the lagged stream with
    the states of Γ_gp's Viterbi paths of the gesture column alone (which the lag does not change;
    :func:`_prosody_table_from_gesture_paths`). Choice: both, measured on the demo speaker with a
    planted 6-frame lag (3 × 30 s train, EM ≤ 100 iterations, seeds 0, 1): either one alone ended
    up to 0.043 nats/frame below the other; two EM runs cost little next to the restarts.
    What the warm start gives up is the restarts' and moves' search for a distant optimum:
    final log-likelihood warm − from scratch, nats/frame, on 3 × 30 s seeds 0, 1, 2: −0.020,
    +0.028, +0.044; at paper scale (3 × 7 min, seed 0): +0.054 (see :func:`train_step3`).
    """
    if lag == 0:
        return gamma_gp, "reused"
    streams = [np.asarray(X, dtype=np.int64) for X in lagged_streams]
    copied = [np.array(b, dtype=np.float64) for b in gamma_gp.emissionprob_]
    starts = (copied, [copied[0], _prosody_table_from_gesture_paths(gamma_gp, streams,
                                                                    copied[1].shape[1])])
    best = None
    for tables in starts:
        model = ParallelHMM.from_params(
            gamma_gp.selfloop_, gamma_gp.branch_entry_, emissionprob=tables,
            n_states=gamma_gp.n_states, n_symbols=[t.shape[1] for t in tables],
            stream_weights=gamma_gp.stream_weights, pseudocount=gamma_gp.pseudocount,
            backend=gamma_gp.backend, end=gamma_gp.end, n_jobs=gamma_gp.n_jobs, n_init=1,
            max_iter=max_iter, tol=tol, random_state=random_state).fit(streams, init="given")
        if best is None or model.monitor_[-1] > best.monitor_[-1]:
            best = model
    return best, "warm"


def train_step3(gesture_labels: Sequence[np.ndarray], prosody_labels: Sequence[np.ndarray],
                prosody30: Sequence[np.ndarray], gesture_features: Sequence[np.ndarray], *,
                n_gesture: int, n_prosody: int, variants=VARIANTS, lag: int | None = None,
                max_lag: int = DEFAULT_MAX_LAG, positions: bool = False,
                joint_branches: int = 6, joint_states: int = 4, n_init: int = 3,
                max_iter: int = 100, tol: float = 1e-4, random_state=0,
                half_width: int = 15, stride: int = 3,
                gamma_gp: ParallelHMM | None = None) -> Step3Models:
    """Train the step-iii variants on the training split.

    Parameters
    ----------
    gesture_labels, prosody_labels : list of ndarray, shape (T_r,)
        Stage-I labels ℓ^g, ℓ^p (30 fps) of every training recording.
    prosody30 : list of ndarray, shape (T_r, 3)
        f^p of the same recordings resampled to 30 fps.
    gesture_features : list of ndarray, shape (T_r, 6)
        f^g of the same recordings.
    lag : int, optional
        Fix the lag (notebook 05b passes the best lag of
        :func:`analysis.evaluation.coupling.label_coupling`'s pooled lag profile, the coupling
        diagnostic of the training split). Default: the argmax of :func:`label_lag_profile`
        over ±``max_lag`` frames — the same statistic computed non-circularly, here so that
        this layer does not import the evaluation layer above it.
    positions : bool
        Prosody symbols carry their segment position (start / middle / end,
        :func:`positional_symbols`) in Γ_gp_lag. Choice: off by default — it does not help
        consistently on held-out data. Measured on the demo speaker with a planted 6-frame lag
        (3 × 60 s train, 1 × 60 s test, EM 3 restarts × 30 iterations, 5 draws), held-out ε_e
        of ``joint_hmm_lag`` without → with positions: seed 0 3.37 → 3.53 (worse), seed 1
        3.30 → 2.97 (better); ε_m 1.17 → 1.23 and 1.30 → 1.10.
    joint_branches, joint_states, n_init, max_iter, tol, random_state
        Γ_gp_lag's topology and EM settings: those of Γ_gp (§3.2) unless told otherwise
        (``n_init`` and the merge-split moves only matter for a fit from scratch).
    gamma_gp : ParallelHMM, optional
        The main Γ_gp, trained on the joint streams of these same training labels
        (:func:`analysis.models.train_joint_model`; notebook 05b and ``bench_pipeline`` pass the
        bundle's). Given, Γ_gp_lag is **warm-started** from it (:func:`warm_start_gamma_gp_lag`)
        instead of being fitted from scratch: EM from Γ_gp's parameters (``fit(init="given")``,
        two starts, the better kept) replaces ``n_init`` restarts to convergence plus the
        merge-split moves; when the lag is 0 and ``positions`` is off, Γ_gp_lag *is* Γ_gp (the
        same object, no refit). Not used — Γ_gp_lag is fitted from scratch — for a Γ_gp of
        another topology than ``joint_branches`` × ``joint_states``, and with ``positions``.
        Choice (positions): a warm start from Γ_gp's prosody table expanded to the positional
        alphabet (each position symbol ``3·p + pos`` taking its base symbol p's probability
        split evenly over the three positions) or re-estimated per state, whichever ended
        higher, stayed well below the fit from scratch: at paper scale (demo, 3 × 7 min train,
        planted 6-frame lag, seed 0) −1.057 vs −0.973 nats/frame (on 3 × 30 s, seeds 0–2:
        −0.011, −0.031, +0.024), so the 15-symbol model keeps its restarts. Default ``None``:
        from scratch, as before. How Γ_gp_lag was trained is recorded in
        :attr:`Step3Models.gamma_gp_lag_init`.

        Cost (issue 11's speed target), measured at that paper scale on the shared 2-core box:
        Γ_gp_lag 0.85 s warm-started instead of 4.58 s from scratch (3 restarts to convergence +
        merge-split moves), log-likelihood of the lagged training streams −0.447 vs
        −0.501 nats/frame (the warm start ended higher). On the paper-scale demo without a
        planted lag (``bench/bench_pipeline.py``'s corpus, seed 0) the chosen lag is 0: Γ_gp_lag
        is Γ_gp, 0.04 s instead of 9.6 s (a from-scratch fit there is Γ_gp's own fit again, the
        same log-likelihood to the last digit).
    """


    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise ParameterError(f"unknown step-iii variants {unknown}: choose from {list(VARIANTS)}")
    lags, mi = label_lag_profile(gesture_labels, prosody_labels, n_gesture, n_prosody, max_lag)
    if lag is None:
        lag = int(lags[int(np.argmax(mi))])
    out = Step3Models(lag=int(lag), lag_profile={"lags": lags.tolist(), "mi": mi.tolist()},
                      positions=bool(positions))
    if "joint_hmm_lag" in variants:
        streams = [np.stack([np.asarray(g, dtype=np.int64), out.lagged_prosody_symbols(p)], axis=1)
                   for g, p in zip(gesture_labels, prosody_labels)]
        n_sym = n_prosody * (N_POSITIONS if positions else 1)
        if gamma_gp is not None:
            _check_gamma_gp(gamma_gp, n_gesture, n_prosody)
        if gamma_gp is not None and not positions and (gamma_gp.n_branches, gamma_gp.n_states) == (
                joint_branches, joint_states):
            out.gamma_gp_lag, out.gamma_gp_lag_init = warm_start_gamma_gp_lag(
                gamma_gp, streams, lag=out.lag, max_iter=max_iter, tol=tol,
                random_state=random_state)
        else:
            out.gamma_gp_lag = train_joint_model(streams, n_gesture=n_gesture, n_prosody=n_sym,
                                                 n_branches=joint_branches, n_states=joint_states,
                                                 n_init=n_init, max_iter=max_iter, tol=tol,
                                                 random_state=random_state)
            out.gamma_gp_lag_init = "restarts"
    if "prosody_classifier" in variants:
        out.classifier = ProsodyClassifier(n_labels=n_gesture, half_width=half_width,
                                           stride=stride, lag=out.lag).fit(prosody30, gesture_labels)
    if "prosody_regression" in variants:
        out.regression = ProsodyRegression(half_width=half_width, stride=stride,
                                           lag=out.lag).fit(prosody30, gesture_features)
    return out
