"""Ctrl-C deferral: `deferred_sigint`, during which SIGINT only sets a flag that the master
checks at its communication points, so that no KeyboardInterrupt ever lands inside an FMU or
ctypes call (the run then stops with `orchestrator.errors.Interrupted`, every FMU freed).
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import List

__all__ = ["deferred_sigint"]


class _InterruptFlag:
    """Set by the deferred SIGINT handler; `consumed` once a run has stopped on it."""
    __slots__ = ("requested", "consumed")

    def __init__(self):
        self.requested = False
        self.consumed = False


_NEVER = _InterruptFlag()          # the flag of code run outside `deferred_sigint` (never set)
_ACTIVE: List[_InterruptFlag] = []  # the main thread's active deferral (at most one)


@contextmanager
def deferred_sigint():
    """While active, SIGINT only sets the yielded flag's `requested` (checked by the master at
    its communication points); the previous handler is restored on leaving, and a request that
    no run consumed (a Ctrl-C after the last point) is then handed to it (the default handler
    raises KeyboardInterrupt there, outside any FMU call). Nested uses share the outer flag. In
    a thread other than the main one, or when SIGINT is ignored (SIG_IGN) or not handled from
    Python, nothing is installed and the flag is never set."""
    if _ACTIVE:
        yield _ACTIVE[-1]
        return
    flag = _InterruptFlag()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return
    previous = signal.getsignal(signal.SIGINT)
    if not callable(previous):        # SIG_IGN, SIG_DFL or not installed from Python: leave it
        yield flag
        return

    def handler(signum, frame):
        flag.requested = True

    signal.signal(signal.SIGINT, handler)
    _ACTIVE.append(flag)
    try:
        yield flag
    finally:
        _ACTIVE.pop()
        signal.signal(signal.SIGINT, previous)
        if flag.requested and not flag.consumed:
            flag.consumed = True
            previous(signal.SIGINT, None)
