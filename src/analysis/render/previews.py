"""Previews of head motion for notebooks: a strip of key frames, and an interactive 3-D view.

:func:`preview` always returns a matplotlib figure (a strip of ``n_key`` key frames with
their times and angles), which shows inline and is saved in executed notebooks. Where the
notebook runs in a live Jupyter kernel with pyvista's trame backend (``trame``,
``trame-vtk``, ``trame-vuetify``, ``ipywidgets``), it also displays an interactive 3-D view of
the head with a time slider. Batch runs (:mod:`analysis.notebook_runner` sets
``ANALYSIS_BATCH=1`` for the kernels it starts, e.g. ``make demo``) and kernels without trame
fall back to the strip alone with a one-line note: an interactive view needs a live server
that a stored notebook cannot keep.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import RenderError
from .frames import check_angles, render_frames

__all__ = ["preview", "key_frames", "strip_figure", "interactive_plotter", "trame_available"]


def key_frames(n_frames: int, n_key: int) -> np.ndarray:
    """``n_key`` frame indices spread evenly over ``[0, n_frames − 1]`` (first and last included).

    >>> key_frames(31, 4).tolist()
    [0, 10, 20, 30]
    """
    if isinstance(n_key, bool) or not isinstance(n_key, (int, np.integer)) or n_key < 1:
        raise RenderError(f"n_key must be a positive integer number of key frames, got {n_key!r}")
    return np.unique(np.round(np.linspace(0, n_frames - 1, min(n_key, n_frames))).astype(int))


def strip_figure(frames: np.ndarray, times, angles, *, title: str | None = None,
                 row_labels=None):
    """A matplotlib strip of frames: one row per motion, ``times`` (s) and angles as captions.

    Parameters
    ----------
    frames : ndarray, shape (n_rows, n_key, H, W, 3) or (n_key, H, W, 3), uint8
    times : array_like, shape (n_key,), seconds
    angles : ndarray, shape (n_rows, n_key, 3) or (n_key, 3), degrees
    """
    from matplotlib.figure import Figure

    frames = np.asarray(frames)
    if frames.ndim == 4:
        frames, angles = frames[None], np.asarray(angles)[None]
    n_rows, n_key, h, w = frames.shape[:4]
    fig = Figure(figsize=(1.9 * n_key, 1.9 * n_rows * h / w + 0.45 * n_rows + 0.3),
                 layout="constrained")
    axes = np.atleast_2d(fig.subplots(n_rows, n_key, squeeze=False))
    for r in range(n_rows):
        for k in range(n_key):
            ax = axes[r, k]
            ax.imshow(frames[r, k])
            ax.set_xticks([])
            ax.set_yticks([])
            p, y, ro = angles[r][k]
            ax.set_title(f"{times[k]:.2f} s\np{p:+.0f} y{y:+.0f} r{ro:+.0f}", fontsize=7)
        if row_labels is not None:
            axes[r, 0].set_ylabel(row_labels[r], fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def trame_available() -> bool:
    """Whether pyvista's trame Jupyter backend can be imported here."""
    try:
        import ipywidgets  # noqa: F401
        import trame  # noqa: F401
        import trame_vtk  # noqa: F401
        import trame_vuetify  # noqa: F401
    except ImportError:
        return False
    return True


def _in_live_kernel() -> bool:
    if os.environ.get("ANALYSIS_BATCH"):
        return False
    try:
        from IPython import get_ipython
    except ImportError:
        return False
    ip = get_ipython()
    return ip is not None and hasattr(ip, "kernel")


def interactive_plotter(angles, *, fps: float = 30.0, camera="front", size=(640, 480),
                        seed: int = 0):
    """A pyvista Plotter with the head and a time slider (not shown yet).

    Returns
    -------
    plotter : pyvista.Plotter
    set_time : callable
        ``set_time(t_seconds)`` poses the head at the frame nearest ``t`` (what the slider calls).
    """
    import pyvista as pv

    from ..features.gesture import euler_to_matrix
    from .camera import resolve_camera
    from .head import build_head

    a = check_angles(angles)
    cam = resolve_camera(camera, size)
    model = build_head(seed)
    pl = pv.Plotter(notebook=True, window_size=list(cam.size))
    common = dict(scalars="rgb", rgb=True, smooth_shading=True, show_scalar_bar=False)
    head = pl.add_mesh(model.head, specular=0.08, **common)
    pl.add_mesh(model.body, **common)
    C = np.asarray(cam.position)
    pl.camera_position = [tuple(C), tuple(C + cam.R[2]), tuple(-cam.R[1])]
    pl.camera.view_angle = float(np.rad2deg(2 * np.arctan(cam.height / (2 * cam.fy))))

    def set_time(t: float) -> None:
        k = int(np.clip(round(float(t) * fps), 0, a.shape[0] - 1))
        M = np.eye(4)
        M[:3, :3] = euler_to_matrix(a[k])
        head.user_matrix = M

    set_time(0.0)
    pl.add_slider_widget(set_time, [0.0, (a.shape[0] - 1) / fps], value=0.0, title="time (s)",
                         pointa=(0.1, 0.08), pointb=(0.9, 0.08), style="modern", fmt="%.2f")
    return pl, set_time


def preview(angles, *, fps: float = 30.0, n_key: int = 6, size=(240, 180), camera="front",
            interactive="auto", title: str | None = None, side_by_side=None, labels=None,
            seed: int = 0):
    """Show a motion in a notebook: key-frame strip (+ interactive 3-D view where possible).

    Parameters
    ----------
    angles : array_like, shape (T, 3), degrees ``[pitch, yaw, roll]``
    fps : float
        Frame rate of ``angles`` (for the key frames' times and the slider).
    n_key : int
        Number of key frames in the strip, evenly spaced, first and last included.
    size : (width, height)
        Size of each key frame in pixels (small: the strip is for reading, not for print).
    camera : "front", "three_quarter" or CameraSpec
    interactive : "auto", bool
        ``"auto"``: also display the interactive view in a live kernel with trame (not in batch
        runs). ``True``: always try (note when impossible); ``False``: strip only.
    title : str, optional
    side_by_side : array_like, shape (T, 3), optional
        A second motion, drawn as a second row of the strip (at the same times).
    labels : (str, str), optional
        Row captions with ``side_by_side``; default ``("A", "B")``.
    seed : int
        Texture seed of the head.

    Returns
    -------
    matplotlib.figure.Figure
        The strip (end a notebook cell with it, or ``display`` it, and ``savefig`` it).
    """
    a = check_angles(angles)
    if not np.isfinite(fps) or fps <= 0:
        raise RenderError(f"fps must be a positive frame rate, got {fps!r}")
    motions = [a] if side_by_side is None else [a, check_angles(side_by_side, "side_by_side")]
    n = min(m.shape[0] for m in motions)
    idx = key_frames(n, n_key)
    frames = np.stack([render_frames(m[idx], size=size, camera=camera, seed=seed)
                       for m in motions])
    rows = None
    if side_by_side is not None:
        rows = tuple(labels) if labels is not None else ("A", "B")
    fig = strip_figure(frames, idx / fps, np.stack([m[idx] for m in motions]), title=title,
                       row_labels=rows)
    if interactive not in ("auto", True, False):
        raise RenderError(f"interactive must be 'auto', True or False, got {interactive!r}")
    if interactive is False:
        return fig
    live = _in_live_kernel()
    if trame_available() and (live or interactive is True):
        try:
            from IPython.display import display

            pl, _ = interactive_plotter(a, fps=fps, camera=camera, seed=seed)
            display(pl.show(jupyter_backend="trame", return_viewer=True))
        except Exception as exc:  # a backend problem must not hide the strip
            print(f"interactive 3-D view unavailable ({type(exc).__name__}: {exc}); "
                  "showing key frames only")
    elif not trame_available():
        print("interactive 3-D view needs pyvista's trame backend (pip install trame trame-vtk "
              "trame-vuetify ipywidgets); showing key frames only")
    else:
        print("not a live Jupyter kernel (batch run): key frames only; open the notebook in "
              "JupyterLab (`make lab`) for the interactive 3-D view")
    return fig
