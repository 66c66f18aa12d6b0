"""Table 1 of §5 with honest controls: every system on every test recording, many draws,
paired differences with confidence intervals.

The systems come from :mod:`analysis.evaluation.registry`; this module draws, scores and pools
them into one result dict (``metrics.json``), which :mod:`analysis.evaluation.report` turns
into ``table1.md``.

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
split's true motion and prosody (active frames only; :func:`fit_fixed_cca_weights`), scored on
the test recording's true prosody (active frames only, so following the gap noise earns
nothing); ``cca_gap`` = ``|cca − cca_original|`` (↓, the original's value under the same
weights); ``jerk`` (deg/s³; the original's is reported raw and after the same step-v
smoothing as the systems), ``velocity_hellinger``, ``frechet``; the speech-timing metrics of
issue 24 (:mod:`analysis.evaluation.timing`): ``speech_speed_corr`` (the head's 1-s windowed
angular speed against the speech's windowed intensity I of f^p, active frames) and
``speech_speed_gap`` = ``|r − r_original|`` (↓), the same with the pitch P
(``speech_speed_corr_pitch``, ``speech_speed_gap_pitch``), and ``beat_align`` (BEAT's
beat-alignment score of the motion's velocity minima against the intensity onsets, ↑; the
original's value is the reference); ``speech_speed_corr_all`` / ``speech_speed_gap_all``: the
speed–intensity correlation over *all* frames with pauses as silence (``pauses="quiet"``:
does the head move when there is speech at all?). A system's value of a metric is
the frame-weighted mean over test recordings, per draw; ``mean``/``std`` are over draws.
Prosody (100 Hz) meets motion at the models' frame rate ``models.fps`` throughout, the fixed
CCA weights included.

Differences (:func:`differences`)
---------------------------------
``differences[control][metric]`` = ``joint_hmm − control`` and
``differences_vs_shifted[V][metric]`` = ``V − V_shifted``, each ``{mean, ci_low, ci_high,
p_value}`` from the moving-block bootstrap of :mod:`analysis.evaluation.stats` (blocks of
``block_s`` = 5 s, seeded, combined with resampling the draws) for the metrics
:data:`DIFFERENCE_METRICS`, each pooled over all test frames (and folds): for ε_e, ε_m and
jerk the mean over frames and draws, for ``cca_gap`` the gap of the pooled correlations.
Negative is better for ε_e, ε_m, ``cca_gap`` and the speech-speed gaps (pooled like
``cca_gap``: the gap of the pooled correlations); positive is better for ``beat_align`` (pooled
as the sum of the beats' scores over the number of beats). ``velocity_hellinger`` and ``frechet`` are
not per-frame means and have no interval here.

Pieces for timing or custom pooling
-----------------------------------
:func:`evaluate_folds` is :func:`fit_fixed_cca_weights` per fold, :func:`collect_system_draws`
per test recording, then :func:`differences` over all of them; ``bench/bench_pipeline.py``
times the last step alone.

Speed
-----
The draws and the bootstrap run with BLAS on one thread
(:func:`~analysis.core.threads.blas_one_thread`). Their products are thin — a recording's frames
times 3 angles — and a multi-threaded OpenBLAS spends more time waking and spinning its threads
than computing them: on the paper-scale demo (2 cores, load from other jobs) the evaluation took
half the CPU time with one thread (figures: ``bench/README.md``, Pipeline). A side effect is
wanted too: the result no longer depends on how many cores BLAS found (with several threads the
summation order of the larger products, and so their last bits, did).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from analysis.core.errors import AnalysisWarning, ParameterError
from analysis.core.threads import blas_one_thread
from analysis.evaluation.metrics import (CanonicalWeights, evaluate, fit_motion_cca, fixed_cca,
                                         jerk_per_frame, mean_jerk, original_parts)
from analysis.evaluation.registry import REGISTRY, SystemInput, system_names
from analysis.evaluation.stats import bootstrap_statistic, moving_block_bootstrap
from analysis.evaluation.timing import (audio_onsets, beat_align_frames, motion_beats,
                                        speech_speed_series)
from analysis.features.gesture import gesture_features
from analysis.features.prosody import to_gesture_rate
from analysis.models.bundle import ModelBundle
from analysis.synthesis.smoothing import smooth_angles

__all__ = ["METRICS", "DIFFERENCE_METRICS", "HeldOutRecording", "Fold", "CollectedRecording",
           "draw_rng", "redraw_gap_fill", "shift_range", "fit_fixed_cca_weights",
           "collect_system_draws", "differences", "evaluate_folds", "evaluate_systems"]

#: The metrics of each system in ``result["systems"][system]``, in Table 1's row order.
METRICS = ("euclidean", "mahalanobis", "cca", "cca_gap", "jerk", "velocity_hellinger", "frechet",
           "speech_speed_corr", "speech_speed_gap", "speech_speed_corr_pitch",
           "speech_speed_gap_pitch", "beat_align", "speech_speed_corr_all", "speech_speed_gap_all")
#: The metrics with a bootstrap interval in ``result["differences"]``.
DIFFERENCE_METRICS = ("euclidean", "mahalanobis", "cca_gap", "jerk", "speech_speed_gap",
                      "speech_speed_gap_pitch", "beat_align", "speech_speed_gap_all")
#: f^p columns of the speech-timing metrics: I (intensity) and P (pitch)
_INTENSITY, _PITCH = 2, 0
#: references of the original motion in ``result["reference"]["original"]``
_REFERENCES = ("cca", "jerk", "jerk_smoothed", "speech_speed_corr", "speech_speed_corr_pitch",
               "beat_align", "speech_speed_corr_all")
#: per-system columns of :class:`CollectedRecording` (per frame), and the shared/original ones
_SYS_COLS = ("eucl", "maha", "jerk", "mv", "mvv", "muv", "ts", "tss", "tis", "tps", "bi", "bv",
             "as", "ass", "ais")
_FIXED_COLS = ("one", "jv", "m", "mu", "muu", "t", "ti", "tii", "tp", "tpp", "ai", "aii",
               "o_mv", "o_mvv", "o_muv", "o_ts", "o_tss", "o_tis", "o_tps", "o_as", "o_ass",
               "o_ais")


# ---------------------------------------------------------------------------- inputs and seeds


@dataclass
class HeldOutRecording:
    """One recording: id, true angles (n_frames, 3) in degrees at the models' frame rate,
    prosody f^p at ``prosody_rate`` (100 Hz) and its active-utterance mask (None: no mask known,
    every frame counts as active and the gap fill is not redrawn)."""

    id: str
    angles: np.ndarray
    prosody: np.ndarray
    prosody_rate: float = 100.0
    active: np.ndarray | None = None

    def active_mask(self) -> np.ndarray:
        """The active-utterance mask at ``prosody_rate``, shape (n_100,) bool (all True when
        ``active`` is None)."""
        n = np.asarray(self.prosody).shape[0]
        if self.active is None:
            return np.ones(n, dtype=bool)
        a = np.asarray(self.active, dtype=bool)
        if a.shape != (n,):
            raise ParameterError(f"recording {self.id}: active mask has shape {a.shape}, the "
                                 f"prosody has {n} frames")
        return a


@dataclass
class Fold:
    """One fold of a cross-validation: its models, training and held-out recordings."""

    models: ModelBundle
    train: list
    test: list
    name: str = "fold0"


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


def shift_range(n: int, rate: float, min_shift_s: float, rec_id: str) -> tuple[int, int]:
    """Offsets [lo, hi] (prosody frames) of the shifted-prosody controls: at least
    ``min_shift_s`` from either end, or [T/3, 2T/3] (with a warning) when the recording is
    shorter than twice that."""
    lo = int(np.ceil(min_shift_s * rate))
    if n - lo < lo:
        warnings.warn(f"recording {rec_id} lasts {n / rate:.1f} s, shorter than 2 × "
                      f"min_shift_s={min_shift_s:g} s: its shifted controls use offsets in "
                      "[T/3, 2T/3]", AnalysisWarning, stacklevel=4)
        return n // 3, max(n // 3, 2 * n // 3)
    return lo, n - lo


def _at_gesture_rate(rec: HeldOutRecording, n: int, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """The recording's f^p (linear interpolation) and active mask (nearest frame) at ``fps``."""
    pros = to_gesture_rate(np.asarray(rec.prosody, dtype=np.float64), n_frames=n,
                           src_rate=rec.prosody_rate, dst_rate=fps, kind="features")
    active = to_gesture_rate(rec.active_mask(), n_frames=n, src_rate=rec.prosody_rate,
                             dst_rate=fps, kind="labels").astype(bool)
    return pros, active


def fit_fixed_cca_weights(train: list, *, fps: float) -> CanonicalWeights:
    """The fixed CCA weights of Table 1's ``cca`` column, fitted once on the training split.

    Parameters
    ----------
    train : list of HeldOutRecording
        The training recordings' true angles and prosody (active frames only are used).
    fps : float
        The gesture rate of the angles (``models.fps``): the prosody is resampled to it, so
        that prosody frame k pairs with pose frame k as in :func:`collect_system_draws`.
    """
    if not train:
        raise ParameterError("train= is empty: the fixed CCA weights of Table 1 are fitted on "
                             "the training recordings' true motion and prosody; pass them as "
                             "HeldOutRecording objects")
    pros, mot, act = [], [], []
    for r in train:
        p, a = _at_gesture_rate(r, np.asarray(r.angles).shape[0], fps)
        pros.append(p)
        act.append(a)
        mot.append(np.asarray(r.angles, float))
    return fit_motion_cca(pros, mot, act)


# ---------------------------------------------------------------------------- one recording


@dataclass
class CollectedRecording:
    """Every system's draws on one test recording, as :func:`differences` pools them.

    Attributes
    ----------
    rec_id : str
    n_frames : int
    metrics : dict — system -> list over draws of ``{metric: value}`` (:data:`METRICS`)
    columns : dict — system -> ndarray (n_draws, n_frames, 15): per frame the Euclidean and
        Mahalanobis distances, jerk, and m·v, m·v², m·u·v (u, v: the fixed CCA projections of
        prosody and velocity, m: the active mask), then t·s, t·s², t·i·s, t·p·s (s: the windowed
        angular speed, i, p: the windowed intensity and pitch, t: the speech-speed mask) and the
        motion-beat indicator and score of :func:`~analysis.evaluation.timing.beat_align_frames`,
        then s, s², a·s (a: the windowed intensity with pauses as silence; order
        :data:`_SYS_COLS`)
    shared : ndarray (n_frames, 12) — [1, jerk valid, m, m·u, m·u², t, t·i, t·i², t·p, t·p²,
        a, a²]
    original : ndarray (n_frames, 10) — [m·v_o, m·v_o², m·u·v_o, t·s_o, t·s_o², t·i·s_o,
        t·p·s_o, s_o, s_o², a·s_o] of the true motion
    reference : dict — the original motion's :data:`_REFERENCES`
    motions : dict or None — system -> list of angles per draw (``keep_motions``)
    """

    rec_id: str
    n_frames: int
    metrics: dict
    columns: dict
    shared: np.ndarray
    original: np.ndarray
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


def collect_system_draws(models: ModelBundle, recording: HeldOutRecording, *, index: int,
                         weights: CanonicalWeights, systems, n_draws: int = 10, seed: int = 0,
                         method: str = "sample", min_shift_s: float = 10.0,
                         keep_motions: bool = False) -> CollectedRecording:
    """Synthesise and score ``n_draws`` draws of every system on one test recording.

    Parameters
    ----------
    models : ModelBundle
    recording : HeldOutRecording
    index : int
        The recording's number among all test recordings (the ``index`` of :func:`draw_rng`):
        the same index gives the same draws.
    weights : CanonicalWeights
        From :func:`fit_fixed_cca_weights` on the training split, at ``models.fps``.
    systems : sequence of str
        Registered system names (:func:`~analysis.evaluation.registry.system_names`).
    n_draws, seed, method, min_shift_s, keep_motions
        As in :func:`evaluate_folds`.
    """
    _check([recording], n_draws, systems)
    angles = np.asarray(recording.angles, dtype=np.float64)
    n = angles.shape[0]
    fps = models.fps
    pros100 = np.asarray(recording.prosody, dtype=np.float64)
    active100 = recording.active_mask()
    pros30, active30 = _at_gesture_rate(recording, n, fps)
    oracle = models.lambda_g.branch_labels(gesture_features(angles))
    cov = np.cov(angles, rowvar=False)
    cca_orig = fixed_cca(weights, pros30, angles, active30)
    u, v_o, m = _cca_parts(weights, pros30, angles, active30)
    jv = np.zeros(n)
    jv[:n - 3] = 1.0
    s_o, x_i, t = speech_speed_series(angles, pros30[:, _INTENSITY], active30, fps)
    _, x_p, _ = speech_speed_series(angles, pros30[:, _PITCH], active30, fps)
    t = t.astype(float)
    x_i, x_p = np.where(t > 0, x_i, 0.0), np.where(t > 0, x_p, 0.0)
    _, x_a, _ = speech_speed_series(angles, pros30[:, _INTENSITY], active30, fps, pauses="quiet")
    onsets = audio_onsets(pros30[:, _INTENSITY], active30, fps)
    r_o = _timing_corr(t, x_i, x_p, s_o)
    r_oa = _timing_corr(np.ones(n), x_a, x_a, s_o)[0]
    bi_o, bv_o = beat_align_frames(motion_beats(angles, fps), onsets, n, fps)
    reference = {"cca": cca_orig, "jerk": mean_jerk(angles, fps),
                 "jerk_smoothed": mean_jerk(smooth_angles(angles), fps),
                 "speech_speed_corr": r_o[0], "speech_speed_corr_pitch": r_o[1],
                 "beat_align": float(bv_o.sum() / bi_o.sum()) if bi_o.sum() else 0.0,
                 "speech_speed_corr_all": r_oa}
    L = np.linalg.cholesky(cov)
    parts = original_parts(angles, fps)  # the true angles' side of evaluate(), once
    lo, hi = shift_range(pros100.shape[0], recording.prosody_rate, min_shift_s, recording.id)
    need_shift = any(REGISTRY[s].shifted_of for s in systems)
    metrics = {s: [] for s in systems}
    columns = {s: np.zeros((n_draws, n, len(_SYS_COLS))) for s in systems}
    motions = {s: [] for s in systems} if keep_motions else None
    with blas_one_thread():  # thin products: one BLAS thread (module docstring, Speed)
        for d in range(n_draws):
            rng_f, rng_l, rng_m = draw_rng(seed, index, d).spawn(3)
            feats = (redraw_gap_fill(pros100, active100, rng_f) if recording.active is not None
                     else pros100)
            base = dict(models=models, n_frames=n, prosody_rate=recording.prosody_rate,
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
                met = evaluate(angles, motion, prosody=None, fps=fps, cov=cov, parts=parts)
                met["cca"] = fixed_cca(weights, pros30, motion, active30)
                met["cca_gap"] = abs(met["cca"] - cca_orig)
                s_v, _, _ = speech_speed_series(motion, pros30[:, _INTENSITY], active30, fps)
                bi, bv = beat_align_frames(motion_beats(motion, fps), onsets, n, fps)
                r_s = _timing_corr(t, x_i, x_p, s_v)
                r_a = _timing_corr(np.ones(n), x_a, x_a, s_v)[0]
                met.update(speech_speed_corr=r_s[0], speech_speed_gap=abs(r_s[0] - r_o[0]),
                           speech_speed_corr_pitch=r_s[1],
                           speech_speed_gap_pitch=abs(r_s[1] - r_o[1]),
                           beat_align=float(bv.sum() / bi.sum()) if bi.sum() else 0.0,
                           speech_speed_corr_all=r_a, speech_speed_gap_all=abs(r_a - r_oa))
                metrics[s].append({k: met[k] for k in METRICS})
                diff = angles - motion
                _, v, _ = _cca_parts(weights, pros30, motion, active30)
                jk = np.zeros(n)
                jk[:n - 3] = jerk_per_frame(motion, fps)
                columns[s][d] = np.stack([
                    np.linalg.norm(diff, axis=1),
                    np.sqrt(np.sum(np.linalg.solve(L, diff.T) ** 2, axis=0)),
                    jk, m * v, m * v * v, m * u * v,
                    t * s_v, t * s_v * s_v, t * x_i * s_v, t * x_p * s_v, bi, bv,
                    s_v, s_v * s_v, x_a * s_v], axis=1)
                if keep_motions:
                    motions[s].append(motion)
    shared = np.stack([np.ones(n), jv, m, m * u, m * u * u,
                       t, t * x_i, t * x_i * x_i, t * x_p, t * x_p * x_p, x_a, x_a * x_a],
                      axis=1)
    original = np.stack([m * v_o, m * v_o * v_o, m * u * v_o,
                         t * s_o, t * s_o * s_o, t * x_i * s_o, t * x_p * s_o,
                         s_o, s_o * s_o, x_a * s_o], axis=1)
    return CollectedRecording(recording.id, n, metrics, columns, shared, original, reference,
                              motions)


def _timing_corr(t, x_i, x_p, s) -> tuple[float, float]:
    """(r_intensity, r_pitch) of speed s over the mask t, by the same pooled formula as the
    bootstrap (so a recording's value and the pooled one agree on one recording)."""
    c = t.sum()
    if c < 3:                      # no active speech to correlate with: no coupling to score
        return 0.0, 0.0
    r = [float(_corr_from_means(c, (t * x).sum(), (t * x * x).sum(), (t * s).sum(),
                                (t * s * s).sum(), (t * x * s).sum())) for x in (x_i, x_p)]
    return r[0], r[1]


# ---------------------------------------------------------------------------- aggregation


def _corr_from_means(c, mu, muu, mv, mvv, muv):
    eu, ev = mu / c, mv / c
    cov = muv / c - eu * ev
    den = np.sqrt(np.maximum(muu / c - eu ** 2, 0) * np.maximum(mvv / c - ev ** 2, 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, cov / den, 0.0)


def differences(collected: list, systems, *, n_boot: int = 1000, block_s: float = 5.0,
                fps: float = 30.0, seed: int = 0) -> dict:
    """``{"differences": {control: {metric: ...}}, "differences_vs_shifted": {V: {...}},
    "bootstrap": {...}}`` over ``collected`` (:class:`CollectedRecording` list; definitions in
    the module docstring). ``fps``: the frame rate of the columns, for the block length."""
    systems = list(systems)
    k = len(systems)
    ns = len(_SYS_COLS)
    # per recording: every system's (D, T, ns) columns, then the fixed (1, T, nf) ones shared by
    # all draws, side by side (parts: no (D, T, ns·k + nf) copy)
    series = [[c.columns[s] for s in systems]
              + [np.concatenate([c.shared, c.original], axis=1)[None]] for c in collected]
    point, reps = moving_block_bootstrap(series, block=max(1, int(round(block_s * fps))),
                                         n_boot=n_boot, rng=np.random.default_rng([seed, 0xB007]))
    fx = {name: ns * k + i for i, name in enumerate(_FIXED_COLS)}
    col = {s: {name: ns * i + j for j, name in enumerate(_SYS_COLS)} for i, s in enumerate(systems)}

    def gap(M, mask, x, xx, sys_s, sys_ss, sys_xs, o_s, o_ss, o_xs):
        c, mu, muu = M[:, fx[mask]], M[:, fx[x]], M[:, fx[xx]]
        rs = _corr_from_means(c, mu, muu, sys_s, sys_ss, sys_xs)
        ro = _corr_from_means(c, mu, muu, M[:, fx[o_s]], M[:, fx[o_ss]], M[:, fx[o_xs]])
        return np.abs(rs - ro)

    def stat(metric, s):
        j = col[s]

        def f(M):
            if metric == "euclidean":
                return M[:, j["eucl"]] / M[:, fx["one"]]
            if metric == "mahalanobis":
                return M[:, j["maha"]] / M[:, fx["one"]]
            if metric == "jerk":
                return M[:, j["jerk"]] / M[:, fx["jv"]]
            if metric == "beat_align":
                with np.errstate(divide="ignore", invalid="ignore"):
                    b = M[:, j["bi"]]
                    return np.where(b > 0, M[:, j["bv"]] / b, 0.0)
            if metric == "cca_gap":
                return gap(M, "m", "mu", "muu", M[:, j["mv"]], M[:, j["mvv"]], M[:, j["muv"]],
                           "o_mv", "o_mvv", "o_muv")
            if metric == "speech_speed_gap":
                return gap(M, "t", "ti", "tii", M[:, j["ts"]], M[:, j["tss"]], M[:, j["tis"]],
                           "o_ts", "o_tss", "o_tis")
            if metric == "speech_speed_gap_pitch":
                return gap(M, "t", "tp", "tpp", M[:, j["ts"]], M[:, j["tss"]], M[:, j["tps"]],
                           "o_ts", "o_tss", "o_tps")
            if metric == "speech_speed_gap_all":
                return gap(M, "one", "ai", "aii", M[:, j["as"]], M[:, j["ass"]], M[:, j["ais"]],
                           "o_as", "o_ass", "o_ais")
            raise ParameterError(f"no pooled statistic for metric {metric!r}")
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
                                     for k in _REFERENCES}}
    return out


def _check(recordings, n_draws, systems):
    if not recordings:
        raise ParameterError("no test recordings to evaluate: the manifest needs a `split: test` one")
    unknown = [s for s in systems if s not in REGISTRY]
    if unknown:
        raise ParameterError(f"unknown systems {unknown}: choose from {list(REGISTRY)}")
    if not isinstance(n_draws, (int, np.integer)) or n_draws < 1:
        raise ParameterError(f"n_draws={n_draws} must be at least 1")


# ---------------------------------------------------------------------------- Table 1


def evaluate_folds(folds: list, *, n_draws: int = 10, seed: int = 0, method: str = "sample",
                   systems=None, n_boot: int = 1000, block_s: float = 5.0,
                   min_shift_s: float = 10.0, keep_motions: bool = False) -> dict:
    """Every system on the held-out recordings of every fold, pooled; see the module docstring.

    Each fold's recordings are synthesised with that fold's models, and its fixed CCA weights
    are fitted on that fold's training recordings at that fold's ``models.fps``. Test
    recordings are numbered across folds in order (the ``index`` of :func:`draw_rng`).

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
    with blas_one_thread():  # thin products: one BLAS thread (module docstring, Speed)
        return _evaluate_folds(folds, n_draws, seed, method, systems, n_boot, block_s,
                               min_shift_s, keep_motions)


def _evaluate_folds(folds, n_draws, seed, method, systems, n_boot, block_s, min_shift_s,
                    keep_motions) -> dict:
    collected, per_fold, index = [], [], 0
    for f in folds:
        weights = fit_fixed_cca_weights(f.train, fps=f.models.fps)
        fold_c = []
        for rec in f.test:
            fold_c.append(collect_system_draws(
                f.models, rec, index=index, weights=weights, systems=systems, n_draws=n_draws,
                seed=seed, method=method, min_shift_s=min_shift_s, keep_motions=keep_motions))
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
