"""Frame-label sequences: runs of equal labels as segments.

A *segment* is a tuple ``(start, stop, label)`` with ``stop`` exclusive, so a label stream of
``n_frames`` frames is covered by segments whose lengths ``stop − start`` sum to ``n_frames``.
A label-sequence helper used by Stage I/II statistics (:mod:`analysis.models`) and by synthesis
(:mod:`analysis.synthesis.segments` re-exports :func:`runs_to_segments`); it sits below both, so
that no layer imports one above it (issue 9).
"""

from __future__ import annotations

import numpy as np

from analysis.core.errors import ParameterError

__all__ = ["runs_to_segments", "as_labels"]


def as_labels(labels) -> np.ndarray:
    """``labels`` as a 1-D int64 array; :class:`ParameterError` for other shapes or non-integers."""
    lab = np.asarray(labels)
    if lab.ndim != 1:
        raise ParameterError(f"labels must be a 1-D array of frame labels, got shape {lab.shape}")
    if lab.size and not np.issubdtype(lab.dtype, np.integer):
        if not np.all(np.isfinite(lab)) or not np.all(lab == np.round(lab)):
            raise ParameterError("labels must be integers (branch indices), got non-integer values")
        lab = lab.astype(np.int64)
    return lab.astype(np.int64, copy=False)


def runs_to_segments(labels) -> list[tuple[int, int, int]]:
    """Merge equal consecutive labels into segments.

    Parameters
    ----------
    labels : array_like of int, shape (n_frames,)
        One label per frame (e.g. the gesture branch ℓ^g_k of eq. 6).

    Returns
    -------
    list of (start, stop, label)
        In frame order, ``stop`` exclusive; empty for an empty label stream.

    Examples
    --------
    >>> runs_to_segments([2, 2, 0, 0, 0, 2])
    [(0, 2, 2), (2, 5, 0), (5, 6, 2)]
    """
    lab = as_labels(labels)
    if lab.size == 0:
        return []
    starts = np.concatenate([[0], np.flatnonzero(lab[1:] != lab[:-1]) + 1])
    stops = np.concatenate([starts[1:], [lab.size]])
    return [(int(a), int(b), int(lab[a])) for a, b in zip(starts, stops)]
