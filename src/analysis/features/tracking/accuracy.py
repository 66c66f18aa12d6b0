"""How well a tracker recovers known head angles (§2.1's front end checked against a truth).

The demo speaker and the ray-cast test head are rendered from known angles; this module
scores tracked angles against them, with block-bootstrap confidence intervals and the
still-head control that any useful tracker must beat.
"""

from __future__ import annotations

import numpy as np

from analysis.core.errors import FeatureError

__all__ = ["tracking_accuracy"]


def tracking_accuracy(est, truth, *, rng: np.random.Generator, n_boot: int = 1000,
                      block: int = 30) -> dict:
    """Per-axis accuracy of tracked angles against known ones, with a control and 95 % CIs.

    Parameters
    ----------
    est, truth : array_like, shape (T, 3), degrees
        Tracked and true angles, both relative to the same reference frame.
    rng : numpy.random.Generator
        Draws the bootstrap blocks.
    n_boot : int
    block : int
        Circular moving-block bootstrap block length in frames (1 s at 30 fps). Choice:
        errors of neighbouring frames are correlated (smoother, shared features), so frames
        are resampled in blocks (the CI of an i.i.d. bootstrap would be too narrow), wrapped
        around the end so that every frame is drawn equally often.

    Returns
    -------
    dict
        Per axis name: ``mae`` and ``mae_ci`` (degrees), ``corr`` and ``corr_ci``,
        ``control_mae`` — the MAE of the *still-head control* (angles ≡ 0, the reference
        pose), which any useful tracker must beat — and ``rmse``.
    """
    est, truth = np.asarray(est, float), np.asarray(truth, float)
    if est.shape != truth.shape or est.ndim != 2 or est.shape[1] != 3 or len(est) < 2 * block:
        raise FeatureError(f"tracking_accuracy needs two (T >= {2 * block}, 3) arrays of the "
                           f"same shape, got {est.shape} and {truth.shape}")
    T = len(est)
    starts = rng.integers(0, T, size=(n_boot, int(np.ceil(T / block))))
    idx = ((starts[:, :, None] + np.arange(block)) % T).reshape(n_boot, -1)[:, :T]
    out = {}
    for j, name in enumerate(("pitch", "yaw", "roll")):
        e, t = est[:, j], truth[:, j]
        err = np.abs(e - t)
        boot_mae = err[idx].mean(axis=1)
        eb, tb = e[idx], t[idx]
        eb = eb - eb.mean(axis=1, keepdims=True)
        tb = tb - tb.mean(axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            boot_r = (eb * tb).sum(1) / np.sqrt((eb ** 2).sum(1) * (tb ** 2).sum(1))
        out[name] = {
            "mae": float(err.mean()),
            "mae_ci": [float(v) for v in np.percentile(boot_mae, [2.5, 97.5])],
            "rmse": float(np.sqrt(np.mean((e - t) ** 2))),
            "corr": float(np.corrcoef(e, t)[0, 1]),
            "corr_ci": [float(v) for v in np.nanpercentile(boot_r, [2.5, 97.5])],
            "control_mae": float(np.abs(t).mean()),
        }
    return out
