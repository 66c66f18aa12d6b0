"""The ``smplx-npz`` pose format: SMPL-X parameters in an ``.npz`` (BEAT2, AMASS-X)."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from analysis.core.errors import PoseError
from analysis.core.rotations import axis_angle_to_matrix, matrix_to_euler
from analysis.corpus.formats.base import PoseData, PoseFormat
from analysis.corpus.framerate import positive_fps, snap_fps

__all__ = ["SmplxNpzFormat", "SMPLX_JOINTS"]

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
            fps = positive_fps(fps, path, "pose option fps")
        elif rate is not None:
            fps = positive_fps(np.asarray(rate).reshape(-1)[0] if np.size(rate) else None,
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
            R = R @ axis_angle_to_matrix(aa[:, j])
        if len(poses) < 2:
            raise PoseError(f"SMPL-X npz {path} has {len(poses)} frame(s); at least 2 needed")
        return PoseData(matrix_to_euler(R), snap_fps(fps, 1.0, 1e-6), np.ones(len(poses), bool))
