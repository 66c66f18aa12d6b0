"""The README's commands, as a newcomer types them (issue 22 item 1).

* every ``analysis …`` line of every bash block parses with the real command line (each
  bracketed option and each of its alternatives too), and the README says how to reach
  ``.venv``'s ``analysis`` before it shows any command;
* from a fresh copy of the checkout (its tracked and new files, ``.venv`` pointing at this
  interpreter's environment), the "first commands" block runs in order in bash: ``source
  .venv/bin/activate``, ``--help`` of every subcommand, ``synthesize`` and the README's own
  ``abtest build`` line verbatim, both on ``runs/demo`` = a copy of the session's shared smoke
  run (``demo_run``: the smoke line's command, run once per session; smoke sizes: the 60 s
  corpus → the 10 s one, no video);
* marked slow: the same block verbatim, the smoke line included, after ``make demo``'s own run
  (minutes: the 60 s demo, the A-B test's real stimuli).
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
FIRST = "### After `make demo`: the first commands"


def _bash_blocks(text: str) -> list[tuple[str, list[str]]]:
    """(heading above, command lines) of every ```bash block; continuations joined, comments cut."""
    out, heading = [], ""
    for m in re.finditer(r"^(#+ [^\n]*)$|^```bash\n(.*?)^```", text, re.M | re.S):
        if m.group(1):
            heading = m.group(1)
            continue
        joined = m.group(2).replace("\\\n", " ")
        lines = []
        for line in joined.splitlines():
            line = re.sub(r"(^|\s)#.*$", "", line).strip()
            if line:
                lines.append(" ".join(line.split()))
        out.append((heading, lines))
    return out


def _variants(args: str) -> list[str]:
    """The line without its [optional] groups, then with each group's each alternative
    (``a|b`` values: the first)."""
    groups = re.findall(r"\[([^\[\]]*)\]", args)
    base = re.sub(r"\s*\[[^\[\]]*\]", "", args)
    out = [base]
    for g in groups:
        for alt in g.split(" | "):
            out.append(base + " " + re.sub(r"(\S+)\|\S+", r"\1", alt))
    return out


def test_readme_tells_how_to_reach_the_command_before_showing_one():
    text = README.read_text(encoding="utf-8")
    first_cmd = min(text.index("analysis run"), text.index("\nanalysis "))
    assert "source .venv/bin/activate" in text[:first_cmd]
    blocks = dict(_bash_blocks(text))
    assert blocks[FIRST][0] == "source .venv/bin/activate"


def test_every_readme_command_line_parses():
    from analysis.__main__ import _parser

    lines = [ln for _, block in _bash_blocks(README.read_text(encoding="utf-8")) for ln in block
             if ln.startswith(("analysis ", ".venv/bin/analysis ", "python -m analysis "))]
    assert len(lines) >= 8
    for line in lines:
        args = re.sub(r"^(\.venv/bin/analysis|analysis|python -m analysis)\s", "", line)
        if args.strip() == "--help":
            continue
        for variant in _variants(args):
            try:
                _parser().parse_args(shlex.split(variant))
            except SystemExit:
                pytest.fail(f"README line does not parse: {line!r} (as {variant!r})")


def _fresh_copy(tmp_path: Path) -> Path:
    """The checkout's tracked and new (not ignored) files, with ``.venv`` → this environment."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    activate = Path(sys.prefix) / "bin" / "activate"
    if not (activate.is_file() and (Path(sys.prefix) / "bin" / "analysis").is_file()):
        pytest.skip("this interpreter is not a venv with the analysis console script")
    r = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                       cwd=ROOT, capture_output=True, timeout=60)
    assert r.returncode == 0, r.stderr
    dst = tmp_path / "clone"
    for rel in filter(None, r.stdout.decode().split("\0")):
        src = ROOT / rel
        if src.is_file():
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / rel)
    (dst / ".venv").symlink_to(Path(sys.prefix))
    return dst


def _bash(clone: Path, lines: list[str], timeout: float) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ANALYSIS_")}
    # the copy's own code, whatever the environment's editable install points at
    env["PYTHONPATH"] = str(clone / "src")
    script = "set -euo pipefail\n" + "\n".join(lines) + "\n"
    return subprocess.run(["bash", "-c", script], cwd=clone, env=env, capture_output=True,
                          text=True, timeout=timeout)


def _first_commands() -> list[str]:
    return dict(_bash_blocks(README.read_text(encoding="utf-8")))[FIRST]


def test_readme_first_commands_run_in_order_from_a_fresh_copy(tmp_path, demo_run):
    """The block in order in bash from a fresh copy, on the session's shared smoke run: its
    ``runs/demo`` is a copy of :func:`demo_run` (the README's smoke line, ``run --manifest demo
    --smoke``, in process), so ``synthesize`` and ``abtest build`` read a finished run without a
    second smoke run here; the smoke line itself runs from a fresh copy in the slow test below.
    ``abtest build`` is the README's own line, verbatim: its counts derived from the 10 s smoke
    story are checked against a brute force over the target lengths."""
    from analysis.abtest.protocol import MIN_SEGMENT_S, cut_at_pauses
    from analysis.abtest.sheets import read_answer_key
    from analysis.core.layout import ABTestLayout, RunLayout
    from analysis.corpus.io import read_pose_csv
    from analysis.corpus.manifest import load_manifest
    from analysis.features.prosody import ProsodyFeatures

    clone = _fresh_copy(tmp_path)
    lines = _first_commands()
    assert lines[:3] == ["source .venv/bin/activate", "analysis --help",
                         "analysis run --manifest demo --out runs/try --smoke"]
    synth = next(ln for ln in lines if ln.startswith("analysis synthesize"))
    build = next(ln for ln in lines if ln.startswith("analysis abtest build"))
    assert lines.index(synth) < lines.index(build) and "--run runs/demo " in build + " "
    shutil.copytree(demo_run["run"], clone / "runs" / "demo")  # abtest build writes into it
    (clone / "data").symlink_to(demo_run["data"])  # the smoke corpus, read only
    smoke_synth = synth.replace("seed0-60s", "seed0-10s").replace(" --mp4 motion.mp4", "")
    helps = [f"analysis {c} --help >/dev/null" for c in
             ("run", "synthesize", "render", "sweep", "abtest", "abtest build", "abtest analyse")]
    r = _bash(clone, lines[:2] + helps + [smoke_synth, build], timeout=1200)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    assert "usage: " in r.stdout
    angles, fps, _ = read_pose_csv(clone / "motion.csv")
    assert fps == pytest.approx(30.0) and angles.shape[0] >= 290
    assert "[3/3] head motion" in r.stdout
    # abtest build, verbatim: the counts it derived, printed and recorded
    folder = ABTestLayout(clone / "runs" / "demo" / "abtest")
    info = json.loads(folder.build.read_text())
    run = RunLayout(clone / "runs" / "demo")
    test = load_manifest(yaml.safe_load(run.params.read_text())["manifest"]).test
    assert [rec.id for rec in test] == ["story4"]
    pf = ProsodyFeatures.load_npz(run.prosody("story4"))
    mids = 0.5 * (pf.utterances[:-1, 1] + pf.utterances[1:, 0])
    grid = np.arange(12.0, MIN_SEGMENT_S - 1e-9, -0.5)
    dur = float(test[0].duration)
    most = max(len(cut_at_pauses(mids, dur, segment_s=s)) for s in grid)
    assert sorted(info["derived"]) == ["n_drawn", "n_segments", "segment_s"]
    assert info["n_subjects"] == 15 and info["n_drawn"] == most == info["n_segments"]
    assert f"derived: --segment-s {info['segment_s']:g} --n-segments {most} --n-drawn {most}" \
        in r.stdout
    key = read_answer_key(folder.answer_key)
    assert len(key) == 15 * (3 * most + 3 + 3)
    stimuli = sorted((folder.page_dir / "stimuli").glob("*.mp4"))
    assert len(stimuli) == 3 * most
    # a smoke run's stimuli are drawn at notebook 06's smoke size, 160x120, unless --size says
    from analysis.render import probe_video
    assert yaml.safe_load(run.params.read_text())["smoke"] is True
    assert info["size"] == [160, 120] and "stimuli at 160x120" in r.stdout
    probed = probe_video(stimuli[0])
    assert (probed["width"], probed["height"]) == (160, 120)
    assert folder.page.is_file() and not list(folder.page_dir.rglob("*.csv"))


@pytest.mark.slow
def test_readme_first_commands_verbatim_after_make_demo(tmp_path):
    """``make demo``'s run (60 s demo), then the block exactly as printed; the subject's answers
    that ``abtest analyse`` reads are made here as the page would export them."""
    clone = _fresh_copy(tmp_path)
    lines = _first_commands()
    make = (clone / "Makefile").read_text()
    demo = re.search(r"^demo: .*\n\t\$\(PY\) -m analysis (.*)$", make, re.M).group(1)
    cut = next(i for i, ln in enumerate(lines) if ln.startswith("analysis abtest analyse"))
    r = _bash(clone, [lines[0], f"analysis {demo}"] + lines[1:cut], timeout=5400)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    assert "derived: --segment-s" in r.stdout  # the counts it chose for the 60 s story
    from analysis.abtest.sheets import read_answer_key, write_responses
    from analysis.core.layout import ABTestLayout

    folder = ABTestLayout(clone / "runs" / "demo" / "abtest")
    key = [p for p in read_answer_key(folder.answer_key) if p.subject == "s01"]
    rng = np.random.default_rng(0)
    write_responses(clone / "responses_s01.csv",
                    [(p.subject, p.pair, int(rng.integers(-2, 3))) for p in key])
    r = _bash(clone, [lines[0], lines[cut]], timeout=600)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    assert "not yet powered" in (clone / "table2.md").read_text()
    assert (clone / "motion.mp4").is_file()
