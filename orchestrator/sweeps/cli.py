"""`spacerobot sweep SPEC` (orchestrator/cli.py registers it): run a sweep spec's points on Dask
and print what was done (docs/sweeps.md)."""
from __future__ import annotations

import sys
from pathlib import Path

from .spec import SweepSpecError, shipped_studies, spec_path

__all__ = ["register", "cmd_sweep"]


def cmd_sweep(args) -> None:
    """The command: check the options and the spec, run it, one line of counts (exit 130 on
    Ctrl-C, one error line for an unusable cluster)."""
    # Imported when the command runs, not with the parser: `spacerobot` imports this module on
    # every command, and these load the models, pandas, Dask and matplotlib (2-3 s).
    from .engine import SweepEngineError
    from .parse import load_spec
    from .run import SweepInterrupted, run_sweep
    from .summary import duration
    if args.workers is not None and args.scheduler:
        raise SweepSpecError("--workers sizes the local cluster; with --scheduler the cluster has its own workers")
    if args.workers is not None and args.workers < 1:
        raise SweepSpecError(f"--workers {args.workers}: must be >= 1")
    path = spec_path(args.spec, args.quick)
    spec = load_spec(path)
    out = Path(args.out) if args.out else Path("out") / "sweep" / path.stem
    try:
        outcome = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler,
                            build_dir=Path(args.build_dir), build_fmus=not args.no_build, progress=not args.quiet)
    except SweepInterrupted as exc:
        print(str(exc), file=sys.stderr)
        raise SystemExit(130)
    except SweepEngineError as exc:
        raise SystemExit(f"error: {exc}")
    ok = int((outcome.table["status"] == "ok").sum())
    print(f"{outcome.total} points: {ok} ok, {outcome.failed} failed ({outcome.computed} computed, "
          f"{outcome.reused} reused) in {duration(outcome.wall_s)}; wrote {out / 'results.parquet'}, "
          f"results.csv, summary.md and {len(outcome.figures)} figures")


def register(subparsers) -> None:
    """Add `spacerobot sweep` to the command's subparsers."""
    p = subparsers.add_parser(
        "sweep", help="parameter sweep / Monte Carlo study on Dask (docs/sweeps.md)",
        description="Run every point of a sweep spec (TOML, docs/sweeps.md) on a Dask cluster: a local one by "
                    "default, or a running one (--scheduler). Finished points are cached in OUT/points and "
                    "reused by the same command; Ctrl-C keeps them.")
    p.add_argument("spec", help="the spec file, or a shipped study (orchestrator/studies/): "
                                + ", ".join(shipped_studies()))
    p.add_argument("--quick", action="store_true", help="the spec's _quick variant (a minute or two)")
    p.add_argument("--out", help="output folder (default out/sweep/<spec name>)")
    p.add_argument("--workers", type=int, help="local cluster: worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--no-build", action="store_true", help="co-simulation: use the SSPs already in --build-dir")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=cmd_sweep)
