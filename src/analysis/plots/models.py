"""Stage I / II figures (notebooks 02–03): EM curves, segmentations, branch means, joint patterns, the parallel HMM's drawing."""

from __future__ import annotations


import numpy as np
from matplotlib.figure import Figure

from analysis.core.errors import ParameterError

from analysis.plots.common import ANGLE_NAMES, label_colour, shade_labels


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
            ax.plot(i, ll, "o", color=label_colour(0), fillstyle="full" if full else "none")
            if r.get("kept"):
                ax.plot(i, ll, "o", ms=13, fillstyle="none", color="k")
        finals = [m["ll_final"] for m in getattr(model, "moves_", []) if m.get("ll_final") is not None]
        ax.plot(len(rec) + np.arange(len(finals)), finals, "x", color=label_colour(1), label="split-and-merge")
        ax.set_xlabel("restart")
        ax.set_ylabel("total log-likelihood")
        ax.set_title(f"{name}: {len(rec)} restarts")
        if finals:
            ax.legend(fontsize="small")
    return fig


def segmentation(values, labels, rate: float = 30.0, title: str = "", names=ANGLE_NAMES,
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


def branch_means(model, names=ANGLE_NAMES, ylabel: str = "mean angle (deg)") -> Figure:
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
        colour = label_colour(m)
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
