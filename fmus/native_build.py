"""Build the native FMI 2.0 and FMI 3.0 co-simulation FMUs (fmus/native/): plain C, nothing from
Python at run time, beside the pythonfmu FMUs of the same models.

One generic wrapper per standard (fmus/native/fmi2/fmi2Functions.c, fmus/native/fmi3/fmi3Functions.c,
both on fmus/native/common/core.c: the instance, its messages, checks and FMU state, written once)
and one small model file per component (fmus/native/models/, the contract fmus/native/common/model.h),
in the manner of the Modelica Reference-FMUs (`STANDARDS`: what differs). All model declarations
come from one place, the pythonfmu FMU's model description as built (fmus/base.py and
fmus/model_description.py generate it from the parameter tables and registrations):

- the native model description is that file with only the modelIdentifier, the GUID, the
  generation tool and the CoSimulation element (capability flags, SourceFiles) changed
  (`native_model_description`): every variable keeps its name, value reference, causality,
  variability, type, start, unit and dependencies; the FMI 3.0 one is that file in FMI 3.0 terms
  (`fmi3_model_description`: Float64 / Int32 / Boolean, the same dependencies by value reference,
  the independent variable `time`), with sources/buildDescription.xml (`build_description`);
- the C header of the model file (`<Model>_config.h`, `config_header`) is generated from it:
  the variable table by value reference, `VR_<name>` for each variable, `SR_VRS_<family>` for
  each numbered family (b_l1, b_l2 -> SR_VRS_b_l), and from the Python tables what the model
  description does not hold (the integer choices' texts, the chatter-watch constants, the plant's
  structure: PLANT_MODES, fixed when the FMU is built).

A model file may need C files beyond itself (MODELS: the plant's set-up, fmus/native/*.c), compiled
with it and shipped under sources/ at their repository paths.

The FMU, `<out>/<Model>.fmu` (build/fmus/native: FMI 2.0, build/fmus/fmi3: FMI 3.0):
modelDescription.xml, binaries/<platform>/<Model>.so (`compile_binary`: linux64, x86_64-linux),
sources/ (what was compiled, with the command in sources/README.txt) and, when the pythonfmu
FMU carries it, its validation kit extra/validation/ (`kit_members`), written reproducibly
(fmus/build_cache.py `write_zip`). Compiled with plant/native.py's compiler and flags
(-O2 -ffp-contract=off, -fPIC -shared, no -march) and a linker version script that exports the
fmi2 (fmi3) functions only. The GUID (FMI 3.0: the instantiationToken, in braces) is derived
from the content as fmus/build.py `content_guid` does, over every member but the binary (a
function of the sources, the compiler and the flags, which are hashed too), so the GUID can be
compiled into the binary, which checks it at fmi2Instantiate / fmi3InstantiateCoSimulation.
"""
from __future__ import annotations

import hashlib
import re
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr
from typing import Dict, Iterable, Optional
from xml.etree import ElementTree as ET

from fmus import build_cache, native_windows
from fmus.build import FMUS, REPO, content_guid

NATIVE = REPO / "fmus" / "native"
DEFAULT_OUT = REPO / "build" / "fmus" / "native"
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
FMI3_HEADERS = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h", "LICENSE-fmi3-headers.txt")
# what both wrappers share (the instance, its messages, checks and FMU state) and the model contract
COMMON = ("common/core.c", "common/core.h", "common/model.h")
# modelIdentifier: the pythonfmu FMU's (a drop-in: the validation kit's interface check compares it,
# so the shipped references apply unchanged; hosts load each FMU's library by its full path)
SUFFIX = ""
PLATFORM = "linux64"
EXPORTS = "{\n  global: fmi2*;\n  local: *;\n};\n"


@dataclass(frozen=True)
class Standard:
    """What differs between the FMI 2.0 and the FMI 3.0 FMUs of the same model files."""
    version: str            # fmiVersion
    wrapper: str            # the generic wrapper, under fmus/native (and sources/)
    headers: tuple          # fmus/native/include -> sources/include
    platform: str           # binaries/<platform> of this machine's build (Linux x86-64)
    exports: str            # the linker version script
    default_out: Path


STANDARDS = {
    "2.0": Standard("2.0", "fmi2/fmi2Functions.c", FMI_HEADERS, PLATFORM, EXPORTS, DEFAULT_OUT),
    "3.0": Standard("3.0", "fmi3/fmi3Functions.c", FMI3_HEADERS, "x86_64-linux",
                    "{\n  global: fmi3*;\n  local: *;\n};\n", REPO / "build" / "fmus" / "fmi3"),
}
# FMI 3.0's CoSimulation flags (the FMI 2.0 ones' counterparts; no event mode, no early return)
CAPABILITIES3 = {"needsExecutionTool": "false", "canBeInstantiatedOnlyOncePerProcess": "false",
                 "canGetAndSetFMUState": "true", "canSerializeFMUState": "true",
                 "providesDirectionalDerivatives": "false", "providesAdjointDerivatives": "false",
                 "canHandleVariableCommunicationStepSize": "true", "maxOutputDerivativeOrder": "0",
                 "providesIntermediateUpdate": "false", "mightReturnEarlyFromDoStep": "false",
                 "canReturnEarlyAfterIntermediateUpdate": "false", "hasEventMode": "false",
                 "providesEvaluateDiscreteStates": "false"}
CAPABILITIES = {"needsExecutionTool": "false", "canHandleVariableCommunicationStepSize": "true",
                "canInterpolateInputs": "false", "canBeInstantiatedOnlyOncePerProcess": "false",
                "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
                "canNotUseMemoryManagementFunctions": "false", "providesDirectionalDerivative": "false"}
# pow is libm's, as Python's float ** calls it: gcc turns pow(x, 2) into x * x, which differs
# from glibc's pow (< 0.52 ulp, not always correctly rounded) by an ulp in rare cases (measured:
# the quintic's rate at t = 0.075 s of a 0.2 s profile)
EXTRA_CFLAGS = ("-fno-builtin-pow",)
GENERATION_TOOL = "space-robot-fmi native (fmus/native_build.py)"
# the validation kit's folder (orchestrator/validation/references.py FOLDER), copied from the pythonfmu FMU
KIT = "extra/validation/"


def _chatter_constants() -> Dict[str, object]:
    from fmus import dead_zone_fmu
    return {"CHATTER_STEPS": dead_zone_fmu.CHATTER_STEPS, "CHATTER_MIN": float(dead_zone_fmu.CHATTER_MIN)}


def _plant_constants() -> Dict[str, object]:
    from fmus.plant_fmu import SpaceRobotPlant
    from plant.parameters import StateLayout
    modes = tuple(SpaceRobotPlant.MODES)
    return {"PLANT_N_LINKS": len(modes), "PLANT_MODES": modes, "PLANT_N": StateLayout(modes).n}


def _slow_constants() -> Dict[str, object]:
    """The plant's structure and the plant fields the SlowController does not carry, at
    PlantParameters' defaults (its pythonfmu FMU's copy of the plant has them)."""
    from fmus.slow_controller_fmu import SlowController
    from plant.parameters import PlantParameters, StateLayout
    modes = tuple(SlowController.MODES)
    d = PlantParameters.for_structure(modes)
    return {"PLANT_N_LINKS": len(modes), "PLANT_MODES": modes, "PLANT_N": StateLayout(modes).n,
            "PLANT_EI": tuple(float(x) for x in d.EI), "PLANT_K_CHI": float(d.k_chi),
            "PLANT_DAMPING": tuple(float(x) for x in d.modal_damping)}


def _fast_constants() -> Dict[str, object]:
    """The plant's structure, its default modal damping (not a FastController parameter) and the
    too-large-step warning's tolerance (fmus/fast_controller_fmu.py)."""
    from fmus import fast_controller_fmu
    from plant.parameters import PlantParameters, StateLayout
    modes = tuple(fast_controller_fmu.FastController.MODES)
    d = PlantParameters.for_structure(modes)
    return {"PLANT_N_LINKS": len(modes), "PLANT_MODES": modes, "PLANT_N": StateLayout(modes).n,
            "PLANT_DAMPING": tuple(float(x) for x in d.modal_damping),
            "STEP_TOLERANCE": float(fast_controller_fmu.STEP_TOLERANCE)}


_PLANT_C = ("fmus/native/plant_checks.c", "fmus/native/plant_setup.c", "fmus/native/eigen.c")
_FAST_H = ("controllers/kernel.c", "plant/kernel.c", "plant/kernel_common.h", "fmus/native/controller_checks.h",
           "fmus/native/plant_checks.h", "fmus/native/plant_setup.h", "fmus/native/rigid_fit.h",
           "fmus/native/fast_setup.h", "fmus/native/lqr.h", "fmus/native/riccati.h", "fmus/native/eigen.h",
           "fmus/native/linalg.h", "fmus/native/pyfmt.h")
_FAST_C = _PLANT_C + ("fmus/native/controller_checks.c", "fmus/native/rigid_fit.c", "fmus/native/fast_setup.c",
                      "fmus/native/lqr.c", "fmus/native/riccati.c")
_SLOW_H = ("controllers/kernel.c", "plant/kernel.c", "plant/kernel_common.h", "fmus/native/controller_checks.h",
           "fmus/native/plant_checks.h", "fmus/native/plant_setup.h", "fmus/native/rigid_fit.h",
           "fmus/native/slow_setup.h", "fmus/native/eigen.h", "fmus/native/linalg.h", "fmus/native/pyfmt.h")
_SLOW_C = _PLANT_C + ("fmus/native/controller_checks.c", "fmus/native/rigid_fit.c", "fmus/native/slow_setup.c")
# model -> (model file in fmus/native/models, repository files it #includes by path under sources/,
#           constants from the Python sources, further repository C files compiled with it)
MODELS = {
    "Reference": ("reference.c", (), dict, ()),
    "DeadZoneActuator": ("dead_zone.c", ("controllers/kernel.c", "plant/kernel_common.h"), _chatter_constants, ()),
    "SpaceRobotPlant": ("plant.c", ("plant/kernel.c", "plant/kernel_common.h", "fmus/native/plant_checks.h",
                                    "fmus/native/plant_setup.h", "fmus/native/eigen.h", "fmus/native/pyfmt.h"),
                        _plant_constants, _PLANT_C),
    "SlowController": ("slow_controller.c", _SLOW_H, _slow_constants, _SLOW_C),
    "FastController": ("fast_controller.c", _FAST_H, _fast_constants, _FAST_C),
}


class NativeBuildError(RuntimeError):
    """No compiler, a failed compilation, or a model without a native model file."""


def identifier(model: str) -> str:
    return model + SUFFIX


# ------------------------------------------------------------------ model description
def source_files(model: str, fmi: str = "2.0") -> list:
    """The C files compiled into the binary, relative to sources/ (the model description's
    SourceFiles in FMI 2.0, sources/buildDescription.xml in FMI 3.0, the compile command)."""
    file, _, _, sources = MODELS[model]
    return [STANDARDS[fmi].wrapper, "common/core.c", f"models/{file}", *sources]


def native_model_description(xml: bytes, model: str, guid: str) -> bytes:
    """The pythonfmu FMU's modelDescription.xml with only modelIdentifier, GUID, generation tool
    and the CoSimulation element changed (its capability flags, and the SourceFiles it is built
    from: a source FMU); text edits, every other byte stays."""
    text = xml.decode("utf-8")
    head = re.search(r"<fmiModelDescription\b[^>]*>", text, re.S)
    cosim = re.search(r"<CoSimulation\b[^>]*/>", text, re.S)
    if head is None or cosim is None:
        raise NativeBuildError(f"{model}: modelDescription.xml without fmiModelDescription or CoSimulation")
    new_head = re.sub(r'(\sguid=")[^"]*(")', rf"\g<1>{guid}\g<2>", head.group(0), count=1)
    new_head = re.sub(r'(\sgenerationTool=")[^"]*(")', rf"\g<1>{GENERATION_TOOL}\g<2>", new_head, count=1)
    new_head = re.sub(r'\sgenerationDateAndTime="[^"]*"', "", new_head)
    attrs = dict(CAPABILITIES, modelIdentifier=identifier(model))
    files = "".join(f'\n\t\t\t<File name="{f}"/>' for f in source_files(model))
    new_cosim = ("<CoSimulation " + " ".join(f'{k}="{v}"' for k, v in attrs.items()) + ">"
                 f"\n\t\t<SourceFiles>{files}\n\t\t</SourceFiles>\n\t</CoSimulation>")
    text = text[:cosim.start()] + new_cosim + text[cosim.end():]
    text = text.replace(head.group(0), new_head, 1)
    return text.encode("utf-8")


_FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def fmi3_model_description(xml: bytes, model: str, token: str) -> bytes:
    """The FMI 3.0 model description from the pythonfmu FMU's FMI 2.0 one (the same parameter
    tables): every variable as Float64 / Int32 / Boolean with the same name, value reference,
    description, causality, variability, initial, start and unit; the same units, log categories
    (fmi2 -> fmi3 in their descriptions) and default experiment; ModelStructure Output and
    InitialUnknown with the FMI 2.0 dependencies translated from variable indices to value
    references; the independent variable `time` (at the value reference after the last); the
    instantiation token `token`; CoSimulation with CAPABILITIES3."""
    root = ET.fromstring(xml)
    svs = list(root.find("ModelVariables"))
    vr_of = {i + 1: int(sv.get("valueReference")) for i, sv in enumerate(svs)}     # FMI 2.0 index -> vr

    def attrs(pairs) -> str:
        return "".join(f" {k}={quoteattr(v)}" for k, v in pairs if v is not None)

    head = [(k, root.get(k)) for k in ("modelName", "description", "author", "license", "version", "copyright")]
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<fmiModelDescription fmiVersion="3.0"{attrs(head[:1])} instantiationToken={quoteattr(token)}'
           f'{attrs(head[1:])} generationTool={quoteattr(GENERATION_TOOL)}'
           f'{attrs([("variableNamingConvention", root.get("variableNamingConvention"))])}>',
           f'\t<CoSimulation modelIdentifier="{identifier(model)}"{attrs(CAPABILITIES3.items())}/>']
    units = root.find("UnitDefinitions")
    if units is not None:
        out.append("\t<UnitDefinitions>")
        for u in units:
            inner = [f"\t\t\t<{c.tag}{attrs(c.attrib.items())}/>" for c in u]
            out += ([f"\t\t<Unit{attrs(u.attrib.items())}>", *inner, "\t\t</Unit>"] if inner
                    else [f"\t\t<Unit{attrs(u.attrib.items())}/>"])
        out.append("\t</UnitDefinitions>")
    cats = root.find("LogCategories")
    if cats is not None:
        out.append("\t<LogCategories>")
        out += [f"\t\t<Category{attrs((k, v.replace('fmi2', 'fmi3')) for k, v in c.attrib.items())}/>" for c in cats]
        out.append("\t</LogCategories>")
    de = root.find("DefaultExperiment")
    if de is not None:
        out.append(f"\t<DefaultExperiment{attrs(de.attrib.items())}/>")
    out.append("\t<ModelVariables>")
    for sv in svs:
        (typed,) = [c for c in sv if c.tag in _TYPES]
        pairs = [(k, sv.get(k)) for k in ("name", "valueReference", "description", "causality", "variability", "initial")]
        pairs += [("start", typed.get("start")), ("unit", typed.get("unit"))]
        out.append(f"\t\t<{_FMI3_TYPES[typed.tag]}{attrs(pairs)}/>")
    # FMI 3.0's independent variable, at the first free value reference (fmi3Functions.c TIME_VR)
    out.append(f'\t\t<Float64 name="time" valueReference="{len(svs)}" causality="independent" '
               'variability="continuous" description="Simulation time"/>')
    out.append("\t</ModelVariables>")
    out.append("\t<ModelStructure>")
    structure = root.find("ModelStructure")
    for group, tag in (("Outputs", "Output"), ("InitialUnknowns", "InitialUnknown")):
        for u in structure.find(group) if structure.find(group) is not None else ():
            deps = u.get("dependencies")
            deps = None if deps is None else " ".join(str(vr_of[int(i)]) for i in deps.split())
            pairs = [("valueReference", str(vr_of[int(u.get("index"))])), ("dependencies", deps),
                     ("dependenciesKind", u.get("dependenciesKind"))]
            out.append(f"\t\t<{tag}{attrs(pairs)}/>")
    out += ["\t</ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(out).encode("utf-8")


def build_description(model: str) -> bytes:
    """sources/buildDescription.xml of the FMI 3.0 FMU: the C files and include folders of its
    binary (fmpy.build.build_platform_binary builds it from them)."""
    files = "".join(f'\n\t\t\t<SourceFile name="{f}"/>' for f in source_files(model, "3.0"))
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiBuildDescription fmiVersion="3.0">\n'
            f'\t<BuildConfiguration modelIdentifier="{identifier(model)}">\n'
            f'\t\t<SourceFileSet language="C99" compilerOptions="{_flags()}">{files}\n'
            f'\t\t\t<IncludeDirectory name="include"/>\n\t\t\t<IncludeDirectory name="."/>\n'
            f'\t\t</SourceFileSet>\n\t\t<Library name="m"/>\n\t</BuildConfiguration>\n'
            f'</fmiBuildDescription>\n').encode()


def _flags() -> str:
    """The compiler flags of the binary (plant/native.py's and EXTRA_CFLAGS), without -fPIC -shared."""
    from plant import native
    return " ".join(f for f in native.CFLAGS + EXTRA_CFLAGS if f not in ("-fPIC", "-shared"))


def model_description(xml: bytes, model: str, guid: str, fmi: str = "2.0") -> bytes:
    """The native FMU's model description in standard `fmi` from the pythonfmu FMU's."""
    return native_model_description(xml, model, guid) if fmi == "2.0" else fmi3_model_description(xml, model, guid)


# ------------------------------------------------------------------ the generated header
_TYPES = {"Real": "SR_REAL", "Integer": "SR_INTEGER", "Boolean": "SR_BOOLEAN"}
_CAUSALITIES = {"parameter": "SR_PARAMETER", "input": "SR_INPUT", "output": "SR_OUTPUT"}
_FAMILY = re.compile(r"^(.*?)(\d+)$")


def variables(xml: bytes):
    """[(vr, name, type, causality, variability, start)] in value-reference order (checked
    0..n-1, as the wrapper indexes its values by value reference)."""
    root = ET.fromstring(xml)
    out = []
    for sv in root.find("ModelVariables"):
        (typed,) = [c for c in sv if c.tag in _TYPES]
        out.append((int(sv.get("valueReference")), sv.get("name"), typed.tag, sv.get("causality"),
                    sv.get("variability"), typed.get("start")))
    out.sort()
    if [v[0] for v in out] != list(range(len(out))):
        raise NativeBuildError("value references are not 0..n-1")
    return out


def _c_name(name: str) -> str:
    return re.sub(r"\W", "_", name)


def _c_value(v) -> str:
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, tuple):      # an array initializer
        return "{" + ", ".join(_c_value(x) for x in v) + "}"
    return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'


def _start(type_: str, start: Optional[str]) -> str:
    if start is None:
        return "0.0"
    if type_ == "Boolean":
        return "1.0" if start in ("true", "1") else "0.0"
    return repr(float(start))


def _choices(model: str) -> Dict[str, tuple]:
    """Integer parameters with choices (the FMU's parameter tables): name -> choices."""
    import importlib
    spec = FMUS[model]
    cls = getattr(importlib.import_module(f"fmus.{spec.module}"), spec.class_name)
    slave = cls(instance_name="native_build")
    return {e.name: e.choices for e in slave._table if e.choices is not None}


def config_header(model: str, xml: bytes, guid: str) -> str:
    """The C header of the model's value references, variable table and constants."""
    vs = variables(xml)
    for vr, name, type_, causality, variability, _ in vs:
        if causality not in _CAUSALITIES or type_ not in _TYPES:
            raise NativeBuildError(f"{model}: {name} is a {causality} {type_}: the wrapper has no such variables")
    lines = [f"/* Generated by fmus/native_build.py from the {model} FMU's model description (the pythonfmu",
             " * FMU as built) and its parameter tables: do not edit. */",
             f"#ifndef SR_CONFIG_{_c_name(model)}_H", f"#define SR_CONFIG_{_c_name(model)}_H", "",
             f'#define SR_IDENTIFIER "{identifier(model)}"', f'#define SR_GUID "{guid}"',
             f"#define SR_N_VARS {len(vs)}", "",
             "static const sr_var SR_VARS[SR_N_VARS] SR_UNUSED = {"]
    for vr, name, type_, causality, _, start in vs:
        lines.append(f'    {{"{name}", {_TYPES[type_]}, {_CAUSALITIES[causality]}, {_start(type_, start)}}}, /* {vr} */')
    lines += ["};", "", "enum {"]
    lines += [f"    VR_{_c_name(name)} = {vr}," for vr, name, *_ in vs]
    lines += ["};", ""]
    families: Dict[str, list] = {}
    for vr, name, *_ in vs:
        m = _FAMILY.match(name)
        if m:
            families.setdefault(m.group(1), []).append((int(m.group(2)), vr))
    for prefix, members in families.items():
        members.sort()
        lines.append(f"#define SR_N_{_c_name(prefix)} {len(members)}")
        lines.append(f"static const unsigned SR_VRS_{_c_name(prefix)}[{len(members)}] SR_UNUSED = "
                     f"{{{', '.join(str(vr) for _, vr in members)}}};  /* {prefix}{members[0][0]}.. */")
    lines.append("")
    for name, choices in _choices(model).items():
        text = " or ".join(f"{i} ({c})" for i, c in enumerate(choices))
        lines += [f'#define SR_CHOICES_{_c_name(name)} "{text}"', f"#define SR_N_CHOICES_{_c_name(name)} {len(choices)}"]
    for name, value in MODELS[model][2]().items():
        lines.append(f"#define {name} {_c_value(value)}")
    lines += ["", "#endif", ""]
    return "\n".join(lines)


# ------------------------------------------------------------------ build
def _compile_command(cc: str, model: str, out: str, fmi: str = "2.0") -> list:
    """The command, run in sources/, that compiles the Linux binary of `model` to `out`."""
    from plant import native
    return [cc, *native.CFLAGS, *EXTRA_CFLAGS, "-Wall", "-Wextra", "-Iinclude", "-I.", "-o", out,
            *source_files(model, fmi), "-Wl,--version-script=exports.map", *native.LIBS]


def source_members(model: str, xml: bytes, guid: str, fmi: str = "2.0") -> list:
    """The sources/ members of the native FMU in standard `fmi` (the layout the compile command
    and fmpy.build.build_platform_binary expect: sources/ is the include folder)."""
    file, extra, _, sources = MODELS[model]
    std = STANDARDS[fmi]
    members = [(f"sources/include/{h}", (NATIVE / "include" / h).read_bytes()) for h in std.headers]
    members += [(f"sources/{p}", (NATIVE / p).read_bytes()) for p in (std.wrapper, *COMMON)]
    members += [(f"sources/models/{file}", (NATIVE / "models" / file).read_bytes()),
                (f"sources/config/{model}_config.h", config_header(model, xml, guid).encode()),
                ("sources/exports.map", std.exports.encode())]
    if fmi == "3.0":
        members.append(("sources/buildDescription.xml", build_description(model)))
    members += [(f"sources/{path}", (REPO / path).read_bytes()) for path in (*extra, *sources)]
    return members


def _readme(model: str, cc_version: str, fmi: str = "2.0") -> bytes:
    cmd = " ".join(_compile_command("cc", model, f"{identifier(model)}.so", fmi))
    return (f"Native FMI {fmi} co-simulation FMU {model} (plain C99, libc and libm only).\n"
            f"Built with {cc_version}, flags {_flags()}.\n"
            f"Rebuild the binary from this folder with:\n  {cmd}\n"
            f"or with fmpy.build.build_platform_binary on the unzipped FMU (CMake; "
            f"{'the SourceFiles of modelDescription.xml' if fmi == '2.0' else 'sources/buildDescription.xml'}).\n"
            ).encode()


def _token(guid: str, fmi: str) -> str:
    """The GUID as the standard writes it (FMI 3.0's instantiationToken in braces)."""
    return guid if fmi == "2.0" or not guid else "{" + guid + "}"


def _guid(model: str, xml: bytes, cc_version: str, fmi: str = "2.0") -> str:
    """The GUID (FMI 3.0: the instantiation token): every member but the binary, with the GUID
    blank, and what compiles the binary."""
    from plant import native
    draft = [(n, d, zipfile.ZIP_DEFLATED) for n, d in source_members(model, xml, "", fmi)]
    draft += [("sources/README.txt", _readme(model, cc_version, fmi), zipfile.ZIP_DEFLATED),
              ("modelDescription.xml", model_description(xml, model, "", fmi), zipfile.ZIP_DEFLATED),
              ("toolchain", " ".join(_compile_command(cc_version, model, "x", fmi) + [native.platform_tag()]).encode(), 0)]
    draft += native_windows.key_members(_compile_command(cc_version, model, "x", fmi))    # [] without mingw-w64
    return _token(content_guid(sorted(draft)), fmi)


def compile_binary(model: str, sources_dir: Path, out: Path, cc: str, fmi: str = "2.0") -> Path:
    """The Linux binary of `model` (binaries/<Standard.platform>), compiled from an unpacked
    sources/ folder into the file `out`."""
    cmd = _compile_command(cc, model, str(out), fmi)
    proc = subprocess.run(cmd, cwd=sources_dir, capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        raise NativeBuildError(f"{model}: {' '.join(cmd)} failed: {proc.stderr.strip()[:2000]}")
    return Path(out)


def input_key(model: str, pythonfmu_fmu: Path, cc: str, fmi: str = "2.0") -> str:
    """The build cache's key of the native FMU of `model`: its GUID (a function of the sources and
    headers, the generated header, the compiler, the flags and the pythonfmu FMU's model
    description) and the validation kit it copies (`kit_members`: not in the GUID, as the
    pythonfmu FMU's references are appended after its GUID is made)."""
    from plant import native
    with zipfile.ZipFile(pythonfmu_fmu) as z:
        guid = _guid(model, z.read("modelDescription.xml"), native.compiler_version(cc), fmi)
    return build_cache.digest(guid, [(n, hashlib.sha256(d).hexdigest()) for n, d, _ in kit_members(pythonfmu_fmu)])


def kit_members(pythonfmu_fmu: Path) -> list:
    """The validation kit of the pythonfmu FMU (`KIT`, appended by `spacerobot build`,
    orchestrator/validation/attach.py) as members of the native FMU, in its order: the same
    references apply (same interface, same equations; the kit's 1e-9-of-range tolerance). Empty
    for an FMU built without them."""
    with zipfile.ZipFile(pythonfmu_fmu) as z:
        return [(i.filename, z.read(i), zipfile.ZIP_DEFLATED) for i in z.infolist() if i.filename.startswith(KIT)]


def build_model(model: str, pythonfmu_fmu: Path, out_dir: Path, cc: Optional[str] = None, fmi: str = "2.0") -> Path:
    """The native FMU of `model` in standard `fmi` ("2.0" or "3.0") from the model description
    of its pythonfmu FMU."""
    from plant import native
    if model not in MODELS:
        raise NativeBuildError(f"no native model file for {model} (native models: {', '.join(MODELS)})")
    cc = cc or native.find_compiler()
    if cc is None:
        raise NativeBuildError("no C compiler found (set CC, or install cc/gcc/clang)")
    cc_version = native.compiler_version(cc)
    with zipfile.ZipFile(pythonfmu_fmu) as z:
        xml = z.read("modelDescription.xml")
    if fmi not in STANDARDS:
        raise NativeBuildError(f"FMI {fmi!r}: the native FMUs are built for FMI {' or '.join(STANDARDS)}")
    guid = _guid(model, xml, cc_version, fmi)
    members = [(n, d, zipfile.ZIP_DEFLATED) for n, d in source_members(model, xml, guid, fmi)]
    members += [("sources/README.txt", _readme(model, cc_version, fmi), zipfile.ZIP_DEFLATED),
                ("modelDescription.xml", model_description(xml, model, guid, fmi), zipfile.ZIP_DEFLATED)]
    with tempfile.TemporaryDirectory(prefix=f"native_{model}_") as tmp:
        src = Path(tmp) / "sources"
        for name, data, _ in members:
            if name.startswith("sources/"):
                path = Path(tmp) / name
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(data)
        lib = f"{identifier(model)}.so"
        cmd = _compile_command(cc, model, str(Path(tmp) / lib), fmi)
        windows = native_windows.start(cmd, src, identifier(model), fmi)      # the DLL, beside the Linux build
        compile_binary(model, src, Path(tmp) / lib, cc, fmi)
        members.append((f"binaries/{STANDARDS[fmi].platform}/{lib}", (Path(tmp) / lib).read_bytes(),
                        zipfile.ZIP_DEFLATED))
        members += windows.members()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return build_cache.write_zip(out_dir / f"{model}.fmu", sorted(members) + kit_members(pythonfmu_fmu))


def build_native(out_dir: Path = DEFAULT_OUT, models: Iterable[str] = tuple(MODELS),
                 pythonfmu_dir: Optional[Path] = None, cc: Optional[str] = None,
                 validate: bool = True, fmi: str = "2.0") -> Dict[str, Path]:
    """Build the native FMUs of `models` in standard `fmi` ("2.0", "3.0") into out_dir from the
    pythonfmu FMUs in `pythonfmu_dir` (built into a temporary folder, with compiled kernels, when
    not given); validated with fmpy unless `validate` is false."""
    models = list(models)
    for model in models:
        if model not in MODELS:
            raise NativeBuildError(f"no native model file for {model} (native models: {', '.join(MODELS)})")
    built = {}
    with tempfile.TemporaryDirectory(prefix="native_pythonfmu_") as tmp:
        if pythonfmu_dir is None:
            from fmus.build import build_all
            build_all(models, out_dir=Path(tmp), validate=False, quiet=True)
            pythonfmu_dir = Path(tmp)
        for model in models:
            built[model] = build_model(model, Path(pythonfmu_dir) / f"{model}.fmu", out_dir, cc, fmi)
    if validate:
        from fmpy.validation import validate_fmu
        for model, path in built.items():
            problems = validate_fmu(str(path))
            if problems:
                raise NativeBuildError(f"{path.name} does not validate:\n  " + "\n  ".join(problems))
    return built
