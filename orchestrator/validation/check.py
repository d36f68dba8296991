"""`validate`: run an FMU on its reference inputs, compare, report (`check`, then `report_lines`)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from ..errors import SystemSpecError
from ..fmu import read_fmu
from ..master import whole_steps
from ..overrides import check_value
from ..results import Results
from .formatter import report_lines
from .interface import compare_interface, interface
from .references import Reference, load_reference
from .run import RunFailed, run_fmu
from .signals import MODELS
from .tolerances import Tolerance, tolerance_for

__all__ = ["OutputCheck", "Report", "parse_parameters", "substeps_for", "compare_outputs", "reference_gaps",
           "check", "validate"]


def parse_parameters(md, assignments: Sequence[str]) -> Dict[str, object]:
    """`name=value` strings -> {parameter: typed value}, checked against the model description
    (a ValueError naming an unknown name, a variable that is no parameter, a value that is not
    of the parameter's type: the one check of every override, orchestrator/overrides.py
    `check_value`)."""
    variables = {v.name: v for v in md.modelVariables}
    out = {}
    for text in assignments:
        name, sep, raw = text.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"--set {text!r}: expected name=value")
        v = variables.get(name)
        if v is None:
            known = ", ".join(k for k, x in variables.items() if x.causality == "parameter")
            raise ValueError(f"--set {text!r}: {md.modelName} has no parameter {name!r} (parameters: {known})")
        if v.causality != "parameter":
            raise ValueError(f"--set {text!r}: {name} is an {v.causality} of {md.modelName}, not a parameter")
        try:
            out[name] = check_value(md.modelName, name, raw, v.type)
        except SystemSpecError as exc:
            raise ValueError(f"--set {text!r}: {exc}") from None
    return out


@dataclass
class OutputCheck:
    """One output against the reference: worst |y - y_ref| (inf if not finite), where, bound."""

    name: str
    worst: float
    at: float
    bound: float
    passed: bool
    floor: bool         # the absolute term dominates the bound (the reference is ~0)


@dataclass
class Report:
    """What `check` found: the verdict (`passed`, `reasons`), the comparison of every output
    (`checks`, `after`: after-step), and what the printed report says (`report_lines`)."""

    model: str
    path: Path
    origin: str
    ref: Reference
    parameters: Dict[str, object]
    substeps: int
    tolerance: Tolerance
    fmpy_problems: List[str]
    mismatches: List[str]
    gaps: List[str]
    checks: List[OutputCheck] = field(default_factory=list)
    after: List[OutputCheck] = field(default_factory=list)
    failure: Optional[str] = None
    warnings: List[str] = field(default_factory=list)
    lines: List[str] = field(default_factory=list)

    @property
    def reasons(self) -> List[str]:
        """Why it fails, one clause each (empty: it passes)."""
        failed = [c.name for c in self.checks if not c.passed]
        failed_after = [c.name for c in self.after if not c.passed]
        return self.gaps + ([self.failure] if self.failure else []) \
            + ([f"outputs out of tolerance: {', '.join(failed)}"] if failed else []) \
            + ([f"after-step outputs out of tolerance: {', '.join(failed_after)}"] if failed_after else []) \
            + (["the model description differs from the shipped one"] if self.mismatches else []) \
            + (["fmpy validate found problems"] if self.fmpy_problems else [])

    @property
    def passed(self) -> bool:
        return not self.reasons


def compare_outputs(result: Results, expected: Results, tol: Tolerance) -> List[OutputCheck]:
    """Every expected output against the result at the same rows."""
    checks = []
    for name in expected.names:
        want = expected[name]
        dev = np.abs(result[name] - want)
        dev = np.where(np.isfinite(dev), dev, np.inf)
        i = int(np.argmax(dev))
        bound = tol.bound(want)
        checks.append(OutputCheck(name, float(dev[i]), float(expected.time[i]), bound, bool(np.all(dev <= bound)),
                                  tol.relative * float(np.max(np.abs(want), initial=0.0)) < tol.absolute))
    return checks


def reference_gaps(md, ref: Reference) -> List[str]:
    """What the reference lacks to check every output of the model description: a column of
    <Model>_ref.csv and, when the FMU has direct feedthrough (or the reference says it was made
    with them), the after-step file and each of its columns. One line each (empty: complete)."""
    m = ref.model
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    gaps = []
    missing = [n for n in outputs if n not in ref.expected.names]
    if missing:
        gaps.append(f"{m}_ref.csv has no column for the output(s) {', '.join(missing)}")
    needs_after = "outputs_after_step" in ref.made or any(u.dependencies for u in md.outputs)
    if ref.after_step is None:
        if needs_after:
            gaps.append(f"{m}_ref_after_step.csv is missing (the FMU has direct feedthrough: its reference "
                        f"includes the outputs read right after each doStep)")
    else:
        missing = [n for n in outputs if n not in ref.after_step.names]
        if missing:
            gaps.append(f"{m}_ref_after_step.csv has no column for the output(s) {', '.join(missing)}")
    return gaps


def substeps_for(step: Optional[float], reference_step: float) -> int:
    """How many communication steps of `step` make one reference step (it must divide it)."""
    if step is None:
        return 1
    if not (step > 0 and math.isfinite(step)):
        raise ValueError(f"--step {step!r}: must be > 0")
    m = whole_steps(reference_step, step)
    if m is None:
        raise ValueError(f"--step {step!r}: must divide the reference's step {reference_step!r} "
                         f"(the inputs change at every reference point)")
    return m


def check(fmu, sets: Sequence[str] = (), step: Optional[float] = None, reference_dir=None) -> Report:
    """Run the FMU on its reference inputs (`run_fmu`), compare every output with the
    reference, the model description with the shipped interface, and run `fmpy validate`.

    Parameters
    ----------
    fmu : str or Path
        One of our FMUs (a model of fmus/registry.py).
    sets : sequence of str
        `name=value` parameters (typed by orchestrator/overrides.py `check_value`).
    step : float, optional
        The communication step, s (default the reference's; it must divide it).
    reference_dir : Path, optional
        Read the reference from this folder instead of the FMU's extra/validation/.

    Returns
    -------
    Report
        What was compared and found; `passed` says the verdict. An FMU call that failed is
        in `failure`, not raised.

    Raises
    ------
    ValueError
        An FMU that is not ours, a bad `--set` or `--step` (named).
    FileNotFoundError
        A missing FMU or reference folder.
    """
    from fmpy.validation import validate_fmu     # loads the XML schemas: only when validating
    path = Path(fmu)
    md = read_fmu(path)
    if md.modelName not in MODELS:
        raise ValueError(f"{path}: model {md.modelName!r} is not one of ours ({', '.join(MODELS)})")
    parameters = parse_parameters(md, sets)
    ref, origin = load_reference(path, md, reference_dir)
    m = substeps_for(step, ref.step)
    report = Report(md.modelName, path, origin, ref, parameters, m, tolerance_for(md.modelName, m == 1),
                    validate_fmu(str(path)), compare_interface(ref.interface, interface(md)), reference_gaps(md, ref))
    try:
        run = run_fmu(path, md, ref.inputs, ref.step, parameters, substeps=m)
        report.warnings = run.warnings
        missing = [n for n in ref.expected.names if n not in run.outputs.names]
        if missing:
            report.failure = f"outputs missing from this FMU: {', '.join(missing)}"
        else:
            report.checks = compare_outputs(run.outputs, ref.expected, report.tolerance)
            if ref.after_step is not None:
                report.after = compare_outputs(run.after_step, ref.after_step, report.tolerance)
    except RunFailed as exc:
        report.failure = f"the FMU failed {exc}"
    return report


def validate(fmu, sets: Sequence[str] = (), step: Optional[float] = None, reference_dir=None,
             out: Optional[Callable[[str], None]] = print) -> Report:
    """`check`, then its report's lines (`report_lines`), each passed to `out`.

    Parameters
    ----------
    fmu, sets, step, reference_dir
        As for `check`.
    out : callable, optional
        Called with each line (default print; None: nothing printed).

    Returns
    -------
    Report
        `check`'s report, its `lines` set.

    Raises
    ------
    ValueError, FileNotFoundError
        As for `check`.
    """
    report = check(fmu, sets, step, reference_dir)
    report.lines = report_lines(report)
    if out is not None:
        for line in report.lines:
            out(line)
    return report
