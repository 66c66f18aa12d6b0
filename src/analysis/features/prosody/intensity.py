"""Intensity I of §2.2: Kaiser-weighted energy per 10 ms frame, in dB re. full scale.

``E_k = Σ_j w_j x²[c_k + j]`` with ``w`` a 32 ms Kaiser window, β = 20, centred on sample
``c_k = round(k · sr · 0.01)``; ``intensity_db = 10·log10(E_k / Σ w)`` (a ±1 constant reads 0 dB,
a full-scale sine −3.01 dB), floored at :data:`INTENSITY_FLOOR_DB`.
"""

from __future__ import annotations

import functools

import numpy as np

from analysis.features.prosody.params import HOP_S, n_frames_for

__all__ = ["INTENSITY_WINDOW_S", "KAISER_BETA", "INTENSITY_FLOOR_DB", "kaiser_window",
           "windowed_energy", "intensity_db"]

#: Intensity window length (s) and Kaiser β, §2.2.
INTENSITY_WINDOW_S = 0.032
KAISER_BETA = 20.0
#: Floor of the raw intensity, dB re. full scale (digital silence).
INTENSITY_FLOOR_DB = -100.0


@functools.lru_cache(maxsize=8)
def _kaiser(n: int) -> np.ndarray:
    """``numpy.kaiser(n, KAISER_BETA)``, read-only (it is cached)."""
    w = np.kaiser(n, KAISER_BETA)
    w.flags.writeable = False
    return w


def kaiser_window(sr: float) -> np.ndarray:
    """The 32 ms, β = 20 Kaiser window of §2.2, odd length ``2·round(0.016·sr) + 1``.

    ``numpy.kaiser`` (symmetric, the same window as ``scipy.signal.windows.kaiser(n, β,
    sym=True)``; it spares the first call importing ``scipy.signal``, ~0.7 s of CPU). Cached
    per length and read-only.
    """
    half = int(round(INTENSITY_WINDOW_S / 2 * sr))
    return _kaiser(2 * half + 1)



def windowed_energy(x: np.ndarray, sr: float, n_frames: int | None = None,
                    chunk: int = 2048) -> np.ndarray:
    """Kaiser-weighted energy ``E_k = Σ_j w_j x²[c_k + j]`` per 10 ms frame (§2.2).

    Parameters
    ----------
    x : ndarray, shape (n_samples,)
        Samples, full scale ±1.
    sr : float
        Sampling rate, Hz.
    n_frames : int, optional
        Default :func:`n_frames_for`.

    Returns
    -------
    ndarray, shape (n_frames,), float64
        Linear energy (full-scale² · samples); frame k is centred on sample ``round(k·sr·0.01)``,
        the signal is zero-padded at both ends.
    """
    x = np.asarray(x, dtype=np.float64)
    w = kaiser_window(sr)
    half = (w.size - 1) // 2
    if n_frames is None:
        n_frames = n_frames_for(x.size, sr)
    centres = np.round(np.arange(n_frames) * sr * HOP_S).astype(np.int64)
    need = int(centres[-1]) + half + 1 if n_frames else 0
    x2 = np.zeros(max(need, x.size) + 2 * half + 1)
    x2[half:half + x.size] = x * x
    hop = sr * HOP_S
    if n_frames and hop == int(hop):
        # integral hop (160 samples at 16 kHz): frame k's window starts at k · hop, so one
        # strided view holds every window without the fancy-indexed copies below (3.5× faster)
        frames = np.lib.stride_tricks.as_strided(
            x2, shape=(n_frames, w.size), strides=(int(hop) * x2.strides[0], x2.strides[0]),
            writeable=False)
        return frames @ w
    view = np.lib.stride_tricks.sliding_window_view(x2, w.size)
    out = np.empty(n_frames)
    for s in range(0, n_frames, chunk):
        out[s:s + chunk] = view[centres[s:s + chunk]] @ w
    return out


def intensity_db(x: np.ndarray, sr: float, n_frames: int | None = None) -> np.ndarray:
    """Raw intensity ``10·log10(E_k / Σ w)`` in dB re. full scale, floored at -100 dB."""
    e = windowed_energy(x, sr, n_frames) / kaiser_window(sr).sum()
    return 10.0 * np.log10(np.maximum(e, 10.0 ** (INTENSITY_FLOOR_DB / 10.0)))

