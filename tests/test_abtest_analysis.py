"""Table 2 analysis: orientation of every answer, bootstrap CI, Wilcoxon, errors naming rows."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from analysis.__main__ import main
from analysis.abtest.table2 import analyse, bootstrap_ci, oriented_scores, wilcoxon_p
from analysis.abtest.protocol import Pair, make_answer_key
from analysis.abtest.sheets import read_responses, write_answer_key, write_responses
from analysis.core.errors import ABTestError

SEGS = [f"seg{k:02d}" for k in range(1, 16)]

# a hand-made key: one start-up pair, both orientations of each comparison, an identical pair
KEY = [
    Pair("s1", 1, "seg01", "startup", "iohmm", "original"),
    Pair("s1", 2, "seg02", "original-joint_hmm", "original", "joint_hmm"),
    Pair("s1", 3, "seg03", "original-joint_hmm", "joint_hmm", "original"),
    Pair("s1", 4, "seg02", "joint_hmm-iohmm", "iohmm", "joint_hmm"),
    Pair("s1", 5, "seg03", "identical", "iohmm", "iohmm"),
    Pair("s1", 6, "seg02", "original-iohmm", "original", "iohmm"),
    Pair("s2", 1, "seg01", "startup", "joint_hmm", "iohmm"),
    Pair("s2", 2, "seg02", "original-joint_hmm", "joint_hmm", "original"),
    Pair("s2", 3, "seg03", "original-joint_hmm", "joint_hmm", "original"),
    Pair("s2", 4, "seg02", "joint_hmm-iohmm", "joint_hmm", "iohmm"),
    Pair("s2", 5, "seg03", "identical", "original", "original"),
    Pair("s2", 6, "seg02", "original-iohmm", "iohmm", "original"),
]


def test_sign_handling_on_hand_made_answers():
    # s1: prefers original on pair 2 (A=original, -2) and on pair 3 (B=original, +1)
    #     prefers joint_hmm over iohmm shown as B (+2); identical -1; original over iohmm (-1)
    # s2: B=original preferred twice (+2, +1); joint_hmm as A preferred (-1); identical 0;
    #     iohmm (A) preferred over original (-2) → original-iohmm oriented +2
    answers = [("s1", 1, 2), ("s1", 2, -2), ("s1", 3, 1), ("s1", 4, 2), ("s1", 5, -1), ("s1", 6, -1),
               ("s2", 1, -2), ("s2", 2, 2), ("s2", 3, 1), ("s2", 4, -1), ("s2", 5, 0), ("s2", 6, -2)]
    sc = oriented_scores(answers, KEY)
    assert sc == {"original-joint_hmm": {"s1": [-2, -1], "s2": [-2, -1]},
                  "joint_hmm-iohmm": {"s1": [-2], "s2": [-1]},
                  "identical": {"s1": [-1], "s2": [0]},
                  "original-iohmm": {"s1": [-1], "s2": [2]}}
    res = analyse(answers, KEY, seed=0, n_boot=2000)
    assert res["pooled"]["original-joint_hmm"]["mean"] == pytest.approx(-1.5)
    assert res["pooled"]["original-iohmm"]["mean"] == pytest.approx(0.5)
    assert res["pooled"]["identical"]["mean"] == pytest.approx(-0.5)
    assert res["per_subject"]["s2"]["original-iohmm"]["mean"] == 2.0
    assert res["pooled"]["joint_hmm-iohmm"]["n"] == 2
    assert "startup" not in res["pooled"]
    assert list(res["pooled"]) == ["original-joint_hmm", "original-iohmm", "joint_hmm-iohmm",
                                   "identical"]


def test_planted_listener_recovered_under_random_sides():
    """A listener who always prefers original by 1 and joint_hmm over iohmm by 2: whatever the
    sides, the oriented means are exactly −1 and −2 and the identical pairs 0."""
    key = make_answer_key(4, SEGS, seed=1)
    pref = {"original-joint_hmm": -1, "original-iohmm": -1, "joint_hmm-iohmm": -2}
    answers = []
    for p in key:
        if p.comparison in pref:
            first = p.comparison.split("-")[0]
            s = pref[p.comparison] * (1 if p.system_a == first else -1)
        else:
            s = 0
        answers.append((p.subject, p.pair, s))
    res = analyse(answers, key, n_boot=500)
    for c, v in pref.items():
        r = res["pooled"][c]
        assert r["mean"] == v and r["ci_low"] == v == r["ci_high"] and r["n"] == 32
        # every replicate is v ≠ 0: the bootstrap p is its floor 2 / (1 + n_boot); Wilcoxon's is tiny
        assert r["p_value"] == pytest.approx(2 / 501) and r["p_wilcoxon"] < 1e-6
    assert res["pooled"]["identical"]["mean"] == 0 and res["pooled"]["identical"]["p_value"] == 1.0


def test_bootstrap_against_scipy_and_seeded():
    rng = np.random.default_rng(5)
    x = rng.integers(-2, 3, 40)
    lo, hi = bootstrap_ci([x], np.random.default_rng(0), n_boot=20000)
    ref = stats.bootstrap((x,), np.mean, n_resamples=20000, method="percentile",
                          random_state=np.random.default_rng(1)).confidence_interval
    assert lo == pytest.approx(ref.low, abs=0.06) and hi == pytest.approx(ref.high, abs=0.06)
    assert bootstrap_ci([x], np.random.default_rng(0), 20000) == (lo, hi)
    # cluster bootstrap: groups resampled whole (two constant groups → CI spans their means)
    lo2, hi2 = bootstrap_ci([[1] * 5, [-1] * 5], np.random.default_rng(0), 5000)
    assert lo2 == -1 and hi2 == 1


def _exact_p_brute_force(x):
    """Two-sided exact p: all 2^n sign assignments of the ranks (no ties)."""
    import itertools
    ranks = stats.rankdata(np.abs(x))
    t_obs = ranks[np.asarray(x) > 0].sum()
    ts = np.array([sum(r for r, s in zip(ranks, signs) if s)
                   for signs in itertools.product([0, 1], repeat=len(x))])
    mid = ranks.sum() / 2
    return np.mean(np.abs(ts - mid) >= abs(t_obs - mid) - 1e-12)


def _approx_p_by_hand(x):
    """Normal approximation with the tie correction, zeros dropped."""
    x = np.asarray([v for v in x if v != 0], float)
    n, ranks = x.size, stats.rankdata(np.abs(x))
    t = ranks[x > 0].sum()
    _, counts = np.unique(np.abs(x), return_counts=True)
    var = n * (n + 1) * (2 * n + 1) / 24 - np.sum(counts ** 3 - counts) / 48
    return 2 * stats.norm.sf(abs(t - n * (n + 1) / 4) / np.sqrt(var))


def test_wilcoxon_against_independent_oracles():
    x = [0.5, -1.25, 2.0, 3.5, 1.0, 4.0, -0.25, 5.0]  # no ties: exact
    assert wilcoxon_p(x) == pytest.approx(_exact_p_brute_force(x))
    y = [1, -1, 2, 2, 1, 0, 1, 2, -2, 1, 1]  # 5-point answers: ties and a zero
    assert wilcoxon_p(y) == pytest.approx(_approx_p_by_hand(y))
    assert wilcoxon_p(y) == wilcoxon_p(y)  # deterministic
    assert wilcoxon_p([0, 0, 0]) == 1.0 and np.isnan(wilcoxon_p([]))


def _answers():
    return [("s1", n, 0) for n in range(1, 7)]


@pytest.mark.parametrize("bad,match", [
    (("s9", 1, 0), "unknown subject 's9'"),
    (("s1", 7, 0), "has no pair 7"),
    (("s1", 2, 3), r"score 3 is outside the scale −2..2"),
    (("s1", 2, 1.5), r"score 1.5 is outside"),
    (("s1", 2, -1), "pair 2 is answered twice"),
])
def test_inconsistent_input_errors(bad, match):
    answers = _answers()
    if "twice" not in match:
        answers = [a for a in answers if a[1] != 2]
    with pytest.raises(ABTestError, match=match):
        analyse(answers + [bad], KEY)


def test_missing_pairs_error():
    with pytest.raises(ABTestError, match=r"subject s1 has no answer for pair\(s\) 3, 5"):
        analyse([a for a in _answers() if a[1] not in (3, 5)], KEY)


def test_csv_errors_name_the_line(tmp_path):
    p = tmp_path / "r.csv"
    p.write_text("subject,pair,score\ns1,1,0\ns1,2,x\n")
    with pytest.raises(ABTestError, match="line 3.*score='x'"):
        read_responses(p)
    p.write_text("subject,pair,score\n" + "".join(f"s1,{n},0\n" for n in (1, 2, 3, 5, 6)) + "s1,4,5\n")
    with pytest.raises(ABTestError, match="line 7: subject s1 pair 4: score 5"):
        analyse(read_responses(p), KEY)


def test_cli_analyse(tmp_path, capsys):
    key = make_answer_key(3, SEGS, seed=2)
    kp = write_answer_key(tmp_path / "answer_key.csv", key)
    rng = np.random.default_rng(0)
    rp = write_responses(tmp_path / "responses.csv",
                         [(p.subject, p.pair, int(rng.integers(-2, 3))) for p in key])
    out = tmp_path / "table2.md"
    assert main(["abtest", "analyse", "--key", str(kp), "--responses", str(rp),
                 "--out", str(out)]) == 0
    md = out.read_text()
    assert "−0.83" in md or "-0.83" in md
    js = json.loads((tmp_path / "table2.json").read_text())
    assert (tmp_path / "table2_scores.png").read_bytes()[:4] == b"\x89PNG"
    for c in ("original-joint_hmm", "original-iohmm", "joint_hmm-iohmm", "identical"):
        assert set(js["pooled"][c]) >= {"mean", "ci_low", "ci_high", "p_value", "n"}
        assert js["pooled"][c]["n"] == (24 if c != "identical" else 9)
    direct = analyse(read_responses(rp), key)
    assert js["pooled"]["original-iohmm"]["mean"] == pytest.approx(
        direct["pooled"]["original-iohmm"]["mean"])
    # never overwrite; bad rows → exit 2 with the message
    assert main(["abtest", "analyse", "--key", str(kp), "--responses", str(rp),
                 "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("subject,pair,score\ns01,1,9\n")
    assert main(["abtest", "analyse", "--key", str(kp), "--responses", str(bad),
                 "--out", str(tmp_path / "t.md")]) == 2
    assert "line 2" in capsys.readouterr().err


def test_json_responses_in_every_documented_shape(tmp_path):
    one = {"subject": "s1", "responses": [{"pair": n, "score": 0} for n in range(1, 7)]}
    for data in (one, [one], [{"subject": "s1", "pair": n, "score": 0} for n in range(1, 7)]):
        p = tmp_path / "r.json"
        p.write_text(json.dumps(data))
        got = read_responses(p)
        assert [(r.subject, r.pair, r.score) for r in got] == [("s1", n, 0) for n in range(1, 7)]
        assert analyse(got, KEY, n_boot=200)["pooled"]["original-joint_hmm"]["n"] == 2
    p.write_text('{"subject": "s1", "responses": [{"pair": 1}]}')
    with pytest.raises(ABTestError, match="entry 0 response 0: needs subject, pair and score"):
        read_responses(p)
    p.write_text("{not json")
    with pytest.raises(ABTestError, match="not valid json"):
        read_responses(p)


@pytest.mark.parametrize("n_subjects", [1, 15])
def test_table2_shows_n_on_every_row_and_flags_an_underpowered_panel(n_subjects, tmp_path, capsys):
    """n beside every row (counted here from the key, the oracle); below the paper's 15
    subjects a line says the verdicts are not yet powered, and each verdict says so."""
    from analysis.abtest.table2 import format_table2, table2_json

    key = make_answer_key(n_subjects, SEGS, seed=5)
    rng = np.random.default_rng(1)
    answers = [(p.subject, p.pair, int(rng.integers(-2, 3))) for p in key]
    res = analyse(answers, key, n_boot=200)
    md = format_table2(res)
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[1:-1]]
            for line in md.splitlines() if line.startswith("| ")}
    labels = {"original-joint_hmm": "Original – Γ_gp", "original-iohmm": "Original – IOHMM",
              "joint_hmm-iohmm": "Γ_gp – IOHMM", "identical": "identical pairs"}
    header = rows["comparison"]
    for comp, label in labels.items():
        n = sum(p.comparison == comp for p in key)
        subj = len({p.subject for p in key if p.comparison == comp})
        cells = dict(zip(header, rows[label]))
        assert (int(cells["n answers"]), int(cells["subjects"])) == (n, subj)
        assert cells["verdict"].endswith("(not yet powered)") == (n_subjects < 15)
    for s in {p.subject for p in key}:
        per = rows[s][1:]
        mine = [sum(p.subject == s and p.comparison == c for p in key) for c in labels]
        assert [int(c.rsplit("n=", 1)[1]) for c in per] == mine
    flagged = "Not yet powered: 1 subject(s), the paper had 15" in md
    assert flagged == (n_subjects < 15)
    assert table2_json(res)["powered"] == (n_subjects >= 15)
    kp = write_answer_key(tmp_path / "answer_key.csv", key)
    rp = write_responses(tmp_path / "responses.csv", answers)
    assert main(["abtest", "analyse", "--key", str(kp), "--responses", str(rp), "--out",
                 str(tmp_path / "t2.md"), "--n-boot", "200"]) == 0
    assert ("not yet powered" in capsys.readouterr().out) == (n_subjects < 15)
