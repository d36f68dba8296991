"""The paper comparison from a script: DSC-wAFA against DSC-woAFA, max |e| over the window,
and the tracking errors plotted (what `spacerobot compare` does, without its report).

    python examples/paper_comparison.py                   # the paper's 20 s (2 x ~20 s)
    python examples/paper_comparison.py --stop-time 2     # a short look
"""
import argparse

import orchestrator

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--family", choices=("paper", "practical"), default="paper")
parser.add_argument("--stop-time", type=float, default=None, help="s (default: the scenario's 20 s)")
parser.add_argument("--build-dir", default="build")
parser.add_argument("--no-build", action="store_true", help="use the FMUs in --build-dir as they are")
parser.add_argument("--plot", default="paper_comparison.png")
args = parser.parse_args()

results = {}
for variant in ("wAFA", "woAFA"):
    results[variant] = orchestrator.simulate(f"{args.family}_{variant}", stop_time=args.stop_time,
                                             build_dir=args.build_dir, build=not args.no_build)
    m = orchestrator.run_metrics(results[variant])
    print(f"DSC-{variant}: max |e| over {m['window']} s = " + ", ".join(f"{e:.2e}" for e in m["e_max"]) + " rad")

import matplotlib                                   # noqa: E402 (only once there is something to plot)
matplotlib.use("Agg")
import matplotlib.pyplot as plt                     # noqa: E402

fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
for i, ax in enumerate(axes):
    for variant, res in results.items():
        ax.plot(res.time, res[f"plant.q{i}"] - res[f"reference.qd{i}"], label=f"DSC-{variant}")
    ax.set_ylabel(f"e{i} (rad)")
    ax.grid(alpha=0.3)
axes[0].legend()
axes[-1].set_xlabel("t (s)")
fig.savefig(args.plot, dpi=100)
print(f"wrote {args.plot}")
