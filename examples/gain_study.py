"""A custom study in a loop: the DSC surface gain c1 (Eq. 25) of the practical DSC-wAFA
scenario, and what it does to the tracking error and the joint torques.

    python examples/gain_study.py --stop-time 4
"""
import argparse

import orchestrator

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--gains", type=float, nargs="+", default=[5.0, 10.0, 20.0], help="values of c1, 1/s")
parser.add_argument("--stop-time", type=float, default=None, help="s (default: the scenario's 20 s)")
parser.add_argument("--build-dir", default="build")
parser.add_argument("--no-build", action="store_true", help="use the FMUs in --build-dir as they are")
parser.add_argument("--csv", default="gain_study.csv")
args = parser.parse_args()

rows = []
print(f"{'c1':>6}  {'max|e1| rad':>12}  {'RMS e1 rad':>12}  {'RMS tau1 N m':>12}")
for c1 in args.gains:
    res = orchestrator.simulate("practical_wAFA", set={"slow_controller.c1": c1}, stop_time=args.stop_time,
                                build_dir=args.build_dir, build=not args.no_build)
    m = orchestrator.run_metrics(res)
    rows.append((c1, m["e_max"][1], m["e_rms"][1], m["torque"]["tau"]["rms"][1]))
    print(f"{c1:6g}  {rows[-1][1]:12.3e}  {rows[-1][2]:12.3e}  {rows[-1][3]:12.3g}")

with open(args.csv, "w") as f:
    f.write("c1,e_max1,e_rms1,tau_rms1\n")
    f.writelines(",".join(repr(x) for x in row) + "\n" for row in rows)
print(f"wrote {args.csv} (window {m['window']} s)")
