"""Stepping a system and changing something mid-run.

The Reference's set-point q_desired is a *fixed* parameter (FMI 2.0: settable only before
initialization ends), so a running system cannot change it; the script shows the error. What it
can change between intervals is an input that no connection drives: here the slow controller's
desired joint-1 angle, freed from the Reference by `disconnect`, is moved by 0.1 rad at t1.
A saved state then replays the second interval without the change.

    python examples/step_and_change.py --stop-time 2
"""
import argparse

import orchestrator

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--stop-time", type=float, default=4.0, help="s")
parser.add_argument("--build-dir", default="build")
parser.add_argument("--no-build", action="store_true", help="use the FMUs in --build-dir as they are")
args = parser.parse_args()
T = args.stop_time
t1 = round(T / 2, 3)               # a communication point (1 ms steps)

spec = orchestrator.load_system("practical_wAFA", build_dir=args.build_dir, build=not args.no_build)
spec = spec.disconnect("slow_controller.qd1")          # the script drives this input now

with orchestrator.open_system(spec, stop_time=T, build=False) as system:
    qd1 = system["reference.qd1"]                      # the Reference's set-point, rad
    system.set("slow_controller.qd1", qd1)             # the same value: the loop as shipped
    system.advance_to(t1)
    print(f"t = {system.time:g} s: q1 = {system['plant.q1']:.4f} rad (set-point {qd1:.4f})")

    try:
        system.set("reference.q_desired1", qd1 + 0.1)
    except orchestrator.ConfigurationError as exc:
        print(f"refused: {exc}")

    saved = system.save_state()
    system.set("slow_controller.qd1", qd1 + 0.1)       # the new set-point, from t1 on
    system.advance_to(T)
    moved = system["plant.q1"]
    print(f"t = {system.time:g} s: q1 = {moved:.4f} rad after the set-point moved to {qd1 + 0.1:.4f}")
    results = system.results()

    system.restore_state(saved)                        # back to t1, the old set-point
    system.advance_to(T)
    print(f"t = {system.time:g} s: q1 = {system['plant.q1']:.4f} rad without the change (replayed from t1)")

print(f"the changed run recorded {len(results.time)} points of {len(results.names)} outputs")
