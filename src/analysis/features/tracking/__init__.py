"""Head-pose tracking from rectified stereo video (§2.1): the paper's own front end for f^g.

The paper's steps, one module each:

1. an ellipse around the head in the reference frame k_r (:func:`detect_head_ellipse`, OpenCV's
   Haar face detector, or given) — :mod:`~analysis.features.tracking.detect`;
2. per frame k, 2-D optical flow of good features inside the ellipse **with respect to the
   reference frame** (pyramidal Lucas–Kanade, frame to frame from k_r, checked
   forward–backward) — :mod:`~analysis.features.tracking.flow`;
3. disparity by Lucas–Kanade between the rectified left and right images (a sparse stereo
   match along the epipolar row) and triangulation (:func:`triangulate`) —
   :mod:`~analysis.features.tracking.flow`, :mod:`~analysis.features.tracking.calibration`;
4. the rigid rotation + translation carrying the reference points to frame k
   (:func:`kabsch` inside :func:`ransac_rigid`, then a Gauss–Newton refinement of the
   reprojection error in both images) — :mod:`~analysis.features.tracking.rigid`;
5. Euler angles (project convention, :mod:`analysis.core.rotations`) of that rotation —
   relative to the reference frame by construction;
6. Kalman post-smoothing (:func:`kalman_smooth`), and f^g with first differences —
   :mod:`~analysis.features.tracking.kalman`.

:func:`track_head` (:mod:`~analysis.features.tracking.track`) runs them on two videos;
:func:`tracking_accuracy` (:mod:`~analysis.features.tracking.accuracy`) scores the result
against known angles; :mod:`~analysis.features.tracking.video` reads the frames.

Coordinates: :mod:`~analysis.features.tracking.calibration` (left camera, OpenCV axes;
:data:`CV_TO_PROJECT` carries a rotation into the project's axes).

Choices (where the paper is silent) are written on each function; the main ones: sparse
features (Shi–Tomasi, up to 300) rather than dense flow, reprojection-error inlier test
(2 px) for RANSAC, constant-velocity Kalman model smoothed with Rauch–Tung–Striebel
(post-processing is offline, so a smoother, not a lagging causal filter), frames with fewer
than ``min_inliers`` RANSAC inliers invalid and bridged by the smoother, no reference
re-selection.
"""

from __future__ import annotations

from analysis.features.tracking.accuracy import tracking_accuracy
from analysis.features.tracking.calibration import (CV_TO_PROJECT, StereoCalibration, project,
                                                    triangulate)
from analysis.features.tracking.detect import HAAR_CASCADES, detect_head_ellipse
from analysis.features.tracking.flow import FLOW_WINDOW, STEREO_WINDOW
from analysis.features.tracking.kalman import kalman_smooth
from analysis.features.tracking.rigid import RANSAC_CHUNK, RigidFit, kabsch, ransac_rigid
from analysis.features.tracking.track import HeadPoseTrack, track_head

__all__ = [
    "StereoCalibration", "HeadPoseTrack", "track_head", "detect_head_ellipse", "triangulate",
    "project", "kabsch", "ransac_rigid", "kalman_smooth", "CV_TO_PROJECT", "tracking_accuracy",
    "RigidFit", "RANSAC_CHUNK", "HAAR_CASCADES", "FLOW_WINDOW", "STEREO_WINDOW",
]
