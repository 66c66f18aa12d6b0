"""bench/bench_pipeline.py's scale table (issue 23): paired ratios per doubling and the sizes'
order, on planted costs whose growth is known in closed form."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import bench_pipeline as bp  # noqa: E402

SIZES = (28.0, 56.0, 112.0)
#: each round's speed factor: the box 40 % slower in one round, 20 % faster in another
DRIFT = (1.0, 1.4, 0.8)


def _runs(cost, drift=DRIFT, missing=()):
    """``per_size[m][r]``: round r's result at m minutes, every figure ``cost(step, m) × drift[r]``."""
    out = {}
    for m in SIZES:
        out[m] = []
        for r, d in enumerate(drift):
            steps = {s: cost(s, m) * d for s in ("linear", "n log n", "quadratic")
                     if (s, m, r) not in missing}
            out[m].append({"minutes": m, "steps": steps, "wall": 10 * m * d, "cpu": 15 * m * d,
                           "peak_rss_mb": 500 + m, "rerun": []})
    return out


def _cost(step, m):
    return {"linear": 0.1 * m, "n log n": 0.1 * m * math.log(m * 1800), "quadratic": 1e-3 * m * m}[step]


def test_the_verdict_reads_time_rows_and_leaves_counts_out():
    """Planted rounds: an EM iteration count and an E-step count that triple per doubling (the
    data's), times linear → met; the same with one time row quadratic → not met, by it alone.
    Every row is printed either way."""
    def per_size(time_cost):
        out = {}
        for m in SIZES:
            out[m] = [{"minutes": m, "wall": 10 * m, "cpu": 15 * m, "peak_rss_mb": 500 + m,
                       "rerun": [], "steps": {"fit": time_cost(m),
                                              "Γ_gp: EM iterations (restarts + moves)": 3.0 ** (m / 28),
                                              "v: training, E-steps": 3.0 ** (m / 28)}}
                      for _ in range(3)]
        return out

    met = bp.scale_table(per_size(lambda m: 0.1 * m), "wall", 5, "planted")
    verdict = next(ln for ln in met if ln.startswith("Ratio per doubling"))
    assert verdict.endswith("**met**")
    assert any(ln.startswith("| Γ_gp: EM iterations") for ln in met)
    bad = bp.scale_table(per_size(lambda m: 1e-3 * m * m), "wall", 5, "planted")
    verdict = next(ln for ln in bad if ln.startswith("Ratio per doubling"))
    assert "**not met** by fit (" in verdict and "iterations" not in verdict.split("**not met**")[1]
    assert bp.is_count_row("joint_hmm_lag: training, E-steps")
    assert bp.is_count_row("Λ_g: EM iterations (restarts + moves)")
    assert not bp.is_count_row("joint_hmm_lag: training, ms per E-step (median; at lag 0 a lag-1 warm start's)")


def test_paired_ratios_cancel_each_rounds_speed():
    per_size = _runs(_cost)
    steps, overall = bp.paired_ratios(per_size, lambda r: r["steps"]["linear"])
    assert steps == pytest.approx([2.0, 2.0], rel=1e-12) and overall == pytest.approx(2.0, rel=1e-12)
    steps, overall = bp.paired_ratios(per_size, lambda r: r["steps"]["quadratic"])
    assert steps == pytest.approx([4.0, 4.0], rel=1e-12) and overall == pytest.approx(4.0, rel=1e-12)
    steps, _ = bp.paired_ratios(per_size, lambda r: r["steps"]["n log n"])
    assert steps == pytest.approx([2 * math.log(56 * 1800) / math.log(28 * 1800),
                                   2 * math.log(112 * 1800) / math.log(56 * 1800)], rel=1e-12)


def test_one_slow_run_moves_the_ratio_of_medians_but_not_the_paired_ratio():
    # linear cost; round 0's 56-minute run 1.5x slow (the box's speed changed within the round).
    # 28 min: 2.8 x (1.0, 1.4, 0.8), median 2.8 (round 0); 56 min: 5.6 x (1.5, 1.4, 0.8), median
    # 7.84 (round 1): ratio of medians 2.8. Paired: 3.0, 2.0, 2.0, median 2.0.
    per_size = _runs(_cost)
    per_size[56.0][0]["steps"]["linear"] *= 1.5
    lines = bp.scale_table(per_size, "wall", 5, "planted")
    row = next(ln for ln in lines if ln.startswith("| linear |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1:] == ["2.80", "7.84", "11.20", "2.00", "2.00", "2.00"]
    verdict = next(ln for ln in lines if ln.startswith("Ratio per doubling"))
    assert "linear (" not in verdict and "quadratic (28→56 min: 4.00)" in verdict
    unpaired = next(ln for ln in lines if ln.startswith("For comparison"))
    assert "linear (28→56 min: 2.80)" in unpaired and "quadratic (28→56 min: 4.00)" in unpaired


def test_verdict_flags_the_superlinear_step_only():
    lines = bp.scale_table(_runs(_cost), "cpu", 5, "planted")
    verdict = next(ln for ln in lines if ln.startswith("Ratio per doubling"))
    assert "**not met** by quadratic (28→56 min: 4.00); quadratic (56→112 min: 4.00)" in verdict
    assert "linear (" not in verdict and "n log n (" not in verdict  # 2.0 and ~2.13: linear enough
    # whole-analysis rows: the planted 10 s per minute of speech, paired ratio 2
    wall = next(ln for ln in lines if ln.startswith("| whole analysis, wall s |"))
    assert [c.strip() for c in wall.strip("|").split("|")][1:] == ["280.0", "560.0", "1120.0",
                                                                  "2.00", "2.00", "2.00"]


def test_a_step_one_round_lacks_is_left_out_of_that_rounds_ratio():
    per_size = _runs(_cost, missing={("linear", 56.0, 1)})
    steps, overall = bp.paired_ratios(per_size, lambda r: r["steps"].get("linear", float("nan")))
    assert steps == pytest.approx([2.0, 2.0]) and overall == pytest.approx(2.0)
    per_size = _runs(_cost, missing={("linear", 56.0, r) for r in range(3)})
    steps, overall = bp.paired_ratios(per_size, lambda r: r["steps"].get("linear", float("nan")))
    assert all(math.isnan(k) for k in steps) and overall == pytest.approx(2.0)


def test_alternating_order_puts_every_size_at_the_same_mean_position():
    sizes = [112.0, 7.0, 28.0, 14.0]
    pos = {m: 0 for m in sizes}
    for rnd in range(4):
        order = bp.size_order(sizes, rnd, "alternate")
        assert sorted(order) == sorted(sizes)
        for i, m in enumerate(order):
            pos[m] += i
    assert len(set(pos.values())) == 1  # a drift linear in time falls on every size alike
    assert bp.size_order(sizes, 1, "ascending") == [7.0, 14.0, 28.0, 112.0]
    with pytest.raises(ValueError, match="ascending or alternate"):
        bp.size_order(sizes, 0, "random")


def test_a_kept_raw_file_prints_the_same_table(tmp_path, capsys):
    """--raw-out's file (sizes as keys, every round's result) read back with --from-raw: the
    planted runs' table, and a clear message for a file that is not one."""
    import json

    per_size = _runs(_cost)
    raw = tmp_path / "raw.json"
    raw.write_text(json.dumps({f"{m:g}": [dict(r, round=i) for i, r in enumerate(runs)]
                               for m, runs in per_size.items()}))
    assert bp.main(["--from-raw", str(raw), "--clock", "cpu"]) == 0
    printed = capsys.readouterr().out.splitlines()
    direct = bp.scale_table(per_size, "cpu", 5, "x")
    table = [ln for ln in direct if ln.startswith("|")]
    assert [ln for ln in printed if ln.startswith("|")] == table
    assert any("**not met** by quadratic (28→56 min: 4.00)" in ln for ln in printed)
    assert any(ln.startswith(f"From {raw}: 3 rounds at each size") for ln in printed)
    (tmp_path / "bad.json").write_text("[1, 2]")
    with pytest.raises(SystemExit, match="bad.json: not a --raw-out file"):
        bp.main(["--from-raw", str(tmp_path / "bad.json")])


def test_the_probe_row_shows_the_boxs_drift_between_a_rounds_runs():
    """Fixed work before every run: 30 ms on a steady box, × the round's speed (DRIFT), and round
    0's 56-minute run began on a box 1.5× slower. Medians over the rounds: 30·(1.0, 1.4, 0.8) → 30
    at 28 and 112 min, 30·(1.5, 1.4, 0.8) → 42 at 56; paired ratios per doubling 28→56: 1.5, 1.0,
    1.0 → 1.0 (the slow run is one round's), 56→112: 1/1.5, 1, 1 → 1.0. A raw file without the
    probe (sessions 15–17) has no such row."""
    per_size = _runs(_cost)
    for m, runs in per_size.items():
        for r, run in enumerate(runs):
            run["probe_ms"] = 30.0 * DRIFT[r] * (1.5 if (m, r) == (56.0, 0) else 1.0)
    lines = bp.scale_table(per_size, "wall", 5, "planted")
    row = next(ln for ln in lines if ln.startswith("| box speed probe"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1:] == ["30.0", "42.0", "30.0", "1.00", "1.00", "1.00"]
    assert not any("box speed probe" in ln for ln in bp.scale_table(_runs(_cost), "wall", 5, "x"))


def test_step_order_puts_every_size_at_the_same_mean_position_within_a_child():
    """--interleave: over an even number of steps each size's mean position among the sizes is
    the middle one, in every round; round 2 starts where round 1 does not."""
    sizes = [7.0, 14.0, 28.0]
    for rnd in (0, 1):
        pos = {m: [] for m in sizes}
        for step in range(10):
            order = bp.step_order(sizes, step, rnd)
            assert sorted(order) == sizes
            for i, m in enumerate(order):
                pos[m].append(i)
        assert all(sum(p) / len(p) == 1.0 for p in pos.values()), pos
    assert bp.step_order(sizes, 0, 0) == sizes and bp.step_order(sizes, 0, 1) == sizes[::-1]


def test_interleaved_sizes_run_each_step_at_every_size_before_the_next(monkeypatch):
    """A planted analysis: step k at m minutes takes (k + 1) × m seconds on a planted clock and
    records when it ran. The oracle: the calls come step by step in step_order's order, and each
    size's wall seconds are its own steps' sum, (1 + 2 + 3) × m, whatever ran in between."""
    clock = [0.0]
    calls = []

    def fake_steps(corpus, t, seed=0, n_draws=10, per_iteration=None):
        for k in range(3):
            clock[0] += (k + 1) * corpus
            calls.append((k, corpus))
            t[f"step {k}"] = (k + 1) * corpus
            yield
        t["_private"] = object()

    def fake_warm():  # torch's once-per-process set-up: 100 s on the planted clock
        clock[0] += 100.0
        calls.append("warm")
        return 100.0

    monkeypatch.setattr(bp, "analysis_steps", fake_steps)
    monkeypatch.setattr(bp, "warm_neural", fake_warm)
    monkeypatch.setattr(bp, "build_demo_corpus", lambda seed, duration_s: duration_s / 60.0)
    monkeypatch.setattr(bp, "load_manifest", lambda m: m)
    monkeypatch.setattr(bp.time, "perf_counter", lambda: clock[0])
    monkeypatch.setattr(bp, "_cpu_with_workers", lambda: 2 * clock[0])
    out = bp.interleaved_sizes([14.0, 7.0], seed=3, rnd=1)
    # the warm-up once, before any size's first step, and in no size's wall or CPU seconds
    assert calls == ["warm", (0, 14.0), (0, 7.0), (1, 7.0), (1, 14.0), (2, 14.0), (2, 7.0)]
    assert [r["minutes"] for r in out] == [28.0, 56.0]
    for r, m in zip(out, (7.0, 14.0)):
        assert r["steps"] == {**{f"step {k}": (k + 1) * m for k in range(3)},  # no private keys
                              bp.WARM_ROW: 100.0}
        assert r["wall"] == pytest.approx(6 * m) and r["cpu"] == pytest.approx(12 * m)
        assert math.isnan(r["peak_rss_mb"])


def _fresh_reruns(monkeypatch, repeats):
    """No parent's rerun list, nothing decided or rerun yet, ``repeats`` runs of a rerun step."""
    monkeypatch.delenv(bp._REPEAT_ENV, raising=False)
    monkeypatch.setattr(bp, "_DECIDED", {})
    monkeypatch.setattr(bp, "_RERUN_KEYS", [])
    monkeypatch.setattr(bp, "_RERUNS", [0.0, 0.0])
    monkeypatch.setattr(bp, "_REPEATS", [repeats])


def test_a_step_decided_at_a_larger_size_is_rerun_as_the_smallest_would_decide(monkeypatch):
    """--interleave runs some steps' sizes descending, so a larger size can decide whether a
    step is rerun. Planted steps cost 0.3 × m s (2.1 s at 7 min: rerun) or 0.5 × m s (3.5 s: not)
    on a planted clock; the oracle is the decision at the smallest size, whichever size runs the
    step first (step 0 and 2 descending, step 1 ascending in round 1)."""
    clock = [0.0]
    runs = {}

    def fake_steps(corpus, t, seed=0, n_draws=10, per_iteration=None):
        for k, cost in enumerate((0.3, 0.5, 0.5)):
            def fn(k=k, cost=cost):
                clock[0] += cost * corpus
                runs.setdefault((k, corpus), []).append(cost * corpus)
            _, t[f"step {k}"] = bp._timed(f"s{k}", fn)
            yield

    _fresh_reruns(monkeypatch, repeats=3)
    monkeypatch.setattr(bp, "analysis_steps", fake_steps)
    monkeypatch.setattr(bp, "warm_neural", lambda: 0.0)
    monkeypatch.setattr(bp, "build_demo_corpus", lambda seed, duration_s: duration_s / 60.0)
    monkeypatch.setattr(bp, "load_manifest", lambda m: m)
    monkeypatch.setattr(bp, "_now", lambda: clock[0])
    monkeypatch.setattr(bp.time, "perf_counter", lambda: clock[0])
    monkeypatch.setattr(bp, "_cpu_with_workers", lambda: clock[0])
    out = bp.interleaved_sizes([7.0, 14.0], rnd=1)
    assert [bp.step_order([7.0, 14.0], k, 1)[0] for k in range(3)] == [14.0, 7.0, 14.0]
    assert bp._RERUN_KEYS == ["s0"]
    assert len(runs[0, 7.0]) == len(runs[0, 14.0]) == 3  # rerun at both sizes
    assert len(runs[1, 7.0]) == 2 and len(runs[1, 14.0]) == 1  # 7 decided on a second run
    assert len(runs[2, 14.0]) == 2 and len(runs[2, 7.0]) == 1  # 14 decided, at 2 × 3 s
    for r, m in zip(out, (7.0, 14.0)):
        assert r["steps"] == {"step 0": pytest.approx(0.3 * m), "step 1": pytest.approx(0.5 * m),
                              "step 2": pytest.approx(0.5 * m), bp.WARM_ROW: 0.0}
        assert r["wall"] == pytest.approx(1.3 * m)  # each step's first run; reruns left out
    assert bp._SIZE_SCALE == [1.0]


def test_a_steps_rerun_is_decided_once_for_the_sizes_of_a_process(monkeypatch):
    """Without the parent's list, the first run of a step in the process decides whether it is
    rerun, and a later size follows it: 1 s at the first size (rerun) and 3 s at the next (rerun
    too), so both sizes' rows are medians of the same number of runs."""
    _fresh_reruns(monkeypatch, repeats=3)
    clock = [0.0]
    monkeypatch.setattr(bp, "_now", lambda: clock[0])
    runs = []

    def step(sec):
        def fn():
            clock[0] += sec
            runs.append(sec)
        return fn

    assert bp._timed("s", step(1.0))[1] == 1.0 and len(runs) == 3
    assert bp._timed("s", step(3.0))[1] == 3.0 and len(runs) == 6
    # over REPEAT_BELOW_S twice (the second run decides): its first run is its row, once at
    # every later size
    assert bp._timed("long", step(5.0))[1] == 5.0 and len(runs) == 8
    assert bp._timed("long", step(1.0))[1] == 1.0 and len(runs) == 9  # ... at every size
    assert bp._RERUN_KEYS == ["s"]


def test_a_step_whose_first_run_pays_first_calls_is_decided_on_its_second(monkeypatch):
    """A first run over REPEAT_BELOW_S that only its first calls put there (planted: 5 s, then
    2 s a run) is rerun, at this size and the next: the row is the fastest of _REPEATS runs, the
    first run's result is returned, and a later size's first run no longer decides."""
    _fresh_reruns(monkeypatch, repeats=3)
    clock = [0.0]
    monkeypatch.setattr(bp, "_now", lambda: clock[0])
    runs = []

    def step(first, then):
        def fn():
            clock[0] += first if not runs else then
            runs.append(clock[0])
            return len(runs)
        return fn

    assert bp._timed("eval", step(5.0, 2.0)) == (1, 2.0) and len(runs) == 3
    runs.clear()
    assert bp._timed("eval", step(8.0, 4.0)) == (1, 4.0) and len(runs) == 3  # rerun here too
    assert bp._RERUN_KEYS == ["eval"]
    monkeypatch.setattr(bp, "_REPEATS", [1])  # the paper-scale table: one run, nothing decided
    runs.clear()
    assert bp._timed("other", step(5.0, 2.0)) == (1, 5.0) and len(runs) == 1
    assert "other" not in bp._DECIDED


class _FakeFit:
    """A warm start that costs ``ms_per_frame`` × its frames per iteration on a planted clock."""

    def __init__(self, tag, log, clock, ms_per_frame):
        self.tag, self.log, self.clock, self.ms = tag, log, clock, ms_per_frame

    def save(self, path):
        Path(path).write_text(self.tag)

    def fit(self, feats, init):
        assert init == "given" and self.max_iter == bp.PER_ITER_N and self.moves == ()
        self.log.append(self.tag)
        self.clock[0] += self.max_iter * 1e-3 * self.ms[self.tag[:3]] * sum(len(x) for x in feats)
        self.n_iter_ = self.max_iter
        return self


def test_stage1_warm_starts_of_the_sizes_run_in_turn(monkeypatch):
    """stage1_per_iteration_sizes: warm start i of a model runs at every size before warm start
    i + 1, in step_order's order; each size's row is its planted cost per iteration (frames ×
    ms per frame), and its seconds are its own warm starts' (the oracle: the planted clock)."""
    from analysis.hmm import parallel

    clock, log = [0.0], []
    cost = {"Λ_g": 0.002, "Λ_p": 0.001}
    monkeypatch.setattr(bp, "_now", lambda: clock[0])
    monkeypatch.setattr(bp.time, "perf_counter", lambda: clock[0])
    monkeypatch.setattr(bp, "_cpu_with_workers", lambda: 2 * clock[0])
    monkeypatch.setattr(parallel.ParallelHMM, "load",
                        staticmethod(lambda path: _FakeFit(Path(path).read_text(), log, clock, cost)))
    frames = {0: 100, 1: 200, 2: 400}
    fits = {m: (_FakeFit(f"Λ_g@{m}", log, clock, cost), _FakeFit(f"Λ_p@{m}", log, clock, cost),
                [np.zeros((n, 6))] * 3, [np.zeros((3 * n, 3))] * 3) for m, n in frames.items()}
    rows, spent = bp.stage1_per_iteration_sizes(fits, rnd=1)
    want = [f"{name}@{m}" for name in ("Λ_g", "Λ_p") for rep in range(bp.PER_ITER_REPEATS)
            for m in bp.step_order([0, 1, 2], rep, 1)]
    assert log == want and log[:3] == ["Λ_g@2", "Λ_g@1", "Λ_g@0"]
    for m, n in frames.items():
        g, p = (next(v for k, v in rows[m].items() if k.startswith(name)) for name in ("Λ_g", "Λ_p"))
        assert g == pytest.approx(0.002 * 3 * n) and p == pytest.approx(0.001 * 9 * n)
        wall = bp.PER_ITER_REPEATS * bp.PER_ITER_N * (g + p) * 1e-3
        assert spent[m] == pytest.approx((wall, 2 * wall))
    assert rows[0].keys() == bp.stage1_per_iteration(*fits[0]).keys()


def test_interleaved_sizes_count_each_sizes_warm_starts_to_it(monkeypatch):
    """--interleave: the sizes' Λ warm starts run together inside the last size's step
    (SideBySideStage1); each size's rows are its own, and its wall and CPU seconds are its own
    steps' plus its own warm starts', not the last size's."""
    clock = [0.0]

    def fake_steps(corpus, t, seed=0, n_draws=10, per_iteration=None):
        clock[0] += corpus
        t["step 0"] = corpus
        yield
        per_iteration(t, f"g{corpus}", f"p{corpus}", [np.zeros((int(corpus), 6))], [])
        yield

    def fake_sizes(fits, rnd):
        out, spent = {}, {}
        for i, (lg, lp, fg, fp) in fits.items():
            clock[0] += 10 * len(fg[0])
            out[i] = {"Λ_g alone": float(len(fg[0])), "model": lg}
            spent[i] = (10.0 * len(fg[0]), 20.0 * len(fg[0]))
        return out, spent

    monkeypatch.setattr(bp, "analysis_steps", fake_steps)
    monkeypatch.setattr(bp, "warm_neural", lambda: 0.0)
    monkeypatch.setattr(bp, "stage1_per_iteration_sizes", fake_sizes)
    monkeypatch.setattr(bp, "build_demo_corpus", lambda seed, duration_s: duration_s / 60.0)
    monkeypatch.setattr(bp, "load_manifest", lambda m: m)
    monkeypatch.setattr(bp.time, "perf_counter", lambda: clock[0])
    monkeypatch.setattr(bp, "_cpu_with_workers", lambda: 2 * clock[0])
    out = bp.interleaved_sizes([14.0, 7.0, 28.0], rnd=0)
    for r, m in zip(out, (7.0, 14.0, 28.0)):
        assert r["steps"]["Λ_g alone"] == m and r["steps"]["model"] == f"g{m}"
        assert r["wall"] == pytest.approx(11 * m) and r["cpu"] == pytest.approx(22 * m)


def test_corpus_cache_puts_the_corpora_where_asked(monkeypatch, tmp_path):
    """--corpus-cache DIR: the scale rows build their corpora under DIR (kept for the next run);
    without it, under the bench's scratch folder."""
    import os

    seen = []
    monkeypatch.setenv("ANALYSIS_DATA_DIR", "unset")
    monkeypatch.setenv("ANALYSIS_RUNS_DIR", "unset")
    monkeypatch.setattr(bp, "scale_rows", lambda *a, **k: seen.append(os.environ["ANALYSIS_DATA_DIR"]) or [])
    args = ["--skip-demo", "--skip-paper", "--scale", "7,14"]
    assert bp.main(args + ["--corpus-cache", str(tmp_path / "kept")]) == 0
    assert bp.main(args) == 0
    assert seen[0] == str((tmp_path / "kept").resolve())
    assert Path(seen[1]).name == "data" and Path(seen[1]).parent.name.startswith("bench_pipeline_")


def test_a_rerun_step_reports_its_fastest_run_and_the_table_says_so(monkeypatch):
    """A step under REPEAT_BELOW_S run 5 times at 1.5, 1.0, 1.6, 1.5, 1.4 s on a planted clock
    (this box's two speed levels): its row is 1.0, and the scale table names the estimate — the
    fastest for the results written now, the median for raw files from before it was recorded."""
    _fresh_reruns(monkeypatch, repeats=5)
    clock, costs = [0.0], iter([1.5, 1.0, 1.6, 1.5, 1.4])
    monkeypatch.setattr(bp, "_now", lambda: clock[0])

    def step():
        clock[0] += next(costs)
        return "out"

    assert bp._timed("s", step) == ("out", 1.0)
    runs = _runs(_cost)
    new = {m: [dict(r, rerun=["s"], rerun_estimate=bp.RERUN_ESTIMATE) for r in rs] for m, rs in runs.items()}
    old = {m: [dict(r, rerun=["s"]) for r in rs] for m, rs in runs.items()}
    assert any("the fastest of 5 runs" in line for line in bp.scale_table(new, "wall", 5, "x"))
    assert any("the median of 5 runs" in line for line in bp.scale_table(old, "wall", 5, "x"))


def test_two_raw_files_pool_their_rounds(tmp_path, capsys):
    """--from-raw A,B: the rounds of two runs (the second on other speakers, --first-seed)
    pooled, each keeping its own paired ratios: the table of the concatenated rounds, planted so
    that only pooling gives the right median (A's rounds alone say 4.00 for the quadratic step,
    B's rounds a slower box); sizes that differ between the files are refused."""
    import json

    a, b = _runs(_cost), _runs(_cost, drift=(0.9, 1.2))
    for name, per_size, seed0 in (("a.json", a, 0), ("b.json", b, 3)):
        (tmp_path / name).write_text(json.dumps(
            {f"{m:g}": [dict(r, round=i, seed=seed0 + i) for i, r in enumerate(runs)]
             for m, runs in per_size.items()}))
    pooled = {m: a[m] + b[m] for m in SIZES}
    paths = f"{tmp_path / 'a.json'},{tmp_path / 'b.json'}"
    assert bp.main(["--from-raw", paths, "--clock", "cpu"]) == 0
    printed = capsys.readouterr().out.splitlines()
    want = [ln for ln in bp.scale_table(pooled, "cpu", 5, "x") if ln.startswith("|")]
    assert [ln for ln in printed if ln.startswith("|")] == want
    assert any(ln.startswith(f"From {paths} pooled: 5 rounds at each size (seeds 0, 1, 2, 3, 4)")
               for ln in printed)
    steps, _ = bp.paired_ratios(pooled, lambda r: r["steps"]["linear"])
    assert steps == pytest.approx([2.0, 2.0])  # each round's own drift cancels in its ratio
    (tmp_path / "c.json").write_text(json.dumps({"28": a[28.0], "56": a[56.0]}))
    with pytest.raises(SystemExit, match="c.json: sizes .* differ from the first file's"):
        bp.main(["--from-raw", f"{tmp_path / 'a.json'},{tmp_path / 'c.json'}"])


def test_first_seed_moves_every_rounds_speaker(monkeypatch):
    """--first-seed N with --vary-seed: round r on the demo speaker of seed N + r (corpus built
    and child run on it); without --vary-seed every round on seed N."""
    import json

    built, ran = [], []
    monkeypatch.setattr(bp, "build_demo_corpus", lambda seed, duration_s: built.append(seed))
    monkeypatch.setattr(bp, "box_speed_ms", lambda: 1.0)

    def child(body, args):
        seed = int(args[args.index("--seed") + 1])
        ran.append(seed)
        sizes = [float(m) for m in args[args.index("--interleaved-sizes") + 1].split(",")]
        res = [{"minutes": 4 * m, "steps": {"s": m}, "wall": m, "cpu": m, "peak_rss_mb": 1.0,
                "rerun": [], "rerun_estimate": "fastest"} for m in sizes]

        class P:
            stdout = json.dumps(res)
        return P(), 1.0, 1.0

    monkeypatch.setattr(bp, "_child", child)
    lines = bp.scale_rows([7, 14], "wall", rounds=3, vary_seed=True, interleave=True, first_seed=8)
    assert ran == [8, 9, 10] and sorted(set(built)) == [8, 9, 10]
    assert any("seeds 8–10" in ln for ln in lines)
    ran.clear()
    bp.scale_rows([7, 14], "wall", rounds=2, vary_seed=False, interleave=True, first_seed=8)
    assert ran == [8, 8]




def test_em_iterations_sums_the_restarts_and_the_move_candidates():
    """Planted records: restarts of 12 and 30 iterations, move candidates of 5 and 7 and one
    without a count (a candidate refused before EM) → 54; a model with no records → 0."""
    class Fit:
        restarts_ = [{"n_iter": 12, "final": -1.0}, {"n_iter": 30, "final": -0.9}]
        moves_ = [{"n_iter": 5}, {"name": "split", "accepted": False}, {"n_iter": 7}]

    assert bp.em_iterations(Fit()) == 54
    assert bp.em_iterations(object()) == 0


def test_moves_won_counts_the_accepted_candidates_and_is_a_count_row():
    """Planted records: 4 candidates, 2 accepted (one flag absent, one False) → 2; no records →
    0. The rows are counts: a tripling per doubling in them leaves the verdict met."""
    class Fit:
        moves_ = [{"n_iter": 8, "accepted": True}, {"n_iter": 8}, {"n_iter": 8, "accepted": False},
                  {"n_iter": 17, "accepted": True}]

    assert bp.moves_won(Fit()) == 2
    assert bp.moves_won(object()) == 0
    assert bp.is_count_row("Λ_g: moves won") and bp.is_count_row("Λ_p: moves won")
    runs = {m: [{"minutes": m, "steps": {"Λ_p: moves won": 3.0 ** k, "fit": 0.1 * m},
                 "wall": 0.1 * m, "cpu": 0.1 * m, "peak_rss_mb": float("nan"), "step_repeats": 1,
                 "rerun": [], "rerun_estimate": "fastest"}]
            for k, m in enumerate([28, 56, 112])}
    lines = bp.scale_table(runs, "wall", 1, "planted")
    assert any("**met**" in ln for ln in lines)


def _binom_sf(k: int, n: int, p: float) -> float:
    """P(X ≥ k) for X ~ Binomial(n, p), from its terms (the oracle of the intervals' test)."""
    return sum(math.comb(n, j) * p ** j * (1 - p) ** (n - j) for j in range(k, n + 1))


def test_median_interval_is_the_bootstrap_distribution_of_the_median_in_closed_form():
    """The median of a resample of 7 distinct ratios is its 4th smallest draw, so
    P(median ≤ v_k) = P(Binomial(7, k/7) ≥ 4): the 95 % percentile interval is the pair of
    values where that distribution function crosses 2.5 % and 97.5 % (checked to lie far
    from both, so the resamples' sampling error cannot move it). Ties: 4 rounds at 2.0 and 4 at
    3.0 give [2.0, 3.0] (a resample's median is 2.0 or 3.0 with probability 0.36 each); one value
    repeated gives itself; under 3 rounds, no interval."""
    vals = [1.7, 1.9, 2.0, 2.1, 2.3, 2.6, 2.9]
    cdf = [_binom_sf(4, 7, k / 7) for k in range(1, 8)]
    lo_k = next(k for k, c in enumerate(cdf) if c >= 0.025)
    hi_k = next(k for k, c in enumerate(cdf) if c >= 0.975)
    assert min(abs(c - q) for c in cdf for q in (0.025, 0.975)) > 0.01  # the atoms are clear
    assert bp.median_interval(vals[::-1]) == (vals[lo_k], vals[hi_k])
    assert bp.median_interval([2.0] * 4 + [3.0] * 4) == (2.0, 3.0)
    assert bp.median_interval([2.0] * 5 + [float("nan")]) == (2.0, 2.0)
    assert all(math.isnan(v) for v in bp.median_interval([2.0, 2.5, float("nan")]))


def test_the_intervals_tell_a_faster_step_from_one_these_rounds_cannot_decide():
    """8 planted rounds: a linear step (every round's ratio 2), a linear step whose rounds' ratios
    spread 1.6–2.6 (median 2.1, a run's median could land over 2.2: not decided), and a step
    whose every round grows 2.5–2.9 per doubling (shown faster). The interval table lists each
    ratio with :func:`median_interval` of its rounds' ratios, and the reading names each step
    once, in its place."""
    spread = np.linspace(0.8, 1.3, 8)  # round r's ratio 2·spread[r] on the noisy step
    fast = np.linspace(1.25, 1.45, 8)[::-1]
    per_size = {m: [] for m in SIZES}
    for r in range(8):
        for m in SIZES:
            d = m / 28
            per_size[m].append({"minutes": m, "wall": 10 * m, "cpu": 15 * m, "peak_rss_mb": 500 + m,
                                "rerun": [], "steps": {"steady": 0.1 * d,
                                                       "noisy": d * spread[r] ** math.log2(d),
                                                       "fast": d * fast[r] ** math.log2(d)}})
    lines = bp.scale_table(per_size, "wall", 5, "planted")
    noisy = bp.median_interval(2 * spread)
    fst = bp.median_interval(2 * fast)
    assert noisy[0] < 2.2 < noisy[1] and fst[0] > 2.2
    assert f"| noisy | {2 * np.median(spread):.2f} [{noisy[0]:.2f}, {noisy[1]:.2f}] | " \
           f"{2 * np.median(spread):.2f} [{noisy[0]:.2f}, {noisy[1]:.2f}] |" in lines
    assert "| steady | 2.00 [2.00, 2.00] | 2.00 [2.00, 2.00] |" in lines
    reading = next(ln for ln in lines if ln.startswith("By the intervals"))
    faster, rest = reading.split("; not decided by these rounds")
    assert "fast (28→56 min" in faster and "fast (56→112 min" in faster and "noisy" not in faster
    assert "noisy (28→56 min" in rest and "noisy (56→112 min" in rest
    assert "steady" not in reading and "fast (" not in rest
    few = bp.scale_table({m: runs[:2] for m, runs in per_size.items()}, "wall", 5, "planted")
    reading = next(ln for ln in few if ln.startswith("By the intervals"))
    assert "steady (28→56 min: [nan, nan])" in reading.split("not decided")[1]
