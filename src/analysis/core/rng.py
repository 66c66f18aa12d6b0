"""Random generators: every random function takes ``rng`` (or ``random_state`` / ``seed``)."""

from __future__ import annotations

import numpy as np

from analysis.core.errors import ParameterError

__all__ = ["as_rng"]


def as_rng(seed, *, name: str = "rng", error: type[Exception] = ParameterError) -> np.random.Generator:
    """A :class:`numpy.random.Generator` from ``seed``; never numpy's global state.

    Parameters
    ----------
    seed : None, int, numpy.random.SeedSequence, numpy.random.BitGenerator or Generator
        A Generator is returned as it is (so a caller's stream continues); anything else
        seeds a new one with :func:`numpy.random.default_rng` (``None``: fresh OS entropy).
    name : str
        The parameter's name, for the error message.
    error : exception class
        Raised for any other type (the caller's error family, e.g. ``ModelError``).
    """
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None or isinstance(seed, (int, np.integer, np.random.SeedSequence,
                                         np.random.BitGenerator)) and not isinstance(seed, bool):
        return np.random.default_rng(seed)
    raise error(f"{name} must be None, an int or a numpy Generator, got {type(seed).__name__}")
