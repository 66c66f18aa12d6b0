"""Shared by every figure: label colours, label shading, the angle names, saving."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.patches import Patch

from analysis.core.errors import ParameterError


LABEL_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
                "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


def label_runs(labels) -> np.ndarray:
    """Runs of equal consecutive labels.

    Parameters
    ----------
    labels : array_like of int, shape (n_frames,)

    Returns
    -------
    ndarray, shape (n_runs, 3), int
        ``[start, stop, label]`` with ``stop`` exclusive.

    Examples
    --------
    >>> label_runs([0, 0, 2, 2, 2, 1]).tolist()
    [[0, 2, 0], [2, 5, 2], [5, 6, 1]]
    """
    lab = np.asarray(labels)
    if lab.ndim != 1:
        raise ParameterError(f"labels must be 1-D (one label per frame), got shape {lab.shape}")
    if lab.size == 0:
        return np.zeros((0, 3), dtype=np.int64)
    cut = np.flatnonzero(lab[1:] != lab[:-1]) + 1
    starts = np.concatenate([[0], cut])
    stops = np.concatenate([cut, [lab.size]])
    return np.stack([starts, stops, lab[starts]], axis=1).astype(np.int64)


def shade_labels(ax, labels, rate: float, names: Sequence[str] | None = None, *,
                 alpha: float = 0.18, legend: bool = True) -> None:
    """Shade the time axis of ``ax`` by a frame-label stream.

    Parameters
    ----------
    ax : matplotlib Axes
        Its x axis is time in seconds.
    labels : array_like of int, shape (n_frames,)
        Label of frame ``k``, which covers ``[k / rate, (k + 1) / rate)`` seconds.
    rate : float
        Label frame rate in Hz (30 for the gesture-rate labels).
    names : sequence of str, optional
        Name of each label value, for the legend.
    alpha : float
        Opacity of the shading.
    legend : bool
        Add a legend entry per label value present.
    """
    if not rate > 0:
        raise ParameterError(f"rate={rate!r} must be a positive frame rate in Hz")
    runs = label_runs(labels)
    for start, stop, lab in runs:
        ax.axvspan(start / rate, stop / rate, color=LABEL_COLORS[int(lab) % len(LABEL_COLORS)],
                   alpha=alpha, lw=0)
    if legend and runs.size:
        present = sorted({int(v) for v in runs[:, 2]})
        handles = [Patch(color=LABEL_COLORS[v % len(LABEL_COLORS)], alpha=min(1.0, 3 * alpha),
                         label=names[v] if names is not None and v < len(names) else str(v))
                   for v in present]
        ax.legend(handles=handles, loc="upper right", fontsize="small", ncol=len(handles),
                  framealpha=0.8)


ANGLE_NAMES = ("pitch", "yaw", "roll")


#: how a figure names each system of :data:`analysis.evaluation.registry.SYSTEMS` (and the
#: step-iii variants); an unknown name is shown with its underscores as spaces
SYSTEM_NAMES = {"joint_hmm": "joint HMM (Γ$_{gp}$)", "iohmm": "IOHMM", "iohmm_shifted": "IOHMM, shifted",
                "shifted_prosody": "joint HMM, shifted", "mean_pose": "mean pose",
                "random_labels": "random labels", "oracle_labels": "oracle labels",
                "original": "original"}

#: title and axis label (with unit) of each Table 1 metric, for figures
METRIC_LABELS = {
    "euclidean": (r"$\varepsilon_e$: mean angle distance", r"$\varepsilon_e$ (deg)"),
    "mahalanobis": (r"$\varepsilon_m$: mean Mahalanobis distance",
                    r"$\varepsilon_m$ (units of the original's std)"),
    "cca": ("CCA of motion with prosody", "canonical correlation ρ (unitless)"),
    "cca_gap": ("CCA gap to the original", r"|ρ − ρ$_{original}$| (unitless)"),
    "jerk": ("mean jerk", "jerk (deg/s³)"),
    "velocity_hellinger": ("angular-speed distribution vs original", "Hellinger distance (0–1)"),
    "frechet": ("pose-window Fréchet distance", "Fréchet distance (deg²)"),
}


def system_name(system: str) -> str:
    """A system's name as a figure shows it (no snake_case).

    >>> system_name("joint_hmm"), system_name("prosody_classifier_shifted")
    ('joint HMM (Γ$_{gp}$)', 'prosody classifier shifted')
    """
    return SYSTEM_NAMES.get(system, system.replace("_", " "))


def metric_label(metric: str) -> tuple[str, str]:
    """``(title, axis label with unit)`` of a metric; unknown ones get their name, no unit."""
    return METRIC_LABELS.get(metric, (metric.replace("_", " "), metric.replace("_", " ")))


def label_colour(k: int) -> str:
    return LABEL_COLORS[int(k) % len(LABEL_COLORS)]


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Save ``fig`` as PNG (folders created); :func:`shown` then displays this file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    fig._analysis_saved_png = path
    return path


def shown(fig):
    """What a notebook displays for ``fig``: the PNG :func:`save_figure` last wrote for it, or
    ``fig`` itself when it was not saved (or its file is gone).

    Why: a figure saved and then displayed is drawn twice — the inline backend draws it again,
    with a tight bounding box (a layout pass more): on the shared 2-core box about 0.9 s of CPU
    of a smoke figure's 1.6 s, some 25 figures in a smoke run. The file is the figure as it was
    saved: save again after changing the figure. ``IPython.display.Image`` (a PNG output, as the
    inline backend's) when IPython is there, else ``fig``.
    """
    path = getattr(fig, "_analysis_saved_png", None)
    if path is None or not Path(path).is_file():
        return fig
    try:
        from IPython.display import Image
    except ImportError:  # pragma: no cover - the notebooks' environment has IPython
        return fig
    return Image(filename=str(path))
