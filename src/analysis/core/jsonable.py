"""JSON for numpy values and paths, used wherever the package writes a ``.json`` file."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["to_jsonable"]


def to_jsonable(obj: Any) -> Any:
    """``default=`` hook of :func:`json.dumps`: numpy scalars and arrays, and paths.

    Raises ``TypeError`` for anything else, as :mod:`json` expects of a ``default`` hook.
    """
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to json")
