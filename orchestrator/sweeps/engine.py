"""The Dask engine: `connect` gives a client of a new LocalCluster or of a running cluster (probed
first, `probe_scheduler`), its workers prepared by our plugins; `compute` submits the points and
hands each result back as it finishes. How and why (one single-threaded worker process per core,
the SSP in each worker's local directory, a dead worker's point retried once, then failed and
not cached): docs/sweeps.md, "How it runs"."""
from __future__ import annotations

import contextlib
import logging
import signal
import socket
import struct
import time
from pathlib import Path
from typing import Callable, Optional, Sequence

import dask
from dask.system import CPU_COUNT
from dask.utils import parse_timedelta
from distributed import Client, KilledWorker, LocalCluster, as_completed
from distributed.diagnostics.plugin import WorkerPlugin
from distributed.protocol.core import loads
from distributed.protocol.utils import unpack_frames

from ..errors import SweepEngineError
from . import evaluation
from .evaluation import empty_row, one_line

__all__ = ["ALLOWED_FAILURES", "SweepEngineError", "default_workers", "probe_scheduler", "connect",
           "cluster_text", "compute"]

# The scheduler retries a point whose worker process died this many times (then KilledWorker).
ALLOWED_FAILURES = 1
# A Dask handshake is a small dict (compression, python version, pickle protocol): a few hundred
# bytes. A first message declaring more is not Dask (Dask itself would allocate whatever a
# garbage length says: 3 EiB for an HTTP server's reply).
HANDSHAKE_MAX_BYTES = 1 << 16


def default_workers() -> int:
    """One worker process per core this process may use (`dask.system.CPU_COUNT`: affinity and
    cgroup CPU quotas included)."""
    return max(1, CPU_COUNT)


def probe_scheduler(address: str, timeout: float) -> None:
    """Check that a Dask comm answers at a tcp:// `address` within `timeout` s, before any Dask
    code reads from it: connect (retrying a refused connection until the deadline, as Dask does
    while a scheduler starts), read the handshake that a Dask listener sends first (8-byte
    length, frames, msgpack) with the size bounded by HANDSHAKE_MAX_BYTES, and check it is one.
    A SweepEngineError in one line otherwise. Other schemes (tls://, ucx://, ...) are not
    probed: Dask's own connect timeout is all they get."""
    if not address.startswith("tcp://"):
        return
    host, _, port_text = address[len("tcp://"):].rstrip("/").rpartition(":")
    host = host.strip("[]")
    fail = lambda why: SweepEngineError(f"cannot reach the Dask scheduler at {address}: {why}")
    try:
        port = int(port_text)
    except ValueError:
        raise fail("expected tcp://host:port") from None
    deadline = time.monotonic() + timeout
    while True:
        try:
            sock = socket.create_connection((host, port), timeout=max(0.05, deadline - time.monotonic()))
            break
        except ConnectionRefusedError as exc:
            if time.monotonic() + 0.2 > deadline:
                raise fail(f"connection refused for {timeout:g} s ({exc.strerror or exc})") from None
            time.sleep(0.2)
        except OSError as exc:       # unresolvable host, unreachable network, connect timeout
            raise fail(f"{exc.strerror or type(exc).__name__} (within {timeout:g} s)") from None

    def read(n: int) -> bytes:
        data = b""
        while len(data) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise socket.timeout
            sock.settimeout(left)
            chunk = sock.recv(n - len(data))
            if not chunk:
                raise fail("it closed the connection without a Dask handshake (is it a Dask scheduler?)")
            data += chunk
        return data

    with sock:
        try:
            (size,) = struct.unpack("Q", read(8))
            if not 0 < size <= HANDSHAKE_MAX_BYTES:
                raise fail(f"it does not speak Dask's protocol (its first message declares {size} bytes; a Dask "
                           f"handshake has at most {HANDSHAKE_MAX_BYTES})")
            body = read(size)
        except socket.timeout:
            raise fail(f"no Dask handshake within {timeout:g} s (is it a Dask scheduler?)") from None
        except OSError as exc:
            raise fail(f"{exc.strerror or type(exc).__name__} while waiting for its handshake") from None
    try:
        frames, more = unpack_frames(body, partial=True)
        info = loads(frames, deserialize=False) if not more else None
    except Exception:                # anything that does not parse is not Dask
        info = None
    if not (isinstance(info, dict) and "pickle-protocol" in info):
        raise fail("it does not speak Dask's protocol (its first message is not a Dask handshake)")


class KeepSSPsInWorkerDirectory(WorkerPlugin):
    """Every worker keeps the SSPs of its co-simulation points in its own local directory, which
    Dask removes with the worker."""

    name = "spacerobot-sweep-ssp-folder"

    def setup(self, worker):
        folder = Path(worker.local_directory) / "spacerobot-ssp"
        folder.mkdir(parents=True, exist_ok=True)
        evaluation.use_ssp_folder(folder)


class LeaveCtrlCToTheClient(WorkerPlugin):
    """Our local clusters' workers ignore Ctrl-C: it reaches the whole process group, and the
    client handles it (saves the finished points, shuts the cluster down). Workers of a cluster
    given by address are not touched."""

    name = "spacerobot-sweep-ignore-sigint"

    def setup(self, worker):
        signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def connect(workers: Optional[int] = None, scheduler: Optional[str] = None, timeout: str = "10s"):
    """A dask Client whose workers are ready for sweep points.

    Parameters
    ----------
    workers : int, optional
        A new LocalCluster of this many single-threaded worker processes (default: one per core,
        `default_workers`).
    scheduler : str, optional
        The address of a running cluster instead (``tcp://host:port``), probed first.
    timeout : str
        How long to wait for the scheduler (a Dask time, "10s").

    Returns
    -------
    contextmanager of distributed.Client
        The client; the cluster (a local one) closes with it. SweepEngineError if the scheduler
        cannot be reached, or does not answer as a Dask scheduler, within `timeout`.
    """
    # Dask's statistical profiler samples each task's Python stack every 10 ms: 10 % of a
    # monolithic point's time here (benchmarks/bench_sweep.py). Off for our local workers.
    # worker-saturation 1.0: a worker holds only the points it is running (Dask's default 1.1 lets
    # a one-thread worker hold a second one), so a point that kills its worker process takes no
    # queued innocent point with it: the scheduler counts a death against every point the worker
    # held, and an innocent point held twice by a dying worker would fail as KilledWorker.
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
                          "distributed.scheduler.worker-saturation": 1.0,
                          "distributed.worker.profile.enabled": False}):
        if scheduler:
            probe_scheduler(scheduler, parse_timedelta(timeout, default="seconds"))
            try:
                client = Client(scheduler, timeout=timeout)
            except OSError as exc:              # refused, unreachable, timed out
                raise SweepEngineError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
            with client:
                client.register_plugin(KeepSSPsInWorkerDirectory())
                yield client
        else:
            # silence_logs: the points record what failed (worker deaths included); the engine's
            # own log lines would only interleave with the progress line.
            with LocalCluster(n_workers=workers or default_workers(), threads_per_worker=1, processes=True,
                              dashboard_address=":0", silence_logs=logging.CRITICAL) as cluster, \
                    Client(cluster) as client:
                client.register_plugin(LeaveCtrlCToTheClient())
                client.register_plugin(KeepSSPsInWorkerDirectory())
                yield client


def cluster_text(client) -> str:
    """'address: N worker processes, T threads; a point whose worker dies is retried R time(s)'."""
    info = client.scheduler_info()
    workers = info.get("workers", {})
    threads = sum(w.get("nthreads", 1) for w in workers.values())
    try:
        allowed = client.run_on_scheduler(lambda dask_scheduler: dask_scheduler.allowed_failures)
    except Exception:                       # a scheduler that refuses run_on_scheduler
        allowed = "?"
    return (f"{info.get('address', '?')}: {len(workers)} worker processes, {threads} threads; a point whose "
            f"worker dies is retried {allowed} time(s)")


def _bytes(data: bytes) -> bytes:
    return data


def compute(client, tasks: Sequence[dict], ssp: Optional[bytes], ssp_token: Optional[str],
            finished: Callable[[dict, dict, bool], None]) -> bool:
    """Submit the points and collect them as they finish.

    Parameters
    ----------
    client : distributed.Client
        A client from `connect`.
    tasks : sequence of dict
        The points' tasks (records.py `make_task`).
    ssp, ssp_token : bytes and str, or None
        The SSP of a co-simulation and its Dask token (`dask.base.tokenize`).
    finished : callable
        Called as each point ends: finished(task, row, lost), `lost` true for a point the engine
        lost (a worker that died twice, a lost connection, a worker that refused it).

    Returns
    -------
    bool
        True if interrupted (Ctrl-C): the unfinished points were cancelled.
    """
    payload, futures = None, {}
    try:
        if ssp is not None:
            # A task holding the bytes (not `scatter`): if every worker holding a copy dies, the
            # scheduler can recompute it from its spec.
            payload = client.submit(_bytes, ssp, key=f"spacerobot-ssp-{ssp_token}", pure=False)
        for t in tasks:
            futures[client.submit(evaluation.evaluate, t, payload, key=f"spacerobot-point-{t['key']}",
                                  pure=False)] = t
        for f in as_completed(list(futures)):
            t = futures.pop(f)
            lost = empty_row(t["kind"])
            try:
                finished(t, f.result(), False)
            except KilledWorker as exc:
                finished(t, {**lost, "error": f"worker process died while running this point, also when retried "
                                              f"on a replacement ({one_line(exc)})"}, True)
            except Exception as exc:           # the engine lost the task (connection, cancellation)
                finished(t, {**lost, "error": f"engine: {type(exc).__name__}: {one_line(exc)}"}, True)
        return False
    except KeyboardInterrupt:
        client.cancel(list(futures) + ([payload] if payload is not None else []), force=True)
        return True
