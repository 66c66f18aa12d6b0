"""Previews of head motion for notebooks: a strip of key frames, and an interactive 3-D view.

:func:`preview` always returns a matplotlib figure (a strip of ``n_key`` key frames with
their times and angles), which shows inline and is saved in executed notebooks. Where the
notebook runs in a live Jupyter kernel with pyvista's trame backend (``trame-pyvista``, which
registers it for pyvista ≥ 0.49, with ``anywidget`` and ``ipywidgets``), it also displays an
interactive 3-D view of the head with a time slider. Batch runs (:mod:`analysis.workflow.notebook_runner` sets
``ANALYSIS_BATCH=1`` for the kernels it starts, e.g. ``make demo``) and kernels without trame
fall back to the strip alone with a one-line note: an interactive view needs a live server
that a stored notebook cannot keep. The strips are DisplayFigure objects: they show as an
image in any IPython front end, with or without ``%matplotlib inline``.
"""

from __future__ import annotations

import os
from functools import lru_cache

import numpy as np

from analysis.core.errors import RenderError
from analysis.core.rotations import euler_to_matrix
from analysis.render.camera import resolve_camera
from analysis.render.frames import check_angles, render_frames
from analysis.render.head import build_head, landmarks_world

__all__ = ["preview", "key_frames", "strip_figure", "interactive_plotter", "trame_available",
           "show_interactive", "TRAME_MISSING_NOTE"]


@lru_cache(maxsize=1)
def _display_figure_class():
    """:class:`DisplayFigure`, built on first use (matplotlib is imported late: the renderer
    alone does not need it)."""
    import io

    from matplotlib.figure import Figure

    class DisplayFigure(Figure):
        """A matplotlib Figure that shows itself as a PNG in any IPython front end.

        Without ``%matplotlib inline`` IPython has no formatter for a bare
        :class:`~matplotlib.figure.Figure` and prints ``<Figure size … with 6 Axes>``;
        ``_repr_png_`` makes the strip display as an image either way (where the inline
        backend is active its own formatter is used instead, so it shows once).
        """

        def _repr_png_(self) -> bytes:
            buf = io.BytesIO()
            self.savefig(buf, format="png", dpi=100)
            return buf.getvalue()

    return DisplayFigure


def key_frames(n_frames: int, n_key: int) -> np.ndarray:
    """``n_key`` frame indices spread evenly over ``[0, n_frames − 1]`` (first and last included).

    >>> key_frames(31, 4).tolist()
    [0, 10, 20, 30]
    """
    if isinstance(n_key, bool) or not isinstance(n_key, (int, np.integer)) or n_key < 1:
        raise RenderError(f"n_key must be a positive integer number of key frames, got {n_key!r}")
    return np.unique(np.round(np.linspace(0, n_frames - 1, min(n_key, n_frames))).astype(int))


def _angle_caption(pose) -> str:
    """``"p+8 y-3 r+0"``: pitch, yaw, roll rounded to whole degrees (no "-0")."""
    p, y, r = (int(round(float(v))) + 0 for v in pose)
    return f"p{p:+d} y{y:+d} r{r:+d}"


def strip_figure(frames: np.ndarray, times, angles, *, title: str | None = None,
                 row_labels=None):
    """A matplotlib strip of frames: one row per motion, ``times`` (s) and angles as captions.

    Parameters
    ----------
    frames : ndarray, shape (n_rows, n_key, H, W, 3) or (n_key, H, W, 3), uint8
    times : array_like, shape (n_key,), seconds
    angles : ndarray, shape (n_rows, n_key, 3) or (n_key, 3), degrees
    """
    frames = np.asarray(frames)
    if frames.ndim == 4:
        frames, angles = frames[None], np.asarray(angles)[None]
    n_rows, n_key, h, w = frames.shape[:4]
    fig = _display_figure_class()(figsize=(1.9 * n_key, 1.9 * n_rows * h / w + 0.45 * n_rows + 0.3),
                 layout="constrained")
    axes = np.atleast_2d(fig.subplots(n_rows, n_key, squeeze=False))
    for r in range(n_rows):
        for k in range(n_key):
            ax = axes[r, k]
            ax.imshow(frames[r, k])
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{times[k]:.2f} s\n{_angle_caption(angles[r][k])}", fontsize=7)
        if row_labels is not None:
            axes[r, 0].set_ylabel(row_labels[r], fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def trame_available() -> bool:
    """Whether pyvista can show the interactive trame view here.

    Found the way pyvista itself finds it (pyvista ≥ 0.49 moved the trame backends into the
    separate ``trame-pyvista`` package): a handler named ``"trame"`` in the
    ``pyvista.jupyter_backends`` entry-point group, plus ipywidgets for the widget it returns.
    Only the entry point's metadata is read here (loading it imports trame, ~1 s).
    """
    from importlib.metadata import entry_points
    from importlib.util import find_spec

    if find_spec("ipywidgets") is None:
        return False
    return any(ep.name.lower() == "trame"
               for ep in entry_points(group="pyvista.jupyter_backends"))


#: the one-line note printed when the interactive view cannot be shown
TRAME_MISSING_NOTE = ("interactive 3-D view needs pyvista's trame backend (pip install "
                      "trame-pyvista anywidget ipywidgets); showing key frames only")


def show_interactive(pl) -> bool:
    """Display the trame view of ``pl`` in the notebook; ``False`` (and the one-line note,
    pyvista's own warning swallowed) where pyvista fell back to a static image instead.

    pyvista's ``show(jupyter_backend="trame")`` does not raise when it has no trame handler: it
    warns ("No handler registered …") and returns a static :class:`IPython.display.Image`.
    Both signs are checked.
    """
    import warnings

    from IPython.display import Image, display

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        view = pl.show(jupyter_backend="trame", return_viewer=True)
    fell_back = isinstance(view, Image) or any(
        "falling back" in str(w.message).lower() or "no handler registered" in str(w.message).lower()
        for w in caught)
    if fell_back:
        print(TRAME_MISSING_NOTE)
        return False
    display(view)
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
            pl, _ = interactive_plotter(a, fps=fps, camera=camera, seed=seed)
            show_interactive(pl)
        except Exception as exc:  # a backend problem must not hide the strip
            print(f"interactive 3-D view unavailable ({type(exc).__name__}: {exc}); "
                  "showing key frames only")
    elif not trame_available():
        print(TRAME_MISSING_NOTE)
    else:
        print("not a live Jupyter kernel (batch run): key frames only; open the notebook in "
              "JupyterLab (`make lab`) for the interactive 3-D view")
    return fig


def pattern_strip(patterns, *, names=None, n_key: int = 5, size=(160, 120), camera="front",
                  fps: float = 30.0, index_name: str | None = None, title: str | None = None,
                  seed: int = 0):
    """One strip row per short motion pattern (e.g. each Λ_g branch's state means as angles).

    Parameters
    ----------
    patterns : sequence of array_like, each shape (n_i, 3), degrees
        The motions; each row shows ``n_key`` key frames of its own pattern.
    names : sequence of str, optional
        Row captions (default ``"pattern 0"``, …).
    n_key, size, camera, fps, title, seed
        As in :func:`preview`; a pattern shorter than ``n_key`` frames shows all its frames
        and leaves the rest of its row blank.
    index_name : str, optional
        Caption key frames ``"<index_name> k"`` (e.g. ``"state"`` for a branch's state means)
        instead of their time at ``fps``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    pats = [check_angles(p, f"patterns[{i}]") for i, p in enumerate(patterns)]
    if not pats:
        raise RenderError("patterns is empty; pass at least one (n_frames, 3) motion")
    names = [f"pattern {i}" for i in range(len(pats))] if names is None else list(names)
    if len(names) != len(pats):
        raise RenderError(f"names has {len(names)} entries for {len(pats)} patterns")
    w, h = size
    n_cols = max(len(key_frames(len(p), n_key)) for p in pats)
    fig = _display_figure_class()(figsize=(1.7 * n_cols, len(pats) * (1.7 * h / w + 0.4) + 0.3),
                 layout="constrained")
    axes = fig.subplots(len(pats), n_cols, squeeze=False)
    for r, p in enumerate(pats):
        idx = key_frames(len(p), n_key)
        frames = render_frames(p[idx], size=size, camera=camera, seed=seed)
        for c in range(n_cols):
            ax = axes[r, c]
            ax.set_xticks([])
            ax.set_yticks([])
            if c >= len(idx):
                ax.axis("off")
                continue
            ax.imshow(frames[c])
            when = f"{index_name} {idx[c]}" if index_name else f"{idx[c] / fps:.2f} s"
            ax.set_title(f"{when}\n{_angle_caption(p[idx[c]])}", fontsize=6.5)
        axes[r, 0].set_ylabel(names[r], fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


#: the poses of :func:`conventions_figure`: rest, then each angle alone
CONVENTION_POSES = (("rest", (0.0, 0.0, 0.0)), ("pitch +20°", (20.0, 0.0, 0.0)),
                    ("yaw +30°", (0.0, 30.0, 0.0)), ("roll +20°", (0.0, 0.0, 20.0)))


def conventions_figure(size=(320, 240), seed: int = 0):
    """The pose convention on the head: axes at rest, and where +pitch, +yaw, +roll move it.

    Rows: the front and the three-quarter camera. Columns: rest, pitch +20°, yaw +30°,
    roll +20°. The rest column draws the head frame's axes from the pivot (x red, y green,
    z blue, 8 cm, projected with :meth:`CameraSpec.project`); the other columns draw an arrow
    from the nose tip's (pitch, yaw) or the forehead's (roll) rest position to its posed one.
    """

    fig = _display_figure_class()(figsize=(4 * 2.6, 2 * 2.6 * size[1] / size[0] + 0.9), layout="constrained")
    axes = fig.subplots(2, 4)
    for r, cam_name in enumerate(("front", "three_quarter")):
        cam = resolve_camera(cam_name, size)
        frames = render_frames([p for _, p in CONVENTION_POSES], camera=cam, seed=seed)
        for c, (label, pose) in enumerate(CONVENTION_POSES):
            ax = axes[r, c]
            ax.imshow(frames[c])
            ax.set_xticks([])
            ax.set_yticks([])
            if c == 0:
                o = cam.project(np.zeros(3))
                for k, colour, name in ((0, "red", "x"), (1, "lime", "y"), (2, "blue", "z")):
                    e = np.zeros(3)
                    e[k] = 0.08
                    tip = cam.project(e)
                    ax.annotate("", tip, o, arrowprops=dict(arrowstyle="->", color=colour, lw=1.5))
                    ax.text(*tip, name, color=colour, fontsize=9, fontweight="bold")
            else:
                lm = "forehead" if "roll" in label else "nose_tip"
                a0 = cam.project(landmarks_world((0, 0, 0), [lm])[0])
                a1 = cam.project(landmarks_world(pose, [lm])[0])
                ax.annotate("", a1, a0, arrowprops=dict(arrowstyle="->", color="yellow", lw=1.5))
            ax.set_title(f"{label} ({cam_name.replace('_', '-')})", fontsize=8)
    fig.suptitle("R = Rz(roll)·Ry(yaw)·Rx(pitch) about the pivot at the top of the neck; "
                 "x → viewer's right, y up, z towards the front camera", fontsize=8.5)
    return fig
