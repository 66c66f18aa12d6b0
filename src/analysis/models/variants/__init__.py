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

from analysis.models.variants.classifier import ProsodyClassifier
from analysis.models.variants.common import STEP3_VERSION
from analysis.models.variants.lag import (DEFAULT_MAX_LAG, N_POSITIONS, label_lag_profile,
                                          positional_symbols, warm_start_gamma_gp_lag)
from analysis.models.variants.regression import ProsodyRegression
from analysis.models.variants.train import VARIANTS, Step3Models, train_step3

__all__ = ["VARIANTS", "STEP3_VERSION", "DEFAULT_MAX_LAG", "N_POSITIONS", "label_lag_profile",
           "positional_symbols", "warm_start_gamma_gp_lag", "ProsodyRegression",
           "ProsodyClassifier", "Step3Models", "train_step3"]
