"""Sweep figures (notebook 07): a metric against a swept parameter, one line per system."""

from __future__ import annotations

from typing import Sequence

import numpy as np
from matplotlib.figure import Figure


from analysis.plots.common import LABEL_COLORS, label_colour


# ------------------------------------------------------------------------- sweeps (notebook 07)

#: Line colours of the systems in sweep plots (the model first, then baseline and controls).
_SWEEP_ORDER = ("joint_hmm", "iohmm", "random_labels", "mean_pose", "oracle_labels")
#: Markers that tell apart lines of one colour: a sweep table has ~15 systems, the palette 10.
_SWEEP_MARKERS = ("o", "s", "^", "D", "v", "P")


def _line_styles(names: Sequence[str]) -> list[tuple[str, str]]:
    """``(colour, marker)`` of each line, no two lines alike.

    The systems of :data:`_SWEEP_ORDER` keep their palette place in every figure (the model's
    colour is the same across metrics and sweeps); the others take the free places in turn. Past
    the palette's 10 colours the colours repeat with the next marker, so a 15-system figure has
    15 distinct lines (before, a system at column i took colour i, the same as the fixed system
    of place i, and the 11th took the first's).
    """
    n_col = len(LABEL_COLORS)
    fixed = {name: _SWEEP_ORDER.index(name) for name in names if name in _SWEEP_ORDER}
    free = (k for k in range(10 ** 6) if k not in fixed.values())
    places = [fixed[name] if name in fixed else next(free) for name in names]
    return [(label_colour(k), _SWEEP_MARKERS[(k // n_col) % len(_SWEEP_MARKERS)]) for k in places]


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
    fig = Figure(figsize=(8.0, 3.6), layout="constrained")
    ax = fig.subplots()
    for (col, name), (colour, marker) in zip(zip(cols, names), _line_styles(names)):
        pts = []
        for v in xs_raw:
            vals = np.array([float(r[col]) for r in rows if r.get(key) == v
                             and isinstance(r.get(col), (int, float))])
            if vals.size:
                pts.append((pos[v], vals.mean(), vals.std(ddof=1) if vals.size > 1 else 0.0))
        if not pts:
            continue
        x, m, sd = (np.array(a) for a in zip(*pts))
        style = "-" if name in ("joint_hmm", "iohmm") or metric == "recovery" else "--"
        ax.plot(x, m, style, marker=marker, color=colour, label=name)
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
    # outside the axes, right: ~15 systems' legend inside covered the curves, and loc="best"
    # (scoring every position against every band's vertices) was most of a figure's draw time
    ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return fig
