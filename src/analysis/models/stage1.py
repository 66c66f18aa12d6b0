"""Stage I of §3.1 over a corpus: Λ_g and Λ_p, and the prosody labels at the gesture rate.

Λ_g: gesture parallel HMM, M = 5 branches × N = 10 states, Gaussian emissions over
f^g = [θ, φ, ψ, Δθ, Δφ, Δψ] at the pose frame rate (30 fps in the paper; always the rate read
from the pose files, :func:`gesture_rate`); Λ_p: prosody parallel HMM, M = 5 × N = 5, over
f^p = [P, ΔP, I] at 100 Hz. Each stream's Viterbi segmentation gives frame labels (eq. 6); the
prosody labels are then brought to that frame rate (:func:`analysis.features.prosody.to_gesture_rate`,
nearest 100 Hz frame to each video instant). Notebook ``02_stage1_patterns`` is a thin story over
this module.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any, Mapping, Sequence

import numpy as np

from analysis.core.errors import ModelError
from analysis.features.gesture import gesture_features
from analysis.features.prosody import to_gesture_rate
from analysis.hmm.em import thread_count
from analysis.hmm.parallel import ParallelHMM

__all__ = ["GESTURE_DEFAULTS", "PROSODY_DEFAULTS", "FPS_TOLERANCE", "gesture_rate",
           "train_gesture_model", "train_prosody_model", "train_stage1",
           "prosody_labels_at_gesture_rate", "hmm_fit_kwargs"]

#: Λ_g of §3.1 / §5: 5 branches of 10 states (minimum gesture ≈ 1/3 s at 30 fps).
GESTURE_DEFAULTS = dict(n_branches=5, n_states=10, covariance="full")
#: Λ_p of §3.1 / §5: 5 branches of 5 states.
PROSODY_DEFAULTS = dict(n_branches=5, n_states=5, covariance="full")
#: Γ_gp of §3.2: 6 branches of 4 states, κ_g = κ_p = 1.

def hmm_fit_kwargs(n_init: int, max_iter: int, tol: float, random_state, backend: str | None,
                   n_screen: int | None = None, n_jobs: int | None = None) -> dict:
    """ParallelHMM's fit arguments; ``backend`` / ``n_screen`` / ``n_jobs`` None: ParallelHMM's
    defaults (``n_screen`` 8: the restarts screened by 8 EM iterations, the best run to the end;
    ``n_screen >= max_iter`` runs every restart to the end, to see how often the optimum is found;
    ``n_jobs``: the E-step's threads, which change no result)."""
    kw = dict(n_init=n_init, max_iter=max_iter, tol=tol, random_state=random_state)
    if backend is not None:
        kw["backend"] = backend
    if n_screen is not None:
        kw["n_screen"] = n_screen
    if n_jobs is not None:
        kw["n_jobs"] = n_jobs
    return kw


#: Largest relative difference between two recordings' pose frame rates that still counts as one
#: rate (29.97 vs 30 fps differ by 0.1 %; 25 vs 30 fps by 17 %).
FPS_TOLERANCE = 2e-3


def _one_rate(rates: Sequence[float], names: Sequence[str], what: str) -> float:
    """The common frame rate of ``rates`` (their median), or ModelError listing them."""
    r = np.asarray([float(v) for v in rates], dtype=np.float64)
    if r.size == 0:
        raise ModelError(f"{what}: no recordings, so no frame rate")
    if not np.all(np.isfinite(r) & (r > 0)):
        bad = [f"{n}: {v!r}" for n, v in zip(names, rates) if not (np.isfinite(v) and v > 0)]
        raise ModelError(f"{what}: frame rates must be positive numbers (fps), got {', '.join(bad)}")
    ref = float(np.median(r))
    if np.any(np.abs(r - ref) > FPS_TOLERANCE * ref):
        listing = ", ".join(f"{n} {v:g} fps" for n, v in zip(names, r))
        raise ModelError(f"{what}: the pose files have different frame rates ({listing}); Λ_g's "
                         "states, its Δ features and every label stream count frames, so one "
                         "model needs one rate: resample the pose files to one rate (e.g. linear "
                         "interpolation of the angles onto k / fps) before training")
    return ref


def gesture_rate(recordings) -> float:
    """The one pose frame rate (fps) of ``recordings`` (:class:`~analysis.corpus.manifest.Recording`).

    Read from each pose file's ``time`` column (``Recording.pose_fps``), never assumed: a 25 fps
    corpus is trained, labelled and synthesised at 25 fps. Rates within :data:`FPS_TOLERANCE`
    (relative) count as one, and their median is returned.

    Raises
    ------
    ModelError
        A recording without pose, or recordings at different rates (each named with its rate).
    """
    recs = list(recordings)
    missing = [r.id for r in recs if r.pose_fps is None]
    if missing:
        raise ModelError(f"recordings {missing} have no pose, so no gesture frame rate: pass only "
                         "recordings with a pose (train/test)")
    return _one_rate([r.pose_fps for r in recs], [r.id for r in recs], "gesture frame rate")


def train_gesture_model(angles: Sequence[np.ndarray], *, fps: float | Sequence[float],
                        n_branches: int = 5, n_states: int = 10,
                        covariance: str = "full", n_init: int = 3, max_iter: int = 50,
                        tol: float = 1e-4, random_state=0, backend: str | None = None,
                        n_screen: int | None = None, n_jobs: int | None = None) -> ParallelHMM:
    """Fit Λ_g on the training recordings' Euler angles (``n_screen``, ``n_jobs``:
    :func:`hmm_fit_kwargs`).

    Parameters
    ----------
    angles : list of ndarray, shape (n_frames, 3), degrees [pitch, yaw, roll]
        Relative to the speaker's neutral pose (the pose csv convention of the manifests).
    fps : float, or one float per recording
        The pose frame rate, as read from the pose files (:func:`gesture_rate`); required, never
        assumed to be the paper's 30 fps. Several rates must agree (within
        :data:`FPS_TOLERANCE`). The HMM itself counts frames: the Δ features are per frame and a
        branch of N states lasts at least N frames, i.e. N / fps seconds (the paper's N = 10 at
        30 fps is 1/3 s; kept as given at other rates, e.g. 0.4 s at 25 fps, so that the same
        parameters mean the same model). The rate is stored on the model as ``fps_`` so that
        :class:`ModelBundle` can check that the bundle's rate is the one Λ_g was trained at.

    Raises
    ------
    ModelError
        ``fps`` missing, not positive, of another length than ``angles``, or rates that differ.
    """
    angles = list(angles)
    rates = [fps] * len(angles) if np.ndim(fps) == 0 else list(fps)
    if len(rates) != len(angles):
        raise ModelError(f"train_gesture_model: fps has {len(rates)} rates for {len(angles)} "
                         "recordings: pass one rate, or one per recording")
    rate = _one_rate(rates, [f"recording {i}" for i in range(len(rates))],
                     "train_gesture_model(fps=...)")
    feats = [gesture_features(a) for a in angles]
    model = ParallelHMM(n_branches, n_states, emission="gaussian", covariance=covariance,
                        **hmm_fit_kwargs(n_init, max_iter, tol, random_state, backend, n_screen,
                                         n_jobs))
    return model.fit(feats, fps=rate)


def train_prosody_model(features: Sequence[np.ndarray], *, n_branches: int = 5, n_states: int = 5,
                        covariance: str = "full", n_init: int = 3, max_iter: int = 50,
                        tol: float = 1e-4, random_state=0, backend: str | None = None,
                        n_screen: int | None = None, n_jobs: int | None = None) -> ParallelHMM:
    """Fit Λ_p on the training recordings' prosody features f^p (n_frames, 3) at 100 Hz
    (``n_screen``, ``n_jobs``: :func:`hmm_fit_kwargs`)."""
    model = ParallelHMM(n_branches, n_states, emission="gaussian", covariance=covariance,
                        **hmm_fit_kwargs(n_init, max_iter, tol, random_state, backend, n_screen,
                                         n_jobs))
    return model.fit(list(features))


def train_stage1(angles: Sequence[np.ndarray], prosody: Sequence[np.ndarray], *,
                 fps: float | Sequence[float], gesture: Mapping[str, Any] | None = None,
                 prosody_model: Mapping[str, Any] | None = None,
                 n_jobs: int | None = None) -> tuple[ParallelHMM, ParallelHMM]:
    """Λ_g and Λ_p of the same training recordings, fitted side by side: ``(lambda_g, lambda_p)``.

    The same models, bit for bit, as :func:`train_gesture_model` ``(angles, fps=fps, **gesture)``
    followed by :func:`train_prosody_model` ``(prosody, **prosody_model)`` (each fit has its own
    ``random_state`` and the E-step's threads change no result), only sooner: the two fits run on
    two threads, each with half of the E-step threads. Choice: side by side whenever the E-step
    may use two threads or more (``n_jobs``, else ``$ANALYSIS_HMM_THREADS``, else the CPUs this
    process may use: :func:`analysis.hmm.em.thread_count`) and both fits use the numba backend;
    one after the other otherwise (a sweep's one-thread cells). Why: one fit's E-step on two
    threads keeps about 1.7 of two cores busy (the threads wait for each other at every pass of
    every sequence), and one fit on one thread wastes none; two one-thread fits at once finish
    sooner than two two-thread fits in a row (bench/README.md, ``## Pipeline``). A failure in
    either fit is raised after both have ended, Λ_g's first. The models returned carry ``n_jobs``
    as given here (their later decoding, and their saved files, are as after a fit of their own).

    Parameters
    ----------
    angles, fps
        As :func:`train_gesture_model`.
    prosody : list of ndarray (n_frames, 3)
        As :func:`train_prosody_model`'s ``features``.
    gesture, prosody_model : dict, optional
        The other arguments of :func:`train_gesture_model` / :func:`train_prosody_model` (branches,
        states, covariance, n_init, max_iter, tol, random_state, backend, n_screen); ``n_jobs`` in
        them is not allowed (give it here).
    n_jobs : int, optional
        E-step threads of both fits together (see above).
    """
    g_kw, p_kw = dict(gesture or {}), dict(prosody_model or {})
    if "n_jobs" in g_kw or "n_jobs" in p_kw:
        raise ModelError("train_stage1: give n_jobs once, as train_stage1(n_jobs=...), not in "
                         "the gesture / prosody_model arguments")
    numba = all(kw.get("backend") in (None, "numba") for kw in (g_kw, p_kw))
    threads = thread_count("numba", n_jobs) if numba else 1
    if threads < 2:
        return (train_gesture_model(angles, fps=fps, n_jobs=n_jobs, **g_kw),
                train_prosody_model(prosody, n_jobs=n_jobs, **p_kw))
    with ThreadPoolExecutor(2, thread_name_prefix="stage1") as pool:
        fg = pool.submit(train_gesture_model, angles, fps=fps, n_jobs=threads - threads // 2,
                         **g_kw)
        fp = pool.submit(train_prosody_model, prosody, n_jobs=threads // 2, **p_kw)
        errors = [f.exception() for f in (fg, fp)]
    for exc in errors:
        if exc is not None:
            raise exc
    lg, lp = fg.result(), fp.result()
    for m in (lg, lp):  # the threads of the fit only: decoding and saved files as without the split
        m.n_jobs = None if n_jobs is None else int(n_jobs)
    return lg, lp


def prosody_labels_at_gesture_rate(lambda_p: ParallelHMM, features: np.ndarray, n_frames: int,
                                   prosody_rate: float = 100.0, *, fps: float) -> np.ndarray:
    """ℓ^p (eq. 6 on Λ_p's Viterbi path) brought from 100 Hz to ``n_frames`` video frames.

    ``fps`` is the pose frame rate (required: :func:`gesture_rate`, or ``ModelBundle.fps``);
    video frame k takes the 100 Hz label nearest to ``k / fps``.
    """
    labels = lambda_p.branch_labels(features)
    return np.asarray(to_gesture_rate(labels, n_frames=n_frames, src_rate=prosody_rate,
                                      dst_rate=fps, kind="labels"), dtype=np.int64)

