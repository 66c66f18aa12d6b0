"""Restarts that explore (issue 9): own seeds, duplicate starts redrawn, the restarts_ record, the
n_init guarantee, warm starts; planted recovery of the paper's sizes (reduced here, full under slow)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.core.errors import ModelError
from analysis.evaluation.recovery import matched_agreement
from analysis.hmm.parallel import ParallelHMM
from analysis.hmm.planted import branch_labels, draw, gesture_neutral, gesture_phase, prosody_phase


def agreement(model, X, states):
    """Matched branch agreement of a fitted model's Viterbi labels with the true branches."""
    return matched_agreement(*branch_labels(model, X, states), model.n_branches, model.n_branches)[0]


@pytest.fixture(scope="module")
def small():
    """A 3 × 4, 3-D planted problem (phase generator), 2 sequences."""
    truth = gesture_phase(1, M=3, N=4, D=3)
    X, S, Xt, St = draw(truth, 1, lengths=(900, 700), held_out=600)
    return truth, X, S, Xt, St


def test_restarts_record_and_seeds(small):
    _, X, *_ = small
    model = ParallelHMM(3, 4, n_init=3, n_screen=3, max_iter=20, random_state=4, moves=()).fit(X)
    rec = model.restarts_
    assert len(rec) == 3 and [r["seed"] for r in rec] == model.restart_seeds()
    assert len({r["seed"] for r in rec}) == 3
    assert sum(r["kept"] for r in rec) == 1
    kept = next(r for r in rec if r["kept"])
    assert kept["ll_final"] == pytest.approx(model.monitor_[-1])
    assert kept["ll_after_screen"] == max(r["ll_after_screen"] for r in rec)  # n_keep = 1
    assert all(r["ll_final"] is None for r in rec if not r["kept"])
    # the restarts start from different models: their screened log-likelihoods differ
    assert len({round(r["ll_after_screen"], 6) for r in rec}) == 3


def test_each_restart_reruns_alone_from_its_seed(small):
    """restart i of a fit is ParallelHMM(n_init=1, random_state=seed_i): its screened run is the
    same EM run (oracle: the single fit's monitor at n_screen)."""
    _, X, *_ = small
    model = ParallelHMM(3, 4, n_init=3, n_screen=4, max_iter=20, tol=0.0, random_state=9, moves=()).fit(X)
    for r in model.restarts_:
        alone = ParallelHMM(3, 4, n_init=1, max_iter=4, tol=0.0, random_state=r["seed"], moves=(), init_method=r["init"]).fit(X)
        assert alone.monitor_[-1] == pytest.approx(r["ll_after_screen"], rel=1e-12)


@pytest.mark.parametrize("random_state", [0, 1, 2])
def test_n_init_never_ends_below_best_single_restart(small, random_state):
    """Without screening (``n_screen >= max_iter``: every restart run to the end; the default
    screens them since issue 23): the fit's final log-likelihood is at least the best of its
    restarts run alone (each rerun from its recorded seed)."""
    _, X, *_ = small
    kw = dict(max_iter=40, moves=())
    model = ParallelHMM(3, 4, n_init=3, n_screen=40, random_state=random_state, **kw).fit(X)
    singles = [ParallelHMM(3, 4, n_init=1, random_state=r["seed"], init_method=r["init"], **kw).fit(X).monitor_[-1]
               for r in model.restarts_]
    assert model.monitor_[-1] >= max(singles) - 1e-9 * abs(max(singles))
    assert sorted(r["ll_final"] for r in model.restarts_) == pytest.approx(sorted(singles), rel=1e-12)


def test_moves_never_lower_the_kept_restart(small):
    """Split-and-merge after convergence replaces the model only by a higher log-likelihood."""
    _, X, *_ = small
    model = ParallelHMM(3, 4, n_init=1, max_iter=40, random_state=3).fit(X)
    plain = ParallelHMM(3, 4, n_init=1, max_iter=40, random_state=3, moves=()).fit(X)
    assert model.restarts_ == plain.restarts_
    assert model.monitor_[-1] >= plain.monitor_[-1] - 1e-9 * abs(plain.monitor_[-1])
    assert model.moves_ and all(m["move"].startswith(("merge", "states", "rest-")) for m in model.moves_)
    won = [m for m in model.moves_ if m.get("accepted")]
    if won:
        assert model.monitor_[-1] == pytest.approx(won[-1]["ll_final"])
    else:
        assert model.monitor_ == plain.monitor_


@pytest.mark.parametrize("init_method", ["chunks", "chains"])
def test_duplicate_start_is_redrawn(small, monkeypatch, init_method):
    """Three restarts drawn from the same seed with the same start: the second and third are redrawn."""
    _, X, *_ = small
    model = ParallelHMM(3, 4, n_init=3, max_iter=3, random_state=0, init_method=init_method)
    seeds = model.restart_seeds()
    monkeypatch.setattr(model, "restart_seeds", lambda: [seeds[0]] * 3)  # three identical draws
    model.fit(X)
    used = [r["seed"] for r in model.restarts_]
    assert used[0] == seeds[0] and len(set(used)) == 3
    assert len({round(r["ll_after_screen"], 6) for r in model.restarts_}) == 3


def test_warm_start_from_params(small):
    """fit(X, init='given') runs EM from the given model: its first monitor entry is the given
    model's score, and EM does not decrease it."""
    truth, X, *_ = small
    given = ParallelHMM.from_params(truth.selfloop_, truth.branch_entry_, means=truth.means_,
                                    covars=truth.covars_, n_states=4, max_iter=5, tol=0.0)
    start = given.score(X)
    given.fit(X, init="given")
    assert given.monitor_[0] == pytest.approx(start, rel=1e-10)
    assert np.all(np.diff(given.monitor_) >= -1e-8 * abs(start))
    assert given.restarts_[0]["seed"] is None and len(given.monitor_) == 6
    with pytest.raises(ModelError, match="needs parameters"):
        ParallelHMM(3, 4).fit(X, init="given")
    with pytest.raises(ModelError, match="init must be"):
        ParallelHMM(3, 4).fit(X, init="kmeans")
    with pytest.raises(ModelError, match="columns"):
        given.fit([x[:, :2] for x in X], init="given")


def test_warm_start_categorical():
    rng = np.random.default_rng(0)
    B = [rng.dirichlet(np.full(4, 0.5), size=6) for _ in range(2)]
    truth = ParallelHMM.from_params(np.full(6, 0.7), [0.5, 0.5], emissionprob=B, n_states=3, max_iter=4, tol=0.0)
    L, _ = truth.sample(800, rng)
    start = truth.score(L)
    truth.fit(L, init="given")
    assert truth.monitor_[0] == pytest.approx(start, rel=1e-10)
    assert truth.monitor_[-1] >= start


def test_restarts_saved_with_the_model(small, tmp_path):
    _, X, *_ = small
    model = ParallelHMM(3, 4, n_init=2, max_iter=5, random_state=0).fit(X)
    model.save(tmp_path / "m")
    assert ParallelHMM.load(tmp_path / "m").restarts_ == model.restarts_


def test_bad_restart_parameters():
    with pytest.raises(ModelError, match="n_keep"):
        ParallelHMM(2, 3, n_keep=0)
    with pytest.raises(ModelError, match="moves"):
        ParallelHMM(2, 3, moves=("swap",))


# ------------------------------------------------------------------ planted recovery (issue 9 targets)
RECOVERY = {"gesture_phase": (gesture_phase, 5, 10), "gesture_neutral": (gesture_neutral, 5, 10),
            "prosody_phase": (prosody_phase, 5, 5)}


def _recover(name, seed, lengths, held_out):
    gen, M, N = RECOVERY[name]
    truth = gen(seed)
    X, S, Xt, St = draw(truth, seed, lengths, held_out)
    model = ParallelHMM(M, N, random_state=seed).fit(X)
    return agreement(model, X, S), agreement(model, Xt, St)


def test_planted_recovery_reduced_neutral_start():
    """Default suite: the generator whose branches share a start pose and are drawn with unequal
    probabilities, two seeds, 2 × 3000 frames (the paper-size check is the slow test below). At this
    third of the paper-size data the generator's hardest seed, 1, ends at 0.948 / 0.946 (0.951 at
    paper size; seed 0: 0.998): seed 0 is held to the target, seed 1 to 0.94."""
    for seed, bar in ((0, 0.95), (1, 0.94)):
        train, held = _recover("gesture_neutral", seed, (3000, 3000), 3000)
        assert train >= bar and held >= bar, (seed, train, held)


def test_split_and_merge_recovers_where_restarts_do_not():
    """The 5 × 10 phase generator, 2 × 3000 frames, from the chunk start: the 4 restarts alone end in
    a wrong basin (two true branches merged, one split), split-and-merge after them finds the
    planted branches (the default chain start finds them without moves)."""
    truth = gesture_phase(0)
    X, S, Xt, St = draw(truth, 0, (3000, 3000), 3000)
    plain = ParallelHMM(5, 10, random_state=0, moves=(), init_method="chunks").fit(X)
    model = ParallelHMM(5, 10, random_state=0, init_method="chunks").fit(X)
    assert agreement(plain, X, S) < 0.95
    assert agreement(model, X, S) >= 0.95 and agreement(model, Xt, St) >= 0.95
    assert model.monitor_[-1] > plain.monitor_[-1]
    assert any(m.get("accepted") for m in model.moves_)


@pytest.mark.slow
@pytest.mark.parametrize("name", [
    "gesture_phase", "gesture_neutral",
    "prosody_phase",
])
def test_planted_recovery_paper_size(name):
    """Issue 9 target: ≥ 0.95 matched agreement for ≥ 9 of 10 seeds, train and held-out
    (3 × 7000 training frames, 7000 held out)."""
    ok = 0
    for seed in range(10):
        train, held = _recover(name, seed, (7000, 7000, 7000), 7000)
        ok += train >= 0.95 and held >= 0.95
    assert ok >= 9


def test_optimum_hits_and_restart_plot(small):
    """optimum_hits counts restarts within max(1 nat, 1e-5 rel.) of the best final value (oracle:
    hand-made records); the plot draws one marker per restart."""
    _, X, *_ = small
    model = ParallelHMM(3, 4, n_init=3, max_iter=10, random_state=0, moves=()).fit(X)
    model.restarts_ = [{"seed": 1, "ll_after_screen": -10.0, "ll_final": -1000.0, "n_iter": 3, "kept": True},
                       {"seed": 2, "ll_after_screen": -10.0, "ll_final": -1000.5, "n_iter": 3, "kept": False},
                       {"seed": 3, "ll_after_screen": -10.0, "ll_final": -1002.0, "n_iter": 3, "kept": False},
                       {"seed": 4, "ll_after_screen": -990.0, "ll_final": None, "n_iter": 3, "kept": False}]
    assert model.optimum_hits() == 2
    from analysis import plots
    fig = plots.restart_log_likelihoods({"Λ": model})
    ax = fig.axes[0]
    ys = sorted(float(y) for line in ax.lines for y in line.get_ydata())
    assert -990.0 in ys and -1002.0 in ys and len(fig.axes) == 1


def test_stage1_trainers_pass_n_screen_through():
    """Notebook 02 tells a user to fit with ``n_screen >= max_iter`` to see every restart's end:
    the Stage-I trainers take it. The oracle: which restarts have a final log-likelihood (run to
    the end) — one under the default screening, all with n_screen = max_iter."""
    from analysis import models

    rng = np.random.default_rng(0)
    X = [np.cumsum(rng.normal(size=(400, 3)), 0) * 0.3 for _ in range(2)]
    kw = dict(n_branches=3, n_states=3, random_state=0, max_iter=20)
    screened = models.train_prosody_model(X, **kw).restarts_
    full = models.train_prosody_model(X, n_screen=20, **kw).restarts_
    assert sum(r["ll_final"] is not None for r in screened) == 1
    assert all(r["ll_final"] is not None for r in full) and len(full) == 3


@pytest.mark.parametrize("emission", ["gaussian", "categorical"])
def test_em_reuses_dead_gammas_only(small, monkeypatch, emission):
    """Issue 23: each E-step writes its γ over a γ nothing reads any more — the run's own last γ
    (EM.run), or that of a restart screened out or a move candidate that lost (EM.release) — so
    a fit with 4 restarts and its move candidates touches at most n_keep + 2 (T, K) arrays,
    where one per run and per iteration were made before. Oracles: the γ the move candidates
    are drawn from is unchanged while they run (the one γ another object reads), and the fit is
    the same, bit for bit, as with a fresh array at every E-step (the plain E-step, its buffer
    argument dropped and no spares)."""
    from analysis.hmm import moves as moves_mod
    from analysis.hmm.em import EM

    _, X, *_ = small
    if emission == "categorical":
        X = [np.stack([np.digitize(x[:, 0], [-0.5, 0.5]), np.digitize(x[:, 1], [0.0])], 1) for x in X]
    kw = dict(n_init=4, n_screen=3, max_iter=12, random_state=3,
              **({"emission": "categorical"} if emission == "categorical" else {}))
    plain_e_step, plain_candidates = EM.e_step, moves_mod.move_candidates
    written, held_checks = [], []

    def watched_e_step(self, params, data, bounds, gamma=None):
        ll, stats = plain_e_step(self, params, data, bounds, gamma=gamma)
        if not any(g is stats["gamma"] for g in written):
            written.append(stats["gamma"])
        return ll, stats

    def watched_candidates(em, gamma, *args, **kw):
        snap = gamma.copy()
        for cand in plain_candidates(em, gamma, *args, **kw):
            yield cand
            held_checks.append(np.array_equal(gamma, snap))  # after that candidate's EM

    monkeypatch.setattr(EM, "e_step", watched_e_step)
    monkeypatch.setattr(moves_mod, "move_candidates", watched_candidates)
    got = ParallelHMM(3, 4, **kw).fit(X)
    n_runs = len(got.restarts_) + len(got.moves_)
    assert len(got.moves_) >= 2 and held_checks and all(held_checks)
    assert len(written) <= got.n_keep + 2 < n_runs
    monkeypatch.setattr(EM, "e_step", lambda self, params, data, bounds, gamma=None:
                        plain_e_step(self, params, data, bounds,
                                     gamma=np.empty((int(bounds[-1]), self.n_total))))
    monkeypatch.setattr(EM, "release", lambda self, run: run.pop("stats", None))
    want = ParallelHMM(3, 4, **kw).fit(X)
    assert np.asarray(got.monitor_).tobytes() == np.asarray(want.monitor_).tobytes()
    assert got.restarts_ == want.restarts_ and got.moves_ == want.moves_
    for a, b in zip(got._emission.to_arrays().values(), want._emission.to_arrays().values()):
        assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
    assert got.selfloop_.tobytes() == want.selfloop_.tobytes()
