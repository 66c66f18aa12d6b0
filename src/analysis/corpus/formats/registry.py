"""The registry of pose formats: which reader a manifest's ``pose.format`` names.

:data:`FORMATS` maps each name to one :class:`~analysis.corpus.formats.base.PoseFormat`;
:mod:`analysis.corpus.formats` registers the built-in six, in documentation order, and a new
format is one more :func:`register_pose_format` call (from its own module, or from a higher
floor that owns its algorithm). :func:`read_pose` and :func:`probe_pose` are the only ways the
rest of the package reads a pose file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from analysis.core.errors import ParameterError, PoseError
from analysis.corpus.formats.base import PoseData, PoseFormat

__all__ = ["FORMATS", "register_pose_format", "pose_formats", "option_keys", "infer_format",
           "check_options", "probe_pose", "read_pose"]

#: Readers by ``pose.format`` name, in registration (documentation) order.
FORMATS: dict[str, PoseFormat] = {}


def register_pose_format(fmt: PoseFormat, *, replace: bool = False) -> PoseFormat:
    """Make ``fmt`` readable as ``pose.format: <fmt.name>`` in manifests and :func:`read_pose`.

    Parameters
    ----------
    fmt : PoseFormat
        An instance; its :attr:`~PoseFormat.name` is the manifest's ``format`` value and its
        :attr:`~PoseFormat.options` the keys the manifest may give beside it.
    replace : bool
        Replace a format already registered under that name (default: an error).
    """
    if not isinstance(fmt, PoseFormat) or not fmt.name:
        raise ParameterError(f"register_pose_format needs a PoseFormat instance with a name, "
                             f"got {fmt!r}")
    if fmt.name in FORMATS and not replace:
        raise ParameterError(f"pose format {fmt.name!r} is already registered; pass "
                             "replace=True to replace it")
    FORMATS[fmt.name] = fmt
    return fmt


def pose_formats() -> tuple[str, ...]:
    """The names ``pose.format`` may take, in registration order."""
    return tuple(FORMATS)


def option_keys() -> tuple[str, ...]:
    """Every format-specific option key (a manifest accepts these beside path/format/sha256)."""
    return tuple(dict.fromkeys(k for f in FORMATS.values() for k in f.options))


def infer_format(path: str | os.PathLike) -> str | None:
    """The format a bare pose path implies by its suffix (``.csv`` → csv, ``.bvh`` → bvh)."""
    suffix = Path(path).suffix.lower()
    for f in FORMATS.values():
        if suffix in f.suffixes:
            return f.name
    return None


def check_options(fmt: str, options: dict[str, Any]) -> None:
    """Raise :class:`PoseError` if ``options`` has keys that format ``fmt`` does not take."""
    if fmt not in FORMATS:
        raise PoseError(f"unknown pose format {fmt!r}; supported formats: "
                        f"{', '.join(FORMATS)}")
    bad = [k for k in options if k not in FORMATS[fmt].options]
    if bad:
        allowed = ", ".join(FORMATS[fmt].options) or "none"
        raise PoseError(f"pose option(s) {', '.join(map(repr, bad))} do not apply to format "
                        f"{fmt!r}; its options are: {allowed}")


def probe_pose(path: str | os.PathLike, format: str = "csv", **options
               ) -> tuple[int, float, list[str]]:
    """``(n_frames, fps, notes)`` of a pose file, as cheaply as the format allows (the
    manifest's validation); raises :class:`PoseError` like :func:`read_pose`."""
    path = Path(path)
    check_options(format, options)
    if not path.is_file():
        raise PoseError(f"pose file {path} does not exist; check the path (relative paths "
                        "resolve against the manifest's folder)")
    reader = FORMATS[format]
    return reader.probe(path, **{**reader.options, **options})


def read_pose(path: str | os.PathLike, format: str = "csv", **options) -> PoseData:
    """Read a head-pose file of any supported format into the project's angles.

    Parameters
    ----------
    path : str or Path
    format : str
        One of :func:`pose_formats` (the registered names).
    **options
        The format's options (see :mod:`analysis.corpus.formats`); unknown ones are an error.

    Returns
    -------
    PoseData
        ``angles`` (n_frames, 3) degrees [pitch, yaw, roll], project convention; ``fps``;
        ``valid``; ``notes``.

    Raises
    ------
    PoseError
        Missing file, unknown format or option, or a file the reader rejects; the message
        names the file and the fix.
    """
    path = Path(path)
    check_options(format, options)
    if not path.is_file():
        raise PoseError(f"pose file {path} does not exist; check the path (relative paths "
                        "resolve against the manifest's folder)")
    reader = FORMATS[format]
    opts = {**reader.options, **options}
    data = reader.read(path, **opts)
    a = np.ascontiguousarray(data.angles, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or len(a) < 2 or not np.all(np.isfinite(a)):
        raise PoseError(f"pose file {path} ({format}) gave no usable angles "
                        f"(shape {a.shape}); the file is damaged")
    return PoseData(a, float(data.fps), np.asarray(data.valid, bool), list(data.notes))
