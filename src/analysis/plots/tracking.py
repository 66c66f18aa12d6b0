"""Head-tracking figures (notebook 01b)."""

from __future__ import annotations


import numpy as np
from matplotlib.figure import Figure


from analysis.plots.common import ANGLE_NAMES, label_colour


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
        ax.plot(t, tracked[:, d], color=label_colour(1), lw=1, label="tracked (stereo)")
        if valid is not None and not np.all(valid):
            bad = ~np.asarray(valid, bool)
            ax.plot(t[bad], tracked[bad, d], "x", color=label_colour(3), ms=4, label="invalid, bridged")
        ax.set_ylabel(f"{ANGLE_NAMES[d]} (deg)")
    axes[0].legend(fontsize="small", loc="upper right")
    if truth is not None:
        err = tracked - np.asarray(truth)
        for d in range(3):
            axes[3].plot(t, err[:, d], lw=0.8, color=label_colour(d), label=ANGLE_NAMES[d])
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
    ax1.plot(t, track.n_tracked, color=label_colour(0), lw=1, label="points tracked")
    ax1.plot(t, track.n_inliers, color=label_colour(2), lw=1, label="RANSAC inliers")
    ax1.set_ylabel("points")
    ax1.legend(fontsize="small", loc="lower left")
    ax2.plot(t, track.reprojection_error, color=label_colour(3), lw=1)
    ax2.set_ylabel("reprojection\nRMS (px)")
    ax2.set_xlabel("time (s)")
    return fig
