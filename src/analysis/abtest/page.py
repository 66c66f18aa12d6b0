"""The browser test page: ``index.html`` that runs the A-B test from a folder, with no server.

The page embeds, per subject, only the display order of the pairs and the two opaque stimulus
file names of each (never systems, segments or comparisons). The operator opens
``index.html#s03`` (or picks the subject from the list); for every pair the page plays clip A,
then clip B (each can be replayed), and takes one answer on the −2..2 scale. The answer buttons
stay closed until *both* clips of the pair have played to their end once (as HEMVIP and
webMUSHRA require; the videos have no controls, so a clip cannot be skipped to its end); a pair
answered before (going back, or after a reload) stays open. Answers are kept in
the browser's ``localStorage`` so that a reload loses nothing. At the end (or at any time) it
exports the answers as ``responses_<subject>.csv`` (``subject,pair,score``) and ``.json``, both
of which :func:`analysis.abtest.sheets.read_responses` reads.
"""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Mapping, Sequence

from analysis.core.errors import ABTestError
from analysis.abtest.protocol import SCALE

__all__ = ["write_page"]

_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>__TITLE__</title>
<style>
body { font-family: sans-serif; max-width: 1100px; margin: 1em auto; padding: 0 1em; }
.clips { display: flex; gap: 1em; }
.clip { flex: 1; text-align: center; }
.clip video { width: 100%; max-height: 50vh; object-fit: contain; background: #222; }
.clip.playing h3 { color: #c00; }
.scale { display: flex; gap: .5em; margin: 1em 0; }
.scale button { flex: 1; padding: .8em .2em; font-size: 1em; border: 2px solid #888;
  background: #f4f4f4; cursor: pointer; }
.scale button.chosen { background: #2a6; color: #fff; border-color: #174; }
.scale button:disabled { opacity: .45; cursor: not-allowed; }
#gate { color: #555; min-height: 1.2em; }
.nav { display: flex; gap: 1em; align-items: center; }
.hidden { display: none; }
pre { background: #f4f4f4; padding: .5em; max-height: 20em; overflow: auto; }
</style></head><body>
<h1>__TITLE__</h1>
<section id="start">
<p>Each pair shows the same speech twice, with two head motions: clip <b>A</b>, then clip
<b>B</b>. Watch both (replay as often as you like), then say which head motion looks more
natural with the speech. The first __NSTARTUP__ pair(s) are practice.</p>
<label>Subject <select id="subject"></select></label>
<button id="begin">Begin</button>
</section>
<section id="trial" class="hidden">
<h2 id="progress"></h2>
<div class="clips">
 <div class="clip" id="clipA"><h3>A</h3><video id="videoA" preload="auto" playsinline></video>
  <button id="playA">replay A</button></div>
 <div class="clip" id="clipB"><h3>B</h3><video id="videoB" preload="auto" playsinline></video>
  <button id="playB">replay B</button></div>
</div>
<p><button id="playAB">play A then B</button></p>
<p id="gate"></p>
<div class="scale" id="scale"></div>
<div class="nav"><button id="prev">previous pair</button><button id="next" disabled>next pair</button>
<span id="answered"></span></div>
</section>
<section id="done" class="hidden">
<h2>Thank you &mdash; all pairs answered.</h2>
</section>
<section id="export" class="hidden">
<p><button id="exportCsv">download answers (csv)</button>
<button id="exportJson">download answers (json)</button></p>
<pre id="csv"></pre>
</section>
<script id="test-data" type="application/json">__DATA__</script>
<script>
"use strict";
const TEST = JSON.parse(document.getElementById("test-data").textContent);
const $ = (id) => document.getElementById(id);
let subject = null, pairs = [], index = 0, answers = {};
let seen = {A: false, B: false}, chainB = false;

function storageKey() { return "abtest:" + TEST.id + ":" + subject; }
function save() { try { localStorage.setItem(storageKey(), JSON.stringify(answers)); } catch (e) {} }
function load() {
  try { return JSON.parse(localStorage.getItem(storageKey()) || "{}"); } catch (e) { return {}; }
}

function csvText() {
  const rows = ["subject,pair,score"];
  for (const p of pairs) if (p.pair in answers) rows.push(subject + "," + p.pair + "," + answers[p.pair]);
  return rows.join("\\n") + "\\n";
}
function jsonText() {
  return JSON.stringify({subject: subject, test: TEST.id, exported: new Date().toISOString(),
    responses: pairs.filter(p => p.pair in answers).map(p => ({pair: p.pair, score: answers[p.pair]}))},
    null, 1);
}
function download(name, text, type) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(new Blob([text], {type: type}));
  a.download = name;
  document.body.appendChild(a); a.click(); a.remove();
}

function play(which) {
  const v = $("video" + which);
  $("clip" + which).classList.add("playing");
  v.currentTime = 0;
  const p = v.play();
  if (p && p.catch) p.catch(() => $("clip" + which).classList.remove("playing"));
  return v;
}
function stopAll() {
  for (const w of ["A", "B"]) { const v = $("video" + w); v.pause(); $("clip" + w).classList.remove("playing"); }
}
function playAB() {
  stopAll();
  chainB = true;
  play("A");
}
function isOpen() { return (seen.A && seen.B) || (pairs[index].pair in answers); }
function gate() {
  const open = isOpen();
  for (const b of document.querySelectorAll("#scale button")) b.disabled = !open;
  const left = ["A", "B"].filter(w => !seen[w]);
  $("gate").textContent = open ? "" : "Watch " + (left.length === 2 ? "both clips" : "clip " + left[0]) +
    " to the end to answer.";
}
function ended(which) {
  $("clip" + which).classList.remove("playing");
  seen[which] = true;
  gate();
  if (which === "A" && chainB) { chainB = false; play("B"); }
}
function failed(which) {
  $("clip" + which).classList.remove("playing");
  chainB = false;
  $("gate").textContent = "Clip " + which + " could not be played: please tell the experimenter.";
}

function show() {
  stopAll();
  const p = pairs[index];
  const practice = index < TEST.n_startup ? " (practice)" : "";
  $("progress").textContent = "Pair " + p.pair + " of " + pairs.length + practice;
  seen = {A: false, B: false};
  $("videoA").src = p.a; $("videoB").src = p.b;
  gate();
  for (const b of document.querySelectorAll("#scale button"))
    b.classList.toggle("chosen", answers[p.pair] === Number(b.dataset.score));
  $("next").disabled = !(p.pair in answers);
  $("next").textContent = index === pairs.length - 1 ? "finish" : "next pair";
  $("prev").disabled = index === 0;
  $("answered").textContent = Object.keys(answers).length + " of " + pairs.length + " answered";
  playAB();
}
function choose(score) {
  if (!isOpen()) return;
  answers[pairs[index].pair] = score; save();
  for (const b of document.querySelectorAll("#scale button"))
    b.classList.toggle("chosen", Number(b.dataset.score) === score);
  $("next").disabled = false;
  $("answered").textContent = Object.keys(answers).length + " of " + pairs.length + " answered";
  $("csv").textContent = csvText();
}
function finish() {
  stopAll();
  $("trial").classList.add("hidden"); $("done").classList.remove("hidden");
  $("csv").textContent = csvText();
}
function begin() {
  subject = $("subject").value;
  pairs = TEST.subjects[subject];
  answers = load();
  index = 0;
  while (index < pairs.length - 1 && pairs[index].pair in answers) index++;
  $("start").classList.add("hidden"); $("trial").classList.remove("hidden");
  $("export").classList.remove("hidden");
  $("csv").textContent = csvText();
  show();
}

for (const s of Object.keys(TEST.subjects)) {
  const o = document.createElement("option"); o.value = s; o.textContent = s; $("subject").appendChild(o);
}
const hash = decodeURIComponent(location.hash.slice(1));
if (hash in TEST.subjects) $("subject").value = hash;
for (const [score, label] of TEST.scale) {
  const b = document.createElement("button");
  b.dataset.score = score; b.id = "score" + score;
  b.innerHTML = (score > 0 ? "+" : "") + score + "<br>" + label;
  b.onclick = () => choose(score);
  $("scale").appendChild(b);
}
for (const w of ["A", "B"]) {
  $("video" + w).addEventListener("ended", () => ended(w));
  $("video" + w).addEventListener("error", () => failed(w));
}
$("begin").onclick = begin;
$("playA").onclick = () => { stopAll(); chainB = false; play("A"); };
$("playB").onclick = () => { stopAll(); chainB = false; play("B"); };
$("playAB").onclick = playAB;
$("prev").onclick = () => { if (index > 0) { index--; show(); } };
$("next").onclick = () => { if (index < pairs.length - 1) { index++; show(); } else finish(); };
$("exportCsv").onclick = () => download("responses_" + subject + ".csv", csvText(), "text/csv");
$("exportJson").onclick = () => download("responses_" + subject + ".json", jsonText(), "application/json");
</script>
</body></html>
"""


def write_page(path: str | Path, subjects: Mapping[str, Sequence[tuple[int, str, str]]], *,
               test_id: str, n_startup: int, title: str = "Head-motion A-B test") -> Path:
    """Write ``index.html``.

    Parameters
    ----------
    path : path
        Never replaced when it exists.
    subjects : {subject: [(pair, file_a, file_b), ...]} in display order
        ``file_a``/``file_b`` relative to the page (``stimuli/NNN.mp4``).
    test_id : str
        Names the test in the browser's storage and in the json export.
    n_startup : int
        Leading pairs labelled as practice.
    """
    path = Path(path)
    data = {"id": test_id, "n_startup": int(n_startup),
            "scale": [[s, lbl] for s, lbl in SCALE.items()],
            "subjects": {s: [{"pair": int(n), "a": a, "b": b} for n, a, b in rows]
                         for s, rows in subjects.items()}}
    text = json.dumps(data, sort_keys=True).replace("</", "<\\/")
    doc = (_TEMPLATE.replace("__TITLE__", html.escape(title))
           .replace("__NSTARTUP__", str(int(n_startup))).replace("__DATA__", text))
    try:
        with path.open("x", encoding="utf-8") as fh:
            fh.write(doc)
    except FileExistsError:
        raise ABTestError(f"{path} exists: choose another output folder") from None
    return path
