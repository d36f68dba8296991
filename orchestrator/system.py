"""A co-simulation system as plain data: `SystemSpec` (components, connections, parameter
bindings, stop time) and `Connection`, with the changes a script makes to one (`override`,
`replace`, `disconnect`, `with_settings`).

Typed values and overrides live in orchestrator/overrides.py, SSP 1.0 files (read, write,
validate) in orchestrator/ssp.py; their names are importable from here too.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Dict, List, Mapping, Optional, Sequence

from fmpy import read_model_description

from .errors import SystemSpecError
from .fmu import read_fmu
# overrides.py and ssp.py hold these; re-exported so that `from orchestrator.system import ...` keeps working
from .overrides import (INTEGER_RANGE, KIND_NAMES, _kind, apply_overrides, check_value, parse_assignment,
                        plant_parameter_names, typed_value, with_plant_copies)
from .ssp import (SSD_NS, SSP_MAX_BYTES, SSP_MAX_BYTES_ENV, pack_ssp, read_ssp, ssd_of, ssp_max_bytes, validate_ssd,
                  write_ssd, write_ssp)

if TYPE_CHECKING:
    from .ssp import _Unpacked

__all__ = ["SystemSpecError", "Connection", "SystemSpec", "SSD_NS", "PLANT_MODEL", "DEFAULT_STOP_TIME",
           "INTEGER_RANGE", "KIND_NAMES", "typed_value", "check_value", "parse_assignment", "plant_parameter_names",
           "with_plant_copies", "apply_overrides", "SSP_MAX_BYTES", "SSP_MAX_BYTES_ENV", "ssp_max_bytes", "read_ssp",
           "write_ssd", "validate_ssd", "pack_ssp", "ssd_of", "write_ssp"]

PLANT_MODEL = "SpaceRobotPlant"
# The paper's horizon (plant/table1.py STOP_TIME, equal by tests/test_report.py: plant/ is not
# imported here, it adds 2-3 s to every command's start), for an SSP without a stop time.
DEFAULT_STOP_TIME = 20.0


@dataclass(frozen=True)
class Connection:
    src: str
    src_var: str
    dst: str
    dst_var: str

    def __str__(self):
        return f"{self.src}.{self.src_var} -> {self.dst}.{self.dst_var}"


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
