"""BVH (BioVision hierarchy) files: one parser for any skeleton, and the head's own export.

:func:`parse_bvh` reads any BVH file into its joints and channel values; the ``bvh`` pose
format (:mod:`analysis.corpus.formats.bvh`) takes a head joint of a motion-capture skeleton
from it. :func:`write_bvh` exports head motion as a single-joint file (for Blender and other
animation tools) and :func:`read_bvh`, built on the same parser, is its inverse.

The exported file has one joint, ``ROOT Head`` at the origin, with three rotation channels and an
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

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.core.errors import ParameterError, PoseError
from analysis.core.rotations import axis_rotation
from analysis.corpus.framerate import positive_fps, snap_fps

__all__ = ["write_bvh", "read_bvh", "parse_bvh", "BvhMotion", "BvhJoint", "BVH_CHANNELS"]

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


# --------------------------------------------------------------------------- reading

@dataclass(frozen=True)
class BvhJoint:
    """One joint of a BVH hierarchy (End Sites are not joints).

    Attributes
    ----------
    name : str
    parent : int
        Index of the parent joint in :attr:`BvhMotion.joints`, -1 for the root.
    channels : tuple of str
        The joint's channels in file order (``Xposition`` … ``Zrotation``).
    first_channel : int
        Column of the joint's first channel in :attr:`BvhMotion.motion`.
    """

    name: str
    parent: int
    channels: tuple[str, ...]
    first_channel: int


@dataclass(frozen=True)
class BvhMotion:
    """A parsed BVH file: the hierarchy and one row of channel values per frame.

    Attributes
    ----------
    joints : tuple of BvhJoint
        Depth-first (file) order; the root first.
    motion : ndarray, shape (n_frames, n_channels), float64
        Channel values as written (degrees for rotations, file units for positions).
    frame_time : float
        ``Frame Time`` (seconds per frame), as printed.
    fps : float
        ``1 / frame_time`` snapped to the nominal rate the printed frame time stands for
        (``0.033333`` → 30 Hz, within half a unit of its last decimal).
    """

    joints: tuple[BvhJoint, ...]
    motion: np.ndarray
    frame_time: float
    fps: float

    @property
    def names(self) -> list[str]:
        """Joint names in :attr:`joints` order."""
        return [j.name for j in self.joints]

    def ancestry(self, j: int) -> list[int]:
        """Indices from joint ``j`` up to the root: ``[j, parent(j), …, root]``."""
        chain = []
        while j != -1:
            chain.append(j)
            j = self.joints[j].parent
        return chain

    def local_rotation(self, j: int) -> np.ndarray:
        """Rotation (n_frames, 3, 3) of joint ``j`` relative to its parent.

        The product of the joint's rotation channels **in the order they are listed**
        (``CHANNELS 3 Zrotation Xrotation Yrotation`` → ``Rz·Rx·Ry``, degrees, right-handed,
        column vectors: BVH's usual reading); position channels are ignored.
        """
        jt = self.joints[j]
        R = np.broadcast_to(np.eye(3), (self.motion.shape[0], 3, 3)).copy()
        for k, ch in enumerate(jt.channels):
            if ch.endswith("rotation"):
                R = R @ axis_rotation(ch[0], np.deg2rad(self.motion[:, jt.first_channel + k]))
        return R


def _parse_hierarchy(head: str, path: Path) -> tuple[list[BvhJoint], int]:
    """Joints (End Sites dropped) and the number of channels of a HIERARCHY section."""
    tok = head.split()
    joints: list[list] = []           # [name, parent, channels, first_channel]
    stack: list[int] = []
    n_ch = 0
    i, pending = 1, None
    try:
        while i < len(tok):
            t = tok[i]
            if t in ("ROOT", "JOINT"):
                pending = (tok[i + 1], stack[-1] if stack else -1)
                i += 2
            elif t == "End":  # End Site
                pending = ("", stack[-1] if stack else -1)
                i += 2
            elif t == "{":
                if pending is None:
                    raise ValueError("'{' without a joint")
                name, parent = pending
                joints.append([name, parent, (), n_ch])
                stack.append(len(joints) - 1)
                pending = None
                i += 1
            elif t == "}":
                stack.pop()
                i += 1
            elif t == "OFFSET":
                [float(x) for x in tok[i + 1:i + 4]]
                i += 4
            elif t == "CHANNELS":
                k = int(tok[i + 1])
                chans = tok[i + 2:i + 2 + k]
                if len(chans) != k or any(c[1:] not in ("position", "rotation")
                                          or c[0] not in "XYZ" for c in chans):
                    raise ValueError(f"bad CHANNELS {' '.join(tok[i:i + 2 + k])}")
                joints[stack[-1]][2] = tuple(chans)
                joints[stack[-1]][3] = n_ch
                n_ch += k
                i += 2 + k
            else:
                raise ValueError(f"unexpected token {t!r}")
        if stack:
            raise ValueError("unbalanced braces")
    except (ValueError, IndexError) as exc:
        raise PoseError(f"BVH file {path}: the HIERARCHY does not parse ({exc}); "
                        "re-export it from the motion-capture software") from None
    # End Sites (no name, no channels, no children) are dropped; parent indices are renumbered
    # to the joints that remain.
    keep = [k for k, j in enumerate(joints) if j[0]]
    new_index = {k: i for i, k in enumerate(keep)}
    out = [BvhJoint(joints[k][0], new_index.get(joints[k][1], -1), joints[k][2], joints[k][3])
           for k in keep]
    return out, n_ch


def parse_bvh(path) -> BvhMotion:
    """Parse any BVH file: a hierarchy of joints and its MOTION section.

    The one BVH parser of the package: :func:`read_bvh` (the inverse of :func:`write_bvh`)
    and the ``bvh`` pose format (:mod:`analysis.corpus.formats.bvh`, any joint of a
    motion-capture skeleton) are built on it.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    BvhMotion

    Raises
    ------
    PoseError
        Unreadable file, a HIERARCHY that does not parse, a missing or bad ``Frames:`` /
        ``Frame Time:``, or motion values that are not ``Frames × channels`` numbers; the
        message names the file.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig", errors="strict")
    except (OSError, UnicodeDecodeError) as exc:
        raise PoseError(f"cannot read BVH file {path}: {exc}") from exc
    head, sep, motion = text.partition("MOTION")
    if not sep or not head.lstrip().startswith("HIERARCHY"):
        raise PoseError(f"BVH file {path} must start with HIERARCHY and contain a MOTION "
                        "section; is it a BVH file (format: bvh)?")
    joints, n_ch = _parse_hierarchy(head, path)
    m = re.search(r"Frames:\s*(\d+)\s*Frame\s+Time:\s*(\S+)", motion)
    if m is None:
        raise PoseError(f"BVH file {path}: MOTION lacks 'Frames:' and 'Frame Time:' lines")
    n_frames, ft_text = int(m.group(1)), m.group(2)
    try:
        frame_time = float(ft_text)
    except ValueError:
        frame_time = -1.0
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise PoseError(f"BVH file {path}: 'Frame Time: {ft_text}' is not a frame period; "
                        "Frame Time > 0 (seconds per frame) is needed")
    fps = positive_fps(1.0 / frame_time, path, "1 / Frame Time")
    # the rate the printed Frame Time stands for (0.033333 s → 30 Hz)
    decimals = len(ft_text.partition(".")[2]) if "e" not in ft_text.lower() else 9
    fps = snap_fps(fps, 1.0 / fps, 0.5 * 10.0 ** -decimals)
    rows = motion[m.end():]
    try:
        values = np.array(rows.split(), dtype=np.float64)
    except ValueError as exc:
        raise PoseError(f"BVH file {path}: MOTION data are not all numbers ({exc}): "
                        "malformed motion line") from None
    if n_ch == 0 or values.size != n_frames * n_ch:
        n_lines = sum(1 for ln in rows.splitlines() if ln.strip())
        raise PoseError(f"BVH file {path}: header says Frames: {n_frames} but {n_lines} motion "
                        f"lines follow, holding {values.size} numbers for {n_ch} channels per "
                        f"frame (every motion line must hold {n_ch} finite numbers, one per "
                        "channel); the file is truncated or its Frames: line is wrong")
    return BvhMotion(tuple(joints), values.reshape(n_frames, n_ch), frame_time, fps)


def read_bvh(path) -> tuple[np.ndarray, float]:
    """Read a single-joint BVH file written by :func:`write_bvh` (its inverse).

    Parsed by :func:`parse_bvh`, then held to :func:`write_bvh`'s layout: exactly one joint,
    with ``CHANNELS 3 Zrotation Yrotation Xrotation``, and finite values. Anything else raises
    :class:`~analysis.core.errors.PoseError`; read other BVH files (a motion-capture
    skeleton) with the ``bvh`` pose format, ``read_pose(path, "bvh", joint=...)``.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    angles : ndarray, shape (n_frames, 3), degrees
        ``[pitch, yaw, roll]``.
    fps : float
        ``1 / Frame Time`` (not snapped: the writer prints 10 significant digits).
    """
    path = Path(path)
    if not path.is_file():
        raise PoseError(f"{path}: no such BVH file")
    bvh = parse_bvh(path)
    if len(bvh.joints) != 1:
        raise PoseError(f"{path}: has joints {', '.join(bvh.names)}; read_bvh reads only "
                        "single-joint files written by write_bvh (use read_pose(path, 'bvh', "
                        "joint=...) for a skeleton)")
    if bvh.joints[0].channels != BVH_CHANNELS:
        raise PoseError(f"{path}: joint {bvh.joints[0].name!r} has CHANNELS "
                        f"{len(bvh.joints[0].channels)} {' '.join(bvh.joints[0].channels)}; "
                        f"read_bvh reads write_bvh's CHANNELS 3 {' '.join(BVH_CHANNELS)}")
    if not np.all(np.isfinite(bvh.motion)):
        raise PoseError(f"{path}: every motion line must hold 3 finite numbers; the file has "
                        "NaN or inf values")
    return bvh.motion[:, _TO_FILE].copy(), 1.0 / bvh.frame_time
