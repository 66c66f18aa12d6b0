"""Restarts of the parallel HMM Λ's EM (§3.1) and their records.

EM on Λ finds a local optimum of the likelihood, and which one depends on the start: a fit runs
``n_init`` restarts, each drawn from its own seed (:func:`restart_seeds`) so that any one of them
can be rerun alone, optionally screens them by short runs (Biernacki, Celeux & Govaert 2003), keeps
the best final log-likelihood and then tries the merge–split moves of :mod:`analysis.hmm.moves`.
Every restart is recorded as plain data (:func:`fit_restarts`, ``ParallelHMM.restarts_``).
Every function takes the fit's :class:`analysis.hmm.em.EM` as ``em``.
"""

from __future__ import annotations

import numpy as np

from analysis.core.errors import ModelError
from analysis.core.rng import as_rng
from analysis.hmm.init import initial_params, restart_method
from analysis.hmm.moves import refine

__all__ = ["fit_given", "fit_restarts", "optimum_hits", "restart_seeds", "start_key"]

_REDRAWS = 10  # draws of a restart whose initial model duplicates an earlier one's


def restart_seeds(random_state, n_init: int) -> list[int]:
    """The seeds of ``n_init`` restarts drawn from ``random_state``.

    With ``n_init == 1`` and an int ``random_state`` the seed is ``random_state`` itself; otherwise
    the seeds are drawn from ``numpy.random.SeedSequence(random_state).spawn(n_init)`` (a Generator
    ``random_state`` supplies the entropy: the same Generator state gives the same seeds)."""
    r = random_state
    if n_init == 1 and isinstance(r, (int, np.integer)) and not isinstance(r, bool):
        return [int(r)]
    if isinstance(r, np.random.Generator):
        r = int(r.integers(2 ** 63))
    elif r is not None and not isinstance(r, (int, np.integer)):
        as_rng(r, name="random_state", error=ModelError)  # raises the clear error
    children = np.random.SeedSequence(r).spawn(n_init)
    return [int(c.generate_state(1, np.uint64)[0] >> np.uint64(1)) for c in children]


def start_key(emission, params, n_branches: int, n_states: int):
    """A permutation-invariant fingerprint of an initial model (its branches' parameters, sorted)."""
    M, N = n_branches, n_states
    rows = np.round(np.concatenate([emission.blocks(params, M), params["selfloop"].reshape(M, N)],
                                   axis=1), 8)
    return tuple(sorted(r.tobytes() for r in rows))


def optimum_hits(restarts) -> int:
    """How many restarts (run to the end) ended at the best final log-likelihood among them,
    within max(1 nat, 1e-5 relative): 1 means the optimum was found once only."""
    finals = [r["ll_final"] for r in restarts if r.get("ll_final") is not None]
    if not finals:
        return 0
    best = max(finals)
    return int(sum(best - v <= max(1.0, 1e-5 * abs(best)) for v in finals))


def fit_restarts(em, data, bounds, seeds, init_method, *, max_iter, n_screen, n_keep, moves=(),
                 n_moves=0, moves_log=None):
    """The restarts of ``seeds``: screening, the best ``n_keep`` continued, the best final kept.

    Restart i starts as :func:`analysis.hmm.init.restart_method` says for ``init_method``. Every
    restart runs ``n_screen`` EM iterations (or to convergence; ``max_iter`` with one restart);
    the ``n_keep`` with the highest log-likelihood after them continue to ``max_iter`` / ``tol``
    (all of them when ``n_screen >= max_iter``); the highest final log-likelihood wins. A restart
    whose initial model equals an earlier one's (same branches in any order) is redrawn from the
    next seed of its own seed sequence, up to 10 times. The kept run then goes through
    :func:`analysis.hmm.moves.refine` when ``moves`` is not empty (its candidates appended to
    ``moves_log``).

    Returns
    -------
    run : dict
        The kept run (``params``, ``monitor``, ``converged``, ``reinit``, ``seed``, ...) with
        ``restarts``: one record per restart, in order (``seed``, ``init``, ``ll_after_screen``,
        ``ll_final`` or None when not continued, ``n_iter``, ``converged``, ``kept``).
    """
    single = len(seeds) == 1
    screen = max_iter if single else min(n_screen, max_iter)
    n_frames = int(bounds[-1])
    runs, keys = [], set()
    for i, seed in enumerate(seeds):  # short runs: every restart gets `screen` EM iterations
        method = restart_method(init_method, i, n_frames, em.n_total)
        for attempt in range(_REDRAWS):
            rng = np.random.default_rng(seed)
            params = initial_params(em, data, bounds, rng, method)
            key = start_key(em.emission, params, em.n_branches, em.n_states)
            if key not in keys:
                break
            seed = int(np.random.SeedSequence([seed, attempt + 1]).generate_state(1, np.uint64)[0] >> np.uint64(1))
        keys.add(key)
        run = em.run(em.start(params, data, bounds), data, bounds, rng, screen)
        run.update(seed=seed, rng=rng, ll_after_screen=float(run["monitor"][-1]), init=method)
        runs.append(run)
        if screen < max_iter:  # a restart already out of the best n_keep can never go on
            ranked = _ranked(runs)
            for i in ranked[max(1, n_keep):]:
                em.release(runs[i])
    order = _ranked(runs)
    # without screening (screen = max_iter) every restart has run to the end: all compete
    keep = order if screen >= max_iter else order[:max(1, min(n_keep, len(runs)))]
    for i in keep:  # only the best n_keep go on
        runs[i] = em.run(runs[i], data, bounds, runs[i]["rng"], max_iter)
    best = max(keep, key=lambda i: (runs[i]["monitor"][-1], -i))
    for i in keep:
        if i != best:
            em.release(runs[i])
    record = []
    for i, run in enumerate(runs):
        record.append({"seed": run["seed"], "init": run["init"], "ll_after_screen": run["ll_after_screen"],
                       "ll_final": float(run["monitor"][-1]) if i in keep else None,
                       "n_iter": len(run["monitor"]) - 1, "converged": bool(run["converged"]),
                       "kept": i == best})
    out = runs[best]
    out.pop("rng")
    if moves:
        out = refine(em, out, data, bounds, np.random.default_rng(out["seed"] + 1),
                     [] if moves_log is None else moves_log,
                     moves=moves, n_moves=n_moves, n_screen=n_screen, max_iter=max_iter)
    out.pop("stats")
    out["restarts"] = record
    return out


def _ranked(runs) -> list[int]:
    """The runs' indices from the best log-likelihood after screening down, ties in run order: a
    run outside the first n_keep of them stays outside as more runs come (they rank after it on
    ties), so its statistics can go (:meth:`analysis.hmm.em.EM.release`, issue 23: a fit then
    holds n_keep + 1 (T, K) γ arrays at once instead of one per restart)."""
    return sorted(range(len(runs)), key=lambda i: -runs[i]["ll_after_screen"])


def fit_given(em, params, data, bounds, random_state, *, max_iter):
    """One EM run from given parameters (a warm start); its record has ``seed = None``.
    ``random_state`` seeds the dead-state re-seeding only."""
    rng = as_rng(random_state, name="random_state", error=ModelError)
    run = em.run(em.start(params, data, bounds), data, bounds, rng, max_iter)
    run.pop("stats")
    run["restarts"] = [{"seed": None, "ll_after_screen": float(run["monitor"][-1]),
                        "ll_final": float(run["monitor"][-1]), "n_iter": len(run["monitor"]) - 1,
                        "converged": bool(run["converged"]), "kept": True}]
    return run
