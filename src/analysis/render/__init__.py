"""Render head motion: a procedural 3-D head, offscreen frames, previews, mp4 with speech.

Low and pure: angles in, pixels/video out; nothing numerical imports this package.

* :func:`render_frames` — ``(T, 3)`` degrees → ``(T, H, W, 3)`` uint8 (pyvista, offscreen);
  ``style="tracking"`` (mottled skin for the tracker, the default) or ``"stimulus"`` (plain
  skin, framed larger, a jaw that opens with the speech and blinks: :mod:`.face`)
* :class:`CameraSpec` — pinhole intrinsics + pose; ``project`` predicts image positions
* :func:`to_video` — H.264 mp4 with the speech muxed in, optionally two motions side by side
* :func:`preview` — key-frame strip (+ interactive 3-D view with a time slider in JupyterLab)
* :mod:`analysis.render.head` — the mesh and its landmarks in head coordinates
"""

from analysis.render.camera import CameraSpec, resolve_camera
from analysis.render.face import blinks, mouth_opening
from analysis.render.frames import STYLES, HeadRenderer, render_frames, render_stereo
from analysis.render.previews import conventions_figure, interactive_plotter, pattern_strip, preview
from analysis.render.video import audio_duration, probe_video, to_video
from analysis.render.head import (LANDMARKS, MARKER_COLOURS, build_head, head_to_world, landmarks_world)

__all__ = ["CameraSpec", "resolve_camera", "HeadRenderer", "render_frames", "render_stereo", "LANDMARKS",
           "MARKER_COLOURS", "build_head", "head_to_world", "landmarks_world", "to_video", "probe_video", "audio_duration", "preview", "interactive_plotter", "pattern_strip",
           "conventions_figure", "STYLES", "mouth_opening", "blinks"]
