"""Scale of `spacerobot sweep` on this machine: points per minute with 1 and 2 local worker
processes (and their ratio), and the engine's overhead per point against a bare in-process run
of the same points. A script, not a test:

    .venv/bin/python benchmarks/bench_sweep.py [--points 12] [--stop-time 5] [--kind cosimulation]

Every point is a short run of the practical scenario (co-simulation through the FMUs, 1 ms, or
the monolithic reference), its dead-zone width varied so that no two points are the same. The
bare run calls `sweep.evaluate` in this process, point after point (after one warm-up point);
the sweeps go through `run_sweep` on a fresh `LocalCluster` into an empty cache, so their wall
time includes everything a user waits for after the cluster is up: shipping the SSP, the
workers' first imports, the tasks, the results, the cache files and the tables. The cluster's
start is reported apart.

The bare run uses one BLAS thread, as the Dask workers do (their nanny sets OMP_NUM_THREADS,
MKL_NUM_THREADS, OPENBLAS_NUM_THREADS to 1): with OpenBLAS's default of one thread per core, the
plant FMU's small matrix products in this process ran 8-20 times slower on this 2-core machine
under load (measured: 1 s of the practical scenario in 8-20 s instead of 0.5-1.2 s).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):     # before numpy loads
    os.environ.setdefault(_var, "1")

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from orchestrator import sweep  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, default=12)
    ap.add_argument("--stop-time", type=float, default=5.0)
    ap.add_argument("--kind", choices=("cosimulation", "monolithic"), default="cosimulation")
    ap.add_argument("--scenario", default="practical_wAFA")
    ap.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        tmp = Path(tmp)
        widths = [3.0 + 4.0 * i / max(1, args.points - 1) for i in range(args.points)]
        spec = sweep.parse_spec({"scenario": args.scenario, "kind": args.kind, "stop_time": args.stop_time,
                                 "grid": {"actuator.b_r1": widths}})
        ssp_file = sweep.resolve_ssp(spec, tmp / "build", build_fmus=True)
        ssp = ssp_file.read_bytes() if ssp_file else None
        fmu = sweep.ssp_version(ssp) if ssp else None
        sha = __import__("hashlib").sha256(ssp).hexdigest() if ssp else None
        tasks = [sweep.make_task(spec, p, sweep.code_version(), fmu, sha) for p in sweep.design(spec)]

        sweep.evaluate(tasks[0], ssp)                            # warm-up: imports, SSP unpacked
        t0 = time.perf_counter()
        for t in tasks:
            row = sweep.evaluate(t, ssp)
            assert row["status"] == "ok", row["error"]
        bare = (time.perf_counter() - t0) / len(tasks)

        load = os.getloadavg()[0]
        print(f"{args.points} points: {args.kind} of {args.scenario}, {args.stop_time:g} s each; "
              f"load average at start {load:.1f} on {os.cpu_count()} cores")
        print(f"bare run in this process: {bare:.3f} s per point ({60 / bare:.1f} points/min)")
        rates = {}
        for n in args.workers:
            t0 = time.perf_counter()
            with sweep.connect(workers=n) as client:
                up = time.perf_counter() - t0
                t1 = time.perf_counter()
                out = sweep.run_sweep(spec, tmp / f"out{n}", client=client, build_dir=tmp / "build",
                                      build_fmus=False, progress=False, plots=False)
                wall = time.perf_counter() - t1
            assert (out.table["status"] == "ok").all(), out.table["error"].tolist()
            rates[n] = 60 * args.points / wall
            print(f"{n} worker(s): cluster start {up:.1f} s; sweep {wall:.1f} s = {rates[n]:.1f} points/min "
                  f"({wall / args.points:.3f} s per point; per point and worker, the engine's overhead "
                  f"against the bare run: {wall * n / args.points - bare:+.3f} s)")
        if 1 in rates and 2 in rates:
            print(f"2 workers / 1 worker: {rates[2] / rates[1]:.2f} x the points per minute")


if __name__ == "__main__":
    main()
