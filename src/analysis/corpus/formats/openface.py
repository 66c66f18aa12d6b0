"""The ``openface`` pose format: OpenFace 2.x ``FeatureExtraction`` csv (``pose_Rx/Ry/Rz``)."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from analysis.core.errors import PoseError
from analysis.core.rotations import axis_rotation, matrix_to_euler
from analysis.corpus.formats.base import PoseData, PoseFormat
from analysis.corpus.framerate import timestamps_fps

__all__ = ["OpenFaceFormat", "OPENCV_TO_PROJECT"]

#: diag(1, −1, −1): OpenCV camera axes (x right, y down, z forward into the scene) ↔ the
#: project's (x right, y up, z toward the camera). Its own inverse.
OPENCV_TO_PROJECT = np.diag([1.0, -1.0, -1.0])


class OpenFaceFormat(PoseFormat):
    """OpenFace 2.x ``FeatureExtraction`` / ``FaceLandmarkVid`` csv.

    Columns used (OpenFace writes ``", "`` separators; spaces are stripped): ``timestamp``
    (seconds), ``success`` (0/1), ``confidence`` (0..1), ``pose_Rx, pose_Ry, pose_Rz`` (radians).

    Axes and conversion. OpenFace reports the head rotation in the camera's OpenCV frame
    (x right, y down, z forward into the scene) as ``R_of = Rx(Rx)·Ry(Ry)·Rz(Rz)`` (its
    ``Euler2RotationMatrix``, XYZ convention, standard right-handed matrices); a frontal,
    camera-facing head is (0, 0, 0). The same rotation in the project's frame is
    ``R = C·R_of·C`` with ``C = diag(1, −1, −1)``, i.e. ``Rx(Rx)·Ry(−Ry)·Rz(−Rz)``, converted to
    the project's ZYX angles with :func:`~analysis.core.rotations.matrix_to_euler`. For small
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
        fps = timestamps_fps(t, path, "timestamp", self.TIMESTAMP_RESOLUTION)
        C = OPENCV_TO_PROJECT
        R_of = (axis_rotation("X", rad[:, 0]) @ axis_rotation("Y", rad[:, 1])
                @ axis_rotation("Z", rad[:, 2]))
        angles = matrix_to_euler(C @ R_of @ C)
        notes = []
        if n_bad:
            k = np.arange(len(ok))
            for j in range(3):
                angles[~ok, j] = np.interp(k[~ok], k[ok], angles[ok, j])
            notes.append(f"{path.name}: {n_bad} of {len(ok)} OpenFace frames failed (success 0 "
                         f"or confidence < {min_confidence:g}); filled by linear interpolation")
        return PoseData(angles, fps, ok, notes)
