"""The references appended to the FMUs at build time (orchestrator/runs.py `build`)."""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Dict, Mapping, Optional

from ..fmu import read_fmu
from ..provenance import library_versions
from .check import validate
from .references import FOLDER, Reference, make_reference
from .signals import MODELS, plan

__all__ = ["attach", "attach_references"]


def attach(path: Path, files: Mapping[str, str]) -> None:
    """Append `files` to the FMU under extra/validation/ (the entries it has stay byte-identical
    and in order); refuse an FMU that already carries references."""
    with zipfile.ZipFile(path, "a", compression=zipfile.ZIP_DEFLATED) as zf:
        present = [n for n in zf.namelist() if n.startswith(FOLDER + "/")]
        if present:
            raise ValueError(f"{path} already carries reference results ({present[0]}): rebuild it")
        for name, text in files.items():
            zf.writestr(f"{FOLDER}/{name}", text)


def attach_references(fmu_dir, quiet: bool = False, code: Optional[dict] = None) -> Dict[str, Reference]:
    """Generate every FMU's reference (the closed-loop recording first, on the FMUs as built),
    append it to the FMU, then check the FMU: it loads, `fmpy validate` is clean and it passes
    its own reference on its default path. Called by `spacerobot build` (orchestrator/runs.py),
    which passes the code version it keys its build cache on.

    Parameters
    ----------
    fmu_dir : str or Path
        The folder holding every FMU of the registry (fmus/registry.py) as `<model>.fmu`.
    quiet : bool
        Print nothing.
    code : dict, optional
        The code version recorded (default orchestrator/provenance.py `library_versions()`).

    Returns
    -------
    dict
        model -> its Reference.

    Raises
    ------
    ValueError
        An FMU that already carries references.
    SystemExit
        An FMU that fails its own reference (its report in the message).
    """
    fmu_dir = Path(fmu_dir)
    paths = {m: fmu_dir / f"{m}.fmu" for m in MODELS}
    mds = {m: read_fmu(p) for m, p in paths.items()}
    inputs = plan(fmu_dir, mds)
    code = {**(code if code is not None else library_versions()), "fmus": {m: mds[m].guid for m in MODELS}}
    refs = {m: make_reference(paths[m], mds[m], table, signal, source, code)
            for m, (table, signal, source) in inputs.items()}
    for m, ref in refs.items():
        attach(paths[m], ref.files())
    for m, path in paths.items():
        report = validate(path, out=None)
        if not report.passed:
            raise SystemExit(f"{path.name} fails its own reference:\n" + "\n".join(report.lines))
        if not quiet:
            print(f"reference {path.name}: {len(refs[m].inputs.time)} points, {len(refs[m].expected.names)} "
                  f"outputs, in {FOLDER}/; the FMU passes it")
    return refs
