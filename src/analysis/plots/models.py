"""Stage I / II figures (notebooks 02–03): EM curves, segmentations, branch means, joint patterns, the parallel HMM's drawing."""

from __future__ import annotations


import numpy as np
from matplotlib.figure import Figure

from analysis.core.errors import ParameterError

from analysis.plots.common import ANGLE_NAMES, label_colour, shade_labels


#: the words of :func:`gesture_branch_names`: axis → (back-and-forth, one-sided +, one-sided −).
#: Signs follow the pose convention of :mod:`analysis.render.head` (+pitch nose down, +yaw nose
#: to the speaker's left, +roll top of the head to the speaker's right), named from the
#: speaker's side.
GESTURE_WORDS = {0: ("repeated nod", "nod", "head up"),
                 1: ("shake", "turn left", "turn right"),
                 2: ("rock", "tilt right", "tilt left")}


def _axis_word(x: np.ndarray, d: int, amp: float, swing: float) -> str:
    """The word of one axis's trajectory ``x`` (degrees) of peak deviation ``amp``."""
    both = x.max() > swing * amp and x.min() < -swing * amp
    back_and_forth, plus, minus = GESTURE_WORDS[d]
    if both:
        return back_and_forth
    return plus if x[np.argmax(np.abs(x))] > 0 else minus


def gesture_branch_names(means, *, still_deg: float = 1.5, mixed_ratio: float = 0.5,
                         swing: float = 0.35) -> list[str]:
    """Name each Stage-I gesture branch from the shape of its mean trajectory.

    A reader recognises "nod", "shake", "tilt", not "branch 3". Each branch's state means of
    the three angles (in state order: the branch's mean trajectory, Λ_g of §3.1) are read as
    deviations from the rest pose (0°):

    * the **size** of an axis is its root-mean-square deviation over the states (a branch that
      only drifts off in its last state, on its way to the next pattern, stays small);
    * every axis's size below ``still_deg`` → ``"still"``;
    * otherwise the **dominant axis** is the one of largest size, and its **shape**
      decides the word (:data:`GESTURE_WORDS`): a trajectory that swings to both sides (beyond
      ``swing`` × its peak on each side) is back-and-forth — a *shake* in yaw, a *repeated nod*
      in pitch, a *rock* in roll; a one-sided one is a *nod* / *head up* (pitch), a *turn
      left/right* (yaw) or a *tilt left/right* (roll), by the sign of its peak;
    * a second axis whose size is at least ``mixed_ratio`` of the dominant one's (and above
      ``still_deg``) is added: ``"turn left + head up"`` (a diagonal drift);
    * names that come out equal are numbered in branch order: ``"nod"``, ``"nod 2"``.

    Parameters
    ----------
    means : array_like, shape (n_branches, n_states, ≥ 3), degrees, or a fitted ParallelHMM
        The branches' state means; only the first three features (pitch, yaw, roll) are read.
        A model is reshaped from its ``means_`` (``n_branches``, ``n_states``).
    still_deg, mixed_ratio, swing : float
        The thresholds above (choices: 1.5° is below what a viewer sees on the 3-D head at
        the preset camera; 0.5 and 0.35 separate the demo's planted shapes with a wide margin).

    Returns
    -------
    list of str, one per branch

    Examples
    --------
    >>> u = np.linspace(0, 1, 10)
    >>> nod = np.stack([8 * np.sin(np.pi * u), 0 * u, 0 * u], axis=1)
    >>> shake = np.stack([0 * u, 9 * np.sin(4 * np.pi * u) * np.sin(np.pi * u), 0 * u], axis=1)
    >>> gesture_branch_names([nod, shake, 0.2 * nod])
    ['nod', 'shake', 'still']
    """
    if hasattr(means, "means_"):
        means = np.asarray(means.means_).reshape(means.n_branches, means.n_states, -1)
    m = np.asarray(means, dtype=np.float64)
    if m.ndim != 3 or m.shape[2] < 3 or m.shape[1] < 1:
        raise ParameterError(f"means must have shape (n_branches, n_states, >= 3) with pitch, "
                             f"yaw, roll first (degrees), got {m.shape}")
    if not np.isfinite(m).all():
        raise ParameterError("means contain NaN or inf; pass a fitted model's state means")
    for name, v in (("still_deg", still_deg), ("mixed_ratio", mixed_ratio), ("swing", swing)):
        if not v > 0:
            raise ParameterError(f"{name}={v!r} must be positive")
    names = []
    for branch in m[:, :, :3]:
        size = np.sqrt(np.mean(branch ** 2, axis=0))
        peak = np.abs(branch).max(axis=0)
        order = np.argsort(-size, kind="stable")
        top = int(order[0])
        if size[top] < still_deg:
            names.append("still")
            continue
        name = _axis_word(branch[:, top], top, peak[top], swing)
        second = int(order[1])
        if size[second] >= max(mixed_ratio * size[top], still_deg):
            name += " + " + _axis_word(branch[:, second], second, peak[second], swing)
        names.append(name)
    seen: dict[str, int] = {}
    out = []
    for n in names:
        seen[n] = seen.get(n, 0) + 1
        out.append(n if seen[n] == 1 else f"{n} {seen[n]}")
    return out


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
                 ylabel: str = "angle (deg)", label_names=None) -> Figure:
    """A stream (n_frames, d) over time, shaded by a frame-label stream (eq. 6 segments).

    Angles at 30 fps by default; for prosody pass ``rate=100``, ``names=("P", "ΔP", "I")``.
    ``label_names``: the name of each label (e.g. :func:`gesture_branch_names`); default
    ``"branch k"``.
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
    shade_labels(ax, labels, rate, names=list(label_names) if label_names is not None else
                 [f"branch {m}" for m in range(n_labels)])
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    return fig


def branch_means(model, names=ANGLE_NAMES, ylabel: str = "mean angle (deg)",
                 branch_names=None) -> Figure:
    """Each branch's state means of the first ``len(names)`` features, state by state: the
    branch's mean trajectory (Λ_g: the three angles; Λ_p: ``names=("P", "ΔP", "I")``).
    ``branch_names``: panel titles (e.g. :func:`gesture_branch_names`); default ``"branch m"``."""
    M, N = model.n_branches, model.n_states
    means = np.asarray(model.means_).reshape(M, N, -1)
    fig = Figure(figsize=(2.4 * M, 2.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, M, sharey=True))
    for m, ax in enumerate(axes):
        for d, name in enumerate(names):
            ax.plot(np.arange(N), means[m, :, d], marker=".", label=name)
        ax.set_title(branch_names[m] if branch_names is not None else f"branch {m}")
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
