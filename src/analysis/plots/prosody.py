"""Prosody figures (notebook 01): waveform envelope, pitch with activity, f^p."""

from __future__ import annotations


import numpy as np
from matplotlib.figure import Figure

from analysis.features.prosody import FEATURE_NAMES, ProsodyFeatures


# ------------------------------------------------------------------------- prosody (notebook 01)


def _shade_active(ax, pf: ProsodyFeatures, **kw) -> None:
    for start, stop in np.asarray(pf.utterances).reshape(-1, 2):
        ax.axvspan(start, stop, color=kw.get("color", "tab:green"), alpha=kw.get("alpha", 0.15),
                   lw=0)


def plot_waveform_envelope(ax, x: np.ndarray, sr: float, pf: ProsodyFeatures | None = None,
                           max_points: int = 20000) -> None:
    """Waveform (decimated to ``max_points`` min/max pairs for speed), active utterances shaded."""
    x = np.asarray(x, dtype=np.float64)
    step = max(1, x.size // max_points)
    n = x.size // step * step
    blocks = x[:n].reshape(-1, step)
    t = (np.arange(blocks.shape[0]) * step + step / 2) / sr
    ax.fill_between(t, blocks.min(axis=1), blocks.max(axis=1), color="0.3", lw=0)
    if pf is not None:
        _shade_active(ax, pf)
    ax.set_ylabel("amplitude\n(full scale)")
    ax.set_xlim(0, x.size / sr)


def plot_pitch_activity(ax, pf: ProsodyFeatures) -> None:
    """Raw Praat pitch (Hz, dots) with the active utterances shaded; intensity on a twin axis."""
    t = pf.times
    _shade_active(ax, pf)
    ax.plot(t, pf.pitch_hz, ".", ms=2, color="tab:blue", label="pitch (Hz)")
    ax.set_ylabel("pitch (Hz)")
    fl, ce = pf.params.get("pitch_floor"), pf.params.get("pitch_ceiling")
    if fl is not None and ce is not None:
        ax.set_ylim(0.9 * fl, 1.05 * ce)
    ax2 = ax.twinx()
    ax2.plot(t, pf.intensity_db, color="tab:orange", lw=0.6, label="intensity (dB)")
    thr = pf.params.get("intensity_threshold_db")
    if thr is not None:
        ax2.axhline(thr, color="tab:orange", ls="--", lw=0.6)
    ax2.set_ylabel("intensity (dB FS)")


def plot_prosody_features(ax, pf: ProsodyFeatures) -> None:
    """The three processed features [P, ΔP, I] (unit scale), offset vertically for legibility."""
    _shade_active(ax, pf)
    for j, (name, color) in enumerate(zip(FEATURE_NAMES, ("tab:blue", "tab:purple",
                                                           "tab:orange"))):
        ax.plot(pf.times, pf.features[:, j] - 5 * j, lw=0.7, color=color, label=name)
    ax.set_yticks([0, -5, -10], FEATURE_NAMES)
    ax.set_xlabel("time (s)")
    ax.set_xlim(0, pf.n_frames / pf.rate)


def prosody_figure(x: np.ndarray, sr: float, pf: ProsodyFeatures, title: str = ""):
    """Three stacked panels: waveform, raw pitch + activity, processed features. Returns the figure."""
    fig = Figure(figsize=(11, 7), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [1, 1.3, 1.5]})
    plot_waveform_envelope(axes[0], x, sr, pf)
    plot_pitch_activity(axes[1], pf)
    plot_prosody_features(axes[2], pf)
    axes[0].set_title(title)
    return fig
