"""The interface every pose format implements: :class:`PoseFormat` and its :class:`PoseData`.

A pose format turns one kind of file (or, for stereo video, a pair of files) into head
angles ``[pitch, yaw, roll]`` in degrees, in the project's convention (``R = Rz(roll) ·
Ry(yaw) · Rx(pitch)``, :mod:`analysis.core.rotations`), and a frame rate. Each format is a
small class in its own module of :mod:`analysis.corpus.formats`; the registry
(:mod:`analysis.corpus.formats.registry`) chooses one by the manifest's ``pose.format``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

__all__ = ["PoseData", "PoseFormat"]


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


class PoseFormat:
    """One pose file format. Subclasses set :attr:`name`, :attr:`options`, and :meth:`read`.

    ``options`` maps each option key the manifest may give beside ``format`` to its default;
    :meth:`read` and :meth:`probe` receive every option (defaults filled in) as keywords.
    """

    name: ClassVar[str] = ""
    options: ClassVar[dict[str, Any]] = {}
    #: file suffixes that imply this format when a manifest gives a bare pose path
    suffixes: ClassVar[tuple[str, ...]] = ()
    #: options that name files (resolved against the manifest's folder like ``path``)
    path_options: ClassVar[tuple[str, ...]] = ()

    def read(self, path: Path, **options) -> PoseData:  # pragma: no cover - interface
        raise NotImplementedError

    def probe(self, path: Path, **options) -> tuple[int, float, list[str]]:
        """``(n_frames, fps, notes)`` for manifest validation; by default a full :meth:`read`."""
        d = self.read(path, **options)
        return len(d.angles), d.fps, list(d.notes)
