"""Frame-label sequences: runs of equal labels as segments, and the information between streams.

A *segment* is a tuple ``(start, stop, label)`` with ``stop`` exclusive, so a label stream of
``n_frames`` frames is covered by segments whose lengths ``stop − start`` sum to ``n_frames``.
A label-sequence helper used by Stage I/II statistics (:mod:`analysis.models`) and by synthesis
(:mod:`analysis.synthesis.segments` re-exports :func:`runs_to_segments`); it sits below both, so
that no layer imports one above it (issue 9).
"""

from __future__ import annotations

import numpy as np
from scipy.special import xlogy

from analysis.core.errors import ParameterError

__all__ = ["runs_to_segments", "as_labels", "label_stream", "entropy", "mutual_information",
           "mutual_information_from_counts"]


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
    # Python ints from .tolist(), zipped in C: 4.5× sooner than a comprehension over numpy
    # scalars (2.9 → 0.65 ms on 50 400 frames of 8-frame runs), called per synthesis
    return list(zip(starts.tolist(), stops.tolist(), lab[starts].tolist()))


def label_stream(x, name: str = "labels") -> np.ndarray:
    """``x`` as a non-empty 1-D int64 stream of labels 0..K−1; :class:`ParameterError` otherwise."""
    a = np.asarray(x)
    if a.ndim != 1 or a.size == 0:
        raise ParameterError(f"{name} must be a non-empty 1-D label stream, got shape {a.shape}")
    if not np.issubdtype(a.dtype, np.integer):
        if not np.all(np.isfinite(a)) or not np.all(a == np.round(a)):
            raise ParameterError(f"{name} must hold integer labels")
        a = a.astype(np.int64)
    if a.min() < 0:
        raise ParameterError(f"{name} has negative labels; labels are 0..K-1")
    return a.astype(np.int64)


def mutual_information_from_counts(counts) -> np.ndarray:
    """Plug-in MI (nats) of joint count tables ``counts[..., i, j]``:
    ``(Σ c log c − Σ c_i· log c_i· − Σ c_·j log c_·j) / n + log n`` (clipped at 0)."""
    c = np.asarray(counts, dtype=np.float64)
    n = c.sum(axis=(-2, -1))
    h = (xlogy(c, c).sum(axis=(-2, -1)) - xlogy(ci := c.sum(axis=-1), ci).sum(axis=-1)
         - xlogy(cj := c.sum(axis=-2), cj).sum(axis=-1))
    return np.maximum(h / n + np.log(n), 0.0)


def entropy(labels) -> float:
    """Plug-in entropy H(ℓ) in nats of a label stream."""
    a = label_stream(labels, "labels")
    p = np.bincount(a) / a.size
    p = p[p > 0]
    return float(-(p * np.log(p)).sum())


def mutual_information(a, b, n_a: int | None = None, n_b: int | None = None) -> float:
    """Plug-in mutual information I(a; b) in nats of two equally long label streams.

    ``n_a``, ``n_b``: the label alphabets' sizes (default: the largest label seen + 1); labels
    that never occur add nothing, so they change only the table's shape.

    >>> x = np.array([0, 1, 0, 1])
    >>> round(mutual_information(x, x), 6) == round(np.log(2), 6)
    True
    """
    a, b = label_stream(a, "a"), label_stream(b, "b")
    if a.size != b.size:
        raise ParameterError(f"label streams have {a.size} and {b.size} frames; bring both to "
                             "the gesture rate and the same length")
    c = np.zeros((max(a.max() + 1, n_a or 0), max(b.max() + 1, n_b or 0)))
    np.add.at(c, (a, b), 1)
    return float(mutual_information_from_counts(c))
