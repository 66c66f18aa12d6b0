"""The ``csv`` pose format: the project's own ``time,pitch,yaw,roll`` file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.corpus.formats.base import PoseData, PoseFormat
from analysis.corpus.io import check_pose_start, read_pose_csv

__all__ = ["CsvFormat"]


class CsvFormat(PoseFormat):
    """The project's own ``time,pitch,yaw,roll`` csv (:func:`analysis.corpus.io.read_pose_csv`).

    Angles are already in the project's convention; frame ``k`` must lie at ``k / fps`` on
    the audio clock (:func:`analysis.corpus.io.check_pose_start`).
    """

    name = "csv"
    suffixes = (".csv",)

    def read(self, path: Path, **options) -> PoseData:
        angles, fps, times = read_pose_csv(path)
        check_pose_start(times, fps, path)  # frame k is at k / fps on the audio clock
        return PoseData(angles, fps, np.ones(len(angles), bool))
