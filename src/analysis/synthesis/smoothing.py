"""Post-smoothing of synthesised Euler angles (§4 step v).

"Median filter over 11 frames, then Gaussian low-pass over 15 frames", per angle axis.

Choices (the paper gives only the window lengths):

* the Gaussian is a 15-tap kernel with σ = 15 / 6 = 2.5 frames, so ±3σ spans the window;
  taps at integer offsets −7..7, normalised to sum to 1 (a constant is left unchanged);
* both filters pad the ends by repeating the edge frame (scipy ``mode='nearest'``), so the
  output has as many frames as the input and no zero-padding pulls the ends towards 0.
  Consequence: in the interior any spike shorter than ``median_frames // 2 + 1`` frames
  (6 for 11) is removed exactly by the median, but a spike touching the first or last frame
  is (partly) kept there, because the repeated edge frame is itself part of the spike.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy import ndimage

from analysis.core.errors import ParameterError

__all__ = ["MEDIAN_FRAMES", "GAUSSIAN_FRAMES", "gaussian_kernel", "median_nearest", "smooth_angles"]

#: median window of §4 step v (frames at 30 fps)
MEDIAN_FRAMES = 11
#: Gaussian window of §4 step v (frames at 30 fps)
GAUSSIAN_FRAMES = 15


def _check_window(name: str, n) -> int:
    if not isinstance(n, (int, np.integer)) or n < 1 or n % 2 == 0:
        raise ParameterError(f"{name}={n!r} must be a positive odd integer (frames); "
                             "use 1 to switch the filter off")
    return int(n)


def gaussian_kernel(n_frames: int = GAUSSIAN_FRAMES, sigma: float | None = None) -> np.ndarray:
    """Normalised Gaussian low-pass kernel.

    Parameters
    ----------
    n_frames : int, odd
        Number of taps (the window length).
    sigma : float, optional
        Standard deviation in frames; default ``n_frames / 6`` (±3σ spans the window).

    Returns
    -------
    ndarray, shape (n_frames,)
        ``exp(−k² / 2σ²)`` at k = −(n−1)/2 … (n−1)/2, divided by its sum.
    """
    n = _check_window("gaussian_frames", n_frames)
    sigma = n / 6.0 if sigma is None else float(sigma)
    if not np.isfinite(sigma) or sigma <= 0:
        raise ParameterError(f"sigma={sigma!r} must be a positive number of frames")
    k = np.arange(n) - (n - 1) / 2.0
    w = np.exp(-0.5 * (k / sigma) ** 2)
    return w / w.sum()


@njit(cache=True, nogil=True)
def _median_columns(a, m):
    """Running medians: a sorted copy of the window, one sample out and one in per frame."""
    T, C = a.shape
    h = m // 2
    out = np.empty_like(a)
    buf = np.empty(m)
    for c in range(C):
        for k in range(m):  # the first window (edge frame repeated)
            buf[k] = a[min(max(k - h, 0), T - 1), c]
        buf.sort()
        out[0, c] = buf[h]
        for t in range(1, T):
            old, new = a[max(t - 1 - h, 0), c], a[min(t + h, T - 1), c]
            p = 0
            while buf[p] != old:  # old is in the window
                p += 1
            while p > 0 and buf[p - 1] > new:  # slide the gap left past larger samples
                buf[p] = buf[p - 1]
                p -= 1
            while p < m - 1 and buf[p + 1] < new:  # ... or right past smaller ones
                buf[p] = buf[p + 1]
                p += 1
            buf[p] = new
            out[t, c] = buf[h]
    return out


def median_nearest(a, m: int) -> np.ndarray:
    """Running median of each column of ``a`` (n_frames, n_axes) over ``m`` frames (odd),
    the ends padded by repeating the edge frame: ``scipy.ndimage.median_filter(a, size=(m, 1),
    mode="nearest")``, value for value (a median is one of the window's samples; of equal
    samples 0.0 and −0.0 either may be returned). Choice: a compiled sliding window, several
    times faster than scipy's general rank filter on these thin arrays (synthesis smooths every
    draw of every system)."""
    m = _check_window("median_frames", m)
    a = np.ascontiguousarray(a, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise ParameterError("the median filter needs finite samples; a has NaN or inf")
    return _median_columns(a.reshape(a.shape[0], -1), m).reshape(a.shape)


def smooth_angles(angles, median_frames: int = MEDIAN_FRAMES,
                  gaussian_frames: int = GAUSSIAN_FRAMES,
                  sigma: float | None = None) -> np.ndarray:
    """Median then Gaussian smoothing of each angle axis (§4 step v).

    Parameters
    ----------
    angles : array_like, shape (n_frames, n_axes), degrees
        Usually (n_frames, 3) ``[pitch, yaw, roll]`` at 30 fps; a 1-D array is one axis.
    median_frames : int, odd
        Median window (default 11); 1 switches the median off.
    gaussian_frames : int, odd
        Gaussian window (default 15); 1 switches the low-pass off.
    sigma : float, optional
        Gaussian σ in frames; default ``gaussian_frames / 6``.

    Returns
    -------
    ndarray, same shape as ``angles``, degrees
    """
    a = np.asarray(angles, dtype=np.float64)
    if a.ndim not in (1, 2):
        raise ParameterError(f"angles must have shape (n_frames,) or (n_frames, n_axes), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ParameterError("angles contain NaN or inf; smoothing needs finite angles")
    m = _check_window("median_frames", median_frames)
    kern = gaussian_kernel(gaussian_frames, sigma)
    if a.shape[0] == 0:
        return a.copy()
    out = median_nearest(a, m) if m > 1 else a.copy()
    if kern.size > 1:
        out = ndimage.convolve1d(out, kern, axis=0, mode="nearest")
    return out
