"""A notebook's ``manifest`` parameter, resolved: the demo speaker (built on demand) or a file."""

from __future__ import annotations

import os
from pathlib import Path

from analysis.core import config
from analysis.core.errors import ManifestError, ParameterError
from analysis.demo.build import (
    DEFAULT_DURATION_S,
    MANIFEST_NAME,
    SMOKE_DURATION_S,
    build_demo_corpus,
)
from analysis.demo.stereo import build_demo_stereo

__all__ = ["resolve_manifest"]


def resolve_manifest(spec: str | Path, *, seed: int = 0, smoke: bool = False,
                     gesture_source: str = "csv") -> Path:
    """Turn a notebook's ``manifest`` parameter into a manifest path.

    Parameters
    ----------
    spec : str or Path
        ``"demo"`` (any case): the demo speaker, built or taken from the cache. Otherwise a
        manifest file, or a folder holding ``manifest.yaml``; a relative path is looked up
        in the current directory, then in the project root; a bare name ``x`` also matches
        ``data_manifests/x.yaml``.
    seed : int
        Seed of the demo corpus (ignored for other manifests).
    smoke : bool
        Demo corpus of :data:`SMOKE_DURATION_S` instead of :data:`DEFAULT_DURATION_S` per
        recording (ignored for other manifests).
    gesture_source : {"csv", "video"}
        Where the demo speaker's head angles come from: its pose csv files (the planted
        truth), or tracked from its rendered stereo video (:func:`build_demo_stereo`, every
        posed recording; the paper's own front end, §2.1). Ignored for other manifests.

    Returns
    -------
    Path
        An existing manifest file (absolute).

    Raises
    ------
    ManifestError
        Nothing found at ``spec``.
    """
    if gesture_source not in ("csv", "video"):
        raise ParameterError(f"gesture_source={gesture_source!r}: use 'csv' (the pose files) "
                             "or 'video' (tracked from the demo's stereo video)")
    if isinstance(spec, str) and spec.strip().lower() == "demo":
        duration = SMOKE_DURATION_S if smoke else DEFAULT_DURATION_S
        if gesture_source == "video":
            return build_demo_stereo(seed, duration)
        return build_demo_corpus(seed, duration)
    if not isinstance(spec, (str, os.PathLike)) or not str(spec).strip():
        raise ManifestError(f"manifest={spec!r}: pass 'demo' for the built-in demo speaker, or "
                            "the path to a corpus manifest YAML (see data_manifests/README.md)")
    p = Path(spec).expanduser()
    candidates = [p] if p.is_absolute() else [Path.cwd() / p, config.project_root() / p]
    if not p.is_absolute() and len(p.parts) == 1 and not p.suffix:
        candidates.append(config.manifests_dir() / f"{p.name}.yaml")
    for c in candidates:
        if c.is_dir() and (c / MANIFEST_NAME).is_file():
            return (c / MANIFEST_NAME).resolve()
        if c.is_file():
            return c.resolve()
    looked = ", ".join(str(c) for c in dict.fromkeys(candidates))
    raise ManifestError(f"manifest {str(spec)!r} not found (looked at {looked}): pass 'demo' "
                        "for the built-in demo speaker, or the path to a corpus manifest YAML "
                        "(see data_manifests/README.md)")
