"""EM of the parallel HMM Λ (§3.1): the E- and M-step over ``(params, data, bounds)``.

One object, :class:`EM`, holds what the steps need besides the parameters — the folded topology
(:class:`analysis.hmm.topology.ParallelTopology`), the emission component
(:mod:`analysis.hmm.emissions`), the inference backend, the end rule, the convergence tolerance and
the fit's threads — so that the starts (:mod:`analysis.hmm.init`), the merge–split moves
(:mod:`analysis.hmm.moves`) and the restarts (:mod:`analysis.hmm.restarts`) take it as an argument
and never import the estimator (:mod:`analysis.hmm.parallel`).

The arguments every step shares:

``params`` : dict
    ``selfloop`` (K,) self-loop probabilities a_k, ``entry`` (M,) the branch-entry distribution π,
    and the emission component's parameters (Gaussian ``mu``, ``cov`` in standardised coordinates;
    categorical ``B``, a list of (K, V_s) tables).
``data`` : dict
    The fit-time precomputations of the training frames (``emission.prepare(X)``).
``bounds`` : ndarray, shape (n_sequences + 1,), int64
    Sequence i holds frames ``bounds[i]:bounds[i + 1]`` of the concatenated data.

A *run* (the EM state of one restart or move candidate) is a dict with ``params``, ``stats`` (the
last E-step's sufficient statistics), ``monitor`` (total log-likelihood after each M-step, entry 0
the initial model), ``converged`` and ``reinit`` (iterations preceded by a dead-state re-seeding).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor, as_completed

import numpy as np

from analysis.core.threads import available_cpus, blas_one_thread
from analysis.hmm.backends.numba_backend import ScratchOverwritten

__all__ = ["EM", "DEAD", "log_edges", "map_in_order", "row_mapper", "thread_count"]

#: a state whose expected occupancy falls below this many frames is re-initialised
DEAD = 1e-3
#: released γ arrays an :class:`EM` keeps for its later E-steps (:meth:`EM.release`)
SPARE_GAMMAS = 2


def thread_count(backend: str, n_jobs: int | None) -> int:
    """Threads of the E-step: ``n_jobs``, else ``$ANALYSIS_HMM_THREADS`` when set (parameter sweeps
    run one cell per core with it set to 1), else the CPUs this process may use
    (:func:`analysis.core.threads.available_cpus`: affinity and cgroup quota included); 1 for
    non-numba backends."""
    if backend != "numba":
        return 1
    if n_jobs is not None:
        return n_jobs
    cap = os.environ.get("ANALYSIS_HMM_THREADS", "").strip()  # set by analysis.workflow.sweep's workers
    return int(cap) if cap.isdigit() and int(cap) > 0 else available_cpus()


def map_in_order(fn, items, jobs: int, pool=None) -> list:
    """``[fn(i) for i in items]`` on ``jobs`` threads (``pool`` when given, else a temporary one), in order."""
    if jobs <= 1 or len(items) <= 1:
        return [fn(i) for i in items]
    if pool is not None:
        return list(pool.map(fn, items))
    with ThreadPoolExecutor(jobs) as tmp:
        return list(tmp.map(fn, items))


def row_mapper(jobs: int, pool=None):
    """``mapper(fn, T)`` running ``fn((a, b))`` over ``jobs`` contiguous row blocks, or None (1 thread)."""
    if jobs == 1:
        return None

    def mapper(fn, T):
        cuts = np.linspace(0, T, jobs + 1).astype(np.int64)  # row blocks of out are contiguous
        map_in_order(fn, list(zip(cuts[:-1], cuts[1:])), jobs, pool)
    return mapper


def log_edges(topology, end: str, selfloop, entry):
    """``(log_a, log_start, log_end)`` of the folded topology under the end rule ``end``
    (``"censored"``: a sequence may end in any state with weight 1)."""
    log_a, log_start, log_end = topology.log_edge_probs(selfloop, entry)
    if end == "censored":
        log_end = np.zeros_like(log_end)
    return log_a, log_start, log_end


class EM:
    """The E- and M-step of one fit (Baum–Welch over the folded topology).

    Parameters
    ----------
    topology : ParallelTopology
        M branches × N states.
    emission : GaussianEmission or CategoricalEmission
        The emission component; its parameters are set to each E-step's ``params``.
    backend : module
        The inference backend (:func:`analysis.hmm.backends.get_backend`).
    backend_name : str
        Its name (``"numba"`` runs forward and backward passes as separate tasks).
    end : {"censored", "final"}
        The end rule (see :class:`analysis.hmm.parallel.ParallelHMM`).
    tol : float
        Convergence threshold on the per-frame log-likelihood gain (nats/frame).
    jobs : int
        Threads (:func:`thread_count`); results are identical for every value.
    pool : ThreadPoolExecutor, optional
        The fit's thread pool (one for the whole fit).

    Memory (issue 23): a run owns its statistics, and each E-step of :meth:`run` writes its γ
    over the γ its M-step has just read. The γ of a run that is done with (a restart screened
    out, a move candidate that lost: :meth:`release`) is kept, up to :data:`SPARE_GAMMAS` of
    them, and the next E-step that needs a new (T, K) array takes it. So a fit touches a few
    (T, K) arrays, not one per run: on a VM whose host takes back the memory a guest frees
    (virtio-balloon free page reporting, as on the Firecracker boxes of ``bench/README.md``), the
    first write to a fresh array costs ~4 ms per MB, and at 112 minutes of speech one fresh γ of
    Λ_p (100 MB) made its E-step 1.7–2.3× slower.
    """

    def __init__(self, topology, emission, backend, *, backend_name: str, end: str, tol: float,
                 jobs: int = 1, pool=None):
        self.topology = topology
        self.emission = emission
        self.backend = backend
        self.backend_name = backend_name
        self.end = end
        self.tol = tol
        self.jobs = jobs
        self.pool = pool
        self._spare = []  # (T, K) γ arrays of released runs, for the next E-step (release)

    # ---- shapes and helpers
    @property
    def n_branches(self) -> int:
        return self.topology.n_branches

    @property
    def n_states(self) -> int:
        return self.topology.n_states

    @property
    def n_total(self) -> int:
        return self.topology.n_total

    def map(self, fn, items) -> list:
        """``[fn(i) for i in items]`` on the fit's threads, in order."""
        return map_in_order(fn, items, self.jobs, self.pool)

    def log_edges(self, selfloop, entry):
        return log_edges(self.topology, self.end, selfloop, entry)

    def log_b(self, X, cols=None, data=None) -> np.ndarray:
        """log P(x_t | k), shape (T, K), of the emission component's current parameters; ``data`` =
        fit-time precomputations of the same X (Gaussian: the result is written into the fit's
        buffer ``data["_log_b"]``, valid until the next such call)."""
        return self.emission.log_density(X, cols, data, mapper=row_mapper(self.jobs, self.pool))

    def log_b_rows(self, data, a, b) -> np.ndarray:
        """log P(x_t | k) of the fit's frames a..b−1 under the current parameters, a fresh array."""
        return self.emission.rows(data, a, b)

    def release(self, run) -> None:
        """``run`` is done with: its statistics are dropped and their γ kept (up to
        :data:`SPARE_GAMMAS`) for a later E-step to write into. Nothing may read that γ again."""
        stats = run.pop("stats", None)
        gamma = None if stats is None else stats.get("gamma")
        if isinstance(gamma, np.ndarray) and len(self._spare) < SPARE_GAMMAS \
                and not any(g is gamma for g in self._spare):
            self._spare.append(gamma)

    def _gamma_out(self, shape, gamma):
        """The (T, K) float64 array an E-step writes its γ into: ``gamma`` when it fits, else a
        released one of that shape, else a new one."""
        ok = lambda g: g.shape == shape and g.dtype == np.float64 and g.flags.c_contiguous  # noqa: E731
        if gamma is not None and ok(gamma):
            return gamma
        for i, g in enumerate(self._spare):
            if ok(g):
                return self._spare.pop(i)
        return np.empty(shape)

    # ---- E-step
    def _forward_then_backward(self, fw, spans, data):
        """Numba backend: forward passes, each sequence's backward pass queued as soon as its forward
        pass is done, so that with more sequences than threads the backward passes fill the threads
        left idle (3 sequences on 2 threads: ≈ 2 F + B instead of 2 (F + B)). In sequence order.

        Gaussian: each backward task also forms its sequence's share γᵀ Z of the M-step product
        (single-threaded BLAS, while the other threads still run passes); results are
        ``(log_lik, gamma, xi, moments or None)``."""
        Z = data.get("Z")  # the Gaussian M-step design (absent for categorical data)
        jobs = self.jobs

        def backward(state, ab):
            ll, g, x = self.backend.backward_pass(state)
            return ll, g, x, (None if Z is None else g.T @ Z[ab[0]:ab[1]])

        if jobs <= 1 or len(spans) <= 1:
            return [backward(fw(ab), ab) for ab in spans]
        pool = self.pool
        tmp = ThreadPoolExecutor(jobs) if pool is None else None
        ex = pool if pool is not None else tmp
        try:
            fwd = {ex.submit(fw, ab): i for i, ab in enumerate(spans)}
            bwd = [None] * len(spans)
            for fut in as_completed(fwd):
                i = fwd[fut]
                bwd[i] = ex.submit(backward, fut.result(), spans[i])
            return [b.result() for b in bwd]
        finally:
            if tmp is not None:
                tmp.shutdown()

    def e_step(self, params, data, bounds, gamma=None):
        """Forward–backward over every sequence: ``(total log-likelihood, stats)`` with ``stats`` =
        ``gamma`` (T, K) posterior occupancies, ``xi`` (E,) expected edge counts, ``start`` / ``end``
        (K,) occupancies of first / last frames, ``params`` and (Gaussian) ``moments`` γᵀZ.

        ``gamma``: a (T, K) float64 array to write the posteriors into (every entry is
        overwritten), e.g. the γ of an earlier E-step that nothing reads any more (:meth:`run`);
        None: a released run's γ (:meth:`release`), else a new array."""
        self.emission.set_params(params)
        src, dst = self.topology.edges
        log_a, log_start, log_end = self.log_edges(params["selfloop"], params["entry"])
        log_b = self.log_b(data["X"], data=data)
        gamma = self._gamma_out(log_b.shape, gamma)
        K = log_b.shape[1]
        xi = np.zeros(len(src))
        start = np.zeros(K)
        end = np.zeros(K)
        total = 0.0
        spans = list(zip(bounds[:-1], bounds[1:]))
        backend = self.backend
        if self.backend_name == "numba":
            # γ straight into its rows of the (T, K) array; log_b, dead after the forward pass,
            # is the scratch space (no further (T, K) allocation)
            def fw(ab):
                try:
                    return backend.forward_pass(
                        log_b[ab[0]:ab[1]], src, dst, log_a, log_start, log_end,
                        out=gamma[ab[0]:ab[1]], work=log_b[ab[0]:ab[1]])
                except ScratchOverwritten:  # rare: the log-space fallback needs this sequence's log_b again
                    fresh = self.log_b_rows(data, ab[0], ab[1])
                    return backend.forward_pass(fresh, src, dst, log_a, log_start, log_end,
                                                out=gamma[ab[0]:ab[1]])
            with blas_one_thread():
                results = self._forward_then_backward(fw, spans, data)
        else:
            fb = lambda ab: (*backend.forward_backward(log_b[ab[0]:ab[1]], src, dst, log_a, log_start,
                                                        log_end), None)
            results = self.map(fb, spans)
        moments = None
        for (a, b), (ll, g, x, mom) in zip(spans, results):  # summed in sequence order: same for any n_jobs
            if mom is not None:
                moments = mom if moments is None else moments + mom
            total += ll
            if self.backend_name != "numba":
                gamma[a:b] = g
            xi += x
            start += g[0]
            end += g[-1]
        # the parameters are kept for the rare dead-state re-initialisation (it recomputes log_b)
        return total, {"gamma": gamma, "xi": xi, "start": start, "end": end, "params": params,
                       "moments": moments}

    # ---- M-step
    def m_step_transitions(self, params, stats):
        """``(selfloop, entry)`` from the E-step's expected counts (stay / leave per state; π from
        sequence starts and re-entries); exits at the end count only under ``end="final"``."""
        topo = self.topology
        M, K = self.n_branches, self.n_total
        xi = stats["xi"]
        stay = xi[:K]
        leave = np.zeros(K)
        leave[~topo.is_last] = xi[topo.advance_slice]
        R = xi[topo.reentry_slice].reshape(M, M)
        leave[topo.last_states] = R.sum(1) + (stats["end"][topo.last_states] if self.end == "final" else 0.0)
        den = stay + leave
        selfloop = np.where(den > 0, stay / np.where(den > 0, den, 1.0), params["selfloop"])
        entry_counts = stats["start"][topo.first_states] + R.sum(0)
        entry = entry_counts / entry_counts.sum() if entry_counts.sum() > 0 else params["entry"]
        return selfloop, entry

    def m_step_emission(self, R, data, shrink=False, stats=None):
        """Emission M-step from responsibilities R (T, K) (the component's ``m_step``); ``shrink``
        blends in pooled statistics (first fit from a hard assignment). ``stats``, when given,
        supplies the E-step's Gaussian moments and receives ``stats["Nk"]`` (for :meth:`reinit_dead`)."""
        return self.emission.m_step(R, data, shrink=shrink, stats=stats)

    def reinit_dead(self, params, stats, data, rng) -> int:
        """Re-seed states with < :data:`DEAD` expected frames from the worst-explained frames; returns count."""
        Nk = stats["Nk"] if "Nk" in stats else stats["gamma"].sum(0)
        dead = np.flatnonzero(Nk < DEAD)
        if dead.size == 0:
            return 0
        self.emission.set_params(stats["params"])  # the E-step's model: how well it explained each frame
        best_fit = self.log_b(data["X"], data=data).max(1)
        worst = np.argsort(best_fit)[: max(len(dead), len(best_fit) // 100)]
        picks = rng.choice(worst, size=len(dead), replace=len(worst) < len(dead))
        init_stay = float(np.median(params["selfloop"]))
        for k, t in zip(dead, picks):
            params["selfloop"][k] = init_stay
            self.emission.reseed(params, k, t, data, rng)
        # a branch blocked by a self-loop of exactly 1 would keep the states behind it dead
        params["selfloop"] = np.minimum(params["selfloop"], 1.0 - 1e-6)
        return len(dead)

    # ---- runs
    def start(self, params, data, bounds) -> dict:
        """A run's EM state after the E-step of its initial model (``monitor`` entry 0)."""
        ll, stats = self.e_step(params, data, bounds)
        return {"params": params, "stats": stats, "monitor": [ll], "converged": False, "reinit": []}

    def run(self, run, data, bounds, rng, until) -> dict:
        """Continue EM on ``run`` (in place) until ``until`` M-steps in all or convergence.

        The run owns its statistics (:meth:`start`, an earlier call): each E-step writes its γ over
        the γ of the statistics before it, which the M-step has just read, from this call's first
        E-step on. A caller that needs a run's γ after continuing it copies it first. Choice
        (issue 23): a fresh (T, K) array per iteration was 100 MB for Λ_p at 112 minutes of
        speech, faulted in and zeroed at every iteration (the pass that first writes it,
        ``_shift_rows``, grew 4.4× from 14 to 28 minutes per recording: bench/README.md, "E-step
        at scale"); until session 19 the first E-step of each call still took a fresh one (the
        second E-step of every fit and continuation: 1.7–2.3× slower than the others at 112
        minutes on the Firecracker box). The values are the same bits."""
        n_frames = bounds[-1]
        params, stats, monitor = run["params"], run["stats"], run["monitor"]
        for it in range(len(monitor), until + 1):
            if run["converged"]:
                break
            selfloop, entry = self.m_step_transitions(params, stats)
            params = {"selfloop": selfloop, "entry": entry}
            params.update(self.m_step_emission(stats["gamma"], data, stats=stats))
            revived = self.reinit_dead(params, stats, data, rng)
            if revived:
                run["reinit"].append(it)
            ll, stats = self.e_step(params, data, bounds, gamma=stats["gamma"])
            monitor.append(ll)
            if not revived and (monitor[-1] - monitor[-2]) < self.tol * n_frames:
                run["converged"] = True
        run["params"], run["stats"] = params, stats
        return run
