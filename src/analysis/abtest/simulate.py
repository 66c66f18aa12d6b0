"""A synthetic listener panel — ONLY to exercise the A-B analysis end to end, never a result.

Each simulated listener ``l`` has a latent preference ``δ_lc ~ N(μ_c, listener_sd²)`` per
comparison set ``c`` (oriented: < 0 favours the set's first system) and a side bias
``b_l ~ N(0, side_bias_sd²)`` (> 0 leans to B). Every answer is
``clip(round(±δ_lc + b_l + ε), −2, 2)`` with ``ε ~ N(0, noise_sd²)``, the sign ``+`` when the
sheet shows the set in its own orientation (A = first) and ``−`` when reversed; identical pairs
answer ``b_l + ε``. The panel means ``μ_c`` default to the paper's Table 2 (a planted truth the
analysis should find back up to the rounding and clipping of the scale).
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from analysis.core.errors import ParameterError
from analysis.abtest.table2 import PAPER_TABLE2
from analysis.abtest.protocol import IDENTICAL, STARTUP, Pair

__all__ = ["simulate_panel"]


def simulate_panel(answer_key: Sequence[Pair], rng: np.random.Generator, *,
                   preference: Mapping[str, float] | None = None, listener_sd: float = 0.3,
                   side_bias_sd: float = 0.2, noise_sd: float = 0.8) -> list[tuple[str, int, int]]:
    """Simulated ``(subject, pair, score)`` answers for every row of ``answer_key``.

    Parameters
    ----------
    answer_key : sequence of Pair
    rng : numpy.random.Generator
    preference : {comparison: panel mean}, optional
        Default :data:`~analysis.abtest.table2.PAPER_TABLE2` (its identical-pair entry is
        ignored: identical pairs only carry the side bias).
    listener_sd, side_bias_sd, noise_sd : float
        Spread between listeners, of the side bias, and per answer.
    """
    if not isinstance(rng, np.random.Generator):
        raise ParameterError(f"rng={rng!r}: pass numpy.random.default_rng(seed)")
    pref = dict(PAPER_TABLE2 if preference is None else preference)
    pref.pop(IDENTICAL, None)
    listeners: dict[str, tuple[dict, float]] = {}
    out = []
    for p in answer_key:
        if p.subject not in listeners:
            listeners[p.subject] = ({c: rng.normal(m, listener_sd) for c, m in pref.items()},
                                    float(rng.normal(0.0, side_bias_sd)))
        delta, bias = listeners[p.subject]
        if p.comparison == IDENTICAL:
            latent = 0.0
        elif p.comparison == STARTUP:
            latent = float(rng.normal(0.0, 1.0))
        else:
            first = p.comparison.split("-")[0]
            latent = delta.get(p.comparison, 0.0) * (1 if p.system_a == first else -1)
        score = int(np.clip(np.round(latent + bias + rng.normal(0.0, noise_sd)), -2, 2))
        out.append((p.subject, p.pair, score))
    return out
