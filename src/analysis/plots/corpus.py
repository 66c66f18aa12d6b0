"""Corpus figures (notebook 00): the waveform and the pose angles, with label shading."""

from __future__ import annotations

from typing import Sequence

import numpy as np
from matplotlib.figure import Figure

from analysis.core.errors import ParameterError

from analysis.plots.common import shade_labels


def plot_waveform(audio, sr: int, *, labels=None, label_rate: float = 30.0,
                  label_names: Sequence[str] | None = None, f0=None, f0_rate: float = 100.0,
                  title: str | None = None, max_points: int = 20000) -> Figure:
    """Audio waveform, optionally with a shaded label stream and an F0 track.

    Parameters
    ----------
    audio : array_like, shape (n_samples,)
        Mono samples, full scale ±1.
    sr : int
        Sample rate, Hz.
    labels : array_like of int, shape (n_frames,), optional
        E.g. the planted prosody labels at ``label_rate``.
    label_rate : float
        Frame rate of ``labels`` (Hz).
    label_names : sequence of str, optional
        Legend names of the label values.
    f0 : array_like, shape (n_f0,), optional
        F0 in Hz at ``f0_rate`` (0 = unvoiced, not drawn), on a second y axis.
    f0_rate : float
        Frame rate of ``f0`` (Hz).
    title : str, optional
    max_points : int
        The waveform is drawn as a min/max envelope over at most this many bins.

    Returns
    -------
    Figure
    """
    x = np.asarray(audio, dtype=np.float64)
    if x.ndim != 1 or x.size == 0:
        raise ParameterError(f"audio must be a non-empty 1-D array, got shape {x.shape}")
    if not sr > 0:
        raise ParameterError(f"sr={sr!r} must be a positive sample rate in Hz")
    fig = Figure(figsize=(11, 3.2), layout="constrained")
    ax = fig.add_subplot()
    n_bins = min(max_points, x.size)
    edges = np.linspace(0, x.size, n_bins + 1).astype(np.int64)
    edges = np.unique(edges)
    lo = np.minimum.reduceat(x, edges[:-1])
    hi = np.maximum.reduceat(x, edges[:-1])
    t = edges[:-1] / sr
    ax.fill_between(t, lo, hi, color="0.25", lw=0.4, step="post")
    ax.set_xlim(0, x.size / sr)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("amplitude (full scale)")
    if labels is not None:
        shade_labels(ax, labels, label_rate, label_names)
    if f0 is not None:
        f = np.asarray(f0, dtype=np.float64)
        ax2 = ax.twinx()
        tf = np.arange(f.size) / f0_rate
        ax2.plot(tf, np.where(f > 0, f, np.nan), color="crimson", lw=1.2, label="F0")
        ax2.set_ylabel("F0 (Hz)", color="crimson")
    if title:
        ax.set_title(title)
    return fig


def plot_pose_angles(angles, fps: float, *, labels=None, label_names: Sequence[str] | None = None,
                     title: str | None = None) -> Figure:
    """Head Euler angles, one panel each, optionally with a shaded label stream.

    Parameters
    ----------
    angles : array_like, shape (n_frames, 3), degrees
        [pitch, yaw, roll] (about x, y, z).
    fps : float
        Frame rate, Hz.
    labels : array_like of int, shape (n_frames,), optional
        E.g. the planted gesture labels (same frame rate).
    label_names : sequence of str, optional
    title : str, optional

    Returns
    -------
    Figure
    """
    a = np.asarray(angles, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] == 0:
        raise ParameterError(f"angles must have shape (n_frames, 3) [pitch, yaw, roll], "
                             f"got {a.shape}")
    if not fps > 0:
        raise ParameterError(f"fps={fps!r} must be a positive frame rate in Hz")
    fig = Figure(figsize=(11, 5.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    t = np.arange(a.shape[0]) / fps
    for i, (ax, name) in enumerate(zip(axes, ("pitch (x)", "yaw (y)", "roll (z)"))):
        ax.plot(t, a[:, i], color="k", lw=1.0)
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_ylabel(f"{name} (°)")
        if labels is not None:
            shade_labels(ax, labels, fps, label_names, legend=(i == 0))
    axes[-1].set_xlim(0, a.shape[0] / fps)
    axes[-1].set_xlabel("time (s)")
    if title:
        axes[0].set_title(title)
    return fig
