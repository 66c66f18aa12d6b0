"""``python -m analysis abtest build``: the whole A-B test folder from a finished run.

``build_abtest(run_dir, n_subjects)`` writes ``<run>/abtest/`` (or ``out``), laid out by
:class:`analysis.core.layout.ABTestLayout`::

    page/                 the subject's bundle: send or serve this folder alone
      index.html          the test page (open in any browser, no server)
      stimuli/NNN.mp4     one video per (segment, system) used by some sheet, neutral names
    key/                  the experimenter's files: keep them away from the subjects
      answer_key.csv      which system is A and B in every pair
      stimuli_key.csv     which system every stimulus shows
      segments.csv        the test segments
      build.json          parameters, counts and environment that made the folder
    sheets/<subject>.html printable answer sheets (and .csv to type a paper sheet in)

Nothing under ``page/`` names a system or a segment: not a file name, not the page source (its
storage id is a hash of the answer key, not the run's name or seed), not the mp4 metadata
(:mod:`analysis.abtest.stimuli`).

Counts: ``n_segments``, ``segment_s`` and ``n_drawn`` left as ``None`` are derived from the
test speech (:func:`analysis.abtest.protocol.plan_segments`): the paper's 15 × ≈ 12 s and 8
when the speech is long enough, fewer and shorter segments on the 60 s demo story; the
derived values are printed (``progress=True``) and recorded in ``key/build.json``. Counts that
cannot be met give one error listing every constraint.

Where the motion comes from: ``original`` is the test recording's pose; ``joint_hmm`` is the
motion notebook 04 wrote (``synthesis/<id>.csv``); ``iohmm`` is synthesised here from the run's
models with :func:`analysis.synthesis.generate.synthesize` (``system="iohmm"``) with the *same*
seed and method notebook 04 used for that recording (``default_rng([run seed, i])``), so the two
synthesised systems share the prosody features and the random draws of step iv and differ only in
step iii. ``baseline=`` (default ``"iohmm"``) puts another system of Table 1's registry in the
IOHMM's slot — e.g. issue 24's ``neural`` — made by
:func:`analysis.evaluation.synthesize.synthesize_system` with the same seed; the slot keeps its
name ``iohmm`` in the answer key and Table 2, and ``build.json["motion"]["baseline_system"]``
says which system it showed. The folder is written under a temporary name beside ``out`` and renamed at the end, so
an interrupted build leaves no half-written test; an existing ``out`` is never touched.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import shutil
import tempfile
from pathlib import Path
from typing import Callable, Mapping

import numpy as np
import yaml

from analysis.core.errors import ABTestError, ParameterError, RunError
from analysis.core.layout import ABTestLayout, RunLayout
from analysis.core.provenance import environment_info
from analysis.corpus.io import read_pose_csv
from analysis.corpus.manifest import load_manifest
from analysis.features.prosody import ProsodyFeatures
from analysis.models.bundle import ModelBundle
from analysis.evaluation.synthesize import synthesize_system
from analysis.abtest.page import write_page
from analysis.abtest.protocol import (COMPARISONS, PAPER_COUNTS, STARTUP, check_counts,
                                      make_answer_key, plan_segments, plan_summary,
                                      read_segment_table)
from analysis.abtest.sheets import write_answer_key, write_sheet_csv, write_sheet_html
from analysis.abtest.stimuli import render_stimuli, stimulus_names, write_stimuli_key

__all__ = ["SIZE", "SMOKE_SIZE", "build_abtest", "default_size", "load_run_systems",
           "parse_size", "write_segments"]

#: Stimulus size (width, height) of an A-B test built from a run.
SIZE = (640, 480)
#: ... from a smoke run (``analysis run --smoke``): a plumbing check that nobody judges, drawn as
#: notebook 06's smoke mode draws it. A tenth of the CPU of a 640×480 stimulus (the 3-D head's
#: vertex work and the encoder's pixels; the smoke story's 9 stimuli: about 8 s against 45 s).
SMOKE_SIZE = (160, 120)


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` → ``(640, 480)``."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise ParameterError(f"--size {text!r}: write WIDTHxHEIGHT, e.g. 640x480") from None
    if w < 16 or h < 16:
        raise ParameterError(f"--size {text!r}: at least 16x16 pixels")
    return w, h


def default_size(run_dir: str | Path) -> tuple[int, int]:
    """The stimulus size of :func:`build_abtest` when none is given: :data:`SMOKE_SIZE` for a
    smoke run (its ``params.yaml`` says ``smoke: true``), :data:`SIZE` otherwise (a run without
    ``params.yaml`` is refused later, by :func:`load_run_systems`)."""
    params = RunLayout(Path(run_dir)).params
    smoke = params.is_file() and bool((yaml.safe_load(params.read_text()) or {}).get("smoke"))
    return SMOKE_SIZE if smoke else SIZE


def _run_params(run: RunLayout) -> dict:
    p = run.params
    if not p.is_file():
        raise RunError(f"{run} is not a finished run ({p.name} missing): run "
                       "`python -m analysis run` first")
    return yaml.safe_load(p.read_text()) or {}


def load_run_systems(run_dir: str | Path, *, progress: bool = False,
                     baseline: str = "iohmm") -> dict:
    """Test recordings of a run with the three systems' angles, audio and pause intervals.

    Returns
    -------
    dict
        ``{"recordings": [ids], "angles": {system: {id: (n, 3)}}, "audio": {id: (x, sr)},
        "utterances": {id: (n, 2) s}, "durations": {id: s}, "fps": float, "params": {...}}``.

    Raises
    ------
    RunError
        The run lacks its parameters, models, prosody features or notebook 04's motion.
    """
    run = RunLayout(Path(run_dir))
    params = _run_params(run)
    if "manifest" not in params:
        raise RunError(f"{run.params} names no manifest: not a run of `analysis run`")
    corpus = load_manifest(params["manifest"])
    tests = corpus.test
    if not tests:
        raise ABTestError(f"corpus {corpus.name} has no test recording: mark one split: test")
    if not run.models_dir.is_dir():
        raise RunError(f"{run.models_dir} is missing: run notebooks 02–03 (analysis run)")
    models = ModelBundle.load(run.models_dir)
    seed, method = int(params.get("seed", 0)), str(params.get("method", "sample"))
    out = {"recordings": [], "angles": {"original": {}, "joint_hmm": {}, "iohmm": {}},
           "audio": {}, "utterances": {}, "durations": {}, "fps": float(models.fps),
           "params": {"run_seed": seed, "method": method, "manifest": str(params["manifest"]),
                      "baseline_system": baseline}}
    targets = corpus.test + corpus.synth  # notebook 04's order: its seeds are [seed, index]
    for i, rec in enumerate(targets):
        if rec.split != "test":
            continue
        feats, synth = run.prosody(rec.id), run.synthesis_csv(rec.id)
        for need, nb in ((feats, "01"), (synth, "04")):
            if not need.is_file():
                raise RunError(f"{need} is missing: run notebook {nb} into {run.root} first")
        pf = ProsodyFeatures.load_npz(feats)
        out["recordings"].append(rec.id)
        out["angles"]["original"][rec.id] = rec.load_pose()[0]
        out["angles"]["joint_hmm"][rec.id] = read_pose_csv(synth)[0]
        if progress:
            print(f"{rec.id}: {baseline} motion (the IOHMM slot)", flush=True)
        out["angles"]["iohmm"][rec.id] = synthesize_system(
            rec.audio_path, models, baseline, rng=np.random.default_rng([seed, i]),
            method=method).angles
        out["audio"][rec.id] = rec.load_audio()
        out["utterances"][rec.id] = pf.utterances
        out["durations"][rec.id] = float(rec.duration)
    return out


def write_segments(path: Path, segments) -> Path:
    """``segments.csv`` (``segment, recording, start_s, stop_s``), readable by ``--segments``."""
    lines = ["segment,recording,start_s,stop_s"] + [
        f"{s.id},{s.recording},{s.start_s:.4f},{s.stop_s:.4f}" for s in segments]
    with path.open("x", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
    return path


def build_abtest(run_dir: str | Path, n_subjects: int, *, out: str | Path | None = None,
                 seed: int = 0, segments=None, n_segments: int | None = None,
                 segment_s: float | None = None, n_drawn: int | None = None, n_startup: int = 3,
                 n_identical: int = 3,
                 size: tuple[int, int] | None = None, writer: Callable | None = None,
                 systems: Mapping | None = None, archive_existing: bool = False,
                 progress: bool = False, baseline: str = "iohmm") -> Path:
    """Build the A-B test folder (module docstring) and return its path.

    Parameters
    ----------
    run_dir : path
        A finished run (notebooks 00→04 at least).
    n_subjects : int
        Sheets to generate (15 in §5).
    out : path, optional
        Default ``<run>/abtest``; refused if it exists.
    seed : int
        Seed of the sheets (subject k: ``default_rng([seed, k])``).
    segments : path or list of Segment, optional
        A hand-made segment list (csv, see :func:`~analysis.abtest.protocol.read_segment_table`)
        instead of cutting at detected pauses into ``n_segments`` of ≈ ``segment_s``.
    n_segments, segment_s, n_drawn : optional
        ``None`` (default): derived from the test speech (module docstring); 15, 12 s, 8 in §5.
    n_startup, n_identical : int
        Protocol counts (3, 3 in §5).
    size : (width, height), optional
        Video size, passed to the writer when it takes ``size``; default :func:`default_size`
        (640×480, or 160×120 for a smoke run), printed with ``progress``.
    writer : callable, optional
        Video writer; default :func:`analysis.render.to_video`.
    systems : dict, optional
        What :func:`load_run_systems` returns (to reuse it across builds).
    archive_existing : bool
        Rename an existing ``out`` to ``<out>.<UTC timestamp>`` first (nothing is lost);
        otherwise an existing ``out`` is an error.
    baseline : str
        The system shown in the IOHMM's slot (module docstring); any system of
        :func:`analysis.evaluation.synthesize.cli_systems` but ``oracle_labels``.
    """
    run = Path(run_dir)
    if not run.is_dir():
        raise RunError(f"run directory {run} does not exist")
    out = Path(out) if out is not None else RunLayout(run).abtest_dir
    if out.exists() and not archive_existing:
        raise ABTestError(f"{out} exists: choose another --out (an A-B test folder is never "
                          "overwritten: its answer key may already be in use), or "
                          "archive_existing=True to keep it under a timestamped name")
    data = systems if systems is not None else load_run_systems(run, progress=progress,
                                                                baseline=baseline)
    if out.exists():
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        target, n = out.with_name(f"{out.name}.{stamp}"), 1
        while target.exists():
            target, n = out.with_name(f"{out.name}.{stamp}-{n}"), n + 1
        out.rename(target)
    fps = data["fps"]
    if size is None:
        size = default_size(run)
        if progress:
            print(f"abtest: stimuli at {size[0]}x{size[1]}"
                  + (" (a smoke run's size; --size to choose)" if size == SMOKE_SIZE else ""),
                  flush=True)
    size = tuple(int(v) for v in size)
    if segments is None:
        segs, plan = plan_segments(
            [(r, data["utterances"][r], data["durations"][r]) for r in data["recordings"]],
            n_segments=n_segments, segment_s=segment_s, n_drawn=n_drawn, n_startup=n_startup,
            n_identical=n_identical, fps=fps)
        n_drawn, segment_s = plan["n_drawn"], plan["segment_s"]
        if progress:
            print(f"abtest: {plan_summary(plan)}", flush=True)
    else:
        segs = (read_segment_table(segments, data["durations"], fps=fps)
                if isinstance(segments, (str, Path)) else list(segments))
        n_drawn = PAPER_COUNTS["n_drawn"] if n_drawn is None else n_drawn
        check_counts(n_segments=len(segs), n_drawn=n_drawn, n_startup=n_startup,
                     n_identical=n_identical,
                     suggestion=f"The segment list gives {len(segs)} segment(s).")
        segment_s = float(np.mean([s.duration_s for s in segs]))
    key = make_answer_key(n_subjects, [s.id for s in segs], seed, n_drawn=n_drawn,
                          n_startup=n_startup, n_identical=n_identical)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp_dir = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    tmp = ABTestLayout(tmp_dir)
    try:
        needed = {(p.segment, s) for p in key for s in (p.system_a, p.system_b)}
        names = stimulus_names(needed, seed)
        rows = render_stimuli(needed, segs, data["angles"], data["audio"], tmp.stimuli_dir,
                              names=names, fps=fps, writer=writer, writer_kwargs={"size": size},
                              progress=progress, relative_to=tmp_dir)
        tmp.key_dir.mkdir()
        write_answer_key(tmp.answer_key, key)
        write_stimuli_key(tmp.stimuli_key, rows)
        write_segments(tmp.segments, segs)
        # the page links the clips relative to itself
        stimuli = tmp.stimuli_dir.relative_to(tmp.page_dir).as_posix()
        subjects: dict[str, list] = {}
        for p in key:
            subjects.setdefault(p.subject, []).append(
                (p.pair, f"{stimuli}/{names[(p.segment, p.system_a)]}",
                 f"{stimuli}/{names[(p.segment, p.system_b)]}"))
        tmp.sheets_dir.mkdir()
        for s, pairs in subjects.items():
            write_sheet_html(tmp.sheet_html(s), s, len(pairs))
            write_sheet_csv(tmp.sheet_csv(s), s, len(pairs))
        # the page's storage id changes with the sheets: answers kept in a browser from another
        # build (other counts, other seed) are never offered for this one; a hash of the key
        # says nothing of the run's name or seed
        key_hash = hashlib.sha256(tmp.answer_key.read_bytes()).hexdigest()[:12]
        write_page(tmp.page, subjects, test_id=key_hash, n_startup=n_startup)
        info = {"run": str(run.resolve()), "seed": int(seed), "n_subjects": int(n_subjects),
                "n_segments": len(segs), "segment_s": float(segment_s),
                "derived": plan["derived"] if segments is None else [],
                "segments_from": str(segments) if isinstance(segments, (str, Path)) else
                ("pauses" if segments is None else "list"),
                "n_drawn": n_drawn, "n_startup": n_startup, "n_identical": n_identical,
                "comparisons": list(COMPARISONS), "size": list(size), "fps": fps,
                "n_stimuli": len(rows), "pairs_per_subject": len(key) // int(n_subjects),
                "n_startup_rows": sum(p.comparison == STARTUP for p in key),
                "motion": data["params"], "environment": environment_info(seed)}
        tmp.build.write_text(json.dumps(info, indent=2, sort_keys=True) + "\n")
        if out.exists():
            raise ABTestError(f"{out} appeared while building (another build?): left untouched; "
                              "choose another --out")
        tmp_dir.rename(out)
    except BaseException:
        shutil.rmtree(tmp_dir, ignore_errors=True)  # only our own partial folder
        raise
    return out
