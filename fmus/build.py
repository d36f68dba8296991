"""Build our FMUs from the sources (always anew, so a built FMU is never stale).

Each FMU is self-contained: it bundles the pure model code it needs under a package name
unique to that FMU (`srfmu_<modelname>`), because pythonfmu runs every FMU of a process in one
interpreter with one `sys.modules`: two FMUs that both bundled a top-level `plant` would share
(and could silently mix) one copy. The bundled sources are ours with their `from plant ...`,
`from controllers ...` and `from fmus ...` imports rewritten to the unique package.

pythonfmu finds the slave class in the launcher script by the regex
`^class (\\w+)\\(\\s*Fmi2Slave\\s*\\)`, so the generated launcher binds our class to that name.

Compiled kernels (plant/kernel.c, controllers/kernel.c) are compiled here with the C compiler
found on the machine (plant/native.py: $CC, cc, gcc or clang) and travel inside the FMU next to
the bundled package that loads them, with `native_build.json` saying what was built. Without a
compiler the build says so in one line and the FMUs carry the numpy path only (their
`compiled_kernels` parameter then starts false).
"""
from __future__ import annotations

import argparse
import re
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence

from fmus.pythonfmu_compat import LAUNCHER_GUARD

REPO = Path(__file__).resolve().parent.parent
DEFAULT_OUT = REPO / "build" / "fmus"
BUNDLED_PACKAGES = ("plant", "controllers")
_IMPORT_FROM = re.compile(r"^(\s*)from\s+(plant|controllers|fmus)(\.|\s)", re.MULTILINE)
_IMPORT_PLAIN = re.compile(r"^\s*import\s+(plant|controllers|fmus)\b", re.MULTILINE)


# The base class and its helpers, bundled into every FMU.
FMU_SUPPORT = ("base", "model_description", "pythonfmu_compat")


@dataclass(frozen=True)
class FmuSpec:
    model_name: str
    module: str                   # module in fmus/ holding the slave class
    class_name: str
    packages: Sequence[str] = BUNDLED_PACKAGES
    kernels: Sequence[str] = ()   # bundled packages whose compiled kernel this FMU uses


FMUS: Dict[str, FmuSpec] = {
    "SpaceRobotPlant": FmuSpec("SpaceRobotPlant", "plant_fmu", "SpaceRobotPlant", packages=("plant",),
                               kernels=("plant",)),
    "Reference": FmuSpec("Reference", "reference_fmu", "Reference"),
    "SlowController": FmuSpec("SlowController", "slow_controller_fmu", "SlowController", kernels=("controllers",)),
    "FastController": FmuSpec("FastController", "fast_controller_fmu", "FastController", kernels=("controllers",)),
    "DeadZoneActuator": FmuSpec("DeadZoneActuator", "dead_zone_fmu", "DeadZoneActuator", kernels=("controllers",)),
}


def kernel_sources() -> Dict[str, tuple]:
    """package -> (library stem, C source) of each compiled kernel."""
    from controllers import compiled as controllers_compiled
    from plant import compiled as plant_compiled
    return {"plant": (plant_compiled.STEM, plant_compiled.SOURCE),
            "controllers": (controllers_compiled.STEM, controllers_compiled.SOURCE)}


@dataclass
class Kernels:
    """The kernels compiled once for a build: package -> library path, or why there is none."""

    libraries: Dict[str, Path]
    compiler: Optional[str]
    reason: Optional[str]

    @classmethod
    def compile(cls, folder: Path, use_compiler: bool = True) -> "Kernels":
        from plant import native
        if not use_compiler:
            return cls({}, None, "built without compiled kernels (--no-compile)")
        libs, compiler = {}, None
        try:
            for package, (stem, source) in kernel_sources().items():
                out = Path(folder) / native.library_name(stem)
                compiler = native.compile_library(source, out)
                libs[package] = out
        except native.CompilerError as exc:
            return cls({}, None, str(exc))
        return cls(libs, compiler, None)

    def install(self, spec: FmuSpec, root: Path) -> None:
        """Put each kernel the FMU uses, and the record native.py reads, next to its package."""
        from plant import native
        for package, (stem, _) in kernel_sources().items():
            if package not in spec.packages:
                continue
            folder = root / package
            if package in spec.kernels and package in self.libraries:
                shutil.copy2(self.libraries[package], folder / self.libraries[package].name)
                native.write_build_info(folder, stem, self.compiler, None)
            else:
                why = self.reason if package in spec.kernels else f"not used by {spec.model_name}"
                native.write_build_info(folder, stem, None, why)




def rewrite_imports(source: str, package: str, origin: str = "") -> str:
    """Point our absolute imports at the FMU's unique package."""
    plain = _IMPORT_PLAIN.search(source)
    if plain:
        raise ValueError(f"{origin}: use 'from {plain.group(1)} import ...' (plain 'import {plain.group(1)}' "
                         "cannot be bundled)")
    return _IMPORT_FROM.sub(lambda m: f"{m.group(1)}from {package}.{m.group(2)}{m.group(3)}", source)


def _copy_package(src: Path, dst: Path, package: str):
    for path in sorted(src.rglob("*.py")) + sorted(src.rglob("*.c")) + sorted(src.rglob("*.h")):  # C: for the record
        if "__pycache__" in path.parts:
            continue
        target = dst / path.relative_to(src)
        target.parent.mkdir(parents=True, exist_ok=True)
        text = path.read_text()
        target.write_text(rewrite_imports(text, package, str(path)) if path.suffix == ".py" else text)


def stage(spec: FmuSpec, staging: Path, kernels: Optional[Kernels] = None) -> Path:
    """Write the launcher script and the bundled package (with its compiled kernels); return
    the launcher path."""
    package = f"srfmu_{spec.model_name.lower()}"
    root = staging / package
    root.mkdir(parents=True)
    (root / "__init__.py").write_text(f'"""Model code bundled into the {spec.model_name} FMU."""\n')
    for name in spec.packages:
        if (REPO / name).is_dir():
            _copy_package(REPO / name, root / name, package)
    fmus_dir = root / "fmus"
    fmus_dir.mkdir()
    (fmus_dir / "__init__.py").write_text("")
    for module in FMU_SUPPORT + (spec.module,):
        src = REPO / "fmus" / f"{module}.py"
        (fmus_dir / f"{module}.py").write_text(rewrite_imports(src.read_text(), package, str(src)))
    (kernels or Kernels({}, None, "built without compiled kernels")).install(spec, root)
    launcher = staging / f"{spec.model_name}.py"
    launcher.write_text(
        f'"""Launcher of the {spec.model_name} FMU (generated by fmus/build.py)."""\n'
        f"import ctypes as _ctypes\n"
        f"from {package}.fmus.{spec.module} import {spec.class_name} as Fmi2Slave\n\n\n"
        f"class {spec.model_name}(Fmi2Slave):\n    pass\n\n\n"
        + LAUNCHER_GUARD
    )
    return launcher


def build_fmu(spec: FmuSpec, out_dir: Path = DEFAULT_OUT, kernels: Optional[Kernels] = None) -> Path:
    from pythonfmu.builder import FmuBuilder

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"build_{spec.model_name}_") as tmp:
        staging = Path(tmp)
        launcher = stage(spec, staging, kernels)
        package_dir = staging / f"srfmu_{spec.model_name.lower()}"
        target = out_dir / f"{spec.model_name}.fmu"
        if target.exists():
            target.unlink()
        path = FmuBuilder.build_FMU(launcher, dest=out_dir, project_files=[package_dir],
                                    canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        # The staged modules must not linger in this process: the next build or a test may
        # load the same FMU from its .fmu through the C wrapper.
        for name in list(sys.modules):
            if name == spec.model_name or name.startswith(f"srfmu_{spec.model_name.lower()}"):
                del sys.modules[name]
        if str(staging) in sys.path:
            sys.path.remove(str(staging))
    return Path(path)


def build_all(names: Optional[List[str]] = None, out_dir: Path = DEFAULT_OUT, validate: bool = True,
              quiet: bool = False, compile_kernels: bool = True) -> Dict[str, Path]:
    """Build the named FMUs (default: all whose module exists), with compiled kernels unless
    `compile_kernels` is false or there is no C compiler, and validate them with fmpy."""
    names = names or [n for n, s in FMUS.items() if (REPO / "fmus" / f"{s.module}.py").exists()]
    for name in names:
        if name not in FMUS:
            raise SystemExit(f"unknown FMU {name!r}; known: {', '.join(FMUS)}")
    built = {}
    with tempfile.TemporaryDirectory(prefix="build_kernels_") as tmp:
        kernels = Kernels.compile(Path(tmp), compile_kernels)
        if kernels.reason and compile_kernels:
            print(f"note: FMUs built without compiled kernels, they use the numpy path: {kernels.reason}",
                  file=sys.stderr)
        for name in names:
            built[name] = _build_and_validate(FMUS[name], out_dir, kernels, validate, quiet)
    return built


def _build_and_validate(spec: FmuSpec, out_dir: Path, kernels: Kernels, validate: bool, quiet: bool) -> Path:
    path = build_fmu(spec, out_dir, kernels)
    if validate:
        from fmpy.validation import validate_fmu
        problems = validate_fmu(str(path))
        if problems:
            raise SystemExit(f"{path.name} does not validate:\n  " + "\n  ".join(problems))
    if not quiet:
        print(f"built {path}")
    return path


def main(argv=None):
    parser = argparse.ArgumentParser(description="Build the FMUs from the sources.")
    parser.add_argument("names", nargs="*", help=f"FMUs to build (default all): {', '.join(FMUS)}")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder")
    parser.add_argument("--no-compile", action="store_true", help="numpy path only (no compiled kernels)")
    args = parser.parse_args(argv)
    build_all(args.names or None, args.out, compile_kernels=not args.no_compile)


if __name__ == "__main__":
    main()
