"""Pose importers: the formats in which head motion is published, read into the project's angles.

Every reader returns :class:`PoseData` — degrees ``[pitch, yaw, roll]`` in the project's
convention (``R = Rz(roll)·Ry(yaw)·Rx(pitch)`` on column vectors, head frame x to the viewer's
right in the neutral front view, y up, z out of the face toward the camera; +pitch = nose down,
+yaw = nose to the viewer's right, +roll = top of the head to the viewer's left; see
:mod:`analysis.core.rotations`) and the frame rate. A manifest chooses the reader with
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

One module per format (:mod:`~analysis.corpus.formats.csv`, :mod:`~.openface`, :mod:`~.bvh`,
:mod:`~.smplx`, :mod:`~.deep3dface`, :mod:`~.stereo`), each a :class:`PoseFormat`
(:mod:`~.base`), registered by name in :mod:`~.registry`. A new format is a new module with
one :class:`PoseFormat` subclass and one :func:`register_pose_format` call. The package uses
only :mod:`analysis.core` and the rest of :mod:`analysis.corpus` (it sits at the corpus
floor, below ``features``): the stereo-video format's tracker is supplied from above with
:func:`register_stereo_tracker` (see :mod:`~.stereo`).
"""

from __future__ import annotations

from analysis.corpus.formats.base import PoseData, PoseFormat
from analysis.corpus.formats.bvh import BvhFormat
from analysis.corpus.formats.csv import CsvFormat
from analysis.corpus.formats.deep3dface import Deep3dFaceMatFormat
from analysis.corpus.formats.openface import OPENCV_TO_PROJECT, OpenFaceFormat
from analysis.corpus.formats.registry import (
    FORMATS,
    check_options,
    infer_format,
    option_keys,
    pose_formats,
    probe_pose,
    read_pose,
    register_pose_format,
)
from analysis.corpus.formats.smplx import SMPLX_JOINTS, SmplxNpzFormat
from analysis.corpus.formats.stereo import (
    StereoTracker,
    StereoVideoFormat,
    register_stereo_tracker,
    stereo_tracker,
)

__all__ = [
    "PoseData", "PoseFormat", "FORMATS", "POSE_FORMATS", "OPTION_KEYS", "read_pose", "probe_pose",
    "infer_format", "check_options", "SMPLX_JOINTS", "OPENCV_TO_PROJECT",
    "register_pose_format", "pose_formats", "option_keys",
    "register_stereo_tracker", "stereo_tracker", "StereoTracker",
    "CsvFormat", "OpenFaceFormat", "BvhFormat", "SmplxNpzFormat", "Deep3dFaceMatFormat",
    "StereoVideoFormat",
]

for _fmt in (CsvFormat(), OpenFaceFormat(), BvhFormat(), SmplxNpzFormat(), Deep3dFaceMatFormat(),
             StereoVideoFormat()):
    register_pose_format(_fmt)
del _fmt


def __getattr__(name: str):
    """``POSE_FORMATS`` (the names ``pose.format`` may take) and ``OPTION_KEYS`` (every
    format-specific option key), kept current as formats are registered."""
    if name == "POSE_FORMATS":
        return pose_formats()
    if name == "OPTION_KEYS":
        return option_keys()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
