"""Agreement between discovered labels and planted (ground-truth) labels.

Unsupervised segmentation finds patterns in arbitrary order, so labels are compared after the
one-to-one matching of discovered to true labels that maximises agreement (Hungarian algorithm).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from analysis.core.errors import ParameterError

__all__ = ["confusion", "matched_agreement"]


def confusion(true, pred, n_true: int | None = None, n_pred: int | None = None) -> np.ndarray:
    """Counts ``C[i, j]`` of frames with true label i and predicted label j."""
    t = np.asarray(true, dtype=np.int64).ravel()
    p = np.asarray(pred, dtype=np.int64).ravel()
    if t.shape != p.shape:
        raise ParameterError(f"label streams differ in length: {t.size} true vs {p.size} predicted")
    if t.size == 0:
        raise ParameterError("label streams are empty")
    if t.min() < 0 or p.min() < 0:
        raise ParameterError("labels must be non-negative integers")
    n_true = int(t.max()) + 1 if n_true is None else n_true
    n_pred = int(p.max()) + 1 if n_pred is None else n_pred
    C = np.zeros((n_true, n_pred), dtype=np.int64)
    np.add.at(C, (t, p), 1)
    return C


def matched_agreement(true, pred, n_true: int | None = None, n_pred: int | None = None
                      ) -> tuple[float, dict[int, int]]:
    """Fraction of frames whose predicted label maps to the true one under the best matching.

    Returns
    -------
    agreement : float in [0, 1]
    mapping : dict predicted label → true label (unmatched predicted labels are absent)

    Examples
    --------
    >>> matched_agreement([0, 0, 1, 1, 2], [2, 2, 0, 0, 1])[0]
    1.0
    """
    C = confusion(true, pred, n_true, n_pred)
    rows, cols = linear_sum_assignment(-C)
    agreement = C[rows, cols].sum() / C.sum()
    return float(agreement), {int(c): int(r) for r, c in zip(rows, cols)}
