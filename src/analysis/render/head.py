"""A procedural 3-D head (no downloads): skull, face, nose, eyes, eyebrows, ears, jaw, neck.

Coordinates (metres) are the head frame with its origin at the **pivot near the top of the
neck** (roughly the atlanto-occipital joint): x to the viewer's right (the speaker's left) in
the neutral front view, y up, z out of the face towards the front camera. A pose
``[pitch, yaw, roll]`` (degrees) moves a head point ``p`` to ``R p`` with
``R = Rz(roll) · Ry(yaw) · Rx(pitch)`` (:func:`analysis.features.gesture.euler_to_matrix`),
so +pitch moves the nose down, +yaw moves it to the viewer's right (+x) and +roll moves the
top of the head to the viewer's left. The neck and shoulders stay put (they are the body the
head turns on).

Proportions (choice: an adult head of 0.23 m chin-to-crown, 0.15 m wide, after standard
anthropometric averages, with the nose tip 0.12 m in front of and 0.06 m above the pivot) make
a 10° nod move the nose tip ~1.3 cm, i.e. ~4 px at 160×120 and ~16 px at 640×480 in the preset
front view, so nods, shakes and tilts read at a glance.

Surface: each part is a smooth-shaded ellipsoid-like surface with per-vertex colours; the skin
carries a seeded, deterministic solid texture (a multi-scale sum of random 3-D sinusoids,
wavelengths 7–45 mm, plus darker blotches of 3–9 mm radius) so that optical flow and stereo
matching have texture everywhere on the face (the tracker of issue 13 relies on it). The
texture is a function of the head-frame position, so it moves rigidly with the head.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import RenderError
from ..features.gesture import euler_to_matrix

__all__ = ["HeadModel", "build_head", "LANDMARKS", "MARKER_COLOURS", "head_to_world",
           "landmarks_world"]

#: named points of the head in head coordinates (metres, origin at the pivot); "left"/"right"
#: are the speaker's own (the speaker's left eye is at +x, on the viewer's right)
LANDMARKS: dict[str, tuple[float, float, float]] = {
    "pivot": (0.0, 0.0, 0.0),
    "nose_tip": (0.0, 0.058, 0.1215),
    "eye_left": (0.032, 0.100, 0.0945),     # front of the speaker's left pupil
    "eye_right": (-0.032, 0.100, 0.0945),   # front of the speaker's right pupil
    "forehead": (0.0, 0.150, 0.0875),
    "chin": (0.0, -0.012, 0.088),
    "mouth": (0.0, 0.025, 0.1055),
    "ear_left": (0.0865, 0.085, -0.005),
    "ear_right": (-0.0865, 0.085, -0.005),
    "crown": (0.0, 0.200, -0.01),
}

#: pure, unlit colours of the optional landmark markers (``markers=True`` when rendering):
#: found in an image by colour, they give the landmark's rendered image position
MARKER_COLOURS: dict[str, tuple[int, int, int]] = {
    "nose_tip": (255, 0, 0),
    "eye_left": (0, 255, 0),
    "eye_right": (0, 0, 255),
    "forehead": (255, 0, 255),
}
#: marker sphere radius, metres
MARKER_RADIUS = 0.0045

_SKIN = (222, 178, 150)
_HAIR = (70, 48, 34)
_BROW = (60, 40, 30)
_LIP = (178, 92, 92)
_SCLERA = (238, 236, 230)
_IRIS = (70, 105, 140)
_PUPIL = (15, 15, 18)
_SHIRT = (70, 90, 120)


@dataclass(frozen=True)
class HeadModel:
    """The head's geometry.

    Attributes
    ----------
    head : pyvista.PolyData
        Everything that turns with the head, head coordinates, point array ``"rgb"`` (uint8).
    body : pyvista.PolyData
        Neck and shoulders (static), with ``"rgb"``.
    markers : pyvista.PolyData
        Small spheres at the landmarks of :data:`MARKER_COLOURS`, coloured exactly so.
    seed : int
        Seed of the skin texture.
    """

    head: object
    body: object
    markers: object
    seed: int


def _rot(axis: str, deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _ellipsoid(center, radii, res=(48, 36), rot=None, colour=_SKIN):
    import pyvista as pv

    s = pv.Sphere(radius=1.0, theta_resolution=res[0], phi_resolution=res[1])
    pts = np.asarray(s.points) * np.asarray(radii)
    if rot is not None:
        pts = pts @ np.asarray(rot).T
    s.points = pts + np.asarray(center)
    s.point_data["rgb"] = np.tile(np.asarray(colour, dtype=np.uint8), (s.n_points, 1))
    return s


def _deform_cranium(pts: np.ndarray) -> np.ndarray:
    """Flatten the sides and the back a little and narrow the face side (an egg, not a ball)."""
    p = pts.copy()
    y, z = p[:, 1], p[:, 2]
    # narrower towards the front and towards the bottom
    p[:, 0] *= 1.0 - 0.10 * np.clip((z + 0.01) / 0.1, 0, 1) - 0.08 * np.clip((0.08 - y) / 0.1, 0, 1)
    return p


def _solid_texture(points: np.ndarray, seed: int) -> np.ndarray:
    """Multiplicative albedo texture in [0.55, 1.35] at head-frame points (seeded)."""
    rng = np.random.default_rng(seed)
    tex = np.zeros(points.shape[0])
    for wavelength, amp in ((0.007, 0.55), (0.012, 0.6), (0.022, 0.5), (0.045, 0.4)):
        for _ in range(5):
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            tex += amp * np.sin(2 * np.pi * (points @ d) / wavelength + rng.uniform(0, 2 * np.pi))
    tex *= 0.16 / np.sqrt(np.mean(tex ** 2))
    centres = rng.uniform([-0.09, -0.02, -0.1], [0.09, 0.22, 0.13], size=(220, 3))
    radii = rng.uniform(0.003, 0.009, size=220)
    d2 = ((points[:, None, :] - centres[None]) ** 2).sum(-1)
    blotch = np.exp(-d2 / (2 * radii ** 2)).max(axis=1)
    return np.clip(1.0 + tex - 0.35 * blotch, 0.55, 1.35)


def _parts(seed: int):
    """Head parts: (mesh, textured?)."""
    parts = []
    # cranium (with hair colouring applied below)
    cran = _ellipsoid((0.0, 0.105, -0.012), (0.076, 0.098, 0.099), res=(120, 90))
    cran.points = _deform_cranium(np.asarray(cran.points))
    parts.append(("cranium", cran))
    # lower face / jaw: a narrower ellipsoid, and a wider one at the back for the jaw angles
    parts.append(("face", _ellipsoid((0.0, 0.048, 0.030), (0.058, 0.070, 0.074), res=(96, 72))))
    parts.append(("jaw", _ellipsoid((0.0, 0.040, 0.000), (0.064, 0.058, 0.072), res=(72, 54))))
    parts.append(("chin", _ellipsoid((0.0, 0.002, 0.068), (0.028, 0.022, 0.022), res=(40, 30))))
    # cheeks
    for sx in (1, -1):
        parts.append(("cheek", _ellipsoid((sx * 0.036, 0.066, 0.070), (0.024, 0.020, 0.022),
                                          res=(40, 30))))
    # nose: bridge (tilted ellipsoid), tip, wings
    parts.append(("nose", _ellipsoid((0.0, 0.078, 0.098), (0.010, 0.030, 0.015), res=(40, 40),
                                     rot=_rot("x", -22.0))))
    parts.append(("nose", _ellipsoid((0.0, 0.060, 0.1105), (0.0115, 0.010, 0.011), res=(36, 30))))
    for sx in (1, -1):
        parts.append(("nose", _ellipsoid((sx * 0.010, 0.058, 0.1005), (0.008, 0.0075, 0.009),
                                         res=(28, 24))))
    # eyes: sclera, iris, pupil
    for sx in (1, -1):
        parts.append(("eye", _ellipsoid((sx * 0.032, 0.100, 0.0795), (0.0125,) * 3, res=(32, 24),
                                        colour=_SCLERA)))
        parts.append(("eye", _ellipsoid((sx * 0.032, 0.100, 0.0895), (0.0062, 0.0062, 0.0035),
                                        res=(24, 16), colour=_IRIS)))
        parts.append(("eye", _ellipsoid((sx * 0.032, 0.100, 0.0925), (0.003, 0.003, 0.002),
                                        res=(16, 12), colour=_PUPIL)))
        # upper eyelid: a skin shell over the top of the eyeball
        parts.append(("lid", _ellipsoid((sx * 0.032, 0.1035, 0.0795), (0.0135, 0.0105, 0.0132),
                                        res=(32, 24))))
        # eyebrow: a flattened, slightly arched bar
        parts.append(("brow", _ellipsoid((sx * 0.034, 0.1215, 0.0905), (0.019, 0.0042, 0.007),
                                         res=(32, 16), rot=_rot("z", sx * -8.0), colour=_BROW)))
        # ear: a flattened ellipsoid, tilted back, with a rim
        parts.append(("ear", _ellipsoid((sx * 0.078, 0.085, -0.005), (0.0085, 0.030, 0.018),
                                        res=(36, 30), rot=_rot("x", -12.0))))
    # lips
    parts.append(("lip", _ellipsoid((0.0, 0.0285, 0.0965), (0.022, 0.0052, 0.0085), res=(36, 20),
                                    colour=_LIP)))
    parts.append(("lip", _ellipsoid((0.0, 0.0205, 0.0945), (0.019, 0.0055, 0.0085), res=(36, 20),
                                    colour=_LIP)))
    return parts


def _hair_mask(p: np.ndarray) -> np.ndarray:
    """Cranium points covered by hair: above a hairline on the forehead, and the back/top."""
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    front_hairline = 0.158 + 0.02 * (np.abs(x) / 0.07) ** 2      # receding a little at the temples
    side_line = 0.105 - 0.35 * np.clip(z, -0.1, 0.02)           # above the ears, lower at the back
    return (y > front_hairline) | ((z < 0.035) & (y > side_line)) | ((z < -0.045) & (y > 0.03))


@lru_cache(maxsize=4)
def build_head(seed: int = 0) -> HeadModel:
    """Build the head mesh (deterministic for a given texture ``seed``; cached).

    Returns
    -------
    HeadModel
    """
    import pyvista as pv

    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise RenderError(f"head texture seed must be an integer, got {seed!r}")
    pieces = []
    for name, mesh in _parts(int(seed)):
        mesh = mesh.compute_normals(cell_normals=False, auto_orient_normals=True,
                                    split_vertices=False)
        rgb = mesh.point_data["rgb"].astype(np.float64)
        pts = np.asarray(mesh.points)
        if name == "cranium":
            hair = _hair_mask(pts)
            rgb[hair] = _HAIR
        if name not in ("eye",):
            rgb *= _solid_texture(pts, seed)[:, None]
        mesh.point_data["rgb"] = np.clip(rgb, 0, 255).astype(np.uint8)
        pieces.append(mesh)
    head = pieces[0].merge(pieces[1:])
    body = [
        _ellipsoid((0.0, -0.055, -0.020), (0.052, 0.095, 0.050), res=(48, 36)),
        _ellipsoid((0.0, -0.205, -0.030), (0.200, 0.075, 0.110), res=(60, 40), colour=_SHIRT),
    ]
    for b in body:
        b.point_data["rgb"] = np.clip(b.point_data["rgb"] * _solid_texture(np.asarray(b.points),
                                      seed + 1)[:, None], 0, 255).astype(np.uint8)
    body = body[0].compute_normals(auto_orient_normals=True).merge(
        body[1].compute_normals(auto_orient_normals=True))
    markers = []
    for name, colour in MARKER_COLOURS.items():
        m = pv.Sphere(radius=MARKER_RADIUS, center=LANDMARKS[name], theta_resolution=16,
                      phi_resolution=12)
        m.point_data["rgb"] = np.tile(np.asarray(colour, dtype=np.uint8), (m.n_points, 1))
        markers.append(m)
    return HeadModel(head=head, body=body, markers=markers[0].merge(markers[1:]), seed=int(seed))


def head_to_world(points_head, angles) -> np.ndarray:
    """Positions of head points under poses: ``X = R(angles) p`` (pivot at the world origin).

    Parameters
    ----------
    points_head : array_like, shape (N, 3), metres, head coordinates
    angles : array_like, shape (3,) or (T, 3), degrees ``[pitch, yaw, roll]``

    Returns
    -------
    ndarray, shape (N, 3) or (T, N, 3), metres, world coordinates
    """
    p = np.asarray(points_head, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise RenderError(f"points_head must have shape (N, 3), got {p.shape}")
    R = euler_to_matrix(angles)
    return np.einsum("...ij,nj->...ni", R, p)


def landmarks_world(angles, names=None) -> np.ndarray:
    """World positions of named :data:`LANDMARKS` under poses.

    Parameters
    ----------
    angles : array_like, shape (3,) or (T, 3), degrees
    names : sequence of str, optional
        Default: all landmarks, in :data:`LANDMARKS` order.

    Returns
    -------
    ndarray, shape (N, 3) or (T, N, 3), metres
    """
    names = list(LANDMARKS) if names is None else list(names)
    unknown = [n for n in names if n not in LANDMARKS]
    if unknown:
        raise RenderError(f"unknown landmark(s) {unknown}; known: {sorted(LANDMARKS)}")
    return head_to_world(np.array([LANDMARKS[n] for n in names]), angles)
