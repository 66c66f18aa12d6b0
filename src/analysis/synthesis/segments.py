"""Label runs ↔ segments (§4 step iv: merge equal consecutive gesture labels into segments).

A *segment* is a tuple ``(start, stop, label)`` with ``stop`` exclusive, so a label stream of
``n_frames`` frames is covered by segments whose lengths ``stop − start`` sum to ``n_frames``.
"""

from __future__ import annotations

import heapq

import numpy as np

from analysis.core.errors import ParameterError
from analysis.core.labels import as_labels as _as_labels
from analysis.core.labels import runs_to_segments  # re-export: the helper lives below synthesis (issue 9)

__all__ = ["runs_to_segments", "segments_to_labels", "merge_short_runs"]


def segments_to_labels(segments, n_frames: int) -> np.ndarray:
    """Inverse of :func:`runs_to_segments`.

    Parameters
    ----------
    segments : sequence of (start, stop, label)
        Must tile ``[0, n_frames)`` exactly: sorted, contiguous, non-empty, no overlap.
    n_frames : int

    Returns
    -------
    ndarray of int64, shape (n_frames,)
    """
    seg = np.asarray(list(segments), dtype=np.int64).reshape(-1, 3)
    if n_frames < 0:
        raise ParameterError(f"n_frames={n_frames} must be >= 0")
    if seg.shape[0] == 0:
        if n_frames:
            raise ParameterError(f"no segments given for n_frames={n_frames}")
        return np.zeros(0, dtype=np.int64)
    starts, stops = seg[:, 0], seg[:, 1]
    if starts[0] != 0 or stops[-1] != n_frames or np.any(starts[1:] != stops[:-1]):
        raise ParameterError(
            f"segments must tile [0, {n_frames}) contiguously (start of each = stop of the "
            f"previous); got starts {starts[:5].tolist()}…, last stop {int(stops[-1])}"
        )
    if np.any(stops <= starts):
        i = int(np.flatnonzero(stops <= starts)[0])
        raise ParameterError(f"segment {i} ({int(starts[i])}, {int(stops[i])}) is empty")
    return np.repeat(seg[:, 2], stops - starts)


def merge_short_runs(labels, min_len: int) -> np.ndarray:
    """Absorb runs shorter than ``min_len`` frames into a neighbouring run.

    Used before step iv so that every segment is long enough for its gesture branch
    (a left-to-right branch of N states needs at least N frames).

    Rule (the paper is silent): repeatedly take the shortest run still shorter than ``min_len``
    (the earliest one on ties) and relabel it with the label of its **longer** neighbour (the
    left one on ties); neighbours that end up with equal labels are joined. A stream shorter
    than ``min_len`` in total ends as one run. Cost O(R log R) in the number of runs R.

    Parameters
    ----------
    labels : array_like of int, shape (n_frames,)
    min_len : int, >= 1

    Returns
    -------
    ndarray of int64, shape (n_frames,)
        Every run has length >= ``min_len`` unless the whole stream is shorter.
    """
    lab = _as_labels(labels)
    if not isinstance(min_len, (int, np.integer)) or min_len < 1:
        raise ParameterError(f"min_len={min_len!r} must be a positive integer (frames)")
    segs = runs_to_segments(lab)
    if len(segs) <= 1 or min_len == 1:
        return lab.copy()
    n = len(segs)
    start = [s[0] for s in segs]
    length = [s[1] - s[0] for s in segs]
    label = [s[2] for s in segs]
    prev = list(range(-1, n - 1))
    nxt = list(range(1, n + 1))
    nxt[-1] = -1
    alive = [True] * n
    heap = [(length[i], start[i], i) for i in range(n) if length[i] < min_len]
    heapq.heapify(heap)

    def join(a: int, b: int) -> None:
        """Run b (right of a) joins run a."""
        length[a] += length[b]
        alive[b] = False
        nxt[a] = nxt[b]
        if nxt[b] != -1:
            prev[nxt[b]] = a

    while heap:
        ln, st, i = heapq.heappop(heap)
        if not alive[i] or length[i] != ln or start[i] != st or ln >= min_len:
            continue  # stale entry
        p, q = prev[i], nxt[i]
        if p == -1 and q == -1:
            break  # the whole stream is one short run
        if q == -1 or (p != -1 and length[p] >= length[q]):
            target = p
        else:
            target = q
        label[i] = label[target]
        # join with every neighbour now carrying the same label, keeping the leftmost index
        left = prev[i] if prev[i] != -1 and label[prev[i]] == label[i] else i
        if left != i:
            join(left, i)
        right = nxt[left]
        if right != -1 and label[right] == label[left]:
            join(left, right)
        if length[left] < min_len:
            heapq.heappush(heap, (length[left], start[left], left))
    idx = [i for i in range(n) if alive[i]]
    return np.repeat(np.asarray([label[i] for i in idx], dtype=np.int64),
                     np.asarray([length[i] for i in idx], dtype=np.int64))
