"""The systems of Table 1 (§5) and their registry: who makes a motion from a test recording.

A *system* turns what it may see of one test recording (:class:`SystemInput`) into head angles
``(n_frames, 3)``; :func:`analysis.evaluation.table1.evaluate_systems` runs every registered
system on every test recording and scores it. This module knows nothing of the scoring.

Built-in systems (:data:`REGISTRY`)
-----------------------------------
``joint_hmm``
    The paper's method: Γ_gp decodes the prosody labels (§4 iii).
``iohmm``
    The paper's baseline: IOHMM labels replace step iii.
``shifted_prosody``, ``iohmm_shifted``
    Exactly the ``joint_hmm`` / ``iohmm`` pipeline (steps i–v), fed the test recording's *own*
    prosody f^p circularly shifted by a seeded offset of at least ``min_shift_s`` = 10 s (a new
    offset per draw, shared by all shifted controls of that draw). The shifted speech keeps
    every statistic of the real one and breaks only its timing, so ``V − V_shifted`` is the
    effect of prosody on system V. A recording shorter than 2 × 10 s gets offsets in
    [T/3, 2T/3] instead (an :class:`~analysis.core.errors.AnalysisWarning` says so).
``random_labels``
    Gesture labels drawn from the training segment statistics, no prosody.
``mean_pose``
    The constant training mean pose: the motionless head the Euclidean metric favours.
``oracle_labels``
    The true Stage-I gesture labels of the test recording (Λ_g's Viterbi labels of its own
    motion): an upper bound for step iii.

Adding a system is one registration::

    register_system("joint_hmm_lag", label_system(lambda inp: my_labels(inp.models,
                    inp.prosody_labels)), prosody_driven=True, description="...")

``label_system`` wraps a function of :class:`SystemInput` returning gesture labels ℓ^g (at
``models.fps``) into steps iv–v; a system that makes angles itself passes any
``motion(inp, rng) -> (n, 3)``. Every ``prosody_driven=True`` system gets its shifted control
``<name>_shifted`` registered with it (the same function, fed the shifted prosody);
``shifted_name`` overrides the name (``joint_hmm`` → ``shifted_prosody``, the issue's name).
The step-iii variants of issue 11 register themselves from :mod:`analysis.evaluation.beyond`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from analysis.core.errors import ParameterError
from analysis.models.bundle import ModelBundle
from analysis.models.stage1 import prosody_labels_at_gesture_rate
from analysis.synthesis.generate import (predict_gesture_labels, random_gesture_labels,
                                         synthesize_from_labels)

__all__ = ["System", "SystemInput", "REGISTRY", "SYSTEMS", "register_system", "label_system",
           "system_names"]


@dataclass
class SystemInput:
    """What a system sees for one test recording in one draw.

    Attributes
    ----------
    models : ModelBundle
    n_frames : int — output length at ``models.fps``
    prosody : ndarray, shape (n_100, 3) — f^p at ``prosody_rate``, this draw's gap fill (shifted
        for a shifted control)
    prosody_rate : float
    oracle_labels : ndarray (n_frames,) — Λ_g's labels of the true motion
    rng_labels : np.random.Generator — for systems that draw labels (``random_labels``)
    method : str — generation method of step iv
    shift_frames : int — the circular shift applied to ``prosody`` (0: the real timing)
    """

    models: ModelBundle
    n_frames: int
    prosody: np.ndarray
    prosody_rate: float
    oracle_labels: np.ndarray
    rng_labels: np.random.Generator
    method: str = "sample"
    shift_frames: int = 0
    _lp: np.ndarray | None = field(default=None, repr=False)

    @property
    def prosody_labels(self) -> np.ndarray:
        """ℓ^p at the gesture rate (step ii, Λ_p Viterbi; computed once per input)."""
        if self._lp is None:
            self._lp = prosody_labels_at_gesture_rate(self.models.lambda_p, self.prosody,
                                                      self.n_frames, self.prosody_rate,
                                                      fps=self.models.fps)
        return self._lp


@dataclass(frozen=True)
class System:
    """One row source of Table 1: ``motion(inp, rng) -> angles (n_frames, 3)``."""

    name: str
    motion: Callable[[SystemInput, np.random.Generator], np.ndarray]
    prosody_driven: bool = False
    description: str = ""
    shifted_of: str | None = None    # the system whose shifted control this is
    default: bool = True             # evaluated when ``systems=None`` (False: selectable only)


#: Every registered system by name, in registration order.
REGISTRY: dict[str, System] = {}


def label_system(labels: Callable[[SystemInput], np.ndarray]
                 ) -> Callable[[SystemInput, np.random.Generator], np.ndarray]:
    """Steps iv–v after a label source: ``labels(inp) -> ℓ^g (n_frames,)``."""
    def motion(inp: SystemInput, rng: np.random.Generator) -> np.ndarray:
        lg = labels(inp)
        return synthesize_from_labels(inp.models, lg, rng, method=inp.method).angles
    return motion


def register_system(name: str, motion, *, prosody_driven: bool, description: str = "",
                    shifted_name: str | None = None, default: bool = True) -> System:
    """Add a system (and, when ``prosody_driven``, its shifted control) to :data:`REGISTRY`.

    ``default=False``: the system (and its shifted control) is evaluated only when named in
    ``systems=`` — registering it never changes what ``systems=None`` evaluates (issue 11's
    variants, :mod:`analysis.evaluation.beyond`, need models the paper's bundle lacks).
    """
    if name in REGISTRY:
        raise ParameterError(f"system {name!r} is already registered")
    sys_ = System(name, motion, prosody_driven, description, default=default)
    REGISTRY[name] = sys_
    if prosody_driven:
        sname = shifted_name or f"{name}_shifted"
        if sname in REGISTRY:
            raise ParameterError(f"system {sname!r} is already registered")
        REGISTRY[sname] = System(sname, motion, False,
                                 f"{name} fed its own prosody circularly shifted by >= 10 s",
                                 shifted_of=name, default=default)
    return sys_


def system_names(default_only: bool = False) -> tuple[str, ...]:
    """Every registered system (``default_only``: those registered with ``default=True``), in
    registration order."""
    return tuple(k for k, v in REGISTRY.items() if v.default or not default_only)


def _mean_pose(inp: SystemInput, rng) -> np.ndarray:
    return np.tile(np.asarray(inp.models.mean_pose, dtype=float), (inp.n_frames, 1))


register_system("joint_hmm", label_system(
    lambda inp: predict_gesture_labels(inp.models, inp.prosody_labels, system="joint_hmm")),
    prosody_driven=True, shifted_name="shifted_prosody",
    description="the paper's method: Γ_gp decodes ℓ^p (§4 iii)")
register_system("iohmm", label_system(
    lambda inp: predict_gesture_labels(inp.models, inp.prosody_labels, system="iohmm")),
    prosody_driven=True, shifted_name="iohmm_shifted",
    description="the paper's baseline: IOHMM labels replace step iii")
register_system("random_labels", label_system(
    lambda inp: random_gesture_labels(inp.models.label_stats, inp.n_frames, inp.rng_labels)),
    prosody_driven=False, description="labels from the training segment statistics, no prosody")
register_system("mean_pose", _mean_pose, prosody_driven=False,
                description="the motionless head at the training mean pose")
register_system("oracle_labels", label_system(lambda inp: inp.oracle_labels),
                prosody_driven=False, description="the test recording's own Stage-I labels")

#: the built-in systems (later registrations appear in :func:`system_names`)
SYSTEMS = system_names()
