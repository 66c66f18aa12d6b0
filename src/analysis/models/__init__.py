"""Trained models over a corpus: Stage I (§3.1), Stage II (§3.2), the step-iii variants, the bundle.

:mod:`~analysis.models.stage1` fits Λ_g and Λ_p, :mod:`~analysis.models.stage2` fits Γ_gp and the
IOHMM baseline, :mod:`~analysis.models.variants` the step-iii variants that read the prosody
around each frame, and :mod:`~analysis.models.bundle` stores them all for synthesis.
"""

from analysis.models.bundle import BUNDLE_VERSION, ModelBundle
from analysis.models.stage1 import (FPS_TOLERANCE, GESTURE_DEFAULTS, PROSODY_DEFAULTS, gesture_rate,
                                    hmm_fit_kwargs, prosody_labels_at_gesture_rate,
                                    train_gesture_model, train_prosody_model, train_stage1)
from analysis.models.stage2 import (IOHMM_DEFAULTS, JOINT_DEFAULTS, joint_label_stream,
                                    label_statistics, train_iohmm, train_joint_model,
                                    train_stage2)

__all__ = ["BUNDLE_VERSION", "ModelBundle", "FPS_TOLERANCE", "GESTURE_DEFAULTS", "PROSODY_DEFAULTS",
           "gesture_rate", "hmm_fit_kwargs", "prosody_labels_at_gesture_rate", "train_gesture_model",
           "train_prosody_model", "train_stage1", "IOHMM_DEFAULTS", "JOINT_DEFAULTS", "joint_label_stream",
           "label_statistics", "train_iohmm", "train_joint_model", "train_stage2"]
