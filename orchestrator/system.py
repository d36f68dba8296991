"""A co-simulation system as plain data, read from (and written to) SSP 1.0.

An SSP file is a zip holding `SystemStructure.ssd` and the FMUs under `resources/`. We read
it with `fmpy.ssp.ssd.read_ssd` (its DefaultExperiment ourselves: fmpy skips it); components,
connections and parameter bindings become a `SystemSpec`. Overrides (`instance.variable=value`,
from `--set`, a sweep or a test) are parsed and checked here, in one place, for every command.

One place sets a plant parameter for the whole system. The controllers model the plant they
control (the slow controller its rigid parameters, the fast controller all its physical ones),
under the plant's own parameter names. So:
- the shipped SSDs bind a plant value to the plant and to every component that models it
  (`write_ssd` via `with_plant_copies`): libcosim, Ecos and our master apply it as written;
- an SSP that binds a plant value to the plant only gets the copies filled in by our master
  (`with_plant_copies`), a component's own binding is kept (an explicit mismatch);
- `--set plant.X=v` sets X on the plant and on every component that models it;
  `--set slow_controller.X=v` afterwards sets that component's copy alone.
A mismatch between plant and controllers therefore only comes from the nominal-model factors
that exist for it, or from an explicit override of a controller's own copy.
"""
from __future__ import annotations

import math
import os
import re
import shutil
import tempfile
import weakref
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Dict, Iterable, List, Mapping, Optional, Sequence, Set, Tuple
from xml.etree import ElementTree
from xml.sax.saxutils import quoteattr

import fmpy.ssp
from fmpy import read_model_description
from fmpy.ssp.ssd import read_ssd
from lxml import etree

from fmus.build_cache import write_zip

from .errors import SystemSpecError

__all__ = ["SystemSpecError", "Connection", "SystemSpec", "SSD_NS", "PLANT_MODEL", "DEFAULT_STOP_TIME",
           "INTEGER_RANGE", "KIND_NAMES", "typed_value", "check_value", "parse_assignment", "plant_parameter_names",
           "with_plant_copies", "apply_overrides", "SSP_MAX_BYTES", "SSP_MAX_BYTES_ENV", "ssp_max_bytes", "read_ssp",
           "write_ssd", "validate_ssd", "pack_ssp", "ssd_of", "write_ssp"]

SSD_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
          "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
_NS_ATTRS = " ".join(f'xmlns:{k}="{v}"' for k, v in SSD_NS.items())
PLANT_MODEL = "SpaceRobotPlant"
DEFAULT_STOP_TIME = 20.0     # the paper's horizon, for an SSP without a DefaultExperiment stop time


@dataclass(frozen=True)
class Connection:
    src: str
    src_var: str
    dst: str
    dst_var: str

    def __str__(self):
        return f"{self.src}.{self.src_var} -> {self.dst}.{self.dst_var}"


# ------------------------------------------------------------------------------ typed values
# The one check of a parameter value against its FMU variable's type (FMI 2.0: Real is a
# double, Integer a 32-bit int, Boolean true/false), for every way a value comes in: `--set`
# of `run`, `compare`, `stable-step` and `validate` (text), a sweep spec (TOML values), an SSP
# parameter binding (text). A value that does not fit is refused, never converted: 0.7 is no
# Integer (int() would make it 0), 0.5 and "yes" are no Boolean, true is no Real.
INTEGER_RANGE = (-2 ** 31, 2 ** 31 - 1)          # fmi2Integer is a C int
KIND_NAMES = {"real": "a Real", "integer": "an Integer", "boolean": "a Boolean"}
_BOOLEAN_TEXT = {"true": True, "false": False, "1": True, "0": False}


def _kind(kind: str) -> str:
    k = str(kind).lower()
    return "integer" if k == "enumeration" else k


def _shown(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        text = value.strip()
        try:
            float(text)
            return text
        except ValueError:
            return repr(value)
    return repr(value)


def typed_value(value, kind: str):
    """`value` (text, or a bool/int/float as TOML gives it) as the FMU variable of `kind`
    ("Real"/"real", "Integer", "Enumeration", "Boolean") takes it: Real -> a finite float (not
    true/false); Integer -> an int that the value equals exactly (1, 1.0, "4", "1e3"; not 1.5,
    not true) within the 32-bit range; Boolean -> true/false/1/0 (text any case, a bool, the
    ints 0 and 1; not 0.5, not "yes").

    Parameters
    ----------
    value : str, bool, int or float
        The value as given (command-line text or a TOML value).
    kind : str
        The FMU variable's type: "Real"/"real", "Integer"/"integer", "Enumeration",
        "Boolean"/"boolean".

    Returns
    -------
    float, int or bool
        The value as the FMU takes it.

    Raises
    ------
    SystemSpecError
        A value the type does not take, saying why (the caller names the parameter).
    """
    k, shown = _kind(kind), _shown(value)
    if k not in KIND_NAMES:
        raise SystemSpecError(f"a {kind} parameter cannot be set")
    if k == "boolean":
        if isinstance(value, bool):
            return value
        if isinstance(value, int):
            if value in (0, 1):
                return bool(value)
        elif isinstance(value, str) and value.strip().lower() in _BOOLEAN_TEXT:
            return _BOOLEAN_TEXT[value.strip().lower()]
        raise SystemSpecError(f"{shown} is not true, false, 1 or 0")
    if isinstance(value, bool) or (isinstance(value, str) and value.strip().lower() in ("true", "false")):
        raise SystemSpecError(f"{shown} is not a number")
    if isinstance(value, str):
        text = value.strip()
        if k == "integer":
            try:
                value = int(text)
            except ValueError:
                pass
        if isinstance(value, str):
            try:
                value = float(text)
            except ValueError:
                raise SystemSpecError(f"{shown} is not a number") from None
    elif not isinstance(value, (int, float)):
        raise SystemSpecError(f"{shown} is not a number")
    if k == "integer":
        if isinstance(value, float):
            if not math.isfinite(value) or not value.is_integer():
                raise SystemSpecError(f"{shown} is not an integer")
            value = int(value)
        lo, hi = INTEGER_RANGE
        if not lo <= value <= hi:
            raise SystemSpecError(f"{shown} is beyond the 32-bit Integer range [{lo}, {hi}]")
        return int(value)
    try:
        x = float(value)
    except OverflowError:                # an int beyond the doubles
        raise SystemSpecError(f"{shown} is not finite") from None
    if not math.isfinite(x):
        raise SystemSpecError(f"{shown} is not finite")
    return x


def check_value(instance: str, variable: str, value, kind: str):
    """`typed_value`, its error naming the parameter: the one typed check of every override
    (`--set`, an SSP's bindings, `spacerobot validate --set`, a sweep's values, Session.set).

    Parameters
    ----------
    instance, variable : str
        Where the value goes (for the message).
    value : str, bool, int or float
        The value as given.
    kind : str
        The FMU variable's type (`typed_value`).

    Returns
    -------
    float, int or bool
        The typed value.

    Raises
    ------
    SystemSpecError
        'reference.profile is an Integer: 0.7 is not an integer'.
    """
    try:
        return typed_value(value, kind)
    except SystemSpecError as exc:
        name = KIND_NAMES.get(_kind(kind), f"a {kind}")
        raise SystemSpecError(f"{instance}.{variable} is {name}: {exc}") from None


# ------------------------------------------------------------------------------ overrides
def parse_assignment(text: str) -> Tuple[str, str, str]:
    """Split an override.

    Parameters
    ----------
    text : str
        'instance.variable=value'.

    Returns
    -------
    tuple of str
        (instance, variable, value text); the value is checked against the variable's type by
        `apply_overrides`.

    Raises
    ------
    SystemSpecError
        Text of another shape, naming it.
    """
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise SystemSpecError(f"override {text!r}: expected instance.variable=value")
    key, value = text.split("=", 1)
    inst, var = (s.strip() for s in key.split(".", 1))
    if not inst or not var:
        raise SystemSpecError(f"override {text!r}: expected instance.variable=value")
    return inst, var, value


def plant_parameter_names(modes=None) -> Set[str]:
    """The plant's physical parameters (plant/parameters.py `plant_table`): the names a
    controller that models the plant shares with it."""
    from plant import table1      # plant/ imports scipy (~1 s): not at every command's start
    from plant.parameters import plant_table
    return set(plant_table(table1.MODES if modes is None else modes).names)


def with_plant_copies(parameters: Mapping[str, Mapping[str, object]], names: Mapping[str, Iterable[str]],
                      plant: Optional[str]) -> Dict[str, Dict[str, object]]:
    """`parameters` with every plant value bound on `plant` copied to each component that has a
    parameter of that name (it models the plant) and binds none itself."""
    out = {k: dict(v) for k, v in parameters.items()}
    if plant is None:
        return out
    shared = plant_parameter_names()
    for var, value in parameters.get(plant, {}).items():
        if var not in shared:
            continue
        for inst, inst_names in names.items():
            if inst != plant and var in inst_names and var not in out.get(inst, {}):
                out.setdefault(inst, {})[var] = value
    return out


def apply_overrides(parameters: Mapping[str, Mapping[str, object]], assignments: Sequence[str],
                    kinds: Mapping[str, Mapping[str, str]], plant: Optional[str]) -> Dict[str, Dict[str, object]]:
    """`parameters` with the `instance.variable=value` assignments applied in order, each value
    typed by `check_value` against `kinds[instance][variable]` (the FMU variable's type: what is
    stored is what the FMU gets); a plant physical parameter set on `plant` is set on every
    component that models the plant too (module docstring).

    Parameters
    ----------
    parameters : mapping
        {instance: {variable: value}}, not changed.
    assignments : sequence
        'instance.variable=value' texts, or (instance, variable, value) triples whose value is
        typed already (a sweep's: `check_value` returns it as it is).
    kinds : mapping
        {instance: {variable: FMU type}}: the parameters that can be set.
    plant : str, optional
        The plant's instance (None: no plant values copied).

    Returns
    -------
    dict
        The new {instance: {variable: value}}.

    Raises
    ------
    SystemSpecError
        A malformed assignment, an unknown instance or variable, or a value of the wrong type,
        naming it.
    """
    out = {k: dict(v) for k, v in parameters.items()}
    shared = plant_parameter_names()
    for text in assignments:
        inst, var, raw = parse_assignment(text) if isinstance(text, str) else text
        if inst not in kinds:
            raise SystemSpecError(f"override {text!r}: no instance {inst!r} (instances: {', '.join(kinds)})")
        if var not in kinds[inst]:
            raise SystemSpecError(f"override {text!r}: {inst} has no parameter {var!r}")
        try:
            value = check_value(inst, var, raw, kinds[inst][var])
        except SystemSpecError as exc:
            raise SystemSpecError(f"override {text!r}: {exc}") from None
        targets = [inst]
        if inst == plant and var in shared:
            targets += [k for k, v in kinds.items() if k != plant and var in v]
        for k in targets:
            out.setdefault(k, {})[var] = value
    return out


# ------------------------------------------------------------------------------ the system
@dataclass
class SystemSpec:
    name: str
    components: Dict[str, Path]                      # instance name -> FMU file
    connections: List[Connection]
    parameters: Dict[str, Dict[str, object]] = field(default_factory=dict)   # instance -> {var: value}
    stop_time: float = DEFAULT_STOP_TIME
    description: str = ""
    # the private folder an SSP's FMUs were unpacked into (read_ssp), removed when no copy of
    # this spec refers to it any more, or at exit
    unpacked: Optional["_Unpacked"] = field(default=None, repr=False, compare=False)

    def parameter_kinds(self) -> Dict[str, Dict[str, str]]:
        """instance -> {parameter: "real" / "integer" / "boolean"} of its FMU (from the model
        descriptions; an Enumeration is an integer)."""
        out = {}
        for inst, path in self.components.items():
            try:
                md = read_model_description(str(path))
            except Exception as exc:
                raise SystemSpecError(f"component {inst}: {path} is not a readable FMU ({exc})") from None
            out[inst] = {v.name: _kind(v.type) for v in md.modelVariables if v.causality == "parameter"}
        return out

    def plant_instance(self) -> Optional[str]:
        """The component whose FMU is the SpaceRobotPlant (None if there is none or several)."""
        found = [inst for inst, path in self.components.items()
                 if Path(path).is_file() and read_model_description(str(path)).modelName == PLANT_MODEL]
        return found[0] if len(found) == 1 else None

    def override(self, assignments: Sequence[str]) -> "SystemSpec":
        """Apply `instance.variable=value` overrides in order, each checked against the type of
        the FMU's parameter (`check_value`); `plant.X` sets every component's copy of the plant's X.

        Parameters
        ----------
        assignments : sequence
            As `apply_overrides` takes them.

        Returns
        -------
        SystemSpec
            This spec, changed.

        Raises
        ------
        SystemSpecError
            As `apply_overrides` raises it.
        """
        if assignments:
            self.parameters = apply_overrides(self.parameters, assignments, self.parameter_kinds(),
                                              self.plant_instance())
        return self

    def check(self, instances) -> None:
        """Every connection joins an output to an input of the same unit; every parameter
        binding names a parameter; every input is connected at most once."""
        for name, inst in instances.items():
            for var in self.parameters.get(name, {}):
                v = inst.vars.get(var)
                if v is None:
                    raise SystemSpecError(f"parameter {name}.{var}: no such variable in {inst.path}")
                if v.causality != "parameter":
                    raise SystemSpecError(f"parameter {name}.{var}: causality is {v.causality}, not parameter")
        seen = set()
        for c in self.connections:
            for end, comp, var, want in (("start", c.src, c.src_var, "output"), ("end", c.dst, c.dst_var, "input")):
                if comp not in instances:
                    raise SystemSpecError(f"connection {c}: no instance {comp!r}")
                v = instances[comp].vars.get(var)
                if v is None:
                    raise SystemSpecError(f"connection {c}: {comp} has no variable {var!r}")
                if v.causality != want:
                    raise SystemSpecError(f"connection {c}: {comp}.{var} is {v.causality}, the {end} must be {want}")
            su, du = instances[c.src].vars[c.src_var].unit, instances[c.dst].vars[c.dst_var].unit
            if su != du:
                raise SystemSpecError(f"connection {c}: unit mismatch {su!r} -> {du!r}")
            if (c.dst, c.dst_var) in seen:
                raise SystemSpecError(f"connection {c}: input {c.dst}.{c.dst_var} is connected twice")
            seen.add((c.dst, c.dst_var))

    # -------------------------------------------------------------- changing a system (scripts)
    def copy(self) -> "SystemSpec":
        """A copy that can be changed without changing this one (the FMU files are shared)."""
        import dataclasses
        return dataclasses.replace(self, components=dict(self.components), connections=list(self.connections),
                                   parameters={k: dict(v) for k, v in self.parameters.items()})

    def replace(self, instance: str, fmu, parameters: Optional[Mapping[str, object]] = None) -> "SystemSpec":
        """A copy with `instance`'s FMU replaced by the file `fmu`, the wiring kept.

        Parameters
        ----------
        instance : str
            The component to replace ("actuator", "slow_controller", ...).
        fmu : str or Path
            An FMI 2.0 co-simulation FMU.
        parameters : mapping, optional
            The instance's parameter bindings in the new system (default: its current ones).

        Returns
        -------
        SystemSpec
            The changed copy (this spec is unchanged).

        Raises
        ------
        SystemSpecError
            An unknown instance; not an FMU; a connection of the instance whose variable the
            new FMU lacks or has with another causality or unit (the one connection check,
            `check`); a binding that is no parameter of the new FMU or does not fit its type.

        Examples
        --------
        >>> mine = orchestrator.load_system("practical_wAFA").replace("actuator", "my/DeadZoneActuator.fmu")
        """
        from types import SimpleNamespace
        from .fmu import read_fmu
        if instance not in self.components:
            raise SystemSpecError(f"replace({instance!r}): no instance {instance!r} "
                                  f"(instances: {', '.join(self.components)})")
        try:
            md = read_fmu(fmu)
        except (OSError, ValueError) as exc:
            raise SystemSpecError(f"replace({instance!r}): {exc}") from None
        out = self.copy()
        out.components[instance] = Path(fmu)
        variables = {v.name: v for v in md.modelVariables}
        kept = dict(self.parameters.get(instance, {}) if parameters is None else parameters)
        for var, value in kept.items():
            v = variables.get(var)
            if v is None or v.causality != "parameter":
                why = "has no parameter" if v is None else f"has {var!r} as {v.causality}, not as a parameter"
                raise SystemSpecError(f"replace({instance!r}): {fmu} {why} {var!r}, which the system binds "
                                      f"(to {value!r}); pass parameters={{...}} with the bindings it should get")
            kept[var] = check_value(instance, var, value, v.type)
        out.parameters[instance] = kept
        if not kept:
            out.parameters.pop(instance)
        ends = {instance: SimpleNamespace(vars=variables, path=str(fmu))}
        for c in self.connections:       # the one connection check, on the instances it touches
            if instance in (c.src, c.dst):
                for other in {c.src, c.dst} - {instance}:
                    if other not in ends:
                        omd = read_fmu(self.components[other])
                        ends[other] = SimpleNamespace(vars={v.name: v for v in omd.modelVariables},
                                                      path=str(self.components[other]))
        probe = SystemSpec(self.name, {}, [c for c in self.connections if instance in (c.src, c.dst)])
        try:
            probe.check(ends)
        except SystemSpecError as exc:
            raise SystemSpecError(f"replace({instance!r}, {str(fmu)!r}): {exc}") from None
        return out

    def disconnect(self, *inputs: str) -> "SystemSpec":
        """A copy without the connections that drive the inputs `instance.variable`, which a
        script then sets between intervals (Session.set).

        Parameters
        ----------
        *inputs : str
            "instance.variable" of inputs.

        Returns
        -------
        SystemSpec
            The changed copy.

        Raises
        ------
        SystemSpecError
            An input that no connection drives.

        Examples
        --------
        >>> spec = orchestrator.load_system("practical_wAFA").disconnect("slow_controller.qd1")
        """
        out = self.copy()
        for name in inputs:
            inst, _, var = str(name).partition(".")
            driving = [c for c in out.connections if (c.dst, c.dst_var) == (inst, var)]
            if not driving:
                raise SystemSpecError(f"disconnect({name!r}): no connection drives {name} "
                                      f"(connections end at: {', '.join(sorted({c.dst for c in out.connections}))})")
            out.connections = [c for c in out.connections if c not in driving]
        return out

    def with_settings(self, stop_time: Optional[float] = None, description: Optional[str] = None) -> "SystemSpec":
        """A copy with another DefaultExperiment stop time or description.

        Parameters
        ----------
        stop_time : float, optional
            s, finite and > 0.
        description : str, optional

        Returns
        -------
        SystemSpec
            The changed copy.

        Raises
        ------
        SystemSpecError
            A stop time that is not a finite number > 0.

        Examples
        --------
        >>> spec = orchestrator.load_system("practical_wAFA").with_settings(stop_time=5.0)
        """
        out = self.copy()
        if stop_time is not None:
            try:
                ok = math.isfinite(float(stop_time)) and float(stop_time) > 0
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise SystemSpecError(f"stop_time={stop_time!r}: must be a finite number > 0 (s)")
            out.stop_time = float(stop_time)
        if description is not None:
            out.description = str(description)
        return out

    def to_ssp(self, path) -> Path:
        """Write this system as an SSP 1.0 file with its FMUs (`write_ssp`)."""
        return write_ssp(self, path)


# ------------------------------------------------------------------------------ SSP files
def _stop_time(root: ElementTree.Element) -> float:
    exp = root.find("ssd:DefaultExperiment", SSD_NS)
    if exp is None or exp.get("stopTime") is None:
        return DEFAULT_STOP_TIME
    try:
        stop = float(exp.get("stopTime"))
    except ValueError:
        raise SystemSpecError(f"DefaultExperiment stopTime={exp.get('stopTime')!r} is not a number") from None
    if not (math.isfinite(stop) and stop > 0):
        raise SystemSpecError(f"DefaultExperiment stopTime={stop!r} must be > 0")
    return stop


# The SSP's members are unpacked only up to this many bytes in total (their declared
# uncompressed sizes, checked before anything is read, and the bytes actually written): the
# shipped SSPs unpack to about 12 MB. SPACEROBOT_SSP_MAX_BYTES (or read_ssp's max_bytes)
# overrides it.
SSP_MAX_BYTES = 256 * 2 ** 20
SSP_MAX_BYTES_ENV = "SPACEROBOT_SSP_MAX_BYTES"


class _Unpacked:
    """A private temporary folder holding an SSP's FMUs (tempfile.mkdtemp: a new one for every
    read, nothing next to the .ssp), removed when the last SystemSpec referring to it is
    collected (dataclasses.replace keeps the reference) or at interpreter exit."""

    def __init__(self):
        self.folder = Path(tempfile.mkdtemp(prefix="spacerobot-ssp-"))
        self._finalizer = weakref.finalize(self, shutil.rmtree, str(self.folder), True)

    def remove(self) -> None:
        self._finalizer()


def ssp_max_bytes(max_bytes: Optional[int] = None) -> int:
    """The limit on an SSP's unpacked members: `max_bytes`, else $SPACEROBOT_SSP_MAX_BYTES,
    else SSP_MAX_BYTES."""
    if max_bytes is not None:
        return int(max_bytes)
    text = os.environ.get(SSP_MAX_BYTES_ENV)
    if text is None:
        return SSP_MAX_BYTES
    try:
        limit = int(text)
    except ValueError:
        limit = 0
    if limit <= 0:
        raise SystemSpecError(f"{SSP_MAX_BYTES_ENV}={text!r}: must be a number of bytes > 0")
    return limit


def _archive_member(source: str, names: Set[str], comp: str, path: Path) -> str:
    """`source` of a component, which must name a member of the archive by a plain relative
    path (no absolute path, drive, URI scheme, '..' or '.'), else a SystemSpecError."""
    parts = PurePosixPath(source).parts if source else ()
    if (not parts or source.startswith("/") or "\\" in source or ":" in source
            or any(p in ("", ".", "..") for p in parts)):
        raise SystemSpecError(f"component {comp}: source {source!r} is outside {path}: only FMUs inside the "
                              f"archive are used (e.g. resources/Model.fmu)")
    if source not in names:
        raise SystemSpecError(f"component {comp}: {source} is not in {path}")
    return source


def read_ssp(path, fmu_dir: Optional[Path] = None, max_bytes: Optional[int] = None) -> SystemSpec:
    """Read an .ssp (zip with SystemStructure.ssd and resources/*.fmu): its components (the
    archive's FMUs, unpacked into a private temporary folder that lives as long as the spec
    (`_Unpacked`), or taken by name from `fmu_dir`), connections, parameter bindings (each
    value checked against its FMU parameter's type, `check_value`; plant values copied to the
    components that model the plant and bind none themselves) and the DefaultExperiment's stop
    time.

    Parameters
    ----------
    path : str or Path
        The .ssp file.
    fmu_dir : Path, optional
        Take the FMUs by name from this folder instead of the archive.
    max_bytes : int, optional
        The most the archive may unpack to (`ssp_max_bytes`).

    Returns
    -------
    SystemSpec
        The system.

    Raises
    ------
    SystemSpecError
        A missing or malformed file, a component source outside the archive, an archive
        unpacking to more than `ssp_max_bytes(max_bytes)`, a binding of the wrong type (named).
    """

    path = Path(path)
    if not path.is_file():
        raise SystemSpecError(f"SSP file {path} not found")
    limit = ssp_max_bytes(max_bytes)
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
    except Exception as exc:      # not a zip
        raise SystemSpecError(f"SSP file {path} cannot be read: {type(exc).__name__}: {exc}") from None
    total = sum(i.file_size for i in infos)
    if total > limit:
        raise SystemSpecError(f"SSP file {path}: its members unpack to {total} bytes, more than the limit of "
                              f"{limit} bytes (set {SSP_MAX_BYTES_ENV} to allow more)")
    try:
        ssd = read_ssd(str(path), validate=True)
        with zipfile.ZipFile(path) as zf:
            root = ElementTree.fromstring(zf.read("SystemStructure.ssd"))
    except Exception as exc:      # no SystemStructure.ssd, schema violation
        raise SystemSpecError(f"SSP file {path} cannot be read: {type(exc).__name__}: {exc}") from None
    system = ssd.system
    components, bindings = {}, []
    names = {i.filename for i in infos}
    unpacked = None
    with zipfile.ZipFile(path) as zf:
        for comp in system.elements:
            source = _archive_member(comp.source, names, comp.name, path)
            if fmu_dir is not None:
                fmu = Path(fmu_dir) / Path(source).name
            else:
                if unpacked is None:
                    unpacked = _Unpacked()
                fmu = unpacked.folder.joinpath(*source.split("/"))
                if not fmu.is_file():
                    _unpack(zf, source, fmu, limit, path)
            if not fmu.is_file():
                raise SystemSpecError(f"component {comp.name}: FMU file {fmu} not found")
            components[comp.name] = fmu
            for binding in comp.parameterBindings:
                for pset in binding.parameterValues:
                    for p in pset.parameters:
                        bindings.append((comp.name, p.name, p.value))
    connections = [Connection(c.startElement, c.startConnector, c.endElement, c.endConnector)
                   for c in system.connections]
    spec = SystemSpec(ssd.name, components, connections, {}, _stop_time(root), root.get("description") or "",
                      unpacked)
    kinds = spec.parameter_kinds()
    parameters: Dict[str, Dict[str, object]] = {}
    for comp, name, text in bindings:
        value = text       # not a parameter of the FMU: SystemSpec.check refuses it, naming it
        if name in kinds.get(comp, {}):
            try:
                value = check_value(comp, name, text, kinds[comp][name])
            except SystemSpecError as exc:
                raise SystemSpecError(f"SSP file {path}: parameter binding {exc}") from None
        parameters.setdefault(comp, {})[name] = value
    spec.parameters = with_plant_copies(parameters, kinds, spec.plant_instance())
    return spec


def _unpack(zf: zipfile.ZipFile, member: str, dest: Path, limit: int, path: Path) -> None:
    """Copy one archive member to `dest`, counting the bytes written against `limit`."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    written = 0
    with zf.open(member) as src, open(dest, "wb") as out:
        while True:
            chunk = src.read(1 << 20)
            if not chunk:
                break
            written += len(chunk)
            if written > limit:
                raise SystemSpecError(f"SSP file {path}: {member} unpacks to more than the limit of {limit} bytes "
                                      f"(set {SSP_MAX_BYTES_ENV} to allow more)")
            out.write(chunk)


def write_ssd(spec: SystemSpec, connectors: Dict[str, List[tuple]], units: Dict[str, Dict[str, int]]) -> str:
    """SSD text for `spec`: `connectors[instance]` lists (name, kind, unit) of its variables;
    `units` maps every unit they use to its SI base-unit exponents (ssd:Units, which SSP 1.0
    requires for a connector's unit). Every component's parameter values form one ParameterSet
    named after the system, so that a tool applying one named set (Ecos) applies them all."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssd:SystemStructureDescription {_NS_ATTRS} version="1.0" name={quoteattr(spec.name)}'
             + (f" description={quoteattr(spec.description)}" if spec.description else "") + ">",
             f'  <ssd:System name={quoteattr(spec.name)}>', "    <ssd:Elements>"]
    for name, fmu in spec.components.items():
        lines.append(f'      <ssd:Component name={quoteattr(name)} type="application/x-fmu-sharedlibrary" '
                     f'source={quoteattr("resources/" + Path(fmu).name)}>')
        lines.append("        <ssd:Connectors>")
        for cname, kind, unit in connectors[name]:
            lines.append(f'          <ssd:Connector name={quoteattr(cname)} kind="{kind}"><ssc:Real{"" if unit is None else " unit=" + quoteattr(unit)}/></ssd:Connector>')
        lines.append("        </ssd:Connectors>")
        params = spec.parameters.get(name, {})
        if params:
            lines += ["        <ssd:ParameterBindings>", "          <ssd:ParameterBinding>",
                      "            <ssd:ParameterValues>",
                      f'              <ssv:ParameterSet version="1.0" name={quoteattr(spec.name)}>',
                      "                <ssv:Parameters>"]
            for var, value in params.items():
                if isinstance(value, bool):
                    typed = f'<ssv:Boolean value="{str(value).lower()}"/>'
                elif isinstance(value, int):
                    typed = f'<ssv:Integer value="{value}"/>'
                else:
                    typed = f'<ssv:Real value="{float(value)!r}"/>'
                lines.append(f'                  <ssv:Parameter name={quoteattr(var)}>{typed}</ssv:Parameter>')
            lines += ["                </ssv:Parameters>", "              </ssv:ParameterSet>",
                      "            </ssd:ParameterValues>", "          </ssd:ParameterBinding>",
                      "        </ssd:ParameterBindings>"]
        lines.append("      </ssd:Component>")
    lines.append("    </ssd:Elements>")
    lines.append("    <ssd:Connections>")
    for c in spec.connections:
        lines.append(f'      <ssd:Connection startElement={quoteattr(c.src)} startConnector={quoteattr(c.src_var)} '
                     f'endElement={quoteattr(c.dst)} endConnector={quoteattr(c.dst_var)}/>')
    lines += ["    </ssd:Connections>", "  </ssd:System>", "  <ssd:Units>"]
    used = sorted({unit for rows in connectors.values() for _, _, unit in rows if unit is not None})
    for unit in used:
        if unit not in units:
            raise SystemSpecError(f"unit {unit!r} of a connector has no definition")
        attrs = " ".join(f'{k}="{v}"' for k, v in units[unit].items())
        lines.append(f"    <ssc:Unit name={quoteattr(unit)}><ssc:BaseUnit{' ' + attrs if attrs else ''}/></ssc:Unit>")
    lines += ["  </ssd:Units>",
              f'  <ssd:DefaultExperiment startTime="0.0" stopTime="{float(spec.stop_time)!r}"/>',
              "</ssd:SystemStructureDescription>", ""]
    return "\n".join(lines)


def validate_ssd(text: str) -> List[str]:
    """Problems of an SSD against SSP 1.0 (empty: valid): the SSD schema fmpy ships, each inline
    ParameterSet against the SSV schema (the SSD schema checks their content only laxly), and
    the rule no schema can express: every `unit` names an ssd:Units unit."""
    schema_dir = Path(fmpy.ssp.__file__).parent / "schema"
    root = etree.fromstring(text.encode() if isinstance(text, str) else text)
    problems = []
    ssd_schema = etree.XMLSchema(file=str(schema_dir / "SystemStructureDescription.xsd"))
    if not ssd_schema.validate(root):
        problems += [f"SSD schema, line {e.line}: {e.message}" for e in ssd_schema.error_log]
    ssv_schema = etree.XMLSchema(file=str(schema_dir / "SystemStructureParameterValues.xsd"))
    for ps in root.iterfind(".//ssd:ParameterValues/ssv:ParameterSet", SSD_NS):
        if not ssv_schema.validate(etree.ElementTree(ps)):
            problems += [f"SSV schema, line {ps.sourceline}: {e.message}" for e in ssv_schema.error_log]
    units = {u.get("name") for u in root.iterfind("ssd:Units/ssc:Unit", SSD_NS)}
    for el in root.iter():
        unit = el.get("unit") if isinstance(el.tag, str) else None
        if unit is not None and unit not in units:
            problems.append(f"line {el.sourceline}: unit {unit!r} is not defined in ssd:Units")
    return problems


def pack_ssp(ssd_file: Path, fmu_dir: Path, out: Path) -> Path:
    """Zip an SSD with the FMUs it references into an .ssp, reproducibly (fixed member order,
    timestamps and permissions: fmus/build_cache.py).

    Parameters
    ----------
    ssd_file : Path
        The SSD.
    fmu_dir : Path
        The folder holding the FMUs its components name (`resources/<name>.fmu`).
    out : Path
        The .ssp to write.

    Returns
    -------
    Path
        The .ssp written.

    Raises
    ------
    SystemSpecError
        An FMU the SSD names that is not in `fmu_dir`.
    """
    text = Path(ssd_file).read_text()
    out.parent.mkdir(parents=True, exist_ok=True)
    members = [("SystemStructure.ssd", text.encode(), zipfile.ZIP_DEFLATED)]
    for source in sorted(set(re.findall(r'source="(resources/[^"]+\.fmu)"', text))):
        fmu = Path(fmu_dir) / Path(source).name
        if not fmu.is_file():
            raise SystemSpecError(f"{ssd_file}: {fmu} not built")
        members.append((source, fmu.read_bytes(), zipfile.ZIP_DEFLATED))
    return write_zip(out, members)


def ssd_of(spec: SystemSpec) -> str:
    """The SSD text of `spec`: its connectors (every input and output) and units read from its
    FMUs' model descriptions, then `write_ssd` (for a shipped scenario read from its .ssp this
    is the shipped SSD, byte for byte: tests/test_api.py)."""
    from fmpy import read_model_description
    connectors, units = {}, {}
    for inst, path in spec.components.items():
        try:
            md = read_model_description(str(path))
        except Exception as exc:
            raise SystemSpecError(f"component {inst}: {path} is not a readable FMU ({exc})") from None
        connectors[inst] = [(v.name, v.causality, v.unit) for v in md.modelVariables
                            if v.causality in ("input", "output")]
        for u in md.unitDefinitions:
            b = u.baseUnit
            units[u.name] = {k: getattr(b, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
                             if b is not None and getattr(b, k)}
    return write_ssd(spec, connectors, units)


def write_ssp(spec: SystemSpec, path) -> Path:
    """`spec` as an SSP 1.0 file at `path`: its SSD (`ssd_of`) and each component's FMU under
    resources/ (by file name: two different files of one name are refused), zipped
    reproducibly; the path. Any host that reads SSP 1.0 runs it (libcosim, Ecos, our master)."""
    from fmus.build_cache import write_zip
    by_name: Dict[str, Path] = {}
    for inst, fmu in spec.components.items():
        fmu = Path(fmu)
        if not fmu.is_file():
            raise SystemSpecError(f"component {inst}: FMU file {fmu} not found")
        other = by_name.setdefault(fmu.name, fmu)
        if other.resolve() != fmu.resolve() and other.read_bytes() != fmu.read_bytes():
            raise SystemSpecError(f"component {inst}: {fmu} and {other} are different FMUs of one file name "
                                  f"{fmu.name!r}: rename one (an SSP holds resources/{fmu.name} once)")
    text = ssd_of(spec)
    members = [("SystemStructure.ssd", text.encode(), zipfile.ZIP_DEFLATED)]
    members += [(f"resources/{name}", fmu.read_bytes(), zipfile.ZIP_DEFLATED) for name, fmu in sorted(by_name.items())]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_zip(path, members)
