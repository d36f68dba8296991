"""Library entry points behind the `spacerobot` command: build, run a scenario, record versions.

    build(build_dir)            FMUs -> build_dir/fmus, shipped SSPs -> build_dir/ssp
    run_scenario(name, ...)     one co-simulation of a shipped scenario or any .ssp file
    stability_warning(...)      the pre-run advice when a step is beyond the stable limit
    check_output(dir, files)    an output folder that can take the results (before any run)
    prepare_output(dir, stems)  that, and the previous results of those stems removed
    write_atomic(path, write)   a file written whole or not at all (temporary file, os.replace)
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, Optional, Sequence, Tuple

from fmus import build as fmu_build
from fmus import build_cache

from . import validation
from .errors import OutputError
from .interrupts import deferred_sigint
from .master import CoSimulation, CoSimulationError, Interrupted, check_timing
from .provenance import REFERENCE_MODULES as _REFERENCE_MODULES  # noqa: F401 (tests/test_build_cache.py)
from .provenance import files_digest, library_versions, reference_sources, versions
from .results import Results

__all__ = ["BUILD", "FMU_KINDS", "OutputError", "RESULT_SUFFIXES", "build", "stability_warning", "check_output", "prepare_output",
           "write_atomic", "default_decimation", "run_scenario"]

BUILD = Path("build")
# which FMUs a shipped scenario's SSP packs: the pythonfmu ones (build/ssp) or the native C ones,
# FMI 2.0 (build/ssp/native) or FMI 3.0 (build/ssp/fmi3; fmus/native_build.py); the same SSD in all
FMU_KINDS = ("pythonfmu", "native", "fmi3")
# the native kinds: (folder under build/fmus and build/ssp, FMI version)
NATIVE_KINDS = (("native", "2.0"), ("fmi3", "3.0"))


def build(build_dir: Path = BUILD, quiet: bool = False, compile_kernels: bool = True,
          force: bool = False) -> Tuple[Path, Path]:
    """Build every FMU (with its compiled kernels and its reference results) and pack the
    shipped scenarios' SSPs; (fmu_dir, ssp_dir). What build_dir already holds is reused when it
    was built from the same inputs (its manifest.json, fmus/build_cache.py): an FMU's key covers
    the files it bundles, kernels, compiler and flags, options, versions (fmus/build.py
    `input_key`) and, as its references come from a closed loop of all five, every FMU's inputs,
    the modules that make the references and the code version they record; an SSP's key its SSD
    and the FMUs' keys. `force` rebuilds everything. One line on stderr says what was done."""
    from . import scenarios      # here, not at the top: it imports plant/ (scipy, ~1 s), not needed at CLI start
    t0 = time.perf_counter()
    fmu_dir, ssp_dir = Path(build_dir) / "fmus", Path(build_dir) / "ssp"
    tools = fmu_build.toolchain(compile_kernels)
    own = {f"{n}.fmu": fmu_build.input_key(spec, tools) for n, spec in fmu_build.FMUS.items()}
    code = library_versions()
    shared = build_cache.digest(own, code, files_digest(reference_sources()))
    keys = {name: build_cache.digest(key, shared) for name, key in own.items()}
    done = []
    manifest = build_cache.Manifest(fmu_dir)
    fmus_built = force or not all(manifest.fresh(name, key) for name, key in keys.items())
    if fmus_built:
        why = "--force" if force else manifest.why_stale(
            keys, own, "the references' inputs changed (orchestrator modules or versions)")
        manifest.forget()
        # Ctrl-C deferred: the references run FMUs in this process (an interrupt must not land
        # inside an FMU call), and a build it touched is never recorded: SIGINT reaches the
        # compiler too, and a killed compiler would otherwise leave numpy-only FMUs cached.
        with deferred_sigint() as interrupt:
            fmu_build.build_all(out_dir=fmu_dir, quiet=quiet, compile_kernels=compile_kernels)
            if not interrupt.requested:
                validation.attach_references(fmu_dir, quiet=quiet, code=code)
            if not interrupt.requested:
                for name, key in keys.items():      # the appended references with fixed timestamps too
                    build_cache.write_zip(fmu_dir / name, build_cache.read_members(fmu_dir / name))
                    manifest.record(name, key, inputs=own[name])
                manifest.save()
        done.append(f"{len(keys)} FMUs built ({why})")
    ssds = {f"{name}.ssp": scenarios.SSD_DIR / f"{name}.ssd" for name in scenarios.SCENARIOS}
    ssp_keys = {name: build_cache.digest(ssd, keys) for name, ssd in ssds.items()}
    ssp_manifest = build_cache.Manifest(ssp_dir)
    stale = [name for name, key in ssp_keys.items() if force or not ssp_manifest.fresh(name, key)]
    if stale:
        # The shipped SSDs must match the FMUs (same variables, units and bindings).
        for sc in scenarios.SCENARIOS.values():
            if ssds[f"{sc.name}.ssp"].read_text() != scenarios.ssd_text(sc, fmu_dir):
                raise SystemExit(f"orchestrator/ssd/{sc.name}.ssd is stale: run `spacerobot ssd` and commit it")
        ssps = scenarios.build_ssps(fmu_dir, ssp_dir, [Path(name).stem for name in stale])
        for name in stale:
            ssp_manifest.record(name, ssp_keys[name])
        ssp_manifest.save()
        done.append(f"{len(stale)} SSPs packed")
        if not quiet:
            for p in ssps.values():
                print(f"packed {p}")
    fresh = [] if fmus_built else [f"{len(keys)} FMUs"]
    fresh += [f"{len(ssp_keys) - len(stale)} SSPs"] if len(stale) < len(ssp_keys) else []
    line = "; ".join(done + ([" and ".join(fresh) + " up to date"] if fresh else []))
    print(f"{build_dir}/: {line}" + (f" ({time.perf_counter() - t0:.1f} s)" if done else ""), file=sys.stderr)
    _build_native(fmu_dir, ssp_dir, ssds, compile_kernels, force, quiet)
    return fmu_dir, ssp_dir


def _build_native(fmu_dir: Path, ssp_dir: Path, ssds: dict, compile_kernels: bool, force: bool, quiet: bool) -> None:
    """The native FMUs (fmus/native_build.py) -> fmu_dir/native (FMI 2.0) and fmu_dir/fmi3 (FMI
    3.0) from the pythonfmu FMUs' model descriptions, and the same SSDs packed with them ->
    ssp_dir/native and ssp_dir/fmi3 (NATIVE_KINDS); cached as build() does
    (an FMU's key: its GUID and validation kit, fmus/native_build.py `input_key`; an SSP's: its SSD
    and those keys). Each native FMU carries its pythonfmu FMU's validation kit and must pass it.
    Without a C compiler (or with --no-compile): one note line, and nothing built. One line per
    kind on stderr says what was done."""
    from plant import native
    cc = native.find_compiler() if compile_kernels else None
    if cc is None:
        why = "--no-compile" if not compile_kernels else "no C compiler found (set CC, or install cc/gcc/clang)"
        print(f"note: {why}: no native FMUs built", file=sys.stderr)
        return
    for folder, fmi in NATIVE_KINDS:
        if not _build_native_kind(fmu_dir, ssp_dir, ssds, cc, force, quiet, folder, fmi):
            return


def _build_native_kind(fmu_dir: Path, ssp_dir: Path, ssds: dict, cc: str, force: bool, quiet: bool,
                       folder: str, fmi: str) -> bool:
    """The native FMUs in standard `fmi` -> fmu_dir/<folder>, their SSPs -> ssp_dir/<folder>
    (`_build_native`); False when interrupted."""
    from fmus import native_build
    from . import scenarios
    t0 = time.perf_counter()
    what = "native" if fmi == "2.0" else f"FMI {fmi}"
    nat_dir, nat_ssp = fmu_dir / folder, ssp_dir / folder
    keys = {f"{m}.fmu": native_build.input_key(m, fmu_dir / f"{m}.fmu", cc, fmi) for m in native_build.MODELS}
    manifest = build_cache.Manifest(nat_dir)
    stale = [n for n, k in keys.items() if force or not manifest.fresh(n, k)]
    done = []
    if stale:
        with deferred_sigint() as interrupt:
            try:
                native_build.build_native(nat_dir, [Path(n).stem for n in stale], pythonfmu_dir=fmu_dir, cc=cc, fmi=fmi)
            except native_build.NativeBuildError as exc:
                raise SystemExit(f"error: {what} FMUs: {exc}") from None
            for name in stale:          # the references copied from the pythonfmu FMU (none: built without)
                if not interrupt.requested and native_build.kit_members(nat_dir / name):
                    report = validation.validate(nat_dir / name, out=None)
                    if not report.passed:
                        raise SystemExit(f"error: {what} FMUs: {name} fails its reference:\n" + "\n".join(report.lines))
            if interrupt.requested:
                return False
            for name in stale:
                manifest.record(name, keys[name])
            manifest.save()
        done.append(f"{len(stale)} {what} FMUs built")
    ssp_keys = {name: build_cache.digest(ssd, keys) for name, ssd in ssds.items()}
    ssp_manifest = build_cache.Manifest(nat_ssp)
    stale_ssp = [n for n, k in ssp_keys.items() if force or not ssp_manifest.fresh(n, k)]
    if stale_ssp:
        ssps = scenarios.build_ssps(nat_dir, nat_ssp, [Path(n).stem for n in stale_ssp])
        for name in stale_ssp:
            ssp_manifest.record(name, ssp_keys[name])
        ssp_manifest.save()
        done.append(f"{len(stale_ssp)} {what} SSPs packed")
        if not quiet:
            for p in ssps.values():
                print(f"packed {p}")
    fresh = [f"{len(keys)} {what} FMUs"] if not stale else []
    fresh += [f"{len(ssp_keys)} {what} SSPs"] if not stale_ssp else []
    line = "; ".join(done + ([" and ".join(fresh) + " up to date"] if fresh else []))
    print(f"{nat_dir}/: {line}" + (f" ({time.perf_counter() - t0:.1f} s)" if done else ""), file=sys.stderr)
    return True


def stability_warning(name: str, step: float, algorithm: str, overrides: Sequence[str]) -> Optional[str]:
    """A warning line when the linearized sampled loop (orchestrator/stability.py) of the shipped
    scenario `name` is unstable at `step`, else None; one spectral-radius evaluation, plus the
    bisection for the limit only when it is."""
    from .stability import spectral_radius, stable_step     # plant/ and scipy: not at CLI start
    rho = spectral_radius(name, step, algorithm, overrides=list(overrides) or None)
    if rho < 1.0:
        return None
    limit = stable_step(name, algorithm, overrides=list(overrides) or None)["step"]
    return (f"WARNING: step {step:g} s exceeds the largest stable step {limit:.3g} s of {name} "
            f"({algorithm}; spectral radius {rho:.4g} at {step:g} s): the sampled loop is expected to "
            f"diverge. See `spacerobot stable-step {name}`.")


RESULT_SUFFIXES = (".csv", ".json")


def check_output(out_dir, files: Sequence[str] = (), what: str = "output folder", writable: bool = True) -> Path:
    """Refuse, before any simulation, an output folder that cannot take the results: a path
    that is (or lies under) a file, a folder this process cannot create files in (checked by
    permission and by creating and removing a probe file, which also catches read-only file
    systems and root's bypassed permission bits; skipped when not `writable`), or one of
    `files` (names in it) that exists and is not a file. Creates nothing; returns Path(out_dir)."""
    out = Path(out_dir)
    base = next(q for q in (out, *out.parents) if os.path.lexists(q))
    if not base.is_dir():
        kind = "a file" if base.is_file() else "not a folder"
        raise OutputError(f"{what} {out} is {kind}" if base == out else f"{what} {out}: {base} is {kind}")
    for name in files:
        f = out / name
        if os.path.lexists(f) and not f.is_file():
            raise OutputError(f"output file {f} exists and is not a file")
    if not writable:
        return out
    if not os.access(base, os.W_OK | os.X_OK):
        raise OutputError(f"{what} {out}: {base} is not writable")
    try:
        fd, probe = tempfile.mkstemp(prefix=".spacerobot-probe-", dir=base)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"{what} {out}: cannot create a file in {base} ({exc.strerror or exc})") from None
    return out


def prepare_output(out_dir, stems: Sequence[str]) -> Path:
    """check_output for the result files (CSV, JSON) of `stems`, then the folder created and
    those files of an earlier run removed, so that a run that is interrupted or fails before
    writing never leaves an earlier run's results looking like its own."""
    out = check_output(out_dir, [s + x for s in stems for x in RESULT_SUFFIXES])
    try:
        out.mkdir(parents=True, exist_ok=True)
        for s in stems:
            for x in RESULT_SUFFIXES:
                (out / (s + x)).unlink(missing_ok=True)
    except OSError as exc:
        raise OutputError(f"output folder {out}: {exc.strerror or exc} ({exc.filename})") from None
    return out


def write_atomic(path, write: Callable[[object], None], mode: str = "w"):
    """`write(file)` into a temporary file in path's folder (flushed to disk), then renamed onto
    `path` (os.replace): a reader finds the earlier file or the whole new one, never a part. On
    any failure the temporary file is removed; an OSError (disk full: ENOSPC) becomes an
    OutputError naming the path."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{os.urandom(4).hex()}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)     # the umask applies
        with os.fdopen(fd, mode) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise OutputError(f"cannot write {path}: {exc.strerror or exc}; nothing written there") from None
        raise


def default_decimation(step: float) -> int:
    """What `spacerobot run` records by default: every ~1 ms (every step at 1 ms and above)."""
    return max(1, int(round(1e-3 / step)))


def run_scenario(name: str, step=None, stop_time=None, overrides=(), algorithm="gauss-seidel", out_dir=None,
                 decimation=None, record=None, build_dir=BUILD, progress=True, check_stability=True,
                 tag=None, quiet=False, fmus="pythonfmu") -> Results:
    """One co-simulation of a shipped scenario (by name; its packed SSP in build_dir/ssp) or of
    any .ssp file: its default step and its DefaultExperiment stop time unless given, the
    overrides applied (`instance.variable=value`), recorded every ~1 ms by default (and at the
    final point), written to out_dir as `<stem>.csv` and `<stem>.json` (metadata) when given.
    `fmus="native"`: a shipped scenario on the native C FMUs (build_dir/ssp/native).

    Order: the inputs checked (scenario, overrides, step, stop time, decimation), the output
    folder checked and this stem's earlier results removed (`prepare_output`), the stability
    advice, the run (Ctrl-C deferred to a communication point), the files written atomically
    (CSV, then JSON: a JSON means its CSV is whole; `"status"` complete, failed or interrupted,
    `"error"` the reason). Raises CoSimulationError (with the results up to the failure) when
    the run fails, `Interrupted` on Ctrl-C, OutputError when the files cannot be written."""
    from . import scenarios      # plant/ and scipy (~1 s): not at CLI start
    check_timing(step, stop_time)
    from .system import SystemSpec
    if isinstance(name, SystemSpec):     # a system made in a script (orchestrator.simulate): no advice
        if fmus != "pythonfmu":
            raise ValueError(f"fmus {fmus!r} with a SystemSpec: its components name their FMUs")
        spec, sc, name = name.copy().override(list(overrides)), None, name.name
    else:
        spec = scenarios.load(name, Path(build_dir) / "ssp", fmus).override(list(overrides))
        sc = scenarios.SCENARIOS.get(Path(name).stem) if Path(name).suffix != ".ssp" else None
    step = step if step is not None else (sc.step if sc else 1e-3)
    stop_time = stop_time if stop_time is not None else spec.stop_time
    if decimation is None:
        decimation = default_decimation(step)
    sim = CoSimulation(spec, step, stop_time, algorithm=algorithm, record=record, decimation=decimation,
                       progress=progress, quiet=quiet)     # refuses a bad step, span or decimation
    stem = tag or Path(name).stem
    if out_dir is not None:
        out_dir = prepare_output(out_dir, [stem])
    if check_stability and sc is not None:
        try:
            warning = stability_warning(sc.name, step, algorithm, overrides)
        except Exception as exc:  # the analysis is advice; never block a run on it
            warning = f"note: stable-step analysis unavailable ({type(exc).__name__}: {exc})"
        if warning:
            print(warning, file=sys.stderr)
    error = None
    with deferred_sigint():           # (also over the writing: a Ctrl-C then waits for the files)
        t0 = time.perf_counter()
        try:
            results = sim.run()
        except (CoSimulationError, Interrupted) as exc:
            error, results = exc, exc.results
        wall = time.perf_counter() - t0
        status = "complete" if error is None else "interrupted" if isinstance(error, Interrupted) else "failed"
        meta = {"system": spec.name, "scenario": name, "step": step, "stop_time": stop_time, "algorithm": algorithm,
                "decimation": decimation, "parameters": spec.parameters, "overrides": list(overrides),
                "components": {k: str(v) for k, v in spec.components.items()}, "versions": versions(),
                "wall_time_s": wall, "timing": sim.timing, "order": sim.order, "status": status,
                "rows": None if results is None else len(results.time), "fmus": fmus,
                "error": str(error) if error else None}
        if results is not None:
            results.metadata = meta
            if out_dir is not None:
                csv, js = out_dir / f"{stem}.csv", out_dir / f"{stem}.json"
                write_atomic(csv, results.to_csv)
                try:
                    write_atomic(js, lambda f: f.write(json.dumps(meta, indent=2, default=str)))
                except BaseException:
                    csv.unlink(missing_ok=True)     # both files of this run, or neither
                    raise
                if not quiet:
                    print(f"wrote {csv} ({len(results.time)} rows) and {stem}.json"
                          + (f" ({status})" if error is not None else ""))
    if error is not None:
        raise error
    return results
