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
from scipy.spatial import cKDTree

from analysis.core.errors import RenderError
from analysis.core.rotations import euler_to_matrix

__all__ = ["HeadModel", "build_head", "LANDMARKS", "MARKER_COLOURS", "head_to_world",
           "landmarks_world", "jaw_matrix", "mouth_matrix", "JAW_DROP_M"]

#: named points of the head in head coordinates (metres, origin at the pivot); "left"/"right"
#: are the speaker's own (the speaker's left eye is at +x, on the viewer's right)
#: the head geometry below is drawn with the pivot 2.5 cm above the chin line; this offset
#: moves it so that the pivot sits at the level of the jaw angles / ear lobes, behind the jaw
#: (about where the atlanto-occipital joint is), at the origin
_OFFSET = np.array([0.0, -0.025, 0.0])

_RAW_LANDMARKS = {
    "pivot": (0.0, 0.025, 0.0),
    "nose_tip": (0.0, 0.058, 0.1215),
    "eye_left": (0.032, 0.100, 0.0905),     # front of the speaker's left pupil
    "eye_right": (-0.032, 0.100, 0.0905),   # front of the speaker's right pupil
    "forehead": (0.0, 0.150, 0.0905),
    "chin": (0.0, -0.017, 0.084),
    "mouth": (0.0, 0.025, 0.104),
    "ear_left": (0.0855, 0.085, -0.005),
    "ear_right": (-0.0855, 0.085, -0.005),
    "crown": (0.0, 0.203, -0.012),
}
#: named points of the head in head coordinates (metres, origin at the pivot); "left"/"right"
#: are the speaker's own (the speaker's left eye is at +x, on the viewer's right)
LANDMARKS: dict[str, tuple[float, float, float]] = {
    k: tuple(float(x) for x in np.asarray(v) + _OFFSET) for k, v in _RAW_LANDMARKS.items()}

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
    jaw, mouth, lids : pyvista.PolyData or None
        Only for an ``animated`` head (stimuli): the lower lip (moved by :func:`jaw_matrix`,
        not part of ``head`` then), the dark mouth opening behind the lips
        (:func:`mouth_matrix`) and the two closed upper eyelids (shown during a blink).
    """

    head: object
    body: object
    markers: object
    seed: int
    jaw: object = None
    mouth: object = None
    lids: object = None


def _rot(axis: str, deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


#: scale of every part's mesh resolution (see :func:`build_head` for the measured trade-off)
_RES_SCALE = 0.75


def _ellipsoid(center, radii, res=(48, 36), rot=None, colour=_SKIN, direction=(0.0, 0.0, 1.0)):
    import pyvista as pv

    res = (max(12, int(round(res[0] * _RES_SCALE))), max(8, int(round(res[1] * _RES_SCALE))))
    s = pv.Sphere(radius=1.0, theta_resolution=res[0], phi_resolution=res[1], direction=direction)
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
    for wavelength, amp in ((0.006, 0.6), (0.010, 0.6), (0.018, 0.45), (0.040, 0.3)):
        for _ in range(5):
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            tex += amp * np.sin(2 * np.pi * (points @ d) / wavelength + rng.uniform(0, 2 * np.pi))
    tex *= 0.11 / np.sqrt(np.mean(tex ** 2))
    centres = rng.uniform([-0.09, -0.25, -0.12], [0.09, 0.2, 0.13], size=(400, 3))
    radii = rng.uniform(0.0025, 0.006, size=400)
    blotch = np.zeros(points.shape[0])
    tree = cKDTree(points)
    for c, r in zip(centres, radii):  # only the points within 3 radii of each blotch
        idx = np.asarray(tree.query_ball_point(c, 3 * r), dtype=int)
        if idx.size:
            d2 = ((points[idx] - c) ** 2).sum(-1)
            blotch[idx] = np.maximum(blotch[idx], np.exp(-d2 / (2 * r ** 2)))
    return np.clip(1.0 + tex - 0.2 * blotch, 0.6, 1.3)


# the big ellipsoids of the head: (centre, radii), raw (un-offset) coordinates
_CRANIUM = ((0.0, 0.105, -0.012), (0.076, 0.098, 0.099))
_BROW_RIDGE = ((0.0, 0.114, 0.020), (0.066, 0.050, 0.075))
_FACE = ((0.0, 0.048, 0.030), (0.058, 0.070, 0.074))


def _front_z(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """z of the face's front surface at (x, y) (the largest of the big ellipsoids')."""
    z = np.full(np.shape(x), -np.inf)
    for (cx, cy, cz), (rx, ry, rz) in (_CRANIUM, _BROW_RIDGE, _FACE):
        q = 1.0 - ((x - cx) / rx) ** 2 - ((y - cy) / ry) ** 2
        z = np.where(q > 0, np.maximum(z, cz + rz * np.sqrt(np.clip(q, 0, None))), z)
    return z


def _conformed(center, radii, res, colour, lift: float, rot=None):
    """A flattened ellipsoid laid on the face surface (eyebrows, lips): its back follows the
    face's curvature instead of sticking out straight at the sides."""
    m = _ellipsoid((0.0, 0.0, 0.0), radii, res=res, colour=colour, rot=rot)
    p = np.asarray(m.points).copy()
    x, y = p[:, 0] + center[0], p[:, 1] + center[1]
    p[:, 0], p[:, 1] = x, y
    p[:, 2] = _front_z(x, y) + lift + p[:, 2]
    m.points = p
    return m


#: the lower lip (raw centre (x, y) on the face, radii) and the mouth opening behind the lips
_LOWER_LIP = ((0.0, 0.0200), (0.018, 0.0055, 0.0045))
_MOUTH = ((0.0, 0.0243), (0.0165, 0.0045, 0.0030))
_MOUTH_COLOUR = (52, 20, 24)
#: how far the lower lip drops when the jaw is fully open (``opening = 1``), metres: a
#: speaking mouth opens ~5–10 mm at the lips; the chin and face stay (a choice: only what
#: a viewer reads as "talking", the lips parting over a dark mouth, is animated)
JAW_DROP_M = 0.008


def _closed_lids():
    """Skin-coloured shells over the whole front of each eye (a closed upper eyelid)."""
    return [_ellipsoid((sx * 0.032, 0.1000, 0.0755), (0.0140, 0.0136, 0.0162), res=(32, 24))
            for sx in (1, -1)]


def jaw_matrix(opening: float) -> np.ndarray:
    """4×4 head-frame transform of the lower lip at jaw ``opening`` in [0, 1]: down by
    ``opening · JAW_DROP_M`` and along the face's front surface (so it neither floats nor sinks)."""
    d = float(np.clip(opening, 0.0, 1.0)) * JAW_DROP_M
    (x0, y0), _ = _LOWER_LIP
    dz = float(_front_z(np.array([x0]), np.array([y0 - d]))[0] - _front_z(np.array([x0]),
                                                                          np.array([y0]))[0])
    M = np.eye(4)
    M[1, 3], M[2, 3] = -d, dz
    return M


def mouth_matrix(opening: float) -> np.ndarray:
    """4×4 head-frame transform of the mouth opening: stretched down from its top edge so that
    its bottom follows the dropped lower lip (``opening = 0``: identity, hidden by the lips)."""
    d = float(np.clip(opening, 0.0, 1.0)) * JAW_DROP_M
    (_, cy), (_, ry, _) = _MOUTH
    top = cy + ry + _OFFSET[1]
    s = (2 * ry + d) / (2 * ry)
    M = np.eye(4)
    M[1, 1] = s
    M[1, 3] = top * (1 - s)
    return M


def _parts(seed: int):
    """The parts of the head that turn with it: (name, mesh), raw coordinates."""
    parts = []
    cran = _ellipsoid(*_CRANIUM, res=(120, 90))
    cran.points = _deform_cranium(np.asarray(cran.points))
    parts.append(("cranium", cran))
    parts.append(("ridge", _ellipsoid(*_BROW_RIDGE, res=(72, 54))))
    # lower face, and a wider, flatter jaw behind it for the jaw angles
    parts.append(("face", _ellipsoid(*_FACE, res=(96, 72))))
    parts.append(("jaw", _ellipsoid((0.0, 0.040, 0.000), (0.064, 0.058, 0.072), res=(72, 54))))
    parts.append(("chin", _ellipsoid((0.0, 0.000, 0.066), (0.027, 0.021, 0.022), res=(40, 30))))
    # nose: bridge (tilted), tip, wings
    parts.append(("nose", _ellipsoid((0.0, 0.080, 0.096), (0.0095, 0.030, 0.015), res=(40, 40),
                                     rot=_rot("x", -24.0))))
    parts.append(("nose", _ellipsoid((0.0, 0.060, 0.1105), (0.011, 0.0095, 0.011), res=(36, 30))))
    for sx in (1, -1):
        parts.append(("nose", _ellipsoid((sx * 0.0100, 0.0575, 0.1010), (0.0068, 0.0060, 0.0075),
                                         res=(28, 24))))
    for sx in (1, -1):
        # eye: sclera, iris, pupil, set into the socket under the brow ridge
        parts.append(("eye", _ellipsoid((sx * 0.032, 0.100, 0.0755), (0.0125,) * 3, res=(32, 24),
                                        colour=_SCLERA)))
        parts.append(("eye", _ellipsoid((sx * 0.032, 0.100, 0.0855), (0.0062, 0.0062, 0.0035),
                                        res=(24, 16), colour=_IRIS)))
        parts.append(("eye", _ellipsoid((sx * 0.032, 0.100, 0.0885), (0.003, 0.003, 0.002),
                                        res=(16, 12), colour=_PUPIL)))
        # upper eyelid: a skin shell over the top of the eyeball
        parts.append(("lid", _ellipsoid((sx * 0.032, 0.1040, 0.0755), (0.0134, 0.0100, 0.0131),
                                        res=(32, 24))))
        # eyebrow: a flattened, slightly slanted bar laid on the brow ridge
        parts.append(("brow", _conformed((sx * 0.034, 0.1205), (0.019, 0.0040, 0.0035),
                                         (32, 16), _BROW, 0.0005, rot=_rot("z", sx * -7.0))))
        # ear: a flattened ellipsoid, tilted back
        parts.append(("ear", _ellipsoid((sx * 0.078, 0.085, -0.005), (0.0085, 0.030, 0.018),
                                        res=(36, 30), rot=_rot("x", -12.0))))
    # lips, laid on the face
    parts.append(("lip", _conformed((0.0, 0.0285), (0.021, 0.0050, 0.0045), (36, 20), _LIP,
                                    0.0012)))
    parts.append(("lower_lip", _conformed(_LOWER_LIP[0], _LOWER_LIP[1], (36, 20), _LIP, 0.0008)))
    return parts


def _hair_mask(p: np.ndarray) -> np.ndarray:
    """Cranium points covered by hair: above a hairline on the forehead, and the back/top."""
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    front_hairline = 0.158 + 0.02 * (np.abs(x) / 0.07) ** 2      # receding a little at the temples
    side_line = 0.105 - 0.35 * np.clip(z, -0.1, 0.02)           # above the ears, lower at the back
    return (y > front_hairline) | ((z < 0.035) & (y > side_line)) | ((z < -0.045) & (y > 0.03))


#: the big parts, as occluders: a point of another big part more than 1.5 mm inside one of
#: these can never be seen. The cranium occludes as an ellipsoid narrowed to 0.82 of its
#: width, inside its deformed shape (:func:`_deform_cranium` narrows x by at most 18 %).
_OCCLUDERS = {
    "cranium": (_CRANIUM[0], (0.82 * _CRANIUM[1][0],) + _CRANIUM[1][1:]),
    "ridge": _BROW_RIDGE,
    "face": _FACE,
    "jaw": ((0.0, 0.040, 0.000), (0.064, 0.058, 0.072)),
}


def _cull_hidden(name: str, mesh):
    """Drop the triangles of a big part that lie inside the other big parts.

    Choice: the head is a union of overlapping ellipsoids; about 35 % of their triangles are
    buried inside a neighbour. Removing them cuts the per-frame vertex work of the software
    renderer without changing a single visible pixel (the 1.5 mm margin keeps every
    triangle that could reach the surface).
    """
    if name not in _OCCLUDERS:
        return mesh
    p = np.asarray(mesh.points)
    hidden = np.zeros(len(p), dtype=bool)
    for other, (c, r) in _OCCLUDERS.items():
        if other == name:
            continue
        q = ((p - np.asarray(c)) / (np.asarray(r) - 0.0015)) ** 2
        hidden |= q.sum(axis=1) < 1.0
    if not hidden.any():
        return mesh
    kept = mesh.extract_points(~hidden, adjacent_cells=True, include_cells=True)
    out = kept.extract_surface(algorithm="dataset_surface")
    out.point_data["rgb"] = out.point_data["rgb"]
    return out


@lru_cache(maxsize=8)
def build_head(seed: int = 0, *, texture: bool = True, animated: bool = False) -> HeadModel:
    """Build the head mesh (deterministic for a given texture ``seed``; cached).

    ``texture=True`` (tracking renders): the mottled solid texture on skin, hair and clothes,
    for optical flow and stereo matching. ``texture=False`` (stimuli): plain colours, shaded
    only by the lights, so that a viewer attends to the motion, not to the skin.
    ``animated=True``: the lower lip, a mouth opening and closed eyelids as separate meshes
    (:attr:`HeadModel.jaw`, ``mouth``, ``lids``), for speech and blinks.

    Mesh resolution (choice, measured on the shared 2-core box, Mesa llvmpipe, one render
    thread): the per-frame cost is dominated by vertex work, so the parts' resolutions are
    scaled by 0.75 (``_RES_SCALE``): 64k → 36k triangles, 160×120 frames 14.6 → 11.7 ms CPU,
    640×480 32 → 27 ms CPU, while the face keeps ~280 good corners (Shi–Tomasi, 320×240) for
    optical flow against 141 for the same head untextured.

    Returns
    -------
    HeadModel
    """
    import pyvista as pv

    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise RenderError(f"head texture seed must be an integer, got {seed!r}")
    pieces, jaw = [], []
    for name, mesh in _parts(int(seed)):
        mesh = _cull_hidden(name, mesh)
        mesh.points = np.asarray(mesh.points) + _OFFSET
        mesh = mesh.compute_normals(cell_normals=False, auto_orient_normals=True,
                                    split_vertices=False)
        rgb = mesh.point_data["rgb"].astype(np.float64)
        pts = np.asarray(mesh.points)
        if name == "cranium":
            hair = _hair_mask(pts - _OFFSET)
            rgb[hair] = _HAIR
        if texture and name not in ("eye",):
            rgb *= _solid_texture(pts, seed)[:, None]
        mesh.point_data["rgb"] = np.clip(rgb, 0, 255).astype(np.uint8)
        (jaw if animated and name == "lower_lip" else pieces).append(mesh)
    head = pieces[0].merge(pieces[1:])
    extra = {}
    if animated:
        mouth = _conformed(_MOUTH[0], _MOUTH[1], (36, 20), _MOUTH_COLOUR, 0.0002)
        lids = _closed_lids()
        for m in [mouth] + lids:
            m.points = np.asarray(m.points) + _OFFSET
        extra = dict(jaw=jaw[0].compute_normals(auto_orient_normals=True),
                     mouth=mouth.compute_normals(auto_orient_normals=True),
                     lids=lids[0].compute_normals(auto_orient_normals=True).merge(
                         lids[1].compute_normals(auto_orient_normals=True)))
    body = [
        _ellipsoid((0.0, -0.075, -0.018), (0.050, 0.110, 0.048), res=(64, 48),
                   direction=(0.0, 1.0, 0.0)),  # poles hidden in the head and the shoulders
        _ellipsoid((0.0, -0.195, -0.030), (0.200, 0.072, 0.110), res=(72, 48), colour=_SHIRT),
    ]
    for b in body if texture else ():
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
    return HeadModel(head=head, body=body, markers=markers[0].merge(markers[1:]), seed=int(seed),
                     **extra)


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
