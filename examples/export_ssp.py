"""A modified system for another tool: read a shipped SSP, change parameters and the stop
time, write it as a new .ssp with its FMUs, and run that file in libcosim (libcosimpy) beside
our master's Jacobi algorithm, which is what libcosim's fixed-step algorithm does.

    python examples/export_ssp.py --stop-time 0.5
"""
import argparse

import numpy as np

import orchestrator

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--stop-time", type=float, default=1.0, help="s")
parser.add_argument("--build-dir", default="build")
parser.add_argument("--no-build", action="store_true", help="use the FMUs in --build-dir as they are")
parser.add_argument("--out", default="practical_wAFA_wide_deadzone.ssp")
args = parser.parse_args()
STEP = 1e-3              # SSP 1.0 carries no communication step: the host is given it

spec = orchestrator.load_system("practical_wAFA", set={"actuator.b_r1": 8.0, "actuator.b_l1": -8.0},
                                build_dir=args.build_dir, build=not args.no_build)
spec = spec.with_settings(stop_time=args.stop_time, description="practical_wAFA, joint-1 dead zone +-8 N m")
path = orchestrator.write_ssp(spec, args.out)
print(f"wrote {path}: {len(spec.components)} FMUs, stop time {spec.stop_time:g} s")

back = orchestrator.read_ssp(path)                # what another tool finds in it
assert back.parameters == spec.parameters and back.stop_time == spec.stop_time

ours = orchestrator.simulate(path, step=STEP, algorithm="jacobi", record=["plant.q1", "actuator.tau1"])

try:
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
except ImportError:
    raise SystemExit("libcosimpy is not installed (pip install -e '.[external]'): the .ssp is written")

log_output_level(CosimLogLevel.WARNING)
n = int(round(args.stop_time / STEP))
ex = CosimExecution.from_ssp_file(str(path), step_size=int(round(STEP * 1e9)))    # nanoseconds
obs = CosimObserver.create_time_series(buffer_size=n + 2)
ex.add_observer(obs)
index = {s.name.decode(): s.index for s in ex.slave_infos()}
ref = {v.name.decode(): v.reference for v in ex.slave_variables(index["plant"])}["q1"]
obs.start_time_series(index["plant"], ref, CosimVariableType.REAL)
for _ in range(n):
    assert ex.step(1), "libcosim failed a step"
q1 = np.array(obs.time_series_real_samples(index["plant"], ref, from_step=1, sample_count=n)[2])
print(f"libcosim: q1({args.stop_time:g} s) = {q1[-1]:.6f} rad; our Jacobi master: {ours['plant.q1'][-1]:.6f} rad; "
      f"max |difference| {np.max(np.abs(q1 - ours['plant.q1'][1:])):.2g} rad")
del obs, ex
