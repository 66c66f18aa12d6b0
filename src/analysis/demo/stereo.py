"""Rendered stereo video of the demo speaker (issue 13): the paper's own front end, known truth.

The demo's true head angles (its pose csv files) are rendered by :mod:`analysis.render` from
a rectified camera pair and written as lossless video with a ``stereo-video`` manifest, so
the §2.1 tracker can be scored against the planted truth. Importing this module imports
:mod:`analysis.features.stereo_format`, which gives the corpus's ``stereo-video`` pose format
its tracker: every manifest this module writes can then be read.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import yaml

import analysis.features.stereo_format  # noqa: F401  (registers the stereo-video tracker)
from analysis.core.errors import ManifestError, ParameterError
from analysis.corpus.io import read_pose_csv
from analysis.demo.build import (
    DEFAULT_DURATION_S,
    MANIFEST_NAME,
    build_demo_corpus,
    publish_folder,
)
from analysis.render import CameraSpec, render_frames

__all__ = ["STEREO_BASELINE_M", "STEREO_SIZE", "STEREO_DIR", "stereo_cameras", "write_video",
           "build_demo_stereo"]

#: Baseline of the demo's rectified stereo pair (m). Choice: 0.08 m, a desktop stereo rig's
#: spacing; with the render's front camera (1 m, fx = 2.9·H) it gives ≈ 1.9·H·0.08 px ≈ 110 px
#: of disparity at 640×480, well inside the SGBM search range.
STEREO_BASELINE_M = 0.08
#: Image size of the demo stereo video (pixels), the issue's benchmark size.
STEREO_SIZE = (640, 480)
#: Folder name of the stereo corpus inside a demo corpus folder.
STEREO_DIR = "stereo"


def stereo_cameras(size=STEREO_SIZE, baseline: float = STEREO_BASELINE_M):
    """The demo's rectified pair ``(left, right)``: the render's front camera and one
    ``baseline`` m to its right (:meth:`analysis.render.CameraSpec.stereo_pair`)."""
    return CameraSpec.front(tuple(size)).stereo_pair(baseline)


def write_video(path: Path, frames: np.ndarray, fps: float) -> None:
    """Lossless FFV1 in Matroska (OpenCV's FFmpeg backend): the frames are ground truth for
    the tracker, so compression artefacts must not be mixed into its error."""
    h, w = frames.shape[1:3]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), float(fps), (w, h))
    if not vw.isOpened():
        raise ManifestError(f"cannot write {path}: OpenCV has no FFV1 encoder here; install "
                            "opencv with FFmpeg support")
    for f in frames:
        vw.write(np.ascontiguousarray(f[:, :, ::-1]))
    vw.release()


def build_demo_stereo(seed: int = 0, duration_s: float = DEFAULT_DURATION_S, *,
                      recordings=None, size=STEREO_SIZE,
                      baseline: float = STEREO_BASELINE_M) -> Path:
    """Render the demo speaker's true head angles as rectified stereo video; return a manifest.

    The demo corpus (:func:`build_demo_corpus`) is built or found first; then each chosen
    recording's ``pose/<id>.csv`` angles are rendered by :func:`analysis.render.render_frames`
    from :func:`stereo_cameras` into ``<corpus>/stereo/<W>x<H>-b<baseline>/`` as
    ``<id>_left.mkv``, ``<id>_right.mkv`` (FFV1, lossless, 30 fps), with ``calibration.yaml``
    (``fx, fy, cx, cy, baseline`` of the pair) and a ``manifest.yaml`` that is the demo
    manifest with those recordings' pose given as ``{format: stereo-video, left, right,
    calibration}`` (other recordings keep their csv pose). Cached like the corpus: a complete
    folder is reused; a new one is written to a temporary sibling and renamed into place.

    Parameters
    ----------
    seed, duration_s
        As for :func:`build_demo_corpus`.
    recordings : list of str, optional
        Recording ids to render; default every recording with a pose (train and test).
        Rendering is slow (see ``bench/``), so tests render one.
    size : (width, height)
    baseline : float, metres

    Returns
    -------
    Path
        The stereo manifest. Its recordings' true angles stay in the corpus's csv files.
    """
    corpus_manifest = build_demo_corpus(seed, duration_s)
    corpus_root = corpus_manifest.parent
    doc = yaml.safe_load(corpus_manifest.read_text(encoding="utf-8"))
    posed = [r["id"] for r in doc["recordings"] if "pose" in r]
    chosen = posed if recordings is None else list(recordings)
    unknown = [r for r in chosen if r not in posed]
    if unknown or not chosen:
        raise ParameterError(f"recordings={recordings!r}: choose among the posed demo "
                             f"recordings {', '.join(posed)}")
    w, h = (int(v) for v in size)
    name = f"{w}x{h}-b{baseline:g}-" + "-".join(sorted(chosen))
    root = corpus_root / STEREO_DIR / name
    if (root / MANIFEST_NAME).is_file():
        return root / MANIFEST_NAME

    def write(tmp: Path) -> None:
        left_cam, right_cam = stereo_cameras((w, h), baseline)
        calib = {"fx": left_cam.fx, "fy": left_cam.fy, "cx": left_cam.cx, "cy": left_cam.cy,
                 "baseline": float(baseline)}
        (tmp / "calibration.yaml").write_text(yaml.safe_dump(calib, sort_keys=False))
        recs = []
        for r in doc["recordings"]:
            r = {k: (dict(v, path=f"../../{v['path']}") if isinstance(v, dict) else v)
                 for k, v in r.items()}
            if r["id"] in chosen:
                angles, fps, _ = read_pose_csv(corpus_root / "pose" / f"{r['id']}.csv")
                for side, cam in (("left", left_cam), ("right", right_cam)):
                    frames = render_frames(angles, camera=cam, fps=fps, seed=seed)
                    write_video(tmp / f"{r['id']}_{side}.mkv", frames, fps)
                r["pose"] = {"format": "stereo-video", "left": f"{r['id']}_left.mkv",
                             "right": f"{r['id']}_right.mkv", "calibration": "calibration.yaml"}
            recs.append(r)
        out = dict(doc, name=doc["name"] + "-stereo",
                   description=doc["description"] + f" Stereo video of {', '.join(chosen)} "
                   f"rendered by analysis.render ({w}x{h}, baseline {baseline:g} m); the true "
                   "angles are the corpus's pose csv files.",
                   recordings=recs)
        (tmp / MANIFEST_NAME).write_text(yaml.safe_dump(out, sort_keys=False, width=100),
                                         encoding="utf-8")

    publish_folder(root, write, lambda r: (r / MANIFEST_NAME).is_file())
    return root / MANIFEST_NAME
