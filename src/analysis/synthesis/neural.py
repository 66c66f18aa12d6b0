"""``neural`` (issue 24): the learned baseline's per-frame Gaussian turned into head motion.

:class:`~analysis.models.neural.NeuralProsodyModel` gives, for every frame, a diagonal Gaussian
N(μ_t, diag σ²_t) over the gesture features f^g = [θ, Δθ]. As for ``prosody_regression``
(:mod:`analysis.synthesis.beyond`), a trajectory is made by MLPG
(:func:`analysis.synthesis.mlpg.mlpg`) with the per-frame precisions diag(1/σ²_t):

``method="sample"`` (Table 1's draws)
    o_t ~ N(μ_t, diag σ²_t) independently per frame, then MLPG: the result is an exact draw of
    the trajectory model N(c̄, (WᵀPW)⁻¹) — the MLPG mean plus motion whose amount follows the
    predicted σ_t (so where the model expects the head to move, it moves).
``method="mlpg"``
    The MLPG mean trajectory c̄ (the conditional mean: small, smooth motion).

Then step v (median 11 + Gaussian 15 smoothing), as for every system of Table 1.
"""

from __future__ import annotations

import numpy as np

from analysis.core.errors import ModelError, ParameterError
from analysis.models.bundle import ModelBundle
from analysis.synthesis.mlpg import mlpg
from analysis.synthesis.smoothing import GAUSSIAN_FRAMES, MEDIAN_FRAMES, smooth_angles

__all__ = ["neural_angles"]


def neural_angles(models: ModelBundle, prosody_at_gesture_rate, rng, method: str = "sample", *,
                  median_frames: int = MEDIAN_FRAMES, gaussian_frames: int = GAUSSIAN_FRAMES
                  ) -> np.ndarray:
    """Euler angles (n_frames, 3), degrees, of the ``neural`` system for prosody (n_frames, 3)
    at ``models.fps``. ``rng``: ``np.random.Generator`` or seed (used by ``method="sample"``)."""
    net = getattr(models, "neural", None)
    if net is None:
        raise ModelError("this model bundle has no neural baseline (models/neural.npz): train "
                         "it with analysis.models.neural.train_neural (notebook 05b) and save "
                         "the bundle")
    if method not in ("sample", "mlpg"):
        raise ParameterError(f"method={method!r}: choose 'sample' or 'mlpg'")
    mu, var = net.predict(prosody_at_gesture_rate)
    if method == "sample":
        rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        mu = mu + rng.standard_normal(mu.shape) * np.sqrt(var)
    raw = mlpg(mu, var)          # diagonal covariances (T, 6)
    return smooth_angles(raw, median_frames=median_frames, gaussian_frames=gaussian_frames)
