"""The Python API for scripted master runs (docs/scripting.md), importable from `orchestrator`.

    simulate(system, ...)        one co-simulation -> Results (a shipped scenario, an .ssp, a SystemSpec)
    open_system(system, ...)     the system instantiated and initialized: a Session to advance,
                                 read, set, save and restore, closed by `with`
    load_system(system, ...)     a SystemSpec to change (override, replace, disconnect) and write
    write_ssp(spec, path)        a SystemSpec as an .ssp with its FMUs, for another tool
    run_metrics(results)         the report's metrics of a closed-loop run (max |e|, RMS, peaks)
    stable_step(scenario, ...)   the largest stable communication step (linearized sampled loop)
    validate(fmu, ...)           one FMU against the reference results it carries -> Report

Each is a thin layer over the functions the `spacerobot` command uses (orchestrator/runs.py,
master.py, system.py, report.py, stability.py, validation/), so a script and the command give
the same numbers. The sweeps are `run_sweep`, `load_spec`, `parse_spec` (orchestrator/sweeps).
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Optional, Sequence, Union

from .results import Results
from .system import SystemSpec, SystemSpecError

__all__ = ["simulate", "open_system", "load_system", "write_ssp", "run_metrics", "stable_step", "validate",
           "default_step", "BUILD_DIR"]

BUILD_DIR = Path("build")
System = Union[str, Path, SystemSpec]


def _assignments(set) -> list:
    """`set` (a dict {"instance.variable": value} or a list of "instance.variable=value") as the
    assignments SystemSpec.override takes; a SystemSpecError for anything else."""
    if set is None:
        return []
    if isinstance(set, Mapping):
        out = []
        for key, value in set.items():
            inst, dot, var = str(key).partition(".")
            if not dot or not inst or not var:
                raise SystemSpecError(f"set: key {key!r}: expected 'instance.variable'")
            out.append((inst, var, value))
        return out
    if isinstance(set, str):
        return [set]
    try:
        items = list(set)
    except TypeError:
        raise SystemSpecError(f"set={set!r}: expected a dict or a list of 'instance.variable=value'") from None
    for item in items:
        if not isinstance(item, str):
            raise SystemSpecError(f"set: {item!r}: expected 'instance.variable=value' text")
    return items


def default_step(system: System) -> float:
    """The communication step a system runs at when none is given.

    Parameters
    ----------
    system : str, Path or SystemSpec
        A shipped scenario name (its default step: 50 us for paper_*, 1 ms for practical_*), a
        SystemSpec named after one, or anything else (1 ms, as `spacerobot run X.ssp`).

    Returns
    -------
    float
        The step, s.

    Raises
    ------
    Nothing.

    Examples
    --------
    >>> orchestrator.default_step("paper_wAFA")
    5e-05
    """
    from .scenarios import SCENARIOS
    name = system.name if isinstance(system, SystemSpec) else str(system)
    return SCENARIOS[name].step if name in SCENARIOS else 1e-3


def load_system(system: System, *, set=None, build_dir=BUILD_DIR, build: bool = True) -> SystemSpec:
    """A system as plain data (components, connections, parameters, stop time) to change and
    run or write.

    Parameters
    ----------
    system : str, Path or SystemSpec
        A shipped scenario name (paper_wAFA, paper_woAFA, practical_wAFA, practical_woAFA: its
        packed .ssp in build_dir/ssp), an .ssp file, or a SystemSpec (copied).
    set : dict or list of str, optional
        Parameter overrides, {"instance.variable": value} or ["instance.variable=value", ...],
        applied in order; ``plant.X`` also sets every controller's model of X (docs/parameters.md).
    build_dir : str or Path
        Where the FMUs and SSPs are built (default build/).
    build : bool
        For a shipped scenario, build or refresh the FMUs and SSPs through the build cache first
        (`spacerobot build`; 0.3 s when up to date). False: use build_dir as it is.

    Returns
    -------
    SystemSpec
        A new spec: changing it (``override``, ``replace``, ``disconnect``, ``with_settings``)
        changes nothing else.

    Raises
    ------
    SystemSpecError
        An unreadable .ssp, an unknown instance or parameter, a value of the wrong type.
    KeyError
        An unknown scenario name.

    Examples
    --------
    >>> spec = orchestrator.load_system("practical_wAFA", set={"actuator.b_r1": 3.0})
    >>> spec.parameters["actuator"]["b_r1"]
    3.0
    """
    from . import scenarios
    if isinstance(system, SystemSpec):
        spec = system.copy()
    else:
        name = str(system)
        if build and Path(name).suffix != ".ssp" and name in scenarios.SCENARIOS:
            from .runs import build as build_all
            build_all(Path(build_dir), quiet=True)
        spec = scenarios.load(name, Path(build_dir) / "ssp")
    return spec.override(_assignments(set))


def simulate(system: System, *, step: Optional[float] = None, stop_time: Optional[float] = None, set=None,
             algorithm: str = "gauss-seidel", record: Optional[Sequence[str]] = None,
             decimation: Optional[int] = None, build_dir=BUILD_DIR, build: bool = True,
             progress: bool = False, check_stability: bool = True, fmus: str = "pythonfmu") -> Results:
    """One co-simulation of a system by our master, the results in memory.

    Parameters
    ----------
    system : str, Path or SystemSpec
        A shipped scenario name, an .ssp file, or a SystemSpec (`load_system`, `SystemSpec.replace`).
    step : float, optional
        The communication step, s (default `default_step(system)`).
    stop_time : float, optional
        s (default: the system's DefaultExperiment stop time, 20 s for the shipped scenarios).
    set : dict or list of str, optional
        Parameter overrides, as `load_system` takes them.
    algorithm : {"gauss-seidel", "jacobi"}
        The master algorithm (docs/stability.md).
    record : list of str, optional
        The outputs to record, "instance.variable" (default: every output of the system).
    decimation : int, optional
        Record every k-th communication point, and the last (default: every ~1 ms).
    build_dir : str or Path
        Where the FMUs and SSPs are built (default build/).
    build : bool
        Build or refresh them through the build cache first (a shipped scenario only).
    progress : bool
        Progress lines on stderr.
    check_stability : bool
        For a shipped scenario by name, warn on stderr when `step` is beyond its stable step.
    fmus : {"pythonfmu", "native", "fmi3"}
        For a shipped scenario by name, its SSP on the pythonfmu FMUs (default) or on the native C
        FMUs, FMI 2.0 (build_dir/ssp/native) or FMI 3.0 (build_dir/ssp/fmi3), made by the build
        when a C compiler is found.

    Returns
    -------
    Results
        ``names``, ``time`` (n,), ``values`` (n, m); ``res["plant.q1"]``, ``res.to_dataframe()``,
        ``res.to_csv(path)``; ``res.metadata`` (system, step, stop time, parameters, versions,
        wall time, ...: what `spacerobot run` writes as JSON).

    Raises
    ------
    ConfigurationError
        A bad step, stop time, algorithm, decimation or record name; an inconsistent system.
    SystemSpecError
        A bad override or .ssp.
    FmuCallError
        An FMU refused a call (a parameter it finds invalid, a failed step); ``.results`` holds
        the points up to there, ``.instance``, ``.function``, ``.status``, ``.time`` say where.
    Interrupted
        Ctrl-C, at a communication point (a KeyboardInterrupt, with ``.results``).

    Examples
    --------
    >>> res = orchestrator.simulate("practical_wAFA", stop_time=2.0)
    >>> res["plant.q1"][-1]
    """
    from .runs import run_scenario
    if isinstance(system, SystemSpec):
        runnable, name = system, system.name
        step = default_step(system) if step is None else step
    else:
        runnable = name = str(system)
        if build and Path(name).suffix != ".ssp":
            from . import scenarios
            if name in scenarios.SCENARIOS:
                from .runs import build as build_all
                build_all(Path(build_dir), quiet=True)
    return run_scenario(runnable, step=step, stop_time=stop_time, overrides=_assignments(set), algorithm=algorithm,
                        decimation=decimation, record=list(record) if record is not None else None,
                        build_dir=Path(build_dir), progress=progress, quiet=True,
                        check_stability=check_stability and not isinstance(system, SystemSpec), fmus=fmus)


def open_system(system: System, *, step: Optional[float] = None, stop_time: Optional[float] = None, set=None,
                algorithm: str = "gauss-seidel", record: Optional[Sequence[str]] = None, decimation: int = 1,
                build_dir=BUILD_DIR, build: bool = True):
    """The system instantiated and initialized, to advance by intervals from a script.

    Parameters
    ----------
    system : str, Path or SystemSpec
        As `simulate` takes it.
    step, stop_time, set, algorithm, record, build_dir, build
        As `simulate` takes them; `stop_time` is the horizon the session can reach, and `set`
        is the one moment the (fixed) parameters can be given.
    decimation : int
        Record every k-th communication point the session passes (default every one).

    Returns
    -------
    Session
        A context manager (``with ... as system:``; else call ``close()``) with ``time``,
        ``advance_to(t)``, ``step(n)``, ``system["instance.variable"]`` / ``get``, ``set(name,
        value)`` (an input no connection drives, or a tunable parameter), ``save_state()`` /
        ``restore_state(state)`` (the FMU states of every instance), ``results()`` (what was
        recorded so far) and ``instances`` (the FMUs, orchestrator/fmu.py).

    Raises
    ------
    ConfigurationError
        As `simulate`; from the session: a time that is no communication point or beyond the
        stop time, setting a connected input or a fixed parameter.
    SystemSpecError, FmuCallError, Interrupted
        As `simulate`.

    Examples
    --------
    >>> with orchestrator.open_system("practical_wAFA", stop_time=1.0) as system:
    ...     system.advance_to(0.5)
    ...     q1 = system["plant.q1"]
    """
    from contextlib import ExitStack
    from .master import CoSimulation
    spec = load_system(system, set=set, build_dir=build_dir, build=build)
    step = default_step(spec) if step is None else step
    stop_time = spec.stop_time if stop_time is None else stop_time
    sim = CoSimulation(spec, step, stop_time, algorithm=algorithm, record=list(record) if record else None,
                       decimation=decimation, quiet=True)
    stack = ExitStack()
    session = stack.enter_context(sim.open())
    session._stack = stack
    return session


def write_ssp(spec: SystemSpec, path) -> Path:
    """Write a system as an SSP 1.0 file with its FMUs, for another tool.

    Parameters
    ----------
    spec : SystemSpec
        From `load_system` (changed by ``override``, ``replace``, ``with_settings``, ...).
    path : str or Path
        The .ssp file to write (its folder is created).

    Returns
    -------
    Path
        The file: SystemStructure.ssd (every component, connector, unit, parameter binding, the
        DefaultExperiment stop time) and resources/*.fmu, zipped reproducibly. SSP 1.0 has no
        communication step: give it to the host (libcosim: ``Execution(0, step)``).

    Raises
    ------
    SystemSpecError
        A missing FMU file, two different FMUs of one file name, a connector unit without a
        definition.

    Examples
    --------
    >>> spec = orchestrator.load_system("practical_wAFA", set={"actuator.b_r1": 3.0})
    >>> orchestrator.write_ssp(spec.with_settings(stop_time=5.0), "modified.ssp")
    PosixPath('modified.ssp')
    """
    from .ssp import write_ssp as _write
    return _write(spec, path)


def run_metrics(results: Results) -> dict:
    """The metrics `spacerobot compare` reports, of one closed-loop run (orchestrator/report.py
    `metrics`, computed by orchestrator/metrics.py `trajectory_metrics` as a sweep's are).

    Parameters
    ----------
    results : Results
        A run recording plant.q*, reference.qd* (for the errors), plant.xi*, plant.chi,
        actuator.tau*, slow_controller.tau_c*, fast_controller.tau_f* (each optional: what is
        not recorded gives None).

    Returns
    -------
    dict
        ``window`` [t0, t1] (the paper's [18, 20] s, or the last 2 s of a shorter run) and
        ``window_is_paper``; ``e_max`` and ``e_rms`` (rad, per coordinate q0, q1, q2, over the
        window); ``flex`` ({xi1_1, ..., chi: {peak, t_peak, after4, residual}}, m); ``torque``
        ({tau, tau_c, tau_f: {rms, rms_window, peak}}, N m); ``cancel``; ``t_end``. For another
        window call `trajectory_metrics` with the arrays.

    Raises
    ------
    Nothing for missing signals (None); an empty run gives None everywhere.

    Examples
    --------
    >>> m = orchestrator.run_metrics(orchestrator.simulate("paper_wAFA"))
    >>> m["e_max"]          # max |e| over [18, 20] s, rad
    """
    from .report import metrics
    return metrics(results)


def stable_step(scenario: str, algorithm: str = "gauss-seidel", *, set=None) -> dict:
    """The largest stable communication step of a shipped scenario (docs/stability.md): the
    spectral radius of the linearized sampled loop, scanned and bisected on log h.

    Parameters
    ----------
    scenario : str
        A shipped scenario name (the analysis runs its pure models, not FMUs).
    algorithm : {"gauss-seidel", "jacobi"}
    set : dict or list of str, optional
        Parameter overrides, as `simulate` takes them.

    Returns
    -------
    dict
        ``step`` (s, the stable end of the bracket), ``rho_below`` < 1, ``rho_above`` > 1,
        ``bracket`` (lo, hi), ``algorithm``.

    Raises
    ------
    SystemSpecError
        An unknown instance or parameter, a value of the wrong type.
    KeyError
        An unknown scenario.

    Examples
    --------
    >>> orchestrator.stable_step("paper_wAFA")["step"]        # about 6.1e-5 s
    """
    from . import stability
    return stability.stable_step(scenario, algorithm, overrides=_assignments(set) or None)


def validate(fmu, *, set=None, step: Optional[float] = None, reference_dir=None, print_report: bool = False):
    """Run one FMU on the reference inputs it carries and compare every output (docs/validation.md).

    Parameters
    ----------
    fmu : str or Path
        A copy of one of our FMUs (yours, or one that went through another tool).
    set : list of str, optional
        "name=value" parameters of the FMU.
    step : float, optional
        The communication step (default the reference's; it must divide it).
    reference_dir : str or Path, optional
        A folder with the reference files, when the FMU does not carry them.
    print_report : bool
        Print the report's lines, as `spacerobot validate` does.

    Returns
    -------
    Report
        ``passed``, ``reasons`` (why not, one clause each), ``checks`` (per output: ``worst``,
        ``at``, ``bound``, ``passed``), ``lines`` (the printed report).

    Raises
    ------
    FileNotFoundError, ValueError
        Not an FMU, not one of ours, a malformed "name=value", a step that does not divide the
        reference's. A failing FMU is no exception: ``passed`` is False and ``reasons`` say why.

    Examples
    --------
    >>> report = orchestrator.validate("build/fmus/DeadZoneActuator.fmu")
    >>> report.passed
    True
    """
    from . import validation
    return validation.validate(fmu, list(set or ()), step, reference_dir, out=print if print_report else None)
