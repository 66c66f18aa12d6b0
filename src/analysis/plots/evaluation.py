"""Synthesis and evaluation figures (notebooks 04–05): motions, systems, coupling nulls, paired differences."""

from __future__ import annotations


import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch


from analysis.plots.common import (ANGLE_NAMES, label_colour, metric_label, shade_labels,
                                   system_name)


def motion_comparison(original, synthesised, fps: float = 30.0, labels=None,
                      title: str = "", label_names=None) -> Figure:
    """Original and synthesised angles, one panel per axis, the background shaded by the
    synthesised motion's gesture labels (step iii), with a legend of the bands.

    ``label_names``: name of each gesture label (e.g. from :func:`gesture_branch_names`);
    default ``"branch k"``.
    """
    original, synthesised = np.asarray(original), np.asarray(synthesised)
    fig = Figure(figsize=(10, 6.0), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for d, ax in enumerate(axes):
        if labels is not None:
            shade_labels(ax, labels, fps, alpha=0.12, legend=False)
        ax.plot(np.arange(original.shape[0]) / fps, original[:, d], color="k", lw=1,
                label="original")
        ax.plot(np.arange(synthesised.shape[0]) / fps, synthesised[:, d], color=label_colour(3),
                lw=1, label="synthesised")
        ax.set_ylabel(f"{ANGLE_NAMES[d]} (deg)")
    axes[0].legend(fontsize="small", loc="upper right")
    axes[0].set_title(title)
    axes[-1].set_xlabel("time (s)")
    if labels is not None and np.size(labels):
        present = sorted({int(v) for v in np.unique(labels)})
        names = label_names if label_names is not None else [f"branch {m}" for m in
                                                             range(max(present) + 1)]
        handles = [Patch(color=label_colour(v), alpha=0.36,
                         label=names[v] if v < len(names) else f"branch {v}") for v in present]
        fig.legend(handles=handles, loc="outside lower center", ncol=len(handles),
                   fontsize="small", title="background: gesture pattern chosen for the "
                   "synthesised motion (step iii)", title_fontsize="small", frameon=False)
    return fig


def variations(motions, fps: float = 30.0, title: str = "") -> Figure:
    """Several synthesised trajectories of the same speech (different seeds)."""
    fig = Figure(figsize=(10, 5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for k, m in enumerate(motions):
        m = np.asarray(m)
        for d, ax in enumerate(axes):
            ax.plot(np.arange(m.shape[0]) / fps, m[:, d], lw=1, color=label_colour(k), label=f"seed {k}")
    for d, ax in enumerate(axes):
        ax.set_ylabel(f"{ANGLE_NAMES[d]} (deg)")
    axes[0].legend(fontsize="small", loc="upper right")
    axes[0].set_title(title)
    axes[-1].set_xlabel("time (s)")
    return fig


def system_comparison(result: dict,
                      metrics=("euclidean", "mahalanobis", "cca", "velocity_hellinger")) -> Figure:
    """Bars (mean ± std over draws) of every system of :func:`evaluate_systems` for a few metrics.

    Titles and axis labels say what each metric is and its unit; the CCA panel also marks the
    original motion's own CCA with prosody (``result["reference"]["original"]["cca"]``): a
    system's CCA score is its gap to that line, not its height.
    """
    systems = list(result["systems"])
    ref = result.get("reference", {}).get("original", {})
    fig = Figure(figsize=(3.4 * len(metrics), 3.8), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(metrics)))
    x = np.arange(len(systems))
    for ax, m in zip(axes, metrics):
        ax.bar(x, [result["systems"][s][m]["mean"] for s in systems],
               yerr=[result["systems"][s][m]["std"] for s in systems],
               color=[label_colour(i) for i in x])
        ax.set_xticks(x, [system_name(s) for s in systems], rotation=45, ha="right",
                      fontsize="small")
        title, ylabel = metric_label(m)
        if m == "cca" and "cca" in ref:
            ax.axhline(ref["cca"], color="k", ls="--", lw=1.2,
                       label=f"original: ρ = {ref['cca']:.3f}")
            ax.legend(fontsize="small", loc="best", title="score = gap to the original",
                      title_fontsize="x-small")
        else:
            title += " (↓ better)" if m in ("euclidean", "mahalanobis", "velocity_hellinger",
                                             "frechet", "cca_gap") else ""
        ax.set_title(title, fontsize="medium")
        ax.set_ylabel(ylabel)
    fig.suptitle("Systems on the held-out recordings (bars: mean ± std over synthesis draws)",
                 fontsize="medium")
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
        a1.plot(r["lag_profile"]["lags_s"], r["lag_profile"]["mi"], lw=0.8, color=label_colour(k),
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
    rows = [(f"{system_name('joint_hmm')} − {system_name(c)}", d)
            for c, d in result.get("differences", {}).items()]
    rows += [(f"{system_name(v)} − its shifted control", d)
             for v, d in result.get("differences_vs_shifted", {}).items()]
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
        ax.set_title(f"{metric_label(m)[0]}\n(< 0: the first system is better)", fontsize="medium")
        ax.set_xlabel(f"difference in {metric_label(m)[1]}")
    axes[0].set_yticks(y, [r[0] for r in rows], fontsize="small")
    return fig
