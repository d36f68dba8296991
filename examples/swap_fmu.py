"""Your own FMU in a shipped system: replace a component, keep the wiring, run it.

The stand-in for "your FMU" is our dead-zone actuator compiled from plain C (fmus/native/,
no Python inside), built here into a folder of its own; pass --fmu to use yours (an FMI 2.0
co-simulation FMU with the actuator's inputs and outputs: tau_c0..2, tau_f0..2 -> tau0..2).

    python examples/swap_fmu.py --stop-time 1
    python examples/swap_fmu.py --fmu my/DeadZoneActuator.fmu
"""
import argparse
import tempfile
from pathlib import Path

import numpy as np

import orchestrator

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--fmu", help="your actuator FMU (default: the native C one, built now)")
parser.add_argument("--stop-time", type=float, default=2.0, help="s")
parser.add_argument("--build-dir", default="build")
parser.add_argument("--no-build", action="store_true", help="use the FMUs in --build-dir as they are")
args = parser.parse_args()

shipped = orchestrator.load_system("practical_wAFA", build_dir=args.build_dir, build=not args.no_build)
with tempfile.TemporaryDirectory() as tmp:      # the stand-in's build folder, removed at the end
    fmu = args.fmu
    if fmu is None:
        from fmus.native_build import build_model
        fmu = build_model("DeadZoneActuator", shipped.components["actuator"], Path(tmp))
    print(f"actuator: {fmu}")

    mine = shipped.replace("actuator", fmu)        # checked: every connection's variable and unit
    ours = orchestrator.simulate(shipped, stop_time=args.stop_time, build=False)
    theirs = orchestrator.simulate(mine, stop_time=args.stop_time, build=False)

for name in ("actuator.tau1", "plant.q1"):
    diff = np.max(np.abs(theirs[name] - ours[name]))
    print(f"{name}: max |yours - ours| = {diff:.3g} (range {np.ptp(ours[name]):.3g})")
