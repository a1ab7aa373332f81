"""``bakekit run --cluster``: entries as Dask tasks, the same bytes as ``--jobs 1``, files shared or shipped,
a worker killed mid-recipe costing a retry, and one-line errors for what cannot work."""
from __future__ import annotations

import json
import os
import signal
import sys
import time

import numpy as np
import pytest
from conftest import assert_one_line_error

from bakekit.io.images import write_image

import distributed  # the test extra installs the cluster extra: a missing one is a failure, not a skip


def _heights(folder, n):
    y, x = np.mgrid[0:48, 0:40] / 40.0
    for i in range(n):
        write_image(folder / f"h{i}.png", (0.5 + 0.4 * np.sin(6.0 * x + i) * np.cos(5.0 * y)).astype(np.float32),
                    depth="16")


def _recipe(folder, n, extra=""):
    text = "".join(f'[[bake]]\ncommand = "normal"\ninput = "h{i}.png"\noutput = "out/n{i}.png"\n'
                   f'strength = {1 + i % 3}\n{extra}\n' for i in range(n))
    (folder / "out").mkdir(exist_ok=True)
    (folder / "r.toml").write_text(text)
    return folder / "r.toml"


@pytest.fixture(scope="module")
def scheduler():
    """One process LocalCluster for the module; the CLI reaches it by its tcp:// address."""
    import logging

    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                       silence_logs=logging.CRITICAL)
    yield cluster
    cluster.close()


def _outputs(folder, n):
    return [(folder / "out" / f"n{i}.png").read_bytes() for i in range(n)]


def test_cluster_bytes_equal_jobs_1_shared_and_shipped(tmp_path, invoke, scheduler):
    _heights(tmp_path, 4)
    r = _recipe(tmp_path, 4)
    assert invoke("run", r, "--jobs", "1").exit_code == 0
    reference = _outputs(tmp_path, 4)
    for extra in ([], ["--ship"]):
        for p in (tmp_path / "out").iterdir():
            p.unlink()
        result = invoke("run", r, "--cluster", scheduler.scheduler_address, "--json", *extra)
        assert result.exit_code == 0, result.stderr
        assert _outputs(tmp_path, 4) == reference
        summary = json.loads(result.stdout)
        client = distributed.Client(scheduler.scheduler_address, set_as_default=False)
        workers = set(client.scheduler_info()["workers"])
        client.close()
        assert len(workers) == 2
        for entry in summary["entries"]:
            assert entry["exit_code"] == 0
            assert entry["worker"] in workers
            assert entry["queued_seconds"] >= 0 and entry["run_seconds"] > 0
        assert summary["choices"]["files"] == ("ship" if extra else "shared")
        assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]  # no temporaries


def test_ship_uses_the_clients_cache(tmp_path, invoke, scheduler):
    _heights(tmp_path, 3)
    r = _recipe(tmp_path, 3)
    args = ("run", r, "--cluster", scheduler.scheduler_address, "--ship", "--cache", tmp_path / "c", "--json")
    first = invoke(*args)
    assert first.exit_code == 0, first.stderr
    assert json.loads(first.stdout)["stats"]["cache_misses"] == 3
    baked = _outputs(tmp_path, 3)
    assert len(list((tmp_path / "c" / "v1" / "entries").iterdir())) == 3
    for p in (tmp_path / "out").iterdir():
        p.unlink()
    second = json.loads(invoke(*args).stdout)
    assert second["stats"]["cache_hits"] == 3 and second["stats"]["cache_misses"] == 0
    assert {e["worker"] for e in second["entries"]} == {"cache"}  # nothing was sent
    assert _outputs(tmp_path, 3) == baked


def test_hits_restored_by_workers_are_not_left_older_than_the_recipe(tmp_path, invoke, scheduler):
    """A worker's restore leaves an output that already holds the bytes alone when it is newer than its
    input; the client sets the time of one older than the recipe (run's depfile names the recipe too)."""
    _heights(tmp_path, 2)
    r = _recipe(tmp_path, 2)
    args = ("run", r, "--cluster", scheduler.scheduler_address, "--cache", tmp_path / "c", "--json")
    assert invoke(*args).exit_code == 0
    day = 86400
    recipe_time = os.stat(r).st_mtime
    for i in range(2):
        os.utime(tmp_path / f"h{i}.png", (recipe_time - 2 * day,) * 2)
        os.utime(tmp_path / "out" / f"n{i}.png", (recipe_time - day,) * 2)
    second = invoke(*args)
    assert json.loads(second.stdout)["stats"]["cache_hits"] == 2, second.stderr
    for i in range(2):
        assert os.stat(tmp_path / "out" / f"n{i}.png").st_mtime_ns >= os.stat(r).st_mtime_ns


def test_shipped_folder_output_is_replaced_whole(tmp_path, invoke, scheduler):
    h, w = 16, 32
    y, x = np.mgrid[0:h, 0:w]
    write_image(tmp_path / "pano.exr", np.dstack([x / w, y / h, 0.5 + 0 * x]).astype(np.float32), depth="float")
    (tmp_path / "r.toml").write_text('[[bake]]\ncommand = "cubemap"\ninput = "pano.exr"\nfrom = "latlong"\n'
                                     'output = "faces"\nsize = 8\n')
    args = ("run", tmp_path / "r.toml", "--cluster", scheduler.scheduler_address, "--ship")
    assert invoke(*args).exit_code == 0
    faces = {p.name: p.read_bytes() for p in (tmp_path / "faces").iterdir()}
    (tmp_path / "faces" / "stray.png").write_bytes(b"left from an older bake")
    result = invoke(*args)
    assert result.exit_code == 0, result.stderr
    assert {p.name: p.read_bytes() for p in (tmp_path / "faces").iterdir()} == faces


def test_local_cluster_and_a_failing_entry_is_not_retried(tmp_path, invoke):
    _heights(tmp_path, 2)
    (tmp_path / "h1.png").write_bytes(b"not a png")  # bad input: fails once, reported, the rest go on
    r = _recipe(tmp_path, 2)
    result = invoke("run", r, "--cluster", "local:2", "--json")
    assert result.exit_code == 1
    entries = {e["index"]: e for e in json.loads(result.stdout)["entries"]}
    assert entries[1]["exit_code"] == 0 and entries[2]["exit_code"] == 1
    assert "h1.png" in entries[2]["error"]
    assert (tmp_path / "out" / "n0.png").exists() and not (tmp_path / "out" / "n1.png").exists()


def test_unreachable_scheduler_is_one_line_naming_it(tmp_path, invoke):
    _heights(tmp_path, 1)
    r = _recipe(tmp_path, 1)
    t0 = time.monotonic()
    result = invoke("run", r, "--cluster", "tcp://127.0.0.1:9", "--cluster-timeout", "1")
    assert_one_line_error(result, 1, "tcp://127.0.0.1:9")
    assert time.monotonic() - t0 < 20


@pytest.mark.parametrize("args, fragment", [
    (["--ship"], "--ship"),
    (["--cluster", "local:0"], "--cluster"),
    (["--cluster", "somewhere"], "--cluster"),
])
def test_usage_errors(tmp_path, invoke, args, fragment):
    _heights(tmp_path, 1)
    assert_one_line_error(invoke("run", _recipe(tmp_path, 1), *args), 2, fragment)


def test_missing_dask_says_the_install_command(tmp_path, invoke, monkeypatch):
    _heights(tmp_path, 1)
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    result = invoke("run", _recipe(tmp_path, 1), "--cluster", "local:1")
    assert_one_line_error(result, 2, "pip install 'bakekit[cluster]'")


def test_probe_names_the_worker_and_path(tmp_path, invoke, scheduler, monkeypatch):
    """Shared-filesystem mode checks up front that every worker sees every path."""
    from bakekit_cli import cluster

    _heights(tmp_path, 1)
    r = _recipe(tmp_path, 1)
    monkeypatch.setattr(cluster.ClusterPool, "probe", lambda self, inputs, folders: [
        f"worker tcp://10.0.0.9:1234: cannot read {inputs[0]}"])
    result = invoke("run", r, "--cluster", scheduler.scheduler_address)
    assert_one_line_error(result, 1, "tcp://10.0.0.9:1234", "h0.png", "--ship")


def test_real_probe_asks_every_worker(tmp_path, scheduler):
    """The probe runs on each worker of the cluster and names each one that cannot see a path."""
    from bakekit_cli.cluster import ClusterPool

    client = distributed.Client(scheduler.scheduler_address, set_as_default=False)
    pool = ClusterPool(client)
    (tmp_path / "h.png").write_bytes(b"x")
    assert pool.probe([str(tmp_path / "h.png")], [str(tmp_path)]) == []
    problems = pool.probe([str(tmp_path / "gone.png")], [])
    client.close()
    workers = sorted(p.split(":", 1)[0] + ":" + p.split(":")[1] + ":" + p.split(":")[2].split(":")[0] for p in problems)
    assert len(problems) == 2 and all(p.startswith("worker tcp://") and p.endswith("gone.png") for p in problems)
    assert len(set(workers)) == 2


@pytest.mark.parametrize("path", ["/tmp/elsewhere.png", "../up.png"])
def test_ship_refuses_paths_outside_the_recipe_folder(tmp_path, invoke, path):
    _heights(tmp_path, 1)
    (tmp_path / "r.toml").write_text(f'[[bake]]\ncommand = "normal"\ninput = "h0.png"\noutput = "{path}"\n')
    result = invoke("run", tmp_path / "r.toml", "--cluster", "local:1", "--ship")
    assert_one_line_error(result, 2, "--ship", path)


def test_something_that_is_not_a_scheduler_is_one_line_within_the_timeout(tmp_path, invoke):
    """An HTTP server where a scheduler should be: not a hang, not 'out of memory', not a traceback."""
    import http.server
    import threading

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    _heights(tmp_path, 1)
    t0 = time.monotonic()
    address = f"tcp://127.0.0.1:{server.server_address[1]}"
    result = invoke("run", _recipe(tmp_path, 1), "--cluster", address, "--cluster-timeout", "1")
    server.shutdown()
    assert_one_line_error(result, 1, address)
    assert time.monotonic() - t0 < 30


def test_probe_finds_a_folder_workers_cannot_write(tmp_path):
    from bakekit_cli.cluster import probe_paths

    (tmp_path / "h.png").write_bytes(b"x")
    assert probe_paths([str(tmp_path / "h.png")], [str(tmp_path)]) == []
    assert probe_paths([str(tmp_path / "gone.png")], [str(tmp_path / "nope")]) == [
        f"cannot read {tmp_path / 'gone.png'}", f"cannot write into {tmp_path / 'nope'}"]


def test_killed_worker_costs_a_retry_not_the_run(tmp_path, invoke, scheduler):
    """Kill one worker process while it bakes an entry: the entry is rescheduled, every output is
    complete and the same bytes as --jobs 1, and no temporary is left."""
    import threading

    n = 6
    y, x = np.mgrid[0:384, 0:384] / 384.0
    for i in range(n):
        write_image(tmp_path / f"h{i}.png", (0.5 + 0.4 * np.sin(9.0 * x + i) * np.cos(7.0 * y)).astype(np.float32),
                    depth="16")
    r = _recipe(tmp_path, n, extra='method = "spectral"\n')
    assert invoke("run", r, "--jobs", "1").exit_code == 0
    reference = _outputs(tmp_path, n)
    for p in (tmp_path / "out").iterdir():
        p.unlink()
    client = distributed.Client(scheduler.scheduler_address, set_as_default=False)
    pids = client.run(os.getpid)  # worker address -> pid
    killed = []

    def kill_one_while_it_bakes():
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not killed:
            for address, tasks in client.processing().items():
                if tasks and address in pids:
                    os.kill(pids[address], signal.SIGKILL)
                    killed.append(address)
                    break
            time.sleep(0.005)

    killer = threading.Thread(target=kill_one_while_it_bakes)
    killer.start()
    result = invoke("run", r, "--cluster", scheduler.scheduler_address, "--json")
    killer.join()
    client.close()
    assert killed, "no worker was seen baking"
    assert result.exit_code == 0, result.stderr
    assert _outputs(tmp_path, n) == reference
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]


class _FakeTask:
    def __init__(self, fn, items):
        self.fn, self.items, self.callbacks, self.cancelled = fn, items, [], False

    def add_done_callback(self, cb):
        self.callbacks.append(cb)

    def result(self):
        return self.fn(self.items)

    def cancel(self):
        self.cancelled = True

    def finish(self):
        for cb in self.callbacks:
            cb(self)


class _FakeClient:
    """Two one-thread workers; tasks run only when the test finishes them."""

    def __init__(self):
        self.tasks = []

    def nthreads(self):
        return {"tcp://a": 1, "tcp://b": 1}

    def submit(self, fn, items, pure=True):
        task = _FakeTask(fn, items)
        self.tasks.append(task)
        return task


def _quick_entry(command, argv, cwd):
    return 0, json.dumps({"argv": argv}), ""


def test_small_entries_go_out_in_batches_and_every_entry_once():
    from bakekit_cli.cluster import IN_FLIGHT_PER_THREAD, ClusterPool

    client = _FakeClient()
    pool = ClusterPool(client)
    results = [pool.submit(_quick_entry, "normal", [f"h{i}.png"], "/tmp") for i in range(60)]
    # nothing is known about the entries yet: one each, two per worker thread
    assert [len(t.items) for t in client.tasks] == [1] * (2 * IN_FLIGHT_PER_THREAD)
    finished = 0
    while finished < len(client.tasks):
        client.tasks[finished].finish()
        finished += 1
    sizes = [len(t.items) for t in client.tasks]
    assert max(sizes) > 1 and len(client.tasks) < 60  # a fast entry's Dask task carries several
    sent = [item["argv"][0] for t in client.tasks for item in t.items]
    assert sorted(sent) == sorted(f"h{i}.png" for i in range(60)) and len(sent) == 60
    assert [json.loads(r.result()[1])["argv"] for r in results] == [[f"h{i}.png"] for i in range(60)]
    assert all(pool.details[("normal", (f"h{i}.png",))]["run_seconds"] >= 0 for i in range(60))


def test_interrupt_cancels_what_was_sent_and_fails_what_waits():
    from concurrent.futures import CancelledError

    from bakekit_cli.cluster import ClusterPool

    client = _FakeClient()
    pool = ClusterPool(client)
    results = [pool.submit(_quick_entry, "normal", [f"h{i}.png"], "/tmp") for i in range(10)]
    pool.interrupt()
    assert all(t.cancelled for t in client.tasks)
    waiting = results[len(client.tasks):]
    assert waiting and all(isinstance(r.exception(), CancelledError) for r in waiting)
    client.tasks[0].finish()  # a task that still ends sends nothing more
    assert len(client.tasks) == 4


def _worker_state():
    import dask

    return {"imported": all(m in sys.modules for m in ("OpenImageIO", "bakekit_cli.run", "bakekit.io.images")),
            "profiler": dask.config.get("distributed.worker.profile.enabled"), "pid": os.getpid()}


def test_local_workers_start_with_the_bakes_imported_and_no_profiler():
    """local:N workers fork from a forkserver that imported bakekit and OpenImageIO once: their first entry
    imports nothing, and they run no statistical profiler (it sampled every bake for a dashboard)."""
    from bakekit_cli import cluster as cl

    client, cluster = cl.connect(cl.ClusterAddress(True, 1), 30)
    try:
        state = list(client.run(_worker_state).values())
    finally:
        client.close()
        cluster.close()
    assert len(state) == 1 and state[0]["imported"] and state[0]["profiler"] is False
    assert state[0]["pid"] != os.getpid()
