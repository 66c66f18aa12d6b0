"""The pitch low-pass of §2.2: a zero-phase Butterworth filter without ``scipy.signal``.

The processed pitch contour P is low-passed (5 Hz, order 4 by default: prosodic patterns span
several syllables, ≈ 4–5 syllables/s) forward and backward, exactly as
``scipy.signal.sosfiltfilt(butter(order, cutoff, fs=fs, output="sos"), x, padtype="odd")``
would; written here as a few ``numpy.convolve`` calls so that the first extraction does not pay
for importing ``scipy.signal`` (~0.7 s of CPU).
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["butter_lowpass_response", "zero_phase_lowpass"]


@functools.lru_cache(maxsize=16)
def butter_lowpass_response(order: int, cutoff_hz: float, fs: float
                            ) -> tuple[np.ndarray, float, int]:
    """Impulse response of the digital Butterworth low-pass of ``scipy.signal.butter``.

    The same filter as ``butter(order, cutoff_hz, fs=fs, output="sos")`` (analog prototype
    poles ``−exp(iπm / 2N)``, pre-warped bilinear transform, zeros at z = −1, unit gain at DC),
    run as its cascade of second-order sections (one first-order section for odd orders) on a
    unit impulse until the remaining tail is below 1e-17 of the response's sum of magnitudes
    (bounded by the slowest pole: 314 samples for order 4 at 5 Hz / 100 Hz).

    Returns
    -------
    h : ndarray, shape (n_taps,), read-only
    gain : float
        The DC gain ``H(1)`` (1 up to rounding), exact, for the infinite constant history that
        :func:`zero_phase_lowpass` assumes before the signal.
    n_sections : int
        Number of sections (``scipy.signal.sosfiltfilt``'s default pad length is
        ``3 · (2 · n_sections + 1)``).
    """
    order = int(order)
    m = np.arange(-order + 1, order, 2)
    proto = -np.exp(1j * np.pi * m / (2 * order))
    warped = 4.0 * math.tan(math.pi * cutoff_hz / fs)  # 2 · fs' · tan(π Wn / 2), fs' = 2
    pa = warped * proto
    pd = (4.0 + pa) / (4.0 - pa)
    k = float(np.real(warped ** order / np.prod(4.0 - pa)))
    # sections: conjugate pairs (upper half plane), then the real pole of an odd order
    pairs = pd[np.imag(pd) > 1e-12]
    real = pd[np.abs(np.imag(pd)) <= 1e-12].real
    sections = [(1.0, 2.0, 1.0, -2.0 * z.real, abs(z) ** 2) for z in pairs]
    sections += [(1.0, 1.0, 0.0, -float(r), 0.0) for r in real]
    gain = k
    for b0, b1, b2, a1, a2 in sections:
        gain *= (b0 + b1 + b2) / (1.0 + a1 + a2)
    radius = float(np.max(np.abs(pd)))
    n = int(math.ceil(-41.0 / math.log10(radius) * 0.5 + 8 * order)) if radius > 0 else 8 * order
    while True:
        x = [0.0] * n
        x[0] = k
        for b0, b1, b2, a1, a2 in sections:
            y = [0.0] * n
            x1 = x2 = y1 = y2 = 0.0
            for i in range(n):
                xi = x[i]
                yi = b0 * xi + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2
                y[i] = yi
                x2, x1, y2, y1 = x1, xi, y1, yi
            x = y
        h = np.asarray(x)
        tail = np.abs(h[-max(8, n // 8):]).sum()
        if tail < 1e-17 * np.abs(h).sum():
            break
        n *= 2
    h.flags.writeable = False
    return h, float(gain), len(sections)


def zero_phase_lowpass(x: np.ndarray, h: np.ndarray, gain: float, padlen: int) -> np.ndarray:
    """Forward-backward filtering as ``scipy.signal.sosfiltfilt(sos, x, padtype="odd", padlen)``.

    ``x`` is extended at both ends by odd reflection over ``padlen`` samples; each pass starts
    from the steady state of a constant input equal to its first sample (sosfiltfilt's
    ``sosfilt_zi · x[0]``), i.e. it is the convolution with the impulse response ``h`` of the
    signal preceded by that constant forever, the constant's infinite history contributing
    ``x[0] · (gain − Σ_{k ≤ n} h_k)`` at sample n. Agrees with scipy to ~1e-15 (tests), and is a
    few plain ``numpy.convolve`` calls: no ``scipy.signal`` import, no per-call linear solve.
    """
    x = np.asarray(x, dtype=np.float64)
    if padlen > 0:
        x = np.concatenate([2 * x[0] - x[padlen:0:-1], x, 2 * x[-1] - x[-2:-padlen - 2:-1]])
    y = _causal_from_steady_state(x, h, gain)
    y = _causal_from_steady_state(y[::-1], h, gain)[::-1]
    return y[padlen:x.size - padlen] if padlen > 0 else y


def _causal_from_steady_state(x: np.ndarray, h: np.ndarray, gain: float) -> np.ndarray:
    """``h * x`` (causal, first ``x.size`` samples) plus the response to ``x[0]`` held before."""
    n = x.size
    y = np.convolve(x, h)[:n]
    cum = np.cumsum(h)
    hist = np.full(n, gain - cum[-1]) if n > h.size else gain - cum[:n]
    if n > h.size:
        hist[:h.size] = gain - cum
    return y + x[0] * hist

