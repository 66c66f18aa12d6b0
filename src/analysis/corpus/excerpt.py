"""The first N minutes of a corpus's training split (the ``train_minutes`` run parameter).

A learning curve asks how much training speech the method needs; rather than a new manifest per
size, a run takes ``train_minutes`` and trains on the first N minutes of the training split::

    corpus = first_minutes(load_manifest(path), train_minutes)   # 0: the whole split

Choices (the paper trains on its whole 21 minutes and is silent on subsets):

* **Order.** Training recordings are taken in manifest order, each from its start: N minutes
  are the first recordings in full, then the start of the next one. Continuous stretches, not a
  random sample of frames, because the HMMs are trained on sequences.
* **Grid.** The cut falls on the video frame grid: a recording of ``n`` pose frames at ``fps``
  keeps ``k = min(n, round(s · fps))`` frames, where ``s`` is the time still wanted, and
  ``s -= k / fps``. With one frame rate the excerpt holds exactly ``round(60 · N · fps)`` frames.
  A recording left with no frame is dropped from the training split.
* **Other streams of a cut recording** end at the same instant ``k / fps``: a stream at rate
  ``r`` keeps ``round(k / fps · r)`` frames (prosody features at 100 Hz: ``round(k · 100 / fps)``;
  audio: ``round(k · 16000 / fps)`` samples); see :meth:`RecordingExcerpt.crop`.
* **Too much asked.** ``train_minutes`` above the split's length (beyond half a frame) is an
  error, not a silent "all of it": a learning-curve point labelled 30 min must not be 21.
* ``test`` and ``synth`` recordings are never cut.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from analysis.corpus.manifest import Corpus, Recording
from analysis.core.errors import ParameterError

__all__ = ["RecordingExcerpt", "first_minutes", "crop_stream", "train_seconds"]


@dataclass(eq=False)
class RecordingExcerpt(Recording):
    """A training recording cut to its first :attr:`keep_frames` pose frames.

    Every loader returns the cut streams; :attr:`pose_n_frames` is the kept count and
    :attr:`duration` the kept time ``keep_frames / pose_fps``.
    """

    keep_frames: int = 0
    full_n_frames: int = 0

    @property
    def duration(self) -> float:
        return self.keep_frames / self.pose_fps

    def crop(self, array, rate: float) -> np.ndarray:
        """The first ``round(duration · rate)`` rows of a stream at ``rate`` Hz (all if shorter)."""
        n = int(round(self.duration * float(rate)))
        return np.asarray(array)[:n]

    def load_audio(self):
        audio, sr = super().load_audio()
        return self.crop(audio, sr), sr

    def load_pose(self):
        angles, fps = super().load_pose()
        return angles[: self.keep_frames], fps

    def load_labels(self):
        labels = super().load_labels()
        if labels is None:
            return None
        out = {}
        for key, value in labels.items():
            if key == "segments":  # [start, stop, id] rows in frames: keep those that start, clip stop
                v = np.asarray(value)
                v = v[v[:, 0] < self.keep_frames].copy() if v.size else v
                if v.size:
                    v[:, 1] = np.minimum(v[:, 1], self.keep_frames)
                out[key] = v
            elif np.ndim(value) >= 1 and len(value) == self.full_n_frames:
                out[key] = value[: self.keep_frames]  # frame labels at the pose rate
            elif np.ndim(value) >= 1 and len(value) == int(round(self.full_n_frames / self.pose_fps * 100)):
                out[key] = self.crop(value, 100.0)  # 100 Hz tracks (the demo's f0_hz)
            else:
                out[key] = value
        return out


def crop_stream(rec: Recording, array, rate: float) -> np.ndarray:
    """``array`` (a stream of ``rec`` at ``rate`` Hz) cut like ``rec``; unchanged for whole recordings."""
    if isinstance(rec, RecordingExcerpt):
        return rec.crop(array, rate)
    return np.asarray(array)


def train_seconds(corpus: Corpus) -> dict[str, float]:
    """Seconds of each training recording that training uses, ``{id: s}`` (pose time)."""
    return {r.id: float(r.pose_n_frames / r.pose_fps) for r in corpus.train}


def first_minutes(corpus: Corpus, minutes: float | None, *,
                  parameter: str = "train_minutes") -> Corpus:
    """``corpus`` with its training split cut to the first ``minutes`` minutes.

    Parameters
    ----------
    corpus : Corpus
    minutes : float or None
        Minutes of training speech; ``0`` or ``None`` keeps the whole split (``corpus`` itself is
        returned). Recordings kept whole stay :class:`Recording`; the one cut is a
        :class:`RecordingExcerpt`.
    parameter : str
        Name used in error messages (the notebooks' parameter).

    Returns
    -------
    Corpus
        A copy with the training split cut (recordings past the cut dropped); test and synth
        recordings as they were, manifest order kept.

    Raises
    ------
    ParameterError
        ``minutes`` negative, not finite, or more than the training split holds.

    Examples
    --------
    Three 10 s training recordings at 30 fps, ``minutes=0.25`` (15 s): story1 whole (300 frames),
    story2's first 150 frames, story3 dropped.
    """
    if minutes is None or (isinstance(minutes, (int, float)) and minutes == 0):
        return corpus
    if isinstance(minutes, bool) or not isinstance(minutes, (int, float)) or not math.isfinite(minutes) \
            or minutes < 0:
        raise ParameterError(f"{parameter}={minutes!r}: give a positive number of minutes "
                             "(0 trains on the whole training split)")
    train = corpus.train
    if not train:
        raise ParameterError(f"{parameter}={minutes:g}: {corpus.path} has no training recordings")
    total_s = sum(r.pose_n_frames / r.pose_fps for r in train)
    half_frame = 0.5 / max(r.pose_fps for r in train)
    wanted = 60.0 * float(minutes)
    if wanted > total_s + half_frame:
        raise ParameterError(
            f"{parameter}={minutes:g} exceeds the training split of {corpus.path}: it holds "
            f"{total_s / 60:.3f} min ({len(train)} recordings: "
            f"{', '.join(f'{r.id} {r.pose_n_frames / r.pose_fps:.1f} s' for r in train)}); "
            f"pass at most {math.floor(total_s / 60 * 1000) / 1000:g}, or 0 for all of it")
    left = wanted
    cut: dict[str, RecordingExcerpt | None] = {}
    for r in train:
        k = min(r.pose_n_frames, int(round(left * r.pose_fps))) if left > 0 else 0
        left -= k / r.pose_fps
        if k == 0:
            cut[r.id] = None
            continue
        if k == r.pose_n_frames:
            continue  # kept whole: the recording as it was
        fields = {f.name: getattr(r, f.name) for f in dataclasses.fields(Recording)}
        fields.update(pose_n_frames=k, notes=list(r.notes))
        cut[r.id] = RecordingExcerpt(**fields, keep_frames=k, full_n_frames=r.pose_n_frames)
    recordings = [cut.get(r.id, r) if r.split == "train" else r for r in corpus.recordings]
    return dataclasses.replace(corpus, recordings=[r for r in recordings if r is not None])
