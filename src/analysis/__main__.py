"""Command line: ``python -m analysis run ...`` and ``python -m analysis synthesize ...``.

Examples
--------
Run the whole analysis on the demo speaker (smoke size) into runs/try1::

    python -m analysis run --manifest demo --out runs/try1 --smoke

Sweep a grid of parameters × seeds on Dask, one ordinary run per cell (see :mod:`analysis.sweep`)::

    python -m analysis sweep --manifest demo --out runs/lc --grid train_minutes=0.5,1,2 \\
        --seeds 0-4 --smoke

Animate new speech with the models of that run::

    python -m analysis synthesize --models runs/try1/models --audio new.wav --out motion.csv \\
        --bvh motion.bvh --seed 3
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import AnalysisError, ParameterError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m analysis",
                                description="Prosody-driven head-gesture animation (Sargin et al. 2007)")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="execute notebooks 00→05 into a run directory")
    r.add_argument("--manifest", required=True, help="corpus manifest (.yaml) or 'demo'")
    r.add_argument("--out", required=True, help="run directory (a bare name goes under runs/)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--smoke", action="store_true", help="small sizes for a quick check")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a notebook parameter (repeatable)")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--force", action="store_true", help="write into an existing run directory")
    g.add_argument("--archive-existing", action="store_true",
                   help="rename an existing run directory to <out>.<timestamp> first")
    r.add_argument("--no-progress", action="store_true")
    s = sub.add_parser("synthesize", help="head motion for new speech from trained models")
    s.add_argument("--models", required=True, help="the models/ folder of a finished run")
    s.add_argument("--audio", required=True, help="speech wav")
    s.add_argument("--out", required=True, help="output pose csv (time,pitch,yaw,roll)")
    s.add_argument("--bvh", help="also write a single-joint BVH here")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--method", choices=("sample", "mlpg"), default="sample")
    s.add_argument("--system", choices=("joint_hmm", "iohmm", "random_labels"), default="joint_hmm")
    s.add_argument("--force", action="store_true", help="overwrite existing output files")
    _sweep_parser(sub)
    return p


def _sweep_parser(sub) -> None:
    w = sub.add_parser("sweep", help="a grid of parameters × seeds on Dask, one run per cell",
                       description="Every cell of the grid × seeds is one `run` into "
                                   "<out>/<cell-id>/; rerunning retries only failed or missing cells.")
    w.add_argument("--manifest", required=True, help="corpus manifest (.yaml) or 'demo'")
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
    w.add_argument("--no-progress", action="store_true")
    w.set_defaults(handler=_sweep)


def _sweep(args) -> int:
    from .pipeline import NOTEBOOKS, parse_overrides
    from .sweep import run_sweep

    bad = sorted(set(args.skip) - {"00_corpus", "04_synthesis"})
    if bad:
        raise ParameterError(f"--skip {bad[0]}: only 00_corpus and 04_synthesis can be left out "
                             "(the others make what metrics.json needs)")
    if args.threads_per_cell < 1:
        raise ParameterError(f"--threads-per-cell {args.threads_per_cell}: give at least 1")
    if args.workers is not None and args.workers < 1:
        raise ParameterError(f"--workers {args.workers}: give at least 1")
    cells = run_sweep(args.manifest, args.out, args.grid, args.seeds, smoke=args.smoke,
                      overrides=parse_overrides(args.overrides), scheduler=args.scheduler,
                      workers=args.workers, threads_per_cell=args.threads_per_cell,
                      notebooks=tuple(nb for nb in NOTEBOOKS if nb not in args.skip),
                      progress_bar=not args.no_progress)
    root = cells[0].path.parent
    counts = {s: sum(c.status == s for c in cells) for s in ("done", "skipped", "failed")}
    print(f"sweep {root}: {len(cells)} cells, {counts['done']} run, {counts['skipped']} already "
          f"done, {counts['failed']} failed (table: {root / 'sweep.md'}, rows: {root / 'sweep.csv'})")
    return 1 if counts["failed"] else 0


def _run(args) -> int:
    from .pipeline import parse_overrides, run_pipeline

    overrides = parse_overrides(args.overrides)
    out = run_pipeline(args.manifest, args.out, seed=args.seed, smoke=args.smoke,
                       overrides=overrides, force=args.force,
                       archive_existing=args.archive_existing, progress_bar=not args.no_progress)
    print(f"run written to {out} (metrics: {out / 'metrics.json'}, table: {out / 'table1.md'})")
    return 0


def _synthesize(args) -> int:
    from .stages import ModelBundle
    from .synthesis.generate import synthesize

    outs = [Path(args.out)] + ([Path(args.bvh)] if args.bvh else [])
    for o in outs:
        if o.exists() and not args.force:
            raise ParameterError(f"{o} exists: choose another path or pass --force to overwrite it")
    models = ModelBundle.load(args.models)
    audio = Path(args.audio)
    motion = synthesize(audio, models, rng=args.seed, method=args.method, system=args.system)
    motion.to_csv(args.out, overwrite=args.force)
    if args.bvh:
        motion.to_bvh(args.bvh, overwrite=args.force)
    print(f"{motion.angles.shape[0]} frames at {motion.fps:g} fps written to "
          + " and ".join(str(o) for o in outs))
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if hasattr(args, "handler"):
            return args.handler(args)
        return _run(args) if args.command == "run" else _synthesize(args)
    except AnalysisError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
