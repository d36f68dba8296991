"""The sweep spec (docs/sweeps.md) and its rules (orchestrator/sweeps/parse.py reads and checks
a spec by them): the kinds of run and the settings each takes (KINDS), each top-level setting's
rule (SETTINGS), the spec, its distributions and its points (`design`); `spec_path` finds a
shipped study."""
from __future__ import annotations

import itertools
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Mapping, Optional, Tuple

import numpy as np

from ..master import ALGORITHMS
from ..runs import FMU_KINDS
from ..errors import SweepSpecError

__all__ = ["SweepSpecError", "KindRule", "KINDS", "SETTINGS", "Distribution", "SweepSpec", "Point", "design", "spec_path",
           "STUDIES_DIR", "APPROXIMATOR_KEY"]

STUDIES_DIR = Path(__file__).resolve().parent.parent / "studies"
APPROXIMATOR_KEY = "slow_controller.use_approximator"
DEFAULT_OUTPUT_INTERVAL = 1e-3      # s, the monolithic kind's output sampling (the 2nd modes' peaks)


@dataclass(frozen=True)
class KindRule:
    """A kind of run: the top-level settings it takes (SETTINGS; the others are refused, and
    `step` / `algorithm` are design keys only where taken) and whether it runs an .ssp file."""

    settings: Tuple[str, ...]
    ssp: bool = False


KINDS = {"cosimulation": KindRule(("stop_time", "window", "step", "algorithm", "fmus"), ssp=True),
         "monolithic": KindRule(("stop_time", "window", "output_interval")),
         "stable-step": KindRule(("algorithm",))}
TABLES = ("set", "points", "grid", "random", "follow")          # the design tables, in the order they are read
SPECIAL_KEYS = {"step": "communication step", "algorithm": "master algorithm"}       # design keys of the master


def is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclass
class SettingsContext:
    """What a setting's rule reads: the spec as given, the scenario's defaults, the settings so far."""

    where: str
    raw: Mapping
    default_stop: float
    default_step: float
    values: Dict[str, object] = field(default_factory=dict)

    def number(self, key: str) -> Optional[float]:
        v = self.raw.get(key)
        if v is not None and (not is_number(v) or v <= 0):
            raise SweepSpecError(f"{self.where}: {key} = {v!r}: must be a number > 0")
        return None if v is None else float(v)


def _window(c: SettingsContext):
    w, stop = c.raw.get("window"), c.values["stop_time"]
    if w is None:
        return (max(0.0, stop - 2.0), stop)
    if isinstance(w, list) and len(w) == 2 and all(map(is_number, w)) and 0 <= w[0] < w[1] <= stop + 1e-12:
        return (float(w[0]), float(w[1]))
    raise SweepSpecError(f"{c.where}: window = {w!r}: must be [t0, t1] with 0 <= t0 < t1 <= stop_time ({stop:g})")


def _output_interval(c: SettingsContext):
    interval, window = c.number("output_interval") or DEFAULT_OUTPUT_INTERVAL, c.values["window"]
    if interval > window[1] - window[0]:
        raise SweepSpecError(f"{c.where}: output_interval = {interval:g}: longer than the window {list(window)}")
    return interval


def _algorithm(c: SettingsContext):
    algorithm = c.raw.get("algorithm", "gauss-seidel")
    if algorithm not in ALGORITHMS:
        raise SweepSpecError(f"{c.where}: algorithm = {algorithm!r}: must be one of {', '.join(ALGORITHMS)}")
    return algorithm


def _fmus(c: SettingsContext):
    """Which FMUs a shipped scenario runs on: its SSP in build/ssp or in build/ssp/native."""
    fmus = c.raw.get("fmus", "pythonfmu")
    if fmus not in FMU_KINDS:
        raise SweepSpecError(f"{c.where}: fmus = {fmus!r}: must be one of {', '.join(FMU_KINDS)}")
    if fmus != "pythonfmu" and str(c.raw.get("scenario", "")).endswith(".ssp"):
        raise SweepSpecError(f"{c.where}: fmus = {fmus!r}: an .ssp scenario carries its own FMUs")
    return fmus


# name -> its value from the spec or its default, in this order (a rule reads the earlier values)
SETTINGS: Dict[str, Callable[[SettingsContext], object]] = {
    "stop_time": lambda c: c.number("stop_time") or c.default_stop,
    "window": _window,
    "step": lambda c: c.number("step") or c.default_step,
    "output_interval": _output_interval,
    "algorithm": _algorithm,
    "fmus": _fmus,
}
TOP_KEYS = ("description", "scenario", "kind", *SETTINGS, *TABLES)


@dataclass(frozen=True)
class Distribution:
    """A random design key's distribution: uniform [a, b], loguniform [a, b] (0 < a < b),
    normal [mu, sigma] or choice [v1, v2, ...] (equally likely)."""

    name: str
    args: tuple

    NAMES = ("uniform", "loguniform", "normal", "choice")

    def draw(self, rng: np.random.Generator, n: int) -> list:
        a = self.args
        if self.name == "choice":
            return [a[i] for i in rng.integers(0, len(a), n)]
        x = {"uniform": lambda: rng.uniform(a[0], a[1], n), "normal": lambda: rng.normal(a[0], a[1], n),
             "loguniform": lambda: np.exp(rng.uniform(math.log(a[0]), math.log(a[1]), n))}[self.name]()
        return [float(v) for v in x]

    def __str__(self):
        return f"{self.name}{list(self.args)}"


@dataclass
class SweepSpec:
    """A checked sweep spec (`load_spec`). Design keys are `instance.variable` (as `--set`
    takes them), `step`, `algorithm`; `fixed` holds the [set] overrides of every point; every
    value is typed (orchestrator/system.py `check_value`)."""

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
    fmus: str = "pythonfmu"                    # co-simulation of a shipped scenario: its SSP's FMUs
    kinds: Dict[str, Dict[str, str]] = field(default_factory=dict, repr=False)   # inst -> var -> kind

    @property
    def columns(self) -> List[str]:
        """The design keys, as the results table's first columns: points, grid, random, follow."""
        return list(self.points[0] if self.points else []) + list(self.grid) + list(self.random) + list(self.follow)

    @property
    def name(self) -> str:
        return self.path.stem if self.path is not None else "sweep"


@dataclass(frozen=True)
class Point:
    """One point of the design: its key values (design order) and its random sample index."""

    index: int
    values: Dict[str, object]
    sample: Optional[int] = None


# ------------------------------------------------------------------------------ the design
def design(spec: SweepSpec) -> List[Point]:
    """The points of a spec, in a fixed order.

    For each random sample (outermost, so that a sample's grid variants finish together), each
    explicit point, each grid combination (last key fastest). Each random key draws from its own
    stream seeded by (seed, the key's CRC32): adding or removing a key leaves the others' draws.

    Parameters
    ----------
    spec : SweepSpec
        A checked spec (`load_spec`).

    Returns
    -------
    list of Point
        The points, each with its design values (spec.columns) and random sample index.
    """
    draws = {key: dist.draw(np.random.default_rng(np.random.SeedSequence([spec.seed, zlib.crc32(key.encode())])),
                            spec.samples) for key, dist in spec.random.items()}
    out = []
    for s in range(spec.samples) if spec.random else [None]:
        for p in spec.points or [{}]:
            for combo in itertools.product(*spec.grid.values()):
                values = {**p, **dict(zip(spec.grid, combo))}
                if s is not None:
                    values.update({k: draws[k][s] for k in spec.random})
                values.update({k: values[src] for k, src in spec.follow.items()})
                out.append(Point(len(out), values, s))
    return out


def spec_path(name: str, quick: bool = False) -> Path:
    """A spec file as given, or a shipped study's.

    Parameters
    ----------
    name : str
        A .toml file, or the name of a shipped study (orchestrator/studies/NAME.toml).
    quick : bool
        Its `_quick` variant beside it.

    Returns
    -------
    Path
        The spec file; a SweepSpecError naming the shipped studies if there is none.
    """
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
