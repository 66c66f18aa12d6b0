"""§2.2 on many recordings at once: :func:`extract_prosody` over a corpus, on every CPU.

Praat's ``To Pitch (ac)`` holds Python's GIL while it runs (it is ~70–85 % of the CPU time of
:func:`extract_prosody`), so Python threads do not help; :func:`extract_prosody_many` runs one
recording per worker *process* instead (:class:`concurrent.futures.ProcessPoolExecutor`).
Praat itself spreads ``To Pitch (ac)`` over the CPUs it sees (Praat 6.1.38: 0.47 CPU s in 0.26 s
of wall on 10 min of noise, 2 CPUs), and this Praat offers no command to turn that off, so each
worker's pitch runs on two threads beside the other worker's. Measured (session 15, 2 CPUs, the
demo at 4 × 7, 14 and 28 min, two rounds): the workers take the same CPU seconds as one process
(38.3–38.6 s at 4 × 28 min both ways) and 5–12 % less wall time (20.1–20.4 s against 22.7–22.8 s),
so the workers stay.

Choices, written here once:

* **Same numbers as one process.** Each recording gets its own generator and nothing is shared
  between recordings, so the features are bit-identical to calling :func:`extract_prosody` on
  each in turn with the same generators (the test checks it). A worker receives a *copy* of its
  recording's generator: with ``n_jobs > 1`` the caller's generators are not advanced, with one
  job they are (as :func:`extract_prosody` does); pass a fresh generator per recording and do not
  reuse it, and the difference never shows.
* **How workers start.** Forked when this process runs no other Python thread (a script, also
  after its fits, whose thread pools have ended): a forked worker starts at once. Spawned
  otherwise (a notebook kernel runs its own threads, which a forked child would inherit
  half-way): a spawned worker imports this package (~0.3 s of CPU) and the caller's main
  *script*, if it is one (the bench's main script costs 2.9 s per worker to import, which made
  the prosody step slower with workers than without). The native pools (OpenBLAS, torch) carry
  fork handlers, and Praat's pitch threads live only while ``To Pitch (ac)`` runs.
* **When to use processes** (``n_jobs=None``): with at least two recordings and at least
  :data:`PARALLEL_MIN_AUDIO_S` seconds of audio in all. Below that the workers' start costs more
  than it saves (pitch runs at ~0.15 CPU s per minute of speech on the bench's box, a worker's
  start ~0.5 s), which is the case for the demo and smoke corpora. Workers: at most
  :func:`~analysis.core.threads.available_cpus` and at most one per recording.
* **Warnings and errors arrive as from one process.** A worker records the warnings of its
  recording (a clipped file, a fallback pitch range) and the parent re-emits them, recording by
  recording, in order; the first recording (in input order) that fails raises its own error
  (:class:`~analysis.core.errors.AudioError` naming the file), after the others have finished.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import warnings
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Sequence

import numpy as np

from analysis.core.errors import FeatureError
from analysis.core.threads import available_cpus
from analysis.corpus.io import wav_info
from analysis.features.prosody.container import ProsodyFeatures
from analysis.features.prosody.extract import extract_prosody

__all__ = ["PARALLEL_MIN_AUDIO_S", "extract_prosody_many"]

#: Audio (seconds, all recordings together) from which ``n_jobs=None`` uses worker processes.
PARALLEL_MIN_AUDIO_S = 600.0


def _duration_s(audio: Any, sr: float | None) -> float:
    """Length of one input in seconds (a wav header, or an array's size); 0 when unknown."""
    if isinstance(audio, (str, os.PathLike)):
        try:
            return wav_info(audio).duration
        except Exception:  # an unreadable file: extract_prosody names it when it is read
            return 0.0
    if sr:
        return float(np.size(audio)) / float(sr)
    return 0.0


def _one(audio: Any, sr: float | None, rng, params: dict) -> tuple[Any, list, BaseException | None]:
    """A worker's job: the features of one recording, the warnings it raised, or its error."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            pf = extract_prosody(audio, sr=sr, rng=rng, **params)
        except Exception as exc:  # re-raised in the parent, in input order
            return None, [(w.category, str(w.message)) for w in caught], exc
    return pf, [(w.category, str(w.message)) for w in caught], None


def extract_prosody_many(audios: Sequence[Any], rngs: Sequence[np.random.Generator] | None = None,
                         *, sr: float | None = None, n_jobs: int | None = None,
                         **params: Any) -> list[ProsodyFeatures]:
    """:func:`extract_prosody` of every recording, in worker processes where that is faster.

    Parameters
    ----------
    audios : sequence of (path or ndarray)
        The recordings (arrays share the rate ``sr``).
    rngs : sequence of numpy.random.Generator, optional
        One generator per recording (its gap fill); default ``default_rng(0)`` for each, as
        :func:`extract_prosody` does without ``rng``.
    n_jobs : int, optional
        Worker processes; ``1`` runs in this process. Default: see the module docstring
        (processes from :data:`PARALLEL_MIN_AUDIO_S` seconds of audio on).
    **params
        The parameters of :func:`extract_prosody`, the same for every recording.

    Returns
    -------
    list of ProsodyFeatures, in the order of ``audios``; identical for every ``n_jobs``.

    Raises
    ------
    FeatureError
        ``rngs`` of another length than ``audios``, or ``n_jobs < 1``.
    AudioError, FeatureError
        The first recording (in input order) that :func:`extract_prosody` refuses.
    """
    audios = list(audios)
    rngs = [np.random.default_rng(0) for _ in audios] if rngs is None else list(rngs)
    if len(rngs) != len(audios):
        raise FeatureError(f"extract_prosody_many: {len(rngs)} generator(s) for {len(audios)} "
                           "recording(s); pass one rng per recording")
    if n_jobs is not None and int(n_jobs) < 1:
        raise FeatureError(f"n_jobs={n_jobs} must be ≥ 1 (1 runs in this process)")
    if n_jobs is None:
        total = sum(_duration_s(a, sr) for a in audios)
        n_jobs = available_cpus() if len(audios) > 1 and total >= PARALLEL_MIN_AUDIO_S else 1
    n_jobs = min(int(n_jobs), max(1, len(audios)))
    if n_jobs == 1:
        return [extract_prosody(a, sr=sr, rng=g, **params) for a, g in zip(audios, rngs)]
    fork = threading.active_count() == 1 and "fork" in multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if fork else "spawn")
    with ProcessPoolExecutor(max_workers=n_jobs, mp_context=ctx) as pool:
        done = list(pool.map(_one, audios, [sr] * len(audios), rngs, [params] * len(audios)))
    for _, caught, exc in done:  # each recording's warnings, in order, as one process would
        for category, message in caught:
            warnings.warn(message, category, stacklevel=2)
        if exc is not None:  # the first refused recording stops it, as in one process
            raise exc
    return [pf for pf, _, _ in done]
