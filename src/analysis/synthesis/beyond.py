"""Step iii, otherwise (issue 11): the variants of :mod:`analysis.models.variants` turned into motion.

Each variant replaces only step iii of §4; steps iv (generation from Λ_g's branches) and v
(median 11 + Gaussian 15 smoothing) are the paper's, so every control (``*_shifted``, random
labels, …) compares like with like.

``joint_hmm_lag``
    Γ_gp_lag decodes ℓ^p delayed by the training split's lag (Γ_p, prosody stream only), then
    per frame the gesture label maximising P(ℓ^g | s) — exactly the paper's step iii on a
    delayed stream.
``prosody_classifier``
    A hybrid HMM/classifier (Bourlard & Morgan 1994): the classifier's per-frame posteriors
    P(m | window_t) are divided by the training priors P(m) — *scaled likelihoods*, proportional
    to p(window_t | m) — and used as the emissions of every state of branch m of **Λ_g**, whose
    left-to-right branches, self-loops (durations) and branch-entry probabilities (transitions)
    are kept as trained. The Viterbi path (:func:`hybrid_viterbi`) gives labels in gesture-length
    runs (at least N = 10 frames each, Λ_g's minimum gesture) instead of frame-wise argmax
    flicker. Choice: posterior exponent 1 (no tuning of the likelihood/transition balance).
``prosody_regression``
    No labels: the ridge regression's conditional mean of f^g = [θ, Δθ] per frame, with the
    training residual covariance as the per-frame Gaussian, generated through MLPG
    (:func:`analysis.synthesis.mlpg.mlpg`) — ``method="mlpg"``: the MLPG mean trajectory;
    ``method="sample"``: a draw from N(mean, residual cov) per frame projected by MLPG (the
    analogue of step iv's sampling: an exact draw from the trajectory model). Then step v.
"""

from __future__ import annotations


import numpy as np

from analysis.core.errors import ModelError, ParameterError
from analysis.hmm.backends import get_backend
from analysis.models.bundle import ModelBundle
from analysis.synthesis.mlpg import mlpg
from analysis.synthesis.smoothing import GAUSSIAN_FRAMES, MEDIAN_FRAMES, smooth_angles

__all__ = ["POSTERIOR_FLOOR", "scaled_log_likelihoods", "hybrid_viterbi", "lagged_joint_labels",
           "classifier_labels", "regression_angles", "variant_labels"]

#: Posteriors and priors are floored here before the log (a label the classifier rules out is
#: heavily penalised, never impossible, so a path always exists).
POSTERIOR_FLOOR = 1e-6


def scaled_log_likelihoods(posteriors, prior, n_states: int) -> np.ndarray:
    """log [P(m | x_t) / P(m)] repeated over the ``n_states`` states of branch m: (T, M·N).

    Parameters
    ----------
    posteriors : array_like, shape (T, M); rows sum to 1
    prior : array_like, shape (M,)
    n_states : int — N, states per branch
    """
    P = np.asarray(posteriors, dtype=np.float64)
    pi = np.asarray(prior, dtype=np.float64)
    if P.ndim != 2 or pi.shape != (P.shape[1],):
        raise ParameterError(f"posteriors (T, M) and prior (M,) disagree: {P.shape} vs {pi.shape}")
    if not np.all(np.isfinite(P)) or np.any(P < 0):
        raise ParameterError("posteriors must be finite and non-negative")
    ll = np.log(np.maximum(P, POSTERIOR_FLOOR)) - np.log(np.maximum(pi, POSTERIOR_FLOOR))
    return np.repeat(ll, int(n_states), axis=1)


def hybrid_viterbi(lambda_g, posteriors, prior) -> tuple[float, np.ndarray]:
    """Viterbi path of Λ_g's topology with scaled-likelihood emissions.

    Maximises ``log π_{m_1} + Σ_t log a(s_{t−1}, s_t) + Σ_t log[P(m(s_t) | x_t) / P(m(s_t))]
    + log exit(s_T)`` over state paths of Λ_g (start in a first state, end in a last state),
    with Λ_g's transition structure (:meth:`ParallelHMM.edge_list`).

    Parameters
    ----------
    lambda_g : ParallelHMM
    posteriors : ndarray, shape (T, M)
    prior : ndarray, shape (M,)

    Returns
    -------
    score : float
    state_path : ndarray of int64, shape (T,); labels are ``state_path // N``.
    """
    M, N = int(lambda_g.n_branches), int(lambda_g.n_states)
    P = np.asarray(posteriors, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != M:
        raise ParameterError(f"posteriors must have shape (n_frames, {M}) for Λ_g's {M} "
                             f"branches, got {P.shape}")
    if P.shape[0] < N:
        raise ParameterError(f"{P.shape[0]} frames are fewer than one gesture branch "
                             f"(N = {N} frames)")
    log_b = scaled_log_likelihoods(P, prior, N)
    src, dst, log_a, log_start, log_end = lambda_g.edge_list()
    score, path = get_backend(getattr(lambda_g, "backend", "numba")).viterbi(
        np.ascontiguousarray(log_b), src, dst, log_a, log_start, log_end)
    return float(score), np.asarray(path, dtype=np.int64)


def _step3(models: "ModelBundle"):
    s3 = getattr(models, "step3", None)
    if s3 is None:
        raise ModelError("this model bundle has no step-iii variants (models/step3): train them "
                         "with analysis.models.variants.train_step3 (notebook 05b) and save the bundle")
    return s3


def lagged_joint_labels(models: "ModelBundle", prosody_labels) -> np.ndarray:
    """``joint_hmm_lag``: the paper's step iii with Γ_gp_lag on the delayed prosody stream."""
    s3 = _step3(models)
    if s3.gamma_gp_lag is None:
        raise ModelError("the bundle's step-iii variants lack Γ_gp_lag (joint_hmm_lag): retrain "
                         "with 'joint_hmm_lag' in variants")
    lp = s3.lagged_prosody_symbols(prosody_labels)
    X = np.stack([np.zeros_like(lp), lp], axis=1)
    _, path = s3.gamma_gp_lag.decode(X, streams=[1])
    return np.asarray(s3.gamma_gp_lag.most_likely_symbols(path, stream=0), dtype=np.int64)


def classifier_labels(models: "ModelBundle", prosody_at_gesture_rate) -> np.ndarray:
    """``prosody_classifier``: hybrid Viterbi of the posteriors through Λ_g's branches."""
    s3 = _step3(models)
    if s3.classifier is None:
        raise ModelError("the bundle's step-iii variants lack the classifier: retrain with "
                         "'prosody_classifier' in variants")
    post = s3.classifier.predict_proba(prosody_at_gesture_rate)
    _, path = hybrid_viterbi(models.lambda_g, post, s3.classifier.prior_)
    return path // int(models.lambda_g.n_states)


def regression_angles(models: "ModelBundle", prosody_at_gesture_rate, rng, method: str = "sample", *,
                      median_frames: int = MEDIAN_FRAMES, gaussian_frames: int = GAUSSIAN_FRAMES
                      ) -> np.ndarray:
    """``prosody_regression``: Euler angles (n_frames, 3), MLPG from the regression, then step v."""
    s3 = _step3(models)
    if s3.regression is None:
        raise ModelError("the bundle's step-iii variants lack the regression: retrain with "
                         "'prosody_regression' in variants")
    if method not in ("sample", "mlpg"):
        raise ParameterError(f"method={method!r}: choose 'sample' or 'mlpg'")
    mu = s3.regression.predict(prosody_at_gesture_rate)
    C = s3.regression.residual_cov_
    T, D2 = mu.shape
    if method == "sample":
        rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        L = np.linalg.cholesky(C + 1e-9 * np.trace(C) / D2 * np.eye(D2))
        mu = mu + rng.standard_normal((T, D2)) @ L.T
    try:
        np.linalg.cholesky(C)
    except np.linalg.LinAlgError:
        raise ModelError("the regression's residual covariance is not positive definite (a "
                         "constant gesture feature?): retrain the step-iii variants on more varied "
                         "recordings") from None
    # one inverse, not one per frame (mlpg's covariance path inverts each of the T copies), as
    # one state's row (mlpg's states=): the same system, checked once, where T broadcast copies
    # were checked frame by frame (symmetry, a Cholesky factor each: (T, 2D, 2D) temporaries
    # that grew this variant's evaluation 2.2–2.3× from 4 × 7 to 4 × 14 minutes, session 21)
    raw = mlpg(mu, precisions=np.linalg.inv(C)[None], states=np.zeros(T, dtype=np.intp))
    return smooth_angles(raw, median_frames=median_frames, gaussian_frames=gaussian_frames)


def variant_labels(models: "ModelBundle", system: str, prosody_labels, prosody_at_gesture_rate) -> np.ndarray:
    """Gesture labels ℓ^g (30 fps) of a label-producing variant."""
    if system == "joint_hmm_lag":
        return lagged_joint_labels(models, prosody_labels)
    if system == "prosody_classifier":
        return classifier_labels(models, prosody_at_gesture_rate)
    raise ParameterError(f"{system!r} is not a label-producing step-iii variant: use "
                         "'joint_hmm_lag' or 'prosody_classifier' (prosody_regression gives "
                         "angles: regression_angles)")
