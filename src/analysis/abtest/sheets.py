"""Answer key, printable answer sheets and responses of the A-B test.

* ``answer_key.csv`` — columns :data:`~analysis.abtest.protocol.KEY_COLUMNS`, one row per
  (subject, pair): which segment, which comparison set, which system is A and which is B. It is
  the operator's file; neither the sheets nor the test page reveal it.
* ``sheets/<subject>.html`` (printable, A4) and ``sheets/<subject>.csv`` (``subject, pair,
  score`` with the scores blank, to type a paper sheet in) — subject id, pair numbers and the
  −2..2 scale with its labels, nothing else.
* Responses: ``subject, pair, score`` csv (or the page's json export), whatever produced them.
"""

from __future__ import annotations

import csv
import html
import json
from pathlib import Path
from typing import Iterable, Sequence

from analysis.core.errors import ABTestError
from analysis.abtest.protocol import (COMPARISONS, IDENTICAL, KEY_COLUMNS, SCALE, STARTUP, Pair,
                                      read_csv_rows)

__all__ = ["write_answer_key", "read_answer_key", "write_sheet_html", "write_sheet_csv",
           "read_responses", "write_responses", "Response"]

RESPONSE_COLUMNS = ("subject", "pair", "score")


class Response(tuple):
    """``(subject, pair, score, where)``: one answer and where it was read (for error messages)."""

    __slots__ = ()

    def __new__(cls, subject: str, pair: int, score: int, where: str = ""):
        return super().__new__(cls, (subject, pair, score, where))

    subject = property(lambda self: self[0])
    pair = property(lambda self: self[1])
    score = property(lambda self: self[2])
    where = property(lambda self: self[3])


def _exclusive(path: Path):
    """Open ``path`` for writing, refusing to replace an existing file."""
    try:
        return path.open("x", newline="", encoding="utf-8")
    except FileExistsError:
        raise ABTestError(f"{path} exists: choose another output folder; nothing already "
                          "written is replaced") from None


def write_answer_key(path: str | Path, pairs: Iterable[Pair]) -> Path:
    """Write ``answer_key.csv`` (never over an existing file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _exclusive(path) as fh:
        w = csv.DictWriter(fh, fieldnames=KEY_COLUMNS, lineterminator="\n")
        w.writeheader()
        for p in pairs:
            w.writerow(p.as_row())
    return path


def read_answer_key(path: str | Path) -> list[Pair]:
    """Read and check ``answer_key.csv``.

    Raises
    ------
    ABTestError
        Missing columns, a pair number that is not a positive integer, an unknown comparison,
        systems that do not match their comparison, duplicated or non-consecutive pairs —
        naming the line.
    """
    path = Path(path)
    out: list[Pair] = []
    seen: dict[tuple[str, int], int] = {}
    for line, row in read_csv_rows(path, KEY_COLUMNS):
        where = f"{path} line {line}"
        subject, comp, a, b = row["subject"], row["comparison"], row["system_a"], row["system_b"]
        pair = _int(row["pair"], where, "pair")
        if pair < 1:
            raise ABTestError(f"{where}: pair={pair}; pairs are numbered from 1")
        if comp in COMPARISONS or "-" in comp and comp not in (STARTUP, IDENTICAL):
            first, _, second = comp.partition("-")
            if {a, b} != {first, second}:
                raise ABTestError(f"{where}: comparison {comp} but systems {a!r}/{b!r}")
        elif comp == IDENTICAL:
            if a != b:
                raise ABTestError(f"{where}: an identical pair must show one system twice, got "
                                  f"{a!r}/{b!r}")
        elif comp != STARTUP:
            raise ABTestError(f"{where}: unknown comparison {comp!r}; expected one of "
                              f"{', '.join(COMPARISONS + (STARTUP, IDENTICAL))}")
        if (subject, pair) in seen:
            raise ABTestError(f"{where}: subject {subject} pair {pair} already given on line "
                              f"{seen[subject, pair]}")
        seen[subject, pair] = line
        out.append(Pair(subject, pair, row["segment"], comp, a, b))
    if not out:
        raise ABTestError(f"{path}: the answer key has no rows")
    for subject in dict.fromkeys(p.subject for p in out):
        nums = sorted(p.pair for p in out if p.subject == subject)
        if nums != list(range(1, len(nums) + 1)):
            missing = sorted(set(range(1, nums[-1] + 1)) - set(nums))
            raise ABTestError(f"{path}: subject {subject} lacks pair(s) {missing}")
    return out


def write_sheet_html(path: str | Path, subject: str, n_pairs: int, title: str = "") -> Path:
    """A printable answer sheet: subject id, one row per pair, the −2..2 scale with labels."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    head = "".join(f"<th>{s:+d}<br><small>{html.escape(lbl)}</small></th>"
                   for s, lbl in SCALE.items()).replace("+0", "0")
    rows = "\n".join(f"<tr><td class='n'>{k}</td>" + "<td>&#9675;</td>" * len(SCALE) + "</tr>"
                     for k in range(1, n_pairs + 1))
    doc = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>A-B test sheet {html.escape(subject)}</title>
<style>
@page {{ size: A4; margin: 15mm; }}
body {{ font-family: sans-serif; font-size: 11pt; }}
table {{ border-collapse: collapse; width: 100%; }}
th, td {{ border: 1px solid #444; padding: 2px 4px; text-align: center; }}
td.n {{ font-weight: bold; width: 3em; }}
</style></head><body>
<h2>{html.escape(title or 'Head-motion A-B test')} &mdash; subject <span id="subject">{html.escape(subject)}</span></h2>
<p>For every pair, watch clip A, then clip B, and mark which head motion looks more natural
with the speech. Pairs 1&ndash;3 are practice pairs.</p>
<table><thead><tr><th>pair</th>{head}</tr></thead>
<tbody>
{rows}
</tbody></table>
</body></html>
"""
    with _exclusive(path) as fh:
        fh.write(doc)
    return path


def write_sheet_csv(path: str | Path, subject: str, n_pairs: int) -> Path:
    """``subject, pair, score`` with blank scores: a paper sheet is typed into it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _exclusive(path) as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(RESPONSE_COLUMNS)
        for k in range(1, n_pairs + 1):
            w.writerow([subject, k, ""])
    return path


def write_responses(path: str | Path, responses: Iterable[Sequence]) -> Path:
    """Write ``subject, pair, score`` rows (never over an existing file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _exclusive(path) as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(RESPONSE_COLUMNS)
        for r in responses:
            w.writerow(list(r)[:3])
    return path


def read_responses(path: str | Path) -> list[Response]:
    """Responses from a ``subject, pair, score`` csv, or the test page's json export.

    The json is ``{"subject": ..., "responses": [{"pair": 1, "score": -1}, ...]}``, or a list of
    such objects, or a list of ``{"subject", "pair", "score"}`` rows. Values are checked by
    :func:`analysis.abtest.table2.analyse`, which names the row at fault.
    """
    path = Path(path)
    if path.suffix.lower() == ".json":
        return _read_json_responses(path)
    out = []
    for line, row in read_csv_rows(path, RESPONSE_COLUMNS):
        where = f"{path} line {line}"
        out.append(Response(row["subject"], _int(row["pair"], where, "pair"),
                            _int(row["score"], where, "score"), where))
    if not out:
        raise ABTestError(f"{path} holds no responses")
    return out


def _read_json_responses(path: Path) -> list[Response]:
    if not path.is_file():
        raise ABTestError(f"{path} does not exist")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ABTestError(f"{path} is not valid json: {exc}") from exc
    blocks = data if isinstance(data, list) else [data]
    out = []
    for i, block in enumerate(blocks):
        if not isinstance(block, dict):
            raise ABTestError(f"{path}: entry {i} is not an object")
        rows = block.get("responses", [block])
        for j, r in enumerate(rows):
            where = f"{path} entry {i} response {j}"
            if not isinstance(r, dict):
                raise ABTestError(f"{where}: expected an object with pair and score")
            subject = r.get("subject", block.get("subject"))
            if subject is None or "pair" not in r or "score" not in r:
                raise ABTestError(f"{where}: needs subject, pair and score")
            out.append(Response(str(subject), _int(r["pair"], where, "pair"),
                                _int(r["score"], where, "score"), where))
    if not out:
        raise ABTestError(f"{path} holds no responses")
    return out


def _int(v, where: str, name: str) -> int:
    if isinstance(v, bool):
        raise ABTestError(f"{where}: {name}={v!r} is not an integer")
    if isinstance(v, int):
        return v
    if isinstance(v, float) and v.is_integer():
        return int(v)
    try:
        return int(str(v).strip())
    except ValueError:
        raise ABTestError(f"{where}: {name}={v!r} is not an integer"
                          + ("; every pair needs a score" if str(v).strip() == "" else "")) from None
