"""Build the native FMI 2.0 co-simulation FMUs (fmus/native/): plain C, nothing from Python at
run time, beside the pythonfmu FMUs of the same models.

One generic wrapper (fmus/native/fmi2/fmi2Functions.c) and one small model file per component
(fmus/native/models/), in the manner of the Modelica Reference-FMUs. All model declarations
come from one place, the pythonfmu FMU's model description as built (fmus/base.py and
fmus/model_description.py generate it from the parameter tables and registrations):

- the native model description is that file with only the modelIdentifier, the GUID, the
  generation tool and the capability flags changed (`native_model_description`): every
  variable keeps its name, value reference, causality, variability, type, start, unit and
  dependencies;
- the C header of the model file (`<Model>_config.h`, `config_header`) is generated from it:
  the variable table by value reference, `VR_<name>` for each variable, `SR_VRS_<family>` for
  each numbered family (b_l1, b_l2 -> SR_VRS_b_l), and from the Python tables what the model
  description does not hold (the integer choices' texts, the chatter-watch constants, the plant's
  structure: PLANT_MODES, fixed when the FMU is built).

A model file may need C files beyond itself (MODELS: the plant's set-up, fmus/native/*.c), compiled
with it and shipped under sources/ at their repository paths.

The FMU, `<out>/<Model>.fmu`: modelDescription.xml, binaries/<platform>/<Model>.so and
sources/ (what was compiled, with the command in sources/README.txt), written reproducibly
(fmus/build_cache.py `write_zip`). Compiled with plant/native.py's compiler and flags
(-O2 -ffp-contract=off, -fPIC -shared, no -march) and a linker version script that exports the
fmi2 functions only. The GUID is derived from the content as fmus/build.py `content_guid` does,
over every member but the binary (a function of the sources, the compiler and the flags, which
are hashed too), so the GUID can be compiled into the binary, which checks it at fmi2Instantiate.
"""
from __future__ import annotations

import re
import subprocess
import tempfile
import zipfile
from pathlib import Path
from typing import Dict, Iterable, Optional
from xml.etree import ElementTree as ET

from fmus import build_cache
from fmus.build import FMUS, REPO, content_guid

NATIVE = REPO / "fmus" / "native"
DEFAULT_OUT = REPO / "build" / "fmus" / "native"
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
# modelIdentifier: the pythonfmu FMU's (a drop-in: the validation kit's interface check compares it,
# so the shipped references apply unchanged; hosts load each FMU's library by its full path)
SUFFIX = ""
PLATFORM = "linux64"
EXPORTS = "{\n  global: fmi2*;\n  local: *;\n};\n"
CAPABILITIES = {"needsExecutionTool": "false", "canHandleVariableCommunicationStepSize": "true",
                "canInterpolateInputs": "false", "canBeInstantiatedOnlyOncePerProcess": "false",
                "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
                "canNotUseMemoryManagementFunctions": "false", "providesDirectionalDerivative": "false"}
# pow is libm's, as Python's float ** calls it: gcc turns pow(x, 2) into x * x, which differs
# from glibc's pow (< 0.52 ulp, not always correctly rounded) by an ulp in rare cases (measured:
# the quintic's rate at t = 0.075 s of a 0.2 s profile)
EXTRA_CFLAGS = ("-fno-builtin-pow",)
GENERATION_TOOL = "space-robot-fmi native (fmus/native_build.py)"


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
def native_model_description(xml: bytes, model: str, guid: str) -> bytes:
    """The pythonfmu FMU's modelDescription.xml with only modelIdentifier, GUID, generation tool
    and the CoSimulation capability flags changed (text edits: every other byte stays)."""
    text = xml.decode("utf-8")
    head = re.search(r"<fmiModelDescription\b[^>]*>", text, re.S)
    cosim = re.search(r"<CoSimulation\b[^>]*/>", text, re.S)
    if head is None or cosim is None:
        raise NativeBuildError(f"{model}: modelDescription.xml without fmiModelDescription or CoSimulation")
    new_head = re.sub(r'(\sguid=")[^"]*(")', rf"\g<1>{guid}\g<2>", head.group(0), count=1)
    new_head = re.sub(r'(\sgenerationTool=")[^"]*(")', rf"\g<1>{GENERATION_TOOL}\g<2>", new_head, count=1)
    new_head = re.sub(r'\sgenerationDateAndTime="[^"]*"', "", new_head)
    attrs = dict(CAPABILITIES, modelIdentifier=identifier(model))
    new_cosim = "<CoSimulation " + " ".join(f'{k}="{v}"' for k, v in attrs.items()) + "/>"
    text = text[:cosim.start()] + new_cosim + text[cosim.end():]
    text = text.replace(head.group(0), new_head, 1)
    return text.encode("utf-8")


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
def _compile_command(cc: str, model: str, out: str) -> list:
    from plant import native
    file, _, _, sources = MODELS[model]
    return [cc, *native.CFLAGS, *EXTRA_CFLAGS, "-Wall", "-Wextra", "-Iinclude", "-Iconfig", "-I.", "-o", out,
            "fmi2/fmi2Functions.c", f"models/{file}", *sources, "-Wl,--version-script=exports.map", *native.LIBS]


def source_members(model: str, xml: bytes, guid: str) -> list:
    """The sources/ members of the native FMU (the layout the compile command expects)."""
    file, extra, _, sources = MODELS[model]
    members = [(f"sources/include/{h}", (NATIVE / "include" / h).read_bytes()) for h in FMI_HEADERS]
    members += [("sources/fmi2/fmi2Functions.c", (NATIVE / "fmi2" / "fmi2Functions.c").read_bytes()),
                ("sources/fmi2/model.h", (NATIVE / "fmi2" / "model.h").read_bytes()),
                (f"sources/models/{file}", (NATIVE / "models" / file).read_bytes()),
                (f"sources/config/{model}_config.h", config_header(model, xml, guid).encode()),
                ("sources/exports.map", EXPORTS.encode())]
    members += [(f"sources/{path}", (REPO / path).read_bytes()) for path in (*extra, *sources)]
    return members


def _readme(model: str, cc_version: str) -> bytes:
    from plant import native
    cmd = " ".join(_compile_command("cc", model, f"{identifier(model)}.so"))
    return (f"Native FMI 2.0 co-simulation FMU {model} (plain C99, libc and libm only).\n"
            f"Built with {cc_version}, flags {' '.join(native.CFLAGS + EXTRA_CFLAGS)}.\n"
            f"Rebuild the binary from this folder with:\n  {cmd}\n").encode()


def _guid(model: str, xml: bytes, cc_version: str) -> str:
    """The GUID: every member but the binary, with the GUID blank, and what compiles the binary."""
    from plant import native
    draft = [(n, d, zipfile.ZIP_DEFLATED) for n, d in source_members(model, xml, "")]
    draft += [("sources/README.txt", _readme(model, cc_version), zipfile.ZIP_DEFLATED),
              ("modelDescription.xml", native_model_description(xml, model, ""), zipfile.ZIP_DEFLATED),
              ("toolchain", " ".join(_compile_command(cc_version, model, "x") + [native.platform_tag()]).encode(), 0)]
    return content_guid(sorted(draft))


def input_key(model: str, pythonfmu_fmu: Path, cc: str) -> str:
    """The build cache's key of the native FMU of `model`: its GUID (a function of the sources and
    headers, the generated header, the compiler, the flags and the pythonfmu FMU's model
    description)."""
    from plant import native
    with zipfile.ZipFile(pythonfmu_fmu) as z:
        return _guid(model, z.read("modelDescription.xml"), native.compiler_version(cc))


def build_model(model: str, pythonfmu_fmu: Path, out_dir: Path, cc: Optional[str] = None) -> Path:
    """The native FMU of `model` from the model description of its pythonfmu FMU."""
    from plant import native
    if model not in MODELS:
        raise NativeBuildError(f"no native model file for {model} (native models: {', '.join(MODELS)})")
    cc = cc or native.find_compiler()
    if cc is None:
        raise NativeBuildError("no C compiler found (set CC, or install cc/gcc/clang)")
    cc_version = native.compiler_version(cc)
    with zipfile.ZipFile(pythonfmu_fmu) as z:
        xml = z.read("modelDescription.xml")
    guid = _guid(model, xml, cc_version)
    members = [(n, d, zipfile.ZIP_DEFLATED) for n, d in source_members(model, xml, guid)]
    members += [("sources/README.txt", _readme(model, cc_version), zipfile.ZIP_DEFLATED),
                ("modelDescription.xml", native_model_description(xml, model, guid), zipfile.ZIP_DEFLATED)]
    with tempfile.TemporaryDirectory(prefix=f"native_{model}_") as tmp:
        src = Path(tmp) / "sources"
        for name, data, _ in members:
            if name.startswith("sources/"):
                path = Path(tmp) / name
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(data)
        lib = f"{identifier(model)}.so"
        cmd = _compile_command(cc, model, str(Path(tmp) / lib))
        proc = subprocess.run(cmd, cwd=src, capture_output=True, text=True, timeout=300)
        if proc.returncode != 0:
            raise NativeBuildError(f"{model}: {' '.join(cmd)} failed: {proc.stderr.strip()[:2000]}")
        members.append((f"binaries/{PLATFORM}/{lib}", (Path(tmp) / lib).read_bytes(), zipfile.ZIP_DEFLATED))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return build_cache.write_zip(out_dir / f"{model}.fmu", sorted(members))


def build_native(out_dir: Path = DEFAULT_OUT, models: Iterable[str] = tuple(MODELS),
                 pythonfmu_dir: Optional[Path] = None, cc: Optional[str] = None,
                 validate: bool = True) -> Dict[str, Path]:
    """Build the native FMUs of `models` into out_dir from the pythonfmu FMUs in `pythonfmu_dir`
    (built into a temporary folder, with compiled kernels, when not given); validated with
    fmpy unless `validate` is false."""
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
            built[model] = build_model(model, Path(pythonfmu_dir) / f"{model}.fmu", out_dir, cc)
    if validate:
        from fmpy.validation import validate_fmu
        for model, path in built.items():
            problems = validate_fmu(str(path))
            if problems:
                raise NativeBuildError(f"{path.name} does not validate:\n  " + "\n  ".join(problems))
    return built
