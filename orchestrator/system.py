"""A co-simulation system as plain data, read from (and written to) SSP 1.0.

An SSP file is a zip holding `SystemStructure.ssd` and the FMUs under `resources/`. We read
it with `fmpy.ssp.ssd.read_ssd`; components, connections and parameter bindings become a
`SystemSpec`. Command-line overrides (`instance.variable=value`) are applied on top.
"""
from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence
from xml.sax.saxutils import quoteattr

SSD_NS = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
          'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
          'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"')


class SystemSpecError(ValueError):
    """An inconsistent system description: the message names the culprit."""


@dataclass(frozen=True)
class Connection:
    src: str
    src_var: str
    dst: str
    dst_var: str

    def __str__(self):
        return f"{self.src}.{self.src_var} -> {self.dst}.{self.dst_var}"


@dataclass
class SystemSpec:
    name: str
    components: Dict[str, Path]                      # instance name -> FMU file
    connections: List[Connection]
    parameters: Dict[str, Dict[str, object]] = field(default_factory=dict)   # instance -> {var: value}
    stop_time: float = 20.0

    def override(self, assignments: Sequence[str]) -> "SystemSpec":
        """Apply `instance.variable=value` overrides (numbers, true/false)."""
        for a in assignments:
            if "=" not in a or "." not in a.split("=", 1)[0]:
                raise SystemSpecError(f"override {a!r}: expected instance.variable=value")
            key, value = a.split("=", 1)
            inst, var = key.split(".", 1)
            if inst not in self.components:
                raise SystemSpecError(f"override {a!r}: no instance {inst!r} (instances: {', '.join(self.components)})")
            v = value.strip().lower()
            try:
                parsed = True if v == "true" else False if v == "false" else float(value)
            except ValueError:
                raise SystemSpecError(f"override {a!r}: {value!r} is not a number, true or false") from None
            self.parameters.setdefault(inst, {})[var] = parsed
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


def read_ssp(path, fmu_dir: Optional[Path] = None) -> SystemSpec:
    """Read an .ssp (zip with SystemStructure.ssd and resources/*.fmu). The FMUs are extracted
    next to it (or taken from `fmu_dir` if given)."""
    from fmpy.ssp.ssd import read_ssd

    path = Path(path)
    if not path.is_file():
        raise SystemSpecError(f"SSP file {path} not found")
    try:
        ssd = read_ssd(str(path), validate=True)
    except Exception as exc:      # not a zip, no SystemStructure.ssd, schema violation
        raise SystemSpecError(f"SSP file {path} cannot be read: {type(exc).__name__}: {exc}") from None
    system = ssd.system
    components, parameters = {}, {}
    unpack = path.with_suffix("")
    with zipfile.ZipFile(path) as zf:
        for comp in system.elements:
            source = comp.source
            if fmu_dir is not None:
                fmu = Path(fmu_dir) / Path(source).name
            else:
                unpack.mkdir(exist_ok=True)
                try:
                    zf.extract(source, unpack)
                except KeyError:
                    raise SystemSpecError(f"component {comp.name}: {source} is not in {path}") from None
                fmu = unpack / source
            if not fmu.is_file():
                raise SystemSpecError(f"component {comp.name}: FMU file {fmu} not found")
            components[comp.name] = fmu
            for binding in comp.parameterBindings:
                for pset in binding.parameterValues:
                    for p in pset.parameters:
                        value = {"Real": float, "Integer": int,
                                 "Boolean": lambda s: s.strip().lower() in ("true", "1")}[p.type](p.value)
                        parameters.setdefault(comp.name, {})[p.name] = value
    connections = [Connection(c.startElement, c.startConnector, c.endElement, c.endConnector)
                   for c in system.connections]
    stop = 20.0
    return SystemSpec(ssd.name, components, connections, parameters, stop)


def write_ssd(spec: SystemSpec, connectors: Dict[str, List[tuple]], description: str = "") -> str:
    """SSD text for `spec`: `connectors[instance]` lists (name, kind, unit) of its variables."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssd:SystemStructureDescription {SSD_NS} version="1.0" name={quoteattr(spec.name)}'
             + (f" description={quoteattr(description)}" if description else "") + ">",
             f'  <ssd:System name={quoteattr(spec.name)}>', "    <ssd:Elements>"]
    for name, fmu in spec.components.items():
        lines.append(f'      <ssd:Component name={quoteattr(name)} type="application/x-fmu-sharedlibrary" '
                     f'source={quoteattr("resources/" + Path(fmu).name)}>')
        lines.append("        <ssd:Connectors>")
        for cname, kind, unit in connectors[name]:
            lines.append(f'          <ssd:Connector name={quoteattr(cname)} kind="{kind}"><ssc:Real unit={quoteattr(unit)}/></ssd:Connector>')
        lines.append("        </ssd:Connectors>")
        params = spec.parameters.get(name, {})
        if params:
            lines += ["        <ssd:ParameterBindings>", "          <ssd:ParameterBinding>",
                      "            <ssd:ParameterValues>", f'              <ssv:ParameterSet version="1.0" name={quoteattr(name + "_parameters")}>',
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
    lines += ["    </ssd:Connections>", "  </ssd:System>",
              f'  <ssd:DefaultExperiment startTime="0.0" stopTime="{spec.stop_time!r}"/>',
              "</ssd:SystemStructureDescription>", ""]
    return "\n".join(lines)


def pack_ssp(ssd_file: Path, fmu_dir: Path, out: Path) -> Path:
    """Zip an SSD with the FMUs it references into an .ssp."""
    import re
    text = Path(ssd_file).read_text()
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", text)
        for source in sorted(set(re.findall(r'source="(resources/[^"]+\.fmu)"', text))):
            fmu = Path(fmu_dir) / Path(source).name
            if not fmu.is_file():
                raise SystemSpecError(f"{ssd_file}: {fmu} not built")
            zf.write(fmu, source)
    return out
