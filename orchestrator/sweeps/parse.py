"""Reading and checking a sweep spec (docs/sweeps.md): `load_spec` (a TOML file) and
`parse_spec` (a dict). Every mistake is one SweepSpecError naming the file, the table, the key
and the value. The rules are spec.py's tables: each top-level setting's (SETTINGS: its check,
default and kinds), each distribution's (Distribution.RULES); each design table has one reader
(`_Checker.read_<table>`)."""
from __future__ import annotations

import difflib
from pathlib import Path
from typing import Dict, Iterable, Mapping, Optional

from .. import scenarios
from ..errors import SystemSpecError
from ..loop import parameter_kinds
from ..overrides import KIND_NAMES, check_value
from .spec import DEFAULT_KIND, KINDS, SETTINGS, SPECIAL_KEYS, SSP_KINDS, TABLES, TOP_KEYS, Distribution, \
    SettingsContext, SweepSpec, SweepSpecError, is_number, one_of

try:
    import tomllib
except ModuleNotFoundError:         # Python < 3.11
    import tomli as tomllib

__all__ = ["load_spec", "parse_spec"]


def _suggest(name: str, options: Iterable[str]) -> str:
    close = difflib.get_close_matches(name, list(options), n=3)
    return f" (did you mean {', '.join(map(repr, close))}?)" if close else ""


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



# ------------------------------------------------------------------------------ loading
def load_spec(path, overrides: Optional[Mapping] = None) -> SweepSpec:
    """Read and check a sweep spec (docs/sweeps.md).

    Parameters
    ----------
    path : str or Path
        The TOML file. A relative .ssp scenario is relative to its folder.
    overrides : mapping, optional
        Top-level entries that replace the file's (tests, shorter runs).

    Returns
    -------
    SweepSpec
        The checked spec; a SweepSpecError naming the file, key and value otherwise.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except FileNotFoundError:
        raise SweepSpecError(f"sweep spec {path} not found") from None
    except UnicodeDecodeError as exc:      # TOML is UTF-8
        raise SweepSpecError(f"{path}: not valid TOML: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at "
                             f"offset {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepSpecError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:                 # a folder, no permission
        raise SweepSpecError(f"sweep spec {path} cannot be read: {exc.strerror or exc}") from None
    raw.update(overrides or {})
    return parse_spec(raw, path)


def parse_spec(raw: Mapping, path: Optional[Path] = None) -> SweepSpec:
    """Check a spec given as a dict (as TOML reads it).

    Parameters
    ----------
    raw : mapping
        The spec's top-level keys (docs/sweeps.md).
    path : Path, optional
        The file it came from: named in the errors, the base of a relative .ssp path.

    Returns
    -------
    SweepSpec
        The checked spec; a SweepSpecError naming the key and the value otherwise.
    """
    where = str(path) if path is not None else "sweep spec"
    unknown = [k for k in raw if k not in TOP_KEYS]
    if unknown:
        raise SweepSpecError(f"{where}: unknown key {unknown[0]!r}{_suggest(unknown[0], TOP_KEYS)}; "
                             f"known: {', '.join(TOP_KEYS)}")
    kind, scenario, shipped = raw.get("kind", DEFAULT_KIND), raw.get("scenario"), ", ".join(scenarios.SCENARIOS)
    one_of(where, "kind", kind, KINDS)
    if not isinstance(scenario, str) or not scenario:
        raise SweepSpecError(f"{where}: scenario: required, a shipped scenario ({shipped}) or an .ssp file")
    ssp_path = None
    if scenario.endswith(".ssp"):
        if kind not in SSP_KINDS:
            raise SweepSpecError(f"{where}: scenario = {scenario!r}: the {kind} kind runs the pure models of a "
                                 f"shipped scenario ({shipped}), not an .ssp file")
        ssp_path = Path(scenario) if Path(scenario).is_absolute() or path is None else path.parent / scenario
        try:
            system = scenarios.load(str(ssp_path), ssp_path.parent)
        except SystemSpecError as exc:
            raise SweepSpecError(f"{where}: scenario = {scenario!r}: {exc}") from None
        kinds, context = system.parameter_kinds(), SettingsContext(where, raw, system.stop_time, 1e-3)
    elif scenario in scenarios.SCENARIOS:
        s = scenarios.SCENARIOS[scenario]
        kinds, context = parameter_kinds(), SettingsContext(where, raw, s.stop_time, s.step)
    else:
        raise SweepSpecError(f"{where}: scenario = {scenario!r}: not a shipped scenario ({shipped}) nor an .ssp "
                             f"file" + _suggest(scenario, scenarios.SCENARIOS))
    for key, setting in SETTINGS.items():
        if kind in setting.kinds:
            context.values[key] = setting.read(context)
        elif key in raw:
            raise SweepSpecError(f"{where}: {key}: not used by the {kind} kind")
    spec = SweepSpec(path, kind, scenario, ssp_path, description=str(raw.get("description", "")), kinds=kinds,
                     **context.values)
    check = _Checker(where, spec)
    if spec.step is not None:
        check.value("top level", "step", "step", spec.step)
    for table in TABLES:
        section = raw.get(table, [] if table == "points" else {})
        if table != "points" and not isinstance(section, dict):
            raise SweepSpecError(f"{where}: {table}: must be a table ([{table}])")
        getattr(check, f"read_{table}")(section)
    for key in SPECIAL_KEYS:
        if key in raw and key in spec.columns:
            raise SweepSpecError(f"{where}: {key} is given at the top and as a design key: one or the other")
    return spec


# ------------------------------------------------------------------------------ design tables
class _Checker:
    """Reads the design tables into the spec: each key checked against the system's parameters
    and the kind, each value typed by the one check of every override (overrides.py `check_value`)."""

    def __init__(self, where: str, spec: SweepSpec):
        self.where, self.spec, self.seen = where, spec, {}

    def key(self, table: str, key: str) -> str:
        """The parameter kind of `key` ("real", "integer", "boolean") or the special key."""
        w, kinds = f"{self.where}: [{table}] {key!r}", self.spec.kinds
        if key in SPECIAL_KEYS:
            if table in ("set", "random"):
                raise SweepSpecError(f"{w}: {key!r} cannot be in [{table}] (set it at the top, or list it in "
                                     f"[grid] or [[points]])")
            if self.spec.kind not in SETTINGS[key].kinds:
                raise SweepSpecError(f"{w}: a {self.spec.kind} run has no {SPECIAL_KEYS[key]}")
            return key
        if "." not in key:
            raise SweepSpecError(f"{w}: expected instance.variable (as --set takes it), 'step' or 'algorithm'")
        inst, var = key.split(".", 1)
        if inst not in kinds:
            raise SweepSpecError(f"{w}: no instance {inst!r} (instances: {', '.join(kinds)})" + _suggest(inst, kinds))
        if var not in kinds[inst]:
            raise SweepSpecError(f"{w}: {inst} has no parameter {var!r}" + _suggest(var, kinds[inst]))
        return kinds[inst][var]

    def value(self, table: str, key: str, kind: str, v):
        """`v` as the point will set it: a parameter's value typed, a special key's checked."""
        w = f"{self.where}: [{table}] {key!r} = {v!r}"
        if kind in KIND_NAMES:
            try:
                return check_value(*key.split(".", 1), v, kind)
            except SystemSpecError as exc:
                raise SweepSpecError(f"{w}: {exc}") from None
        problem = SETTINGS[kind].problem(v, self.spec.stop_time)
        if problem:
            raise SweepSpecError(f"{w}: {problem}")
        return v

    def claim(self, key: str, table: str) -> str:
        if key in self.seen:
            raise SweepSpecError(f"{self.where}: {key!r} is in both [{self.seen[key]}] and [{table}]")
        self.seen[key] = table
        return self.key(table, key)

    def read_set(self, table: dict) -> None:
        for key, v in _flatten(table, f"{self.where}: [set]").items():
            self.spec.fixed[key] = self.value("set", key, self.claim(key, "set"), v)

    def read_points(self, points) -> None:
        if not isinstance(points, list) or not all(isinstance(p, dict) for p in points):
            raise SweepSpecError(f"{self.where}: points: must be an array of tables ([[points]] or points = "
                                 f"[{{...}}, ...])")
        for i, p in enumerate(points):
            flat = _flatten(p, f"{self.where}: points[{i}]")
            if not flat:
                raise SweepSpecError(f"{self.where}: points[{i}]: empty")
            if i and list(flat) != list(self.spec.points[0]):
                raise SweepSpecError(f"{self.where}: points[{i}] has keys {sorted(flat)}, points[0] has "
                                     f"{sorted(self.spec.points[0])}: every point must set the same keys")
            kinds = {k: self.claim(k, "points") if i == 0 else self.key("points", k) for k in flat}
            self.spec.points.append({k: self.value(f"points[{i}]", k, kinds[k], v) for k, v in flat.items()})

    def read_grid(self, table: dict) -> None:
        for key, values in _flatten(table, f"{self.where}: [grid]").items():
            kind = self.claim(key, "grid")
            if not isinstance(values, list) or not values:
                raise SweepSpecError(f"{self.where}: [grid] {key!r} = {values!r}: must be a non-empty list of values")
            self.spec.grid[key] = [self.value("grid", key, kind, v) for v in values]

    def read_random(self, table: dict) -> None:
        # a distribution is an inline table of lists ({ uniform = [a, b] }); a table of tables is
        # an instance's table ([random.actuator])
        rnd = _flatten(table, f"{self.where}: [random]",
                       leaf=lambda v: not isinstance(v, dict) or not any(isinstance(x, dict) for x in v.values()))
        if not rnd:
            return
        samples, seed = rnd.pop("samples", None), rnd.pop("seed", None)
        for name, v, least, why in (("samples", samples, 1, ""),
                                    ("seed", seed, 0, " (it makes the design reproducible)")):
            if not isinstance(v, int) or isinstance(v, bool) or v < least:
                raise SweepSpecError(f"{self.where}: [random] {name} = {v!r}: required, an integer >= {least}{why}")
        if not rnd:
            raise SweepSpecError(f"{self.where}: [random] has samples and seed but no key to draw")
        self.spec.samples, self.spec.seed = samples, seed
        for key, d in rnd.items():
            self.spec.random[key] = self.distribution(key, d, self.claim(key, "random"))

    def distribution(self, key: str, d, kind: str) -> Distribution:
        w = f"{self.where}: [random] {key!r} = {d!r}"
        if not isinstance(d, dict) or len(d) != 1 or not set(d) <= set(Distribution.NAMES):
            raise SweepSpecError(f"{w}: must be one distribution, {{ uniform = [a, b] }}, {{ loguniform = [a, b] }}, "
                                 f"{{ normal = [mu, sigma] }} or {{ choice = [v1, v2, ...] }}"
                                 + (_suggest(next(iter(d)), Distribution.NAMES) if isinstance(d, dict) and d else ""))
        name, args = next(iter(d.items()))
        if not isinstance(args, list) or not args:
            raise SweepSpecError(f"{w}: the {name} parameters must be a list")
        if name == "choice":
            return Distribution(name, tuple(self.value("random", key, kind, v) for v in args))
        if kind != "real":
            raise SweepSpecError(f"{w}: {key} is {'an' if kind == 'integer' else 'a'} {kind} parameter: draw it "
                                 f"with {{ choice = [...] }}")
        if len(args) != 2 or not all(map(is_number, args)):
            raise SweepSpecError(f"{w}: {name} takes two numbers")
        a, b = map(float, args)
        holds, need, _ = Distribution.RULES[name]
        if not holds(a, b):
            raise SweepSpecError(f"{w}: {need}")
        return Distribution(name, (a, b))

    def read_follow(self, table: dict) -> None:
        spec = self.spec
        for key, source in _flatten(table, f"{self.where}: [follow]").items():
            kind = self.claim(key, "follow")
            if kind in SPECIAL_KEYS:
                raise SweepSpecError(f"{self.where}: [follow] {key!r}: only a parameter can follow another key")
            design_keys = [k for k in spec.columns if k not in spec.follow]
            if source not in design_keys:
                raise SweepSpecError(f"{self.where}: [follow] {key!r} = {source!r}: not a key of [grid], [random] or "
                                     f"[[points]]" + _suggest(str(source), design_keys))
            if source in spec.random:
                d = spec.random[source]
                if kind != "real" and d.name != "choice":
                    raise SweepSpecError(f"{self.where}: [follow] {key!r} is {kind}: it cannot follow {source!r} ~ {d}")
                values = list(d.args) if d.name == "choice" else []
            else:
                values = spec.grid.get(source) or [p[source] for p in spec.points]
            for v in values:
                self.value("follow", key, kind, v)
            spec.follow[key] = source


