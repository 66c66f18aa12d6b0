"""A-B test figure (notebook 06): Table 2's mean scores with intervals."""

from __future__ import annotations


import numpy as np
from matplotlib.figure import Figure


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
