"""Helpers shared by the step-iii variant models: blocked folds, standardising, plain-data files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from analysis.core.errors import ModelError, ParameterError

STEP3_VERSION = 1


# ------------------------------------------------------------------------------- helpers


def blocked_folds(n: int, n_folds: int):
    """Contiguous-block K-fold over ``n`` frames (no shuffling: frames are autocorrelated)."""
    from sklearn.model_selection import KFold
    return KFold(n_splits=n_folds, shuffle=False)


def block_bounds(n: int, n_folds: int) -> np.ndarray:
    """Row bounds ``[0, ..., n]`` (n_folds + 1,) of the contiguous blocks of :func:`blocked_folds`:
    ``KFold(n_folds, shuffle=False)``'s test folds, the first ``n % n_folds`` one row longer."""
    if not isinstance(n_folds, (int, np.integer)) or not 2 <= n_folds <= n:
        raise ParameterError(f"n_folds={n_folds!r} must be an integer in 2..{n} (the frames)")
    sizes = np.full(n_folds, n // n_folds, dtype=np.int64)
    sizes[: n % n_folds] += 1
    return np.concatenate([[0], np.cumsum(sizes)])


def standardiser(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mean = X.mean(axis=0)
    scale = X.std(axis=0)
    scale[scale < 1e-12] = 1.0
    return mean, scale


def check_pairs(xs, ys, what: str) -> None:
    if len(xs) != len(ys) or not xs:
        raise ParameterError(f"{what}: give one prosody stream per training recording "
                             f"({len(xs)} prosody vs {len(ys)} targets)")
    for i, (x, y) in enumerate(zip(xs, ys)):
        if np.asarray(x).shape[0] != np.asarray(y).shape[0]:
            raise ParameterError(f"{what}: recording {i} has {np.asarray(x).shape[0]} prosody "
                                 f"frames but {np.asarray(y).shape[0]} gesture frames; resample "
                                 "prosody to the gesture rate (to_gesture_rate) first")


def save_npz(base: Path, kind: str, arrays: dict, meta: dict) -> None:
    base.parent.mkdir(parents=True, exist_ok=True)
    np.savez(base.with_name(base.name + ".npz"), **arrays)
    meta = {"class": kind, "version": STEP3_VERSION, **meta,
            "shapes": {k: list(np.shape(v)) for k, v in arrays.items()}}
    base.with_name(base.name + ".json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")


def load_npz(base: Path, kind: str, expect: dict) -> tuple[dict, dict]:
    jpath, npath = base.with_name(base.name + ".json"), base.with_name(base.name + ".npz")
    for p in (jpath, npath):
        if not p.is_file():
            raise ModelError(f"model file {p} is missing: rerun the step-iii training "
                             "(analysis.models.variants.train_step3, notebook 05b)")
    try:
        meta = json.loads(jpath.read_text())
    except json.JSONDecodeError as exc:
        raise ModelError(f"{jpath} is not valid JSON ({exc}): retrain the step-iii models") from exc
    if meta.get("class") != kind or meta.get("version") != STEP3_VERSION:
        raise ModelError(f"{jpath} holds {meta.get('class')!r} version {meta.get('version')!r}, "
                         f"expected {kind!r} version {STEP3_VERSION}: retrain with this version")
    try:
        with np.load(npath, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:  # zipfile.BadZipFile, ValueError, OSError ...
        raise ModelError(f"{npath} is truncated or corrupt ({type(exc).__name__}): retrain the "
                         "step-iii models of this run") from None
    for k, ndim in expect.items():
        if k not in arrays or arrays[k].ndim != ndim:
            raise ModelError(f"{npath}: array {k!r} is missing or has the wrong shape; retrain")
    if meta.get("shapes") != {k: list(v.shape) for k, v in arrays.items()}:
        raise ModelError(f"{npath} does not match the shapes recorded in {jpath}: the files are "
                         "out of step; retrain")
    return arrays, meta


