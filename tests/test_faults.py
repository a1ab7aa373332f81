"""Fault injection: every command and every output kind, interrupted by SIGINT, SIGTERM, SIGHUP and SIGKILL at
several points of the write, and on a full disk. Afterwards the previous outputs are byte for byte what they
were, no partial file carries a target's name, and the next run removes what a SIGKILL left.

Each faulty run is a child forked from one forkserver that imported bakekit once (a fresh ``bakekit``
process each time would cost a second of start-up), with SIGINT's default handler as a terminal gives it.
The points:

* ``write@N``: the N-th call of a writer (``write_image``, ``write_mesh``, ``write_bytes_atomic``), before it
  writes: after the earlier outputs were written, before the later ones (these work on any bakekit);
* ``staged@N``, ``written``, ``renamed``: the hooks of :mod:`bakekit.io.publish` (``BAKEKIT_FAULT``): a
  temporary just created, everything written but nothing published, inside the final step.
"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from bakekit.io.images import write_image

SIGNALS = {"int": (signal.SIGINT, 130), "term": (signal.SIGTERM, 143), "hup": (signal.SIGHUP, 129),
           "kill": (signal.SIGKILL, -9)}


# ---------------------------------------------------------------------------------------------------
# The child: bakekit forked from a zygote that imported it once, a fault at one point
# ---------------------------------------------------------------------------------------------------
ZYGOTE = r"""
import errno, importlib, json, os, signal, sys, time
import numpy, OpenImageIO
import bakekit_cli.main, bakekit_cli.run
from bakekit_cli.main import COMMANDS
commands = [c for c in COMMANDS if c != "bench"]
for m in bakekit_cli.run._library_modules(commands) + ["bakekit.io.images", "bakekit.io.meshes", "bakekit.io.publish"]:
    try:
        importlib.import_module(m)
    except Exception:
        pass
SIGNALS = {"int": signal.SIGINT, "term": signal.SIGTERM, "hup": signal.SIGHUP, "kill": signal.SIGKILL}

def fail_writers(nth, action):
    import bakekit.io.images as images, bakekit.io.meshes as meshes, bakekit.io.paths as paths
    calls = [0]
    def wrap(module, name):
        real = getattr(module, name)
        if getattr(real, "wrapped", False):
            return
        def writer(*args, **kwargs):
            calls[0] += 1
            if calls[0] == nth:
                if action == "fail":
                    raise OSError(errno.ENOSPC, "No space left on device")
                os.kill(os.getpid(), SIGNALS[action])
                time.sleep(0.05)  # the handler runs here
            return real(*args, **kwargs)
        writer.wrapped = True
        setattr(module, name, writer)
    real = {getattr(m, n): n for m, n in ((images, "write_image"), (meshes, "write_mesh"), (paths, "write_bytes_atomic"))}
    for module in [m for k, m in sys.modules.items() if k.startswith("bakekit") and m is not None]:
        for name, value in list(vars(module).items()):
            if name in ("write_image", "write_mesh", "write_bytes_atomic") and value in real:
                wrap(module, name)  # also where a module imported the writer by name

def child(req):
    os.chdir(req["cwd"])
    fd = os.open(req["err"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 2)
    os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # as a shell starts bakekit
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    os.environ.pop("BAKEKIT_FAULT", None)
    fault = req["fault"]
    if fault:
        point, _, action = fault.partition(":")
        if point.startswith("write@"):
            fail_writers(int(point[6:]), action)
        else:
            os.environ["BAKEKIT_FAULT"] = fault
    try:
        bakekit_cli.main.cli.main(args=req["argv"], prog_name="bakekit")
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    else:
        code = 0
    sys.stderr.flush()
    os._exit(code)

print("ready", flush=True)
for line in sys.stdin:
    req = json.loads(line)
    pid = os.fork()
    if pid == 0:
        try:
            child(req)
        finally:
            os._exit(99)
    _, status = os.waitpid(pid, 0)
    print(json.dumps({"code": os.waitstatus_to_exitcode(status)}), flush=True)
"""


@pytest.fixture(scope="module")
def spawn():
    """``spawn(argv, cwd, fault) -> (exit code, stderr)``: bakekit forked from a zygote that imported it."""
    zygote = subprocess.Popen([sys.executable, "-c", ZYGOTE], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert zygote.stdout.readline().strip() == "ready"

    def run(argv, cwd: Path, fault: str | None = None):
        err = cwd.parent / "stderr.txt"
        zygote.stdin.write(json.dumps({"argv": [str(a) for a in argv], "cwd": str(cwd), "fault": fault,
                                       "err": str(err)}) + "\n")
        zygote.stdin.flush()
        code = json.loads(zygote.stdout.readline())["code"]
        return code, err.read_text() if err.exists() else ""

    yield run
    zygote.stdin.close()
    zygote.wait(timeout=30)


# ---------------------------------------------------------------------------------------------------
# The cases: every command, every output kind
# ---------------------------------------------------------------------------------------------------
def make_height(path: Path, size=16):
    y, x = np.mgrid[0:size, 0:size] / size
    write_image(path, (0.5 + 0.3 * np.sin(6 * x) * np.cos(5 * y)).astype(np.float32), depth="16")


def make_normal_map(path: Path, size=16, k=6):
    y, x = np.mgrid[0:size, 0:size] / size
    n = np.stack([0.3 * np.sin(k * x), 0.2 * np.cos(5 * y), np.ones_like(x)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    write_image(path, (0.5 * n + 0.5).astype(np.float32))


def make_panorama(path: Path):
    y, x = np.mgrid[0:16, 0:32] / 32
    write_image(path, np.stack([x, 2 * y, 0.5 + 0 * x], -1).astype(np.float32), depth="float")


def make_mesh(path: Path, spawn):
    code, err = spawn(["lightvec", "teapot", "--tessellation", "2", "--light", "1,2,3", "-o", path.name], path.parent)
    assert code == 0, err


@dataclass
class Case:
    name: str
    argv: list
    outputs: list  # files, and folders ending in "/"
    make: object = None  # make(folder, spawn): the inputs
    extra_fault_points: list = field(default_factory=list)
    writes: int = 0  # writer calls of one bake, when not one per output (+ 5 more for a cube-face folder)


def _normal_inputs(d, spawn):
    make_height(d / "h.png")


def _compare_inputs(d, spawn):
    make_normal_map(d / "a.png")
    make_normal_map(d / "b.png", k=7)


def _mesh_inputs(d, spawn):
    make_mesh(d / "high.glb", spawn)
    make_mesh(d / "low.glb", spawn)


def _pano(d, spawn):
    make_panorama(d / "sky.exr")


def _recipe(d, spawn):
    make_height(d / "h.png")
    (d / "r.toml").write_text('[[bake]]\ncommand = "normal"\ninput = "h.png"\noutput = "a.png"\n\n'
                              '[[bake]]\ncommand = "normal"\ninput = "h.png"\noutput = "b.exr"\n')


CASES = [
    Case("normal-png+depfile", ["normal", "h.png", "-o", "n.png", "--depfile", "n.d"], ["n.png", "n.d"],
         _normal_inputs),
    Case("normal-exr", ["normal", "h.png", "-o", "n.exr"], ["n.exr"], _normal_inputs),
    Case("bump-two-images", ["bump", "--bump-map", "h.png", "--size", "16", "-o", "b.png", "--height-out", "bh.exr"],
         ["b.png", "bh.exr"], _normal_inputs),
    Case("bump-mesh", ["bump", "--surface", "sphere", "--bump", "0.01*sin(8*u)", "--size", "16", "-o", "b.png",
                       "--mesh", "b.ply", "--tessellation", "8x8"], ["b.png", "b.ply"]),
    Case("mesh-three-outputs", ["mesh", "high.glb", "low.glb", "-o", "m.png", "--size", "16", "--miss-mask",
                                "miss.png", "--low-out", "lowout.glb"], ["m.png", "miss.png", "lowout.glb"],
         _mesh_inputs),
    Case("lightvec-mesh+texture", ["lightvec", "teapot", "--tessellation", "2", "--light", "1,2,3", "-o", "lv.glb",
                                   "--texture", "lv.png", "--size", "16"], ["lv.glb", "lv.png"]),
    Case("preview", ["preview", "torus", "--size", "16", "--light", "1,2,3", "-o", "p.png"], ["p.png"]),
    Case("cubemap-faces-folder", ["cubemap", "sky.exr", "--from", "latlong", "--size", "8", "-o", "faces"],
         ["faces/"], _pano),
    Case("cubemap-cross", ["cubemap", "sky.exr", "--from", "latlong", "--to", "hcross", "--size", "8", "-o",
                           "cross.exr"], ["cross.exr"], _pano),
    Case("compare-heatmap", ["compare", "a.png", "b.png", "--heatmap", "heat.png"], ["heat.png"], _compare_inputs),
    Case("run-two-entries", ["run", "r.toml", "--jobs", "1"], ["a.png", "b.exr"], _recipe),
    Case("normal-mip-set", ["normal", "h.png", "-o", "m.png", "--mips"],
         ["m.png", "m.mip1.png", "m.mip2.png", "m.mip3.png", "m.mip4.png"], _normal_inputs),
    Case("ibl-folder", ["ibl", "sky.exr", "--from", "latlong", "-o", "ibl", "--size", "8", "--min-size", "4",
                        "--irradiance-size", "4", "--lut-size", "8"], ["ibl/"], _pano,
         writes=20),  # two specular levels and the irradiance (six faces each), the LUT, then ibl.json
]


def ids(cases):
    return [c.name for c in cases]


def previous_outputs(d: Path, case: Case, spawn) -> dict:
    """Bake once, then mark every output: its files are what must survive a failed bake."""
    code, err = spawn(case.argv, d)
    assert code == 0, err
    for out in case.outputs:
        p = d / out.rstrip("/")
        files = sorted(f for f in p.rglob("*") if f.is_file()) if out.endswith("/") else [p]
        assert files, out
        for f in files:
            f.write_bytes(b"previous " + f.name.encode())
    return snapshot(d)


def snapshot(d: Path) -> dict:
    return {str(p.relative_to(d)): (p.read_bytes() if p.is_file() else None) for p in sorted(d.rglob("*"))}


def temporaries(d: Path) -> list[str]:
    from bakekit.io.publish import is_temporary_name

    return [str(p.relative_to(d)) for p in d.rglob("*") if is_temporary_name(p.name)]


def check_untouched(d: Path, before: dict, allow_temporaries: bool = False):
    after = snapshot(d)
    if allow_temporaries:
        after = {k: v for k, v in after.items() if not any(part.startswith(".bk") for part in Path(k).parts)}
    assert set(after) == set(before), sorted(set(after) ^ set(before))
    for name, data in before.items():
        assert after[name] == data, f"{name} changed"


def check_fresh_and_complete(d: Path, case: Case):
    """The outputs exist, none of them a previous one (the whole new set), no temporary anywhere."""
    for out in case.outputs:
        p = d / out.rstrip("/")
        files = sorted(f for f in p.rglob("*") if f.is_file()) if out.endswith("/") else [p]
        for f in files:
            assert not f.read_bytes().startswith(b"previous "), f"{f.name} is a previous output"
    assert temporaries(d) == []


@pytest.fixture
def work(tmp_path):
    d = tmp_path / "work"
    d.mkdir()
    return d


def _points(case: Case) -> list[str]:
    writers = len(case.outputs) + (6 if case.outputs[0].endswith("/") else 0)
    points = ["write@1", "staged@1", "written"]
    if writers > 1:
        points.insert(1, "write@2")
    return points


# ---------------------------------------------------------------------------------------------------
# Signals at every point: nothing replaced, no partial output, nothing left (but a SIGKILL's temporaries,
# which the next run removes)
# ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", CASES, ids=ids(CASES))
def test_signals_at_every_point_leave_the_previous_outputs(work, spawn, case):
    if case.make:
        case.make(work, spawn)
    before = previous_outputs(work, case, spawn)
    for k, point in enumerate(_points(case)):
        # SIGINT, SIGTERM and SIGHUP take one path (a KeyboardInterrupt): each point gets one of them, in turn
        # across points and cases, and SIGKILL
        for sig in (("int", "term", "hup")[(k + len(case.name)) % 3], "kill"):
            code, err = spawn(case.argv, work, f"{point}:{sig}")
            what = f"{case.name} {point}:{sig}"
            if case.name.startswith("run") and point.startswith("write@2"):
                # the first entry had finished (its outputs complete); the second wrote nothing
                assert code == SIGNALS[sig][1], (what, code, err)
                check_entry_outputs_of_interrupted_run(work, before, sig)
                restore(work, before)
                continue
            assert code == SIGNALS[sig][1], (what, code, err)
            if sig == "kill":
                check_untouched(work, before, allow_temporaries=True)
            else:
                errors = [ln for ln in err.splitlines() if ": error: " in ln]  # warnings may come first
                assert len(errors) == 1 and ": error: interrupted" in errors[0], (what, err)
                assert err.strip().splitlines()[-1] == errors[0], (what, err)
                assert "Traceback" not in err
                check_untouched(work, before)
    # the next run removes every temporary the SIGKILLs left, and writes the whole new set
    code, err = spawn(case.argv, work)
    assert code == 0, err
    check_fresh_and_complete(work, case)


def check_entry_outputs_of_interrupted_run(work, before, sig):
    after = snapshot(work)
    assert after["b.exr"] == before["b.exr"]
    assert not after["a.png"].startswith(b"previous ")  # entry 1 finished: its output is the new one
    if sig != "kill":
        assert temporaries(work) == []


def restore(work, before):
    for name, data in before.items():
        if data is not None:
            (work / name).write_bytes(data)


# run's entries publish one by one (each entry's set is whole): the sets of one command only
SETS = [c for c in CASES if (len(c.outputs) > 1 or c.outputs[0].endswith("/")) and not c.name.startswith("run")]


@pytest.mark.parametrize("case", SETS, ids=ids(SETS))
def test_a_signal_inside_the_final_step_publishes_the_whole_set(work, spawn, case):
    """SIGINT/SIGTERM during the renames wait until they are done: the new set complete, exit 130/143."""
    if case.make:
        case.make(work, spawn)
    previous_outputs(work, case, spawn)
    for sig in ("int", "term"):
        code, err = spawn(case.argv, work, f"renamed:{sig}")
        assert code == SIGNALS[sig][1], err
        assert "outputs had been written, complete" in err, err
        check_fresh_and_complete(work, case)
        previous_outputs(work, case, spawn)


FILE_SETS = [c for c in SETS if not all(o.endswith("/") for o in c.outputs) and len(c.outputs) > 1]


@pytest.mark.parametrize("case", FILE_SETS, ids=ids(FILE_SETS))
def test_a_sigkill_inside_the_final_step_is_finished_by_the_next_bake(work, spawn, case):
    """SIGKILL after the first rename of a set leaves new and old outputs mixed; the next bake into the same
    folder (here another command's, writing another file) finds the dead process's journal and finishes the
    renames first: the whole new set, and no temporary left."""
    if case.make:
        case.make(work, spawn)
    previous_outputs(work, case, spawn)
    code, _ = spawn(case.argv, work, "renamed:kill")
    assert code == -9
    mixed = [out for out in case.outputs if not out.endswith("/")
             and (work / out).read_bytes().startswith(b"previous ")]
    assert mixed, "the kill came after the first rename: some outputs must still be the previous ones"
    assert any(p.endswith(".publish") for p in temporaries(work))
    code, err = spawn(["preview", "torus", "--size", "8", "--light", "1,2,3", "-o", "other.png"], work)
    assert code == 0, err
    check_fresh_and_complete(work, case)


@pytest.mark.parametrize("case", CASES, ids=ids(CASES))
def test_a_failed_write_after_the_first_output_leaves_everything(work, spawn, case):
    """The last output fails (a full disk, as the writer sees it): no earlier output was replaced."""
    if case.make:
        case.make(work, spawn)
    before = previous_outputs(work, case, spawn)
    n = case.writes or len(case.outputs) + (5 if case.outputs[0].endswith("/") else 0)  # six faces, then the manifest
    code, err = spawn(case.argv, work, f"write@{n}:fail")
    if case.name.startswith("run"):
        assert code == 1, err
        assert snapshot(work)["b.exr"] == before["b.exr"]
        return
    assert code == 1, err
    assert "No space left on device" in err, err
    check_untouched(work, before)


# ---------------------------------------------------------------------------------------------------
# A real full disk: a small tmpfs
# ---------------------------------------------------------------------------------------------------
@contextlib.contextmanager
def tmpfs(path: Path, size: str = "64k"):
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        pytest.skip("needs root to mount a tmpfs")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def fill(path: Path, leave: int = 0):
    with open(path / "filler", "wb", buffering=0) as fh:
        with contextlib.suppress(OSError):
            while True:
                fh.write(b"\0" * 4096)
    if leave:
        os.truncate(path / "filler", max(0, (path / "filler").stat().st_size - leave))


@pytest.mark.parametrize("leave", [0, 12288])
def test_full_disk_leaves_no_new_folder_and_no_partial_set(tmp_path, spawn, leave):
    src = tmp_path / "src"
    src.mkdir()
    make_panorama(src / "sky.exr")
    make_height(src / "h.png", 64)
    with tmpfs(tmp_path / "full") as full:
        (full / "b.png").write_bytes(b"previous b.png")
        fill(full, leave)
        code, err = spawn(["cubemap", src / "sky.exr", "--from", "latlong", "--size", "32", "-o", full / "faces"],
                          src)
        assert code == 1, err
        assert sorted(os.listdir(full)) == ["b.png", "filler"]  # no new (empty) folder
        code, err = spawn(["bump", "--bump-map", src / "h.png", "--size", "64", "-o", full / "b.png",
                           "--height-out", full / "bh.exr", "--depth", "16"], src)
        assert code == 1, err
        assert sorted(os.listdir(full)) == ["b.png", "filler"]
        assert (full / "b.png").read_bytes() == b"previous b.png"


# ---------------------------------------------------------------------------------------------------
# bakekit run: a signal to the parent alone; the parent killed
# ---------------------------------------------------------------------------------------------------
def _paused_run(work: Path, jobs: str):
    make_height(work / "h.png")
    (work / "r.toml").write_text('[[bake]]\ncommand = "normal"\ninput = "h.png"\noutput = "a.png"\n\n'
                                 '[[bake]]\ncommand = "normal"\ninput = "h.png"\noutput = "b.png"\n')
    for n in ("a.png", "b.png"):
        (work / n).write_bytes(b"previous " + n.encode())
    marker = work.parent / "paused"
    env = {**os.environ, "BAKEKIT_FAULT": "written:pause", "BAKEKIT_FAULT_MARKER": str(marker)}
    proc = subprocess.Popen([sys.executable, "-m", "bakekit_cli", "run", "r.toml", "--jobs", jobs], cwd=work, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    t0 = time.monotonic()
    while not marker.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < 60, "the entries never reached their publish step"
        time.sleep(0.02)
    return proc


def _descendants(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-e", "-o", "pid=,ppid="], capture_output=True, text=True).stdout.split()
    pairs = list(zip(map(int, out[::2]), map(int, out[1::2])))
    found, frontier = [], [pid]
    while frontier:
        p = frontier.pop()
        kids = [c for c, pp in pairs if pp == p]
        found += kids
        frontier += kids
    return found


@pytest.mark.parametrize("sig", ["term", "hup", "int"])
def test_run_signalled_alone_stops_its_workers(tmp_path, sig):
    work = tmp_path / "work"
    work.mkdir()
    proc = _paused_run(work, "2")
    try:
        time.sleep(0.2)
        os.kill(proc.pid, SIGNALS[sig][0])  # the parent only, not the process group
        _, err = proc.communicate(timeout=30)  # returns: the pipe is released by every process holding it
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == SIGNALS[sig][1], err
    assert "bakekit run: error: interrupted" in err, err
    for n in ("a.png", "b.png"):
        assert (work / n).read_bytes() == b"previous " + n.encode()
    assert temporaries(work) == []


def test_run_killed_its_workers_publish_nothing_and_end(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    proc = _paused_run(work, "2")
    workers = _descendants(proc.pid)
    assert workers
    proc.kill()
    proc.wait()
    t0 = time.monotonic()
    proc.stdout.read(), proc.stderr.read()  # EOF only once no worker or forkserver holds the pipes
    assert time.monotonic() - t0 < 10
    deadline = time.monotonic() + 10
    while [p for p in workers if _exists(p)] and time.monotonic() < deadline:
        time.sleep(0.05)
    alive = [p for p in workers if _exists(p)]
    assert not alive, [_cmdline(p) for p in alive]
    for n in ("a.png", "b.png"):
        assert (work / n).read_bytes() == b"previous " + n.encode()
    assert temporaries(work) == []


def _cmdline(pid: int) -> str:
    with contextlib.suppress(OSError):
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            return fh.read().replace(b"\0", b" ").decode()[:200]
    return str(pid)


def _exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with contextlib.suppress(OSError):
        with open(f"/proc/{pid}/stat") as fh:
            if fh.read().split(")")[-1].split()[0] == "Z":
                return False  # a zombie: ended, not yet reaped by whoever inherited it
    return True
