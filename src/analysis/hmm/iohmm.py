"""Input-output HMM: the baseline that replaces Γ_gp in the paper's evaluation (§5).

Sargin et al. (ICASSP 2007, §5) compare their joint gesture–prosody model Γ_gp with an
input-output HMM (Bengio & Frasconi 1996) as used by Li & Shum (IEEE Trans. Multimedia 8(3), 2006)
for audio-to-visual mapping: fully connected, with as many states as Γ_gp (24), mapping the
prosody label stream ℓ^p (input u_t) to the gesture label stream ℓ^g (output y_t), both at 30 fps.

Model
-----
With inputs u_1..T and outputs y_1..T (integer labels) and hidden states s_1..T ∈ {0..K-1}::

    P(y_1..T, s_1..T | u_1..T) = P(s_1 | u_1) P(y_1 | s_1, u_1)
                                 Π_{t≥2} P(s_t | s_{t-1}, u_t) P(y_t | s_t, u_t)

* ``startprob_[u, j]      = P(s_1 = j | u_1 = u)``
* ``transmat_[u, i, j]    = P(s_t = j | s_{t-1} = i, u_t = u)`` — fully connected
* ``emissionprob_[u, j, y] = P(y_t = y | s_t = j, u_t = u)``, or ``emissionprob_[j, y]`` with
  ``output_depends_on_input=False`` (then the input drives the state chain only).

Bengio & Frasconi parameterise each state's transition and output distributions by a "subnetwork"
(a softmax of the input).  With a **discrete** input taking ``n_inputs`` values, a softmax of a
one-hot input is an arbitrary distribution per input value, so the subnetworks are *exactly* lookup
tables indexed by the input label; we store those tables and the M-step is closed form (normalised
expected counts) instead of Bengio & Frasconi's generalised-EM gradient steps.

Training (EM, conditioned on the inputs)
----------------------------------------
E-step: scaled forward–backward over the input-driven chain, giving the posterior state occupancies
γ_t(j) and transition posteriors ξ_t(i, j), which are accumulated per input label.
M-step: ``table ∝ expected counts + pseudocount`` (a symmetric Dirichlet prior with concentration
``1 + pseudocount``), so EM is MAP-EM: the penalised log-likelihood
``log P(Y | U) + pseudocount · Σ log θ`` never decreases (``objective_``); with ``pseudocount=0``
it is plain maximum likelihood and ``monitor_`` itself never decreases.  An input label that never
occurs in the training data keeps uniform rows (its counts are pseudocounts only) and raises an
:class:`~analysis.core.errors.AnalysisWarning`.

Prediction
----------
Without outputs the input-driven state chain needs no backward pass: future inputs carry no
information about s_t (they only drive later states), so the exact posterior is the *predictive
filter* ``P(s_t | u_1..T) = P(s_t | u_1..t)``, computed by ``p_t = p_{t-1} · A[u_t]``.

* ``method="filter"`` (default): ``ŷ_t = argmax_y Σ_s P(s_t = s | u_1..t) P(y | s, u_t)``, i.e. the
  per-frame maximum of the exact output marginal ``P(y_t | u_1..T)`` (:meth:`IOHMM.predict_proba`).
  This is the default because Li & Shum synthesise "the output sequence by maximum likelihood
  estimation given the input sequence" (their abstract; we could not consult the full text), i.e.
  with the state sequence marginalised rather than fixed to one path; for discrete outputs the
  frame-wise maximiser of ``P(y_t | U)`` is the estimate that maximises the expected number of
  correct frames (the exact joint ``argmax_Y P(Y | U)`` is a max-of-sums with no exact polynomial
  recursion).
* ``method="viterbi"``: the most probable state path of the input-driven chain,
  ``argmax_s P(s_1..T | u_1..T)`` (outputs marginalised, so emissions do not enter), then on that
  path ``ŷ_t = argmax_y P(y | s_t, u_t)``.  This mirrors the paper's synthesis step iii for Γ_gp
  (decode a state path, then pick the most likely gesture label per state), so it is the closer
  analogue of the proposed system's decoder.

Ties go to the lowest label / state index (numpy's ``argmax`` convention).  The predicted labels are
frame-wise; they are *not* merged into segments or smoothed here — turning equal consecutive labels
into segments (step iv) is the synthesiser's job, exactly as for Γ_gp.

Example
-------
>>> import numpy as np
>>> m = IOHMM(n_states=2, n_inputs=2, n_outputs=2, n_init=1, max_iter=5, random_state=0)
>>> u = np.array([0, 0, 1, 1, 0, 1] * 20)
>>> m = m.fit([u], [u])
>>> m.predict(u[:6]).tolist()
[0, 0, 1, 1, 0, 1]
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
import numpy as np

from analysis.core.errors import AnalysisWarning, ModelError
from analysis.core.rng import as_rng
from analysis.hmm.emissions import dirichlet_map
from analysis.hmm.iohmm_kernels import (e_step, forward, output_marginal, predictive_filter, sample_paths,
                                       viterbi_states)

__all__ = ["IOHMM"]

#: identifies files written by :meth:`IOHMM.save`
_FORMAT = "analysis.hmm.iohmm.IOHMM"
_FORMAT_VERSION = 1

_PREDICT_METHODS = ("filter", "viterbi")


# --------------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------------


def _check_int_param(name: str, value, minimum: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ModelError(f"IOHMM parameter {name}={value!r} must be an integer >= {minimum}")
    if value < minimum:
        raise ModelError(f"IOHMM parameter {name}={value!r} must be >= {minimum}")
    return int(value)


def _check_float_param(name: str, value, minimum: float = 0.0) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelError(f"IOHMM parameter {name}={value!r} must be a number >= {minimum}") from None
    if not np.isfinite(v) or v < minimum:
        raise ModelError(f"IOHMM parameter {name}={value!r} must be a finite number >= {minimum}")
    return v


def _as_labels(x, n: int, what: str) -> np.ndarray:
    """One label sequence as a C-contiguous int64 array, checked against range [0, n)."""
    arr = np.asarray(x)
    if arr.dtype == object:
        raise ModelError(f"{what}: labels must be an integer array, got an object array; "
                         "pass np.asarray(labels, dtype=int)")
    if arr.ndim != 1:
        raise ModelError(f"{what}: expected a 1-D array of labels (one per frame), "
                         f"got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise ModelError(f"{what} is empty: every sequence needs at least one frame")
    if arr.dtype.kind not in "iu":
        if arr.dtype.kind == "f" and np.isnan(arr).any():
            raise ModelError(f"{what} contains NaN: labels must be integers in [0, {n}); "
                             "drop or fill the missing frames first")
        raise ModelError(f"{what} has dtype {arr.dtype}: labels must be integers in [0, {n}); "
                         "cast with .astype(int) if the values are whole numbers")
    lo, hi = int(arr.min()), int(arr.max())
    if lo < 0 or hi >= n:
        bad = lo if lo < 0 else hi
        raise ModelError(f"{what} contains label {bad}, outside [0, {n}); check the label "
                         f"alphabet or the model's size ({'n_inputs' if 'input' in what else 'n_outputs'}={n})")
    return np.ascontiguousarray(arr, dtype=np.int64)


def _as_sequence_list(x, name: str) -> list:
    if isinstance(x, np.ndarray) and x.ndim == 1 and x.dtype != object:
        return [x]
    if isinstance(x, (list, tuple)):
        if len(x) == 0:
            raise ModelError(f"{name} is an empty list: give at least one sequence")
        if all(np.isscalar(v) for v in x):  # a single sequence given as a list of labels
            return [np.asarray(x)]
        return list(x)
    if isinstance(x, np.ndarray):
        return list(x) if x.dtype == object else [x]
    raise ModelError(f"{name} must be a list of 1-D integer arrays (one per recording), "
                     f"got {type(x).__name__}")


# --------------------------------------------------------------------------------------------
# the estimator
# --------------------------------------------------------------------------------------------


class IOHMM:
    """Discrete input-output HMM (Bengio & Frasconi 1996) — the §5 baseline replacing Γ_gp.

    See the module docstring for the model, the EM algorithm and the prediction rules.

    Parameters
    ----------
    n_states : int, default 24
        Number of fully connected hidden states K (24 = the size of Γ_gp, §5).
    n_inputs : int
        Size of the input alphabet (prosody labels ℓ^p: M = 5 branches of Λ_p).
    n_outputs : int
        Size of the output alphabet (gesture labels ℓ^g: M = 5 branches of Λ_g).
    max_iter : int, default 100
        Maximum number of EM iterations (M-steps) of the kept restart, screening included.
    tol : float, default 1e-4
        Stop when the penalised log-likelihood (summed over all training frames, nats) improves
        by less than ``tol`` (absolute, hmmlearn's convention).  On paper-scale data (~40k frames,
        K = 24) 100 iterations usually end before this tolerance: check ``converged_``.
    n_init : int, default 3
        Random restarts, screened by short runs (Biernacki, Celeux & Govaert 2003): each runs
        ``n_screen`` EM iterations, and only the one with the highest penalised log-likelihood after
        them continues to ``max_iter`` / ``tol``.
    output_depends_on_input : bool, default True
        ``P(y_t | s_t, u_t)`` (Bengio & Frasconi's general IOHMM) or ``P(y_t | s_t)``.
    pseudocount : float, default 1e-3
        Added to every expected count before normalising (Dirichlet prior); keeps probabilities
        of events unseen in training strictly positive.  ``0`` gives maximum likelihood.
    random_state : int, numpy.random.Generator or None, default 0
        Seeds the random initial tables (Dirichlet(1) rows).  Same int → identical fit; ``None``
        draws fresh entropy.
    n_screen : int, default 8
        EM iterations every restart gets before the best is chosen (ignored when ``n_init == 1``).
        Choice: 8, so ``n_init`` restarts cost about ``n_init · n_screen + max_iter`` iterations
        instead of ``n_init · max_iter``.  ``n_screen >= max_iter`` runs every restart to the end
        and keeps the best final value (the behaviour before screening existed).

    Attributes
    ----------
    startprob_ : ndarray, shape (n_inputs, n_states)
        ``P(s_1 | u_1)``.
    transmat_ : ndarray, shape (n_inputs, n_states, n_states)
        ``P(s_t | s_{t-1}, u_t)``; ``transmat_[u, i, j]``, rows over ``j`` sum to one.
    emissionprob_ : ndarray, shape (n_inputs, n_states, n_outputs) or (n_states, n_outputs)
        ``P(y_t | s_t, u_t)`` (or ``P(y_t | s_t)`` when ``output_depends_on_input=False``).
    monitor_ : list of float
        Training log-likelihood ``Σ_sequences log P(Y | U)`` (nats) of the kept restart: the initial
        tables first, then after every M-step (screening iterations included); the last entry
        belongs to the final tables.
    objective_ : list of float
        ``monitor_`` plus the log prior ``pseudocount · Σ log θ`` — the quantity EM never decreases.
    converged_ : bool
        Whether the kept restart stopped on ``tol`` rather than on ``max_iter``.
    n_iter_ : int
        EM iterations (M-steps) run by the kept restart, screening included.
    """

    def __init__(self, n_states: int = 24, n_inputs: int = 5, n_outputs: int = 5,
                 max_iter: int = 100, tol: float = 1e-4, n_init: int = 3,
                 output_depends_on_input: bool = True, pseudocount: float = 1e-3,
                 random_state=0, n_screen: int = 8):
        self.n_states = _check_int_param("n_states", n_states, 1)
        self.n_inputs = _check_int_param("n_inputs", n_inputs, 1)
        self.n_outputs = _check_int_param("n_outputs", n_outputs, 1)
        self.max_iter = _check_int_param("max_iter", max_iter, 1)
        self.n_init = _check_int_param("n_init", n_init, 1)
        self.n_screen = _check_int_param("n_screen", n_screen, 0)
        self.tol = _check_float_param("tol", tol)
        self.pseudocount = _check_float_param("pseudocount", pseudocount)
        if not isinstance(output_depends_on_input, (bool, np.bool_)):
            raise ModelError("IOHMM parameter output_depends_on_input must be True or False, "
                             f"got {output_depends_on_input!r}")
        self.output_depends_on_input = bool(output_depends_on_input)
        as_rng(random_state, name="IOHMM parameter random_state", error=ModelError)  # validate early
        self.random_state = random_state

    # ---------------------------------------------------------------- shapes and parameters

    @property
    def _emission_shape(self) -> tuple[int, ...]:
        K, n_out = self.n_states, self.n_outputs
        return (self.n_inputs, K, n_out) if self.output_depends_on_input else (K, n_out)

    def _shapes(self) -> dict[str, tuple[int, ...]]:
        K, n_in = self.n_states, self.n_inputs
        return {"startprob_": (n_in, K), "transmat_": (n_in, K, K),
                "emissionprob_": self._emission_shape}

    def _emis3(self, emis: np.ndarray) -> np.ndarray:
        """Emission table as (n_inputs or 1, K, n_outputs)."""
        return emis if self.output_depends_on_input else emis[None]

    def _check_params(self, where: str = "IOHMM") -> None:
        for name, shape in self._shapes().items():
            if not hasattr(self, name):
                raise ModelError(f"{where} is not fitted: call fit() (or load()) before "
                                 "score/predict")
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != shape:
                raise ModelError(f"{where}: {name} has shape {arr.shape}, expected {shape} for "
                                 f"n_states={self.n_states}, n_inputs={self.n_inputs}, "
                                 f"n_outputs={self.n_outputs}")
            if not np.all(np.isfinite(arr)) or (arr < 0).any():
                raise ModelError(f"{where}: {name} has negative or non-finite entries")
            if not np.allclose(arr.sum(axis=-1), 1.0, atol=1e-6):
                raise ModelError(f"{where}: rows of {name} must sum to one")
            setattr(self, name, np.ascontiguousarray(arr))

    def _input_index_for_emission(self, u: np.ndarray) -> np.ndarray:
        return u if self.output_depends_on_input else np.zeros_like(u)

    def _emis_t(self, emis: np.ndarray) -> np.ndarray:
        """Emission table as (n_inputs or 1, n_outputs, K), C-contiguous: the passes' layout
        (``emis_t[ue_t, y_t]`` is frame t's likelihoods, :mod:`analysis.hmm.iohmm_kernels`)."""
        return np.ascontiguousarray(self._emis3(emis).transpose(0, 2, 1))

    def _log_prior(self, start, trans, emis) -> float:
        if self.pseudocount == 0.0:
            return 0.0
        with np.errstate(divide="ignore"):
            return self.pseudocount * float(np.log(start).sum() + np.log(trans).sum()
                                            + np.log(emis).sum())

    # ---------------------------------------------------------------- input checking

    def _check_pairs(self, inputs_list, outputs_list):
        us = _as_sequence_list(inputs_list, "inputs_list")
        ys = _as_sequence_list(outputs_list, "outputs_list")
        if len(us) != len(ys):
            raise ModelError(f"inputs_list has {len(us)} sequences but outputs_list has {len(ys)}: "
                             "give one output sequence per input sequence")
        pairs = []
        for i, (u, y) in enumerate(zip(us, ys)):
            u = _as_labels(u, self.n_inputs, f"inputs sequence {i}")
            y = _as_labels(y, self.n_outputs, f"outputs sequence {i}")
            if u.shape[0] != y.shape[0]:
                raise ModelError(f"sequence {i}: inputs have {u.shape[0]} frames but outputs have "
                                 f"{y.shape[0]}; input and output labels must be frame-aligned "
                                 "(both at 30 fps)")
            pairs.append((u, y))
        return pairs

    # ---------------------------------------------------------------- EM

    def _init_params(self, rng: np.random.Generator):
        K, n_in = self.n_states, self.n_inputs
        start = rng.dirichlet(np.ones(K), size=n_in)
        trans = rng.dirichlet(np.ones(K), size=(n_in, K))
        emis = rng.dirichlet(np.ones(self.n_outputs), size=self._emission_shape[:-1])
        return start, trans, emis

    def _e_step_all(self, pairs, start, trans, emis):
        emis_t = self._emis_t(emis)
        start_c = np.zeros_like(start)
        trans_ct = np.zeros_like(trans)  # [u, j, i]: the kernel's layout (iohmm_kernels.e_step)
        emis_c = np.zeros_like(self._emis3(emis))
        trans_t = np.ascontiguousarray(trans.transpose(0, 2, 1))
        ll = 0.0
        for u, y in pairs:
            ll_i = e_step(u, self._input_index_for_emission(u), y, emis_t, start, trans, trans_t,
                          start_c, trans_ct, emis_c)
            ll += ll_i
        trans_c = np.ascontiguousarray(trans_ct.transpose(0, 2, 1))
        return ll, start_c, trans_c, emis_c.reshape(emis.shape)

    def _m_step(self, start_c, trans_c, emis_c):
        a = self.pseudocount  # the categorical MAP M-step shared with ParallelHMM's Γ_gp emissions
        return dirichlet_map(start_c, a), dirichlet_map(trans_c, a), dirichlet_map(emis_c, a)

    def _em_start(self, pairs, params):
        """A restart's EM state after the E-step of its initial tables."""
        start, trans, emis = params
        ll, *counts = self._e_step_all(pairs, start, trans, emis)
        return {"params": params, "counts": counts, "monitor": [ll],
                "objective": [ll + self._log_prior(start, trans, emis)], "converged": False}

    def _em(self, pairs, run, until):
        """Continue EM on ``run`` (in place) until ``until`` M-steps in all or convergence."""
        counts, monitor, objective = run["counts"], run["monitor"], run["objective"]
        params = run["params"]
        while len(monitor) <= until and not run["converged"]:
            start, trans, emis = params = self._m_step(*counts)
            ll, *counts = self._e_step_all(pairs, start, trans, emis)
            monitor.append(ll)
            objective.append(ll + self._log_prior(start, trans, emis))
            if not np.isfinite(ll):
                raise ModelError("IOHMM.fit: the training data got probability zero during EM; "
                                 "use pseudocount > 0")
            if objective[-1] - objective[-2] < self.tol:
                run["converged"] = True
        run["params"], run["counts"] = params, counts
        return run

    def fit(self, inputs_list, outputs_list) -> "IOHMM":
        """Train by EM on frame-aligned (input, output) label sequences.

        Parameters
        ----------
        inputs_list : list of ndarray, each shape (T_i,), int in [0, n_inputs)
            Input label sequences (prosody labels ℓ^p at 30 fps); a single 1-D array is one sequence.
        outputs_list : list of ndarray, each shape (T_i,), int in [0, n_outputs)
            Output label sequences (gesture labels ℓ^g at 30 fps), aligned frame by frame.

        Returns
        -------
        self
        """
        pairs = self._check_pairs(inputs_list, outputs_list)
        seen = np.zeros(self.n_inputs, dtype=bool)
        for u, _ in pairs:
            seen[np.unique(u)] = True
        if not seen.all():
            missing = np.flatnonzero(~seen).tolist()
            warnings.warn(f"IOHMM.fit: input label(s) {missing} never occur in the training "
                          "inputs; their transition (and emission) rows are left uniform",
                          AnalysisWarning, stacklevel=2)
        rng = as_rng(self.random_state, name="IOHMM parameter random_state", error=ModelError)
        best = None
        screen = min(self.n_screen, self.max_iter) if self.n_init > 1 else self.max_iter
        for _ in range(self.n_init):  # short runs: every restart gets `screen` EM iterations
            run = self._em(pairs, self._em_start(pairs, self._init_params(rng)), screen)
            if best is None or run["objective"][-1] > best["objective"][-1]:
                best = run
        best = self._em(pairs, best, self.max_iter)  # only the best one goes on
        self.startprob_, self.transmat_, self.emissionprob_ = best["params"]
        self.monitor_ = [float(v) for v in best["monitor"]]
        self.objective_ = [float(v) for v in best["objective"]]
        self.converged_ = bool(best["converged"])
        self.n_iter_ = len(best["monitor"]) - 1
        return self

    # ---------------------------------------------------------------- inference

    def score(self, inputs, outputs) -> float:
        """``log P(outputs | inputs)`` in nats, summed over frames (and over sequences for lists).

        Parameters
        ----------
        inputs : ndarray, shape (T,), int — or a list of such arrays
        outputs : ndarray, shape (T,), int — aligned with ``inputs``

        Raises
        ------
        ModelError
            When the outputs have probability zero under the model (only possible with
            ``pseudocount=0``).
        """
        self._check_params()
        pairs = self._check_pairs(inputs, outputs)
        emis_t = self._emis_t(self.emissionprob_)
        total = 0.0
        for i, (u, y) in enumerate(pairs):
            _, logc = forward(u, self._input_index_for_emission(u), y, emis_t, self.startprob_,
                              self.transmat_)
            ll = float(logc.sum())
            if not np.isfinite(ll):
                raise ModelError(f"IOHMM.score: sequence {i} has probability zero under the "
                                 "model (an event never seen in training); refit with "
                                 "pseudocount > 0")
            total += ll
        return total

    def _check_inputs(self, inputs) -> np.ndarray:
        self._check_params()
        return _as_labels(inputs, self.n_inputs, "inputs")

    def state_proba(self, inputs) -> np.ndarray:
        """``P(s_t | u_1..T) = P(s_t | u_1..t)``, shape (T, n_states): the predictive filter."""
        u = self._check_inputs(inputs)
        return predictive_filter(u, self.startprob_, self.transmat_)

    def predict_proba(self, inputs) -> np.ndarray:
        """Exact output marginals ``P(y_t | u_1..T)``, shape (T, n_outputs); rows sum to one.

        Parameters
        ----------
        inputs : ndarray, shape (T,), int in [0, n_inputs)
        """
        u = self._check_inputs(inputs)
        p = predictive_filter(u, self.startprob_, self.transmat_)
        return output_marginal(p, self._input_index_for_emission(u),
                                self._emis3(self.emissionprob_))

    def decode(self, inputs) -> tuple[float, np.ndarray]:
        """Most probable state path of the input-driven chain.

        Returns
        -------
        log_prob : float
            ``log max_s P(s_1..T | u_1..T)`` (outputs marginalised).
        states : ndarray, shape (T,), int
        """
        u = self._check_inputs(inputs)
        with np.errstate(divide="ignore"):
            log_start, log_trans = np.log(self.startprob_), np.log(self.transmat_)
        log_prob, path = viterbi_states(u, log_start, log_trans)
        return float(log_prob), path

    def predict(self, inputs, method: str = "filter") -> np.ndarray:
        """Output label sequence for an input label sequence.

        Parameters
        ----------
        inputs : ndarray, shape (T,), int in [0, n_inputs)
            Input labels (prosody labels ℓ^p at 30 fps).
        method : {"filter", "viterbi"}, default "filter"
            ``"filter"``: ``argmax_y P(y_t | u_1..T)`` per frame (:meth:`predict_proba`).
            ``"viterbi"``: the most probable state path given the inputs (:meth:`decode`), then
            ``argmax_y P(y | s_t, u_t)`` on that path.  See the module docstring for the reasons.

        Returns
        -------
        ndarray, shape (T,), int
            Frame-wise output labels (gesture labels ℓ^g); not merged into segments.
        """
        if method not in _PREDICT_METHODS:
            raise ModelError(f"IOHMM.predict: unknown method {method!r}; choose one of "
                             f"{list(_PREDICT_METHODS)}")
        if method == "filter":
            return np.argmax(self.predict_proba(inputs), axis=1).astype(np.int64)
        u = _as_labels(inputs, self.n_inputs, "inputs")
        _, path = self.decode(u)
        emis3 = self._emis3(self.emissionprob_)
        return np.argmax(emis3[self._input_index_for_emission(u), path, :], axis=1).astype(np.int64)

    def sample(self, inputs, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Draw a state and output sequence given an input sequence.

        Parameters
        ----------
        inputs : ndarray, shape (T,), int in [0, n_inputs)
        rng : numpy.random.Generator

        Returns
        -------
        states : ndarray, shape (T,), int
        outputs : ndarray, shape (T,), int
        """
        if not isinstance(rng, np.random.Generator):
            raise ModelError("IOHMM.sample: rng must be a numpy.random.Generator "
                             "(np.random.default_rng(seed))")
        u = self._check_inputs(inputs)
        r = rng.random((2, u.shape[0]))
        return sample_paths(u, self._input_index_for_emission(u), self.startprob_, self.transmat_,
                       self._emis3(self.emissionprob_), r[0], r[1])

    # ---------------------------------------------------------------- persistence

    @staticmethod
    def _paths(path) -> tuple[Path, Path]:
        p = Path(path)
        if p.suffix in (".npz", ".json"):
            p = p.with_suffix("")
        return p.with_name(p.name + ".npz"), p.with_name(p.name + ".json")

    def save(self, path) -> Path:
        """Write ``<path>.npz`` (tables, histories) and ``<path>.json`` (hyper-parameters).

        ``path`` may end in ``.npz`` or ``.json``; the suffix is replaced.  No pickle.

        Returns
        -------
        Path
            The ``.npz`` file.
        """
        self._check_params("IOHMM.save")
        npz, js = self._paths(path)
        npz.parent.mkdir(parents=True, exist_ok=True)
        np.savez(npz, startprob=self.startprob_, transmat=self.transmat_,
                 emissionprob=self.emissionprob_,
                 monitor=np.asarray(getattr(self, "monitor_", []), dtype=np.float64),
                 objective=np.asarray(getattr(self, "objective_", []), dtype=np.float64))
        meta = {
            "format": _FORMAT, "version": _FORMAT_VERSION,
            "params": {"n_states": self.n_states, "n_inputs": self.n_inputs,
                       "n_outputs": self.n_outputs, "max_iter": self.max_iter, "tol": self.tol,
                       "n_init": self.n_init, "n_screen": self.n_screen,
                       "output_depends_on_input": self.output_depends_on_input,
                       "pseudocount": self.pseudocount,
                       "random_state": (int(self.random_state)
                                        if isinstance(self.random_state, (int, np.integer))
                                        else None)},
            "converged": bool(getattr(self, "converged_", False)),
            "n_iter": int(getattr(self, "n_iter_", 0)),
        }
        js.write_text(json.dumps(meta, indent=2) + "\n")
        return npz

    @classmethod
    def load(cls, path) -> "IOHMM":
        """Read a model written by :meth:`save`, validating format, version, shapes and rows."""
        npz, js = cls._paths(path)
        for f in (npz, js):
            if not f.is_file():
                raise ModelError(f"IOHMM.load: {f} does not exist; save() writes both "
                                 f"{npz.name} and {js.name}")
        try:
            meta = json.loads(js.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ModelError(f"IOHMM.load: {js} is not valid JSON ({exc})") from None
        if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
            raise ModelError(f"IOHMM.load: {js} is not an IOHMM file (format "
                             f"{meta.get('format') if isinstance(meta, dict) else None!r}, "
                             f"expected {_FORMAT!r})")
        if meta.get("version") != _FORMAT_VERSION:
            raise ModelError(f"IOHMM.load: {js} has version {meta.get('version')!r}; this code "
                             f"reads version {_FORMAT_VERSION}; re-train and save the model again")
        params = meta.get("params")
        if not isinstance(params, dict):
            raise ModelError(f"IOHMM.load: {js} has no 'params' object")
        try:
            model = cls(**params)
        except TypeError as exc:
            raise ModelError(f"IOHMM.load: {js} has unexpected parameters ({exc})") from None
        except ModelError as exc:
            raise ModelError(f"IOHMM.load: {js}: {exc}") from None
        try:
            with np.load(npz, allow_pickle=False) as data:
                arrays = {k: np.array(data[k]) for k in data.files}
        except (OSError, ValueError) as exc:
            raise ModelError(f"IOHMM.load: cannot read {npz} ({exc})") from None
        for key, attr in (("startprob", "startprob_"), ("transmat", "transmat_"),
                          ("emissionprob", "emissionprob_")):
            if key not in arrays:
                raise ModelError(f"IOHMM.load: {npz} lacks the array {key!r}")
            setattr(model, attr, arrays[key])
        model._check_params(f"IOHMM.load({npz})")
        model.monitor_ = [float(v) for v in arrays.get("monitor", np.zeros(0))]
        model.objective_ = [float(v) for v in arrays.get("objective", np.zeros(0))]
        model.converged_ = bool(meta.get("converged", False))
        model.n_iter_ = int(meta.get("n_iter", 0))
        return model
