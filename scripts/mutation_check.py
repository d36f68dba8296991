#!/usr/bin/env python3
"""Mutation check: does the quick suite (`-m "not slow"`) fail when the product breaks?

Applies each mutation of MUTATIONS, one at a time, to a temporary copy of the repository
(/tmp/mut-<n>: the files `git ls-files` lists, committed or not, with the working tree's
contents; the repository itself is never touched), and runs the quick suite there with -x
(stop at the first failure) and --require-all (CI's selection), with this venv's python,
cwd and PYTHONPATH the copy (so the copy's modules shadow the editable install; checked
before each run) and a kernel cache of its own. A mutation is KILLED when the suite fails,
SURVIVED when it passes.

    .venv/bin/python scripts/mutation_check.py                 # every mutation (long: ~5 min each)
    .venv/bin/python scripts/mutation_check.py --list
    .venv/bin/python scripts/mutation_check.py --only substep_x2 jacobi_order
    .venv/bin/python scripts/mutation_check.py --baseline      # the copy unmutated: must pass

Exit status: 0 if every mutation run was killed, 1 if one survived, 2 on a set-up error.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PYTHON = REPO / ".venv" / "bin" / "python"


@dataclass(frozen=True)
class Mutation:
    name: str
    path: str
    old: str
    new: str
    what: str


MUTATIONS = [
    Mutation("kernel_coriolis_sign", "plant/kernel.c", "            c[a] += gi;", "            c[a] -= gi;",
             "a sign in the C kernel's Coriolis/centrifugal term (angle features)"),
    Mutation("numpy_coriolis_sign", "plant/model.py", "        c -= ((u * iF) @ mask).real",
             "        c += ((u * iF) @ mask).real", "the same sign in the numpy model's velocity terms"),
    Mutation("substep_x2", "plant/integrator.py", "SUBSTEP_FRACTION = 0.035", "SUBSTEP_FRACTION = 0.07",
             "the RK4 substep fraction x2 (error x16)"),
    Mutation("kernel_rk4_weight", "plant/kernel.c", "(((k1[i] + 2.0 * k2[i]) + 2.0 * k3[i]) + k4[i])",
             "(((k1[i] + 2.0 * k2[i]) + 2.0 * k2[i]) + k4[i])", "RK4's third stage replaced by its second (C kernel)"),
    Mutation("dead_zone_boundary_1pct", "controllers/dead_zone.py",
             "out = np.where(t >= p._br, p._mr * (t - p._br), 0.0)",
             "out = np.where(t >= 1.01 * p._br, p._mr * (t - 1.01 * p._br), 0.0)",
             "the dead zone's right boundary moved by 1 % (numpy model)"),
    Mutation("dead_zone_default_1pct", "controllers/chosen_values.py", "DEAD_ZONE_B_R = (5.0, 5.0)",
             "DEAD_ZONE_B_R = (5.05, 5.05)", "the shipped right widths moved by 1 %"),
    # (">=" -> ">" at the right boundary was tried and is an equivalent mutant: at t = b_r both
    # branches give 0, so no test can tell them apart; it is not counted)
    Mutation("dead_zone_arrangement_swapped", "controllers/kernel.c",
             "tau[i] = C->arrangement == 0 ? dead_zone(C, i - 1, tc[i]) + tf[i]",
             "tau[i] = C->arrangement != 0 ? dead_zone(C, i - 1, tc[i]) + tf[i]",
             "the two actuator arrangements swapped in the C kernel (tau_f added after or before the dead zone)"),
    Mutation("lqr_gain_transposed", "controllers/lqr.py", "K = np.linalg.solve(Rd + Bd.T @ Xi @ Bd, Bd.T @ Xi @ Ad + Nd.T)",
             "K = np.linalg.solve(Rd + Bd.T @ Xi @ Bd, Bd.T @ Xi.T @ Ad.T + Nd.T)",
             "the discrete LQR gain formula with A transposed (practical scenarios)"),
    Mutation("lqr_continuous_transposed", "controllers/lqr.py", "    Xi = solve_continuous_are(A, B, Q, R)",
             "    Xi = solve_continuous_are(A.T, B, Q, R)", "the continuous Riccati equation with A transposed (paper)"),
    Mutation("fuzzy_width_x2", "controllers/fuzzy.py", "        self._inv2w2 = 0.5 / w**2\n",
             "        self._inv2w2 = 0.5 / (2 * w)**2\n",
             "every fuzzy membership twice as wide (the width as the basis uses it: `widths` itself is only "
             "stored, so doubling that attribute was an equivalent mutant)"),
    Mutation("jacobi_exchange_order", "orchestrator/master.py",
             "    for x in io:\n        _get_outputs(x, recording)\n    for x in io:\n        if x.n_in:\n"
             "            _set_inputs(x, values)",
             "    for x in io:\n        if x.n_in:\n            _set_inputs(x, values)\n    for x in io:\n"
             "        _get_outputs(x, recording)",
             "Jacobi: inputs set before the outputs are read (the exchange order swapped)"),
    Mutation("fast_controller_sign", "controllers/lqr.py",
             "return -(self._K @ self.fast_state(q, dq, delta, ddelta, np.asarray(tau_c, float)))",
             "return (self._K @ self.fast_state(q, dq, delta, ddelta, np.asarray(tau_c, float)))",
             "the fast controller's feedback sign (numpy path)"),
]


def copy_repo(dest: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=REPO,
                           capture_output=True, check=True).stdout.decode().split("\0")
    if dest.exists():
        shutil.rmtree(dest)
    for rel in filter(None, files):
        src = REPO / rel
        if not src.is_file():            # deleted in the working tree
            continue
        out = dest / rel
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, out)


def apply(dest: Path, m: Mutation) -> None:
    path = dest / m.path
    text = path.read_text()
    n = text.count(m.old)
    if n != 1:
        raise SystemExit(f"error: mutation {m.name}: the text to replace occurs {n} times in {m.path} "
                         "(the source changed: update MUTATIONS)")
    path.write_text(text.replace(m.old, m.new))


def environment(dest: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(dest), SPACEROBOT_CACHE=str(dest / ".mutation-cache"))
    env.pop("SPACEROBOT_KERNELS", None)
    return env


def check_shadowing(dest: Path, env: dict) -> None:
    code = ("import plant, controllers, orchestrator, fmus, tests; "
            "print('\\n'.join(m.__file__ for m in (plant, controllers, orchestrator, fmus, tests)))")
    res = subprocess.run([str(PYTHON), "-c", code], cwd=dest, env=env, capture_output=True, text=True)
    paths = res.stdout.split()
    if res.returncode != 0 or len(paths) != 5 or not all(Path(p).resolve().is_relative_to(dest.resolve())
                                                         for p in paths):
        raise SystemExit(f"error: in {dest} the packages are not imported from the copy: {paths} {res.stderr[-500:]}")


def run_suite(dest: Path, env: dict, timeout: float, extra) -> tuple:
    argv = [str(PYTHON), "-m", "pytest", "-m", "not slow", "-x", "-q", "-p", "no:cacheprovider",
            "--require-all", f"--basetemp={dest / '.pytest-tmp'}", *extra]
    t0 = time.monotonic()
    try:
        res = subprocess.run(argv, cwd=dest, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, "timed out", time.monotonic() - t0
    lines = res.stdout.splitlines()
    first = next((line for line in lines if line.startswith(("FAILED", "ERROR"))), "")
    last = lines[-1] if lines else res.stderr[-200:]
    return res.returncode, first or last, time.monotonic() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run these mutations only")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    ap.add_argument("--baseline", action="store_true", help="run the unmutated copy first (it must pass)")
    ap.add_argument("--keep", action="store_true", help="keep the copies")
    ap.add_argument("--timeout", type=float, default=1800, help="seconds per run (default 1800)")
    ap.add_argument("pytest_args", nargs="*", help="after --: more pytest arguments (e.g. a test file)")
    args = ap.parse_args(argv)
    if args.list:
        for m in MUTATIONS:
            print(f"{m.name:28s} {m.path:30s} {m.what}")
        return 0
    chosen = MUTATIONS
    if args.only:
        unknown = set(args.only) - {m.name for m in MUTATIONS}
        if unknown:
            print(f"error: no such mutation: {', '.join(sorted(unknown))} (--list)", file=sys.stderr)
            return 2
        chosen = [m for m in MUTATIONS if m.name in args.only]
    runs = ([None] if args.baseline else []) + list(chosen)
    results = []
    for n, m in enumerate(runs):
        dest = Path(f"/tmp/mut-{n}")
        copy_repo(dest)
        if m is not None:
            apply(dest, m)
        env = environment(dest)
        check_shadowing(dest, env)
        rc, detail, secs = run_suite(dest, env, args.timeout, args.pytest_args)
        name = m.name if m else "(baseline: no mutation)"
        if m is None:
            verdict = "PASSES" if rc == 0 else "FAILS"
        else:
            verdict = {0: "SURVIVED", 1: "KILLED"}.get(rc, f"ERROR (pytest status {rc})")
        print(f"{name:28s} {verdict:10s} {secs:6.0f} s  {detail}", flush=True)
        results.append((m, verdict))
        if not args.keep:
            shutil.rmtree(dest, ignore_errors=True)
        if m is None and rc != 0:
            print("error: the unmutated copy fails its quick suite: fix that first", file=sys.stderr)
            return 2
    mutated = [(m, v) for m, v in results if m is not None]
    killed = sum(v == "KILLED" for _, v in mutated)
    if mutated:
        print(f"killed {killed} of {len(mutated)}" + "".join(f"\n  survived: {m.name}: {m.what}"
                                                              for m, v in mutated if v != "KILLED"))
    return 0 if killed == len(mutated) else 1


if __name__ == "__main__":
    sys.exit(main())
