"""Parameter sweeps and Monte Carlo studies on Dask: `spacerobot sweep SPEC.toml`.

A sweep is a TOML spec (docs/sweeps.md): a scenario, the kind of run, a design (explicit
`[[points]]`, a full-factorial `[grid]`, a `[random]` Monte Carlo table, in product) and the
metric window. Every point is one independent task on a `dask.distributed` cluster:

    load_spec(path)         the spec, checked (every error names the key and the value)
    design(spec)            its points, in a fixed order (random draws reproducible by seed)
    run_sweep(spec, out)    evaluate the points not already in the cache, write the outputs
    evaluate(task, ssp)     one point, on a worker: a co-simulation through the FMUs, the
                            monolithic reference or the stable-step analysis, and its metrics

Engine. By default a `LocalCluster` with one single-threaded worker process per task slot
(pythonfmu runs every FMU of a process in one interpreter), as many as the machine has cores;
`--scheduler tcp://host:port` submits the same tasks to a running cluster. The SSP of a
co-simulation travels with the tasks (a task of its own holding the bytes, so a lost copy is
recomputed; workers write it to a private folder once per process): a worker needs the
installed project, never our build folder. A worker process that dies is replaced by its
nanny and its point retried once (`distributed.scheduler.allowed-failures` = 1); dying again
makes it a failed point (KilledWorker). Exceptions inside a point never reach Dask: they are
the point's `status = failed` and one-line `error`.

Cache. Each finished point is written at once to OUT/points/<key>.json, the key hashing the
point (kind, scenario, overrides, stop time, step, algorithm, window, output interval), the
code version (the project's model and orchestration sources as they are on disk, dirty tree
included; of this file only the evaluation section) and, for co-simulations, the FMUs (their
content as built: builds are reproducible). Running the same command again reuses every
such point; Ctrl-C keeps them (the tables are rebuilt on interrupt). Points lost to the engine
(a worker that died twice, a lost connection, a worker running other code than the client) are
not cached: a rerun tries them again.

Outputs in OUT: results.parquet and results.csv (one row per point: the design keys named as in
the spec, `sample`, `status`, `error`, `wall_s`, the metrics, `key`), summary.md and plots.
"""
from __future__ import annotations

import contextlib
import difflib
import hashlib
import io
import itertools
import json
import math
import os
import re
import sys
import threading
import time
import zipfile
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from .master import ALGORITHMS
from .report import AGREE_FACTOR, COORDS, FLEX, PAPER
from .system import KIND_NAMES, SystemSpecError, check_value

KINDS = ("cosimulation", "monolithic", "stable-step")
STUDIES_DIR = Path(__file__).resolve().parent / "studies"
REPO = Path(__file__).resolve().parent.parent
# The scheduler retries a point whose worker process died this many times (then KilledWorker).
ALLOWED_FAILURES = 1
# Test-only hook: a design key `_test.crash` ("none", "always", "once") makes the point's worker
# process exit abruptly. The key is refused unless this environment variable names an existing
# folder, on the client AND on the worker ("once" keeps its marker files there).
TEST_HOOK_ENV = "SPACEROBOT_SWEEP_TEST_HOOKS"
TEST_CRASH_KEY = "_test.crash"
TEST_CRASH_MODES = ("none", "always", "once")
TEST_CRASH_STATUS = 86
DEFAULT_OUTPUT_INTERVAL = 1e-3      # s, the monolithic kind's output sampling (the 2nd modes' peaks)
TOP_KEYS = ("description", "scenario", "kind", "stop_time", "step", "algorithm", "window", "output_interval",
            "set", "grid", "random", "points", "follow")
SPECIAL_KEYS = ("step", "algorithm")
APPROXIMATOR_KEY = "slow_controller.use_approximator"
VARIANT_LABEL = {True: "DSC-wAFA", False: "DSC-woAFA"}


class SweepSpecError(SystemSpecError):
    """A bad sweep spec: the message names the file, the key and the value."""


class SweepEngineError(RuntimeError):
    """The cluster cannot be used (an unreachable scheduler)."""


# ============================================================================== the spec
@dataclass(frozen=True)
class Distribution:
    """A random design key's distribution: uniform [a, b], loguniform [a, b] (0 < a < b),
    normal [mu, sigma] or choice [v1, v2, ...] (equally likely)."""

    name: str
    args: tuple

    NAMES = ("uniform", "loguniform", "normal", "choice")

    def draw(self, rng: np.random.Generator, n: int) -> list:
        a = self.args
        if self.name == "uniform":
            x = rng.uniform(a[0], a[1], n)
        elif self.name == "loguniform":
            x = np.exp(rng.uniform(math.log(a[0]), math.log(a[1]), n))
        elif self.name == "normal":
            x = rng.normal(a[0], a[1], n)
        else:
            return [a[i] for i in rng.integers(0, len(a), n)]
        return [float(v) for v in x]

    def __str__(self):
        return f"{self.name}{list(self.args)}"


@dataclass
class SweepSpec:
    """A checked sweep spec (`load_spec`). Design keys are `instance.variable` (as `--set`
    takes them), `step`, `algorithm`; `fixed` holds the [set] overrides of every point."""

    path: Optional[Path]
    kind: str
    scenario: str                              # a shipped name, or the .ssp path
    ssp_path: Optional[Path]                   # the .ssp file when the scenario is one
    stop_time: Optional[float]                 # None for the stable-step kind
    step: Optional[float]                      # co-simulation only
    algorithm: Optional[str]                   # co-simulation and stable-step
    window: Optional[Tuple[float, float]]      # metric window (not for stable-step)
    output_interval: Optional[float]           # monolithic only
    fixed: Dict[str, object] = field(default_factory=dict)
    points: List[Dict[str, object]] = field(default_factory=list)
    grid: Dict[str, list] = field(default_factory=dict)
    random: Dict[str, Distribution] = field(default_factory=dict)
    samples: int = 0
    seed: Optional[int] = None
    follow: Dict[str, str] = field(default_factory=dict)
    description: str = ""
    kinds: Dict[str, Dict[str, str]] = field(default_factory=dict, repr=False)   # inst -> var -> kind

    @property
    def columns(self) -> List[str]:
        """The design keys, as the results table's first columns: points, grid, random, follow."""
        keys = list(self.points[0]) if self.points else []
        return keys + list(self.grid) + list(self.random) + list(self.follow)

    @property
    def name(self) -> str:
        return self.path.stem if self.path is not None else "sweep"


@dataclass(frozen=True)
class Point:
    """One point of the design: its key values (design order) and its random sample index."""

    index: int
    values: Dict[str, object]
    sample: Optional[int] = None


def _read_toml(path: Path) -> dict:
    try:
        import tomllib
    except ModuleNotFoundError:         # Python < 3.11
        import tomli as tomllib
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise SweepSpecError(f"sweep spec {path} not found") from None
    except UnicodeDecodeError as exc:      # TOML is UTF-8
        raise SweepSpecError(f"{path}: not valid TOML: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at "
                             f"offset {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepSpecError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:                 # a folder, no permission
        raise SweepSpecError(f"sweep spec {path} cannot be read: {exc.strerror or exc}") from None


def _flatten(table: Mapping, where: str, leaf=lambda v: not isinstance(v, dict), prefix: str = "") -> Dict[str, object]:
    """{"actuator": {"b_r1": v}} -> {"actuator.b_r1": v}: TOML reads an unquoted dotted key as
    nested tables, so both spellings mean the same key."""
    out = {}
    for k, v in table.items():
        name = f"{prefix}{k}"
        if leaf(v):
            out[name] = v
        elif isinstance(v, dict):
            out.update(_flatten(v, where, leaf, name + "."))
        else:
            raise SweepSpecError(f"{where}: {name!r} = {v!r}: not a value")
    return out


def _is_distribution(v) -> bool:
    return isinstance(v, dict) and len(v) >= 1 and set(v) <= set(Distribution.NAMES)


def _suggest(name: str, options: Iterable[str]) -> str:
    close = difflib.get_close_matches(name, list(options), n=3)
    return f" (did you mean {', '.join(map(repr, close))}?)" if close else ""


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


class _Checker:
    """Checks design keys and values against the system's parameters and the kind."""

    def __init__(self, where: str, kind: str, kinds: Dict[str, Dict[str, str]], stop_time: Optional[float],
                 test_hooks: bool):
        self.where, self.kind, self.kinds, self.stop_time, self.test_hooks = where, kind, kinds, stop_time, test_hooks

    def key(self, table: str, key: str) -> str:
        """The parameter kind of `key` ("real", "integer", "boolean") or the special key."""
        w = f"{self.where}: [{table}] {key!r}"
        if key == TEST_CRASH_KEY and self.test_hooks:
            return "crash"
        if key in SPECIAL_KEYS:
            if table in ("set", "random"):
                raise SweepSpecError(f"{w}: {key!r} cannot be in [{table}] (set it at the top, or list it in "
                                     f"[grid] or [[points]])")
            if key == "step" and self.kind != "cosimulation":
                raise SweepSpecError(f"{w}: a {self.kind} run has no communication step")
            if key == "algorithm" and self.kind == "monolithic":
                raise SweepSpecError(f"{w}: a monolithic run has no master algorithm")
            return key
        if "." not in key:
            raise SweepSpecError(f"{w}: expected instance.variable (as --set takes it), 'step' or 'algorithm'")
        inst, var = key.split(".", 1)
        if inst not in self.kinds:
            raise SweepSpecError(f"{w}: no instance {inst!r} (instances: {', '.join(self.kinds)})"
                                 + _suggest(inst, self.kinds))
        if var not in self.kinds[inst]:
            raise SweepSpecError(f"{w}: {inst} has no parameter {var!r}" + _suggest(var, self.kinds[inst]))
        return self.kinds[inst][var]

    def value(self, table: str, key: str, kind: str, v):
        """`v` as the point will set it: a parameter's value typed by the one check of every
        override (orchestrator/system.py `check_value`), a special key's value checked here."""
        w = f"{self.where}: [{table}] {key!r} = {v!r}"
        if kind in KIND_NAMES:
            inst, var = key.split(".", 1)
            try:
                return check_value(inst, var, v, kind)
            except SystemSpecError as exc:
                raise SweepSpecError(f"{w}: {exc}") from None
        ok = {"algorithm": v in ALGORITHMS,
              "crash": v in TEST_CRASH_MODES,
              "step": _number(v) and v > 0}.get(kind, False)
        if not ok:
            want = {"algorithm": f"one of {', '.join(ALGORITHMS)}", "crash": f"one of {TEST_CRASH_MODES}",
                    "step": "a step > 0 in s"}.get(kind, f"a {kind} value")
            raise SweepSpecError(f"{w}: must be {want}")
        if kind == "step" and self.stop_time is not None:
            n = self.stop_time / v
            if abs(n - round(n)) > 1e-9 * max(1.0, n):
                raise SweepSpecError(f"{w}: does not divide stop_time {self.stop_time:g} ({n:.6g} steps)")
        return v


def load_spec(path, overrides: Optional[Mapping] = None) -> SweepSpec:
    """Read and check a sweep spec (module docstring, docs/sweeps.md). `overrides` replaces
    top-level entries (tests). Relative .ssp paths are relative to the spec's folder."""
    path = Path(path)
    raw = _read_toml(path)
    raw.update(overrides or {})
    return parse_spec(raw, path)


def parse_spec(raw: Mapping, path: Optional[Path] = None) -> SweepSpec:
    """Check a spec given as a dict (as TOML reads it)."""
    from . import scenarios
    where = str(path) if path is not None else "sweep spec"
    unknown = [k for k in raw if k not in TOP_KEYS]
    if unknown:
        raise SweepSpecError(f"{where}: unknown key {unknown[0]!r}{_suggest(unknown[0], TOP_KEYS)}; "
                             f"known: {', '.join(TOP_KEYS)}")
    kind = raw.get("kind", "cosimulation")
    if kind not in KINDS:
        raise SweepSpecError(f"{where}: kind = {kind!r}: must be one of {', '.join(KINDS)}")
    scenario = raw.get("scenario")
    if not isinstance(scenario, str) or not scenario:
        raise SweepSpecError(f"{where}: scenario: required, a shipped scenario ({', '.join(scenarios.SCENARIOS)}) "
                             f"or an .ssp file")
    ssp_path = system = None
    if scenario.endswith(".ssp"):
        if kind != "cosimulation":
            raise SweepSpecError(f"{where}: scenario = {scenario!r}: the {kind} kind runs the pure models of a "
                                 f"shipped scenario ({', '.join(scenarios.SCENARIOS)}), not an .ssp file")
        ssp_path = Path(scenario)
        if not ssp_path.is_absolute() and path is not None:
            ssp_path = path.parent / ssp_path
        try:
            system = scenarios.load(str(ssp_path), ssp_path.parent)
        except SystemSpecError as exc:
            raise SweepSpecError(f"{where}: scenario = {scenario!r}: {exc}") from None
        kinds = system.parameter_kinds()
    elif scenario in scenarios.SCENARIOS:
        from .loop import parameter_kinds
        kinds = parameter_kinds()
    else:
        raise SweepSpecError(f"{where}: scenario = {scenario!r}: not a shipped scenario "
                             f"({', '.join(scenarios.SCENARIOS)}) nor an .ssp file"
                             + _suggest(scenario, scenarios.SCENARIOS))

    def number(key, positive=True):
        v = raw.get(key)
        if v is None:
            return None
        if not _number(v) or (positive and v <= 0):
            raise SweepSpecError(f"{where}: {key} = {v!r}: must be a number{' > 0' if positive else ''}")
        return float(v)

    def refuse(keys):
        for k in keys:
            if k in raw:
                raise SweepSpecError(f"{where}: {k}: not used by the {kind} kind")

    stop = step = algorithm = window = interval = None
    if kind == "stable-step":
        refuse(("stop_time", "step", "window", "output_interval"))
    else:
        stop = number("stop_time")
        if stop is None:
            stop = system.stop_time if system is not None else scenarios.SCENARIOS[scenario].stop_time
        w = raw.get("window")
        if w is None:
            window = (max(0.0, stop - 2.0), stop)
        elif (isinstance(w, list) and len(w) == 2 and all(map(_number, w)) and 0 <= w[0] < w[1] <= stop + 1e-12):
            window = (float(w[0]), float(w[1]))
        else:
            raise SweepSpecError(f"{where}: window = {w!r}: must be [t0, t1] with 0 <= t0 < t1 <= stop_time ({stop:g})")
    if kind == "cosimulation":
        refuse(("output_interval",))
        step = number("step")
        if step is None:
            step = scenarios.SCENARIOS[scenario].step if system is None else 1e-3
    if kind == "monolithic":
        refuse(("step", "algorithm"))
        interval = number("output_interval") or DEFAULT_OUTPUT_INTERVAL
        if interval > window[1] - window[0]:
            raise SweepSpecError(f"{where}: output_interval = {interval:g}: longer than the window {list(window)}")
    else:
        algorithm = raw.get("algorithm", "gauss-seidel")
        if algorithm not in ALGORITHMS:
            raise SweepSpecError(f"{where}: algorithm = {algorithm!r}: must be one of {', '.join(ALGORITHMS)}")

    hooks = bool(os.environ.get(TEST_HOOK_ENV)) and Path(os.environ[TEST_HOOK_ENV]).is_dir()
    check = _Checker(where, kind, kinds, stop, hooks)
    if kind == "cosimulation":
        check.value("top level", "step", "step", step)
    spec = SweepSpec(path, kind, scenario, ssp_path, stop, step, algorithm, window, interval,
                     description=str(raw.get("description", "")), kinds=kinds)
    seen: Dict[str, str] = {}

    def claim(key, table):
        if key in seen:
            raise SweepSpecError(f"{where}: {key!r} is in both [{seen[key]}] and [{table}]")
        seen[key] = table

    for key, v in _flatten(_table(raw, "set", where), f"{where}: [set]").items():
        claim(key, "set")
        spec.fixed[key] = check.value("set", key, check.key("set", key), v)

    points = raw.get("points", [])
    if not isinstance(points, list) or not all(isinstance(p, dict) for p in points):
        raise SweepSpecError(f"{where}: points: must be an array of tables ([[points]] or points = [{{...}}, ...])")
    for i, p in enumerate(points):
        flat = _flatten(p, f"{where}: points[{i}]")
        if not flat:
            raise SweepSpecError(f"{where}: points[{i}]: empty")
        if spec.points and list(flat) != list(spec.points[0]):
            raise SweepSpecError(f"{where}: points[{i}] has keys {sorted(flat)}, points[0] has "
                                 f"{sorted(spec.points[0])}: every point must set the same keys")
        for key, v in flat.items():
            if i == 0:
                claim(key, "points")
            flat[key] = check.value(f"points[{i}]", key, check.key("points", key), v)
        spec.points.append(flat)

    for key, values in _flatten(_table(raw, "grid", where), f"{where}: [grid]").items():
        claim(key, "grid")
        kind_ = check.key("grid", key)
        if not isinstance(values, list) or not values:
            raise SweepSpecError(f"{where}: [grid] {key!r} = {values!r}: must be a non-empty list of values")
        spec.grid[key] = [check.value("grid", key, kind_, v) for v in values]

    # a distribution is an inline table of lists ({ uniform = [a, b] }); a table of tables is an
    # instance's table ([random.actuator])
    rnd = _flatten(_table(raw, "random", where), f"{where}: [random]",
                   leaf=lambda v: not isinstance(v, dict) or not any(isinstance(x, dict) for x in v.values()))
    if rnd:
        samples, seed = rnd.pop("samples", None), rnd.pop("seed", None)
        if not isinstance(samples, int) or isinstance(samples, bool) or samples < 1:
            raise SweepSpecError(f"{where}: [random] samples = {samples!r}: required, an integer >= 1")
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise SweepSpecError(f"{where}: [random] seed = {seed!r}: required, an integer >= 0 (it makes the "
                                 f"design reproducible)")
        if not rnd:
            raise SweepSpecError(f"{where}: [random] has samples and seed but no key to draw")
        spec.samples, spec.seed = samples, seed
        for key, d in rnd.items():
            claim(key, "random")
            kind_ = check.key("random", key)
            spec.random[key] = _distribution(where, key, d, kind_, check)

    for key, source in _flatten(_table(raw, "follow", where), f"{where}: [follow]").items():
        claim(key, "follow")
        kind_ = check.key("follow", key)
        if kind_ in SPECIAL_KEYS:
            raise SweepSpecError(f"{where}: [follow] {key!r}: only a parameter can follow another key")
        design_keys = list(spec.points[0] if spec.points else []) + list(spec.grid) + list(spec.random)
        if source not in design_keys:
            raise SweepSpecError(f"{where}: [follow] {key!r} = {source!r}: not a key of [grid], [random] or "
                                 f"[[points]]" + _suggest(str(source), design_keys))
        if source in spec.random:
            d = spec.random[source]
            if kind_ != "real" and d.name != "choice":
                raise SweepSpecError(f"{where}: [follow] {key!r} is {kind_}: it cannot follow {source!r} ~ {d}")
            values = list(d.args) if d.name == "choice" else []
        else:
            values = spec.grid.get(source) or [p[source] for p in spec.points]
        for v in values:
            check.value("follow", key, kind_, v)
        spec.follow[key] = source
    for key in SPECIAL_KEYS:
        if key in raw and key in spec.columns:
            raise SweepSpecError(f"{where}: {key} is given at the top and as a design key: one or the other")
    return spec


def _table(raw: Mapping, name: str, where: str) -> dict:
    t = raw.get(name, {})
    if not isinstance(t, dict):
        raise SweepSpecError(f"{where}: {name}: must be a table ([{name}])")
    return t


def _distribution(where: str, key: str, d, kind: str, check: _Checker) -> Distribution:
    w = f"{where}: [random] {key!r} = {d!r}"
    if not _is_distribution(d) or len(d) != 1:
        raise SweepSpecError(f"{w}: must be one distribution, {{ uniform = [a, b] }}, {{ loguniform = [a, b] }}, "
                             f"{{ normal = [mu, sigma] }} or {{ choice = [v1, v2, ...] }}"
                             + (_suggest(next(iter(d)), Distribution.NAMES) if isinstance(d, dict) and d else ""))
    name, args = next(iter(d.items()))
    if not isinstance(args, list) or not args:
        raise SweepSpecError(f"{w}: the {name} parameters must be a list")
    if name == "choice":
        return Distribution(name, tuple(check.value("random", key, kind, v) for v in args))
    if kind != "real":
        raise SweepSpecError(f"{w}: {key} is {'an' if kind == 'integer' else 'a'} {kind} parameter: draw it "
                             f"with {{ choice = [...] }}")
    if len(args) != 2 or not all(map(_number, args)):
        raise SweepSpecError(f"{w}: {name} takes two numbers")
    a, b = map(float, args)
    if name == "uniform" and not a < b:
        raise SweepSpecError(f"{w}: uniform [a, b] needs a < b")
    if name == "loguniform" and not 0 < a < b:
        raise SweepSpecError(f"{w}: loguniform [a, b] needs 0 < a < b")
    if name == "normal" and not b > 0:
        raise SweepSpecError(f"{w}: normal [mu, sigma] needs sigma > 0")
    return Distribution(name, (a, b))


def design(spec: SweepSpec) -> List[Point]:
    """The points: for each random sample (outermost, so that a sample's grid variants finish
    together), each explicit point, each grid combination (last key fastest). Each random key
    draws from its own stream seeded by (seed, the key's CRC32): adding or removing a key leaves
    the other keys' draws unchanged."""
    draws = {}
    for key, dist in spec.random.items():
        rng = np.random.default_rng(np.random.SeedSequence([spec.seed, zlib.crc32(key.encode())]))
        draws[key] = dist.draw(rng, spec.samples)
    samples = range(spec.samples) if spec.random else [None]
    out = []
    for s in samples:
        for p in spec.points or [{}]:
            for combo in itertools.product(*spec.grid.values()):
                values = dict(p)
                values.update(zip(spec.grid, combo))
                if s is not None:
                    values.update({k: draws[k][s] for k in spec.random})
                values.update({k: values[src] for k, src in spec.follow.items()})
                out.append(Point(len(out), values, s))
    return out


# ==== evaluation: from here to the end marker the code runs on the workers; its text is part ====
# ==== of the code version (the cache key), the rest of this file is not.                    ====
RECORD = ([f"reference.qd{i}" for i in range(len(COORDS))] + [f"plant.{c}" for c in COORDS]
          + [f"plant.{n}" for n in FLEX] + ["plant.energy"] + [f"actuator.tau{i}" for i in range(len(COORDS))])
_DIVERGED = re.compile(r"diverged|not finite|must be finite|beyond the small-deflection bound")
_SYSTEMS: Dict[str, tuple] = {}           # SSP sha256 -> (SystemSpec, parameter names, plant), per process
_SSP_DIR: List[Path] = []
# pythonfmu runs the FMUs of a process in one interpreter: one co-simulation at a time per
# process, should a worker have been started with several threads.
_FMU_LOCK = threading.Lock()


def metric_columns(kind: str) -> List[str]:
    """The metric columns of the results table for a kind of run."""
    if kind == "stable-step":
        return ["stable_step", "rho_below", "rho_above"]
    return ([f"e_max_{c}" for c in COORDS] + [f"e_rms_{c}" for c in COORDS] + [f"peak_{n}" for n in FLEX]
            + [f"tau_max{i}" for i in range(len(COORDS))] + ["energy_residual", "diverged", "t_end"])


def trajectory_metrics(t: np.ndarray, e: np.ndarray, flex: np.ndarray, tau: np.ndarray, balance: np.ndarray,
                       window: Sequence[float]) -> dict:
    """The metrics of one run (docs/sweeps.md): e = q - q_d (n, 3), flex the modal coordinates and
    chi (n, len(FLEX)) in FLEX order, tau the applied torques (n, 3), balance E(t) - E(0) - W(t).
    Window metrics (max |e|, RMS e, as orchestrator/report.py over [18, 20] s) are NaN when the
    run did not reach the window's end; peaks are over what was run."""
    t0, t1 = window
    out = {}
    covered = t.size > 0 and t[-1] >= t1 - 1e-9
    sel = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
    for i, c in enumerate(COORDS):
        ok = covered and sel.any()
        out[f"e_max_{c}"] = float(np.max(np.abs(e[sel, i]))) if ok else math.nan
        out[f"e_rms_{c}"] = float(np.sqrt(np.mean(e[sel, i] ** 2))) if ok else math.nan
    for j, n in enumerate(FLEX):
        out[f"peak_{n}"] = float(np.max(np.abs(flex[:, j]))) if t.size else math.nan
    for i in range(len(COORDS)):
        out[f"tau_max{i}"] = float(np.max(np.abs(tau[:, i]))) if t.size else math.nan
    out["energy_residual"] = float(np.max(np.abs(balance))) if t.size else math.nan
    out["t_end"] = float(t[-1]) if t.size else math.nan
    return out


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 600 else text[:597] + "..."


def _system(ssp: bytes, sha: str, overrides: Sequence[str]):
    """The SystemSpec of the SSP bytes with the overrides applied. The SSP is written once per
    worker process to a private folder and read once (read_ssp unpacks its FMUs into a private
    temporary folder of their own, kept while the cached system lives: the process's life); its
    parameter kinds are read once too."""
    from .system import apply_overrides
    if sha not in _SYSTEMS:
        import atexit
        import shutil
        import tempfile
        from . import scenarios
        if not _SSP_DIR:
            _SSP_DIR.append(Path(tempfile.mkdtemp(prefix="spacerobot-sweep-")))
            atexit.register(shutil.rmtree, _SSP_DIR[0], True)
        path = _SSP_DIR[0] / f"{sha[:16]}.ssp"
        path.write_bytes(ssp)
        system = scenarios.load(str(path), _SSP_DIR[0])
        _SYSTEMS[sha] = (system, system.parameter_kinds(), system.plant_instance())
    system, kinds, plant = _SYSTEMS[sha]
    return replace(system, parameters=apply_overrides(system.parameters, overrides, kinds, plant))


def _cosimulation(task: dict, ssp: bytes) -> dict:
    from .master import CoSimulation, CoSimulationError
    spec = _system(ssp, task["ssp_sha"], task["overrides"])
    sim = CoSimulation(spec, task["step"], task["stop_time"], algorithm=task["algorithm"], record=RECORD,
                       decimation=1, quiet=True)
    error = None
    with _FMU_LOCK:
        try:
            r = sim.run()
        except CoSimulationError as exc:
            error, r = exc, exc.results
    out = {"status": "ok", "error": "", "diverged": False}
    if error is not None:
        out.update(status="failed", error=_one_line(error),
                   diverged=error.function == "fmi2DoStep" and bool(_DIVERGED.search(str(error))))
    if r is None or not len(r.time):
        return out
    n = len(COORDS)
    q = np.column_stack([r[f"plant.{c}"] for c in COORDS])
    e = q - np.column_stack([r[f"reference.qd{i}"] for i in range(n)])
    tau = np.column_stack([r[f"actuator.tau{i}"] for i in range(n)])
    # Each torque recorded at t_k is the plant's input held over [t_k, t_k+1] (both algorithms),
    # so the work over a step is exactly tau_k . (q_k+1 - q_k): recorded at every step.
    work = np.concatenate([[0.0], np.cumsum(np.sum(tau[:-1] * np.diff(q, axis=0), axis=1))])
    energy = r["plant.energy"]
    flex = np.column_stack([r[f"plant.{m}"] for m in FLEX])
    out.update(trajectory_metrics(r.time, e, flex, tau, energy - energy[0] - work, task["window"]))
    return out


def _monolithic(task: dict) -> dict:
    from . import loop as closed_loop
    from .monolithic import MonolithicConfig, simulate
    name, overrides = task["scenario"], task["overrides"]
    comps = closed_loop.components(closed_loop.scenario_parameters(name, overrides))
    cfg = MonolithicConfig.from_scenario(name, overrides, t_end=task["stop_time"],
                                         output_interval=task["output_interval"])
    r = simulate(cfg)
    out = {"status": "ok", "error": "", "diverged": False}
    # The plant FMU's divergence check (plant/setup.py bounds) on the samples: beyond them the
    # small-deflection model is invalid, and the FMU would have refused the step.
    y = np.hstack([r.x, r.v])
    bounds = comps.plant.state_bound
    bad = ~(np.abs(y) < bounds)
    n = len(r.t)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        names = comps.layout.names()
        var = names[j] if j < len(names) else "d" + names[j - len(names)]
        out.update(status="failed", diverged=True,
                   error=f"{var}={y[k, j]:.4g} at t={r.t[k]:.6g}: beyond the plant's bound {bounds[j]:.3g} "
                         f"(monolithic reference: the closed loop has diverged)")
        n = k
    elif not r.success:
        out.update(status="failed", error=f"monolithic solver stopped at t={r.t[-1] if n else 0.0:.6g}: {r.message}")
    balance = r.energy - r.energy[:1] - r.work
    out.update(trajectory_metrics(r.t[:n], r.error[:n], r.delta[:n], r.tau[:n], balance[:n], task["window"]))
    return out


def _stable_step(task: dict) -> dict:
    from .stability import stable_step
    res = stable_step(task["scenario"], task["algorithm"], overrides=task["overrides"] or None)
    nan = lambda x: math.nan if x is None else float(x)
    return {"status": "ok", "error": "", "stable_step": float(res["step"]),
            "rho_below": nan(res["rho_below"]), "rho_above": nan(res["rho_above"])}


def _test_hook(task: dict) -> None:
    """The `_test.crash` design key (tests only): exit this worker process abruptly, always or
    on the first attempt; refused unless TEST_HOOK_ENV names a folder on this worker too."""
    mode = task.get("crash", "none")
    if mode == "none":
        return
    folder = os.environ.get(TEST_HOOK_ENV, "")
    if not folder or not Path(folder).is_dir():
        raise RuntimeError(f"{TEST_CRASH_KEY} = {mode!r} but {TEST_HOOK_ENV} names no folder on this worker")
    if mode == "once":
        marker = Path(folder) / f"crashed-{task['key']}"
        if marker.exists():
            return
        marker.touch()
    os._exit(TEST_CRASH_STATUS)


def evaluate(task: dict, ssp: Optional[bytes] = None) -> dict:
    """One point on a worker: {status, error, wall_s, metrics...}. A point's own failure (bad
    parameter, FMU error, divergence, solver failure) is its row, never an exception. Raises
    only when this worker cannot evaluate the point as the client asked (other project code, a
    test hook it does not enable): an engine failure, which the client does not cache."""
    _test_hook(task)
    mine = worker_code_version()
    if mine != task["code"]:
        raise RuntimeError(f"this worker runs other project code (version {mine}) than the client "
                           f"({task['code']}): install the same project on every worker, and restart "
                           f"long-lived workers after changing the code")
    t0 = time.perf_counter()
    run = {"cosimulation": lambda: _cosimulation(task, ssp), "monolithic": lambda: _monolithic(task),
           "stable-step": lambda: _stable_step(task)}[task["kind"]]
    try:
        row = run()
    except Exception as exc:
        row = {"status": "failed", "error": _one_line(exc)}
    return {**empty_row(task["kind"]), **row, "wall_s": time.perf_counter() - t0}


def empty_row(kind: str) -> dict:
    """A row without results: NaN metrics (`diverged` false)."""
    row = {c: math.nan for c in metric_columns(kind)}
    if "diverged" in row:
        row["diverged"] = False
    return row
# ==== end of the evaluation section ====


# ============================================================================== versions, keys
_CODE_PACKAGES = ("plant", "controllers", "fmus", "orchestrator")
_CODE_SUFFIXES = (".py", ".c", ".h", ".ssd")
# Modules that cannot change a point's result (the command line, figures, external hosts).
_PRESENTATION = ("orchestrator/cli.py", "orchestrator/plots.py", "orchestrator/hosts.py")
_EVALUATION = re.compile(r"^# ==== evaluation:.*?^# ==== end of the evaluation section ====$", re.S | re.M)
_worker_code: Dict[str, str] = {}


def code_version() -> str:
    """A hash of the sources that decide a point's result, as they are on disk now (a dirty tree
    counts): every .py, .c, .h, .ssd file of plant/, controllers/, fmus/, orchestrator/, except
    the presentation modules and, of this file, everything outside the evaluation section."""
    h = hashlib.sha256()
    for pkg in _CODE_PACKAGES:
        for p in sorted((REPO / pkg).rglob("*")):
            rel = p.relative_to(REPO).as_posix()
            if p.suffix not in _CODE_SUFFIXES or "__pycache__" in p.parts or rel in _PRESENTATION:
                continue
            data = p.read_bytes()
            if rel == "orchestrator/sweep.py":
                m = _EVALUATION.search(data.decode())
                data = m.group(0).encode() if m else data
            h.update(rel.encode() + b"\0" + hashlib.sha256(data).digest())
    return h.hexdigest()[:16]


def worker_code_version() -> str:
    """The code version of this process, taken at its first point (when the evaluation imports
    the models): a worker keeps the code it imported, whatever changes on disk later."""
    if "v" not in _worker_code:
        _worker_code["v"] = code_version()
    return _worker_code["v"]


def ssp_version(data: bytes) -> str:
    """A hash of an SSP's content: every member (the FMUs' members recursively) as it is, zip
    timestamps aside (a build is reproducible, fmus/build.py: a rebuild of the same sources
    gives the same bytes, GUID included)."""
    h = hashlib.sha256()

    def visit(blob: bytes):
        with zipfile.ZipFile(io.BytesIO(blob)) as zf:
            for name in sorted(zf.namelist()):
                content = zf.read(name)
                h.update(name.encode() + b"\0")
                if name.endswith(".fmu"):
                    visit(content)
                else:
                    h.update(content)
    visit(data)
    return h.hexdigest()[:16]


def _format(kind: str, v) -> str:
    if kind == "boolean":
        return "true" if v else "false"
    if kind == "integer":
        return str(int(v))
    return repr(float(v))


def make_task(spec: SweepSpec, point: Point, code: str, fmu: Optional[str], ssp_sha: Optional[str]) -> dict:
    """The worker's task for a point: plain data, and its cache key."""
    values = {**spec.fixed, **point.values}
    overrides, step, algorithm, crash = [], spec.step, spec.algorithm, "none"
    for key, v in values.items():
        if key == "step":
            step = float(v)
        elif key == "algorithm":
            algorithm = v
        elif key == TEST_CRASH_KEY:
            crash = v
        else:
            inst, var = key.split(".", 1)
            overrides.append(f"{key}={_format(spec.kinds[inst][var], v)}")
    task = {"kind": spec.kind, "scenario": spec.scenario if spec.ssp_path is None else None, "overrides": overrides,
            "step": step, "algorithm": algorithm, "stop_time": spec.stop_time,
            "window": list(spec.window) if spec.window else None, "output_interval": spec.output_interval,
            "crash": crash, "fmu": fmu}
    task["key"] = hashlib.sha256(json.dumps({**task, "code": code}, sort_keys=True).encode()).hexdigest()[:20]
    task.update(code=code, ssp_sha=ssp_sha)
    return task


# ============================================================================== the engine
@dataclass
class SweepOutcome:
    """What `run_sweep` did: the table (pandas), where it is, the counts (points are rows;
    computed and reused count distinct points) and the files written."""

    table: object
    out_dir: Path
    total: int
    computed: int
    reused: int
    failed: int
    engine_failed: int
    wall_s: float
    interrupted: bool = False
    cluster: str = ""
    versions: str = ""
    figures: List[Path] = field(default_factory=list)

    @property
    def done(self) -> int:
        return int(self.table["status"].isin(("ok", "failed")).sum())


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep, after the finished points were saved and the tables written."""

    def __init__(self, outcome: SweepOutcome):
        super().__init__(f"interrupted: {outcome.done} of {outcome.total} points done, saved in {outcome.out_dir}; "
                         f"run the same command again to finish")
        self.outcome = outcome


class Progress:
    """Points done / failed / total, the rate and the ETA: one updating line on a terminal,
    a plain line every ~5 % or 30 s otherwise."""

    def __init__(self, total: int, reused: int, stream=None, enabled: bool = True):
        self.total, self.reused, self.done, self.failed = total, reused, reused, 0
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = self.last = time.perf_counter()
        self.step = max(1, (total - reused) // 20)
        self.computed = 0

    def update(self, failed: bool) -> None:
        self.done += 1
        self.computed += 1
        self.failed += bool(failed)
        now = time.perf_counter()
        if not self.enabled:
            return
        if self.tty or self.computed % self.step == 0 or now - self.last > 30 or self.done == self.total:
            self.last = now
            self._print(now)

    def line(self, now: Optional[float] = None) -> str:
        el = (now or time.perf_counter()) - self.t0
        rate = self.computed / el * 60 if el > 0 else 0.0
        left = self.total - self.done
        eta = f", ETA {_duration(left / rate * 60)}" if rate > 0 and left else ""
        return (f"sweep: {self.done}/{self.total} done ({self.failed} failed, {self.reused} reused), "
                f"{rate:.1f} points/min{eta}")

    def _print(self, now):
        if self.tty:
            self.stream.write("\r\033[K" + self.line(now))
            if self.done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(self.line(now) + "\n")
        self.stream.flush()

    def close(self):
        if self.enabled and self.tty and self.done != self.total:
            self.stream.write("\n")
            self.stream.flush()


def _duration(s: float) -> str:
    return f"{s:.0f} s" if s < 120 else (f"{s / 60:.0f} min" if s < 7200 else f"{s / 3600:.1f} h")


def default_workers() -> int:
    """One worker process per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


# A Dask handshake is a small dict (compression, python version, pickle protocol): a few hundred
# bytes. A first message declaring more is not Dask (Dask itself would allocate whatever a
# garbage length says: 3 EiB for an HTTP server's reply).
HANDSHAKE_MAX_BYTES = 1 << 16


def probe_scheduler(address: str, timeout: float) -> None:
    """Check that a Dask comm answers at a tcp:// `address` within `timeout` s, before any Dask
    code reads from it: connect (retrying a refused connection until the deadline, as Dask does
    while a scheduler starts), read the handshake that a Dask listener sends first (8-byte
    length, frames, msgpack) with the size bounded by HANDSHAKE_MAX_BYTES, and check it is one.
    A SweepEngineError in one line otherwise. Other schemes (tls://, ucx://, ...) are not
    probed: Dask's own connect timeout is all they get."""
    import socket
    import struct
    if not address.startswith("tcp://"):
        return
    hostport = address[len("tcp://"):].rstrip("/")
    host, _, port_text = hostport.rpartition(":")
    host = host.strip("[]")
    try:
        port = int(port_text)
    except ValueError:
        raise SweepEngineError(f"cannot reach the Dask scheduler at {address}: expected tcp://host:port") from None
    deadline = time.monotonic() + timeout
    fail = lambda why: SweepEngineError(f"cannot reach the Dask scheduler at {address}: {why}")
    while True:
        try:
            sock = socket.create_connection((host, port), timeout=max(0.05, deadline - time.monotonic()))
            break
        except ConnectionRefusedError as exc:
            if time.monotonic() + 0.2 > deadline:
                raise fail(f"connection refused for {timeout:g} s ({exc.strerror or exc})") from None
            time.sleep(0.2)
        except OSError as exc:       # unresolvable host, unreachable network, connect timeout
            raise fail(f"{exc.strerror or type(exc).__name__} (within {timeout:g} s)") from None

    def read(n: int) -> bytes:
        data = b""
        while len(data) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise socket.timeout
            sock.settimeout(left)
            chunk = sock.recv(n - len(data))
            if not chunk:
                raise fail(f"it closed the connection without a Dask handshake (is it a Dask scheduler?)")
            data += chunk
        return data

    with sock:
        try:
            (size,) = struct.unpack("Q", read(8))
            if not 0 < size <= HANDSHAKE_MAX_BYTES:
                raise fail(f"it does not speak Dask's protocol (its first message declares {size} bytes; a Dask "
                           f"handshake has at most {HANDSHAKE_MAX_BYTES})")
            body = read(size)
        except socket.timeout:
            raise fail(f"no Dask handshake within {timeout:g} s (is it a Dask scheduler?)") from None
        except OSError as exc:
            raise fail(f"{exc.strerror or type(exc).__name__} while waiting for its handshake") from None
    try:
        from distributed.protocol.core import loads
        from distributed.protocol.utils import unpack_frames
        frames, more = unpack_frames(body, partial=True)
        info = loads(frames, deserialize=False) if not more else None
    except Exception:                # anything that does not parse is not Dask
        info = None
    if not (isinstance(info, dict) and "pickle-protocol" in info):
        raise fail("it does not speak Dask's protocol (its first message is not a Dask handshake)")


@contextlib.contextmanager
def connect(workers: Optional[int] = None, scheduler: Optional[str] = None, timeout: str = "10s"):
    """A dask Client: to the running cluster at `scheduler` (SweepEngineError if it cannot be
    reached, or does not answer as a Dask scheduler, within `timeout`: `probe_scheduler`), or to
    a new LocalCluster of `workers` single-threaded worker processes (default: one per core)."""
    import logging

    import dask
    from distributed import Client, LocalCluster
    # Dask's statistical profiler samples each task's Python stack every 10 ms: 10 % of a
    # monolithic point's time here (benchmarks/bench_sweep.py). Off for our local workers.
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
                          "distributed.worker.profile.enabled": False}):
        if scheduler:
            from dask.utils import parse_timedelta
            probe_scheduler(scheduler, parse_timedelta(timeout, default="seconds"))
            try:
                client = Client(scheduler, timeout=timeout)
            except OSError as exc:              # refused, unreachable, timed out
                raise SweepEngineError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
            with client:
                yield client
        else:
            n = workers or default_workers()
            # silence_logs: the points record what failed (worker deaths included); the engine's
            # own log lines would only interleave with the progress line.
            with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                              silence_logs=logging.CRITICAL) as cluster, Client(cluster) as client:
                client.register_plugin(_leave_ctrl_c_to_the_client())
                yield client


def _leave_ctrl_c_to_the_client():
    """A worker plugin for our local clusters: Ctrl-C reaches the whole process group, and the
    client handles it (saves the finished points, shuts the cluster down), so a worker process
    ignores it instead of dying with a traceback. Workers of a cluster given by address are not
    touched. (Defined on demand: importing distributed costs every `spacerobot` command.)"""
    from distributed.diagnostics.plugin import WorkerPlugin

    class LeaveCtrlCToTheClient(WorkerPlugin):
        name = "spacerobot-sweep-ignore-sigint"

        def setup(self, worker):
            import signal
            signal.signal(signal.SIGINT, signal.SIG_IGN)
    return LeaveCtrlCToTheClient()


def _cluster_text(client) -> str:
    info = client.scheduler_info()
    workers = info.get("workers", {})
    threads = sum(w.get("nthreads", 1) for w in workers.values())
    try:
        allowed = client.run_on_scheduler(lambda dask_scheduler: dask_scheduler.allowed_failures)
    except Exception:                       # a scheduler that refuses run_on_scheduler
        allowed = "?"
    return (f"{info.get('address', '?')}: {len(workers)} worker processes, {threads} threads; a point whose "
            f"worker dies is retried {allowed} time(s)")


def _load_cached(cache: Path, key: str) -> Optional[dict]:
    p = cache / f"{key}.json"
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())["row"]
    except (ValueError, KeyError, OSError):      # a torn or foreign file: compute the point again
        return None


def _save(cache: Path, key: str, task: dict, row: dict) -> None:
    tmp = cache / f".{key}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps({"key": key, "task": task, "row": row}, default=str))
    os.replace(tmp, cache / f"{key}.json")


def resolve_ssp(spec: SweepSpec, build_dir: Path, build_fmus: bool) -> Optional[Path]:
    """The .ssp a co-simulation sweep runs: the spec's file, or the shipped scenario's packed
    SSP in build_dir/ssp (built first unless build_fmus is False)."""
    if spec.kind != "cosimulation":
        return None
    if spec.ssp_path is not None:
        return spec.ssp_path
    if build_fmus:
        from .runs import build
        build(Path(build_dir), quiet=True)
    path = Path(build_dir) / "ssp" / f"{spec.scenario}.ssp"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found (run `spacerobot build`, or sweep without --no-build)")
    return path


def run_sweep(spec: SweepSpec, out_dir, *, workers: Optional[int] = None, scheduler: Optional[str] = None,
              client=None, build_dir: Path = Path("build"), build_fmus: bool = True, progress: bool = True,
              plots: bool = True) -> SweepOutcome:
    """Evaluate every point of `spec` not already cached in out_dir/points, on `client` (or a
    cluster from `connect(workers, scheduler)`), and write results.parquet/.csv, summary.md and
    the plots. Ctrl-C: the finished points are kept, the outputs written, SweepInterrupted
    raised."""
    out_dir = Path(out_dir)
    cache = out_dir / "points"
    cache.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    ssp_file = resolve_ssp(spec, build_dir, build_fmus)
    ssp = ssp_file.read_bytes() if ssp_file is not None else None
    fmu = ssp_version(ssp) if ssp is not None else None
    ssp_sha = hashlib.sha256(ssp).hexdigest() if ssp is not None else None
    code = code_version()
    points = design(spec)
    tasks = [make_task(spec, p, code, fmu, ssp_sha) for p in points]
    distinct = list({t["key"]: t for t in tasks}.values())
    rows: Dict[str, dict] = {}
    for t in distinct:
        cached = _load_cached(cache, t["key"])
        if cached is not None:
            rows[t["key"]] = cached
    todo = [t for t in distinct if t["key"] not in rows]
    reused = len(rows)
    bar = Progress(len(distinct), reused, enabled=progress)
    engine_failed: Dict[str, dict] = {}
    interrupted, cluster_text = False, ""
    if todo:
        if progress:
            print(f"sweep {spec.name}: {len(tasks)} points ({reused} cached), {spec.kind} of {spec.scenario}",
                  file=sys.stderr, flush=True)
        with (contextlib.nullcontext(client) if client is not None else connect(workers, scheduler)) as c:
            cluster_text = _cluster_text(c)
            if progress:
                print(f"cluster {cluster_text}", file=sys.stderr, flush=True)
            interrupted = _compute(c, todo, ssp, ssp_sha, cache, rows, engine_failed, bar)
    bar.close()
    outcome = _finish(spec, out_dir, tasks, points, rows, engine_failed, reused, time.perf_counter() - t_start,
                      interrupted, cluster_text, plots)
    if interrupted:
        raise SweepInterrupted(outcome)
    return outcome


def _compute(client, todo, ssp, ssp_sha, cache, rows, engine_failed, bar) -> bool:
    """Submit the points and collect them as they finish; True if interrupted (Ctrl-C)."""
    from distributed import KilledWorker, as_completed
    payload = None
    futures = {}
    try:
        if ssp is not None:
            # A task holding the bytes (not `scatter`): if every worker holding a copy dies, the
            # scheduler can recompute it from its spec.
            payload = client.submit(_bytes, ssp, key=f"spacerobot-ssp-{ssp_sha[:20]}", pure=False)
        for t in todo:
            f = client.submit(evaluate, t, payload, key=f"spacerobot-point-{t['key']}", pure=False)
            futures[f] = t
        for f in as_completed(list(futures)):
            t = futures.pop(f)
            try:
                row = f.result()
                _save(cache, t["key"], {k: v for k, v in t.items() if k != "ssp_sha"}, row)
                rows[t["key"]] = row
            except KilledWorker as exc:
                row = {**empty_row(t["kind"]), "status": "failed", "wall_s": math.nan,
                       "error": f"worker process died while running this point, also when retried on a "
                                f"replacement ({_one_line(exc)})"}
                engine_failed[t["key"]] = row
            except Exception as exc:           # the engine lost the task (connection, cancellation)
                row = {**empty_row(t["kind"]), "status": "failed", "wall_s": math.nan,
                       "error": f"engine: {type(exc).__name__}: {_one_line(exc)}"}
                engine_failed[t["key"]] = row
            bar.update(row["status"] != "ok")
        return False
    except KeyboardInterrupt:
        client.cancel(list(futures) + ([payload] if payload is not None else []), force=True)
        return True


def _bytes(data: bytes) -> bytes:
    return data


def _finish(spec, out_dir, tasks, points, rows, engine_failed, reused, wall, interrupted, cluster_text,
            plots: bool) -> SweepOutcome:
    """The results table (Parquet and CSV), the plots and summary.md, from the rows so far."""
    import pandas as pd
    records = []
    for t, p in zip(tasks, points):
        row = rows.get(t["key"]) or engine_failed.get(t["key"])
        if row is None:
            row = {**empty_row(spec.kind), "status": "not run", "error": "interrupted", "wall_s": math.nan}
        rec = {k: p.values[k] for k in spec.columns}
        if spec.random:
            rec["sample"] = p.sample
        rec.update(status=row["status"], error=row["error"], wall_s=row["wall_s"])
        rec.update({c: row.get(c, math.nan) for c in metric_columns(spec.kind)})
        rec["key"] = t["key"]
        records.append(rec)
    table = pd.DataFrame.from_records(records)
    table.to_parquet(out_dir / "results.parquet", index=False)
    table.to_csv(out_dir / "results.csv", index=False)
    versions = f"code {tasks[0]['code']}" + (f", FMUs {tasks[0]['fmu']}" if tasks[0]["fmu"] else "")
    outcome = SweepOutcome(table, out_dir, len(tasks), len(rows) - reused, reused,
                           int((table["status"] == "failed").sum()), len(engine_failed), wall, interrupted,
                           cluster_text, versions)
    outcome.figures = write_plots(spec, table, out_dir) if plots else []
    write_summary(spec, outcome)
    return outcome


# ============================================================================== summary
def _fmt(x, f="{:.3g}") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if isinstance(x, (bool, np.bool_)):
        return str(bool(x)).lower()
    if isinstance(x, (int, float, np.floating, np.integer)):
        return f.format(x)
    return str(x)


def _label(key: str, v) -> str:
    if key == APPROXIMATOR_KEY:
        return VARIANT_LABEL[bool(v)]
    return f"{key.split('.')[-1]}={_fmt(v)}"


def _categorical(spec: SweepSpec, table) -> List[str]:
    """Design keys whose values are true/false or words (algorithm): groups, not axes."""
    return [k for k in spec.columns if k in table and table[k].map(lambda v: isinstance(v, (bool, str, np.bool_))).all()
            and table[k].nunique() > 1]


def _numeric_axes(spec: SweepSpec, table) -> List[str]:
    """Numeric [grid] / [[points]] keys that vary (and are not followers)."""
    keys = (list(spec.points[0]) if spec.points else []) + list(spec.grid)
    cat = set(_categorical(spec, table))
    return [k for k in keys if k not in cat and k not in spec.follow and table[k].nunique() > 1]


def _groups(spec, table):
    """[(label, sub-table)] over the combinations of the categorical keys."""
    cat = _categorical(spec, table)
    if not cat:
        return [("all", table)]
    return [(", ".join(_label(k, v) for k, v in zip(cat, vals if isinstance(vals, tuple) else (vals,))), sub)
            for vals, sub in table.groupby(cat if len(cat) > 1 else cat[0], sort=False)]


def _main_metrics(kind: str) -> List[str]:
    return ["stable_step"] if kind == "stable-step" else [f"e_max_{c}" for c in COORDS]


def pairs(table, keys: Sequence[str]):
    """(wAFA, woAFA): the ok DSC-wAFA and DSC-woAFA rows with the same other design values
    (`keys`, and the random sample), aligned row by row; None without both variants."""
    if APPROXIMATOR_KEY not in keys or table[APPROXIMATOR_KEY].nunique() < 2:
        return None
    ok = table[table["status"] == "ok"]
    w = ok[ok[APPROXIMATOR_KEY].astype(bool)]
    wo = ok[~ok[APPROXIMATOR_KEY].astype(bool)]
    others = [k for k in keys if k != APPROXIMATOR_KEY] + (["sample"] if "sample" in table else [])
    if not others:
        n = min(len(w), len(wo), 1)
        return w.iloc[:n].reset_index(drop=True), wo.iloc[:n].reset_index(drop=True)
    m = w.merge(wo, on=others, suffixes=("", "__wo"))
    cols = list(table.columns)
    wo_side = m[[c if c in others else c + "__wo" for c in cols]]
    wo_side.columns = cols
    return m[cols].reset_index(drop=True), wo_side.reset_index(drop=True)


def paper_comparison(table, keys: Sequence[str]) -> Optional[dict]:
    """The paper's claims on a design with both DSC-wAFA and DSC-woAFA (docs/sweeps.md): the
    fraction of pairs where wAFA has the smaller max |e| per joint (and both), the wAFA rows
    within the paper's bounds (1.1e-3, 5e-4, 1.1e-4 rad), the woAFA rows whose joints stay
    stuck near the paper's 0.03, 0.1 rad (within AGREE_FACTOR, as report.md judges 'same
    order'), and the best wAFA point by score = max_i max|e_i| / bound_i."""
    p = pairs(table, keys)
    if p is None or not len(p[0]):
        return None
    w, wo = p
    bw, bwo = PAPER["e_max"]["wAFA"], PAPER["e_max"]["woAFA"]
    e = lambda t, i: t[f"e_max_{COORDS[i]}"].to_numpy(float)
    better = [e(w, i) < e(wo, i) for i in range(len(COORDS))]
    rms_better = [w[f"e_rms_{c}"].to_numpy(float) < wo[f"e_rms_{c}"].to_numpy(float) for c in COORDS]
    within = np.all([e(w, i) <= bw[i] for i in range(len(COORDS))], axis=0)
    joints_within = np.all([e(w, i) <= bw[i] for i in (1, 2)], axis=0)
    stuck = np.all([(e(wo, i) >= bwo[i] / AGREE_FACTOR) & (e(wo, i) <= bwo[i] * AGREE_FACTOR) for i in (1, 2)], axis=0)
    score = np.max([e(w, i) / bw[i] for i in range(len(COORDS))], axis=0)
    joint_score = np.max([e(w, i) / bw[i] for i in (1, 2)], axis=0)
    order = np.argsort(score)
    return {"pairs": len(w), "better": [float(b.mean()) for b in better],
            "better_joints": float((better[1] & better[2]).mean()),
            "rms_better": [float(b.mean()) for b in rms_better],
            "rms_better_joints": float((rms_better[1] & rms_better[2]).mean()),
            "within": int(within.sum()), "joints_within": int(joints_within.sum()), "stuck": int(stuck.sum()),
            "both_claims": int((within & stuck).sum()), "score": score, "joint_score": joint_score,
            "order": order, "w": w, "wo": wo}


def write_summary(spec: SweepSpec, outcome: SweepOutcome) -> Path:
    """summary.md: the spec, the counts, failures, per-group statistics, the paper comparison."""
    t = outcome.table
    L = [f"# Sweep `{spec.name}`", ""]
    if spec.description:
        L += [spec.description.strip(), ""]
    L.append(f"- spec: `{spec.path}`" if spec.path else "- spec: (in memory)")
    L.append(f"- kind: {spec.kind}, scenario `{spec.scenario}`"
             + (f", stop time {spec.stop_time:g} s" if spec.stop_time else "")
             + (f", step {spec.step:g} s" if spec.step and "step" not in spec.columns else "")
             + (f", {spec.algorithm}" if spec.algorithm and "algorithm" not in spec.columns else "")
             + (f", output every {spec.output_interval:g} s" if spec.output_interval else ""))
    if spec.window:
        L.append(f"- metric window: [{spec.window[0]:g}, {spec.window[1]:g}] s")
    if spec.fixed:
        L.append("- every point: " + ", ".join(f"`{k}={_fmt(v)}`" for k, v in spec.fixed.items()))
    if spec.points:
        L.append(f"- explicit points: {len(spec.points)} (keys {', '.join(f'`{k}`' for k in spec.points[0])})")
    for k, vals in spec.grid.items():
        L.append(f"- grid `{k}`: {', '.join(_fmt(v) for v in vals)}")
    if spec.random:
        L.append(f"- random: {spec.samples} samples, seed {spec.seed}: "
                 + ", ".join(f"`{k}` ~ {d}" for k, d in spec.random.items()))
    for k, src in spec.follow.items():
        L.append(f"- `{k}` follows `{src}`")
    ok = int((t["status"] == "ok").sum())
    L += ["", f"**{outcome.total} points: {ok} ok, {outcome.failed} failed"
          + (f", {int((t['status'] == 'not run').sum())} not run (interrupted)" if outcome.interrupted else "")
          + f"**; {outcome.computed} computed now, {outcome.reused} reused from the cache; wall "
          f"{_duration(outcome.wall_s)}" + (f" on {outcome.cluster}" if outcome.cluster else "") + ". "
          f"Versions (the cache key): {outcome.versions}.", ""]
    if outcome.engine_failed:
        L += [f"{outcome.engine_failed} points were lost to the engine (a worker that died twice, a lost "
              f"connection, a worker running other code): not cached, the same command tries them again.", ""]
    if t["wall_s"].notna().any():
        L += [f"Run time of the points on their workers: {_duration(t['wall_s'].sum())} in all, median "
              f"{t['wall_s'].median():.3g} s, max {t['wall_s'].max():.3g} s per point.", ""]
    failed = t[t["status"] == "failed"]
    if len(failed):
        L += ["## Failed points", "", "| " + " | ".join(spec.columns + ["error"]) + " |",
              "|" + "---|" * (len(spec.columns) + 1)]
        for _, r in failed.head(20).iterrows():
            L.append("| " + " | ".join([_fmt(r[k]) for k in spec.columns] + [str(r["error"]).replace("|", "/")]) + " |")
        if len(failed) > 20:
            L.append(f"| ... {len(failed) - 20} more in results.csv |" + " |" * len(spec.columns))
        L.append("")
    metrics = _main_metrics(spec.kind) + ([] if spec.kind == "stable-step" else [f"e_rms_{c}" for c in COORDS]
                                          + [f"peak_{n}" for n in FLEX] + ["energy_residual"])
    L += ["## Metrics over the ok points: min / median / max", "",
          "| group | n | " + " | ".join(metrics) + " |", "|---|---|" + "---|" * len(metrics)]
    for label, sub in _groups(spec, t):
        sub = sub[sub["status"] == "ok"]
        cells = [f"{_fmt(sub[m].min())} / {_fmt(sub[m].median())} / {_fmt(sub[m].max())}" if len(sub) else "-"
                 for m in metrics]
        L.append(f"| {label} | {len(sub)} | " + " | ".join(cells) + " |")
    L.append("")
    if spec.kind == "stable-step":
        L += _stable_step_tables(spec, t)
    else:
        L += _paper_section(spec, t)
    if outcome.figures:
        L += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in outcome.figures] + [""]
    path = outcome.out_dir / "summary.md"
    path.write_text("\n".join(L))
    return path


def _stable_step_cells(sub, axes):
    """(steps, open): the median stable step per cell (rows axes[0], columns axes[1]) and whether
    the loop was stable over the whole analysed range (no unstable step found: rho_above empty),
    the step then being the range's end, a lower bound."""
    sub = sub.assign(_open=sub["rho_above"].isna() & (sub["stable_step"] > 0))
    steps = sub.pivot_table(index=axes[0], columns=axes[1], values="stable_step", aggfunc="median")
    open_ = sub.pivot_table(index=axes[0], columns=axes[1], values="_open", aggfunc="max")
    return steps, open_.reindex_like(steps).fillna(False).astype(bool)


def _step_text(v: float, is_open: bool) -> str:
    return ("≥ " if is_open else "") + f"{v * 1e3:.3g}"


def _stable_step_tables(spec, t) -> List[str]:
    axes = _numeric_axes(spec, t)
    if len(axes) != 2:
        return []
    L = []
    for label, sub in _groups(spec, t):
        steps, open_ = _stable_step_cells(sub[sub["status"] == "ok"], axes)
        L += [f"## Largest stable step (ms), {label}: rows `{axes[0]}`, columns `{axes[1]}`", "",
              "| | " + " | ".join(_fmt(c) for c in steps.columns) + " |", "|---|" + "---|" * len(steps.columns)]
        for idx, r in steps.iterrows():
            L.append(f"| {_fmt(idx)} | " + " | ".join(_step_text(v, open_.loc[idx, c]) if np.isfinite(v) else "-"
                                                    for c, v in r.items()) + " |")
        L += ["", "(≥: stable over the whole analysed range; the step given is its end.)", ""]
    return L


def _paper_section(spec, t) -> List[str]:
    c = paper_comparison(t, spec.columns)
    if c is None:
        return []
    bw, bwo = PAPER["e_max"]["wAFA"], PAPER["e_max"]["woAFA"]
    pct = lambda x: f"{100 * x:.0f} %"
    L = ["## DSC-wAFA against DSC-woAFA, and the paper's claims", "",
         f"{c['pairs']} pairs (the same other design values, both ok); max |e| over the window "
         f"[{spec.window[0]:g}, {spec.window[1]:g}] s. Paper, over [18, 20] s: DSC-wAFA "
         f"within {', '.join(map(str, bw))} rad; DSC-woAFA {', '.join(map(str, bwo))} rad, joints not converging.", "",
         "| | base q0 | joint q1 | joint q2 | both joints |", "|---|---|---|---|---|",
         "| DSC-wAFA has the smaller max abs e | " + " | ".join(pct(x) for x in c["better"])
         + f" | {pct(c['better_joints'])} |",
         "| DSC-wAFA has the smaller RMS e | " + " | ".join(pct(x) for x in c["rms_better"])
         + f" | {pct(c['rms_better_joints'])} |", "",
         f"- DSC-wAFA points within all three of the paper's bounds: **{c['within']}** of {c['pairs']}; within the "
         f"joint bounds only: {c['joints_within']}.",
         f"- DSC-woAFA points with both joints stuck near the paper's 0.03, 0.1 rad (within a factor "
         f"{AGREE_FACTOR:g}): {c['stuck']}.",
         f"- pairs with both claims together: **{c['both_claims']}**.", "",
         "Best DSC-wAFA points (score = max_i max|e_i| / paper bound_i; 1 or less reproduces the paper):", "",
         "| score | joint score | wAFA max abs e (q0, q1, q2) | woAFA max abs e (q0, q1, q2) | design |",
         "|---|---|---|---|---|"]
    keys = [k for k in spec.columns if k != APPROXIMATOR_KEY]
    for i in c["order"][:5]:
        w, wo = c["w"].iloc[i], c["wo"].iloc[i]
        design_text = ", ".join(f"{k.split('.', 1)[-1]}={_fmt(w[k])}" for k in keys) + \
            (f" (sample {int(w['sample'])})" if "sample" in w and not _isnan(w["sample"]) else "")
        L.append(f"| {c['score'][i]:.3g} | {c['joint_score'][i]:.3g} | "
                 + ", ".join(_fmt(w[f'e_max_{q}'], '{:.2e}') for q in COORDS) + " | "
                 + ", ".join(_fmt(wo[f'e_max_{q}'], '{:.2e}') for q in COORDS) + f" | {design_text} |")
    L.append("")
    return L


def _isnan(x) -> bool:
    return isinstance(x, float) and math.isnan(x)


# ============================================================================== plots
def write_plots(spec: SweepSpec, table, out_dir: Path) -> List[Path]:
    """The figures the design allows: a metric against a 1-D sweep (groups overlaid: DSC-wAFA
    and DSC-woAFA, algorithms), heat maps for a 2-D grid, histograms and metric-against-key
    scatter plots for Monte Carlo, and DSC-wAFA against DSC-woAFA point by point."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ok = table[table["status"] == "ok"]
    if not len(ok):
        return []
    axes = _numeric_axes(spec, ok)
    metrics = _main_metrics(spec.kind)
    files = []
    if not spec.random and len(axes) == 1:
        files.append(_plot_lines(plt, spec, ok, axes[0], metrics, out_dir / f"line_{_slug(axes[0])}.png"))
    if not spec.random and len(axes) == 2:
        for m in metrics:
            files.append(_plot_heatmaps(plt, spec, ok, axes, m, out_dir / f"heatmap_{m}.png"))
    if spec.random:
        files.append(_plot_histograms(plt, spec, ok, metrics, out_dir / "histograms.png"))
        for m in metrics:
            files.append(_plot_scatter(plt, spec, ok, m, out_dir / f"scatter_{m}.png"))
    if spec.kind != "stable-step" and paper_comparison(ok, spec.columns) is not None:
        files.append(_plot_pairs(plt, pairs(ok, spec.columns), out_dir / "wafa_vs_woafa.png"))
    return files


def _slug(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", key).strip("_")


def _metric_label(m: str) -> str:
    if m == "stable_step":
        return "largest stable step (s)"
    return f"max |e_{m[-1]}| over window (rad)" if m.startswith("e_max_") else m


def _log_ok(values) -> bool:
    """Positive values spanning some range: a log axis."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return v.size > 0 and bool(np.all(v > 0)) and v.max() > v.min()


def _plot_lines(plt, spec, ok, key, metrics, path):
    fig, axs = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.6), squeeze=False)
    for ax, m in zip(axs[0], metrics):
        for label, sub in _groups(spec, ok):
            s = sub.groupby(key)[m].median().sort_index()
            ax.plot(s.index.to_numpy(float), s.to_numpy(float), "o-", ms=3, label=label)
        if m.startswith("e_max_") and spec.kind != "stable-step":
            i = COORDS.index(m[len("e_max_"):])
            for v, ls in (("wAFA", ":"), ("woAFA", "--")):
                ax.axhline(PAPER["e_max"][v][i], color="gray", ls=ls, lw=0.8, label=f"paper DSC-{v}")
        if _log_ok(ok[m]):
            ax.set_yscale("log")
        ax.set_xlabel(key)
        ax.set_ylabel(_metric_label(m))
        ax.grid(alpha=0.3)
    axs[0][0].legend(fontsize=7)
    fig.suptitle(f"{spec.name}: {spec.kind} of {spec.scenario}", fontsize=9)
    return _save_fig(plt, fig, path)


def _plot_heatmaps(plt, spec, ok, axes, m, path):
    from matplotlib.colors import LogNorm
    groups = _groups(spec, ok)
    nx, ny = ok[axes[1]].nunique(), ok[axes[0]].nunique()
    w, h = max(4.8, 0.62 * nx + 2.2), max(4.0, 0.38 * ny + 1.8)      # room for the cell labels
    fig, axs = plt.subplots(1, len(groups), figsize=(w * len(groups), h), squeeze=False)
    vals = ok[m].to_numpy(float)
    norm = LogNorm(np.nanmin(vals), np.nanmax(vals)) if _log_ok(vals) else None
    for ax, (label, sub) in zip(axs[0], groups):
        if m == "stable_step":
            piv, open_ = _stable_step_cells(sub, axes)
        else:
            piv, open_ = sub.pivot_table(index=axes[0], columns=axes[1], values=m, aggfunc="median"), None
        im = ax.imshow(piv.to_numpy(float), origin="lower", aspect="auto", norm=norm, cmap="viridis")
        ax.set_xticks(range(len(piv.columns)), [_fmt(c) for c in piv.columns], rotation=45, fontsize=7)
        ax.set_yticks(range(len(piv.index)), [_fmt(c) for c in piv.index], fontsize=7)
        ax.set_xlabel(axes[1])
        ax.set_ylabel(axes[0])
        ax.set_title(label, fontsize=9)
        for (r, c), v in np.ndenumerate(piv.to_numpy(float)):
            if np.isfinite(v):
                text = _step_text(v, bool(open_.iat[r, c])) if open_ is not None else f"{v:.2g}"
                shade = im.cmap(im.norm(v))
                ax.text(c, r, text, ha="center", va="center", fontsize=6,
                        color="k" if 0.299 * shade[0] + 0.587 * shade[1] + 0.114 * shade[2] > 0.5 else "w")
        fig.colorbar(im, ax=ax, label=_metric_label(m) + (" (cells: ms)" if m == "stable_step" else ""))
    fig.suptitle(f"{spec.name}: {_metric_label(m)}", fontsize=9)
    return _save_fig(plt, fig, path)


def _plot_histograms(plt, spec, ok, metrics, path):
    fig, axs = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.4), squeeze=False)
    for ax, m in zip(axs[0], metrics):
        vals = ok[m].to_numpy(float)
        vals = vals[np.isfinite(vals)]
        log = _log_ok(vals)      # errors and steps spread over decades; the paper's lines too
        bins = np.geomspace(vals.min(), vals.max(), 30) if log else 30
        for label, sub in _groups(spec, ok):
            ax.hist(sub[m].to_numpy(float), bins=bins, alpha=0.55, label=label)
        if m.startswith("e_max_"):
            i = COORDS.index(m[len("e_max_"):])
            for v, ls in (("wAFA", ":"), ("woAFA", "--")):
                ax.axvline(PAPER["e_max"][v][i], color="k", ls=ls, lw=0.9, label=f"paper DSC-{v}")
        if log:
            ax.set_xscale("log")
        ax.set_xlabel(_metric_label(m))
        ax.set_ylabel("points")
    axs[0][0].legend(fontsize=7)
    fig.suptitle(f"{spec.name}: {spec.samples} random samples", fontsize=9)
    return _save_fig(plt, fig, path)


def _plot_scatter(plt, spec, ok, m, path):
    import matplotlib
    import matplotlib.ticker
    keys = list(spec.random)
    n = len(keys)
    cols = min(4, n)
    rows = math.ceil(n / cols)
    fig, axs = plt.subplots(rows, cols, figsize=(3.3 * cols, 2.7 * rows), squeeze=False)
    for ax, key in zip(axs.flat, keys):
        for label, sub in _groups(spec, ok):
            ax.scatter(sub[key].to_numpy(float), sub[m].to_numpy(float), s=6, alpha=0.6, label=label)
        if _log_ok(ok[m]):
            ax.set_yscale("log")
        if spec.random[key].name == "loguniform":
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel(key, fontsize=7)
        ax.tick_params(labelsize=7)
    for ax in list(axs.flat)[n:]:
        ax.axis("off")
    axs[0][0].set_ylabel(_metric_label(m), fontsize=7)
    axs[0][0].legend(fontsize=6)
    fig.suptitle(f"{spec.name}: {_metric_label(m)} against each random key", fontsize=9)
    return _save_fig(plt, fig, path)


def _plot_pairs(plt, paired, path):
    w, wo = paired
    fig, axs = plt.subplots(1, len(COORDS), figsize=(4.2 * len(COORDS), 3.9), squeeze=False)
    for i, (ax, c) in enumerate(zip(axs[0], COORDS)):
        x, y = wo[f"e_max_{c}"].to_numpy(float), w[f"e_max_{c}"].to_numpy(float)
        ax.scatter(x, y, s=8, alpha=0.6)
        pw, pwo = PAPER["e_max"]["wAFA"][i], PAPER["e_max"]["woAFA"][i]
        ax.plot([pwo], [pw], "r*", ms=12, label="paper")
        lo = np.nanmin(np.r_[x, y, pw, pwo]) / 2
        hi = np.nanmax(np.r_[x, y, pw, pwo]) * 2
        ax.plot([lo, hi], [lo, hi], "k-", lw=0.6, label="equal")
        ax.axhline(pw, color="r", ls=":", lw=0.8)
        if lo > 0:
            ax.set_xscale("log")
            ax.set_yscale("log")
        ax.set_xlabel(f"DSC-woAFA max |e_{c[-1]}| (rad)")
        ax.set_ylabel(f"DSC-wAFA max |e_{c[-1]}| (rad)")
        ax.grid(alpha=0.3)
    axs[0][0].legend(fontsize=7)
    fig.suptitle("DSC-wAFA against DSC-woAFA, point by point (below the diagonal: wAFA better; "
                 "below the dotted line: within the paper's bound)", fontsize=8)
    return _save_fig(plt, fig, path)


def _save_fig(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ============================================================================== the command
def spec_path(name: str, quick: bool = False) -> Path:
    """SPEC as given: a file, or the name of a shipped study (orchestrator/studies/NAME.toml);
    `quick` picks its `_quick` variant beside it."""
    p = Path(name)
    if not p.is_file() and p.suffix != ".toml" and (STUDIES_DIR / f"{name}.toml").is_file():
        p = STUDIES_DIR / f"{name}.toml"
    if quick:
        q = p.with_name(f"{p.stem}_quick.toml")
        if not q.is_file():
            raise SweepSpecError(f"--quick: no quick variant {q} of {p}")
        p = q
    if not p.is_file():
        shipped = sorted(s.stem for s in STUDIES_DIR.glob("*.toml") if not s.stem.endswith("_quick"))
        raise SweepSpecError(f"sweep spec {name!r} not found (a .toml file, or a shipped study: {', '.join(shipped)})")
    return p


def cmd_sweep(args) -> None:
    if args.workers is not None and args.scheduler:
        raise SweepSpecError("--workers sizes the local cluster; with --scheduler the cluster has its own workers")
    if args.workers is not None and args.workers < 1:
        raise SweepSpecError(f"--workers {args.workers}: must be >= 1")
    path = spec_path(args.spec, args.quick)
    spec = load_spec(path)
    out = Path(args.out) if args.out else Path("out") / "sweep" / path.stem
    try:
        outcome = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler,
                            build_dir=Path(args.build_dir), build_fmus=not args.no_build, progress=not args.quiet)
    except SweepInterrupted as exc:
        print(str(exc), file=sys.stderr)
        raise SystemExit(130)
    except SweepEngineError as exc:
        raise SystemExit(f"error: {exc}")
    ok = int((outcome.table["status"] == "ok").sum())
    print(f"{outcome.total} points: {ok} ok, {outcome.failed} failed ({outcome.computed} computed, "
          f"{outcome.reused} reused) in {_duration(outcome.wall_s)}; wrote {out / 'results.parquet'}, "
          f"results.csv, summary.md and {len(outcome.figures)} figures")


def register(subparsers) -> None:
    """`spacerobot sweep` (orchestrator/cli.py calls this)."""
    p = subparsers.add_parser(
        "sweep", help="parameter sweep / Monte Carlo study on Dask (docs/sweeps.md)",
        description="Run every point of a sweep spec (TOML, docs/sweeps.md) on a Dask cluster: a local one by "
                    "default, or a running one (--scheduler). Finished points are cached in OUT/points and "
                    "reused by the same command; Ctrl-C keeps them.")
    p.add_argument("spec", help="the spec file, or a shipped study (orchestrator/studies/): fidelity, "
                                "fidelity_check, monte_carlo, stable_step_map")
    p.add_argument("--quick", action="store_true", help="the spec's _quick variant (a minute or two)")
    p.add_argument("--out", help="output folder (default out/sweep/<spec name>)")
    p.add_argument("--workers", type=int, help="local cluster: worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--no-build", action="store_true", help="co-simulation: use the SSPs already in --build-dir")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=cmd_sweep)
