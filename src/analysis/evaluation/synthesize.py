"""Any registered system of Table 1 from new speech: what ``python -m analysis synthesize
--system`` runs (issue 24, item 3).

:func:`synthesize_system` gives the paper's systems (``joint_hmm``, ``iohmm``,
``random_labels``) exactly as :func:`analysis.synthesis.generate.synthesize` makes them (same
seed, same motion as before), and every other system of
:data:`~analysis.evaluation.registry.REGISTRY` — the step-iii variants, the neural baseline, the
shifted-prosody controls, ``mean_pose`` — through its registered ``motion(inp, rng)`` on a
:class:`~analysis.evaluation.registry.SystemInput` built from the speech, with the generator
split as ``synthesize`` splits it (features, labels, motion). A shifted control rolls the
speech's own f^p by an offset drawn from the features generator in the range Table 1 uses
(:func:`~analysis.evaluation.table1.shift_range`). ``oracle_labels`` needs the recording's true
motion and is refused.
"""

from __future__ import annotations

import numpy as np

from analysis.core.errors import ParameterError
from analysis.evaluation import beyond  # noqa: F401  (registers the variants and `neural`)
from analysis.evaluation.registry import REGISTRY, SystemInput, system_names
from analysis.evaluation.table1 import shift_range
from analysis.features.prosody import extract_prosody
from analysis.models.bundle import ModelBundle
from analysis.synthesis.generate import HeadMotion, synthesize

__all__ = ["PAPER_SYSTEMS", "cli_systems", "synthesize_system"]

#: The systems :func:`~analysis.synthesis.generate.synthesize` makes itself.
PAPER_SYSTEMS = ("joint_hmm", "iohmm", "random_labels")


def cli_systems() -> tuple[str, ...]:
    """Every registered system (the choices of ``synthesize --system``)."""
    return system_names()


def synthesize_system(audio, models: ModelBundle, system: str, rng=None, method: str = "sample",
                      *, sr: int | None = None, min_shift_s: float = 10.0,
                      progress=None) -> HeadMotion:
    """Head motion of ``system`` for the speech ``audio`` (a wav path, or samples with ``sr``).

    Parameters
    ----------
    audio : str, Path or ndarray
    models : ModelBundle
    system : str — any name of :func:`cli_systems`
    rng : np.random.Generator or int, optional — same seed, same motion
    method : {"sample", "mlpg"}
    progress : callable, optional
        Called with ``"features"``, ``"labels"`` and ``"motion"`` as each step begins, as by
        :func:`~analysis.synthesis.generate.synthesize`; it never changes the result.

    Returns
    -------
    HeadMotion
        ``gesture_labels`` are all −1 for systems that make angles without labels.
    """
    if system not in REGISTRY:
        raise ParameterError(f"unknown system {system!r}: choose from {list(cli_systems())}")
    if system in PAPER_SYSTEMS:
        return synthesize(audio, models, rng=rng, method=method, sr=sr, system=system,
                          progress=progress)
    if system == "oracle_labels":
        raise ParameterError("oracle_labels uses the test recording's true motion, which new "
                             "speech does not have: it exists only in Table 1 (python -m "
                             "analysis run); choose another --system")
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    rng_features, rng_labels, rng_motion = rng.spawn(3)
    step = progress or (lambda name: None)
    step("features")
    pros = extract_prosody(audio, sr=sr, rng=rng_features, **models.prosody_params)
    n = int(np.floor(pros.features.shape[0] / pros.rate * models.fps + 1e-9))
    feats, off = np.asarray(pros.features, dtype=np.float64), 0
    if REGISTRY[system].shifted_of:
        lo, hi = shift_range(feats.shape[0], pros.rate, min_shift_s, str(audio)[:80])
        off = int(rng_features.integers(lo, hi + 1))
        feats = np.roll(feats, off, axis=0)
    inp = SystemInput(models=models, n_frames=n, prosody=feats, prosody_rate=pros.rate,
                      oracle_labels=np.full(n, -1, dtype=np.int64), rng_labels=rng_labels,
                      method=method, shift_frames=off)
    step("labels")     # label systems decode here; systems that make angles directly skip it
    step("motion")
    angles = np.asarray(REGISTRY[system].motion(inp, rng_motion), dtype=np.float64)
    return HeadMotion(angles=angles, fps=models.fps, gesture_labels=np.full(n, -1, np.int64),
                      system=system, method=method)
