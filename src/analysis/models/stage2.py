"""Stage II of §3.2 and the §5 baseline over Stage-I labels.

Γ_gp: discrete two-stream parallel HMM, M = 6 branches × N = 4 states, over the joint label
stream ℓ^gp_k = [ℓ^g_k, ℓ^p_k], stream weights κ_g = κ_p = 1 (eq. 8). The IOHMM baseline of §5
has 24 fully connected states mapping prosody labels to gesture labels. Notebook
``03_stage2_joint`` is a thin story over this module.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any, Mapping, Sequence

import numpy as np

from analysis.core.errors import ModelError
from analysis.core.threads import blas_one_thread
from analysis.hmm.em import thread_count
from analysis.hmm.iohmm import IOHMM
from analysis.hmm.parallel import ParallelHMM
from analysis.core.labels import runs_to_segments
from analysis.models.stage1 import hmm_fit_kwargs

__all__ = ["JOINT_DEFAULTS", "IOHMM_DEFAULTS", "joint_label_stream", "train_joint_model",
           "train_iohmm", "train_stage2", "label_statistics"]

JOINT_DEFAULTS = dict(n_branches=6, n_states=4)
#: IOHMM baseline of §5: 24 fully connected states.
IOHMM_DEFAULTS = dict(n_states=24)


def joint_label_stream(gesture_labels: np.ndarray, prosody_labels: np.ndarray) -> np.ndarray:
    """ℓ^gp_k = [ℓ^g_k, ℓ^p_k] as an int array (n_frames, 2) (§3.2)."""
    g = np.asarray(gesture_labels, dtype=np.int64)
    p = np.asarray(prosody_labels, dtype=np.int64)
    if g.shape != p.shape or g.ndim != 1:
        raise ModelError(f"gesture and prosody label streams must be 1-D and equally long, got "
                         f"{g.shape} and {p.shape}: bring prosody labels to the gesture rate first")
    return np.stack([g, p], axis=1)


def train_joint_model(joint_streams: Sequence[np.ndarray], *, n_gesture: int, n_prosody: int,
                      n_branches: int = 6, n_states: int = 4, stream_weights=(1.0, 1.0),
                      n_init: int = 3, max_iter: int = 100, tol: float = 1e-4, random_state=0,
                      backend: str | None = None, n_jobs: int | None = None) -> ParallelHMM:
    """Fit Γ_gp, the discrete two-stream parallel HMM of §3.2, on ℓ^gp streams (n_frames, 2).

    Choice: the fit runs with BLAS on one thread (:func:`~analysis.core.threads.blas_one_thread`):
    its products are frames × a few symbols, too thin for BLAS's threads, which cost more to wake
    than they save (paper-scale demo, 2 cores under load: 4.5 → 1.7 CPU s; ``bench/README.md``,
    Pipeline). The E-step's own threads are not BLAS's and are unchanged (``n_jobs``: their
    number, which changes no result).
    """
    model = ParallelHMM(n_branches, n_states, emission="categorical",
                        n_symbols=[n_gesture, n_prosody], stream_weights=list(stream_weights),
                        **hmm_fit_kwargs(n_init, max_iter, tol, random_state, backend,
                                         n_jobs=n_jobs))
    with blas_one_thread():
        return model.fit(list(joint_streams))


def train_iohmm(prosody_labels: Sequence[np.ndarray], gesture_labels: Sequence[np.ndarray], *,
                n_prosody: int, n_gesture: int, n_states: int = 24, n_init: int = 3,
                max_iter: int = 100, tol: float = 1e-4, random_state=0) -> IOHMM:
    """Fit the IOHMM baseline of §5: prosody labels in, gesture labels out (30 fps)."""
    model = IOHMM(n_states=n_states, n_inputs=n_prosody, n_outputs=n_gesture, n_init=n_init,
                  max_iter=max_iter, tol=tol, random_state=random_state)
    return model.fit(list(prosody_labels), list(gesture_labels))


def train_stage2(joint_streams: Sequence[np.ndarray], prosody_labels: Sequence[np.ndarray],
                 gesture_labels: Sequence[np.ndarray], *, n_gesture: int, n_prosody: int,
                 joint: Mapping[str, Any] | None = None, iohmm: Mapping[str, Any] | None = None,
                 n_jobs: int | None = None) -> tuple[ParallelHMM, IOHMM]:
    """Γ_gp and the IOHMM baseline of the same labels, fitted side by side: ``(gamma_gp, iohmm)``.

    The same models, bit for bit, as :func:`train_joint_model` ``(joint_streams, **joint)`` and
    :func:`train_iohmm` ``(prosody_labels, gesture_labels, **iohmm)`` one after the other (both
    with the given ``n_gesture`` / ``n_prosody``), only sooner: the IOHMM's recursions (one
    thread, numba kernels that release the GIL) run on a thread of their own beside Γ_gp's fit,
    which keeps the other E-step threads. Choice, as :func:`analysis.models.stage1.train_stage1`:
    side by side whenever the E-step may use two threads or more (``n_jobs``, else
    ``$ANALYSIS_HMM_THREADS``, else the CPUs this process may use) and Γ_gp uses the numba
    backend, one after the other otherwise. Both fits run with BLAS on one thread (as Γ_gp always
    does, :func:`train_joint_model`; the IOHMM's fit does no BLAS product that threads would
    change). A failure in either fit is raised after both have ended, Γ_gp's first; the models
    carry ``n_jobs`` as given here.
    """
    j_kw, i_kw = dict(joint or {}), dict(iohmm or {})
    if "n_jobs" in j_kw:
        raise ModelError("train_stage2: give n_jobs once, as train_stage2(n_jobs=...), not in "
                         "the joint arguments")
    threads = thread_count("numba", n_jobs) if j_kw.get("backend") in (None, "numba") else 1

    def fit_joint(jobs):
        return train_joint_model(joint_streams, n_gesture=n_gesture, n_prosody=n_prosody,
                                 n_jobs=jobs, **j_kw)

    def fit_iohmm():
        return train_iohmm(prosody_labels, gesture_labels, n_prosody=n_prosody,
                           n_gesture=n_gesture, **i_kw)

    if threads < 2:
        return fit_joint(n_jobs), fit_iohmm()
    with blas_one_thread(), ThreadPoolExecutor(2, thread_name_prefix="stage2") as pool:
        fj, fi = pool.submit(fit_joint, threads - 1), pool.submit(fit_iohmm)
        errors = [f.exception() for f in (fj, fi)]
    for exc in errors:
        if exc is not None:
            raise exc
    gamma_gp = fj.result()
    gamma_gp.n_jobs = None if n_jobs is None else int(n_jobs)  # the fit's threads only
    return gamma_gp, fi.result()


def label_statistics(gesture_labels: Sequence[np.ndarray], n_labels: int) -> dict:
    """Segment statistics of the training gesture labels, for the ``random_labels`` control.

    Returns
    -------
    dict
        ``first`` (n_labels,) first-segment label frequencies, ``transitions`` (n_labels, n_labels)
        segment-to-segment label transition frequencies (row-normalised, additive smoothing 0.5),
        ``durations`` — per label the list of observed segment lengths in frames.
    """
    first = np.full(n_labels, 0.5)
    trans = np.full((n_labels, n_labels), 0.5)
    np.fill_diagonal(trans, 0.0)  # consecutive segments have different labels by construction
    durations: list[list[int]] = [[] for _ in range(n_labels)]
    for lab in gesture_labels:
        segs = runs_to_segments(lab)
        if not segs:
            continue
        first[segs[0][2]] += 1
        for (a, b, m) in segs:
            durations[m].append(int(b - a))
        for (_, _, m1), (_, _, m2) in zip(segs[:-1], segs[1:]):
            trans[m1, m2] += 1
    all_d = [d for ds in durations for d in ds] or [30]
    durations = [ds or list(all_d) for ds in durations]
    return {"first": (first / first.sum()).tolist(),
            "transitions": (trans / trans.sum(axis=1, keepdims=True)).tolist(),
            "durations": durations}


