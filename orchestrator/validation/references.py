"""One FMU's reference (inputs, expected outputs, interface, how made), as files and back.

The readme that goes with the files is `readme_template.md` (str.format fields); its trailing
newline is not part of the text (the last field, the warnings logged, brings its own).
"""
from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, Optional, Tuple

import numpy as np

from fmus.registry import run_settings

from ..results import Results
from .interface import interface
from .run import run_fmu
from .signals import STEP
from .tolerances import tolerance_for

__all__ = ["FOLDER", "Reference", "make_reference", "readme", "load_reference"]

FOLDER = "extra/validation"
_TEMPLATE = (Path(__file__).parent / "readme_template.md").read_text(encoding="utf-8")


@dataclass
class Reference:
    """One FMU's reference: inputs, expected outputs (and, for a direct-feedthrough FMU, the
    outputs a host that reads only after doStep records), the shipped interface, how made."""

    model: str
    inputs: Results
    expected: Results
    after_step: Optional[Results]
    interface: dict
    made: dict

    @property
    def step(self) -> float:
        return float(self.made["step"])

    def files(self) -> Dict[str, str]:
        """File name -> text, as stored under extra/validation/ (and read by --reference DIR)."""
        m = self.model
        files = {f"{m}_in.csv": self.inputs.csv_text(), f"{m}_ref.csv": self.expected.csv_text()}
        if self.after_step is not None:
            files[f"{m}_ref_after_step.csv"] = self.after_step.csv_text()
        files.update({f"{m}_interface.json": json.dumps(self.interface, indent=1) + "\n",
                      f"{m}_reference.json": json.dumps(self.made, indent=1) + "\n", "README.md": readme(self)})
        return files

    @classmethod
    def load(cls, model: str, read: Callable[[str], Optional[str]], origin: str) -> "Reference":
        """From the files of `model`; read(name) gives a file's text or None."""
        texts = {}
        for kind in ("in.csv", "ref.csv", "ref_after_step.csv", "interface.json", "reference.json"):
            name = f"{model}_{kind}"
            texts[kind] = read(name)
            if texts[kind] is None and kind != "ref_after_step.csv":
                raise FileNotFoundError(f"{origin}: no {name}")
        try:
            shipped, made = json.loads(texts["interface.json"]), json.loads(texts["reference.json"])
        except json.JSONDecodeError as exc:
            raise ValueError(f"{origin}: unreadable JSON ({exc})") from None
        table = lambda kind: Results.parse_csv(texts[kind], f"{origin}/{model}_{kind}")
        inputs, expected = table("in.csv"), table("ref.csv")
        after = table("ref_after_step.csv") if texts["ref_after_step.csv"] is not None else None
        for kind, t in (("ref.csv", expected), ("ref_after_step.csv", after)):
            if t is not None and not np.array_equal(t.time, inputs.time):
                raise ValueError(f"{origin}: {model}_{kind} is not on the time grid of {model}_in.csv")
        return cls(model, inputs, expected, after, shipped, made)


def make_reference(path: Path, md, inputs: Results, signal: str, source: dict, code: dict) -> Reference:
    """Run the FMU at its default parameters on its numpy path (`compiled_kernels` false when it
    has the switch) on `inputs`, and describe how."""
    names = {v.name for v in md.modelVariables if v.causality == "parameter"}
    path_switch = {name: False for name in sorted(run_settings()) if name in names}
    run = run_fmu(path, md, inputs, STEP, path_switch)
    feedthrough = any(u.dependencies for u in md.outputs)
    shipped = interface(md)
    defaults = {v["name"]: v["start"] for v in shipped["variables"] if v["causality"] == "parameter"}
    made = {"model": md.modelName, "guid": md.guid, "step": STEP, "start_time": float(inputs.time[0]),
            "stop_time": float(inputs.time[-1]), "rows": len(inputs.time), "inputs": signal,
            "input_source": source, "parameters": {**defaults, **path_switch},
            "outputs": "read at t_k after setting the inputs of row k, before doStep(t_k, step)",
            "tolerance": tolerance_for(md.modelName, True).as_dict(),
            "tolerance_at_other_steps": tolerance_for(md.modelName, False).as_dict(), "code": code,
            "warnings_logged": run.warnings}
    if feedthrough:
        made["outputs_after_step"] = ("read right after doStep(t_k-1, step), the inputs of row k-1 still set, "
                                      "labelled t_k (row 0: after initialization with the inputs of row 0)")
    return Reference(md.modelName, inputs, run.outputs, run.after_step if feedthrough else None, shipped, made)


def readme(ref: Reference) -> str:
    """The short readme that goes with the files."""
    m, made = ref.model, ref.made
    tol, code, h = made["tolerance"], made["code"], made["step"]
    switch = (" on its numpy reference path (`compiled_kernels` = false)"
              if run_settings() & set(made["parameters"]) else "")
    if ref.after_step is not None:
        after_row = (f"| `{m}_ref_after_step.csv` | the outputs read right after doStep(t_k-1, {h}) with the "
                     f"inputs of row k-1 still set, labelled t_k: what a host that reads outputs only after "
                     f"doStep records |\n")
        hosts = (f"A host that reads outputs only after doStep (fmpy.simulate_fmu, libcosim's observers, Ecos) "
                 f"records at t_k this direct-feedthrough FMU's outputs for the inputs of row k-1: compare "
                 f"its results with `{m}_ref_after_step.csv`, same tolerance.")
    else:
        after_row = ""
        hosts = (f"This FMU's outputs do not depend on its inputs at the same instant, so a host that reads "
                 f"outputs only after doStep (fmpy.simulate_fmu, libcosim, Ecos) compares with `{m}_ref.csv` directly.")
    warned = "".join(f"\nWhile these results were made the FMU logged this warning (docs/validation.md says "
                     f"what it means here): {w}\n" for w in made["warnings_logged"])
    return _TEMPLATE.rstrip("\n").format(
        m=m, h=h, last_row=made["rows"] - 1, after_row=after_row, inputs=made["inputs"], switch=switch,
        version=code.get("spacerobot-fmi"), guid=made["guid"], python=code.get("python"), numpy=code.get("numpy"),
        scipy=code.get("scipy"), fmpy=code.get("fmpy"), relative=tol["relative"], absolute=tol["absolute"],
        reason=tol["reason"], hosts=hosts, warned=warned)


def load_reference(path: Path, md, reference_dir: Optional[Path]) -> Tuple[Reference, str]:
    """The FMU's reference from `reference_dir` when given, else from its extra/validation/."""
    model, path = md.modelName, Path(path)
    if reference_dir is not None:
        reference_dir = Path(reference_dir)
        if not reference_dir.is_dir():
            raise FileNotFoundError(f"--reference {reference_dir}: no such directory")
        read = lambda name: (reference_dir / name).read_text() if (reference_dir / name).is_file() else None
        return Reference.load(model, read, str(reference_dir)), str(reference_dir)
    with zipfile.ZipFile(path) as zf:
        texts = {n[len(FOLDER) + 1:]: zf.read(n).decode() for n in zf.namelist() if n.startswith(FOLDER + "/")}
    if not texts:
        raise ValueError(f"{path} carries no reference results ({FOLDER}/ is missing: built without them, "
                         f"or a tool dropped extra/); pass --reference DIR with {model}_in.csv, {model}_ref.csv, "
                         f"{model}_interface.json and {model}_reference.json")
    return Reference.load(model, texts.get, f"{path.name}:{FOLDER}"), f"{FOLDER}/ in the FMU"
