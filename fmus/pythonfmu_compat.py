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

3. Exit order in a non-Python host. pythonfmu finalizes Python from the destructor of a static
   `std::shared_ptr<PyState>` of the FMU library, registered with the C++ exit handlers when the
   library is loaded, before any Python extension module exists. At exit() the handlers run
   last-registered-first, so every C++ static of an extension loaded later (scipy's `_uarray`:
   `static py_ref BackendNotImplementedError`) is destroyed while Python is still alive: that
   destructor drops a reference without clearing its pointer, Py_Finalize then frees the type
   (`globals_free`), and the heap is corrupted (SIGSEGV or "free(): corrupted unsorted chunks"
   inside Py_FinalizeEx, 19 of 25 C-host runs). Then the library's own destructor
   (`onLibraryUnload` -> `finalizePythonInterpreter`) resets the already destroyed shared_ptr, a
   second use-after-free (status 134 in a numpy-only FMU). Found with gdb (watchpoints on the
   freed chunk), valgrind ("Invalid read ... free'd by globals_free") and LD_DEBUG (docs/hosts.md).
   `finalize_python_first` registers pythonfmu's exported `finalizePythonInterpreter` with
   `__cxa_atexit` once our modules are imported, so that exit() finalizes Python first, as a
   Python process does; both destructors then find nothing to release. Harmless in a Python
   host (Python is finalized before exit() there, and the call only joins an idle thread).

All three were measured (docs/pythonfmu.md) and are tested: tests/test_robustness.py,
tests/test_controller_fmus.py (three Fatals in one process, hundreds of re-instantiations),
tests/test_external_hosts.py (every FMU, 10 runs each, in a C host and in the ecos tool).
"""
from __future__ import annotations

import ctypes
import functools
import os
import sys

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
        except AttributeError:  # an exception type without __dict__ (built in C): never nested by us
            return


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


_FINALIZE_REGISTERED: set = set()


def finalize_python_first(resources, model_identifier: str) -> bool:
    """Workaround 3: make exit() finalize the embedded interpreter before the C++ static
    destructors of the extension modules imported so far (register pythonfmu's
    `finalizePythonInterpreter` with __cxa_atexit; exit handlers run last-registered-first).
    Once per FMU library and process; a no-op (False) outside Linux, outside an FMU (no
    resources folder) or when the FMU's library is not the one loaded. The library must stay
    loaded until exit: pythonfmu 0.7.0's carries STB_GNU_UNIQUE symbols, which make glibc keep
    it after dlclose (tested)."""
    if not sys.platform.startswith("linux") or not resources:
        return False
    library = os.path.normpath(os.path.join(str(resources), os.pardir, "binaries", "linux64",
                                            model_identifier + ".so"))
    if library in _FINALIZE_REGISTERED:
        return True
    try:       # RTLD_NOLOAD: the copy the host loaded, never a second one
        finalize = ctypes.cast(ctypes.CDLL(library, mode=os.RTLD_NOLOAD).finalizePythonInterpreter,
                               ctypes.c_void_p)
    except (OSError, AttributeError):
        return False
    register = ctypes.CDLL(None).__cxa_atexit
    register.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    register.restype = ctypes.c_int
    if register(finalize, None, None) != 0:
        return False
    _FINALIZE_REGISTERED.add(library)
    return True
