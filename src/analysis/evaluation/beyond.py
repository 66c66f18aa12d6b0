"""The step-iii variants of issue 11 as Table-1 systems, each with its shifted-prosody control.

Importing this module registers, in :data:`analysis.evaluation.registry.REGISTRY`:

``joint_hmm_lag`` (+ ``joint_hmm_lag_shifted``)
    Γ_gp_lag on ℓ^p delayed by the training lag (:func:`analysis.synthesis.beyond.lagged_joint_labels`).
``prosody_classifier`` (+ ``prosody_classifier_shifted``)
    Windowed-prosody posteriors through the hybrid Viterbi of Λ_g (:func:`~analysis.synthesis.beyond.classifier_labels`).
``prosody_regression`` (+ ``prosody_regression_shifted``)
    Ridge regression to f^g, MLPG, step v (:func:`~analysis.synthesis.beyond.regression_angles`).
``neural`` (+ ``neural_shifted``)
    Issue 24's learned baseline: a small dilated CNN from f^p to a per-frame Gaussian over f^g,
    sampled, MLPG, step v (:func:`~analysis.synthesis.neural.neural_angles`); needs a bundle with
    ``models/neural`` (:func:`analysis.models.neural.train_neural`).

Every one of them reads the prosody of :class:`~analysis.evaluation.registry.SystemInput` — the
draw's gap fill, shifted for the ``*_shifted`` control exactly as for ``shifted_prosody`` — so
``V − V_shifted`` in ``metrics.json["differences_vs_shifted"]`` is the effect of the prosody's
timing on V. The paper's systems and controls are untouched; these systems need a bundle with
``models/step3`` (:func:`analysis.models.variants.train_step3`) and are not in the evaluation's default
systems: they are registered with ``default=False``, so ``systems=None`` (notebook 05) never
evaluates them; notebook 05b names them (:data:`DEFAULT_VARIANTS`, :func:`beyond_systems`).
"""

from __future__ import annotations

import numpy as np

from analysis.core.errors import ParameterError
from analysis.evaluation.registry import (REGISTRY, SYSTEMS, SystemInput, label_system,
                                          register_system)
from analysis.features.prosody import to_gesture_rate
from analysis.models.variants import VARIANTS
from analysis.synthesis.beyond import classifier_labels, lagged_joint_labels, regression_angles
from analysis.synthesis.neural import neural_angles

__all__ = ["VARIANTS", "BEYOND", "DEFAULT_VARIANTS", "prosody_at_gesture_rate", "beyond_systems"]

#: Everything :func:`beyond_systems` can add: the step-iii variants and the neural baseline.
BEYOND = (*VARIANTS, "neural")

#: The variants :func:`beyond_systems` selects by default: those that beat their own shifted
#: control (95 % interval of V − V_shifted below 0 on ε_e and ε_m) on the demo speaker with a
#: planted lag (tests/test_step3_systems.py) *and* keep the motion's distribution. Choice:
#: ``prosody_regression`` is left out although it beats its shifted control there (4 × 30 s
#: demo, lag 6 frames, 5 draws: ε_e 3.71 vs 4.42, difference −0.71 [−0.88, −0.50]): it is the
#: continuous *baseline* — its conditional-mean motion is small and smooth, and it loses on the
#: distribution metrics (velocity Hellinger 0.82 vs 0.65 for ``joint_hmm``, CCA gap 0.33 vs
#: 0.06). It stays selectable (notebook 05b evaluates all three by default: ``variants="all"``).
DEFAULT_VARIANTS = ("joint_hmm_lag", "prosody_classifier")


def prosody_at_gesture_rate(inp: SystemInput) -> np.ndarray:
    """The input's f^p (100 Hz) at the gesture rate, ``(n_frames, 3)`` (linear interpolation)."""
    return to_gesture_rate(inp.prosody, n_frames=inp.n_frames, src_rate=inp.prosody_rate,
                           dst_rate=inp.models.fps, kind="features")


def _regression_motion(inp: SystemInput, rng: np.random.Generator) -> np.ndarray:
    return regression_angles(inp.models, prosody_at_gesture_rate(inp), rng, method=inp.method)


def _neural_motion(inp: SystemInput, rng: np.random.Generator) -> np.ndarray:
    return neural_angles(inp.models, prosody_at_gesture_rate(inp), rng, method=inp.method)


_SPECS = {
    "joint_hmm_lag": (label_system(lambda inp: lagged_joint_labels(inp.models, inp.prosody_labels)),
                      "Γ_gp trained and decoded on ℓ^p delayed by the training split's lag"),
    "prosody_classifier": (label_system(
        lambda inp: classifier_labels(inp.models, prosody_at_gesture_rate(inp))),
                           "windowed-prosody label posteriors through a hybrid Viterbi of Λ_g"),
    "prosody_regression": (_regression_motion,
                           "ridge regression from windowed prosody to f^g, MLPG, step v"),
    "neural": (_neural_motion, "dilated CNN from f^p to a per-frame Gaussian over f^g, sampled, "
                               "MLPG, step v (issue 24)"),
}
for _name, (_motion, _desc) in _SPECS.items():
    if _name not in REGISTRY:  # re-import (importlib.reload) must not register twice
        register_system(_name, _motion, prosody_driven=True, description=_desc, default=False)


def beyond_systems(variants=DEFAULT_VARIANTS, *, paper: bool = True) -> tuple[str, ...]:
    """Systems for Table 1 with the variants: the paper's systems and controls (when ``paper``),
    then every variant (or ``"neural"``, :data:`BEYOND`) followed by its ``*_shifted`` control."""
    unknown = [v for v in variants if v not in BEYOND]
    if unknown:
        raise ParameterError(f"unknown step-iii variants {unknown}: choose from {list(BEYOND)}")
    out = list(SYSTEMS) if paper else []
    for v in variants:
        out += [v, f"{v}_shifted"]
    return tuple(out)
