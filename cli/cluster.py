"""``bakekit run --cluster``: a recipe's entries as tasks on a Dask distributed cluster.

Each entry becomes one Dask task running the same argument words a local worker would run, so the outputs
are the same bytes. The recipe runner (:func:`bakekit.recipe.run_entries`) sees an ordinary
``concurrent.futures`` executor: :class:`ClusterPool` wraps a ``distributed.Client``.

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

        dask.config.set({"distributed.worker.daemon": False, "distributed.admin.tick.limit": "60s"})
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

    start = time.time()
    code, out, err = execute(command, argv, cwd)
    try:
        from distributed import get_worker

        worker = get_worker().address
    except Exception:  # noqa: BLE001 - outside a worker (tests): the host
        worker = socket.gethostname()
    return {"result": (code, out, err), "worker": worker, "queued": max(0.0, start - submitted),
            "ran": time.time() - start}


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
class ClusterPool:
    """A ``concurrent.futures``-style executor over a Dask client: ``submit(execute, command, argv, cwd)``.

    With ``ship``, ``entries_by_argv`` maps each entry's ``(command, tuple(argv))`` to its ``(inputs,
    outputs)`` (paths relative to ``cwd``) so the pool knows which bytes to send and which to take back.
    ``details`` collects, per entry, the worker and the queue and run times for the run's ``--json``.
    """

    def __init__(self, client, cluster=None, ship: bool = False, entries_by_argv=None, write_output=None,
                 client_cache=None):
        self.client_cache = client_cache  # --ship with --cache: looked up here before anything is sent
        self.client = client
        self.cluster = cluster
        self.ship = ship
        self.entries_by_argv = entries_by_argv or {}
        self.write_output = write_output
        self.details: dict[tuple, dict] = {}
        self._futures: list = []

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
            task = self.client.submit(_shipped, execute, command, list(argv), files, list(outputs), submitted,
                                      pure=False)
        else:
            task = self.client.submit(_timed, execute, command, list(argv), cwd, submitted, pure=False)
        self._futures.append(task)

        def done(task_future):
            try:
                value = task_future.result()
                if self.ship and value["result"][0] == 0:
                    self.write_output(cwd, value["outputs"], self.entries_by_argv[key][1])
                    if self.client_cache is not None:
                        self.client_cache.store(command, list(argv), cwd, value["result"][1])
                self.details[key] = {"worker": value["worker"], "queued_seconds": round(value["queued"], 6),
                                     "run_seconds": round(value["ran"], 6)}
                result.set_result(value["result"])
            except BaseException as exc:  # noqa: BLE001 - handed to the runner, which reports the entry
                result.set_exception(exc if isinstance(exc, Exception) else RuntimeError(str(exc)))

        task.add_done_callback(done)
        return result

    def probe(self, inputs: list[str], folders: list[str]) -> list[str]:
        """``worker: problem`` for every worker that cannot see a path (shared-filesystem mode)."""
        answers = self.client.run(probe_paths, inputs, folders)
        return [f"worker {w}: {problem}" for w, problems in sorted(answers.items()) for problem in problems]

    def interrupt(self) -> None:
        for task in self._futures:
            task.cancel()

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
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
