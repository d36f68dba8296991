"""Scale of `spacerobot sweep` on this machine: points per minute with 1 and 2 local worker
processes (and their ratio), and the engine's overhead per point against a bare in-process run
of the same points. A script, not a test:

    .venv/bin/python benchmarks/bench_sweep.py [--points 24] [--stop-time 5] [--kind cosimulation] [--repeat 3]

Every point is a short run of the practical scenario (co-simulation through the FMUs, 1 ms, or
the monolithic reference), its dead-zone width varied so that no two points are the same. The
bare run calls `evaluate` (orchestrator/sweeps/evaluation.py) in this process, point after point (after one warm-up point);
the sweeps go through `run_sweep` on a fresh `LocalCluster` into an empty cache, so their wall
time includes everything a user waits for after the cluster is up: shipping the SSP, the
workers' first imports (fresh workers), the tasks, the results, the cache files and the
tables. A second sweep of other points on the same cluster (warm workers) gives the engine's
overhead without the workers' start-up. The cluster's start is reported apart.

To separate the machine from the engine, the bare run is also made in 2 processes side by side
(a plain ProcessPoolExecutor, half the points each, after a warm-up point): the machine's own
ceiling for 2 workers (other work on the machine lowers it: the load average is printed).

The bare runs use one BLAS thread, as the Dask workers do (their nanny sets OMP_NUM_THREADS,
MKL_NUM_THREADS, OPENBLAS_NUM_THREADS to 1): with OpenBLAS's default of one thread per core, the
plant FMU's small matrix products in this process ran 8-20 times slower on this 2-core machine
under load (measured: 1 s of the practical scenario in 8-20 s instead of 0.5-1.2 s).
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Tuple

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):     # before numpy loads
    os.environ.setdefault(_var, "1")

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from dask.base import tokenize  # noqa: E402

from orchestrator.sweeps import code_version, connect, design, make_task, parse_spec, run_sweep, ssp_version  # noqa: E402
from orchestrator.sweeps.evaluation import evaluate, use_ssp_folder  # noqa: E402
from orchestrator.sweeps.run import resolve_ssp  # noqa: E402


def bare_chunk(tasks, ssp, folder) -> float:
    """Evaluate the tasks in this process (its SSPs kept in `folder`, as a worker keeps them in its
    own directory) after one warm-up point; seconds for the tasks."""
    use_ssp_folder(folder)
    evaluate(tasks[0], ssp)
    t0 = time.perf_counter()
    for t in tasks:
        row = evaluate(t, ssp)
        assert row["status"] == "ok", row["error"]
    return time.perf_counter() - t0


def bare_parallel(tasks, ssp, folder) -> float:
    """Seconds for the tasks in 2 processes side by side (half each; the slower half)."""
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        return max(pool.map(bare_chunk, [tasks[0::2], tasks[1::2]], [ssp, ssp], [folder, folder]))


def swept(specs, tmp: Path, n: int, label: str) -> Tuple[float, float, float]:
    """(cluster start, sweep wall of specs[0], sweep wall of specs[1]) on a fresh local cluster of
    n workers: the first sweep meets fresh worker processes (their first imports), the second,
    of other points, warm ones."""
    t0 = time.perf_counter()
    walls = []
    with connect(workers=n) as client:
        up = time.perf_counter() - t0
        for i, spec in enumerate(specs):
            t1 = time.perf_counter()
            out = run_sweep(spec, tmp / f"{label}-{i}", client=client, build_dir=tmp / "build",
                                  build_fmus=False, progress=False, plots=False)
            walls.append(time.perf_counter() - t1)
            assert (out.table["status"] == "ok").all(), out.table["error"].tolist()
    return up, walls[0], walls[1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, default=24)
    ap.add_argument("--stop-time", type=float, default=5.0)
    ap.add_argument("--kind", choices=("cosimulation", "monolithic"), default="cosimulation")
    ap.add_argument("--scenario", default="practical_wAFA")
    ap.add_argument("--repeat", type=int, default=3, help="rounds of all four measurements; medians reported")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        tmp = Path(tmp)
        n = args.points
        widths = [3.0 + 4.0 * i / max(1, n - 1) for i in range(n)]
        specs = [parse_spec({"scenario": args.scenario, "kind": args.kind, "stop_time": args.stop_time,
                                   "grid": {"actuator.b_r1": [w + shift for w in widths]}}) for shift in (0.0, 0.01)]
        spec = specs[0]
        ssp_file = resolve_ssp(spec, tmp / "build", build_fmus=True)
        ssp = ssp_file.read_bytes() if ssp_file else None
        fmu, token = (ssp_version(ssp), tokenize(ssp)) if ssp else (None, None)
        tasks = [make_task(spec, p, code_version(), fmu, token) for p in design(spec)]
        loads = [os.getloadavg()[0]]
        m = {k: [] for k in ("bare1", "bare2", "up1", "wall1", "warm1", "up2", "wall2", "warm2")}
        for r in range(args.repeat):          # interleaved, so that a change of load hits all alike
            m["bare1"].append(bare_chunk(tasks, ssp, tmp))
            m["bare2"].append(bare_parallel(tasks, ssp, tmp))
            for w in (1, 2):
                up, wall, warm = swept(specs, tmp, w, f"round{r}-{w}")
                m[f"up{w}"].append(up)
                m[f"wall{w}"].append(wall)
                m[f"warm{w}"].append(warm)
            loads.append(os.getloadavg()[0])
        med = {k: statistics.median(v) for k, v in m.items()}
        rate = lambda wall: 60 * n / wall
        print(f"{n} points: {args.kind} of {args.scenario}, {args.stop_time:g} s each; {args.repeat} rounds, "
              f"medians; load average {min(loads):.1f}-{max(loads):.1f} on {os.cpu_count()} cores")
        print(f"{'':34s} {'s/point':>8s} {'points/min':>10s}  overhead per point")
        print(f"{'bare, 1 process':34s} {med['bare1'] / n:8.3f} {rate(med['bare1']):10.1f}")
        print(f"{'bare, 2 processes side by side':34s} {med['bare2'] / n:8.3f} {rate(med['bare2']):10.1f}")
        for w, bare in ((1, "bare1"), (2, "bare2")):
            for key, what in ((f"wall{w}", "fresh workers"), (f"warm{w}", "warm workers")):
                label = f"sweep, {w} worker{'s' if w > 1 else ''}, {what}"
                print(f"{label:34s} {med[key] / n:8.3f} {rate(med[key]):10.1f}  "
                      f"{(med[key] - med[bare]) / n:+.3f} s against bare, {w} process{'es' if w > 1 else ''}")
        print(f"2 workers / 1 worker (fresh): {med['wall1'] / med['wall2']:.2f} x the points per minute "
              f"(the machine's ceiling, bare 2 / 1 processes: {med['bare1'] / med['bare2']:.2f} x); "
              f"cluster start {med['up1']:.1f} s (1 worker), {med['up2']:.1f} s (2 workers), not counted")


if __name__ == "__main__":
    main()
