"""`spacerobot`: build the FMUs, run scenarios, compare the paper's two controllers, find
stable steps, report.

    spacerobot build                      FMUs -> build/fmus, SSPs -> build/ssp (always anew)
    spacerobot plant                      the plant FMU alone, open loop, CSV + plot
    spacerobot run SCENARIO [options]     one co-simulation (shipped scenario or an .ssp file)
    spacerobot compare [--family paper]   DSC-wAFA and DSC-woAFA, figures and report
    spacerobot stable-step SCENARIO       largest stable communication step (GS and Jacobi)
    spacerobot ssd                        regenerate orchestrator/ssd/*.ssd (developers)
"""
from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .master import ALGORITHMS, CoSimulation, CoSimulationError, Results

REPO = Path(__file__).resolve().parent.parent
BUILD = Path("build")


def _build(build_dir: Path, quiet=False):
    from fmus.build import build_all
    from . import scenarios
    fmu_dir = build_dir / "fmus"
    build_all(out_dir=fmu_dir, quiet=quiet)
    # The shipped SSDs must match the FMUs just built (same variables and units).
    for sc in scenarios.SCENARIOS.values():
        shipped = (scenarios.SSD_DIR / f"{sc.name}.ssd").read_text()
        if shipped != scenarios.ssd_text(sc, fmu_dir):
            raise SystemExit(f"orchestrator/ssd/{sc.name}.ssd is stale: run `spacerobot ssd` and commit it")
    ssps = scenarios.build_ssps(fmu_dir, build_dir / "ssp")
    if not quiet:
        for p in ssps.values():
            print(f"packed {p}")
    return fmu_dir, build_dir / "ssp"


def versions() -> dict:
    import fmpy
    import scipy
    out = {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
           "fmpy": fmpy.__version__}
    try:
        from importlib.metadata import version
        out["pythonfmu"] = version("pythonfmu")
    except Exception:
        pass
    try:
        out["git"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True,
                                    text=True, timeout=5).stdout.strip()
    except Exception:
        pass
    return out


def run_scenario(name: str, step=None, stop_time=None, overrides=(), algorithm="gauss-seidel", out_dir=None,
                 decimation=None, record=None, build_dir=BUILD, progress=True, check_stability=True,
                 tag=None) -> Results:
    from . import scenarios
    spec = scenarios.load(name, build_dir / "ssp").override(list(overrides))
    sc = scenarios.SCENARIOS.get(Path(name).stem)
    step = step if step is not None else (sc.step if sc else 1e-3)
    stop_time = stop_time if stop_time is not None else spec.stop_time
    if decimation is None:
        decimation = max(1, int(round(1e-3 / step)))       # record every ~1 ms by default
    if check_stability and sc is not None:
        _warn_if_unstable(sc.name, step, algorithm, overrides)
    sim = CoSimulation(spec, step, stop_time, algorithm=algorithm, record=record, decimation=decimation,
                       progress=progress)
    t0 = time.perf_counter()
    error = None
    try:
        results = sim.run()
    except CoSimulationError as exc:
        error, results = exc, exc.results
    wall = time.perf_counter() - t0
    meta = {"system": spec.name, "scenario": name, "step": step, "stop_time": stop_time, "algorithm": algorithm,
            "decimation": decimation, "parameters": spec.parameters, "overrides": list(overrides),
            "components": {k: str(v) for k, v in spec.components.items()}, "versions": versions(),
            "wall_time_s": wall, "timing": sim.timing, "order": getattr(sim, "order", None),
            "error": str(error) if error else None}
    if results is not None:
        results.metadata = meta
        if out_dir is not None:
            out_dir = Path(out_dir)
            out_dir.mkdir(parents=True, exist_ok=True)
            stem = tag or Path(name).stem
            results.to_csv(out_dir / f"{stem}.csv")
            (out_dir / f"{stem}.json").write_text(json.dumps(meta, indent=2, default=str))
            print(f"wrote {out_dir / (stem + '.csv')} ({len(results.time)} rows) and {stem}.json")
    if error is not None:
        raise error
    return results


def _warn_if_unstable(name, step, algorithm, overrides):
    """Warn when the linearized sampled loop (orchestrator/stability.py) is unstable at `step`;
    one spectral-radius evaluation, plus the bisection for the limit only when it is."""
    try:
        from .stability import spectral_radius, stable_step
        rho = spectral_radius(name, step, algorithm, overrides=list(overrides) or None)
        if rho < 1.0:
            return
        limit = stable_step(name, algorithm, overrides=list(overrides) or None)["step"]
    except Exception as exc:  # the analysis is advice; never block a run on it
        print(f"note: stable-step analysis unavailable ({type(exc).__name__}: {exc})", file=sys.stderr)
        return
    print(f"WARNING: step {step:g} s exceeds the largest stable step {limit:.3g} s of {name} "
          f"({algorithm}; spectral radius {rho:.4g} at {step:g} s): the sampled loop is expected to "
          f"diverge. See `spacerobot stable-step {name}`.", file=sys.stderr)


def cmd_build(args):
    _build(Path(args.build_dir))


def cmd_plant(args):
    """The plant FMU alone, from the paper's initial state, driven open loop by a smooth joint
    torque pulse (1 N m on each joint for 1 s, raised-cosine edges) that excites the modes."""
    import fmpy
    fmu_dir, _ = _build(Path(args.build_dir), quiet=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    h, T = args.step, args.stop_time
    t = np.arange(0.0, T + h / 2, h)
    pulse = np.where(t < 1.0, 0.5 * (1 - np.cos(2 * np.pi * np.minimum(t, 1.0))), 0.0)
    signals = np.zeros(len(t), dtype=[("time", float), ("tau0", float), ("tau1", float), ("tau2", float)])
    signals["time"], signals["tau1"], signals["tau2"] = t, pulse, -pulse
    names = ["q0", "q1", "q2", "xi1_1", "xi1_2", "xi2_1", "xi2_2", "chi", "energy", "angular_momentum"]
    t0 = time.perf_counter()
    r = fmpy.simulate_fmu(str(fmu_dir / "SpaceRobotPlant.fmu"), stop_time=T, step_size=h, input=signals,
                          output=names)
    wall = time.perf_counter() - t0
    res = Results(names, r["time"], np.column_stack([r[n] for n in names]))
    res.to_csv(out / "plant.csv")
    import matplotlib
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


def cmd_run(args):
    out = Path(args.out)
    _build(Path(args.build_dir), quiet=True) if not args.no_build else None
    try:
        run_scenario(args.scenario, step=args.step, stop_time=args.stop_time, overrides=args.set,
                     algorithm=args.algorithm, out_dir=out, decimation=args.decimation,
                     record=args.record or None, build_dir=Path(args.build_dir), progress=not args.quiet)
    except CoSimulationError as exc:
        raise SystemExit(f"error: {exc}")


def cmd_compare(args):
    from . import scenarios
    if not args.no_build:
        _build(Path(args.build_dir), quiet=True)
    out = Path(args.out) / args.family
    results, errors = {}, {}
    for variant in ("wAFA", "woAFA"):
        name = f"{args.family}_{variant}"
        print(f"== {name}", file=sys.stderr)
        try:
            results[variant] = run_scenario(name, step=args.step, stop_time=args.stop_time, overrides=args.set,
                                            algorithm=args.algorithm, out_dir=out, build_dir=Path(args.build_dir),
                                            progress=not args.quiet)
        except CoSimulationError as exc:
            errors[variant] = str(exc)
            if exc.results is not None:
                results[variant] = exc.results
            print(f"error: {exc}", file=sys.stderr)
    try:
        from .report import write_report
    except ImportError:
        print("report module not available; CSVs written", file=sys.stderr)
        return
    meta = {"family": args.family, "errors": errors,
            "runs": {k: v.metadata for k, v in results.items()}}
    path = write_report(results, out, meta)
    print(f"wrote {path}")
    if errors:
        raise SystemExit(1)


def cmd_stable_step(args):
    from . import stability
    argv = [args.scenario] + sum((["--set", s] for s in args.set), [])
    stability.main(argv)


def cmd_ssd(args):
    from fmus.build import build_all
    from . import scenarios
    fmu_dir = Path(args.build_dir) / "fmus"
    build_all(out_dir=fmu_dir, quiet=True)
    for p in scenarios.write_ssds(fmu_dir):
        print(f"wrote {p}")


def main(argv=None):
    parser = argparse.ArgumentParser(prog="spacerobot", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--build-dir", default=str(BUILD), help="where FMUs and SSPs are built (default build/)")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("build", help="build all FMUs and pack the scenario SSPs")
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
        p.add_argument("--quiet", action="store_true", help="no progress indication")

    p = sub.add_parser("run", help="run one scenario (shipped name or .ssp file)")
    p.add_argument("scenario")
    sim_options(p)
    p.add_argument("--decimation", type=int, help="record every k-th step (default: every ~1 ms)")
    p.add_argument("--record", nargs="*", help="variables to record (instance.var; default all outputs)")
    p.add_argument("--out", default="out/run")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("compare", help="DSC-wAFA vs DSC-woAFA: CSVs, figures, report")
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

    args = parser.parse_args(argv)
    from .system import SystemSpecError
    try:
        args.func(args)
    except (SystemSpecError, KeyError, FileNotFoundError, ValueError) as exc:
        # bad input (an unknown scenario, a missing or unreadable .ssp, a malformed --set):
        # one line naming it, no traceback
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        raise SystemExit(f"error: {msg}")


if __name__ == "__main__":
    main()
