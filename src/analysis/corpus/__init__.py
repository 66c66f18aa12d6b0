"""Corpora: YAML manifests of one speaker's recordings, their files and the pose formats.

The corpus floor sits just above :mod:`analysis.core` and below everything that computes:
it reads files, checks them, and hands on audio and head angles in the project's units. The
demo speaker, built above this floor, is :mod:`analysis.demo`.

- :func:`load_manifest`, :class:`Corpus`, :class:`Recording` — :mod:`analysis.corpus.manifest`
- :func:`read_wav`, :func:`read_pose_csv`, :func:`write_pose_csv` — :mod:`analysis.corpus.io`
- :func:`read_pose`, :data:`POSE_FORMATS`, :func:`register_pose_format` —
  :mod:`analysis.corpus.formats` (pose importers, one module per format)
- :func:`read_bvh`, :func:`write_bvh`, :func:`parse_bvh` — :mod:`analysis.corpus.bvh`
- :func:`first_minutes` (the ``train_minutes`` parameter) — :mod:`analysis.corpus.excerpt`
"""

from __future__ import annotations

from analysis.corpus.bvh import parse_bvh, read_bvh, write_bvh
from analysis.corpus.excerpt import first_minutes
from analysis.corpus.formats import pose_formats, read_pose, register_pose_format
from analysis.corpus.io import read_pose_csv, read_wav, write_pose_csv
from analysis.corpus.manifest import Corpus, Recording, load_manifest

__all__ = [
    "Corpus", "POSE_FORMATS", "Recording", "first_minutes", "load_manifest", "parse_bvh",
    "read_bvh", "read_pose", "read_pose_csv", "read_wav", "register_pose_format", "write_bvh",
    "write_pose_csv",
]


def __getattr__(name: str):
    """``POSE_FORMATS``: the registered pose format names, current (see
    :mod:`analysis.corpus.formats`)."""
    if name == "POSE_FORMATS":
        return pose_formats()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
