"""Command line: ``python -m analysis run ...``, ``synthesize ...`` and ``abtest build|analyse ...``.

Examples
--------
Run the whole analysis on the demo speaker (smoke size) into runs/try1::

    python -m analysis run --manifest demo --out runs/try1 --smoke

Sweep a grid of parameters × seeds on Dask, one ordinary run per cell (see :mod:`analysis.workflow.sweep`)::

    python -m analysis sweep --manifest demo --out runs/lc --grid train_minutes=0.5,1,2 \\
        --seeds 0-4 --smoke

Animate new speech with the models of that run::

    python -m analysis synthesize --models runs/try1/models --audio new.wav --out motion.csv \\
        --bvh motion.bvh --mp4 motion.mp4 --seed 3

Render a pose csv as an mp4 of the 3-D head with the speech::

    python -m analysis render --pose motion.csv --audio new.wav --out motion.mp4

Build the subjective A-B test of §5 for 15 subjects, then analyse the collected answers::

    python -m analysis abtest build --run runs/try1 --subjects 15
    python -m analysis abtest analyse --key runs/try1/abtest/key/answer_key.csv \\
        --responses responses.csv --out table2.md
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from analysis.core.errors import AnalysisError, ParameterError, show_warnings_plainly
from analysis.core.memory import keep_freed_memory


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``--help`` shows every default (``(default: 0)``), except for flags (off unless given),
    options without a default and help texts that already say theirs."""

    def _get_help_string(self, action):
        text = action.help or ""
        if (action.default is None or action.default is False or action.required
                or action.default is argparse.SUPPRESS or "default" in text
                or isinstance(action.default, list) and not action.default):
            return text
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m analysis",
                description="Prosody-driven head-gesture animation (Sargin et al. 2007)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="execute notebooks 00→05 into a run directory")
    r.add_argument("--manifest", required=True, help="corpus manifest (.yaml) or 'demo'")
    r.add_argument("--out", required=True, help="run directory (a bare name goes under runs/)")
    r.add_argument("--seed", type=int, default=0, help="seed of every random step")
    r.add_argument("--smoke", action="store_true", help="small sizes for a quick check")
    r.add_argument("--gesture-source", choices=("csv", "video"), default="csv",
                   help="demo speaker: head angles from the pose csv (default) or tracked from "
                        "its rendered stereo video")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a notebook parameter (repeatable)")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--force", action="store_true", help="replace an existing run directory (the old run is kept until "
                   "the new one succeeds, and restored if it fails)")
    g.add_argument("--archive-existing", action="store_true",
                   help="rename an existing run directory to <out>.<timestamp> first")
    r.add_argument("--no-progress", action="store_true", help="no progress bars")
    r.add_argument("--no-figures", action="store_true",
                   help="leave out the notebooks' figure cells (the same numbers, no figures)")
    s = sub.add_parser("synthesize", help="head motion for new speech from trained models")
    s.add_argument("--models", required=True, help="the models/ folder of a finished run")
    s.add_argument("--audio", required=True, help="speech wav")
    s.add_argument("--out", required=True, help="output pose csv (time,pitch,yaw,roll)")
    s.add_argument("--bvh", help="also write a single-joint BVH here")
    s.add_argument("--seed", type=int, default=0, help="seed of the gap fill and the motion draws")
    s.add_argument("--method", choices=("sample", "mlpg"), default="sample",
                   help="step iv: draw from the branch HMMs, or their most likely trajectory")
    s.add_argument("--system", choices=SYNTH_SYSTEMS, default="joint_hmm",
                   help="any system of Table 1's registry (oracle_labels is refused: it needs the "
                   "true motion); the step-iii variants and neural need a bundle trained with them")
    s.add_argument("--force", action="store_true", help="overwrite existing output files")
    s.add_argument("--mp4", help="also render the motion with the speech as an H.264 mp4 here")
    s.add_argument("--no-progress", action="store_true", help="print only the last line")
    _add_render_parser(sub)
    _abtest_parser(sub)
    _sweep_parser(sub)
    _manifest_parser(sub)
    return p


#: ``synthesize --system`` choices: every registered system (analysis.evaluation.synthesize.
#: cli_systems(); spelled out so that the CLI starts without importing the models — a test
#: checks that the two agree)
SYNTH_SYSTEMS = ("joint_hmm", "shifted_prosody", "iohmm", "iohmm_shifted", "random_labels",
                 "mean_pose", "oracle_labels", "joint_hmm_lag", "joint_hmm_lag_shifted",
                 "prosody_classifier", "prosody_classifier_shifted", "prosody_regression",
                 "prosody_regression_shifted", "neural", "neural_shifted")


def _add_render_parser(sub) -> None:
    """``python -m analysis render``: a pose csv (and its speech) → mp4 of the 3-D head."""
    v = sub.add_parser("render", help="render a pose csv as an mp4 of the 3-D head with its speech")
    v.add_argument("--pose", required=True, help="pose csv (time,pitch,yaw,roll; degrees)")
    v.add_argument("--audio", help="speech wav to mux in (must match the motion within one frame)")
    v.add_argument("--out", required=True, help="output .mp4")
    v.add_argument("--side-by-side", dest="side_by_side", metavar="POSE_CSV",
                   help="a second pose csv of the same speech, shown to the right")
    v.add_argument("--labels", help="panel captions, comma-separated (default A,B side by side)")
    v.add_argument("--camera", choices=("front", "three_quarter"), default="front",
                   help="camera of the 3-D head")
    v.add_argument("--size", default="640x480", help="panel size WIDTHxHEIGHT (default 640x480)")
    v.add_argument("--pad", choices=("hold",), help="hold the last pose / pad silence when "
                   "motion and audio differ by more than one frame")
    v.add_argument("--force", action="store_true", help="overwrite an existing --out")


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ParameterError(f"--size {text!r}: give WIDTHxHEIGHT in pixels, e.g. 640x480") from None
    return w, h


def _render(args) -> int:
    from analysis.corpus.io import read_pose_csv
    from analysis.render import to_video

    angles, fps, _ = read_pose_csv(args.pose)
    other = None
    if args.side_by_side:
        other, fps2, _ = read_pose_csv(args.side_by_side)
        if abs(fps2 - fps) > 1e-6:
            raise ParameterError(f"{args.side_by_side} is at {fps2:g} fps but {args.pose} at "
                                 f"{fps:g} fps; resample one of them first")
    labels = tuple(args.labels.split(",")) if args.labels else None
    out = to_video(angles, args.out, audio=args.audio, fps=fps, side_by_side=other,
                   labels=labels, size=_parse_size(args.size), camera=args.camera,
                   pad=args.pad, overwrite=args.force)
    print(f"{angles.shape[0]} frames at {fps:g} fps written to {out}")
    return 0


def _abtest_parser(sub) -> None:
    """``abtest build`` (stimuli, sheets, browser page) and ``abtest analyse`` (Table 2)."""
    a = sub.add_parser("abtest", help="subjective A-B test (§5): build it, analyse its answers")
    a.set_defaults(handler=_abtest)
    asub = a.add_subparsers(dest="abtest_command", required=True)
    b = asub.add_parser("build", help="stimuli, answer key, sheets and index.html from a run",
                        description="Writes <out>/page/ (index.html and the stimuli: the "
                                    "subject's bundle), <out>/key/ (answer key, stimuli key, "
                                    "segments, build.json: the experimenter's) and <out>/sheets/.")
    b.add_argument("--run", required=True, help="a finished run directory (notebooks 00→04)")
    b.add_argument("--subjects", type=int, required=True, help="number of subjects (15 in §5)")
    b.add_argument("--out", help="output folder (default <run>/abtest); never overwritten")
    b.add_argument("--seed", type=int, default=0, help="seed of the sheets (the IOHMM motion uses the run's seed)")
    b.add_argument("--segments", help="hand-made segment list (csv: recording,start_s,stop_s)")
    b.add_argument("--n-segments", type=int, help="segments cut at pauses (default: the "
                   "paper's 15 when the test speech holds them, else as many as it gives, ≤ 15)")
    b.add_argument("--segment-s", type=float, help="target segment length in s (default: the "
                   "paper's 12 when the speech is long enough, else the longest, ≥ 4, that "
                   "gives n_drawn + n_startup segments; printed)")
    b.add_argument("--n-drawn", type=int, help="segments drawn per subject (default: 8; fewer, "
                   "printed, only when no length down to 4 s gives 8 segments)")
    b.add_argument("--n-startup", type=int, default=3, help="start-up pairs (answers dropped)")
    b.add_argument("--n-identical", type=int, default=3, help="identical-algorithm pairs")
    b.add_argument("--size", help="video size WxH (default 640x480; 160x120 for a smoke run, "
                   "as in notebook 06's smoke mode)")
    n = asub.add_parser("analyse", help="Table 2 from an answer key and responses")
    n.add_argument("--key", required=True, help="answer_key.csv")
    n.add_argument("--responses", required=True, help="subject,pair,score csv (or the page's json)")
    n.add_argument("--out", required=True, help="table2.md (table2.json is written beside it)")
    n.add_argument("--seed", type=int, default=0, help="bootstrap seed")
    n.add_argument("--n-boot", type=int, default=10_000, help="bootstrap resamples")


def _sweep_parser(sub) -> None:
    w = sub.add_parser("sweep", help="a grid of parameters × seeds on Dask, one run per cell",
                       description="Every cell of the grid × seeds is one `run` into "
                                   "<out>/<cell-id>/; rerunning retries only failed or missing cells.")
    w.add_argument("--manifest", required=True, action="append",
                   help="corpus manifest (.yaml) or 'demo'; repeat it for several speakers "
                        "(one cell per speaker × grid × seed)")
    w.add_argument("--out", required=True, help="sweep directory (a bare name goes under runs/)")
    w.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a swept notebook parameter and its values (repeatable)")
    w.add_argument("--seeds", default="0", help="seeds, e.g. 0-9 or 0,3,7 (default 0)")
    w.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="a parameter fixed for every cell (repeatable)")
    w.add_argument("--smoke", action="store_true", help="small sizes for a quick check")
    g = w.add_mutually_exclusive_group()
    g.add_argument("--scheduler", help="address of an existing Dask scheduler (tcp://host:8786)")
    g.add_argument("--workers", type=int, help="LocalCluster workers (default: one per core)")
    w.add_argument("--threads-per-cell", type=int, default=1,
                   help="threads each cell's HMMs may use (default 1)")
    w.add_argument("--skip", action="append", default=[], metavar="NOTEBOOK",
                   help="leave a notebook out of each cell (only 00_corpus or 04_synthesis)")
    w.add_argument("--no-progress", action="store_true", help="no progress bar")
    w.add_argument("--no-figures", action="store_true",
                   help="no figures: the cells leave out their notebooks' figure cells (the "
                        "same numbers) and the sweep draws none of its curves")
    w.set_defaults(handler=_sweep)


def _manifest_parser(sub) -> None:
    """``manifest init DIR --out FILE``: a corpus manifest from a dataset folder."""
    m = sub.add_parser("manifest", help="write a corpus manifest from a dataset folder")
    m.set_defaults(handler=_manifest)
    msub = m.add_subparsers(dest="manifest_command", required=True)
    i = msub.add_parser("init", help="pair speech and pose files by stem, checksum them, write the "
                                     "manifest", description="Walks DIR recursively; see "
                                     "analysis.corpus.discover for the layouts and the rules.")
    i.add_argument("dir", metavar="DIR", help="dataset folder (BEAT2, StyleTalk, OpenFace, BVH, ...)")
    i.add_argument("--out", required=True, metavar="FILE", help="manifest file to write (.yaml)")
    i.add_argument("--format", default="auto",
                   choices=("auto", "csv", "openface", "bvh", "smplx-npz", "deep3dface-mat"),
                   help="pose format (default auto: detected per file)")
    i.add_argument("--test", metavar="ID[,ID...]", help="test recording id(s), comma-separated (default: the last paired)")
    i.add_argument("--license", metavar="TEXT", help="the data's licence (default: unknown, with a comment)")
    i.add_argument("--name", metavar="NAME", help="corpus name (default: DIR's folder name)")
    i.add_argument("--force", action="store_true", help="replace an existing --out")


def _manifest(args) -> int:
    from analysis.corpus.discover import init_manifest

    out, found = init_manifest(args.dir, args.out, format=args.format, test=args.test,
                               license=args.license, name=args.name, force=args.force)
    counts = {s: len(found.split(s)) for s in ("train", "test", "synth")}
    print(f"manifest written to {out}: {counts['train']} train, {counts['test']} test, "
          f"{counts['synth']} synth recording(s) ({', '.join(sorted(found.layouts))})")
    how = "as --test asked" if found.test_chosen else "the last paired one; choose with --test"
    print(f"test recording(s): {', '.join(found.test_ids)} ({how})")
    if found.not_pose:
        print("not pose files, left out: " + "; ".join(
            f"{p.relative_to(found.root)} ({why})" for p, why in found.not_pose.items()))
    if found.ignored:
        kinds = sorted({p.suffix.lower() or p.name for p in found.ignored})
        print(f"ignored {len(found.ignored)} other file(s) ({', '.join(kinds)})")
    if not args.license:
        print("license: unknown (no --license given): write the data's licence in the manifest")
    return 0


def _sweep(args) -> int:
    from analysis.workflow.pipeline import NOTEBOOKS, parse_overrides
    from analysis.workflow.sweep import run_sweep

    bad = sorted(set(args.skip) - {"00_corpus", "04_synthesis"})
    if bad:
        raise ParameterError(f"--skip {bad[0]}: only 00_corpus and 04_synthesis can be left out "
                             "(the others make what metrics.json needs)")
    if args.threads_per_cell < 1:
        raise ParameterError(f"--threads-per-cell {args.threads_per_cell}: give at least 1")
    if args.workers is not None and args.workers < 1:
        raise ParameterError(f"--workers {args.workers}: give at least 1")
    manifests = args.manifest[0] if len(args.manifest) == 1 else args.manifest
    cells = run_sweep(manifests, args.out, args.grid, args.seeds, smoke=args.smoke,
                      overrides=parse_overrides(args.overrides), scheduler=args.scheduler,
                      workers=args.workers, threads_per_cell=args.threads_per_cell,
                      notebooks=tuple(nb for nb in NOTEBOOKS if nb not in args.skip),
                      progress_bar=not args.no_progress, figures=not args.no_figures)
    root = cells[0].path.parent
    counts = {s: sum(c.status == s for c in cells) for s in ("done", "skipped", "failed")}
    print(f"sweep {root}: {len(cells)} cells, {counts['done']} run, {counts['skipped']} already "
          f"done, {counts['failed']} failed (table: {root / 'sweep.md'}, rows: {root / 'sweep.csv'})")
    return 1 if counts["failed"] else 0


def _run(args) -> int:
    from analysis.workflow.pipeline import parse_overrides, run_pipeline

    overrides = parse_overrides(args.overrides)
    out = run_pipeline(args.manifest, args.out, seed=args.seed, smoke=args.smoke,
                       overrides=overrides, force=args.force,
                       archive_existing=args.archive_existing, progress_bar=not args.no_progress,
                       gesture_source=args.gesture_source, figures=not args.no_figures)
    print(f"run written to {out} (metrics: {out / 'metrics.json'}, table: {out / 'table1.md'})")
    return 0


def _synthesize(args) -> int:
    import time

    from analysis.evaluation.synthesize import synthesize_system
    from analysis.models.bundle import ModelBundle

    audio, models_dir = Path(args.audio), Path(args.models)
    if not audio.is_file():
        raise ParameterError(f"--audio {audio} does not exist: give the path of a speech wav")
    if not models_dir.is_dir():
        raise ParameterError(f"--models {models_dir} does not exist: give the models/ folder "
                             "of a finished run (e.g. runs/demo/models)")
    outs = [Path(args.out)] + [Path(o) for o in (args.bvh, args.mp4) if o]
    for o in outs:
        if o.exists() and not args.force:
            raise ParameterError(f"{o} exists: choose another path or pass --force to overwrite it")
    steps = ["features", "labels", "motion"] + (["render"] if args.mp4 else [])
    what = {"features": f"prosody features of {audio} (§4 i)",
            "labels": f"gesture labels ({args.system}, §4 ii–iii)",
            "motion": f"head motion ({args.method}, §4 iv–v)",
            "render": f"3-D head video {args.mp4}"}
    clock = {"t": time.monotonic()}

    def progress(step: str) -> None:
        if args.no_progress:
            return
        now = time.monotonic()
        k = steps.index(step)
        done = f" (previous step {now - clock['t']:.1f} s)" if k else ""
        clock["t"] = now
        print(f"[{k + 1}/{len(steps)}] {what[step]}{done}", flush=True)

    models = ModelBundle.load(models_dir)
    motion = synthesize_system(audio, models, args.system, rng=args.seed, method=args.method,
                               progress=progress)
    motion.to_csv(args.out, overwrite=args.force)
    if args.bvh:
        motion.to_bvh(args.bvh, overwrite=args.force)
    if args.mp4:
        from analysis.render import to_video

        progress("render")
        # the motion was made from this speech: its length differs from the audio's only by the
        # prosody analysis' frame rounding, so a shorter/longer end is held/padded
        to_video(motion.angles, args.mp4, audio=audio, fps=motion.fps, overwrite=args.force,
                 pad="hold")
    print(f"{motion.angles.shape[0]} frames at {motion.fps:g} fps written to "
          + " and ".join(str(o) for o in outs))
    return 0


def _abtest(args) -> int:
    if args.abtest_command == "analyse":
        from analysis.abtest.table2 import write_table2
        md, js = write_table2(args.key, args.responses, args.out, seed=args.seed,
                              n_boot=args.n_boot)
        print(f"Table 2 written to {md}, {js} and {md.with_name(md.stem + '_scores.png')}")
        n = len(json.loads(Path(js).read_text())["subjects"])
        if n < 15:
            print(f"{n} subject(s), the paper had 15: its verdicts are not yet powered")
        return 0
    from analysis.abtest.build import build_abtest, parse_size
    from analysis.core.layout import ABTestLayout
    out = build_abtest(args.run, args.subjects, out=args.out, seed=args.seed,
                       segments=args.segments, n_segments=args.n_segments,
                       segment_s=args.segment_s, n_drawn=args.n_drawn, n_startup=args.n_startup,
                       n_identical=args.n_identical,
                       size=None if args.size is None else parse_size(args.size), progress=True)
    layout = ABTestLayout(out)
    print(f"A-B test written to {out}: give the subjects {layout.page_dir}/ only (open "
          f"{layout.page}#s01 in a browser); keep {layout.key_dir}/ away from them")
    return 0


def main(argv: list[str] | None = None) -> int:
    show_warnings_plainly()
    # a batch process: glibc keeps the arrays it frees for the next ones, in this process and in
    # those it starts (analysis.core.memory: fresh memory is dear on some virtual machines)
    keep_freed_memory()
    args = _parser().parse_args(argv)
    try:
        if hasattr(args, "handler"):
            return args.handler(args)
        handlers = {"run": _run, "synthesize": _synthesize, "render": _render}
        return handlers[args.command](args)
    except AnalysisError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
