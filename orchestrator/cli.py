"""`spacerobot`: build the FMUs, run scenarios, compare the paper's two controllers, find
stable steps, report.

    spacerobot build                      FMUs -> build/fmus, SSPs -> build/ssp (what changed; --force)
    spacerobot plant                      the plant FMU alone, open loop, CSV + plot
    spacerobot run SCENARIO [options]     one co-simulation (shipped scenario or an .ssp file)
    spacerobot compare [--family paper]   DSC-wAFA and DSC-woAFA, figures and report
    spacerobot stable-step SCENARIO       largest stable communication step (GS and Jacobi)
    spacerobot ssd                        regenerate orchestrator/ssd/*.ssd (developers)
"""
from __future__ import annotations

import argparse
import importlib
import json
import signal
import sys
import threading
import time
from pathlib import Path

try:
    import fmpy
    import numpy as np

    from fmus.build import build_all

    from .errors import SystemSpecError
    from .interrupts import deferred_sigint
    from .master import ALGORITHMS, CoSimulationError, Interrupted, check_timing
    from .provenance import REPO
    from .results import Results
    from .runs import BUILD, FMU_KINDS, build, check_output, prepare_output, run_scenario, write_atomic
except KeyboardInterrupt:           # Ctrl-C while the command starts: no traceback (main() does the rest)
    print("error: interrupted (Ctrl-C) while starting: no output folder touched", file=sys.stderr)
    raise SystemExit(130)

# Commands that live in their own modules: each provides `register(subparsers)`.
COMMAND_MODULES = ("sweeps.cli", "validation", "hosts")


def cmd_build(args):
    build(Path(args.build_dir), compile_kernels=not args.no_compile, force=args.force)


def cmd_plant(args):
    """The plant FMU alone, from the paper's initial state, driven open loop by a smooth joint
    torque pulse (1 N m on each joint for 1 s, raised-cosine edges) that excites the modes."""
    check_timing(args.step, args.stop_time)
    fmu_dir, _ = build(Path(args.build_dir), quiet=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    h, T = args.step, args.stop_time
    t = np.arange(0.0, T + h / 2, h)
    pulse = np.where(t < 1.0, 0.5 * (1 - np.cos(2 * np.pi * np.minimum(t, 1.0))), 0.0)
    signals = np.zeros(len(t), dtype=[("time", float), ("tau0", float), ("tau1", float), ("tau2", float)])
    signals["time"], signals["tau1"], signals["tau2"] = t, pulse, -pulse
    names = ["q0", "q1", "q2", "xi1_1", "xi1_2", "xi2_1", "xi2_2", "chi", "energy", "angular_momentum"]
    t0 = time.perf_counter()
    with deferred_sigint():     # fmpy's loop cannot stop early: a Ctrl-C waits for its end, outside the FMU
        r = fmpy.simulate_fmu(str(fmu_dir / "SpaceRobotPlant.fmu"), stop_time=T, step_size=h, input=signals,
                              output=names)
    wall = time.perf_counter() - t0
    res = Results(names, r["time"], np.column_stack([r[n] for n in names]))
    write_atomic(out / "plant.csv", res.to_csv)
    import matplotlib            # here, not at the top: matplotlib costs ~0.5 s at every command's start
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for n in names[:3]:
        axes[0].plot(res.time, res[n], label=n)
    axes[0].set_ylabel("rad")
    for n in names[3:8]:
        axes[1].plot(res.time, res[n], label=n)
    axes[1].set_ylabel("m")
    axes[2].plot(res.time, res["energy"], label="energy (J)")
    axes[2].plot(res.time, res["angular_momentum"], label="angular momentum (kg m^2/s)")
    axes[2].set_xlabel("t (s)")
    for a in axes:
        a.legend(fontsize=8)
        a.grid(alpha=0.3)
    fig.suptitle("SpaceRobotPlant alone: joint torque pulse, paper initial state")
    fig.tight_layout()
    fig.savefig(out / "plant.png", dpi=120)
    print(f"wrote {out / 'plant.csv'} and {out / 'plant.png'} ({len(t) - 1} steps of {h} s, wall {wall:.1f} s)")


_PREPARED: list = []     # output folders this command has prepared (earlier results removed)


def _finished_runs(folder: Path) -> list:
    """The runs of this command whose results in `folder` are complete (their JSON says so;
    prepare_output removed any earlier run's, so these are this command's)."""
    done = []
    for p in sorted(Path(folder).glob("*.json")):
        try:
            if json.loads(p.read_text()).get("status") == "complete":
                done.append(p.stem)
        except (OSError, ValueError, AttributeError):
            pass
    return done


def _interrupted(exc) -> SystemExit:
    """Ctrl-C: one line on stderr, exit status 130 (128 + SIGINT), as shells report it."""
    if isinstance(exc, Interrupted):
        text = str(exc)
    elif _PREPARED:
        text = (f"interrupted (Ctrl-C) outside a run's loop (build, analysis or report); earlier results "
                f"in {_PREPARED[-1]} were removed first")
        done = _finished_runs(_PREPARED[-1])
        if done:        # a Ctrl-C just after a run wrote its results: they are whole, say so
            text += f"; finished and complete: {', '.join(done)}"
    else:
        text = "interrupted (Ctrl-C) while starting: no output folder touched"
    print(f"error: {text}", file=sys.stderr)
    return SystemExit(130)


def cmd_run(args):
    check_timing(args.step, args.stop_time)
    # the output folder checked and this scenario's earlier results removed before the build:
    # an interrupted or failed run never leaves an earlier run's files looking like its own
    out = prepare_output(Path(args.out), [Path(args.scenario).stem])
    _PREPARED.append(out)
    if not args.no_build:
        build(Path(args.build_dir), quiet=True)
    try:
        run_scenario(args.scenario, step=args.step, stop_time=args.stop_time, overrides=args.set,
                     algorithm=args.algorithm, out_dir=out, decimation=args.decimation,
                     record=args.record or None, build_dir=Path(args.build_dir), progress=not args.quiet,
                     fmus=args.fmus)
    except Interrupted as exc:
        raise _interrupted(exc)
    except CoSimulationError as exc:
        raise SystemExit(f"error: {exc}")


def cmd_compare(args):
    check_timing(args.step, args.stop_time)
    from .report import ALL_VARIANTS    # wAFA, woAFA and wAFA_robust (the robust term: ours, not the paper's)
    variants = ALL_VARIANTS
    out = prepare_output(Path(args.out) / args.family, [f"{args.family}_{v}" for v in variants])
    _PREPARED.append(out)
    for name in ("report.md", "metrics.json"):     # an earlier comparison's report: not this one's
        (out / name).unlink(missing_ok=True)
    if not args.no_build:
        build(Path(args.build_dir), quiet=True)
    results, errors = {}, {}
    for variant in variants:
        name = f"{args.family}_{variant}"
        print(f"== {name}", file=sys.stderr)
        try:
            results[variant] = run_scenario(name, step=args.step, stop_time=args.stop_time, overrides=args.set,
                                            algorithm=args.algorithm, out_dir=out, build_dir=Path(args.build_dir),
                                            progress=not args.quiet, fmus=args.fmus)
        except Interrupted as exc:       # the runs' files are written (marked); no report
            raise _interrupted(exc)
        except CoSimulationError as exc:
            errors[variant] = str(exc)
            if exc.results is not None:
                results[variant] = exc.results
            print(f"error: {exc}", file=sys.stderr)
    from .report import write_report       # matplotlib (orchestrator/plots.py): not at CLI start
    meta = {"family": args.family, "errors": errors,
            "runs": {k: v.metadata for k, v in results.items()}}
    path = write_report(results, out, meta)
    print(f"wrote {path}")
    if errors:
        raise SystemExit(1)


def cmd_stable_step(args):
    from . import stability      # plant/ and scipy (~1 s): not at CLI start
    argv = [args.scenario] + sum((["--set", s] for s in args.set), [])
    stability.main(argv)


def cmd_ssd(args):
    from . import scenarios      # plant/ and scipy (~1 s): not at CLI start
    fmu_dir = Path(args.build_dir) / "fmus"
    build_all(out_dir=fmu_dir, quiet=True)
    for p in scenarios.write_ssds(fmu_dir):
        print(f"wrote {p}")
    from .loop import parameters_markdown      # (the same)
    doc = REPO / "docs" / "parameters.md"
    doc.write_text(parameters_markdown())
    print(f"wrote {doc}")


def _check_locations(args):
    """Before any work: --build-dir must be a folder or a path one can be created at (not a file
    or under one); a command's --out must be able to take files (runs.check_output)."""
    check_output(args.build_dir, what="--build-dir", writable=False)
    if getattr(args, "out", None) is not None:
        check_output(args.out)


def main(argv=None):
    """The command line; Ctrl-C anywhere outside a run's loop (start-up, build, stability
    analysis, report) is one line and exit status 130 too, never a traceback. Run as the
    command (argv None, main thread), SIGINT is ignored once the work is over: a Ctrl-C while
    the interpreter exits would otherwise kill it (status -2) after complete results."""
    command = argv is None and threading.current_thread() is threading.main_thread()
    _PREPARED.clear()
    try:
        _main(argv)
    except KeyboardInterrupt as exc:
        if command:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        raise _interrupted(exc)
    finally:
        if command:
            signal.signal(signal.SIGINT, signal.SIG_IGN)


def _parse(parser, argv):
    """The parsed command line; after `ecos` every word goes to the ecos tool unchanged, options
    first (`spacerobot ecos --help`): argparse's REMAINDER would read a leading option as ours."""
    i = 0
    while i < len(argv) and argv[i].startswith("--build-dir"):
        i += 1 if "=" in argv[i] else 2
    if i < len(argv) and argv[i] == "ecos":
        args = parser.parse_args(argv[:i + 1])
        args.ecos_args = argv[i + 1:]
        return args
    return parser.parse_args(argv)


def _main(argv=None):
    parser = argparse.ArgumentParser(prog="spacerobot", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--build-dir", default=str(BUILD), help="where FMUs and SSPs are built (default build/)")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("build", help="build all FMUs and pack the scenario SSPs")
    p.add_argument("--no-compile", action="store_true", help="numpy path only (no compiled kernels)")
    p.add_argument("--force", action="store_true", help="rebuild even what is up to date")
    p.set_defaults(func=cmd_build)

    p = sub.add_parser("plant", help="simulate the plant FMU alone (open-loop torque pulse)")
    p.add_argument("--step", type=float, default=1e-3)
    p.add_argument("--stop-time", type=float, default=5.0)
    p.add_argument("--out", default="out/plant")
    p.set_defaults(func=cmd_plant)

    def sim_options(p):
        p.add_argument("--step", type=float, help="communication step in s (default: the scenario's)")
        p.add_argument("--stop-time", type=float, help="stop time in s (default 20)")
        p.add_argument("--set", action="append", default=[], metavar="INSTANCE.VAR=VALUE",
                       help="override a parameter, e.g. --set actuator.b_r1=3 (repeatable)")
        p.add_argument("--algorithm", choices=ALGORITHMS, default="gauss-seidel")
        p.add_argument("--no-build", action="store_true", help="use the FMUs/SSPs already in --build-dir")
        p.add_argument("--fmus", choices=FMU_KINDS, default="pythonfmu",
                       help="the pythonfmu FMUs (default) or the native C ones, FMI 2.0 (build/ssp/native) "
                            "or FMI 3.0 (build/ssp/fmi3)")
        p.add_argument("--quiet", action="store_true", help="no progress indication")

    p = sub.add_parser("run", help="run one scenario (shipped name or .ssp file)")
    p.add_argument("scenario")
    sim_options(p)
    p.add_argument("--decimation", type=int, help="record every k-th step (default: every ~1 ms)")
    p.add_argument("--record", nargs="*", help="variables to record (instance.var; default all outputs)")
    p.add_argument("--out", default="out/run")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("compare", help="DSC-wAFA vs DSC-woAFA (and DSC-wAFA with the robust term, not the "
                                       "paper's): CSVs, figures, report")
    p.add_argument("--family", choices=("paper", "practical"), default="paper")
    sim_options(p)
    p.add_argument("--out", default="out")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("stable-step", help="largest stable communication step (linearized sampled loop)")
    p.add_argument("scenario")
    p.add_argument("--set", action="append", default=[], metavar="INSTANCE.VAR=VALUE")
    p.set_defaults(func=cmd_stable_step)

    p = sub.add_parser("ssd", help="regenerate the shipped SSD files from the FMUs (developers)")
    p.set_defaults(func=cmd_ssd)

    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"orchestrator.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"orchestrator.{name}":
                raise
            continue
        module.register(sub)

    args = _parse(parser, sys.argv[1:] if argv is None else list(argv))
    try:
        _check_locations(args)
        args.func(args)
    except (SystemSpecError, KeyError, OSError, ValueError) as exc:
        # bad input (an unknown scenario, a missing or unreadable .ssp, a malformed --set, an
        # unusable output folder, a failed write): one line naming it, no traceback
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        raise SystemExit(f"error: {msg}")


if __name__ == "__main__":
    main()
