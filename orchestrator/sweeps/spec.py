"""The sweep spec (docs/sweeps.md) and its rules (orchestrator/sweeps/parse.py reads and checks
a spec by them, and docs/sweeps.md shows them, `key_table`): the kinds of run, each top-level
setting's rule, meaning and kinds (SETTINGS), the design tables, the distributions' rules
(Distribution.RULES), the spec and its points (`design`); `spec_path` finds a shipped study."""
from __future__ import annotations

import itertools
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Mapping, Optional, Tuple

import numpy as np

from ..master import ALGORITHMS, whole_steps
from ..runs import FMU_KINDS
from ..errors import SweepSpecError

__all__ = ["SweepSpecError", "Setting", "KINDS", "SETTINGS", "key_table", "Distribution", "SweepSpec", "Point",
           "design", "spec_path", "shipped_studies", "STUDIES_DIR", "APPROXIMATOR_KEY"]

STUDIES_DIR = Path(__file__).resolve().parent.parent / "studies"
APPROXIMATOR_KEY = "slow_controller.use_approximator"
DEFAULT_OUTPUT_INTERVAL = 1e-3      # s, the monolithic kind's output sampling (the 2nd modes' peaks)


# The kinds of run (SETTINGS: what each takes), the design tables (in the order they are read),
# each with its line of docs/sweeps.md's key table (`key_table`).
KINDS = {"cosimulation": "through the FMUs (orchestrator/master.py)",
         "monolithic": "the continuous-time reference loop of the same models (orchestrator/monolithic.py)",
         "stable-step": "the largest stable communication step of the linearized sampled loop "
                        "(orchestrator/stability.py)"}
DEFAULT_KIND, SSP_KINDS = "cosimulation", ("cosimulation",)       # SSP_KINDS: the kinds that run an .ssp file
TABLES = {"set": "overrides applied to every point",
          "points": "an explicit list of points, each a table of the same keys",
          "grid": "key = list of values; the full factorial design",
          "random": "`samples`, `seed` and key = distribution: a Monte Carlo design",
          "follow": "key = the name of a design key: this parameter takes that key's value at every point"}


def is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def one_of(where: str, key: str, v, options) -> None:
    """The one check of a word setting (kind, algorithm, fmus)."""
    if not isinstance(v, str) or v not in options:
        raise SweepSpecError(f"{where}: {key} = {v!r}: must be one of {', '.join(options)}")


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

    def word(self, key: str, options, default: str) -> str:
        v = self.raw.get(key, default)
        one_of(self.where, key, v, options)
        return v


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


def _fmus(c: SettingsContext):
    """Which FMUs a shipped scenario runs on: its SSP in build/ssp or in build/ssp/native."""
    fmus = c.word("fmus", FMU_KINDS, "pythonfmu")
    if fmus != "pythonfmu" and str(c.raw.get("scenario", "")).endswith(".ssp"):
        raise SweepSpecError(f"{c.where}: fmus = {fmus!r}: an .ssp scenario carries its own FMUs")
    return fmus


def _step_problem(v, stop: Optional[float]) -> Optional[str]:
    if not (is_number(v) and v > 0):
        return "must be a step > 0 in s"
    if stop is not None and whole_steps(stop, v) is None:
        return f"does not divide stop_time {stop:g} ({stop / v:.6g} steps)"
    return None


@dataclass(frozen=True)
class Setting:
    """A top-level setting: the kinds that take it (the others refuse it), its rule (its value
    from the spec or its default; a rule reads the settings before it), its meaning (the key
    table), and, for the master's two design keys, what it is and the check of a design value
    (`problem(value, stop_time)`: the problem, or None)."""

    kinds: Tuple[str, ...]
    read: Callable[[SettingsContext], object]
    doc: str
    design: str = ""
    problem: Optional[Callable[[object, Optional[float]], Optional[str]]] = None


def _words(options) -> str:
    """'`a` (default), `b` or `c`'."""
    words = [f"`{options[0]}` (default)", *(f"`{o}`" for o in options[1:])]
    return ", ".join(words[:-1]) + " or " + words[-1]


# name -> its rule, in the order they are read
SETTINGS: Dict[str, Setting] = {
    "stop_time": Setting(("cosimulation", "monolithic"), lambda c: c.number("stop_time") or c.default_stop,
                         "s, default the scenario's (an `.ssp`: its DefaultExperiment)"),
    "window": Setting(("cosimulation", "monolithic"), _window,
                      "`[t0, t1]`, the window of the error metrics; default `[stop_time - 2, stop_time]` (the "
                      "paper's [18, 20] s)"),
    "step": Setting(("cosimulation",), lambda c: c.number("step") or c.default_step,
                    "communication step, s; default the scenario's (50 us paper, 1 ms practical; 1 ms for an "
                    "`.ssp`); must divide `stop_time`", "communication step", _step_problem),
    "output_interval": Setting(("monolithic",), _output_interval,
                               "output sampling, s (default 1 ms: it resolves the second modes' peaks)"),
    "algorithm": Setting(("cosimulation", "stable-step"), lambda c: c.word("algorithm", ALGORITHMS, "gauss-seidel"),
                         _words(ALGORITHMS), "master algorithm",
                         lambda v, stop: None if v in ALGORITHMS else f"must be one of {', '.join(ALGORITHMS)}"),
    "fmus": Setting(("cosimulation",), _fmus,
                    f"{_words(FMU_KINDS)}: the FMUs of a shipped scenario: ours (build/ssp), the native C FMUs, "
                    f"FMI 2.0 or 3.0 (build/ssp/native, build/ssp/fmi3; docs/hosts.md)"),
}
SPECIAL_KEYS = {k: s.design for k, s in SETTINGS.items() if s.design}     # design keys of the master
TOP_KEYS = ("description", "scenario", "kind", *SETTINGS, *TABLES)


def key_table(scenario_names) -> str:
    """docs/sweeps.md's table of the spec's keys (`scenario_names`: the shipped scenarios)."""
    rows = [("scenario", "all (an `.ssp` file: co-simulation only)",
             ", ".join(f"`{n}`" for n in scenario_names) + " or a path to an `.ssp`"),
            ("kind", "", ", ".join(f"`{k}`{' (default)' * (k == DEFAULT_KIND)} {text}" for k, text in KINDS.items())),
            *((k, ", ".join(s.kinds), s.doc) for k, s in SETTINGS.items()),
            *((f"[[{t}]]" if t == "points" else f"[{t}]", "all", text) for t, text in TABLES.items())]
    return "\n".join(["| key | kinds | meaning |", "|---|---|---|", *(f"| `{k}` | {kinds} | {text} |"
                                                                     for k, kinds, text in rows)]) + "\n"


@dataclass(frozen=True)
class Distribution:
    """A random design key's distribution: uniform [a, b], loguniform [a, b] (0 < a < b),
    normal [mu, sigma] or choice [v1, v2, ...] (equally likely)."""

    name: str
    args: tuple

    # name -> (the check of its two numbers, the message when they fail it, the draw of n values)
    RULES = {"uniform": (lambda a, b: a < b, "uniform [a, b] needs a < b", lambda rng, a, b, n: rng.uniform(a, b, n)),
             "loguniform": (lambda a, b: 0 < a < b, "loguniform [a, b] needs 0 < a < b",
                            lambda rng, a, b, n: np.exp(rng.uniform(math.log(a), math.log(b), n))),
             "normal": (lambda a, b: b > 0, "normal [mu, sigma] needs sigma > 0",
                        lambda rng, a, b, n: rng.normal(a, b, n))}
    NAMES = (*RULES, "choice")

    def draw(self, rng: np.random.Generator, n: int) -> list:
        a = self.args
        if self.name == "choice":
            return [a[i] for i in rng.integers(0, len(a), n)]
        return [float(v) for v in self.RULES[self.name][2](rng, a[0], a[1], n)]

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
    # the settings (SETTINGS), None where the kind takes none
    stop_time: Optional[float] = None          # not for the stable-step kind
    step: Optional[float] = None               # co-simulation only
    algorithm: Optional[str] = None            # co-simulation and stable-step
    window: Optional[Tuple[float, float]] = None   # metric window (not for stable-step)
    output_interval: Optional[float] = None    # monolithic only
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
        raise SweepSpecError(f"sweep spec {name!r} not found (a .toml file, or a shipped study: "
                             f"{', '.join(shipped_studies())})")
    return p


def shipped_studies() -> List[str]:
    """The names of the shipped studies (orchestrator/studies/*.toml without their _quick variants)."""
    return sorted(s.stem for s in STUDIES_DIR.glob("*.toml") if not s.stem.endswith("_quick"))
