"""SSP 1.0 files: read an .ssp into a `SystemSpec` (`read_ssp`, its FMUs unpacked into a
private temporary folder, within a size limit), write one (`write_ssd`, `ssd_of`, `pack_ssp`,
`write_ssp`) and check an SSD against the standard's schemas (`validate_ssd`).

An SSP file is a zip holding `SystemStructure.ssd` and the FMUs under `resources/`. We read
it with `fmpy.ssp.ssd.read_ssd` (its DefaultExperiment ourselves: fmpy skips it); components,
connections and parameter bindings become a `SystemSpec`, each binding checked by
orchestrator/overrides.py `check_value`.
"""
from __future__ import annotations

import math
import os
import re
import shutil
import tempfile
import weakref
import zipfile
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING, Dict, List, Optional, Set
from xml.etree import ElementTree
from xml.sax.saxutils import quoteattr

import fmpy.ssp
from fmpy import read_model_description
from fmpy.ssp.ssd import read_ssd
from lxml import etree

from fmus.build_cache import write_zip

from .errors import SystemSpecError
from .overrides import check_value, with_plant_copies

if TYPE_CHECKING:
    from .system import SystemSpec

__all__ = ["SSD_NS", "SSP_MAX_BYTES", "SSP_MAX_BYTES_ENV", "ssp_max_bytes", "read_ssp", "write_ssd", "validate_ssd",
           "pack_ssp", "ssd_of", "write_ssp"]

SSD_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
          "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
_NS_ATTRS = " ".join(f'xmlns:{k}="{v}"' for k, v in SSD_NS.items())


# ------------------------------------------------------------------------------ SSP files
def _stop_time(root: ElementTree.Element, default: float) -> float:
    exp = root.find("ssd:DefaultExperiment", SSD_NS)
    if exp is None or exp.get("stopTime") is None:
        return default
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
    # system.py imports this module (SystemSpec.to_ssp, its re-exports): SystemSpec at call time
    from .system import DEFAULT_STOP_TIME, Connection, SystemSpec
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
    spec = SystemSpec(ssd.name, components, connections, {}, _stop_time(root, DEFAULT_STOP_TIME),
                      root.get("description") or "", unpacked)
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
