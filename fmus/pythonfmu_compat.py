"""Workarounds for pythonfmu 0.7.0's C wrapper (pinned in pyproject.toml). An upgrade of
pythonfmu that fixes these deletes this file; nothing else depends on how they work.

1. Exception handler over-release. Any Python exception that leaves an FMI call becomes
   fmi2Fatal, and the handler (PySlaveInstance::handle_py_exception -> cleanPyObject) does
   Py_XDECREF on the instance, its class and its log queue without clearing the pointers;
   fmi2FreeInstance releases them again. Every Fatal corrupted the host's heap (a segfault at
   the next garbage collection, or at the second Fatal in a process). `fmi_entry` wraps the
   entry points: an exception leaving one first gives those three objects the reference the
   handler takes (`give_handler_references`).
2. Launcher namespace over-release. At every fmi2Instantiate the wrapper re-executes the
   launcher script with the module's namespace as globals and then Py_DECREFs that namespace,
   which PyModule_GetDict only lent (pythonfmu-export, findClass): the second instantiation
   found a cleared module, the third crashed the host. `LAUNCHER_GUARD`, appended to the
   generated launcher (fmus/build.py), gives the namespace a reserve of 2**20 references per
   execution (each instantiation takes one; one small dict leaks).

Both were measured (README, docs/pythonfmu.md) and are tested in tests/test_robustness.py and
tests/test_controller_fmus.py (three Fatals in one process, hundreds of re-instantiations).
"""
from __future__ import annotations

import ctypes
import functools

# Methods the C wrapper calls on the instance (PyObject_CallMethod by name).
FMI_ENTRY_POINTS = ("setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step",
                    "terminate", "get_real", "get_integer", "get_boolean", "get_string", "set_real",
                    "set_integer", "set_boolean", "set_string", "_get_fmu_state", "_set_fmu_state",
                    "_get_log_queue")

LAUNCHER_GUARD = "_ctypes.c_ssize_t.from_address(id(globals())).value += 1 << 20\n"


def give_handler_references(slave) -> None:
    """Add the one reference pythonfmu's exception handler will take from the instance, its
    class and its log queue (workaround 1). Called just before an exception leaves an FMI
    call; outside pythonfmu (a pure-Python test) it only leaks these three objects."""
    for obj in (slave, type(slave), slave.log_queue):
        ctypes.c_ssize_t.from_address(id(obj)).value += 1


def reraise_from_entry(slave, exc: BaseException) -> None:
    """The handler-reference bookkeeping of an exception leaving an entry point, once per
    exception (also when entry points nest)."""
    if not getattr(exc, "_handler_references_given", False):
        give_handler_references(slave)
        try:
            exc._handler_references_given = True
        except Exception:       # an exception type without __dict__: nothing nests it
            pass


def fmi_entry(method):
    """Wrap an FMI entry point with `reraise_from_entry` (idempotent)."""
    if getattr(method, "_fmi_entry", False):
        return method

    @functools.wraps(method)
    def entry(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except BaseException as exc:
            reraise_from_entry(self, exc)
            raise

    entry._fmi_entry = True
    return entry


def install_entry_points(cls) -> None:
    """Wrap every entry point `cls` defines itself (methods marked `_fmi_entry` already do the
    bookkeeping inline, on the hot path, and are left alone)."""
    for name in FMI_ENTRY_POINTS:
        if name in cls.__dict__:
            setattr(cls, name, fmi_entry(cls.__dict__[name]))
