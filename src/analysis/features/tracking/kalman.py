"""Step 6 of §2.1: Kalman post-smoothing of the tracked angles.

The paper smooths the per-frame angles with a Kalman filter. Post-processing is offline, so
:func:`kalman_smooth` runs the filter forward and the Rauch–Tung–Striebel smoother back (a
smoother, not a lagging causal filter); frames without a trusted rigid fit are bridged.
"""

from __future__ import annotations

import numpy as np

from analysis.core.errors import FeatureError

__all__ = ["kalman_smooth"]


def kalman_smooth(z, valid=None, *, measurement_std: float = 0.15,
                  acceleration_std: float = 1.0) -> np.ndarray:
    """Constant-velocity Kalman filter + Rauch–Tung–Striebel smoother, per column.

    Model per angle (one frame = one time step): state ``[θ, θ']``, ``θ_k = θ_{k−1} +
    θ'_{k−1}``, ``θ'_k = θ'_{k−1} + a``, ``a ~ N(0, acceleration_std²)`` (discrete white-noise
    acceleration), measurement ``z_k = θ_k + N(0, measurement_std²)``. Frames with
    ``valid = False`` (or NaN) get no measurement update: the smoother bridges them along the
    constant-velocity prediction, pulled to the next valid frame.

    Parameters
    ----------
    z : array_like, shape (n_frames,) or (n_frames, d)
        Measurements (e.g. degrees).
    valid : array_like of bool, shape (n_frames,), optional
    measurement_std, acceleration_std : float
        Degrees and degrees per frame². Choice for head tracking (defaults 0.15°, 1.0°/frame²),
        from measurements on the demo speaker's smoke test recording rendered at 640×480
        (notebook 01b): the raw per-frame tracking error had std 0.17° (pitch), 0.10° (yaw),
        0.03° (roll), hence 0.15°; the demo's fastest gestures (an 11° shake in ≈ 1 s) reach
        ≈ 2°/frame², hence 1.0 (the comparison with other values: ``bench/README.md``,
        Tracking).

    Returns
    -------
    ndarray, same shape as ``z``
        Smoothed values; every frame finite once at least one frame is valid.
    """
    z = np.asarray(z, float)
    one = z.ndim == 1
    Z = z[:, None] if one else z
    n, dim = Z.shape
    ok = np.isfinite(Z).all(axis=1)
    if valid is not None:
        ok &= np.asarray(valid, bool)
    if not ok.any():
        raise FeatureError("kalman_smooth: no valid measurement at all; nothing to smooth "
                           "(tracking failed on every frame)")
    if measurement_std <= 0 or acceleration_std <= 0:
        raise FeatureError("kalman_smooth: measurement_std and acceleration_std must be > 0")
    F = np.array([[1.0, 1.0], [0.0, 1.0]])
    q = acceleration_std ** 2
    Q = q * np.array([[0.25, 0.5], [0.5, 1.0]])
    r = measurement_std ** 2
    first = int(np.argmax(ok))
    x = np.zeros((dim, 2))
    x[:, 0] = Z[first]
    P = np.array([[r, 0.0], [0.0, 100.0]])
    xf = np.empty((n, dim, 2))
    Pf = np.empty((n, 2, 2))
    xp_all = np.empty((n, dim, 2))
    Pp_all = np.empty((n, 2, 2))
    for k in range(n):
        if k > 0:
            x = x @ F.T
            P = F @ P @ F.T + Q
        xp_all[k], Pp_all[k] = x, P
        if ok[k]:
            S = P[0, 0] + r
            K = P[:, 0] / S
            x = x + (Z[k] - x[:, 0])[:, None] * K[None, :]
            P = P - np.outer(K, P[0, :])
        xf[k], Pf[k] = x, P
    xs = xf.copy()
    for k in range(n - 2, -1, -1):
        G = Pf[k] @ F.T @ np.linalg.inv(Pp_all[k + 1])
        xs[k] = xf[k] + (xs[k + 1] - xp_all[k + 1]) @ G.T
    out = xs[:, :, 0]
    return out[:, 0] if one else out

