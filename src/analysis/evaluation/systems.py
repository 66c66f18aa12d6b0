"""Table 1 of §5 with honest controls: every system on every test recording, many draws,
paired differences with confidence intervals.

Systems (the registry, :data:`REGISTRY`)
----------------------------------------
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

``label_system`` wraps a function of :class:`SystemInput` returning gesture labels ℓ^g (30 fps)
into steps iv–v; a system that makes angles itself passes any ``motion(inp, rng) -> (n, 3)``.
Every ``prosody_driven=True`` system gets its shifted control ``<name>_shifted`` registered
with it (the same function, fed the shifted prosody); ``shifted_name`` overrides the name
(``joint_hmm`` → ``shifted_prosody``, the issue's name).

Draws and seeds
---------------
Draw d of test recording r starts from ``draw_rng(seed, r, d)`` — ``default_rng([seed, r])``
for d = 0, the generator notebook 04 gives ``synthesize`` for the same recording, and
``default_rng([seed, r, d])`` after that — split as :func:`~analysis.synthesis.generate.synthesize`
splits it into (features, labels, motion) generators. Step i's N(0, 1) gap fill is redrawn per
draw from the first (only the fill over the gap mask of the cached features is redrawn — the
one random part of §2.2 — instead of re-running pitch tracking; the result is bit-identical to
``extract_prosody`` with that generator), so ``joint_hmm``'s draw 0 is the motion notebook 04
exports for that recording and every draw is a motion notebook 04 could have exported. All
systems of one draw share the draw's features and start from the same labels/motion
generator state (common random numbers: paired differences then carry less draw noise).

Metrics (:data:`METRICS`)
-------------------------
ε_e, ε_m (§5; ε_m with the covariance of the recording's original angles), ``cca``: the
correlation of prosody and motion under canonical weights fitted **once** on the training
split's true motion and prosody (active frames only; :func:`~analysis.evaluation.metrics.fit_motion_cca`),
scored on the test recording's true prosody (active frames only, so following the gap noise
earns nothing); ``cca_gap`` = ``|cca − cca_original|`` (↓, the original's value under the
same weights); ``jerk`` (deg/s³; the original's is reported raw and after the same step-v
smoothing as the systems), ``velocity_hellinger``, ``frechet``. A system's value of a metric is
the frame-weighted mean over test recordings, per draw; ``mean``/``std`` are over draws.

Differences (:func:`differences`)
---------------------------------
``differences[control][metric]`` = ``joint_hmm − control`` and
``differences_vs_shifted[V][metric]`` = ``V − V_shifted``, each ``{mean, ci_low, ci_high,
p_value}`` from the moving-block bootstrap of :mod:`analysis.evaluation.stats` (blocks of
``block_s`` = 5 s, seeded, combined with resampling the draws) for the metrics
:data:`DIFFERENCE_METRICS`, each pooled over all test frames (and folds): for ε_e, ε_m and
jerk the mean over frames and draws, for ``cca_gap`` the gap of the pooled correlations.
Negative is better for ε_e, ε_m and ``cca_gap``. ``velocity_hellinger`` and ``frechet`` are
not per-frame means and have no interval here.
"""

from __future__ import annotations

import warnings
import zlib
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from analysis.core.errors import AnalysisWarning, ParameterError
from analysis.features.gesture import gesture_features
from analysis.features.prosody import to_gesture_rate
from analysis.models.bundle import ModelBundle
from analysis.models.stage1 import prosody_labels_at_gesture_rate
from analysis.synthesis.generate import (predict_gesture_labels, random_gesture_labels, synthesize_from_labels)
from analysis.synthesis.smoothing import smooth_angles
from analysis.evaluation.metrics import (evaluate, fit_motion_cca, fixed_cca, jerk_per_frame, mean_jerk)
from analysis.evaluation.stats import bootstrap_statistic, moving_block_bootstrap

__all__ = ["System", "SystemInput", "REGISTRY", "SYSTEMS", "METRICS", "DIFFERENCE_METRICS",
           "register_system", "label_system", "system_names", "draw_rng", "redraw_gap_fill",
           "HeldOutRecording", "Fold", "evaluate_systems", "evaluate_folds", "format_table1", "verdicts",
           "PAPER_TABLE1"]

METRICS = ("euclidean", "mahalanobis", "cca", "cca_gap", "jerk", "velocity_hellinger", "frechet")
DIFFERENCE_METRICS = ("euclidean", "mahalanobis", "cca_gap", "jerk")
#: Table 1 of the paper (MVGL-MASAL corpus, one test story).
PAPER_TABLE1 = {"joint_hmm": {"euclidean": 12.518, "mahalanobis": 1.798},
                "iohmm": {"euclidean": 13.287, "mahalanobis": 1.857}}


# ---------------------------------------------------------------------------- registry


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


# ---------------------------------------------------------------------------- inputs and seeds


@dataclass
class HeldOutRecording:
    """One recording: id, true angles (n_frames, 3) at 30 fps, prosody f^p at 100 Hz and its
    active-utterance mask (None: no mask known, every frame counts as active and the gap fill
    is not redrawn)."""

    id: str
    angles: np.ndarray
    prosody: np.ndarray
    prosody_rate: float = 100.0
    active: np.ndarray | None = None

    def active_mask(self) -> np.ndarray:
        n = np.asarray(self.prosody).shape[0]
        if self.active is None:
            return np.ones(n, dtype=bool)
        a = np.asarray(self.active, dtype=bool)
        if a.shape != (n,):
            raise ParameterError(f"recording {self.id}: active mask has shape {a.shape}, the "
                                 f"prosody has {n} frames")
        return a


def draw_rng(seed: int, index: int, draw: int) -> np.random.Generator:
    """The generator of draw ``draw`` of test recording ``index`` (notebook 04's for draw 0)."""
    return np.random.default_rng([seed, index] if draw == 0 else [seed, index, draw])


def redraw_gap_fill(features: np.ndarray, active: np.ndarray, rng: np.random.Generator
                    ) -> np.ndarray:
    """f^p with its N(0, 1) fill between utterances redrawn (§2.2 step 8; the same single
    ``rng.standard_normal((n_inactive, 3))`` call as :func:`extract_prosody`)."""
    out = np.array(features, dtype=np.float64, copy=True)
    gap = ~np.asarray(active, dtype=bool)
    out[gap] = rng.standard_normal((int(gap.sum()), out.shape[1]))
    return out


def _copy(rng: np.random.Generator) -> np.random.Generator:
    g = np.random.Generator(type(rng.bit_generator)())
    g.bit_generator.state = rng.bit_generator.state
    return g


def _shift_range(n: int, rate: float, min_shift_s: float, rec_id: str) -> tuple[int, int]:
    lo = int(np.ceil(min_shift_s * rate))
    if n - lo < lo:
        warnings.warn(f"recording {rec_id} lasts {n / rate:.1f} s, shorter than 2 × "
                      f"min_shift_s={min_shift_s:g} s: its shifted controls use offsets in "
                      "[T/3, 2T/3]", AnalysisWarning, stacklevel=4)
        return n // 3, max(n // 3, 2 * n // 3)
    return lo, n - lo


# ---------------------------------------------------------------------------- one recording


@dataclass
class _Collected:
    rec_id: str
    n_frames: int
    metrics: dict            # system -> list over draws of metric dicts
    columns: dict            # system -> (n_draws, n_frames, 6)
    shared: np.ndarray       # (n_frames, 5): [1, jerk valid, m, m·u, m·u²]
    original: np.ndarray     # (n_frames, 3): [m·v_o, m·v_o², m·u·v_o]
    reference: dict
    motions: dict | None


def _cca_parts(weights, pros30, motion, active30):
    """Per-frame u (prosody projection), v (velocity projection) and mask m, frame 0 masked."""
    n = motion.shape[0]
    u = np.zeros(n)
    v = np.zeros(n)
    m = np.zeros(n)
    u[1:] = (pros30[1:] - weights.mean_x) @ weights.a
    v[1:] = (np.diff(motion, axis=0) - weights.mean_y) @ weights.b
    m[1:] = active30[1:]
    return u, v, m


def _collect(models: ModelBundle, rec: HeldOutRecording, index: int, weights, systems,
             n_draws: int, seed: int, method: str, min_shift_s: float, keep_motions: bool
             ) -> _Collected:
    angles = np.asarray(rec.angles, dtype=np.float64)
    n = angles.shape[0]
    fps = models.fps
    pros100 = np.asarray(rec.prosody, dtype=np.float64)
    active100 = rec.active_mask()
    pros30 = to_gesture_rate(pros100, n_frames=n, src_rate=rec.prosody_rate, dst_rate=fps,
                             kind="features")
    active30 = to_gesture_rate(active100, n_frames=n, src_rate=rec.prosody_rate, dst_rate=fps,
                               kind="labels").astype(bool)
    oracle = models.lambda_g.branch_labels(gesture_features(angles))
    cov = np.cov(angles, rowvar=False)
    cca_orig = fixed_cca(weights, pros30, angles, active30)
    u, v_o, m = _cca_parts(weights, pros30, angles, active30)
    jv = np.zeros(n)
    jv[:n - 3] = 1.0
    reference = {"cca": cca_orig, "jerk": mean_jerk(angles, fps),
                 "jerk_smoothed": mean_jerk(smooth_angles(angles), fps)}
    L = np.linalg.cholesky(cov)
    lo, hi = _shift_range(pros100.shape[0], rec.prosody_rate, min_shift_s, rec.id)
    need_shift = any(REGISTRY[s].shifted_of for s in systems)
    metrics = {s: [] for s in systems}
    columns = {s: np.zeros((n_draws, n, 6)) for s in systems}
    motions = {s: [] for s in systems} if keep_motions else None
    for d in range(n_draws):
        rng_f, rng_l, rng_m = draw_rng(seed, index, d).spawn(3)
        feats = redraw_gap_fill(pros100, active100, rng_f) if rec.active is not None else pros100
        base = dict(models=models, n_frames=n, prosody_rate=rec.prosody_rate,
                    oracle_labels=oracle, method=method)
        real = SystemInput(prosody=feats, rng_labels=rng_l, **base)
        shifted = None
        if need_shift:
            off = int(np.random.default_rng([seed, index, d, 0x5817]).integers(lo, hi + 1))
            shifted = SystemInput(prosody=np.roll(feats, off, axis=0), rng_labels=rng_l,
                                  shift_frames=off, **base)
        for s in systems:
            sysd = REGISTRY[s]
            inp = shifted if sysd.shifted_of else real
            inp.rng_labels = _copy(rng_l)
            motion = np.asarray(sysd.motion(inp, _copy(rng_m)), dtype=np.float64)
            if motion.shape != (n, 3):
                raise ParameterError(f"system {s} returned motion of shape {motion.shape}, "
                                     f"expected ({n}, 3)")
            met = evaluate(angles, motion, prosody=None, fps=fps, cov=cov)
            met["cca"] = fixed_cca(weights, pros30, motion, active30)
            met["cca_gap"] = abs(met["cca"] - cca_orig)
            metrics[s].append({k: met[k] for k in METRICS})
            diff = angles - motion
            _, v, _ = _cca_parts(weights, pros30, motion, active30)
            jk = np.zeros(n)
            jk[:n - 3] = jerk_per_frame(motion, fps)
            columns[s][d] = np.stack([
                np.linalg.norm(diff, axis=1),
                np.sqrt(np.sum(np.linalg.solve(L, diff.T) ** 2, axis=0)),
                jk, m * v, m * v * v, m * u * v], axis=1)
            if keep_motions:
                motions[s].append(motion)
    shared = np.stack([np.ones(n), jv, m, m * u, m * u * u], axis=1)
    original = np.stack([m * v_o, m * v_o * v_o, m * u * v_o], axis=1)
    return _Collected(rec.id, n, metrics, columns, shared, original, reference, motions)


# ---------------------------------------------------------------------------- aggregation


def _corr_from_means(c, mu, muu, mv, mvv, muv):
    eu, ev = mu / c, mv / c
    cov = muv / c - eu * ev
    den = np.sqrt(np.maximum(muu / c - eu ** 2, 0) * np.maximum(mvv / c - ev ** 2, 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, cov / den, 0.0)


def differences(collected: list, systems, *, n_boot: int = 1000, block_s: float = 5.0,
                fps: float = 30.0, seed: int = 0) -> dict:
    """``{"differences": {control: {metric: ...}}, "differences_vs_shifted": {V: {...}}}``
    (definitions in the module docstring)."""
    systems = list(systems)
    k = len(systems)
    n_draws = collected[0].columns[systems[0]].shape[0]
    series = []
    for c in collected:
        sys_cols = np.concatenate([c.columns[s] for s in systems], axis=2)   # (D, T, 6k)
        fixed = np.broadcast_to(np.concatenate([c.shared, c.original], axis=1)[None],
                                (n_draws, c.n_frames, 8))
        series.append(np.concatenate([sys_cols, fixed], axis=2))
    point, reps = moving_block_bootstrap(series, block=max(1, int(round(block_s * fps))),
                                         n_boot=n_boot, rng=np.random.default_rng([seed, 0xB007]))
    base = 6 * k
    col = {s: 6 * i for i, s in enumerate(systems)}

    def stat(metric, s):
        def f(M):
            j = col[s]
            if metric == "euclidean":
                return M[:, j] / M[:, base]
            if metric == "mahalanobis":
                return M[:, j + 1] / M[:, base]
            if metric == "jerk":
                return M[:, j + 2] / M[:, base + 1]
            c, mu, muu = M[:, base + 2], M[:, base + 3], M[:, base + 4]
            rs = _corr_from_means(c, mu, muu, M[:, j + 3], M[:, j + 4], M[:, j + 5])
            ro = _corr_from_means(c, mu, muu, M[:, base + 5], M[:, base + 6], M[:, base + 7])
            return np.abs(rs - ro)
        return f

    def diff(a, b):
        return {m: bootstrap_statistic(lambda M, m=m: stat(m, a)(M) - stat(m, b)(M), point, reps)
                for m in DIFFERENCE_METRICS}

    out = {"differences": {}, "differences_vs_shifted": {}}
    if "joint_hmm" in systems:
        out["differences"] = {s: diff("joint_hmm", s) for s in systems if s != "joint_hmm"}
    for s in systems:
        sh = [t for t in systems if REGISTRY[t].shifted_of == s]
        if sh:
            out["differences_vs_shifted"][s] = diff(s, sh[0])
    out["bootstrap"] = {"n_boot": int(n_boot), "block_s": float(block_s),
                        "resample_draws": True}
    return out


def _aggregate(collected: list, systems, n_draws: int) -> dict:
    w = np.array([c.n_frames for c in collected], dtype=float)
    w /= w.sum()
    out = {"systems": {}, "per_recording": {}}
    for s in systems:
        per_draw = {m: np.array([[c.metrics[s][d][m] for c in collected] for d in range(n_draws)])
                    for m in METRICS}
        out["systems"][s] = {m: {"mean": float((v @ w).mean()),
                                 "std": float((v @ w).std(ddof=1)) if n_draws > 1 else 0.0}
                             for m, v in per_draw.items()}
        out["per_recording"][s] = {c.rec_id: {m: float(per_draw[m][:, i].mean()) for m in METRICS}
                                   for i, c in enumerate(collected)}
    out["reference"] = {"original": {k: float(np.array([c.reference[k] for c in collected]) @ w)
                                     for k in ("cca", "jerk", "jerk_smoothed")}}
    return out


def _check(recordings, n_draws, systems):
    if not recordings:
        raise ParameterError("no test recordings to evaluate: the manifest needs a `split: test` one")
    unknown = [s for s in systems if s not in REGISTRY]
    if unknown:
        raise ParameterError(f"unknown systems {unknown}: choose from {list(REGISTRY)}")
    if not isinstance(n_draws, (int, np.integer)) or n_draws < 1:
        raise ParameterError(f"n_draws={n_draws} must be at least 1")


def _weights(train):
    if not train:
        raise ParameterError("train= is empty: the fixed CCA weights of Table 1 are fitted on "
                             "the training recordings' true motion and prosody; pass them as "
                             "HeldOutRecording objects")
    p30, mot, act = [], [], []
    for r in train:
        n = np.asarray(r.angles).shape[0]
        p30.append(to_gesture_rate(np.asarray(r.prosody, float), n_frames=n,
                                   src_rate=r.prosody_rate, kind="features"))
        act.append(to_gesture_rate(r.active_mask(), n_frames=n, src_rate=r.prosody_rate,
                                   kind="labels").astype(bool))
        mot.append(np.asarray(r.angles, float))
    return fit_motion_cca(p30, mot, act)


@dataclass
class Fold:
    """One fold of a cross-validation: its models, training and held-out recordings."""

    models: ModelBundle
    train: list
    test: list
    name: str = "fold0"


def evaluate_folds(folds: list, *, n_draws: int = 10, seed: int = 0, method: str = "sample",
                   systems=None, n_boot: int = 1000, block_s: float = 5.0,
                   min_shift_s: float = 10.0, keep_motions: bool = False) -> dict:
    """Every system on the held-out recordings of every fold, pooled; see the module docstring.

    Each fold's recordings are synthesised with that fold's models, and its fixed CCA weights
    are fitted on that fold's training recordings. Test recordings are numbered across folds
    in order (the ``index`` of :func:`draw_rng`).

    Returns
    -------
    dict
        ``systems`` {system: {metric: {mean, std}}} (pooled), ``per_recording``, ``reference``
        (``original``: ``cca``, ``jerk`` raw, ``jerk_smoothed``), ``differences``,
        ``differences_vs_shifted``, ``bootstrap``, ``per_fold`` (one ``systems`` table per fold
        with its ``test`` ids), ``n_draws``, ``method``, ``test``; ``motions`` with
        ``keep_motions`` ({system: {id: [angles per draw]}}, not json).
    """
    systems = tuple(system_names(default_only=True) if systems is None else systems)
    if not folds:
        raise ParameterError("no folds to evaluate")
    for f in folds:
        _check(f.test, n_draws, systems)
    collected, per_fold, index = [], [], 0
    for f in folds:
        weights = _weights(f.train)
        fold_c = []
        for rec in f.test:
            fold_c.append(_collect(f.models, rec, index, weights, systems, n_draws, seed,
                                   method, min_shift_s, keep_motions))
            index += 1
        collected += fold_c
        agg = _aggregate(fold_c, systems, n_draws)
        per_fold.append({"name": f.name, "train": [r.id for r in f.train],
                         "test": [r.id for r in f.test], "systems": agg["systems"],
                         "reference": agg["reference"]})
    out = _aggregate(collected, systems, n_draws)
    out.update(differences(collected, systems, n_boot=n_boot, block_s=block_s,
                           fps=folds[0].models.fps, seed=seed))
    out.update(n_draws=int(n_draws), method=method, test=[c.rec_id for c in collected],
               per_fold=per_fold)
    if keep_motions:
        out["motions"] = {s: {c.rec_id: c.motions[s] for c in collected} for s in systems}
    return out


def evaluate_systems(models: ModelBundle, recordings: list, *, train: list, n_draws: int = 10,
                     seed: int = 0, method: str = "sample", systems=None, n_boot: int = 1000,
                     block_s: float = 5.0, min_shift_s: float = 10.0,
                     keep_motions: bool = False) -> dict:
    """Evaluate every system with one set of models (the manifest's split); as
    :func:`evaluate_folds` with a single fold. ``train``: the training recordings
    (:class:`HeldOutRecording`), for the fixed CCA weights."""
    return evaluate_folds([Fold(models, list(train), list(recordings))], n_draws=n_draws,
                          seed=seed, method=method, systems=systems, n_boot=n_boot,
                          block_s=block_s, min_shift_s=min_shift_s, keep_motions=keep_motions)


# ---------------------------------------------------------------------------- Table 1


_LABELS = {"euclidean": "ε_e (deg) ↓", "mahalanobis": "ε_m ↓",
           "cca": "CCA with prosody (fixed weights; compare with original)",
           "cca_gap": "\\|CCA − CCA original\\| ↓", "jerk": "mean jerk (deg/s³)",
           "velocity_hellinger": "velocity Hellinger ↓", "frechet": "pose-window Fréchet ↓"}


def _excludes_zero(d: dict) -> bool:
    return bool(np.isfinite(d["ci_low"]) and (d["ci_low"] > 0 or d["ci_high"] < 0))


def verdicts(result: dict, metrics=("euclidean", "mahalanobis")) -> list[str]:
    """One plain sentence per comparison of the paper's distances: does ``joint_hmm`` (or V)
    beat the control, lose to it, or neither, judged by the 95 % interval."""
    out = []
    names = {"euclidean": "ε_e", "mahalanobis": "ε_m", "cca_gap": "the CCA gap"}
    pairs = [("joint_hmm", c, d) for c, d in result.get("differences", {}).items()]
    pairs += [(v, f"{v}'s shifted control", d)
              for v, d in result.get("differences_vs_shifted", {}).items() if v != "joint_hmm"]
    for a, c, row in pairs:
        for m in metrics:
            d = row[m]
            if d["ci_high"] < 0:
                verdict = "beats"
            elif d["ci_low"] > 0:
                verdict = "LOSES to"
            else:
                verdict = "does NOT beat (interval includes 0)"
            out.append(f"{a} {verdict} {c} on {names[m]}: {d['mean']:+.3f} "
                       f"[{d['ci_low']:+.3f}, {d['ci_high']:+.3f}]")
    return out


def format_table1(result: dict, corpus_name: str = "") -> str:
    """Markdown: the paper's Table 1 beside ours (mean ± std over draws), the originals, and
    the paired differences with their 95 % intervals. ``*`` after a control's value: the
    interval of ``joint_hmm − control`` on that metric excludes 0."""
    systems = list(result["systems"])
    diffs = result.get("differences", {})
    ref = result.get("reference", {}).get("original", {})
    lines = ["# Table 1 — distances between original and synthesised Euler angles",
             "", f"Corpus: {corpus_name or '?'}; test recordings: {', '.join(result['test'])}; "
             f"{result['n_draws']} synthesis draws per system (mean ± std over draws); "
             f"generation method: {result['method']}.", "",
             "## The paper (MVGL-MASAL, one Turkish speaker)", "",
             "| | Γ_gp | IOHMM |", "|---|---|---|",
             f"| ε_e | {PAPER_TABLE1['joint_hmm']['euclidean']} | {PAPER_TABLE1['iohmm']['euclidean']} |",
             f"| ε_m | {PAPER_TABLE1['joint_hmm']['mahalanobis']} | {PAPER_TABLE1['iohmm']['mahalanobis']} |",
             "", "## This run, with controls", "",
             "| metric | " + " | ".join(systems) + " | original |",
             "|---|" + "---|" * (len(systems) + 1)]
    orig = {"euclidean": "0", "mahalanobis": "0", "cca_gap": "0", "velocity_hellinger": "0",
            "frechet": "0"}
    if "cca" in ref:
        orig["cca"] = f"{ref['cca']:.3f}"
    if "jerk" in ref:
        orig["jerk"] = f"{ref['jerk']:.1f} raw / {ref.get('jerk_smoothed', float('nan')):.1f} smoothed"
    for m in METRICS:
        cells = []
        for s in systems:
            e = result["systems"][s][m]
            star = "*" if m in diffs.get(s, {}) and _excludes_zero(diffs[s][m]) else ""
            cells.append(f"{e['mean']:.3f} ± {e['std']:.3f}{star}")
        lines.append(f"| {_LABELS[m]} | " + " | ".join(cells) + f" | {orig.get(m, '')} |")
    lines += ["", "`*`: the 95 % interval of `joint_hmm` − that system excludes 0 (below).", ""]
    for title, block in (("joint_hmm − control", diffs),
                         ("system − its shifted-prosody control",
                          result.get("differences_vs_shifted", {}))):
        if not block:
            continue
        lines += [f"## Paired differences: {title} (mean [95 % CI], p)", "",
                  "| | " + " | ".join(DIFFERENCE_METRICS) + " |",
                  "|---|" + "---|" * len(DIFFERENCE_METRICS)]
        for s, row in block.items():
            cells = []
            for m in DIFFERENCE_METRICS:
                d = row[m]
                mark = " **≠0**" if _excludes_zero(d) else ""
                cells.append(f"{d['mean']:+.3f} [{d['ci_low']:+.3f}, {d['ci_high']:+.3f}], "
                             f"p={d['p_value']:.3f}{mark}")
            lines.append(f"| {s} | " + " | ".join(cells) + " |")
        lines.append("")
    words = verdicts(result)
    if words:
        lines += ["## In words", ""] + [f"- {w}" for w in words] + [""]
    b = result.get("bootstrap", {})
    lines += [f"Intervals: moving-block bootstrap over time (blocks of {b.get('block_s', 5):g} s) "
              f"and draws, {b.get('n_boot', '?')} replicates. Negative is better for ε_e, ε_m "
              "and the CCA gap. `shifted_prosody` is `joint_hmm` fed its own speech shifted by "
              "≥ 10 s: where `joint_hmm` does not beat it, the model does not use the timing of "
              "the prosody. `mean_pose` is a motionless head (it wins on ε_e by construction); "
              "`oracle_labels` uses the test recording's own Stage-I labels (an upper bound for "
              "step iii); `random_labels` ignores prosody. The original's jerk is given raw and "
              "after the systems' step-v smoothing."]
    return "\n".join(lines) + "\n"
