"""Gives the corpus's ``stereo-video`` pose format the §2.1 tracker (registration from above).

The corpus layer (:mod:`analysis.corpus.formats.stereo`) knows a stereo-video manifest entry
— its keys, the file and video checks — but sits below ``features`` and never imports it.
Importing this module registers :meth:`StereoCalibration.load
<analysis.features.tracking.StereoCalibration.load>` and
:func:`~analysis.features.tracking.track_head` with
:func:`analysis.corpus.formats.register_stereo_tracker`, after which
``read_pose(left, "stereo-video", right=..., calibration=...)`` and a manifest's
``format: stereo-video`` entry yield tracked angles. :mod:`analysis.demo` imports it (so the
pipeline, the sweep and the notebooks that use the demo have it); code that loads a
stereo-video manifest without :mod:`analysis.demo` imports it itself.
"""

from __future__ import annotations

from analysis.corpus.formats import StereoTracker, register_stereo_tracker
from analysis.features.tracking import StereoCalibration, track_head

__all__ = ["STEREO_TRACKER"]

#: The registered tracker (calibration loader and :func:`track_head`).
STEREO_TRACKER: StereoTracker = register_stereo_tracker(StereoCalibration.load, track_head)
