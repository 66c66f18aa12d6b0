"""Pinhole cameras for the rendered head: intrinsics, pose, projection.

Conventions
-----------
* **World frame = the head frame at rest** (all angles 0), in metres, origin at the head's
  pivot near the top of the neck: x to the viewer's right (the speaker's left) in the neutral
  front view, y up, z out of the face towards the front camera (right-handed).
* **Camera frame (computer-vision convention, as OpenCV)**: x right, y down, z forward
  (along the optical axis). ``rotation`` is the world→camera rotation ``R`` whose rows are
  the camera axes written in world coordinates, and ``x_cam = R (X − C)`` with ``C`` the
  camera ``position``; equivalently ``x_cam = R X + t`` with ``t = −R C``.
* **Pixels**: ``u = fx · x/z + cx``, ``v = fy · y/z + cy``, u to the right, v down, and the
  centre of pixel ``image[j, i]`` is at ``(u, v) = (i, j)`` (OpenCV's convention). The default
  principal point is the image centre, ``((W − 1)/2, (H − 1)/2)``.
* **Rectified stereo**: two cameras with the same rotation and intrinsics whose centres differ
  by ``baseline`` metres along the camera x axis (:meth:`CameraSpec.stereo_pair`); a point at
  depth ``z`` then has disparity ``u_left − u_right = fx · baseline / z`` on the same row.

The renderer sets VTK's projection matrix from exactly these intrinsics, so
:meth:`CameraSpec.project` predicts where a point of the head appears in a rendered image
(checked to sub-pixel accuracy by ``tests/test_render.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from analysis.core.errors import RenderError

__all__ = ["CameraSpec", "resolve_camera", "CAMERA_PRESETS"]

#: what the preset cameras look at: between the chin and the eyes, in front of the pivot (m)
_TARGET = (0.0, 0.035, 0.02)
#: distance of the preset cameras from the target (m)
_DISTANCE = 1.0
#: focal length of the preset cameras in units of the image height: the frame shows ~0.34 m
#: vertically at the head (the top of the shoulders to above the crown)
_FOCAL_PER_HEIGHT = 2.9
#: azimuth of the three-quarter camera, degrees towards +x (the speaker's left)
_THREE_QUARTER_AZIMUTH = 35.0
#: the three-quarter camera looks slightly down from above eye level, degrees
_THREE_QUARTER_ELEVATION = 8.0

#: the close framing of stimuli (``close=True``): aimed at the middle of the head (between
#: the chin and the crown) with a longer focal length, so that the head, not the shoulders,
#: fills the frame (~0.28 m vertically at the head instead of ~0.34 m, the head ~80 % of the
#: height; a ±20° turn still stays inside)
_CLOSE_TARGET = (0.0, 0.07, 0.03)
_CLOSE_FOCAL_PER_HEIGHT = 3.6

CAMERA_PRESETS = ("front", "three_quarter")


def _vec3(v, name: str) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise RenderError(f"camera {name} must be 3 finite numbers (metres), got {v!r}")
    return tuple(float(x) for x in a)


@dataclass(frozen=True)
class CameraSpec:
    """An intrinsically calibrated pinhole camera looking at the head.

    Parameters
    ----------
    width, height : int
        Image size in pixels (the rendered frames have shape ``(height, width, 3)``).
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels (pixel centres at integer coordinates).
    position : tuple of 3 floats
        Camera centre ``C`` in world (= rest head) coordinates, metres.
    rotation : tuple of 3 tuples of 3 floats
        World→camera rotation ``R`` (rows: camera x right, y down, z forward in world
        coordinates). Must be a proper rotation.

    Examples
    --------
    >>> cam = CameraSpec.front((160, 120))
    >>> left, right = cam.stereo_pair(0.12)
    >>> u_l = left.project([0.0, 0.04, 0.02]); u_r = right.project([0.0, 0.04, 0.02])
    >>> round(float(u_l[0] - u_r[0]), 6) == round(cam.fx * 0.12 / 1.0, 6)
    True
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    position: tuple = (0.0, 0.0, 1.0)
    rotation: tuple = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))

    def __post_init__(self):
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 2 or v > 8192:
                raise RenderError(f"camera {name} must be an integer number of pixels in "
                                  f"[2, 8192], got {v!r}")
            object.__setattr__(self, name, int(v))
        for name in ("fx", "fy"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise RenderError(f"camera {name} must be a positive focal length in pixels, got {v!r}")
            object.__setattr__(self, name, float(v))
        for name in ("cx", "cy"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise RenderError(f"camera {name} must be finite (pixels), got {v!r}")
            object.__setattr__(self, name, float(v))
        object.__setattr__(self, "position", _vec3(self.position, "position"))
        R = np.asarray(self.rotation, dtype=np.float64)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise RenderError(f"camera rotation must be a 3x3 matrix, got shape {R.shape}")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise RenderError("camera rotation must be a proper rotation (R Rᵀ = I, det R = +1); "
                              "build it with CameraSpec.look_at")
        object.__setattr__(self, "rotation", tuple(tuple(float(x) for x in row) for row in R))

    # -- constructors ---------------------------------------------------------------------
    @classmethod
    def look_at(cls, size, position, target=_TARGET, *, up=(0.0, 1.0, 0.0), fx=None, fy=None,
                cx=None, cy=None) -> "CameraSpec":
        """A camera at ``position`` whose optical axis passes through ``target``.

        Parameters
        ----------
        size : (width, height), pixels
        position, target : 3 floats, metres, world coordinates
        up : 3 floats
            World direction that appears up in the image (must not be parallel to the axis).
        fx, fy : float, optional
            Focal lengths in pixels; default ``2.9 · height`` (the preset framing), ``fy = fx``.
        cx, cy : float, optional
            Principal point; default the image centre.
        """
        w, h = _size(size)
        C = np.asarray(_vec3(position, "position"))
        T = np.asarray(_vec3(target, "target"))
        f = T - C
        if np.linalg.norm(f) < 1e-9:
            raise RenderError("camera position and target coincide; move the camera away")
        f = f / np.linalg.norm(f)
        upv = np.asarray(_vec3(up, "up"))
        right = np.cross(f, upv)
        if np.linalg.norm(right) < 1e-9:
            raise RenderError("camera up is parallel to the viewing direction; choose another up")
        right /= np.linalg.norm(right)
        down = np.cross(f, right)
        fx = _FOCAL_PER_HEIGHT * h if fx is None else fx
        fy = fx if fy is None else fy
        return cls(w, h, fx, fy, (w - 1) / 2 if cx is None else cx,
                   (h - 1) / 2 if cy is None else cy, tuple(C), (tuple(right), tuple(down), tuple(f)))

    @classmethod
    def front(cls, size=(640, 480), *, close: bool = False) -> "CameraSpec":
        """The neutral front view: 1 m in front of the face, on its axis, looking along −z.

        ``close=True``: the stimulus framing (aimed at the middle of the head, longer focal
        length: the head fills the frame)."""
        t = np.asarray(_CLOSE_TARGET if close else _TARGET)
        return cls.look_at(size, t + np.array([0.0, 0.0, _DISTANCE]), t, fx=_focal(size, close))

    @classmethod
    def three_quarter(cls, size=(640, 480), *, close: bool = False) -> "CameraSpec":
        """35° to the speaker's left (the viewer's right, +x) and 8° above, 1 m from the head
        (``close``: as in :meth:`front`)."""
        az, el = np.deg2rad(_THREE_QUARTER_AZIMUTH), np.deg2rad(_THREE_QUARTER_ELEVATION)
        d = np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
        t = np.asarray(_CLOSE_TARGET if close else _TARGET)
        return cls.look_at(size, t + _DISTANCE * d, t, fx=_focal(size, close))

    def with_size(self, size) -> "CameraSpec":
        """The same camera with the image rescaled to ``size`` (intrinsics scaled with it)."""
        w, h = _size(size)
        sx, sy = w / self.width, h / self.height
        return replace(self, width=w, height=h, fx=self.fx * sx, fy=self.fy * sy,
                       cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5)

    def shifted(self, dx: float) -> "CameraSpec":
        """The same camera moved ``dx`` metres along its own x axis (to the image's right)."""
        C = np.asarray(self.position) + float(dx) * self.R[0]
        return replace(self, position=tuple(C))

    def stereo_pair(self, baseline: float) -> tuple["CameraSpec", "CameraSpec"]:
        """A rectified stereo pair ``(left, right)``: this camera and one ``baseline`` m to its right.

        Both share rotation and intrinsics, so epipolar lines are image rows and the
        disparity of a point at depth z is ``fx · baseline / z`` pixels.
        """
        if not np.isfinite(baseline) or baseline <= 0:
            raise RenderError(f"stereo baseline must be a positive distance in metres, got {baseline!r}")
        return self, self.shifted(baseline)

    # -- the model ------------------------------------------------------------------------
    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return (self.width, self.height)

    @property
    def K(self) -> np.ndarray:
        """Intrinsic matrix, shape (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def R(self) -> np.ndarray:
        """World→camera rotation, shape (3, 3)."""
        return np.array(self.rotation)

    @property
    def t(self) -> np.ndarray:
        """Translation, shape (3,): ``x_cam = R X + t``."""
        return -self.R @ np.asarray(self.position)

    @property
    def P(self) -> np.ndarray:
        """Projection matrix ``K [R | t]``, shape (3, 4)."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    def to_camera(self, points_world) -> np.ndarray:
        """Camera coordinates (x right, y down, z forward), metres; shape ``(..., 3)``."""
        X = np.asarray(points_world, dtype=np.float64)
        if X.shape[-1:] != (3,):
            raise RenderError(f"points must have shape (..., 3) in metres, got {X.shape}")
        return (X - np.asarray(self.position)) @ self.R.T

    def project(self, points_world) -> np.ndarray:
        """Pixel coordinates ``(u, v)`` of world points, shape ``(..., 2)``.

        Points behind the camera (z ≤ 0) get NaN.
        """
        Xc = self.to_camera(points_world)
        z = Xc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(z > 0, self.fx * Xc[..., 0] / z + self.cx, np.nan)
            v = np.where(z > 0, self.fy * Xc[..., 1] / z + self.cy, np.nan)
        return np.stack([u, v], axis=-1)

    def opengl_projection(self, near: float = 0.05, far: float = 20.0) -> np.ndarray:
        """The 4×4 OpenGL/VTK projection matrix with exactly these intrinsics.

        View coordinates are OpenGL's (x right, y up, looking along −z); NDC x = 2(u+½)/W − 1,
        NDC y = 1 − 2(v+½)/H, so pixel centres land where :meth:`project` says.
        """
        W, H = self.width, self.height
        return np.array([
            [2 * self.fx / W, 0.0, 1.0 - 2 * (self.cx + 0.5) / W, 0.0],
            [0.0, 2 * self.fy / H, 2 * (self.cy + 0.5) / H - 1.0, 0.0],
            [0.0, 0.0, -(far + near) / (far - near), -2 * far * near / (far - near)],
            [0.0, 0.0, -1.0, 0.0],
        ])


def _size(size) -> tuple[int, int]:
    try:
        w, h = size
    except (TypeError, ValueError):
        raise RenderError(f"size must be (width, height) in pixels, got {size!r}") from None
    for v in (w, h):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 2 <= v <= 8192:
            raise RenderError(f"size must be two integers in [2, 8192] (width, height), got {size!r}")
    return int(w), int(h)


#: image size of the preset cameras when none is given
DEFAULT_SIZE = (640, 480)


def _focal(size, close: bool) -> float:
    return (_CLOSE_FOCAL_PER_HEIGHT if close else _FOCAL_PER_HEIGHT) * _size(size)[1]


def resolve_camera(camera, size=None, *, close: bool = False) -> CameraSpec:
    """``"front"``, ``"three_quarter"`` or a :class:`CameraSpec` → a CameraSpec of ``size``.

    ``size=None`` means 640×480 for the presets and the camera's own size for a CameraSpec; a
    CameraSpec whose size differs from an explicit ``size`` is rescaled with
    :meth:`CameraSpec.with_size` (same field of view). ``close``: the presets' stimulus
    framing (:meth:`CameraSpec.front`); a CameraSpec is used as given.
    """
    if isinstance(camera, CameraSpec):
        if size is None:
            return camera
        return camera if camera.size == _size(size) else camera.with_size(size)
    size = DEFAULT_SIZE if size is None else size
    if camera == "front":
        return CameraSpec.front(size, close=close)
    if camera == "three_quarter":
        return CameraSpec.three_quarter(size, close=close)
    raise RenderError(f"camera must be 'front', 'three_quarter' or a CameraSpec, got {camera!r}")
