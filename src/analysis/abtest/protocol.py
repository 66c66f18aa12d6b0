"""The subjective A-B test's protocol (§5): segments of the test story and per-subject sheets.

The paper cut its test story by hand into 15 meaningful segments of about 12 s, drew 8 of them
per subject, and showed three comparison sets over those 8 segments (Original–Γ_gp,
Original–IOHMM, Γ_gp–IOHMM: 24 pairs), 3 identical-algorithm pairs and, first, 3 start-up
pairs: 30 pairs per subject, randomised across conditions and in A/B order, each answered on a
−2..2 scale (A much better … B much better).

Choices where the paper is silent (all counts are parameters with the paper's values as defaults):

* **Segments** (:func:`cut_at_pauses`): a recording is cut only inside pauses — the gaps between
  the active utterances that :mod:`analysis.features.prosody` detects (step 5 of its docstring),
  at the middle of each gap, snapped to the 30 fps video grid. Among all such cuttings the one
  whose segment lengths are nearest to ``segment_s`` in the least-squares sense
  (Σ (length − segment_s)², an exact dynamic programme over the pause candidates) is chosen, so
  the number of pieces follows from the recording length. A 7-min story gives ≈ 35 pieces of
  ≈ 12 s; :func:`select_segments` then keeps ``n_segments`` of them evenly spread over the story
  (every ⌊k·n/n_segments⌉-th piece), so that the test covers the whole story rather than its
  opening minutes. A hand-made segment list (:func:`read_segment_table`) replaces both steps.
* **Drawn segments**: ``n_drawn`` of the segments, uniformly without replacement, per subject.
* **A/B side**: per comparison set, exactly ⌊n/2⌋ or ⌈n/2⌉ of its ``n_drawn`` pairs show the
  set's first system as A (a random permutation of a balanced allocation, the odd one alternating
  between sets), so that a listener's bias for one side cancels from every comparison mean
  instead of merely averaging out. Independent coin flips would leave, for 8 pairs, a 2:6 split
  or worse in 29 % of the sets.
* **Start-up pairs** (answers discarded): each shows a random comparison set, random sides, on a
  segment *not* among the subject's drawn segments (when enough remain; otherwise any segment),
  so that the listener does not meet a test segment before the test proper.
* **Identical-algorithm pairs** (a bias check; expected preference 0): the same stimulus on both
  sides, one per system (original, Γ_gp, IOHMM in a random order, cycling when ``n_identical``
  exceeds 3), each on a different drawn segment.
* **Order**: start-up pairs first, then the 24 + 3 others in one uniform random permutation.
* **Seeds**: subject ``k`` (0-based) draws from ``default_rng([seed, k])``, so a subject's sheet
  does not depend on how many subjects were generated.
* **Counts for short speech** (:func:`plan_segments`): a count left unset is derived from the
  test speech. The paper's 15 segments of ≈ 12 s need ≈ 3 min of it; on shorter speech (the
  60 s demo story) the target length is lowered on a 0.5 s grid, no further than
  :data:`MIN_SEGMENT_S`, until the pauses give ``n_drawn + n_startup`` pieces — so that the
  start-up pairs still meet no test segment — or, failing that, ``n_drawn`` pieces; all the
  pieces (at most 15) are kept. ``n_drawn`` (8) is lowered only as the last resort, when no
  target length down to :data:`MIN_SEGMENT_S` gives 8 pieces (a 10 s smoke story gives 2): it
  sets the pairs per subject and so the test's power, so it then becomes every piece the speech
  gives and the printed note says that this is a check of the pipeline, not the paper's
  protocol. Whatever is derived is returned for printing.
"""

from __future__ import annotations

import csv
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from analysis.core.errors import ABTestError, ParameterError

__all__ = ["SYSTEMS", "COMPARISONS", "STARTUP", "IDENTICAL", "KEY_COLUMNS", "SCALE",
           "Segment", "Pair", "cut_at_pauses", "select_segments", "segments_from_utterances",
           "equal_segments", "plan_segments", "plan_summary", "check_counts", "PAPER_COUNTS",
           "read_segment_table", "make_sheet", "make_answer_key", "subject_ids"]

#: Systems shown in the test: the test recording's own angles, Γ_gp (§3.2) and the IOHMM.
SYSTEMS = ("original", "joint_hmm", "iohmm")
#: The three comparison sets, named ``first-second``; a preference < 0 favours ``first``.
COMPARISONS = ("original-joint_hmm", "original-iohmm", "joint_hmm-iohmm")
STARTUP = "startup"
IDENTICAL = "identical"
#: Columns of ``answer_key.csv``.
KEY_COLUMNS = ("subject", "pair", "segment", "comparison", "system_a", "system_b")
#: The paper's counts (§5): segments, their target length (s), drawn per subject, start-up and
#: identical-algorithm pairs.
PAPER_COUNTS = {"n_segments": 15, "segment_s": 12.0, "n_drawn": 8, "n_startup": 3, "n_identical": 3}
#: The shortest target segment length :func:`plan_segments` derives (s): shorter clips leave a
#: subject too little head motion to judge.
MIN_SEGMENT_S = 4.0
#: The answer scale: score → label.
SCALE = {-2: "A much better", -1: "A better", 0: "no preference", 1: "B better",
         2: "B much better"}


@dataclass(frozen=True)
class Segment:
    """One test segment: ``[start_s, stop_s)`` of a recording, on the video frame grid.

    Attributes
    ----------
    id : str
        ``seg01`` … (1-based, in story order).
    recording : str
    start_s, stop_s : float, seconds
    """

    id: str
    recording: str
    start_s: float
    stop_s: float

    @property
    def duration_s(self) -> float:
        return self.stop_s - self.start_s

    def frames(self, fps: float = 30.0) -> tuple[int, int]:
        """``(first, stop)`` frame indices at ``fps`` (frame k at k / fps)."""
        return int(round(self.start_s * fps)), int(round(self.stop_s * fps))


@dataclass(frozen=True)
class Pair:
    """One row of the answer key: pair ``pair`` (1-based display order) of ``subject``."""

    subject: str
    pair: int
    segment: str
    comparison: str
    system_a: str
    system_b: str

    def as_row(self) -> dict:
        return asdict(self)


# --------------------------------------------------------------------------------------------
# segments


def cut_at_pauses(pauses_s: Sequence[float], duration_s: float, *, segment_s: float = 12.0,
                  fps: float = 30.0) -> list[tuple[float, float]]:
    """Consecutive pieces of ``[0, duration_s)`` cut only at pauses, lengths nearest ``segment_s``.

    Parameters
    ----------
    pauses_s : sequence of float, seconds
        Candidate cut instants (the middle of each pause between utterances).
    duration_s : float, seconds
    segment_s : float, seconds
        Target length.
    fps : float
        Cuts are snapped to the frame grid ``k / fps``.

    Returns
    -------
    list of (start_s, stop_s)
        Covers ``[0, duration_s]``; minimises Σ (length − segment_s)² over all cuttings at the
        candidates (dynamic programme, O(C²) for C candidates).

    Examples
    --------
    >>> cut_at_pauses([5.0, 11.0, 13.0, 25.0], 36.0, segment_s=12.0)
    [(0.0, 13.0), (13.0, 25.0), (25.0, 36.0)]
    """
    if not (np.isfinite(segment_s) and segment_s > 0):
        raise ParameterError(f"segment_s={segment_s!r}: give a positive segment length in seconds")
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ParameterError(f"duration_s={duration_s!r}: the recording has no length")
    end = np.floor(duration_s * fps + 1e-9) / fps
    cand = np.round(np.asarray(list(pauses_s), dtype=np.float64) * fps) / fps
    cand = np.unique(np.concatenate([[0.0], cand[(cand > 0) & (cand < end)], [end]]))
    best = np.full(cand.size, np.inf)
    back = np.zeros(cand.size, dtype=np.int64)
    best[0] = 0.0
    for j in range(1, cand.size):
        cost = best[:j] + (cand[j] - cand[:j] - segment_s) ** 2
        back[j] = int(np.argmin(cost))
        best[j] = cost[back[j]]
    cuts, j = [cand.size - 1], cand.size - 1
    while j > 0:
        j = back[j]
        cuts.append(j)
    cuts = cuts[::-1]
    return [(float(cand[a]), float(cand[b])) for a, b in zip(cuts[:-1], cuts[1:])]


def select_segments(pieces: Sequence[tuple[str, float, float]], n_segments: int = 15
                    ) -> list[Segment]:
    """Keep ``n_segments`` pieces evenly spread over the story; ids ``seg01`` … in story order.

    Parameters
    ----------
    pieces : sequence of (recording, start_s, stop_s), in story order

    Raises
    ------
    ABTestError
        Fewer pieces than ``n_segments`` (the message says how to fix it).
    """
    n_segments = _positive_int(n_segments, "n_segments")
    if len(pieces) < n_segments:
        total = sum(b - a for _, a, b in pieces)
        raise ABTestError(
            f"the test recording(s) ({total:.1f} s) give only {len(pieces)} segment(s) but "
            f"n_segments={n_segments}: lower n_segments or segment_s, or give a hand-made "
            "segment list (--segments table.csv)")
    idx = np.round(np.linspace(0, len(pieces) - 1, n_segments)).astype(int) if n_segments > 1 \
        else np.array([len(pieces) // 2])
    return [Segment(f"seg{k + 1:02d}", str(pieces[i][0]), float(pieces[i][1]), float(pieces[i][2]))
            for k, i in enumerate(idx)]


def segments_from_utterances(recordings: Iterable[tuple[str, np.ndarray, float]], *,
                             n_segments: int = 15, segment_s: float = 12.0, fps: float = 30.0
                             ) -> list[Segment]:
    """Segments of the test recording(s) cut at detected pauses.

    Parameters
    ----------
    recordings : iterable of (recording id, utterances, duration_s)
        ``utterances``: the active intervals ``(n, 2)`` in seconds, e.g.
        :attr:`analysis.features.prosody.ProsodyFeatures.utterances`.
    """
    pieces = []
    for rid, utt, dur in recordings:
        utt = np.asarray(utt, dtype=np.float64).reshape(-1, 2)
        pauses = 0.5 * (utt[:-1, 1] + utt[1:, 0]) if len(utt) > 1 else np.zeros(0)
        pieces += [(rid, a, b) for a, b in cut_at_pauses(pauses, dur, segment_s=segment_s, fps=fps)]
    return select_segments(pieces, n_segments)


def check_counts(*, n_segments, n_drawn, n_startup, n_identical, segment_s=None,
                 n_pieces: int | None = None, speech: str = "", suggestion: str = "") -> None:
    """One :class:`ABTestError` that lists every constraint of the protocol's counts, each marked
    met or not, when any is broken (nothing is raised when all hold).

    Constraints: ``n_segments ≥ 1``, ``n_drawn ≥ 1``, ``n_startup ≥ 0``, ``n_identical ≥ 0``,
    ``segment_s > 0``, ``n_drawn ≤ n_segments`` (a subject's segments are distinct) and, when the
    segments are cut from speech, ``n_segments ≤ n_pieces`` (the pieces its pauses give).
    """
    def is_int(v, low):
        return not isinstance(v, bool) and isinstance(v, (int, np.integer)) and v >= low

    checks = [(is_int(n_segments, 1), f"n_segments={n_segments!r} is a positive integer"),
              (is_int(n_drawn, 1), f"n_drawn={n_drawn!r} is a positive integer"),
              (is_int(n_startup, 0), f"n_startup={n_startup!r} is a non-negative integer"),
              (is_int(n_identical, 0), f"n_identical={n_identical!r} is a non-negative integer")]
    if segment_s is not None:
        ok = isinstance(segment_s, (int, float, np.number)) and np.isfinite(segment_s) \
            and segment_s > 0
        checks.append((bool(ok), f"segment_s={segment_s!r} is a positive length in seconds"))
    ints = is_int(n_segments, 1) and is_int(n_drawn, 1)
    checks.append((ints and n_drawn <= n_segments,
                   f"n_drawn={n_drawn} ≤ n_segments={n_segments} (a subject's segments differ)"))
    if n_pieces is not None:
        checks.append((is_int(n_segments, 1) and n_segments <= n_pieces,
                       f"n_segments={n_segments} ≤ {n_pieces}, the pieces {speech or 'the speech'}"
                       f" gives when cut at pauses into ≈ {segment_s:g} s"))
    if all(ok for ok, _ in checks):
        return
    lines = "\n".join(f"  {'ok ' if ok else 'NOT'} {text}" for ok, text in checks)
    raise ABTestError("the A-B test's counts do not fit together; every constraint:\n" + lines
                      + (f"\n{suggestion}" if suggestion else "")
                      + "\nFix the ones marked NOT (leave --n-segments/--segment-s out to have "
                        "them derived from the speech), or give a hand-made --segments list.")


def plan_segments(recordings: Sequence[tuple[str, np.ndarray, float]], *,
                  n_segments: int | None = None, segment_s: float | None = None,
                  n_drawn: int | None = None, n_startup: int = 3, n_identical: int = 3,
                  fps: float = 30.0) -> tuple[list[Segment], dict]:
    """Segments cut at pauses with every unset count derived from the speech (module docstring).

    Parameters
    ----------
    recordings : sequence of (recording id, utterances (n, 2) s, duration_s)
    n_segments, segment_s, n_drawn : optional
        ``None``: derived (the paper's 15, 12 s, 8 when the speech is long enough).
    n_startup, n_identical : int

    Returns
    -------
    segments : list of Segment
    plan : dict
        ``n_segments, segment_s, n_drawn, n_startup, n_identical`` as used, ``derived`` (the
        names that were derived), ``n_pieces`` and ``note`` (a sentence to print; "" when
        nothing had to change from the paper's counts).

    Raises
    ------
    ABTestError
        The counts cannot be met: one message with every constraint (:func:`check_counts`).
    """
    recordings = [(r, np.asarray(u, dtype=np.float64).reshape(-1, 2), float(d))
                  for r, u, d in recordings]
    total = sum(d for _, _, d in recordings)
    speech = (f"{', '.join(r for r, _, _ in recordings)} ({total:.1f} s, "
              f"{sum(max(len(u) - 1, 0) for _, u, _ in recordings)} pauses)")

    def pieces(s: float) -> list[tuple[str, float, float]]:
        out = []
        for rid, utt, dur in recordings:
            pauses = 0.5 * (utt[:-1, 1] + utt[1:, 0]) if len(utt) > 1 else np.zeros(0)
            out += [(rid, a, b) for a, b in cut_at_pauses(pauses, dur, segment_s=s, fps=fps)]
        return out

    derived = [k for k, v in (("n_segments", n_segments), ("segment_s", segment_s),
                              ("n_drawn", n_drawn)) if v is None]
    drawn = PAPER_COUNTS["n_drawn"] if n_drawn is None else n_drawn
    def is_int(v, low):
        return not isinstance(v, bool) and isinstance(v, (int, np.integer)) and v >= low

    if not (all(is_int(v, 1) for v in (drawn, n_segments or 1)) and is_int(n_startup, 0)
            and is_int(n_identical, 0) and (segment_s is None or (
                isinstance(segment_s, (int, float, np.number)) and np.isfinite(segment_s)
                and segment_s > 0))):  # types and signs first: nothing to cut with
        check_counts(n_segments=drawn if n_segments is None else n_segments, n_drawn=drawn,
                     n_startup=n_startup, n_identical=n_identical, segment_s=segment_s)
    counts = [(float(s), len(pieces(float(s))))
              for s in np.arange(PAPER_COUNTS["segment_s"], MIN_SEGMENT_S - 1e-9, -0.5)]
    most = max(n for _, n in counts)
    if n_drawn is None and most < drawn:  # the last resort (module docstring)
        drawn = most
    wants = [PAPER_COUNTS["n_segments"], drawn + n_startup, drawn]
    best = next(((s, n) for want in wants for s, n in counts if n >= want), None)
    if segment_s is None:
        chosen = best if n_segments is None else next(
            ((s, n) for s, n in counts if n >= n_segments), None)
        segment_s = chosen[0] if chosen else counts[-1][0]
    cut = pieces(segment_s)
    if n_segments is None:
        n_segments = min(PAPER_COUNTS["n_segments"], len(cut))
    lengths = [b - a for _, a, b in cut]
    works = (f"--segment-s {best[0]:g} --n-segments {min(best[1], PAPER_COUNTS['n_segments'])} "
             f"--n-drawn {drawn}") if best and best[1] >= drawn else ""
    check_counts(n_segments=n_segments, n_drawn=drawn, n_startup=n_startup,
                 n_identical=n_identical, segment_s=segment_s, n_pieces=len(cut), speech=speech,
                 suggestion=f"A combination that works on this speech: {works}" if works else
                 f"No cutting of this speech at pauses gives {drawn} segments of ≈ "
                 f"{MIN_SEGMENT_S:g} s or more: lower --n-drawn, or give a hand-made --segments "
                 "list.")
    segs = select_segments(cut, n_segments)
    changed = {k: v for k, v in (("n_segments", n_segments), ("segment_s", segment_s),
                                 ("n_drawn", drawn)) if k in derived and v != PAPER_COUNTS[k]}
    note = ""
    if changed:
        kept = [s.duration_s for s in segs]
        note = (f"the test speech, {speech}, is too short for the paper's "
                f"{PAPER_COUNTS['n_segments']} segments of ≈ {PAPER_COUNTS['segment_s']:g} s; "
                f"derived: --segment-s {segment_s:g} --n-segments {n_segments} --n-drawn {drawn} "
                f"(segments of {min(kept):.1f}–{max(kept):.1f} s"
                + ("" if n_segments >= drawn + n_startup else
                   f"; the {n_startup} start-up pairs reuse test segments") + ")"
                + ("" if drawn >= PAPER_COUNTS["n_drawn"] else
                   f"; only {drawn} segment(s) per subject: a check of the pipeline, not the "
                   f"paper's protocol (it needs {PAPER_COUNTS['n_drawn']} segments of ≥ "
                   f"{MIN_SEGMENT_S:g} s)"))
    return segs, {"n_segments": int(n_segments), "segment_s": float(segment_s),
                  "n_drawn": int(drawn), "n_startup": int(n_startup),
                  "n_identical": int(n_identical), "derived": derived, "n_pieces": len(cut),
                  "piece_lengths_s": [min(lengths), max(lengths)], "note": note}


def plan_summary(plan: dict) -> str:
    """The sentence that says which counts :func:`plan_segments` used (printed by ``abtest
    build`` and notebook 06): its note when a derived count differs from the paper's, else the
    paper's counts."""
    return plan["note"] or (f"the paper's counts: {plan['n_segments']} segments of ≈ "
                            f"{plan['segment_s']:g} s, {plan['n_drawn']} drawn per subject")


def equal_segments(recordings: Iterable[tuple[str, float]], *, n_segments: int = 15,
                   segment_s: float = 12.0, fps: float = 30.0) -> list[Segment]:
    """Back-to-back pieces of exactly ``segment_s`` (on the frame grid), ignoring pauses.

    For recordings without usable pauses (the 10 s smoke demo has one) or quick checks; the
    test proper cuts at pauses (:func:`segments_from_utterances`) or takes a hand-made list.

    Parameters
    ----------
    recordings : iterable of (recording id, duration_s)
    """
    step = round(segment_s * fps) / fps
    if not step > 0:
        raise ParameterError(f"segment_s={segment_s!r}: give a positive length of at least a frame")
    pieces = [(rid, k * step, (k + 1) * step) for rid, dur in recordings
              for k in range(int(np.floor(dur / step + 1e-9)))]
    return select_segments(pieces, n_segments)


def read_segment_table(path: str | Path, durations: dict[str, float] | None = None,
                       fps: float = 30.0) -> list[Segment]:
    """A hand-made segment list: csv with columns ``recording, start_s, stop_s`` (optional ``segment``).

    Times are snapped to the frame grid. With ``durations`` (recording id → seconds) every
    segment is checked to lie inside its recording.

    Raises
    ------
    ABTestError
        Missing columns, unparsable or empty intervals, unknown recordings, overlaps,
        duplicated ids — naming the line.
    """
    path = Path(path)
    rows = read_csv_rows(path, ("recording", "start_s", "stop_s"))
    out: list[Segment] = []
    for line, row in rows:
        where = f"{path} line {line}"
        try:
            a, b = float(row["start_s"]), float(row["stop_s"])
        except ValueError:
            raise ABTestError(f"{where}: start_s/stop_s must be numbers (seconds), got "
                              f"{row['start_s']!r}, {row['stop_s']!r}") from None
        a, b = round(a * fps) / fps, round(b * fps) / fps
        if not (np.isfinite(a) and np.isfinite(b) and 0 <= a < b):
            raise ABTestError(f"{where}: need 0 ≤ start_s < stop_s (at {fps:g} fps), got {a}, {b}")
        rid = row["recording"].strip()
        if durations is not None:
            if rid not in durations:
                raise ABTestError(f"{where}: recording {rid!r} is not a test recording of this run "
                                  f"(test recordings: {', '.join(sorted(durations))})")
            if b > durations[rid] + 0.5 / fps:
                raise ABTestError(f"{where}: stop_s={b} is past the end of {rid} "
                                  f"({durations[rid]:.2f} s)")
        sid = (row.get("segment") or "").strip() or f"seg{len(out) + 1:02d}"
        out.append(Segment(sid, rid, a, b))
    if not out:
        raise ABTestError(f"{path} lists no segments")
    ids = [s.id for s in out]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise ABTestError(f"{path}: segment ids {dup} appear more than once")
    for s, t in ((s, t) for i, s in enumerate(out) for t in out[i + 1:]):
        if s.recording == t.recording and s.start_s < t.stop_s and t.start_s < s.stop_s:
            raise ABTestError(f"{path}: segments {s.id} and {t.id} of {s.recording} overlap")
    return out


# --------------------------------------------------------------------------------------------
# sheets


def subject_ids(n_subjects: int) -> list[str]:
    """``s01`` … ``sNN`` (width grows past 99)."""
    n_subjects = _positive_int(n_subjects, "n_subjects")
    width = max(2, len(str(n_subjects)))
    return [f"s{k + 1:0{width}d}" for k in range(n_subjects)]


def make_sheet(subject: str, segment_ids: Sequence[str], rng: np.random.Generator, *,
               n_drawn: int = 8, n_startup: int = 3, n_identical: int = 3,
               comparisons: Sequence[str] = COMPARISONS) -> list[Pair]:
    """One subject's pairs in display order (see the module docstring for every choice).

    Parameters
    ----------
    subject : str
    segment_ids : sequence of str
        All test segments (15 in the paper).
    rng : numpy.random.Generator
    n_drawn, n_startup, n_identical : int
        8, 3, 3 in the paper: ``len(comparisons) · n_drawn + n_identical + n_startup`` pairs.
    comparisons : sequence of str
        ``"first-second"`` names of systems.

    Returns
    -------
    list of Pair, pair numbers 1 … n (start-up pairs first).
    """
    if not isinstance(rng, np.random.Generator):
        raise ParameterError(f"rng={rng!r}: pass numpy.random.default_rng(seed)")
    segs = list(dict.fromkeys(segment_ids))
    if len(segs) != len(segment_ids):
        raise ParameterError("segment_ids contains duplicates")
    n_drawn = _positive_int(n_drawn, "n_drawn")
    n_startup = _positive_int(n_startup, "n_startup", allow_zero=True)
    n_identical = _positive_int(n_identical, "n_identical", allow_zero=True)
    if n_drawn > len(segs):
        raise ParameterError(f"n_drawn={n_drawn} but only {len(segs)} segments: lower n_drawn or "
                             "add segments")
    pairs_of = [_split_comparison(c) for c in comparisons]
    systems = list(dict.fromkeys(s for p in pairs_of for s in p))
    drawn = [segs[i] for i in rng.choice(len(segs), n_drawn, replace=False)]
    body: list[tuple[str, str, str, str]] = []
    for k in rng.permutation(len(pairs_of)):
        first, second = pairs_of[k]
        n_rev = n_drawn // 2 + (n_drawn % 2) * (len(body) // n_drawn % 2)
        reverse = np.zeros(n_drawn, bool)
        reverse[rng.permutation(n_drawn)[:n_rev]] = True
        for seg, rev in zip(drawn, reverse):
            a, b = (second, first) if rev else (first, second)
            body.append((seg, comparisons[k], a, b))
    order = rng.permutation(systems)
    id_segs = rng.choice(len(drawn), n_identical, replace=n_identical > len(drawn))
    for j in range(n_identical):
        s = str(order[j % len(order)])
        body.append((drawn[id_segs[j]], IDENTICAL, s, s))
    body = [body[i] for i in rng.permutation(len(body))]
    rest = [s for s in segs if s not in drawn]
    pool = rest if len(rest) >= n_startup else segs
    st_segs = rng.choice(len(pool), n_startup, replace=n_startup > len(pool))
    startup = []
    for i in st_segs:
        first, second = pairs_of[int(rng.integers(len(pairs_of)))]
        a, b = (second, first) if rng.random() < 0.5 else (first, second)
        startup.append((pool[i], STARTUP, a, b))
    return [Pair(subject, n + 1, seg, comp, a, b)
            for n, (seg, comp, a, b) in enumerate(startup + body)]


def make_answer_key(n_subjects: int, segment_ids: Sequence[str], seed: int = 0, **counts
                    ) -> list[Pair]:
    """Every subject's sheet: subject ``k`` from ``default_rng([seed, k])``; see :func:`make_sheet`."""
    out: list[Pair] = []
    for k, sid in enumerate(subject_ids(n_subjects)):
        out += make_sheet(sid, segment_ids, np.random.default_rng([int(seed), k]), **counts)
    return out


# --------------------------------------------------------------------------------------------
# helpers


def _split_comparison(name: str) -> tuple[str, str]:
    parts = str(name).split("-")
    if len(parts) != 2 or not all(parts) or parts[0] == parts[1]:
        raise ParameterError(f"comparison {name!r}: write 'first-second' with two different "
                             f"systems, e.g. {COMPARISONS[0]!r}")
    return parts[0], parts[1]


def _positive_int(v, name: str, allow_zero: bool = False) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < (0 if allow_zero else 1):
        raise ParameterError(f"{name}={v!r}: give a {'non-negative' if allow_zero else 'positive'} "
                             "integer")
    return int(v)


def read_csv_rows(path: Path, required: Sequence[str]) -> list[tuple[int, dict]]:
    """Rows of a csv as ``(line number, row)``, values stripped, blank lines skipped.

    Shared by every csv of the A-B test (segment tables here, answer keys and responses in
    :mod:`analysis.abtest.sheets`), so that each names the file and line at fault the same way.

    Raises
    ------
    ABTestError
        The file is missing, unreadable, or its header lacks a ``required`` column.
    """
    if not path.is_file():
        raise ABTestError(f"{path} does not exist")
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.DictReader(fh)
            header = [h.strip() for h in (reader.fieldnames or [])]
            missing = [c for c in required if c not in header]
            if missing:
                raise ABTestError(f"{path}: missing column(s) {missing}; the header must name "
                                  f"{', '.join(required)}")
            rows = []
            for row in reader:
                clean = {(k or "").strip(): (v or "").strip() if isinstance(v, str) else v
                         for k, v in row.items()}
                if not any(clean.get(c) for c in required):
                    continue  # blank line
                rows.append((reader.line_num, clean))
            return rows
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ABTestError(f"{path} is not a readable csv file: {exc}") from exc
