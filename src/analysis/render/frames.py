"""Offscreen rendering of head motion: angles in, RGB frames out.

One :class:`HeadRenderer` holds one pyvista ``Plotter(off_screen=True)``; each frame only
updates the head actor's transform and re-renders, so the mesh is uploaded once.

Choices (where the issue is silent)
-----------------------------------
* Multisample anti-aliasing is off: on the Mesa (llvmpipe) software renderer it costs ~6×
  (measured 124 ms vs 21 ms per 640×480 frame of a 28k-triangle mesh); the mesh is fine enough
  that the small aliasing at the silhouette does not matter for previews or for tracking.
* Lights are fixed in the world (a key light above-left-front, a fill light right, a dim back
  light), not attached to the camera, so the two views of a stereo pair see the same shading
  (brightness constancy for stereo matching). Specular highlights are weak for the same reason.
* The background is a flat mid grey (a tracker segments the head by motion, not by colour).
"""

from __future__ import annotations

import numpy as np

from analysis.core.errors import RenderError
from analysis.core.rotations import euler_to_matrix
from analysis.render.camera import CameraSpec, resolve_camera
from analysis.render.head import build_head, jaw_matrix, mouth_matrix

__all__ = ["HeadRenderer", "render_frames", "render_stereo", "check_angles", "BACKGROUND",
           "STYLES"]

#: what a render is for: ``"tracking"`` (the default: mottled skin for optical flow, the
#: preset framing with the shoulders) or ``"stimulus"`` (what a subject of the A-B test sees:
#: plain shaded skin, the head framed larger, a jaw that opens with the speech and blinks)
STYLES = ("tracking", "stimulus")

#: background colour (RGB, 0–255)
BACKGROUND = (128, 128, 128)


def check_angles(angles, name: str = "angles") -> np.ndarray:
    """Validate a motion: shape (T, 3) degrees, finite, T ≥ 1.

    Raises
    ------
    RenderError
        Naming the parameter, the first bad frame and the fix.
    """
    try:
        a = np.asarray(angles, dtype=np.float64)
    except (TypeError, ValueError):
        raise RenderError(f"{name} must be a numeric array of shape (n_frames, 3) "
                          "[pitch, yaw, roll] in degrees") from None
    if a.ndim == 1 and a.shape == (3,):
        a = a[None]
    if a.ndim != 2 or a.shape[1] != 3:
        raise RenderError(f"{name} must have shape (n_frames, 3) [pitch, yaw, roll] in degrees, "
                          f"got {a.shape}")
    if a.shape[0] == 0:
        raise RenderError(f"{name} has no frames; pass at least one pose")
    finite = np.isfinite(a).all(axis=1)
    if not finite.all():
        bad = int(np.flatnonzero(~finite)[0])
        raise RenderError(f"{name} contains NaN or inf (first at frame {bad}, "
                          f"{int((~finite).sum())} frames in all); interpolate or drop "
                          "missing frames before rendering")
    return a


def _quiet_vtk() -> None:
    """Keep VTK's stderr to errors: offscreen, VTK first tries an X display and warns
    "bad X server connection" before it falls back to EGL — noise in every notebook and CLI run."""
    from vtkmodules.vtkCommonCore import vtkLogger

    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_ERROR)


class HeadRenderer:
    """A reusable offscreen renderer of the procedural head.

    Parameters
    ----------
    size : (width, height), optional
        Image size in pixels; default 640×480 for a preset camera, the camera's own size for a
        :class:`CameraSpec`.
    camera : "front", "three_quarter" or CameraSpec
    seed : int
        Seed of the skin texture (:func:`analysis.render.head.build_head`).
    markers : bool
        Also draw small unlit spheres of pure colour at the landmarks of
        :data:`analysis.render.head.MARKER_COLOURS` (for tests and tracker checks).
    style : "tracking" or "stimulus"
        See :data:`STYLES`. ``"stimulus"``: an untextured head
        (``build_head(texture=False, animated=True)``), the presets' close framing
        (``resolve_camera(..., close=True)``; a CameraSpec is used as given) and a slightly
        stronger highlight for the shading; :meth:`render` then takes ``mouth`` and
        ``eyes_closed``. The head's rotation is the same in both styles (the lower lip, the
        mouth and the lids are moved by the head's matrix times their own).

    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, size=None, camera="front", *, seed: int = 0, markers: bool = False,
                 style: str = "tracking"):
        import pyvista as pv

        if style not in STYLES:
            raise RenderError(f"style must be one of {STYLES}, got {style!r}")
        self.style = style
        stimulus = style == "stimulus"
        self.camera: CameraSpec = resolve_camera(camera, size, close=stimulus)
        model = build_head(seed, texture=not stimulus, animated=stimulus)
        _quiet_vtk()
        w, h = self.camera.size
        self._pl = pv.Plotter(off_screen=True, window_size=(w, h), lighting="none")
        self._pl.ren_win.SetMultiSamples(0)
        self._pl.set_background(np.asarray(BACKGROUND) / 255.0)
        common = dict(scalars="rgb", rgb=True, smooth_shading=True, show_scalar_bar=False)
        skin = dict(specular=0.18, specular_power=18) if stimulus else dict(specular=0.08,
                                                                             specular_power=12)
        self._head = self._pl.add_mesh(model.head, diffuse=0.8, ambient=0.22, **skin, **common)
        self._pl.add_mesh(model.body, specular=0.03, diffuse=0.8, ambient=0.22, **common)
        self._actors = [self._head]
        self._jaw = self._mouth = self._lids = None
        if stimulus:
            self._jaw = self._pl.add_mesh(model.jaw, diffuse=0.8, ambient=0.22, **skin, **common)
            self._mouth = self._pl.add_mesh(model.mouth, diffuse=0.6, ambient=0.3, specular=0.0,
                                            **common)
            self._lids = self._pl.add_mesh(model.lids, diffuse=0.8, ambient=0.22, **skin,
                                           **common)
            self._lids.SetVisibility(False)
        if markers:
            m = self._pl.add_mesh(model.markers, scalars="rgb", rgb=True, lighting=False,
                                  show_scalar_bar=False)
            m.prop.ambient, m.prop.diffuse = 1.0, 0.0
            self._actors.append(m)
        for pos, intensity in (((-0.8, 0.9, 1.2), 0.75), ((1.0, 0.2, 0.8), 0.35),
                               ((0.0, 0.5, -1.5), 0.25)):
            self._pl.add_light(pv.Light(position=pos, focal_point=(0, 0.05, 0),
                                        intensity=intensity, light_type="scene light"))
        self._set_camera()
        from vtkmodules.vtkCommonCore import vtkUnsignedCharArray

        self._buf = vtkUnsignedCharArray()
        self._closed = False

    def _set_camera(self) -> None:
        from vtkmodules.vtkCommonMath import vtkMatrix4x4

        cam = self.camera
        C = np.asarray(cam.position)
        R = cam.R
        vc = self._pl.renderer.GetActiveCamera()
        vc.SetPosition(*C)
        vc.SetFocalPoint(*(C + R[2]))
        vc.SetViewUp(*(-R[1]))
        M = vtkMatrix4x4()
        P = cam.opengl_projection()
        for i in range(4):
            for j in range(4):
                M.SetElement(i, j, P[i, j])
        vc.SetExplicitProjectionTransformMatrix(M)
        vc.SetUseExplicitProjectionTransformMatrix(True)
        vc.SetClippingRange(0.05, 20.0)  # as in the explicit matrix (which VTK uses as is)

    def render(self, pose, *, mouth: float = 0.0, eyes_closed: bool = False) -> np.ndarray:
        """One frame, shape (H, W, 3) uint8, for one pose ``[pitch, yaw, roll]`` (degrees).

        ``mouth`` (jaw opening in [0, 1]) and ``eyes_closed`` only with ``style="stimulus"``.
        """
        if self._closed:
            raise RenderError("this HeadRenderer is closed; create a new one")
        from vtkmodules.util.numpy_support import vtk_to_numpy

        M = np.eye(4)
        M[:3, :3] = euler_to_matrix(np.asarray(pose, dtype=np.float64))
        for a in self._actors:
            a.user_matrix = M
        if self._jaw is None:
            if mouth != 0.0 or eyes_closed:
                raise RenderError("mouth and eyes_closed need HeadRenderer(style='stimulus'); "
                                  "the tracking head has a fixed face")
        else:
            if not np.isfinite(mouth) or not 0.0 <= mouth <= 1.0:
                raise RenderError(f"mouth must be a jaw opening in [0, 1], got {mouth!r}")
            self._jaw.user_matrix = M @ jaw_matrix(mouth)
            self._mouth.user_matrix = M @ mouth_matrix(mouth)
            self._lids.user_matrix = M
            self._lids.SetVisibility(bool(eyes_closed))
        rw = self._pl.ren_win
        rw.Render()
        w, h = self.camera.size
        rw.GetPixelData(0, 0, w - 1, h - 1, 0, self._buf, 0)
        return vtk_to_numpy(self._buf).reshape(h, w, 3)[::-1].copy()

    def iter_frames(self, angles):
        """Frames of a motion one by one (for streaming long clips into a video)."""
        a = check_angles(angles)
        for pose in a:
            yield self.render(pose)

    def close(self) -> None:
        if not self._closed:
            self._pl.close()
            self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


def render_frames(angles, *, size=None, camera="front", fps: float = 30.0, seed: int = 0,
                  markers: bool = False, style: str = "tracking", mouth=None,
                  eyes_closed=None) -> np.ndarray:
    """Render a head motion offscreen.

    Parameters
    ----------
    angles : array_like, shape (T, 3), degrees
        ``[pitch, yaw, roll]`` per frame in the project's convention
        (``R = Rz(roll) · Ry(yaw) · Rx(pitch)`` about the pivot near the top of the neck;
        +pitch nose down, +yaw nose to the viewer's right, +roll top of head to the viewer's
        left).
    size : (width, height), optional
        Pixels; default 640×480 for a preset camera, the camera's own size for a CameraSpec
        (a CameraSpec of another size is rescaled, keeping its field of view).
    camera : "front", "three_quarter" or CameraSpec
        See :mod:`analysis.render.camera`; ``CameraSpec.project`` predicts image positions.
    fps : float
        Frame rate of ``angles`` (one image is rendered per row; kept for the API's symmetry
        with :func:`analysis.render.to_video`, and validated).
    seed : int
        Seed of the head's skin texture.
    markers : bool
        Draw pure-colour landmark markers (see :class:`HeadRenderer`).
    style : "tracking" or "stimulus"
        See :data:`STYLES` and :class:`HeadRenderer`.
    mouth : array_like, shape (T,), optional
        Jaw opening per frame in [0, 1] (``style="stimulus"``; e.g.
        :func:`analysis.render.face.mouth_opening`). Default closed.
    eyes_closed : array_like of bool, shape (T,), optional
        Blink frames (``style="stimulus"``; e.g. :func:`analysis.render.face.blinks`).

    Returns
    -------
    ndarray, shape (T, H, W, 3), uint8
        Deterministic: identical inputs give identical frames.
    """
    a = check_angles(angles)
    if not np.isfinite(fps) or fps <= 0:
        raise RenderError(f"fps must be a positive frame rate, got {fps!r}")
    mouth = np.zeros(a.shape[0]) if mouth is None else np.asarray(mouth, dtype=np.float64)
    eyes = np.zeros(a.shape[0], bool) if eyes_closed is None else np.asarray(eyes_closed, bool)
    if mouth.shape != (a.shape[0],) or eyes.shape != (a.shape[0],):
        raise RenderError(f"mouth and eyes_closed must have one value per frame ({a.shape[0]}), "
                          f"got shapes {mouth.shape} and {eyes.shape}")
    with HeadRenderer(size, camera, seed=seed, markers=markers, style=style) as r:
        w, h = r.camera.size
        out = np.empty((a.shape[0], h, w, 3), dtype=np.uint8)
        for k, pose in enumerate(a):
            out[k] = r.render(pose, mouth=float(mouth[k]), eyes_closed=bool(eyes[k]))
    return out


def render_stereo(angles, *, baseline: float = 0.12, size=None, camera="front", seed: int = 0,
                  markers: bool = False):
    """Render a rectified stereo pair of a head motion (the paper's capture, §2.1 / §5).

    Parameters
    ----------
    angles : array_like, shape (T, 3), degrees
    baseline : float
        Distance between the two camera centres along the (left) camera's x axis, metres.
        Default 0.12 m (a typical desktop stereo rig).
    size, camera, seed, markers
        As in :func:`render_frames`; ``camera`` is the LEFT camera.

    Returns
    -------
    left, right : ndarray, shape (T, H, W, 3), uint8
    cameras : (CameraSpec, CameraSpec)
        The left and right cameras (same rotation and intrinsics; disparity ``fx · baseline / z``).
    """
    left_cam, right_cam = resolve_camera(camera, size).stereo_pair(baseline)
    left = render_frames(angles, camera=left_cam, seed=seed, markers=markers)
    right = render_frames(angles, camera=right_cam, seed=seed, markers=markers)
    return left, right, (left_cam, right_cam)
