"""Pose importers: the formats in which head motion is published, read into the project's angles.

Every reader returns :class:`PoseData` — degrees ``[pitch, yaw, roll]`` in the project's
convention (``R = Rz(roll)·Ry(yaw)·Rx(pitch)`` on column vectors, head frame x to the viewer's
right in the neutral front view, y up, z out of the face toward the camera; +pitch = nose down,
+yaw = nose to the viewer's right, +roll = top of the head to the viewer's left; see
:mod:`analysis.features.gesture`) and the frame rate. A manifest chooses the reader with
``pose.format``; the format's options sit beside it in the same mapping::

    pose: {path: pose/story1.bvh, format: bvh, joint: Head, root: Spine2}

=================  ==========================================  ==============================
format             file                                        options (default)
=================  ==========================================  ==============================
``csv``            ``time,pitch,yaw,roll`` (the project's own)  —
``openface``       OpenFace 2.x ``FeatureExtraction`` csv       ``min_confidence`` (0.8),
                                                               ``max_failed_fraction`` (0.5)
``bvh``            BioVision hierarchy + motion                 ``joint`` (Head), ``root``
                                                               (the hierarchy root),
                                                               ``forward`` (+z)
``smplx-npz``      BEAT2 / AMASS-style SMPL-X ``.npz``          ``joints`` ([neck, head]),
                                                               ``fps`` (from the file)
``deep3dface-mat`` Deep3DFaceRecon ``.mat`` (``coeff`` T×257)   ``fps`` (30)
``stereo-video``   rectified stereo pair, tracked (§2.1)        ``left`` (= path), ``right``,
                                                               ``calibration``, ``ellipse``,
                                                               ``fps`` (the video's)
=================  ==========================================  ==============================

The conversions (axes of each format and the matrix algebra) are documented on each reader
and, for users, in ``data_manifests/README.md``. Angles are returned as the format gives them
(relative to the format's own neutral: camera-facing for OpenFace and Deep3DFaceRecon, the rest
pose for BVH and SMPL-X); re-reference them with
:func:`analysis.features.gesture.relative_to_reference` when a reference frame k_r is wanted.

This module sits at the bottom of the package (it imports only :mod:`analysis.core.errors`, numpy and
scipy) so that :mod:`analysis.corpus.manifest` can use it without cycles.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from analysis.core.errors import PoseError

__all__ = [
    "PoseData", "PoseFormat", "FORMATS", "POSE_FORMATS", "OPTION_KEYS", "read_pose", "probe_pose",
    "infer_format", "check_options", "SMPLX_JOINTS", "OPENCV_TO_PROJECT",
]

#: diag(1, −1, −1): OpenCV camera axes (x right, y down, z forward into the scene) ↔ the
#: project's (x right, y up, z toward the camera). Its own inverse.
OPENCV_TO_PROJECT = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class PoseData:
    """What a pose reader returns.

    Attributes
    ----------
    angles : ndarray, shape (n_frames, 3), float64, degrees
        ``[pitch, yaw, roll]``, project convention, finite.
    fps : float
        Frame rate (Hz).
    valid : ndarray, shape (n_frames,), bool
        False where the source marked the frame as failed and it was filled by interpolation
        (OpenFace); all True for formats without a per-frame quality flag.
    notes : list of str
        Facts worth reporting (frames interpolated, defaults assumed).
    """

    angles: np.ndarray
    fps: float
    valid: np.ndarray
    notes: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------- rotation helpers

def _rx(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1),
                     np.stack([z, s, c], -1)], -2)


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1),
                     np.stack([-s, z, c], -1)], -2)


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)


_AXIS_ROT = {"X": _rx, "Y": _ry, "Z": _rz}


def _rodrigues(rotvec: np.ndarray) -> np.ndarray:
    """Axis-angle (..., 3) radians → rotation matrices (..., 3, 3) (Rodrigues' formula)."""
    v = np.asarray(rotvec, dtype=np.float64)
    theta = np.linalg.norm(v, axis=-1)[..., None, None]
    K = np.zeros(v.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -v[..., 2], v[..., 1]
    K[..., 1, 0], K[..., 1, 2] = v[..., 2], -v[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -v[..., 1], v[..., 0]
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    # sin(θ)/θ and (1 − cos θ)/θ², with their Taylor limits near 0
    a = np.where(small, 1.0 - theta ** 2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta ** 2 / 24.0, (1.0 - np.cos(safe)) / safe ** 2)
    return np.eye(3) + a * K + b * (K @ K)


def _to_euler(R: np.ndarray) -> np.ndarray:
    """Project Euler angles (degrees) of project-frame rotations ``R = Rz·Ry·Rx``.

    The same map as :func:`analysis.features.gesture.matrix_to_euler` (yaw in [−90, 90],
    pitch and roll in (−180, 180]); repeated here because the corpus layer sits below
    ``features`` and must not import it (tests check that the two agree).
    """
    R = np.asarray(R, dtype=np.float64)
    yaw = np.arcsin(np.clip(-R[:, 2, 0], -1.0, 1.0))
    locked = np.hypot(R[:, 0, 0], R[:, 1, 0]) < 1e-9
    pitch = np.where(locked, np.arctan2(-R[:, 1, 2], R[:, 1, 1]),
                     np.arctan2(R[:, 2, 1], R[:, 2, 2]))
    roll = np.where(locked, 0.0, np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    out = np.rad2deg(np.stack([pitch, yaw, roll], axis=1))
    out[:, [0, 2]] = np.where(out[:, [0, 2]] <= -180.0, out[:, [0, 2]] + 360.0, out[:, [0, 2]])
    return out


def _snap_fps(fps: float, span: float, resolution: float) -> float:
    """Snap a rate measured over ``span`` seconds to the nominal rate it stands for.

    Candidates, in order: the nearest integer rate (30), the nearest NTSC rate
    ``k·1000/1001`` (29.97), the nearest multiple of 0.001 Hz; the first one within what
    rounding the two end time stamps to ``resolution`` seconds explains
    (``|Δfps| ≤ fps·resolution/span``) is returned, else the measured rate.
    """
    tol = fps * resolution / span if span > 0 else 0.0
    for cand in (round(fps), round(fps * 1.001) / 1.001, round(fps, 3)):
        if cand > 0 and abs(fps - cand) <= tol:
            return float(cand)
    return float(fps)


def _positive_fps(value: Any, path: Path, what: str) -> float:
    try:
        fps = float(value)
    except (TypeError, ValueError):
        fps = float("nan")
    if not (math.isfinite(fps) and fps > 0):
        raise PoseError(f"pose file {path}: {what} = {value!r} is not a positive frame rate; "
                        "give the rate in Hz with the manifest's pose option `fps:`")
    return fps


# --------------------------------------------------------------------------- the interface

class PoseFormat:
    """One pose file format. Subclasses set :attr:`name`, :attr:`options`, and :meth:`read`.

    ``options`` maps each option key the manifest may give beside ``format`` to its default.
    """

    name: ClassVar[str] = ""
    options: ClassVar[dict[str, Any]] = {}
    suffixes: ClassVar[tuple[str, ...]] = ()
    #: options that name files (resolved against the manifest's folder like ``path``)
    path_options: ClassVar[tuple[str, ...]] = ()

    def read(self, path: Path, **options) -> PoseData:  # pragma: no cover - interface
        raise NotImplementedError

    def probe(self, path: Path, **options) -> tuple[int, float, list[str]]:
        """``(n_frames, fps, notes)`` for manifest validation; by default a full :meth:`read`."""
        d = self.read(path, **options)
        return len(d.angles), d.fps, list(d.notes)


class CsvFormat(PoseFormat):
    """The project's own ``time,pitch,yaw,roll`` csv (:func:`analysis.corpus.io.read_pose_csv`)."""

    name = "csv"
    suffixes = (".csv",)

    def read(self, path: Path, **options) -> PoseData:
        from analysis.corpus.io import check_pose_start, read_pose_csv
        angles, fps, times = read_pose_csv(path)
        check_pose_start(times, fps, path)  # frame k is at k / fps on the audio clock
        return PoseData(angles, fps, np.ones(len(angles), bool))


class OpenFaceFormat(PoseFormat):
    """OpenFace 2.x ``FeatureExtraction`` / ``FaceLandmarkVid`` csv.

    Columns used (OpenFace writes ``", "`` separators; spaces are stripped): ``timestamp``
    (seconds), ``success`` (0/1), ``confidence`` (0..1), ``pose_Rx, pose_Ry, pose_Rz`` (radians).

    Axes and conversion. OpenFace reports the head rotation in the camera's OpenCV frame
    (x right, y down, z forward into the scene) as ``R_of = Rx(Rx)·Ry(Ry)·Rz(Rz)`` (its
    ``Euler2RotationMatrix``, XYZ convention, standard right-handed matrices); a frontal,
    camera-facing head is (0, 0, 0). The same rotation in the project's frame is
    ``R = C·R_of·C`` with ``C = diag(1, −1, −1)``, i.e. ``Rx(Rx)·Ry(−Ry)·Rz(−Rz)``, converted to
    the project's ZYX angles with :func:`~analysis.features.gesture.matrix_to_euler`. For small
    angles this is pitch ≈ Rx, yaw ≈ −Ry, roll ≈ −Rz (OpenFace's +Ry turns the nose to the
    image's left, +Rz tilts the top of the head to the image's right).

    Failed frames. A frame counts as failed when ``success == 0`` or ``confidence <
    min_confidence``. Choice: failed frames are filled by linear interpolation of the angles
    between the neighbouring good frames (held constant before the first / after the last
    good frame), marked ``valid = False``, and counted in the notes; when more than
    ``max_failed_fraction`` of the frames failed the file is rejected (the track is then
    mostly invention). ``min_confidence = 0.8`` is a conservative cut: OpenFace's confidence
    falls well below it on occluded or profile faces. A file with several ``face_id`` values
    (FaceLandmarkVidMulti) is rejected: split it per face first.
    """

    name = "openface"
    options = {"min_confidence": 0.8, "max_failed_fraction": 0.5}
    suffixes = ()
    #: OpenFace writes timestamps with 3 decimals
    TIMESTAMP_RESOLUTION = 1e-3

    def read(self, path: Path, *, min_confidence=0.8, max_failed_fraction=0.5) -> PoseData:
        try:
            text = path.read_text(encoding="utf-8-sig")
        except (OSError, UnicodeDecodeError) as exc:
            raise PoseError(f"cannot read OpenFace csv {path}: {exc}; it must be the text csv "
                            "OpenFace's FeatureExtraction writes") from exc
        rows = list(csv.reader(io.StringIO(text)))
        rows = [r for r in rows if any(c.strip() for c in r)]
        if not rows:
            raise PoseError(f"OpenFace csv {path} is empty; run OpenFace FeatureExtraction "
                            "with -pose on the video")
        header = [h.strip() for h in rows[0]]
        need = ("timestamp", "pose_Rx", "pose_Ry", "pose_Rz")
        missing = [c for c in need if c not in header]
        if missing:
            raise PoseError(f"OpenFace csv {path} lacks column(s) {', '.join(missing)} (header "
                            f"starts {','.join(header[:6])!r}); rerun FeatureExtraction with "
                            "-pose, or use format: csv for a time,pitch,yaw,roll file")
        col = {h: i for i, h in enumerate(header)}
        try:
            table = np.array([[float(r[col[c]]) for c in need] for r in rows[1:]],
                             dtype=np.float64).reshape(-1, 4)
            succ = (np.array([float(r[col["success"]]) for r in rows[1:]])
                    if "success" in col else np.ones(len(table)))
            conf = (np.array([float(r[col["confidence"]]) for r in rows[1:]])
                    if "confidence" in col else np.ones(len(table)))
            faces = ({r[col["face_id"]].strip() for r in rows[1:]}
                     if "face_id" in col else set())
        except (ValueError, IndexError) as exc:
            raise PoseError(f"OpenFace csv {path}: a row is short or not numeric ({exc}); "
                            "the file is truncated or edited: rerun OpenFace") from None
        if len(faces) > 1:
            raise PoseError(f"OpenFace csv {path} holds {len(faces)} faces (face_id "
                            f"{', '.join(sorted(faces))}); keep the speaker's rows only "
                            "(one face per file)")
        if len(table) < 2:
            raise PoseError(f"OpenFace csv {path} has {len(table)} frame(s); at least 2 needed")
        t, rad = table[:, 0], table[:, 1:]
        ok = (succ > 0.5) & (conf >= float(min_confidence)) & np.isfinite(rad).all(axis=1)
        n_bad = int((~ok).sum())
        if n_bad > float(max_failed_fraction) * len(ok) or ok.sum() < 2:
            raise PoseError(
                f"OpenFace csv {path}: {n_bad} of {len(ok)} frames failed (success 0 or "
                f"confidence < {min_confidence:g}); more than {max_failed_fraction:.0%} is too "
                "many to interpolate: check that the speaker's face is visible and frontal, "
                "rerun OpenFace, or lower the pose option min_confidence")
        fps = _timestamps_fps(t, path, "timestamp", self.TIMESTAMP_RESOLUTION)
        C = OPENCV_TO_PROJECT
        R_of = _rx(rad[:, 0]) @ _ry(rad[:, 1]) @ _rz(rad[:, 2])
        angles = _to_euler(C @ R_of @ C)
        notes = []
        if n_bad:
            k = np.arange(len(ok))
            for j in range(3):
                angles[~ok, j] = np.interp(k[~ok], k[ok], angles[ok, j])
            notes.append(f"{path.name}: {n_bad} of {len(ok)} OpenFace frames failed (success 0 "
                         f"or confidence < {min_confidence:g}); filled by linear interpolation")
        return PoseData(angles, fps, ok, notes)


def _timestamps_fps(t: np.ndarray, path: Path, name: str, resolution: float,
                    tolerance: float = 0.25) -> float:
    """Frame rate from a time-stamp column; constant rate required (as for the pose csv)."""
    if not np.all(np.isfinite(t)):
        raise PoseError(f"pose file {path}: {name} has NaN/inf values; the file is damaged")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0)) + 1
        raise PoseError(f"pose file {path}, frame {k}: {name} {t[k]:.6f} s does not increase; "
                        "rows must be one per frame in time order")
    med = float(np.median(dt))
    if np.any(np.abs(dt - med) > tolerance * med):
        k = int(np.argmax(np.abs(dt - med) > tolerance * med))
        raise PoseError(f"pose file {path}, frames {k}-{k + 1}: period {dt[k]:.6f} s differs "
                        f"from the median {med:.6f} s by more than {tolerance:.0%}; the frame "
                        "rate must be constant (a dropped frame? re-extract from the video)")
    span = float(t[-1] - t[0])
    return _snap_fps((len(t) - 1) / span, span, resolution)


# --------------------------------------------------------------------------- BVH

@dataclass
class _BvhJoint:
    name: str
    parent: int
    channels: list[str]
    first_channel: int


def _parse_bvh(path: Path) -> tuple[list[_BvhJoint], np.ndarray, float]:
    """Joints (depth-first order), motion (n_frames, n_channels), frame rate (Hz).

    The rate is ``1 / Frame Time`` snapped to the nominal rate the printed frame time
    stands for (``0.033333`` → 30 Hz, within half a unit of its last decimal).
    """
    try:
        text = path.read_text(encoding="utf-8-sig", errors="strict")
    except (OSError, UnicodeDecodeError) as exc:
        raise PoseError(f"cannot read BVH file {path}: {exc}") from exc
    head, sep, motion = text.partition("MOTION")
    if not sep or not head.lstrip().startswith("HIERARCHY"):
        raise PoseError(f"BVH file {path} must start with HIERARCHY and contain a MOTION "
                        "section; is it a BVH file (format: bvh)?")
    tok = head.split()
    joints: list[_BvhJoint] = []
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
                joints.append(_BvhJoint(name, parent, [], n_ch))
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
                joints[stack[-1]].channels = chans
                joints[stack[-1]].first_channel = n_ch
                n_ch += k
                i += 2 + k
            else:
                raise ValueError(f"unexpected token {t!r}")
        if stack:
            raise ValueError("unbalanced braces")
    except (ValueError, IndexError) as exc:
        raise PoseError(f"BVH file {path}: the HIERARCHY does not parse ({exc}); "
                        "re-export it from the motion-capture software") from None
    joints = [j for j in joints if j.name]  # drop End Sites (no channels, never a parent used)
    m = re.search(r"Frames:\s*(\d+)\s*Frame\s+Time:\s*(\S+)", motion)
    if m is None:
        raise PoseError(f"BVH file {path}: MOTION lacks 'Frames:' and 'Frame Time:' lines")
    n_frames, ft_text = int(m.group(1)), m.group(2)
    try:
        frame_time = float(ft_text)
    except ValueError:
        frame_time = -1.0
    fps = _positive_fps(1.0 / frame_time if frame_time > 0 else ft_text, path, "1 / Frame Time")
    # the rate the printed Frame Time stands for (0.033333 s → 30 Hz)
    decimals = len(ft_text.partition(".")[2]) if "e" not in ft_text.lower() else 9
    fps = _snap_fps(fps, 1.0 / fps, 0.5 * 10.0 ** -decimals)
    try:
        values = np.array(motion[m.end():].split(), dtype=np.float64)
    except ValueError as exc:
        raise PoseError(f"BVH file {path}: MOTION data are not all numbers ({exc})") from None
    if n_ch == 0 or values.size != n_frames * n_ch:
        raise PoseError(f"BVH file {path}: MOTION has {values.size} numbers, but Frames: "
                        f"{n_frames} × {n_ch} channels = {n_frames * n_ch}; the file is "
                        "truncated or its Frames: line is wrong")
    return joints, values.reshape(n_frames, n_ch), fps


#: rotation of the character frame into the project frame, per facing direction (y up)
_FORWARD = {"+z": 0.0, "-z": 180.0, "+x": -90.0, "-x": 90.0}


class BvhFormat(PoseFormat):
    """BioVision BVH: a named head joint relative to a named root joint.

    Each joint's local rotation is the product of its rotation channels **in the order they
    are listed** (``CHANNELS 3 Zrotation Xrotation Yrotation`` → ``Rz·Rx·Ry``, degrees, right-
    handed, column vectors: BVH's usual reading), and a joint's rotation relative to an
    ancestor is the product of the local rotations below that ancestor down to the joint:
    ``R_head←root = R_c1 · R_c2 ··· R_head`` (c1 the child of ``root`` on the path). ``root``
    defaults to the hierarchy's ROOT and is then itself included (head orientation in the
    world); name a torso joint (``Spine2``, ``Chest``) to get the head relative to the torso,
    which is what the paper's camera-facing speaker measures.

    Axes. BVH offsets define the rest pose in a frame with y up (the BVH norm); ``forward``
    says where the character faces in that frame (``+z``: CMU, Mixamo, BEAT; also ``-z``,
    ``+x``, ``-x``). A character facing +z with y up has x to its left = the viewer's right:
    exactly the project's head frame, so for ``forward: +z`` the rotation is taken as is;
    otherwise it is conjugated by the rotation about y that turns ``forward`` into +z:
    ``R = M·R_bvh·Mᵀ``. The rest pose is the neutral head pose.
    """

    name = "bvh"
    options = {"joint": "Head", "root": None, "forward": "+z"}
    suffixes = (".bvh",)

    def read(self, path: Path, *, joint="Head", root=None, forward="+z") -> PoseData:
        if forward not in _FORWARD:
            raise PoseError(f"BVH {path}: pose option forward={forward!r}; use one of "
                            f"{', '.join(_FORWARD)} (the direction the character faces, y up)")
        joints, motion, fps = _parse_bvh(path)
        names = [j.name for j in joints]

        def find(name, what):
            if name not in names:
                close = [n for n in names if n.lower().endswith(str(name).lower())]
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise PoseError(f"BVH file {path} has no joint named {name!r} for pose option "
                                f"{what}{hint}; its joints are {', '.join(names)}: set "
                                f"`{what}:` in the manifest's pose entry")
            return names.index(name)

        j = find(joint, "joint")
        chain = []
        while j != -1:
            chain.append(j)
            j = joints[j].parent
        if root is not None:
            r = find(root, "root")
            if r not in chain:
                raise PoseError(f"BVH file {path}: root {root!r} is not an ancestor of joint "
                                f"{joint!r} (its ancestors: "
                                f"{', '.join(names[c] for c in chain[1:]) or 'none'}); choose "
                                "one on the path from the hierarchy root to the head")
            chain = chain[:chain.index(r)]
        R = np.broadcast_to(np.eye(3), (motion.shape[0], 3, 3)).copy()
        for jj in reversed(chain):  # root side first
            R = R @ self._local(joints[jj], motion)
        M = _ry(np.deg2rad(_FORWARD[forward]))
        R = M @ R @ M.T
        if motion.shape[0] < 2:
            raise PoseError(f"BVH file {path} has {motion.shape[0]} frame(s); at least 2 needed")
        return PoseData(_to_euler(R), fps, np.ones(motion.shape[0], bool))

    @staticmethod
    def _local(jt: _BvhJoint, motion: np.ndarray) -> np.ndarray:
        R = np.broadcast_to(np.eye(3), (motion.shape[0], 3, 3)).copy()
        for k, ch in enumerate(jt.channels):
            if ch.endswith("rotation"):
                R = R @ _AXIS_ROT[ch[0]](np.deg2rad(motion[:, jt.first_channel + k]))
        return R


# --------------------------------------------------------------------------- SMPL-X

#: The 55 SMPL-X joints in the order of ``poses`` (3 axis-angle numbers each).
SMPLX_JOINTS = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "jaw", "left_eye_smplhf", "right_eye_smplhf",
    *[f"left_{f}{k}" for f in ("index", "middle", "pinky", "ring", "thumb") for k in (1, 2, 3)],
    *[f"right_{f}{k}" for f in ("index", "middle", "pinky", "ring", "thumb") for k in (1, 2, 3)],
)


class SmplxNpzFormat(PoseFormat):
    """SMPL-X parameters in an ``.npz`` (BEAT2, AMASS-X): ``poses`` (T, 165) + ``mocap_frame_rate``.

    ``poses[t]`` holds 55 joints × 3 axis-angle numbers (radians), each joint's rotation
    relative to its parent in the kinematic tree (:data:`SMPLX_JOINTS` gives the order:
    12 = neck, 15 = head, whose parent chain is spine3 → neck → head). The head relative to the
    torso (spine3) is ``R = R_neck · R_head`` (Rodrigues of each), the default ``joints:
    [neck, head]``; give other joints by name or index, parent first (``[head]`` alone: the
    head relative to the neck). Axes: the SMPL-X body frame has y up, the body facing +z and x
    to the body's left = the viewer's right — the project's head frame, so no change of axes.
    The rate is the file's ``mocap_frame_rate`` unless the manifest gives ``fps``.
    """

    name = "smplx-npz"
    options = {"joints": ("neck", "head"), "fps": None}
    suffixes = ()

    def read(self, path: Path, *, joints=("neck", "head"), fps=None) -> PoseData:
        try:
            with np.load(path, allow_pickle=False) as z:
                files = list(z.files)
                if "poses" not in files:
                    raise PoseError(f"SMPL-X npz {path} has no 'poses' array (it has "
                                    f"{', '.join(files) or 'nothing'}); it must hold poses "
                                    "(n_frames, 165) SMPL-X axis-angle, as BEAT2 writes")
                poses = np.asarray(z["poses"], dtype=np.float64)
                rate = z["mocap_frame_rate"] if "mocap_frame_rate" in files else None
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise PoseError(f"SMPL-X npz {path} is not a readable npz ({exc}); "
                            "re-export it with numpy.savez") from exc
        if poses.ndim != 2 or poses.shape[1] != 3 * len(SMPLX_JOINTS):
            raise PoseError(f"SMPL-X npz {path}: poses has shape {poses.shape}, expected "
                            f"(n_frames, 165) = 55 SMPL-X joints × 3 axis-angle; "
                            "SMPL (72) or SMPL-H (156) files need converting to SMPL-X")
        if not np.all(np.isfinite(poses)):
            raise PoseError(f"SMPL-X npz {path}: poses contains NaN/inf; fix the export")
        if fps is not None:
            fps = _positive_fps(fps, path, "pose option fps")
        elif rate is not None:
            fps = _positive_fps(np.asarray(rate).reshape(-1)[0] if np.size(rate) else None,
                                path, "mocap_frame_rate")
        else:
            raise PoseError(f"SMPL-X npz {path} has no 'mocap_frame_rate'; give the rate with "
                            "the manifest's pose option `fps: 30`")
        idx = []
        if isinstance(joints, (str, int)):
            joints = [joints]
        for jn in joints:
            if isinstance(jn, (int, np.integer)) and 0 <= jn < len(SMPLX_JOINTS):
                idx.append(int(jn))
            elif isinstance(jn, str) and jn in SMPLX_JOINTS:
                idx.append(SMPLX_JOINTS.index(jn))
            else:
                raise PoseError(f"SMPL-X npz {path}: pose option joints has {jn!r}, not an "
                                "SMPL-X joint; use names such as neck, head, spine3 or "
                                "indices 0..54 (parent first)")
        if not idx:
            raise PoseError(f"SMPL-X npz {path}: pose option joints is empty; use [neck, head]")
        aa = poses.reshape(len(poses), len(SMPLX_JOINTS), 3)
        R = np.broadcast_to(np.eye(3), (len(poses), 3, 3)).copy()
        for j in idx:
            R = R @ _rodrigues(aa[:, j])
        if len(poses) < 2:
            raise PoseError(f"SMPL-X npz {path} has {len(poses)} frame(s); at least 2 needed")
        return PoseData(_to_euler(R), _snap_fps(fps, 1.0, 1e-6), np.ones(len(poses), bool))


# --------------------------------------------------------------------------- Deep3DFaceRecon

class Deep3dFaceMatFormat(PoseFormat):
    """Deep3DFaceRecon coefficients in a MATLAB ``.mat``: ``coeff`` (T, 257), angles at 224:227.

    The layout is identity 0:80, expression 80:144, texture 144:224, **angles 224:227
    (radians, about x, y, z)**, lighting 227:254, translation 254:257 (the StyleTalk / PIRenderer
    files); per-image Deep3DFaceRecon output with an ``angle`` (T, 3) array is read too.
    Axes: Deep3DFaceRecon rotates the BFM face (x to the viewer's right, y up, z toward the
    camera, which sits on +z looking down −z) by ``Rz(z)·Ry(y)·Rx(x)`` (its
    ``compute_rotation``, applied as ``shape @ rotᵀ``): that is the project's convention
    exactly, so pitch, yaw, roll = the three angles in degrees. Monocular model fitting, so
    the angles are relative to the camera-facing pose, not to a neutral reference frame.
    Choice: 30 fps (the StyleTalk samples' rate) unless the manifest gives ``fps``.
    """

    name = "deep3dface-mat"
    options = {"fps": 30.0}
    suffixes = ()

    def read(self, path: Path, *, fps=30.0) -> PoseData:
        import scipy.io
        fps = _positive_fps(fps, path, "pose option fps")
        try:
            mat = scipy.io.loadmat(str(path))
        except NotImplementedError:
            raise PoseError(f"Deep3DFaceRecon mat {path} is a MATLAB v7.3 (HDF5) file; "
                            "re-save it with scipy.io.savemat or MATLAB's save -v7") from None
        except (OSError, ValueError, TypeError) as exc:
            raise PoseError(f"Deep3DFaceRecon mat {path} is not a readable .mat file "
                            f"({exc})") from None
        if "coeff" in mat:
            c = np.asarray(mat["coeff"], dtype=np.float64)
            if c.ndim != 2 or c.shape[1] != 257:
                raise PoseError(f"Deep3DFaceRecon mat {path}: coeff has shape {c.shape}, "
                                "expected (n_frames, 257) (angles at columns 224:227)")
            rad = c[:, 224:227]
        elif "angle" in mat:
            rad = np.asarray(mat["angle"], dtype=np.float64)
            if rad.ndim != 2 or rad.shape[1] != 3:
                raise PoseError(f"Deep3DFaceRecon mat {path}: angle has shape {rad.shape}, "
                                "expected (n_frames, 3)")
        else:
            keys = [k for k in mat if not k.startswith("__")]
            raise PoseError(f"Deep3DFaceRecon mat {path} has neither 'coeff' (T, 257) nor "
                            f"'angle' (T, 3) (it has {', '.join(keys) or 'nothing'}); "
                            "is it a Deep3DFaceRecon output (format: deep3dface-mat)?")
        if len(rad) < 2:
            raise PoseError(f"Deep3DFaceRecon mat {path} has {len(rad)} frame(s); need >= 2")
        if not np.all(np.isfinite(rad)):
            raise PoseError(f"Deep3DFaceRecon mat {path}: angles contain NaN/inf")
        # Convert through the matrix so the output range matches matrix_to_euler's.
        R = _rz(rad[:, 2]) @ _ry(rad[:, 1]) @ _rx(rad[:, 0])
        return PoseData(_to_euler(R), fps, np.ones(len(rad), bool))


# --------------------------------------------------------------------------- stereo video

class StereoVideoFormat(PoseFormat):
    """Rectified stereo video, tracked by :func:`analysis.features.tracking.track_head` (§2.1).

    Manifest entry: ``pose: {format: stereo-video, left: L.mkv, right: R.mkv, calibration:
    cal.yaml}`` (``left`` stands for ``path``; the calibration YAML has exactly ``fx, fy, cx,
    cy, baseline``); optional ``ellipse: [cx, cy, half_w, half_h]`` (pixels of the left
    reference frame, for heads the face detector misses) and ``fps`` (default: the video's).
    Loading the manifest only probes the files (both readable, same frame count and size,
    calibration valid); :meth:`read` runs the tracker (seeded, so the same videos give the
    same angles) and marks frames it could not track as invalid in :class:`PoseData`.

    Layering: the corpus layer sits below ``features``; this reader imports the tracker
    lazily, inside :meth:`read`, so that importing :mod:`analysis.corpus` never pulls in the
    feature code (the one place where a pose format needs a higher layer's algorithm).
    """

    name = "stereo-video"
    options = {"right": None, "calibration": None, "ellipse": None, "fps": None}
    path_options = ("right", "calibration")

    @staticmethod
    def _probe_video(path: Path) -> tuple[int, tuple[int, int], float]:
        import cv2
        cap = cv2.VideoCapture(str(path))
        try:
            if not cap.isOpened() or not cap.read()[0]:
                raise PoseError(f"stereo video {path} cannot be read by OpenCV; re-encode it "
                                "(e.g. ffmpeg -i IN -c:v ffv1 OUT.mkv)")
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
            fps = float(cap.get(cv2.CAP_PROP_FPS))
        finally:
            cap.release()
        return n, size, fps

    def _check(self, path, right, calibration, fps):
        for what, v in (("right", right), ("calibration", calibration)):
            if v is None:
                raise PoseError(f"stereo-video pose {path}: the manifest's pose entry needs "
                                f"`{what}:` (the right video and the calibration YAML)")
            if not Path(v).is_file():
                raise PoseError(f"stereo-video pose: {what} file {v} does not exist; fix the "
                                "path (relative paths resolve against the manifest's folder)")
        nl, sl, fl = self._probe_video(path)
        nr, sr, _ = self._probe_video(Path(right))
        if sl != sr:
            raise PoseError(f"stereo videos {path} and {right} differ in size ({sl} vs {sr}); "
                            "a rectified pair has equal image sizes")
        if nl != nr:
            raise PoseError(f"stereo videos {path} and {right} differ in length ({nl} vs {nr} "
                            "frames); cut both to the same synchronised span")
        from analysis.features.tracking import StereoCalibration  # lazy: see class docstring
        from analysis.core.errors import FeatureError
        try:
            calib = StereoCalibration.load(calibration)
        except FeatureError as exc:
            raise PoseError(str(exc)) from None
        rate = _positive_fps(fps if fps is not None else fl, path,
                             "pose option fps" if fps is not None else "the video's frame rate")
        return nl, rate, calib

    def probe(self, path, *, right=None, calibration=None, ellipse=None, fps=None):
        n, rate, _ = self._check(path, right, calibration, fps)
        return n, rate, []

    def read(self, path, *, right=None, calibration=None, ellipse=None, fps=None) -> PoseData:
        from analysis.core.errors import FeatureError
        from analysis.features.tracking import track_head  # lazy: see class docstring
        n, rate, calib = self._check(path, right, calibration, fps)
        try:
            tr = track_head(path, right, calib, ellipse=ellipse, rng=np.random.default_rng(0))
        except FeatureError as exc:
            raise PoseError(f"stereo-video pose {path}: {exc}") from None
        return PoseData(tr.angles, rate, tr.valid, [f"{path.name}: {m}" for m in tr.notes])


# --------------------------------------------------------------------------- registry

#: Readers by ``pose.format`` name, in documentation order.
FORMATS: dict[str, PoseFormat] = {f.name: f for f in (
    CsvFormat(), OpenFaceFormat(), BvhFormat(), SmplxNpzFormat(), Deep3dFaceMatFormat(),
    StereoVideoFormat())}
#: The names ``pose.format`` may take.
POSE_FORMATS = tuple(FORMATS)
#: Every format-specific option key (the manifest accepts these beside path/format/sha256).
OPTION_KEYS = tuple(dict.fromkeys(k for f in FORMATS.values() for k in f.options))


def infer_format(path: str | os.PathLike) -> str | None:
    """The format a bare pose path implies by its suffix (``.csv`` → csv, ``.bvh`` → bvh)."""
    suffix = Path(path).suffix.lower()
    for f in FORMATS.values():
        if suffix in f.suffixes:
            return f.name
    return None


def check_options(fmt: str, options: dict[str, Any]) -> None:
    """Raise :class:`PoseError` if ``options`` has keys that format ``fmt`` does not take."""
    if fmt not in FORMATS:
        raise PoseError(f"unknown pose format {fmt!r}; supported formats: "
                        f"{', '.join(POSE_FORMATS)}")
    bad = [k for k in options if k not in FORMATS[fmt].options]
    if bad:
        allowed = ", ".join(FORMATS[fmt].options) or "none"
        raise PoseError(f"pose option(s) {', '.join(map(repr, bad))} do not apply to format "
                        f"{fmt!r}; its options are: {allowed}")


def probe_pose(path: str | os.PathLike, format: str = "csv", **options
               ) -> tuple[int, float, list[str]]:
    """``(n_frames, fps, notes)`` of a pose file, as cheaply as the format allows (the
    manifest's validation); raises :class:`PoseError` like :func:`read_pose`."""
    path = Path(path)
    check_options(format, options)
    if not path.is_file():
        raise PoseError(f"pose file {path} does not exist; check the path (relative paths "
                        "resolve against the manifest's folder)")
    reader = FORMATS[format]
    return reader.probe(path, **{**reader.options, **options})


def read_pose(path: str | os.PathLike, format: str = "csv", **options) -> PoseData:
    """Read a head-pose file of any supported format into the project's angles.

    Parameters
    ----------
    path : str or Path
    format : str
        One of :data:`POSE_FORMATS`.
    **options
        The format's options (see the module table); unknown ones are an error.

    Returns
    -------
    PoseData
        ``angles`` (n_frames, 3) degrees [pitch, yaw, roll], project convention; ``fps``;
        ``valid``; ``notes``.

    Raises
    ------
    PoseError
        Missing file, unknown format or option, or a file the reader rejects; the message
        names the file and the fix.
    """
    path = Path(path)
    check_options(format, options)
    if not path.is_file():
        raise PoseError(f"pose file {path} does not exist; check the path (relative paths "
                        "resolve against the manifest's folder)")
    reader = FORMATS[format]
    opts = {**reader.options, **options}
    data = reader.read(path, **opts)
    a = np.ascontiguousarray(data.angles, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or len(a) < 2 or not np.all(np.isfinite(a)):
        raise PoseError(f"pose file {path} ({format}) gave no usable angles "
                        f"(shape {a.shape}); the file is damaged")
    return PoseData(a, float(data.fps), np.asarray(data.valid, bool), list(data.notes))
