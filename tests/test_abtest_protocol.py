"""A-B test protocol (§5): segments cut at pauses, per-subject sheets, answer key, sheets."""

from __future__ import annotations

import csv
import itertools
import re
from collections import Counter

import numpy as np
import pytest

from analysis.abtest.protocol import (COMPARISONS, IDENTICAL, STARTUP, SYSTEMS, cut_at_pauses, make_answer_key, make_sheet, read_segment_table, segments_from_utterances, select_segments)
from analysis.abtest.sheets import (read_answer_key, write_answer_key, write_sheet_csv, write_sheet_html)
from analysis.core.errors import ABTestError, ParameterError

SEGS = [f"seg{k:02d}" for k in range(1, 16)]


def _brute_force_cut(cands, end, target):
    """Every subset of the candidate cuts: the least-squares one."""
    best = None
    for r in range(len(cands) + 1):
        for sub in itertools.combinations(cands, r):
            pts = [0.0, *sub, end]
            cost = sum((b - a - target) ** 2 for a, b in zip(pts[:-1], pts[1:]))
            if best is None or cost < best[0] - 1e-12:
                best = (cost, pts)
    return best[1]


@pytest.mark.parametrize("seed", range(20))
def test_cut_at_pauses_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    end = float(rng.integers(20, 60))
    cands = sorted(set(np.round(rng.uniform(0.5, end - 0.5, rng.integers(1, 11)) * 30) / 30))
    pieces = cut_at_pauses(cands, end, segment_s=12.0)
    pts = [pieces[0][0]] + [b for _, b in pieces]
    assert np.allclose(pts, _brute_force_cut(cands, end, 12.0))
    assert all(p in cands for p in pts[1:-1])  # cut only at pauses


def test_cut_snaps_to_frames_and_covers_recording():
    pieces = cut_at_pauses([11.987, 24.01], 36.02, segment_s=12.0, fps=30.0)
    assert pieces[0][0] == 0.0 and pieces[-1][1] == pytest.approx(36.0)
    for a, b in pieces:
        assert a * 30 == pytest.approx(round(a * 30)) and b * 30 == pytest.approx(round(b * 30))
    assert [round(b, 3) for _, b in pieces] == [12.0, 24.0, 36.0]


def test_segments_from_utterances_cut_in_pauses_and_spread():
    # 100 utterances of 3.5 s with 0.5 s pauses: ≈ 400 s, 33 pieces of 12 s, 15 kept
    utt = np.array([[4.0 * k, 4.0 * k + 3.5] for k in range(100)])
    segs = segments_from_utterances([("story4", utt, 400.0)], n_segments=15, segment_s=12.0)
    assert len(segs) == 15 and [s.id for s in segs] == SEGS
    for s in segs:
        assert abs(s.duration_s - 12.0) <= 4.0  # pauses are 4 s apart
        for t in (s.start_s, s.stop_s):  # every cut inside a pause (or at an end)
            assert t in (0.0, 400.0) or any(u[1] <= t <= n[0] for u, n in zip(utt[:-1], utt[1:]))
    starts = [s.start_s for s in segs]
    assert starts[0] == 0.0 and starts[-1] >= 380.0 and starts == sorted(starts)


def test_too_few_segments_is_a_clear_error():
    with pytest.raises(ABTestError, match="n_segments=15.*lower n_segments or segment_s"):
        select_segments([("r", 0.0, 12.0)] * 4, 15)


def test_hand_made_segment_table(tmp_path):
    p = tmp_path / "segs.csv"
    p.write_text("recording,start_s,stop_s\nstory4,0,12.01\nstory4,12.01,25\n")
    segs = read_segment_table(p, {"story4": 30.0})
    assert [(s.id, s.start_s, s.stop_s) for s in segs] == [("seg01", 0.0, 12.0), ("seg02", 12.0, 25.0)]
    p.write_text("recording,start_s,stop_s\nstory4,0,12\nstory9,3,4\n")
    with pytest.raises(ABTestError, match="line 3.*story9"):
        read_segment_table(p, {"story4": 30.0})
    p.write_text("recording,start_s,stop_s\nstory4,0,12\nstory4,10,20\n")
    with pytest.raises(ABTestError, match="overlap"):
        read_segment_table(p)
    p.write_text("recording,start_s,stop_s\nstory4,0,x\n")
    with pytest.raises(ABTestError, match="line 2"):
        read_segment_table(p)


@pytest.mark.parametrize("seed", range(200))
def test_sheet_invariants(seed):
    sheet = make_sheet("s01", SEGS, np.random.default_rng(seed))
    assert len(sheet) == 30 and [p.pair for p in sheet] == list(range(1, 31))
    assert [p.comparison for p in sheet[:3]] == [STARTUP] * 3
    assert all(p.comparison != STARTUP for p in sheet[3:])
    body = [p for p in sheet if p.comparison in COMPARISONS]
    drawn = {p.segment for p in body}
    assert len(drawn) == 8 and len(body) == 24
    # every comparison set exactly once per drawn segment
    assert Counter((p.segment, p.comparison) for p in body) == {
        (s, c): 1 for s in drawn for c in COMPARISONS}
    for c in COMPARISONS:  # A/B balanced within ±0 for 8 pairs per set
        first = c.split("-")[0]
        n_first_a = sum(p.system_a == first for p in body if p.comparison == c)
        assert n_first_a == 4
        assert all({p.system_a, p.system_b} == set(c.split("-")) for p in body if p.comparison == c)
    ident = [p for p in sheet if p.comparison == IDENTICAL]
    assert len(ident) == 3 and all(p.system_a == p.system_b for p in ident)
    assert {p.system_a for p in ident} == set(SYSTEMS) and {p.segment for p in ident} <= drawn
    assert len({p.segment for p in ident}) == 3
    for p in sheet[:3]:  # start-up pairs: unseen segments, a real comparison
        assert p.segment not in drawn and f"{p.system_a}-{p.system_b}" in COMPARISONS + tuple(
            "-".join(reversed(c.split("-"))) for c in COMPARISONS)


def test_sheets_are_randomised_and_seeded():
    a = make_answer_key(15, SEGS, seed=3)
    b = make_answer_key(15, SEGS, seed=3)
    assert a == b and len(a) == 15 * 30
    assert make_answer_key(5, SEGS, seed=3) == a[:5 * 30]  # a subject's sheet ignores N
    assert a != make_answer_key(15, SEGS, seed=4)
    orders = {tuple((p.segment, p.comparison) for p in a if p.subject == s)
              for s in {p.subject for p in a}}
    assert len(orders) == 15
    # the side is random per pair: position of original-as-A differs across subjects
    pos = Counter(p.pair for p in a if p.comparison in COMPARISONS and p.system_a == "original")
    assert len(pos) > 20


@pytest.mark.parametrize("n_drawn,n_startup,n_identical", [(5, 2, 4), (3, 0, 0), (7, 1, 1)])
def test_counts_are_parameters(n_drawn, n_startup, n_identical):
    segs = SEGS[:9]
    for seed in range(30):
        sheet = make_sheet("x", segs, np.random.default_rng(seed), n_drawn=n_drawn,
                           n_startup=n_startup, n_identical=n_identical)
        assert len(sheet) == 3 * n_drawn + n_startup + n_identical
        assert all(p.comparison == STARTUP for p in sheet[:n_startup])
        for c in COMPARISONS:  # odd counts: within ±1
            first = c.split("-")[0]
            k = sum(p.system_a == first for p in sheet if p.comparison == c)
            assert abs(2 * k - n_drawn) <= 1
        body = [p for p in sheet if p.comparison in COMPARISONS]
        n_first = sum(p.system_a == p.comparison.split("-")[0] for p in body)
        assert abs(2 * n_first - len(body)) <= 1  # and overall


def test_bad_counts():
    with pytest.raises(ParameterError, match="n_drawn=16"):
        make_sheet("x", SEGS, np.random.default_rng(0), n_drawn=16)
    with pytest.raises(ParameterError, match="n_drawn"):
        make_sheet("x", SEGS, np.random.default_rng(0), n_drawn=0)
    with pytest.raises(ParameterError, match="rng"):
        make_sheet("x", SEGS, 0)


def test_answer_key_round_trip_and_sheets_reveal_nothing(tmp_path):
    key = make_answer_key(2, SEGS, seed=0)
    path = write_answer_key(tmp_path / "answer_key.csv", key)
    assert read_answer_key(path) == key
    with pytest.raises(ABTestError, match="exists"):
        write_answer_key(path, key)
    header = path.read_text().splitlines()[0]
    assert header == "subject,pair,segment,comparison,system_a,system_b"
    html = write_sheet_html(tmp_path / "s01.html", "s01", 30).read_text()
    for label in ("A much better", "A better", "no preference", "B better", "B much better"):
        assert label in html
    assert ">30<" in html and "s01" in html
    for secret in ("original", "joint_hmm", "iohmm", "seg0"):
        assert secret not in html
    rows = list(csv.reader(write_sheet_csv(tmp_path / "s01.csv", "s01", 30).open()))
    assert rows[0] == ["subject", "pair", "score"] and rows[-1] == ["s01", "30", ""]


def test_answer_key_errors_name_the_line(tmp_path):
    p = tmp_path / "k.csv"
    p.write_text("subject,pair,segment,comparison,system_a,system_b\n"
                 "s01,1,seg01,original-iohmm,original,joint_hmm\n")
    with pytest.raises(ABTestError, match="line 2.*original-iohmm"):
        read_answer_key(p)
    p.write_text("subject,pair,segment,comparison,system_a,system_b\n"
                 "s01,1,seg01,original-iohmm,original,iohmm\ns01,3,seg02,identical,iohmm,iohmm\n")
    with pytest.raises(ABTestError, match=r"s01 lacks pair\(s\) \[2\]"):
        read_answer_key(p)
    p.write_text("subject,pair,segment\ns01,1,seg01\n")
    with pytest.raises(ABTestError, match="missing column"):
        read_answer_key(p)


def test_segments_of_real_speech_cut_in_pauses(shared_data):
    """Real talking-head speech (4 clips, 96 s): every cut falls where the speech is quiet."""
    from analysis.features.prosody import extract_prosody

    recs, feats = [], {}
    for wav in sorted((shared_data / "styletalk-samples" / "wav").glob("*.wav")):
        pf = extract_prosody(wav, rng=np.random.default_rng(0))
        feats[wav.stem] = pf
        recs.append((wav.stem, pf.utterances, pf.n_frames / pf.rate))
    # few pauses in two of the clips (one 17.6 s utterance): 11 pieces of ≈ 6 s, 10 kept
    segs = segments_from_utterances(recs, n_segments=10, segment_s=6.0)
    assert len(segs) == 10 and len({s.recording for s in segs}) == 4
    for s in segs:
        pf = feats[s.recording]
        assert 2.0 < s.duration_s < 18.0
        for t in (s.start_s, s.stop_s):
            k = int(round(t * pf.rate))
            if 0 < k < pf.n_frames - 1:  # an inner cut: not inside an active utterance
                assert not pf.active[k]
                assert pf.intensity_db[k] < pf.params["intensity_threshold_db"] + 1e-9


# --------------------------------------------------------------------------------------------
# counts derived from the speech, one error for every constraint (issue 22 item 2)


def _utterances(pauses, duration):
    """Active intervals with a 0.4 s gap centred on every pause instant."""
    edges = [0.0] + [x for p in pauses for x in (p - 0.2, p + 0.2)] + [duration]
    return np.array(edges).reshape(-1, 2)


def test_plan_keeps_the_papers_counts_on_long_speech():
    from analysis.abtest.protocol import plan_segments

    utt = _utterances(np.arange(3.0, 240.0, 3.0), 240.0)
    segs, plan = plan_segments([("long", utt, 240.0)])
    assert (plan["n_segments"], plan["segment_s"], plan["n_drawn"]) == (15, 12.0, 8)
    assert plan["note"] == "" and len(segs) == 15
    assert all(s.duration_s == pytest.approx(12.0) for s in segs)  # pauses every 3 s: exact


def test_plan_derives_shorter_segments_on_the_demo_sized_story():
    """60 s with 11 pauses (the demo's test story): the longest target on the 0.5 s grid whose
    cutting gives n_drawn + n_startup = 11 pieces — found here by brute force over the grid."""
    from analysis.abtest.protocol import cut_at_pauses, plan_segments

    rng = np.random.default_rng(4)
    pauses = np.linspace(5, 55, 11) + rng.uniform(-1.5, 1.5, 11)
    utt = _utterances(pauses, 60.0)
    segs, plan = plan_segments([("story", utt, 60.0)])
    mids = 0.5 * (utt[:-1, 1] + utt[1:, 0])
    grid = np.arange(12.0, 3.99, -0.5)
    n_pieces = {s: len(cut_at_pauses(mids, 60.0, segment_s=s)) for s in grid}
    assert max(n_pieces.values()) >= 11  # this story can give the start-up pairs their own
    expect = next(s for s in grid if n_pieces[s] >= 11)
    assert plan["segment_s"] == expect and plan["n_drawn"] == 8
    assert plan["n_segments"] == len(segs) == len(cut_at_pauses(mids, 60.0, segment_s=expect))
    assert f"--segment-s {expect:g}" in plan["note"] and "too short" in plan["note"]
    key = make_answer_key(15, [s.id for s in segs], seed=0, n_drawn=plan["n_drawn"])
    assert len(key) == 15 * 30  # the paper's 30 pairs per subject, on this speech


def test_one_error_names_every_constraint():
    from analysis.abtest.protocol import check_counts, plan_segments

    with pytest.raises(ABTestError) as e:
        check_counts(n_segments=15, n_drawn=20, n_startup=-1, n_identical=3, segment_s=3.0)
    msg = str(e.value)
    assert msg.count("\n  NOT ") == 2 and msg.count("\n  ok  ") == 4
    for text in ("n_startup=-1", "n_drawn=20 ≤ n_segments=15", "segment_s=3.0"):
        assert text in msg
    # the sequence on 60 s of speech: each attempt used to name only its first problem
    utt = _utterances(np.linspace(5, 55, 11), 60.0)
    for kw in ({"n_segments": 15}, {"n_segments": 5}, {"n_segments": 5, "segment_s": 3.0}):
        with pytest.raises(ABTestError) as e:
            plan_segments([("story", utt, 60.0)], **kw)
        msg = str(e.value)
        assert "n_drawn=8 ≤ n_segments" in msg and "the pieces story" in msg
        assert "A combination that works on this speech: --segment-s" in msg
        works = re.search(r"--segment-s (\S+) --n-segments (\d+) --n-drawn (\d+)", msg)
        plan_segments([("story", utt, 60.0)], segment_s=float(works.group(1)),
                      n_segments=int(works.group(2)), n_drawn=int(works.group(3)))  # it works


def test_plan_lowers_n_drawn_only_when_no_length_gives_eight_pieces():
    """A 10 s smoke story with one pause (the smoke demo's): no target ≥ 4 s gives 8 pieces, so
    the derived n_drawn is every piece the best cutting gives (brute force over the grid) and
    the note says it is not the paper's protocol; an explicit n_drawn=8 is still refused, and
    on the 60 s story (which holds 8) the derived n_drawn stays 8."""
    from analysis.abtest.protocol import cut_at_pauses, plan_segments

    utt = _utterances([4.7], 10.0)
    mids = 0.5 * (utt[:-1, 1] + utt[1:, 0])
    grid = np.arange(12.0, 3.99, -0.5)
    most = max(len(cut_at_pauses(mids, 10.0, segment_s=s)) for s in grid)
    assert most == 2
    segs, plan = plan_segments([("story4", utt, 10.0)])
    assert plan["n_drawn"] == most == plan["n_segments"] == len(segs)
    assert "n_drawn" in plan["derived"] and "not the paper's protocol" in plan["note"]
    assert f"--n-drawn {most}" in plan["note"]
    key = make_answer_key(3, [s.id for s in segs], seed=0, n_drawn=plan["n_drawn"])
    assert len(key) == 3 * (3 * most + 3 + 3)
    with pytest.raises(ABTestError, match="n_drawn=8 ≤ n_segments"):
        plan_segments([("story4", utt, 10.0)], n_drawn=8)
    _, long = plan_segments([("story", _utterances(np.linspace(5, 55, 11), 60.0), 60.0)])
    assert long["n_drawn"] == 8 and "not the paper's protocol" not in long["note"]
