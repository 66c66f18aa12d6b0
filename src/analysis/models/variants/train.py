"""All step-iii variants together: trained on a corpus's labels, stored as ``models/step3/``."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from analysis.core.errors import ModelError, ParameterError
from analysis.features.windows import delayed
from analysis.hmm.parallel import ParallelHMM
from analysis.models.stage2 import train_joint_model
from analysis.models.variants.classifier import ProsodyClassifier
from analysis.models.variants.common import STEP3_VERSION
from analysis.models.variants.lag import (DEFAULT_MAX_LAG, N_POSITIONS, check_gamma_gp,
                                          label_lag_profile, positional_symbols,
                                          warm_start_gamma_gp_lag)
from analysis.models.variants.regression import ProsodyRegression

#: The step-iii variants of issue 11.
VARIANTS = ("joint_hmm_lag", "prosody_classifier", "prosody_regression")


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



def train_step3(gesture_labels: Sequence[np.ndarray], prosody_labels: Sequence[np.ndarray],
                prosody_at_gesture_rate: Sequence[np.ndarray],
                gesture_features: Sequence[np.ndarray], *,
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
    prosody_at_gesture_rate : list of ndarray, shape (T_r, 3)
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

        Cost: the warm start is several times cheaper than a fit from scratch and ended higher
        at paper scale (the figures are in bench/README.md, History).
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
            check_gamma_gp(gamma_gp, n_gesture, n_prosody)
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
                                           stride=stride, lag=out.lag).fit(prosody_at_gesture_rate, gesture_labels)
    if "prosody_regression" in variants:
        out.regression = ProsodyRegression(half_width=half_width, stride=stride,
                                           lag=out.lag).fit(prosody_at_gesture_rate, gesture_features)
    return out
