"""Hidden Markov models of §3: Stage-I parallel HMMs, Stage-II multi-stream discrete parallel HMM,
and the IOHMM baseline of §5.

- :class:`ParallelHMM` — :mod:`analysis.hmm.parallel` (Λ_g, Λ_p, Γ_gp)
- :class:`IOHMM` — :mod:`analysis.hmm.iohmm` (the baseline)
- inference backends — :mod:`analysis.hmm.backends` (``numba``, ``pomegranate``)
"""

from analysis.hmm.iohmm import IOHMM
from analysis.hmm.parallel import ParallelHMM

__all__ = ["IOHMM", "ParallelHMM"]
