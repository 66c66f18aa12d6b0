"""``python -m analysis abtest build``: the whole A-B test folder from a finished run.

``build_abtest(run_dir, n_subjects)`` writes ``<run>/abtest/`` (or ``out``)::

    index.html            the test page (open in any browser, no server)
    stimuli/<hex>.mp4     one video per (segment, system) used by some sheet
    sheets/<subject>.html printable answer sheets (and .csv to type a paper sheet in)
    segments.csv          the test segments
    answer_key.csv        operator file: which system is A and B in every pair
    stimuli_key.csv       operator file: which system every stimulus shows
    build.json            parameters, counts and environment that made the folder

Where the motion comes from: ``original`` is the test recording's pose; ``joint_hmm`` is the
motion notebook 04 wrote (``synthesis/<id>.csv``); ``iohmm`` is synthesised here from the run's
models with :func:`analysis.synthesis.generate.synthesize` (``system="iohmm"``) with the *same*
seed and method notebook 04 used for that recording (``default_rng([run seed, i])``), so the two
synthesised systems share the prosody features and the random draws of step iv and differ only in
step iii. The folder is written under a temporary name beside ``out`` and renamed at the end, so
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
from analysis.synthesis.generate import synthesize
from analysis.abtest.page import write_page
from analysis.abtest.protocol import (COMPARISONS, STARTUP, make_answer_key, read_segment_table,
                                      segments_from_utterances)
from analysis.abtest.sheets import write_answer_key, write_sheet_csv, write_sheet_html
from analysis.abtest.stimuli import render_stimuli, stimulus_name, write_stimuli_key

__all__ = ["build_abtest", "load_run_systems", "parse_size", "write_segments"]


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` → ``(640, 480)``."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise ParameterError(f"--size {text!r}: write WIDTHxHEIGHT, e.g. 640x480") from None
    if w < 16 or h < 16:
        raise ParameterError(f"--size {text!r}: at least 16x16 pixels")
    return w, h


def _run_params(run: RunLayout) -> dict:
    p = run.params
    if not p.is_file():
        raise RunError(f"{run} is not a finished run ({p.name} missing): run "
                       "`python -m analysis run` first")
    return yaml.safe_load(p.read_text()) or {}


def load_run_systems(run_dir: str | Path, *, progress: bool = False) -> dict:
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
           "params": {"run_seed": seed, "method": method, "manifest": str(params["manifest"])}}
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
            print(f"{rec.id}: IOHMM motion", flush=True)
        out["angles"]["iohmm"][rec.id] = synthesize(
            rec.audio_path, models, rng=np.random.default_rng([seed, i]), method=method,
            system="iohmm").angles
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
                 seed: int = 0, segments=None, n_segments: int = 15, segment_s: float = 12.0,
                 n_drawn: int = 8, n_startup: int = 3, n_identical: int = 3,
                 size: tuple[int, int] = (640, 480), writer: Callable | None = None,
                 systems: Mapping | None = None, archive_existing: bool = False,
                 progress: bool = False) -> Path:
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
    n_drawn, n_startup, n_identical : int
        Protocol counts (8, 3, 3 in §5).
    size : (width, height)
        Video size, passed to the writer when it takes ``size``.
    writer : callable, optional
        Video writer; default :func:`analysis.render.to_video`.
    systems : dict, optional
        What :func:`load_run_systems` returns (to reuse it across builds).
    archive_existing : bool
        Rename an existing ``out`` to ``<out>.<UTC timestamp>`` first (nothing is lost);
        otherwise an existing ``out`` is an error.
    """
    run = Path(run_dir)
    if not run.is_dir():
        raise RunError(f"run directory {run} does not exist")
    out = Path(out) if out is not None else RunLayout(run).abtest_dir
    if out.exists() and not archive_existing:
        raise ABTestError(f"{out} exists: choose another --out (an A-B test folder is never "
                          "overwritten: its answer key may already be in use), or "
                          "archive_existing=True to keep it under a timestamped name")
    data = systems if systems is not None else load_run_systems(run, progress=progress)
    if out.exists():
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        target, n = out.with_name(f"{out.name}.{stamp}"), 1
        while target.exists():
            target, n = out.with_name(f"{out.name}.{stamp}-{n}"), n + 1
        out.rename(target)
    fps = data["fps"]
    if segments is None:
        segs = segments_from_utterances(
            [(r, data["utterances"][r], data["durations"][r]) for r in data["recordings"]],
            n_segments=n_segments, segment_s=segment_s, fps=fps)
    elif isinstance(segments, (str, Path)):
        segs = read_segment_table(segments, data["durations"], fps=fps)
    else:
        segs = list(segments)
    key = make_answer_key(n_subjects, [s.id for s in segs], seed, n_drawn=n_drawn,
                          n_startup=n_startup, n_identical=n_identical)
    salt = f"{run.resolve().name}:{seed}"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp_dir = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    tmp = ABTestLayout(tmp_dir)
    try:
        needed = {(p.segment, s) for p in key for s in (p.system_a, p.system_b)}
        rows = render_stimuli(needed, segs, data["angles"], data["audio"], tmp.stimuli_dir,
                              salt=salt, fps=fps, writer=writer, writer_kwargs={"size": size},
                              progress=progress)
        write_answer_key(tmp.answer_key, key)
        write_stimuli_key(tmp.stimuli_key, rows)
        write_segments(tmp.segments, segs)
        stimuli = tmp.stimuli_dir.name  # the page links the clips relative to the folder
        subjects: dict[str, list] = {}
        for p in key:
            subjects.setdefault(p.subject, []).append(
                (p.pair, f"{stimuli}/{stimulus_name(salt, p.segment, p.system_a)}",
                 f"{stimuli}/{stimulus_name(salt, p.segment, p.system_b)}"))
        for s, pairs in subjects.items():
            write_sheet_html(tmp.sheet_html(s), s, len(pairs))
            write_sheet_csv(tmp.sheet_csv(s), s, len(pairs))
        # the page's storage id changes with the sheets: answers kept in a browser from another
        # build (other counts, other seed) are never offered for this one
        key_hash = hashlib.sha256(tmp.answer_key.read_bytes()).hexdigest()[:10]
        write_page(tmp.page, subjects, test_id=f"{salt}:{key_hash}", n_startup=n_startup)
        info = {"run": str(run.resolve()), "seed": int(seed), "n_subjects": int(n_subjects),
                "n_segments": len(segs), "segment_s": float(segment_s),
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
