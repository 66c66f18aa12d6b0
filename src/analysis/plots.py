"""Figures for the notebooks. Every function returns a :class:`matplotlib.figure.Figure`.

Figures are built with the object-oriented API (``matplotlib.figure.Figure``, no
``pyplot``), so they work headless (Agg) and never pile up in pyplot's global state; in a
notebook the returned figure displays itself, and ``fig.savefig(path)`` writes it.

Corpus plots (notebook 00): :func:`plot_waveform`, :func:`plot_pose_angles`, and the helper
:func:`shade_labels` that shades a frame-label stream behind any time axis. Prosody (notebook 01):
:func:`prosody_figure`. Stage I/II, synthesis and evaluation (notebooks 02–05): the functions
after those. :func:`save_figure` writes any of them as PNG.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from analysis.core.errors import ParameterError
from analysis.features.prosody import FEATURE_NAMES, ProsodyFeatures

__all__ = ["shade_labels", "plot_waveform", "plot_pose_angles", "label_runs", "log_likelihood_curves",
           "segmentation", "branch_means", "joint_patterns", "motion_comparison", "variations",
           "system_comparison", "coupling_nulls", "paired_differences", "plot_waveform_envelope",
           "plot_pitch_activity", "plot_prosody_features", "prosody_figure", "save_figure",
           "tracking_reference", "tracking_error", "tracking_diagnostics", "abtest_scores",
           "sweep_curves", "parallel_hmm_topology"]

#: Colours of label values 0, 1, 2, … (cycled), from matplotlib's qualitative ``tab10``.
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


# ------------------------------------------------------ Stage I / II, synthesis, evaluation (02–05)

_ANGLES = ("pitch", "yaw", "roll")


def _colour(k: int) -> str:
    return LABEL_COLORS[int(k) % len(LABEL_COLORS)]


def log_likelihood_curves(models: dict) -> Figure:
    """EM total log-likelihood against iteration for each named model (its ``monitor_``)."""
    fig = Figure(figsize=(6, 3.2), layout="constrained")
    ax = fig.subplots()
    for name, model in models.items():
        hist = np.asarray(model.monitor_, dtype=float)
        ax.plot(np.arange(hist.size), hist, marker=".", label=name)
    ax.set_xlabel("EM iteration")
    ax.set_ylabel("total log-likelihood")
    ax.set_title("EM log-likelihood")
    ax.legend()
    return fig


def restart_log_likelihoods(models: dict) -> Figure:
    """Each restart's log-likelihood per named model (its ``restarts_``), one panel per model.

    Restarts run to the end show their final log-likelihood (filled), screened-out ones their
    value after screening (open); the kept restart is ringed; split-and-merge candidates of
    ``moves_`` that ran to the end are drawn as crosses, to the right of the restarts."""
    fig = Figure(figsize=(3.2 * max(1, len(models)), 3.0), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, max(1, len(models))))
    for ax, (name, model) in zip(axes, models.items()):
        rec = list(getattr(model, "restarts_", []))
        for i, r in enumerate(rec):
            full = r["ll_final"] is not None
            ll = r["ll_final"] if full else r["ll_after_screen"]
            ax.plot(i, ll, "o", color=_colour(0), fillstyle="full" if full else "none")
            if r.get("kept"):
                ax.plot(i, ll, "o", ms=13, fillstyle="none", color="k")
        finals = [m["ll_final"] for m in getattr(model, "moves_", []) if m.get("ll_final") is not None]
        ax.plot(len(rec) + np.arange(len(finals)), finals, "x", color=_colour(1), label="split-and-merge")
        ax.set_xlabel("restart")
        ax.set_ylabel("total log-likelihood")
        ax.set_title(f"{name}: {len(rec)} restarts")
        if finals:
            ax.legend(fontsize="small")
    return fig


def segmentation(values, labels, rate: float = 30.0, title: str = "", names=_ANGLES,
                 ylabel: str = "angle (deg)") -> Figure:
    """A stream (n_frames, d) over time, shaded by a frame-label stream (eq. 6 segments).

    Angles at 30 fps by default; for prosody pass ``rate=100``, ``names=("P", "ΔP", "I")``.
    """
    values = np.asarray(values)
    fig = Figure(figsize=(10, 3.5), layout="constrained")
    ax = fig.subplots()
    t = np.arange(values.shape[0]) / rate
    greys = ("k", "0.35", "0.65", "0.8")
    for d, name in enumerate(names[:values.shape[1]]):
        ax.plot(t, values[:, d], lw=1, color=greys[d % len(greys)], label=name)
    ax.add_artist(ax.legend(loc="upper left", fontsize="small"))
    n_labels = int(np.max(labels)) + 1 if np.size(labels) else 0
    shade_labels(ax, labels, rate, names=[f"branch {m}" for m in range(n_labels)])
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    return fig


def branch_means(model, names=_ANGLES, ylabel: str = "mean angle (deg)") -> Figure:
    """Each branch's state means of the first ``len(names)`` features, state by state: the
    branch's mean trajectory (Λ_g: the three angles; Λ_p: ``names=("P", "ΔP", "I")``)."""
    M, N = model.n_branches, model.n_states
    means = np.asarray(model.means_).reshape(M, N, -1)
    fig = Figure(figsize=(2.4 * M, 2.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, M, sharey=True))
    for m, ax in enumerate(axes):
        for d, name in enumerate(names):
            ax.plot(np.arange(N), means[m, :, d], marker=".", label=name)
        ax.set_title(f"branch {m}")
        ax.set_xlabel("state")
    axes[0].set_ylabel(ylabel)
    axes[-1].legend(fontsize="small")
    return fig


def joint_patterns(cooccurrence, gamma_gp) -> Figure:
    """Gesture × prosody label co-occurrence, and each Γ_gp state's most likely label pair."""
    C = np.asarray(cooccurrence, dtype=float)
    fig = Figure(figsize=(10, 3.6), layout="constrained")
    a0, a1 = fig.subplots(1, 2)
    im = a0.imshow(C / max(C.sum(), 1.0), cmap="viridis")
    a0.set_xlabel(r"prosody label $\ell^p$")
    a0.set_ylabel(r"gesture label $\ell^g$")
    a0.set_title("training co-occurrence (fraction of frames)")
    fig.colorbar(im, ax=a0)
    g = np.argmax(gamma_gp.emissionprob_[0], axis=1)
    p = np.argmax(gamma_gp.emissionprob_[1], axis=1)
    k = np.arange(g.size)
    a1.scatter(k, g, marker="s", label=r"argmax $P(\ell^g \mid s)$")
    a1.scatter(k, p + 0.15, marker="o", label=r"argmax $P(\ell^p \mid s)$")
    for m in range(1, gamma_gp.n_branches):
        a1.axvline(m * gamma_gp.n_states - 0.5, color="0.6", lw=0.5)
    a1.set_xlabel(r"$\Gamma_{gp}$ state (branches separated by lines)")
    a1.set_ylabel("label")
    a1.set_title("label pair of each state")
    a1.legend(fontsize="small")
    return fig


def motion_comparison(original, synthesised, fps: float = 30.0, labels=None,
                      title: str = "") -> Figure:
    """Original and synthesised angles, one panel per axis (synthesised gesture runs shaded)."""
    original, synthesised = np.asarray(original), np.asarray(synthesised)
    fig = Figure(figsize=(10, 5.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for d, ax in enumerate(axes):
        if labels is not None:
            shade_labels(ax, labels, fps, alpha=0.12, legend=False)
        ax.plot(np.arange(original.shape[0]) / fps, original[:, d], color="k", lw=1,
                label="original")
        ax.plot(np.arange(synthesised.shape[0]) / fps, synthesised[:, d], color=_colour(3),
                lw=1, label="synthesised")
        ax.set_ylabel(f"{_ANGLES[d]} (deg)")
    axes[0].legend(fontsize="small", loc="upper right")
    axes[0].set_title(title)
    axes[-1].set_xlabel("time (s)")
    return fig


def variations(motions, fps: float = 30.0, title: str = "") -> Figure:
    """Several synthesised trajectories of the same speech (different seeds)."""
    fig = Figure(figsize=(10, 5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for k, m in enumerate(motions):
        m = np.asarray(m)
        for d, ax in enumerate(axes):
            ax.plot(np.arange(m.shape[0]) / fps, m[:, d], lw=1, color=_colour(k), label=f"seed {k}")
    for d, ax in enumerate(axes):
        ax.set_ylabel(f"{_ANGLES[d]} (deg)")
    axes[0].legend(fontsize="small", loc="upper right")
    axes[0].set_title(title)
    axes[-1].set_xlabel("time (s)")
    return fig


def system_comparison(result: dict,
                      metrics=("euclidean", "mahalanobis", "cca", "velocity_hellinger")) -> Figure:
    """Bars (mean ± std over draws) of every system of :func:`evaluate_systems` for a few metrics."""
    systems = list(result["systems"])
    fig = Figure(figsize=(3.2 * len(metrics), 3.4), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(metrics)))
    x = np.arange(len(systems))
    for ax, m in zip(axes, metrics):
        ax.bar(x, [result["systems"][s][m]["mean"] for s in systems],
               yerr=[result["systems"][s][m]["std"] for s in systems],
               color=[_colour(i) for i in x])
        ax.set_xticks(x, systems, rotation=45, ha="right", fontsize="small")
        ax.set_title(m)
    return fig


def _null_hist(ax, null, observed, q95, title, xlabel):
    ax.hist(null, bins=30, color="0.7", label="shift null")
    ax.axvline(q95, color="0.3", ls="--", lw=1, label="null 95 %")
    ax.axvline(observed, color="tab:red", lw=2, label="observed")
    ax.set_title(title, fontsize="medium")
    ax.set_xlabel(xlabel)
    ax.legend(fontsize="small")


def coupling_nulls(coupling: dict) -> Figure:
    """The coupling diagnostic of :mod:`analysis.evaluation.coupling` against its nulls.

    Left: pooled MI of ℓ^g and ℓ^p (training split) with the circular-shift null. Middle: the
    lag profile of every recording and pooled, the pooled null's 95 % and the 95 % of the null
    maximum over lags. Right: the out-of-sample continuous canonical correlation (test split)
    with its shift null.
    """
    lab, cont = coupling["labels"], coupling["continuous"]
    fig = Figure(figsize=(13, 3.6), layout="constrained")
    a0, a1, a2 = fig.subplots(1, 3)
    pooled = lab["pooled"]
    _null_hist(a0, pooled["null"], pooled["mi"], pooled["null_q95"],
               f"MI(ℓ$^g$; ℓ$^p$), training split: p = {pooled['p_value']:.3f}", "MI (nats)")
    for k, (rid, r) in enumerate(lab["per_recording"].items()):
        a1.plot(r["lag_profile"]["lags_s"], r["lag_profile"]["mi"], lw=0.8, color=_colour(k),
                label=rid)
    lp = pooled["lag_profile"]
    a1.plot(lp["lags_s"], lp["mi"], color="k", lw=2, label="pooled")
    a1.axhline(pooled["null_q95"], color="0.3", ls="--", lw=1, label="null 95 %")
    a1.axhline(lp["max_null_q95"], color="0.3", ls=":", lw=1, label="null of max, 95 %")
    a1.axvline(lp["best_lag_s"], color="tab:red", lw=1)
    a1.set_xlabel("lag (s; > 0: gestures follow speech)")
    a1.set_ylabel("MI (nats)")
    a1.set_title(f"lag profile: best {lp['best_lag_s']:+.2f} s, p = {lp['max_p_value']:.3f}",
                 fontsize="medium")
    a1.legend(fontsize="x-small", ncol=2)
    _null_hist(a2, cont["null"], cont["rho_test"], cont["null_q95"],
               f"continuous CCA, test split: p = {cont['p_value']:.3f}", "out-of-sample ρ")
    return fig


def paired_differences(result: dict, metrics=("euclidean", "mahalanobis", "cca_gap")) -> Figure:
    """Forest plot: ``joint_hmm − control`` and ``V − V_shifted`` with their 95 % intervals."""
    rows = [(f"joint_hmm − {c}", d) for c, d in result.get("differences", {}).items()]
    rows += [(f"{v} − shifted", d) for v, d in result.get("differences_vs_shifted", {}).items()]
    fig = Figure(figsize=(3.6 * len(metrics), 0.45 * len(rows) + 1.4), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(metrics), sharey=True))
    y = np.arange(len(rows))[::-1]
    for ax, m in zip(axes, metrics):
        for yi, (_, d) in zip(y, rows):
            e = d[m]
            sig = e["ci_low"] > 0 or e["ci_high"] < 0
            # a percentile interval need not contain the point estimate: clip the bars at it
            ax.errorbar(e["mean"], yi, xerr=[[max(0.0, e["mean"] - e["ci_low"])],
                                             [max(0.0, e["ci_high"] - e["mean"])]],
                        fmt="o", color="tab:red" if sig else "0.4", capsize=3)
        ax.axvline(0, color="k", lw=0.8)
        ax.set_title(f"{m} (< 0: joint_hmm / V better)", fontsize="medium")
    axes[0].set_yticks(y, [r[0] for r in rows], fontsize="small")
    return fig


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


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Save ``fig`` as PNG (folders created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


# --------------------------------------------------------------------------- head tracking (01b)

def tracking_reference(image, ellipse, points=None, title: str = "") -> Figure:
    """The left reference frame with the head ellipse (and the tracked points, if given)."""
    from matplotlib.patches import Ellipse
    fig = Figure(figsize=(5.5, 4.2), layout="constrained")
    ax = fig.subplots()
    ax.imshow(np.asarray(image), cmap="gray" if np.ndim(image) == 2 else None)
    cx, cy, hw, hh = ellipse
    ax.add_patch(Ellipse((cx, cy), 2 * hw, 2 * hh, fill=False, color="yellow", lw=1.5))
    if points is not None:
        pts = np.asarray(points)
        ax.plot(pts[:, 0], pts[:, 1], ".", color="cyan", ms=3)
    ax.set_title(title or "reference frame k_r: head ellipse")
    ax.set_axis_off()
    return fig


def tracking_error(tracked, truth=None, fps: float = 30.0, valid=None, title: str = "") -> Figure:
    """Tracked angles (and the truth and their difference, when known), one panel per axis."""
    tracked = np.asarray(tracked)
    t = np.arange(len(tracked)) / fps
    rows = 3 if truth is None else 4
    fig = Figure(figsize=(10, 1.9 * rows), layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True)
    for d in range(3):
        ax = axes[d]
        if truth is not None:
            ax.plot(t, np.asarray(truth)[:, d], color="k", lw=1, label="true")
        ax.plot(t, tracked[:, d], color=_colour(1), lw=1, label="tracked (stereo)")
        if valid is not None and not np.all(valid):
            bad = ~np.asarray(valid, bool)
            ax.plot(t[bad], tracked[bad, d], "x", color=_colour(3), ms=4, label="invalid, bridged")
        ax.set_ylabel(f"{_ANGLES[d]} (deg)")
    axes[0].legend(fontsize="small", loc="upper right")
    if truth is not None:
        err = tracked - np.asarray(truth)
        for d in range(3):
            axes[3].plot(t, err[:, d], lw=0.8, color=_colour(d), label=_ANGLES[d])
        axes[3].axhline(0, color="k", lw=0.5)
        axes[3].set_ylabel("error (deg)")
        axes[3].legend(fontsize="small", loc="upper right", ncol=3)
    axes[0].set_title(title)
    axes[-1].set_xlabel("time (s)")
    return fig


def tracking_diagnostics(track, fps: float = 30.0) -> Figure:
    """Per-frame diagnostics of a :class:`~analysis.features.tracking.HeadPoseTrack`."""
    t = np.arange(len(track.valid)) / fps
    fig = Figure(figsize=(10, 4), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(t, track.n_tracked, color=_colour(0), lw=1, label="points tracked")
    ax1.plot(t, track.n_inliers, color=_colour(2), lw=1, label="RANSAC inliers")
    ax1.set_ylabel("points")
    ax1.legend(fontsize="small", loc="lower left")
    ax2.plot(t, track.reprojection_error, color=_colour(3), lw=1)
    ax2.set_ylabel("reprojection\nRMS (px)")
    ax2.set_xlabel("time (s)")
    return fig


# ------------------------------------------------------------------------- A-B test (notebook 06)


def abtest_scores(result: dict, title: str = "") -> Figure:
    """Table 2 as pictures: distribution of the oriented scores per comparison, and the means.

    Left: the share of answers at each score −2..2 per comparison set (oriented: < 0 favours the
    comparison's first system; identical pairs raw). Right: the pooled means with their 95 %
    bootstrap CIs beside the paper's Table 2 values (diamonds).

    Parameters
    ----------
    result : dict
        What :func:`analysis.abtest.table2.analyse` returns.
    """
    rows = list(result["pooled"])
    labels = {"original-joint_hmm": "Original – $\\Gamma_{gp}$", "original-iohmm": "Original – IOHMM",
              "joint_hmm-iohmm": "$\\Gamma_{gp}$ – IOHMM", "identical": "identical pairs"}
    fig = Figure(figsize=(11, 0.7 * len(rows) + 1.8), layout="constrained")
    ax, bx = fig.subplots(1, 2, gridspec_kw={"width_ratios": [3, 2]}, sharey=True)
    y = np.arange(len(rows))[::-1]
    cmap = ("#2166ac", "#92c5de", "#dddddd", "#f4a582", "#b2182b")
    for yi, c in zip(y, rows):
        h = result["pooled"][c]["histogram"]
        n = max(1, sum(h.values()))
        left = 0.0
        for k, s in enumerate(range(-2, 3)):
            w = h.get(str(s), 0) / n
            ax.barh(yi, w, left=left, color=cmap[k], edgecolor="white",
                    label=f"{s:+d}".replace("+0", "0") if yi == y[0] else None)
            left += w
    ax.set_yticks(y, [labels.get(c, c) for c in rows])
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of answers")
    ax.legend(title="score", ncols=5, loc="lower center", bbox_to_anchor=(0.5, 1.0),
              fontsize="small")
    for yi, c in zip(y, rows):
        r = result["pooled"][c]
        bx.errorbar(r["mean"], yi, xerr=[[r["mean"] - r["ci_low"]], [r["ci_high"] - r["mean"]]],
                    fmt="o", color="k", capsize=4, label="mean, 95 % CI" if yi == y[0] else None)
        paper = result.get("paper", {}).get(c)
        if paper is not None:
            bx.plot(paper, yi, "D", color="tab:orange", label="paper" if yi == y[0] else None)
    bx.axvline(0, color="0.5", lw=0.8)
    bx.set_xlim(-2, 2)
    bx.set_xlabel("mean preference (< 0: first system)")
    bx.legend(fontsize="small", loc="lower right")
    if title:
        fig.suptitle(title)
    return fig


# ------------------------------------------------------------------------- sweeps (notebook 07)

#: Line colours of the systems in sweep plots (the model first, then baseline and controls).
_SWEEP_ORDER = ("joint_hmm", "iohmm", "random_labels", "mean_pose", "oracle_labels")


def sweep_curves(rows: Sequence[dict], key: str, metric: str, *, mark: tuple[float, str] | None = None,
                 logx: bool = False, title: str = "") -> Figure | None:
    """A swept parameter against a metric: one line per system, mean ± 1 sd band over the cells.

    Parameters
    ----------
    rows : list of dict
        Finished rows of ``sweep.csv`` (:func:`analysis.workflow.sweep.collect`).
    key : str
        The swept parameter on the x axis; cells with other values of the other swept parameters
        are pooled at each x (with one swept parameter: the spread over seeds).
    metric : str
        ``euclidean``, ``mahalanobis``, … (columns ``<system>.<metric>``), or ``"recovery"``
        (the ``stage1_recovery.*`` / ``stage2_recovery.*`` columns).
    mark : (x, label), optional
        A vertical reference line, e.g. ``(21, "paper: 21 min")``.

    Returns
    -------
    Figure, or None when no row has the metric.
    """
    if metric == "recovery":
        cols = sorted({c for r in rows for c in r if c.startswith(("stage1_recovery", "stage2_recovery"))})
        names = cols
    else:
        systems = sorted({c.split(".")[0] for r in rows for c in r if c.endswith(f".{metric}")},
                         key=lambda s: (_SWEEP_ORDER.index(s) if s in _SWEEP_ORDER else 99, s))
        cols, names = [f"{s}.{metric}" for s in systems], systems
    if not cols:
        return None
    xs_raw = sorted({r[key] for r in rows if key in r}, key=lambda v: (isinstance(v, str), v))
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in xs_raw)
    pos = {v: (float(v) if numeric else float(i)) for i, v in enumerate(xs_raw)}
    fig = Figure(figsize=(6, 3.6), layout="constrained")
    ax = fig.subplots()
    for i, (col, name) in enumerate(zip(cols, names)):
        pts = []
        for v in xs_raw:
            vals = np.array([float(r[col]) for r in rows if r.get(key) == v
                             and isinstance(r.get(col), (int, float))])
            if vals.size:
                pts.append((pos[v], vals.mean(), vals.std(ddof=1) if vals.size > 1 else 0.0))
        if not pts:
            continue
        x, m, sd = (np.array(a) for a in zip(*pts))
        colour = _colour(_SWEEP_ORDER.index(name) if name in _SWEEP_ORDER else i)
        style = "-" if name in ("joint_hmm", "iohmm") or metric == "recovery" else "--"
        ax.plot(x, m, style, marker="o", color=colour, label=name)
        ax.fill_between(x, m - sd, m + sd, color=colour, alpha=0.15, linewidth=0)
    if mark is not None:
        ax.axvline(mark[0], color="k", linestyle=":", linewidth=1)
        ax.annotate(mark[1], (mark[0], 1.0), xycoords=("data", "axes fraction"), xytext=(-4, -4),
                    textcoords="offset points", ha="right", va="top", fontsize="small")
    if logx and numeric:
        ax.set_xscale("log")
    if not numeric:
        ax.set_xticks(list(pos.values()), [str(v) for v in xs_raw])
    ax.set_xlabel(key)
    units = {"euclidean": r"$\epsilon_e$ (deg)", "mahalanobis": r"$\epsilon_m$",
             "recovery": "agreement with planted labels"}
    ax.set_ylabel(units.get(metric, metric))
    ax.set_title(title or f"{metric} against {key} (mean ± 1 sd)")
    ax.legend(fontsize="small")
    return fig


# ------------------------------------------------------------------------- teaching (notebook 02)


def parallel_hmm_topology(n_branches: int = 5, n_states: int = 10, *, max_drawn: int = 6,
                          title: str = "") -> Figure:
    """A drawing of the parallel HMM of §3.1: start state, M left-to-right branches, end state.

    Each branch (one row) is N emitting states with a self-loop (stay) and an arrow to the next
    state (advance); the non-emitting start state s_s enters the first state of any branch
    (entry probabilities π), and the last state of a branch leaves to the end state s_e, from which
    the path re-enters any branch (the folded re-entry of :mod:`analysis.hmm.topology`).
    Branches longer than ``max_drawn`` states are drawn with their middle elided.
    """
    from matplotlib.patches import Circle, FancyArrowPatch

    if n_branches < 1 or n_states < 1:
        raise ParameterError(f"n_branches={n_branches}, n_states={n_states}: both must be ≥ 1")
    shown = list(range(n_states)) if n_states <= max_drawn else \
        list(range(max_drawn - 2)) + [None, n_states - 1]
    fig = Figure(figsize=(1.2 + 0.9 * len(shown) + 1.8, 0.75 * n_branches + 1.2), layout="constrained")
    ax = fig.subplots()
    r = 0.22
    xs = [1.4 + 0.9 * i for i in range(len(shown))]
    x_end = xs[-1] + 1.4
    ymid = (n_branches - 1) / 2

    def arrow(a, b, **kw):
        ax.add_patch(FancyArrowPatch(a, b, arrowstyle="-|>", mutation_scale=9, shrinkA=0, shrinkB=0,
                                     color=kw.pop("color", "0.3"), linewidth=0.9, **kw))

    for name, x in (("$s_s$", 0.0), ("$s_e$", x_end)):
        ax.add_patch(Circle((x, ymid), r * 1.3, facecolor="white", edgecolor="k", linestyle="--"))
        ax.text(x, ymid, name, ha="center", va="center")
    for m in range(n_branches):
        y = n_branches - 1 - m
        colour = _colour(m)
        ax.text(xs[0] - 0.75, y + 0.3, f"branch {m + 1}", fontsize="x-small", color=colour)
        arrow((r * 1.3, ymid + (y - ymid) * 0.05), (xs[0] - r, y), color=colour)
        for i, (x, n) in enumerate(zip(xs, shown)):
            if n is None:
                ax.text(x, y, "⋯", ha="center", va="center", fontsize="large")
                continue
            ax.add_patch(Circle((x, y), r, facecolor=colour, alpha=0.35, edgecolor=colour))
            ax.text(x, y, str(n + 1), ha="center", va="center", fontsize="x-small")
            arrow((x - 0.1, y + r), (x + 0.1, y + r), connectionstyle="arc3,rad=-1.6")  # self-loop
            if i + 1 < len(xs):
                arrow((x + r, y), (xs[i + 1] - r, y))
        arrow((xs[-1] + r, y), (x_end - r * 1.3, ymid + (y - ymid) * 0.05), color=colour)
    ax.add_patch(FancyArrowPatch((x_end, ymid - r * 1.3), (0.0, ymid - r * 1.3), arrowstyle="-|>",
                                 mutation_scale=9, color="0.6", linewidth=0.8, linestyle=":",
                                 connectionstyle=f"arc3,rad={-2 * (ymid + 0.75) / x_end:.3f}"))
    ax.text(x_end / 2, -0.75 - 0.05, "next pattern: back to $s_s$", ha="center", va="top",
            fontsize="x-small", color="0.4")
    ax.set_xlim(-0.6, x_end + 0.6)
    ax.set_ylim(-1.0 - 0.15 * n_branches, n_branches - 0.3)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(title or f"parallel HMM: {n_branches} branches × {n_states} left-to-right states")
    return fig
