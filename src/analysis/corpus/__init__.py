"""Corpora: YAML manifests of one speaker's recordings and their loaders.

The demo speaker, built above this layer, is :mod:`analysis.demo`.

Public names (imported lazily so that each submodule stays independent):

- :func:`load_manifest`, :class:`Corpus`, :class:`Recording` — :mod:`analysis.corpus.manifest`
- :func:`read_wav`, :func:`read_pose_csv`, :func:`write_pose_csv` — :mod:`analysis.corpus.io`
- :func:`read_pose`, :data:`POSE_FORMATS` — :mod:`analysis.corpus.formats` (pose importers)
- :func:`first_minutes` (the ``train_minutes`` parameter) — :mod:`analysis.corpus.excerpt`
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "load_manifest": "manifest", "Corpus": "manifest", "Recording": "manifest",
    "read_wav": "io", "read_pose_csv": "io", "write_pose_csv": "io",
    "read_pose": "formats", "POSE_FORMATS": "formats",
    "first_minutes": "excerpt",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        module = importlib.import_module(f"{__name__}.{_EXPORTS[name]}")
        return getattr(module, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
