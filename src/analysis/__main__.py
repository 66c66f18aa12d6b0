"""Command line: ``python -m analysis run ...`` and ``python -m analysis synthesize ...``.

Examples
--------
Run the whole analysis on the demo speaker (smoke size) into runs/try1::

    python -m analysis run --manifest demo --out runs/try1 --smoke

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
    r.add_argument("--gesture-source", choices=("csv", "video"), default="csv",
                   help="demo speaker: head angles from the pose csv (default) or tracked from "
                        "its rendered stereo video")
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
    return p


def _run(args) -> int:
    from .pipeline import parse_overrides, run_pipeline

    overrides = parse_overrides(args.overrides)
    out = run_pipeline(args.manifest, args.out, seed=args.seed, smoke=args.smoke,
                       overrides=overrides, force=args.force,
                       archive_existing=args.archive_existing, progress_bar=not args.no_progress,
                       gesture_source=args.gesture_source)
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
        return _run(args) if args.command == "run" else _synthesize(args)
    except AnalysisError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
