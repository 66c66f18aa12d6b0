"""Export of head motion as a single-joint BVH file (for Blender and other animation tools).

The file has one joint, ``ROOT Head`` at the origin, with three rotation channels and an
``End Site`` one head-length above it, and one MOTION line per frame::

    HIERARCHY
    ROOT Head
    {
    	OFFSET 0.000000 0.000000 0.000000
    	CHANNELS 3 Zrotation Yrotation Xrotation
    	End Site
    	{
    		OFFSET 0.000000 10.000000 0.000000
    	}
    }
    MOTION
    Frames: 2
    Frame Time: 0.0333333333
    0.000000 0.000000 0.000000
    1.500000 -2.000000 0.250000

Channel order. BVH applies a joint's rotation channels in the order they are listed, each
about the joint's current (rotated) axes, i.e. a line ``CHANNELS 3 Zrotation Yrotation
Xrotation`` with values (z, y, x) means the matrix ``Rz(z) · Ry(y) · Rx(x)`` acting on child
offsets. That is exactly the package convention ``R = Rz(roll) · Ry(yaw) · Rx(pitch)`` of
:mod:`analysis.features.gesture`, so each frame is written as ``roll yaw pitch`` in degrees and
no conversion of angles is needed. BVH is Y-up: x is the lateral axis (pitch = nod), y the
vertical axis (yaw = shake) and z points out of the face (roll = tilt), matching the package's
axis names; Blender's importer maps Y-up to its Z-up scene itself. Blender accepts a root joint
that has only rotation channels (the location channels are then left unanimated).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from analysis.core.errors import ParameterError, PoseError

__all__ = ["write_bvh", "read_bvh", "BVH_CHANNELS"]

#: the rotation channels, in file order (values are written roll, yaw, pitch)
BVH_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")
#: columns of a [pitch, yaw, roll] array in BVH channel order
_TO_FILE = [2, 1, 0]
#: length of the End Site (the bone Blender draws), in BVH units
_END_SITE_LENGTH = 10.0


def write_bvh(path, angles, fps: float = 30.0, joint: str = "Head",
              overwrite: bool = False) -> Path:
    """Write head rotations as a single-joint BVH file.

    Parameters
    ----------
    path : str or Path
        Target file (``.bvh``); missing parent folders are created.
    angles : array_like, shape (n_frames, 3), degrees
        ``[pitch, yaw, roll]`` per frame (see the module docstring for the channel order).
    fps : float
        Frame rate; written as ``Frame Time: 1/fps`` (10 significant digits).
    joint : str
        Name of the root joint (letters, digits, ``_`` or ``-``; no spaces).
    overwrite : bool
        Replace an existing file. By default an existing file is never touched.

    Returns
    -------
    Path
        The file written. Values are written with 6 decimals (µ-degree precision); the file
        is written to a temporary name first and moved into place, so a failed write never
        leaves a half-written ``path``.
    """
    path = Path(path)
    a = np.asarray(angles, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] == 0:
        raise ParameterError(f"angles must have shape (n_frames >= 1, 3) [pitch, yaw, roll] in "
                             f"degrees, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ParameterError("angles contain NaN or inf; BVH needs a finite value in every frame")
    fps = float(fps)
    if not np.isfinite(fps) or fps <= 0:
        raise ParameterError(f"fps={fps!r} must be a positive frame rate")
    if not joint or not all(c.isalnum() or c in "_-" for c in joint):
        raise ParameterError(f"joint={joint!r} must be a non-empty name of letters, digits, _ or -")
    if path.exists() and not overwrite:
        raise ParameterError(f"{path} already exists; pass overwrite=True or choose another path")
    header = (
        "HIERARCHY\n"
        f"ROOT {joint}\n"
        "{\n"
        "\tOFFSET 0.000000 0.000000 0.000000\n"
        f"\tCHANNELS 3 {' '.join(BVH_CHANNELS)}\n"
        "\tEnd Site\n"
        "\t{\n"
        f"\t\tOFFSET 0.000000 {_END_SITE_LENGTH:.6f} 0.000000\n"
        "\t}\n"
        "}\n"
        "MOTION\n"
        f"Frames: {a.shape[0]}\n"
        f"Frame Time: {1.0 / fps:.10g}\n"
    )
    vals = a[:, _TO_FILE] + 0.0  # + 0.0 turns -0.0 into 0.0
    body = ("%.6f %.6f %.6f\n" * a.shape[0]) % tuple(vals.ravel())
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(header + body, encoding="ascii")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _expect(lines: list[str], i: int, path: Path, what: str) -> list[str]:
    if i >= len(lines):
        raise PoseError(f"{path}: ended early, expected {what!r} at line {i + 1}")
    tok = lines[i].split()
    want = what.split()
    if tok[:len(want)] != want:
        raise PoseError(f"{path}: line {i + 1} should start with {what!r}, found {lines[i]!r} "
                        "(read_bvh reads only single-joint files written by write_bvh)")
    return tok[len(want):]


def read_bvh(path) -> tuple[np.ndarray, float]:
    """Read a single-joint BVH file written by :func:`write_bvh`.

    A strict parser: exactly one ROOT with ``CHANNELS 3 Zrotation Yrotation Xrotation``, an
    optional End Site, then ``MOTION`` / ``Frames:`` / ``Frame Time:`` and exactly ``Frames``
    lines of 3 numbers. Anything else raises :class:`~analysis.core.errors.PoseError` naming the line.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    angles : ndarray, shape (n_frames, 3), degrees
        ``[pitch, yaw, roll]``.
    fps : float
        ``1 / Frame Time``.
    """
    path = Path(path)
    if not path.is_file():
        raise PoseError(f"{path}: no such BVH file")
    try:
        text = path.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise PoseError(f"{path}: cannot be read as a text BVH file ({exc})") from None
    lines = [ln for ln in text.splitlines() if ln.strip()]
    _expect(lines, 0, path, "HIERARCHY")
    name = _expect(lines, 1, path, "ROOT")
    if len(name) != 1:
        raise PoseError(f"{path}: line 2 should be 'ROOT <name>', found {lines[1]!r}")
    _expect(lines, 2, path, "{")
    _expect(lines, 3, path, "OFFSET")
    ch = _expect(lines, 4, path, "CHANNELS")
    if ch != ["3", *BVH_CHANNELS]:
        raise PoseError(f"{path}: line 5 should be 'CHANNELS 3 {' '.join(BVH_CHANNELS)}', found "
                        f"{lines[4].strip()!r}")
    i = 5
    if lines[i].split() == ["End", "Site"]:
        _expect(lines, i + 1, path, "{")
        _expect(lines, i + 2, path, "OFFSET")
        _expect(lines, i + 3, path, "}")
        i += 4
    _expect(lines, i, path, "}")
    _expect(lines, i + 1, path, "MOTION")
    nf = _expect(lines, i + 2, path, "Frames:")
    ft = _expect(lines, i + 3, path, "Frame Time:")
    try:
        n_frames = int(nf[0])
        frame_time = float(ft[0])
    except (IndexError, ValueError):
        raise PoseError(f"{path}: bad 'Frames:' or 'Frame Time:' line") from None
    if n_frames < 0 or len(nf) != 1 or len(ft) != 1 or not frame_time > 0:
        raise PoseError(f"{path}: Frames must be >= 0 and Frame Time > 0, got "
                        f"{lines[i + 2]!r}, {lines[i + 3]!r}")
    rows = lines[i + 4:]
    if len(rows) != n_frames:
        raise PoseError(f"{path}: header says Frames: {n_frames} but {len(rows)} motion lines follow")
    if n_frames == 0:
        return np.zeros((0, 3)), 1.0 / frame_time
    try:
        vals = np.loadtxt(rows, ndmin=2, dtype=np.float64)
    except ValueError as exc:
        raise PoseError(f"{path}: malformed motion line ({exc})") from None
    if vals.shape != (n_frames, 3) or not np.all(np.isfinite(vals)):
        raise PoseError(f"{path}: every motion line must hold 3 finite numbers, got an array of "
                        f"shape {vals.shape}")
    return vals[:, _TO_FILE].copy(), 1.0 / frame_time
