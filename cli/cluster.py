"""``bakekit run --cluster``: a recipe's entries as tasks on a Dask distributed cluster.

Each entry runs the same argument words a local worker would run, so the outputs are the same bytes.
The recipe runner (:func:`bakekit.recipe.run_entries`) sees an ordinary ``concurrent.futures`` executor:
:class:`ClusterPool` wraps a ``distributed.Client`` and sends the entries as Dask tasks of one or more
entries each (small bakes share a task: Dask's cost per task is ~5 ms of CPU; see :class:`ClusterPool`).

``local[:N]`` starts a process ``LocalCluster`` whose workers fork from a forkserver started as soon as
the recipe is read (:func:`prestart_local_workers`), with Dask and the recipe's bakes imported there once,
while this process validates the recipe and imports Dask itself; the workers run no statistical profiler.

Two ways for workers to reach the files:

* **shared filesystem** (the default): workers open the recipe's paths themselves, so every path must
  resolve the same on every worker. Before anything runs, a probe task on every worker checks that it can
  read each input and write into each output folder, and names the worker and path that fail.
* **ship** (``--ship``): the client reads each entry's input files and sends their bytes with the task; the
  worker bakes in a private temporary folder and returns the output bytes, which the client writes itself,
  atomically. Only the files an entry names are shipped: a glTF with external buffers or a scene file
  that names textures needs the shared filesystem (or a GLB).

Why Dask rather than Ray: the entries are independent file-to-file jobs, so no actors or object store are
needed; ``distributed`` is pure Python and light to install (Ray is ~250 MB), an in-process cluster starts
in ~50 ms for tests and a process ``LocalCluster`` in ~2-3 s, and the scheduler reschedules the tasks of a
worker that dies, which is the fault model a build farm has.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path

INSTALL = "pip install 'bakekit[cluster]'"
DEFAULT_TIMEOUT = 10.0
IN_FLIGHT_PER_THREAD = 2  # tasks sent per worker thread: one running, one on its way
BATCH_SECONDS = 0.05  # work per task to aim for: Dask's own cost per task (~5 ms of CPU) is then ~10 %
MAX_BATCH = 32


class ClusterUnavailable(Exception):
    """Dask is not installed (exit 2 with the install command)."""


@dataclass(frozen=True)
class ClusterAddress:
    """``local`` / ``local:N`` (a LocalCluster of N worker processes) or a scheduler address."""

    local: bool
    workers: int | None = None
    address: str | None = None

    @classmethod
    def parse(cls, text: str) -> "ClusterAddress":
        """Raises ``ValueError`` with the reason for a malformed address."""
        text = text.strip()
        if text == "local" or text.startswith("local:"):
            if text == "local":
                return cls(True, None)
            n = text.split(":", 1)[1]
            if not n.isdigit() or int(n) < 1:
                raise ValueError(f"{text!r}: expected local or local:N with N a worker count >= 1")
            return cls(True, int(n))
        if "://" not in text:
            raise ValueError(f"{text!r}: expected local[:N] or a scheduler address such as tcp://HOST:8786")
        scheme, rest = text.split("://", 1)
        if scheme not in ("tcp", "tls", "inproc", "ws", "wss") or not rest:
            raise ValueError(f"{text!r}: expected local[:N] or a scheduler address such as tcp://HOST:8786")
        return cls(False, None, text)


def _require_distributed():
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ClusterUnavailable(f"needs Dask distributed, which is not installed: {INSTALL}") from None
    return distributed


WORKER_PRELOAD = ("distributed", "bakekit_cli.main", "bakekit_cli.group", "bakekit_cli.run", "bakekit_cli.cluster",
                  "bakekit.io.images", "numpy", "OpenImageIO")


def prestart_local_workers(preload: list[str] | tuple[str, ...] = ()) -> bool:
    """Start now, in its own process, the forkserver that a ``local[:N]`` cluster's worker processes fork
    from, importing Dask, bakekit and ``preload`` (the recipe's bake modules) there while this process
    goes on planning the recipe and starting the scheduler. Each worker then starts in a few
    milliseconds with everything imported, instead of a fresh interpreter importing it all (spawn, ~1 s
    of CPU each). False where there is no forkserver (the cluster then spawns its workers).

    Only the first call in a process starts it (a forkserver is one per process); a single-threaded
    server process that has imported OpenImageIO but never used it is safe to fork, as for run's pool."""
    import multiprocessing

    if "forkserver" not in multiprocessing.get_all_start_methods():
        return False
    from multiprocessing import forkserver

    if getattr(forkserver._forkserver, "_forkserver_pid", None) is None:
        multiprocessing.get_context("forkserver").set_forkserver_preload([*WORKER_PRELOAD, *preload])
    forkserver.ensure_running()
    return True


def connect(address: ClusterAddress, timeout: float = DEFAULT_TIMEOUT, default_workers: int = 2):
    """A ``distributed.Client`` on the scheduler at ``address`` (or on a new LocalCluster), and the cluster
    to close afterwards (``None`` for a remote one). Raises ``ConnectionError`` naming the address when
    the scheduler cannot be reached within ``timeout`` seconds."""
    distributed = _require_distributed()
    import logging

    for name in ("distributed", "distributed.worker", "distributed.scheduler", "distributed.nanny",
                 "distributed.core", "distributed.client"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
    if address.local:
        import dask

        import warnings

        method = "forkserver" if prestart_local_workers() else "spawn"
        # no statistical profiler on the workers: it samples the running bake's stack every 10 ms on the
        # worker's event loop, for a dashboard a local run does not start (~1 ms of CPU per small entry)
        dask.config.set({"distributed.worker.daemon": False, "distributed.admin.tick.limit": "60s",
                         "distributed.worker.multiprocessing-method": method,
                         "distributed.worker.profile.enabled": False})
        import distributed.utils

        # distributed would otherwise set its own preload on first use (importing every optional package
        # it knows of, here); the forkserver is already running with ours
        distributed.utils._forkserver_preload_set = True
        with warnings.catch_warnings():  # "port 8787 in use" and the like: a run prints nothing of Dask's
            warnings.simplefilter("ignore")
            cluster = distributed.LocalCluster(n_workers=address.workers or default_workers, threads_per_worker=1,
                                               processes=True, dashboard_address=None,
                                               silence_logs=logging.CRITICAL)
        return distributed.Client(cluster, timeout=timeout, set_as_default=False), cluster
    return _connect_within(distributed, address.address, timeout), None


def _connect_within(distributed, address: str, timeout: float):
    """``distributed.Client(address)`` under a wall-clock deadline. Whatever goes wrong on the way (refused,
    unroutable, something that is not a Dask scheduler answering garbage) is one ``ConnectionError``
    naming the address; a half-made client is closed and its finaliser kept quiet."""
    import sys
    import threading

    outcome: dict = {}

    def attempt():
        try:
            outcome["client"] = distributed.Client(address, timeout=timeout, set_as_default=False)
        except BaseException as exc:  # noqa: BLE001 - any failure to connect means "cannot reach"
            outcome["error"] = exc

    thread = threading.Thread(target=attempt, name="bakekit-cluster-connect", daemon=True)
    thread.start()
    thread.join(timeout + 2.0)
    if "client" in outcome:
        return outcome["client"]
    sys.unraisablehook = lambda unraisable: None  # a half-made Client's __del__ would print a traceback
    why = type(outcome["error"]).__name__ if "error" in outcome else "no answer"
    raise ConnectionError(f"cannot reach the scheduler at {address} within {timeout:g} s ({why})")


# ---------------------------------------------------------------------------------------------------
# Work done on a worker
# ---------------------------------------------------------------------------------------------------
def _timed(execute, command: str, argv: list[str], cwd: str, submitted: float) -> dict:
    """Run one entry on a worker; the result says where and when."""
    import socket

    start, cpu = time.time(), time.thread_time()
    code, out, err = execute(command, argv, cwd)
    cpu = time.thread_time() - cpu
    try:
        from distributed import get_worker

        worker = get_worker().address
    except Exception:  # noqa: BLE001 - outside a worker (tests): the host
        worker = socket.gethostname()
    return {"result": (code, out, err), "worker": worker, "queued": max(0.0, start - submitted),
            "ran": time.time() - start, "cpu": cpu}


def _shipped(execute, command: str, argv: list[str], files: dict[str, bytes], outputs: list[str],
             submitted: float) -> dict:
    """Write the shipped inputs into a private folder, bake there, return the outputs' bytes.

    ``files`` maps relative input paths to bytes; ``outputs`` are the relative paths the entry writes
    (a file, or a folder whose files all come back)."""
    work = tempfile.mkdtemp(prefix="bakekit-ship-")
    try:
        for rel, data in files.items():
            target = Path(work, rel)
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        for rel in outputs:
            Path(work, rel).parent.mkdir(parents=True, exist_ok=True)
        done = _timed(execute, command, argv, work, submitted)
        produced: dict[str, bytes] = {}
        if done["result"][0] == 0:
            for rel in outputs:
                p = Path(work, rel)
                if p.is_dir():
                    for f in sorted(p.rglob("*")):
                        if f.is_file():
                            produced[str(Path(rel, f.relative_to(p)))] = f.read_bytes()
                elif p.is_file():
                    produced[rel] = p.read_bytes()
        done["outputs"] = produced
        return done
    finally:
        shutil.rmtree(work, ignore_errors=True)


def probe_paths(inputs: list[str], folders: list[str]) -> list[str]:
    """On a worker: the inputs it cannot read and the output folders it cannot write into."""
    bad = [f"cannot read {p}" for p in inputs if not os.access(p, os.R_OK)]
    bad += [f"cannot write into {d}" for d in folders if not (os.path.isdir(d) and os.access(d, os.W_OK))]
    return bad


# ---------------------------------------------------------------------------------------------------
# The executor the recipe runner uses
# ---------------------------------------------------------------------------------------------------
def _run_batch(items: list[dict]) -> list[dict]:
    """On a worker: run a batch of entries one after another (each as :func:`_timed` or :func:`_shipped`
    would), so that a run of many small bakes pays Dask's per-task cost once per batch, not per entry."""
    return [_shipped(**item) if "files" in item else _timed(**item) for item in items]


class _Queued:
    __slots__ = ("key", "item", "result", "cwd")

    def __init__(self, key, item, result, cwd):
        self.key, self.item, self.result, self.cwd = key, item, result, cwd


class ClusterPool:
    """A ``concurrent.futures``-style executor over a Dask client: ``submit(execute, command, argv, cwd)``.

    With ``ship``, ``entries_by_argv`` maps each entry's ``(command, tuple(argv))`` to its ``(inputs,
    outputs)`` (paths relative to ``cwd``) so the pool knows which bytes to send and which to take back.
    ``details`` collects, per entry, the worker and the queue and run times for the run's ``--json``.

    Entries wait here and go out as Dask tasks of one or more entries (:func:`_run_batch`), at most
    :data:`IN_FLIGHT_PER_THREAD` tasks per worker thread at a time, each as big as fills about
    :data:`BATCH_SECONDS` of work at the median CPU time of the entries seen so far (one entry until there
    is one; CPU, not wall time, which a loaded machine stretches while Dask's cost per task stays CPU): a
    recipe of 200 small bakes pays Dask's ~5 ms of CPU per task (client, scheduler and worker) a dozen
    times instead of 200, while one of big bakes still sends one entry per task, which balances best.
    A worker that dies costs a retry of its batch (Dask reschedules it; the outputs are the same bytes).
    """

    def __init__(self, client, cluster=None, ship: bool = False, entries_by_argv=None, write_output=None,
                 client_cache=None):
        import threading

        self.client_cache = client_cache  # --ship with --cache: looked up here before anything is sent
        self.client = client
        self.cluster = cluster
        self.ship = ship
        self.entries_by_argv = entries_by_argv or {}
        self.write_output = write_output
        self.details: dict[tuple, dict] = {}
        self._futures: list = []
        self._lock = threading.RLock()
        self._queue: list[_Queued] = []
        self._in_flight = 0
        self._entry_seconds: list[float] = []
        self._stopped = False
        self.close_seconds = 0.0
        try:
            threads = sum(client.nthreads().values())
        except Exception:  # noqa: BLE001 - a scheduler that does not say: assume a small cluster
            threads = 2
        self._slots = IN_FLIGHT_PER_THREAD * max(1, threads)

    def submit(self, execute, command: str, argv: list[str], cwd: str) -> Future:
        result: Future = Future()
        result.set_running_or_notify_cancel()
        key = (command, tuple(argv))
        submitted = time.time()
        if self.ship:
            inputs, outputs = self.entries_by_argv[key]
            if self.client_cache is not None:
                restored = self.client_cache.lookup(command, list(argv), cwd)
                if restored is not None:
                    self.details[key] = {"worker": "cache", "queued_seconds": 0.0, "run_seconds": 0.0}
                    result.set_result(restored)
                    return result
            files = {}
            for rel in inputs:
                p = Path(cwd, rel)
                if p.is_file():
                    files[rel] = p.read_bytes()
                elif p.is_dir():
                    for f in sorted(p.rglob("*")):
                        if f.is_file():
                            files[str(Path(rel, f.relative_to(p)))] = f.read_bytes()
            item = {"execute": execute, "command": command, "argv": list(argv), "files": files,
                    "outputs": list(outputs), "submitted": submitted}
        else:
            item = {"execute": execute, "command": command, "argv": list(argv), "cwd": cwd, "submitted": submitted}
        with self._lock:
            self._queue.append(_Queued(key, item, result, cwd))
        self._send()
        return result

    def _batch_size(self) -> int:
        if not self._entry_seconds:
            return 1
        seen = sorted(self._entry_seconds)
        median = seen[len(seen) // 2]
        return max(1, min(MAX_BATCH, int(BATCH_SECONDS / max(median, 1e-4))))

    def _send(self) -> None:
        """Send queued entries while there are free slots (from ``submit`` and as each task finishes)."""
        with self._lock:
            while self._queue and self._in_flight < self._slots and not self._stopped:
                size = self._batch_size()
                # spread what is left over the free slots rather than leaving one worker the tail
                free = self._slots - self._in_flight
                size = max(1, min(size, -(-len(self._queue) // free)))
                batch, self._queue = self._queue[:size], self._queue[size:]
                task = self.client.submit(_run_batch, [q.item for q in batch], pure=False)
                self._in_flight += 1
                self._futures.append(task)
                task.add_done_callback(lambda f, batch=batch: self._done(f, batch))

    def _done(self, task_future, batch: list[_Queued]) -> None:
        try:
            values = task_future.result()
        except BaseException as exc:  # noqa: BLE001 - handed to the runner, which reports each entry
            values = None
            error = exc if isinstance(exc, Exception) else RuntimeError(str(exc))
        with self._lock:
            self._in_flight -= 1
            if values is not None:
                self._entry_seconds.extend(v["cpu"] for v in values)
        for q, value in zip(batch, values or [None] * len(batch)):
            if value is None:
                q.result.set_exception(error)
                continue
            try:
                if self.ship and value["result"][0] == 0:
                    self.write_output(q.cwd, value["outputs"], self.entries_by_argv[q.key][1])
                    if self.client_cache is not None:
                        self.client_cache.store(q.item["command"], q.item["argv"], q.cwd, value["result"][1])
                self.details[q.key] = {"worker": value["worker"], "queued_seconds": round(value["queued"], 6),
                                       "run_seconds": round(value["ran"], 6), "cpu_seconds": round(value["cpu"], 6)}
                q.result.set_result(value["result"])
            except BaseException as exc:  # noqa: BLE001
                q.result.set_exception(exc if isinstance(exc, Exception) else RuntimeError(str(exc)))
        self._send()

    def probe(self, inputs: list[str], folders: list[str]) -> list[str]:
        """``worker: problem`` for every worker that cannot see a path (shared-filesystem mode)."""
        answers = self.client.run(probe_paths, inputs, folders)
        return [f"worker {w}: {problem}" for w, problems in sorted(answers.items()) for problem in problems]

    def interrupt(self) -> None:
        """Cancel the tasks sent; the entries still waiting here fail as cancelled (they wrote nothing)."""
        from concurrent.futures import CancelledError

        with self._lock:
            self._stopped = True
            queued, self._queue = self._queue, []
        for task in self._futures:
            task.cancel()
        for q in queued:
            q.result.set_exception(CancelledError("interrupted before it was sent"))

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        started = time.perf_counter()
        try:
            self._shutdown(cancel_futures)
        finally:
            self.close_seconds = time.perf_counter() - started

    def _shutdown(self, cancel_futures: bool) -> None:
        if cancel_futures:
            self.interrupt()
        try:
            self.client.close(timeout=5)
        except Exception:  # noqa: BLE001 - closing a client to a dead scheduler
            pass
        if self.cluster is not None:
            try:
                self.cluster.close(timeout=10)
            except Exception:  # noqa: BLE001
                pass
