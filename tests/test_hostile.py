"""Hostile and broken input, for every command that exists: each failure is one line with the right exit
code, leaves no partial or new output and no temporary file, and leaves the inputs (and any previous
output) untouched. Paths with spaces and non-ASCII names work.

Commands are described once in :data:`CASES` (how to call each on one input file); a command whose
module has not landed yet is skipped, so its cases start running the day it lands.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
from conftest import assert_one_line_error

from bakekit.io.images import write_image


def available_commands() -> set[str]:
    from bakekit_cli.main import cli

    return set(cli.list_commands(None))


# ---------------------------------------------------------------------------------------------------
# Valid inputs, made small and fast
# ---------------------------------------------------------------------------------------------------
def make_height(path: Path, size=32):
    y, x = np.mgrid[0:size, 0:size] / size
    write_image(path, (0.5 + 0.3 * np.sin(6 * x) * np.cos(5 * y)).astype(np.float32), depth="16")


def make_normal_map(path: Path, size=32):
    y, x = np.mgrid[0:size, 0:size] / size
    n = np.stack([0.3 * np.sin(6 * x), 0.2 * np.cos(5 * y), np.ones_like(x)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    write_image(path, (0.5 * n + 0.5).astype(np.float32))


def make_panorama(path: Path):
    y, x = np.mgrid[0:32, 0:64] / 64
    write_image(path, np.stack([x, 2 * y, 0.5 + 0 * x], -1).astype(np.float32))


_MESH_CACHE: dict[str, bytes] = {}


def make_mesh(path: Path):
    """A small GLB with UVs, normals and tangents (the teapot, as 'bakekit lightvec' writes it)."""
    if "glb" not in _MESH_CACHE:
        from click.testing import CliRunner

        from bakekit_cli.main import cli

        tmp = path.parent / "made-mesh.glb"
        r = CliRunner().invoke(cli, ["lightvec", "teapot", "--tessellation", "2", "--light", "1,2,3", "-o", str(tmp)])
        assert r.exit_code == 0, r.output
        _MESH_CACHE["glb"] = tmp.read_bytes()
        tmp.unlink()
    path.write_bytes(_MESH_CACHE["glb"])


def make_recipe(path: Path):
    make_height(path.parent / "recipe-h.png")
    path.write_text('[[bake]]\ncommand = "normal"\ninput = "recipe-h.png"\noutput = "recipe-out.png"\n')


@dataclass
class Case:
    """How to run one command on one input file. ``argv(folder, input, output)``; ``image`` inputs get the
    image-header cases; ``extra`` makes the other files the command needs (a second image, a mesh)."""

    command: str
    input_name: str
    make: Callable[[Path], None]
    argv: Callable[[Path, Path, Path], list]
    output_name: str
    image: bool = True
    extra: Callable[[Path], None] | None = None
    onto_input: Callable[[Path, Path, Path], list] | None = None  # argv writing onto the input, if -o cannot


def _compare_extra(folder: Path):
    make_normal_map(folder / "reference.png")


CASES = [
    Case("normal", "height.png", make_height, lambda d, i, o: [i, "-o", o], "normal.png"),
    Case("bump", "bump.png", make_height, lambda d, i, o: ["--bump-map", i, "--size", "16", "-o", o], "bumped.png"),
    Case("compare", "candidate.png", make_normal_map,
         lambda d, i, o: [d / "reference.png", i, "--heatmap", o], "heat.png", extra=_compare_extra),
    Case("cubemap", "pano.png", make_panorama, lambda d, i, o: [i, "--from", "latlong", "--to", "hcross", "-o", o],
         "cross.png"),
    Case("preview", "normalmap.png", make_normal_map,
         lambda d, i, o: ["teapot", "--tessellation", "2", "--normal-map", i, "--light", "1,2,3", "--size", "16", "-o", o],
         "preview.png"),
    Case("lightvec", "mesh.glb", make_mesh, lambda d, i, o: [i, "--light", "0,0,2", "-o", o], "lv.ply", image=False),
    Case("mesh", "high.glb", make_mesh, lambda d, i, o: [i, d / "low.glb", "-o", o, "--size", "16"], "baked.png",
         image=False, extra=lambda d: make_mesh(d / "low.glb"),
         onto_input=lambda d, i, o: [i, d / "low.glb", "-o", o, "--size", "16", "--low-out", i]),
]
IMAGE_CASES = [c for c in CASES if c.image]


def ids(cases):
    return [c.command for c in cases]


def need(case: Case):
    if case.command not in available_commands():
        pytest.skip(f"bakekit {case.command} has not landed yet")


@pytest.fixture
def folder(tmp_path):
    d = tmp_path / "work"
    d.mkdir()
    return d


def prepare(case: Case, folder: Path, broken: Callable[[Path], None] | None = None):
    """Write the inputs (the case's input made, then broken), return ``(input, output, snapshot)``."""
    if case.extra:
        case.extra(folder)
    inp = folder / case.input_name
    case.make(inp)
    if broken is not None:
        broken(inp)
    return inp, folder / case.output_name, snapshot(folder)


def snapshot(folder: Path) -> dict:
    return {p: (p.read_bytes() if p.is_file() else None) for p in sorted(folder.rglob("*"))}


def leftovers(folder: Path) -> list[str]:
    return [p.name for p in folder.rglob(".*")]


def assert_clean_failure(result, code, folder, before, *fragments):
    """One-line error, exit ``code``; nothing new or changed in ``folder``, no temporary files."""
    assert_one_line_error(result, code, *fragments)
    assert not leftovers(folder), leftovers(folder)
    after = snapshot(folder)
    assert set(after) == set(before), sorted(set(after) ^ set(before))
    for p, data in before.items():
        assert after[p] == data, p


# ---------------------------------------------------------------------------------------------------
# Broken inputs
# ---------------------------------------------------------------------------------------------------
def zero_bytes(p: Path):
    p.write_bytes(b"")


def truncated(p: Path):
    data = p.read_bytes()
    p.write_bytes(data[: max(40, len(data) // 3)])


def not_what_it_says(p: Path):
    if p.suffix == ".png":
        p.write_text("<!doctype html><title>not a PNG</title>\n" * 20)
    else:  # a mesh name holding a PNG
        write_image(p.with_suffix(".tmp.png"), np.zeros((4, 4, 3), np.float32))
        p.write_bytes(p.with_suffix(".tmp.png").read_bytes())
        p.with_suffix(".tmp.png").unlink()


def a_directory(p: Path):
    p.unlink()
    p.mkdir()


BROKEN = {"zero-byte": zero_bytes, "truncated": truncated, "wrong-content": not_what_it_says, "directory": a_directory}


@pytest.mark.parametrize("how", list(BROKEN))
@pytest.mark.parametrize("case", CASES, ids=ids(CASES))
def test_broken_input(folder, invoke, case, how):
    need(case)
    inp, out, before = prepare(case, folder, BROKEN[how])
    result = invoke(case.command, *case.argv(folder, inp, out))
    # a directory named as an input file: 1 from bakekit's own check, 2 where click's Path type refuses it
    code = result.exit_code if how == "directory" and result.exit_code in (1, 2) else 1
    assert_clean_failure(result, code, folder, before, case.input_name)


def png_with_size(path: Path, width: int, height: int):
    """A valid tiny PNG whose IHDR then claims ``width x height`` (CRC recomputed, so it parses)."""
    write_image(path, np.full((2, 2, 3), 0.5, np.float32))
    data = bytearray(path.read_bytes())
    assert data[12:16] == b"IHDR"
    data[16:24] = struct.pack(">II", width, height)
    data[29:33] = struct.pack(">I", zlib.crc32(bytes(data[12:29])) & 0xFFFFFFFF)
    path.write_bytes(bytes(data))


# A PNG header is read before OpenImageIO opens the file (whose own plausibility check would refuse it
# with a message naming neither the file's size nor --max-pixels).
@pytest.mark.parametrize("case", IMAGE_CASES, ids=ids(IMAGE_CASES))
def test_huge_header_refused_against_max_pixels(folder, invoke, case):
    need(case)
    inp, out, before = prepare(case, folder, lambda p: png_with_size(p, 100000, 100000))
    # 1e10 pixels: allocating them would need 30 GB; the message proves the header check refused it
    result = invoke(case.command, *case.argv(folder, inp, out))
    assert_clean_failure(result, 1, folder, before, case.input_name, "100000x100000", "--max-pixels")


@pytest.mark.parametrize("case", IMAGE_CASES, ids=ids(IMAGE_CASES))
def test_huge_header_refused_before_allocating(folder, invoke, case):
    """Whatever refuses it, a 1e10-pixel header is a one-line error naming the file, at once."""
    need(case)
    inp, out, before = prepare(case, folder, lambda p: png_with_size(p, 100000, 100000))
    t0 = time.perf_counter()
    result = invoke(case.command, *case.argv(folder, inp, out))
    assert time.perf_counter() - t0 < 10
    assert_clean_failure(result, 1, folder, before, case.input_name)


@pytest.mark.parametrize("case", IMAGE_CASES, ids=ids(IMAGE_CASES))
def test_max_pixels_option(folder, invoke, case):
    need(case)
    inp, out, before = prepare(case, folder)
    # 500: below every input here (32x32 and more), above every output size a command checks (16x16)
    result = invoke(case.command, *case.argv(folder, inp, out), "--max-pixels", "500")
    assert_clean_failure(result, 1, folder, before, "--max-pixels")


# ---------------------------------------------------------------------------------------------------
# Outputs that cannot be written
# ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", CASES, ids=ids(CASES))
def test_output_folder_missing(folder, invoke, case):
    need(case)
    inp, _, before = prepare(case, folder)
    out = folder / "no such folder" / case.output_name
    result = invoke(case.command, *case.argv(folder, inp, out))
    assert_clean_failure(result, 1, folder, before, "does not exist")


@pytest.mark.parametrize("case", CASES, ids=ids(CASES))
def test_output_is_the_input(folder, invoke, case):
    need(case)
    inp, out, before = prepare(case, folder)
    argv = case.onto_input(folder, inp, out) if case.onto_input else case.argv(folder, inp, inp)
    result = invoke(case.command, *argv)
    assert_clean_failure(result, 2, folder, before, "overwrite")


@pytest.mark.parametrize("case", CASES, ids=ids(CASES))
def test_output_is_a_directory(folder, invoke, case):
    need(case)
    inp, out, _ = prepare(case, folder)
    out.mkdir()
    before = snapshot(folder)
    result = invoke(case.command, *case.argv(folder, inp, out))
    assert result.exit_code in (1, 2)
    assert_clean_failure(result, result.exit_code, folder, before, case.output_name)


@contextlib.contextmanager
def tmpfs(path: Path, size: str = "256k", readonly: bool = False):
    """A small tmpfs at ``path`` (root only); skips the test where mounting is not allowed."""
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("needs root to mount a tmpfs")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        if readonly:
            subprocess.run(["mount", "-o", "remount,ro", str(path)], check=True, capture_output=True)
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


@pytest.mark.parametrize("case", CASES, ids=ids(CASES))
def test_read_only_output_folder(folder, invoke, case, tmp_path):
    need(case)
    inp, _, before = prepare(case, folder)
    with tmpfs(tmp_path / "ro", readonly=True) as ro:
        result = invoke(case.command, *case.argv(folder, inp, ro / case.output_name))
        assert_clean_failure(result, 1, folder, before, "not writable")
        assert os.listdir(ro) == []


def fill(path: Path):
    """Fill the file system holding ``path`` to the last byte."""
    with open(path / ".filler", "wb", buffering=0) as fh:
        with contextlib.suppress(OSError):
            while True:
                fh.write(b"\0" * 4096)


# OpenImageIO's PNG writer (and its EXR writer for small images, flushed only at close) reports success
# on a full disk; bakekit.io.images.write_image checks the file it got: not empty (test_disk_full_tmpfs)
# and, for PNG, ending in IEND (test_disk_nearly_full_truncates: a few kB free, the rest lost).


@pytest.mark.parametrize("case", CASES, ids=ids(CASES))
def test_disk_full_tmpfs(folder, invoke, case, tmp_path):
    need(case)
    inp, _, before = prepare(case, folder)
    with tmpfs(tmp_path / "full", size="64k") as full:
        previous = full / case.output_name
        previous.write_bytes(b"previous output")
        fill(full)
        (full / ".filler").rename(full / "filler")  # not a temporary file of the bake's
        result = invoke(case.command, *case.argv(folder, inp, previous))
        assert_one_line_error(result, 1)
        assert previous.read_bytes() == b"previous output"
        assert sorted(os.listdir(full)) == sorted(["filler", case.output_name])
    after = snapshot(folder)
    assert after == before


@pytest.mark.skipif("normal" not in available_commands(), reason="bakekit normal has not landed")
@pytest.mark.parametrize("ext", ["png", "exr"])
def test_disk_nearly_full_truncates(folder, invoke, tmp_path, ext):
    write_image(folder / "h.png", np.random.default_rng(3).random((128, 128)).astype(np.float32), depth="16")
    out = f"n.{ext}"
    with tmpfs(tmp_path / "full", size="64k") as full:
        (full / out).write_bytes(b"previous output")
        fill(full)
        os.truncate(full / ".filler", (full / ".filler").stat().st_size - 8192)  # 8 kB left: a partial write
        (full / ".filler").rename(full / "filler")
        extra = ["--depth", "float", "--compression", "none"] if ext == "exr" else []
        result = invoke("normal", folder / "h.png", "-o", full / out, *extra)
        assert_one_line_error(result, 1, out)
        assert (full / out).read_bytes() == b"previous output"
        assert sorted(os.listdir(full)) == ["filler", out]


@pytest.mark.skipif("normal" not in available_commands(), reason="bakekit normal has not landed")
@pytest.mark.parametrize("size", [32, 256])
def test_disk_full_exr(folder, invoke, tmp_path, size):
    if size == 32:
        make_height(folder / "h.png", size)
    else:  # rough heights: the EXR's pixels overflow OpenEXR's buffer before close
        write_image(folder / "h.png", np.random.default_rng(2).random((size, size)).astype(np.float32), depth="16")
    with tmpfs(tmp_path / "full", size="64k") as full:
        (full / "n.exr").write_bytes(b"previous output")
        fill(full)
        (full / ".filler").rename(full / "filler")
        result = invoke("normal", folder / "h.png", "-o", full / "n.exr")
        assert_one_line_error(result, 1, "n.exr", "write")
        assert (full / "n.exr").read_bytes() == b"previous output"
        assert sorted(os.listdir(full)) == ["filler", "n.exr"]


class _FullDiskOutput:
    """An OpenImageIO writer that fails as a full disk does: open works, writing pixels does not."""

    def __init__(self, real):
        self.real = real

    def open(self, *args):
        return self.real.open(*args)

    def write_image(self, *args):
        return False

    def geterror(self, *args):
        return "No space left on device"

    def close(self):
        self.real.close()
        return True

    def __getattr__(self, name):
        return getattr(self.real, name)


@pytest.mark.parametrize("case", IMAGE_CASES, ids=ids(IMAGE_CASES))
def test_injected_write_failure(folder, invoke, case, monkeypatch):
    need(case)
    import OpenImageIO as oiio

    inp, out, _ = prepare(case, folder)
    out.write_bytes(b"previous output")
    before = snapshot(folder)
    real_create = oiio.ImageOutput.create
    monkeypatch.setattr(oiio.ImageOutput, "create",
                        staticmethod(lambda *a: (lambda w: w and _FullDiskOutput(w))(real_create(*a))))
    import errno

    import bakekit.io.png as png

    def full_disk_png(fh, *args, **kwargs):  # bakekit's own PNG encoder, failing as a full disk does
        fh.write(b"\x89PNG partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(png, "write_png", full_disk_png)
    result = invoke(case.command, *case.argv(folder, inp, out))
    assert_clean_failure(result, 1, folder, before, "No space left on device")


# ---------------------------------------------------------------------------------------------------
# Names
# ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", CASES, ids=ids(CASES))
def test_spaces_and_non_ascii_paths(tmp_path, invoke, case):
    need(case)
    d = tmp_path / "dossier à espaces ü"
    d.mkdir()
    renamed = Case(case.command, "entrée " + case.input_name, case.make, case.argv, "sortie ß " + case.output_name,
                   case.image, case.extra)
    inp, out, _ = prepare(renamed, d)
    result = invoke(case.command, *case.argv(d, inp, out))
    assert result.exit_code == 0, result.stderr
    assert out.exists() and not leftovers(d)


# ---------------------------------------------------------------------------------------------------
# bakekit run: its input is the recipe
# ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("how,code,fragment", [
    ("zero-byte", 2, "no [[bake]] entries"),
    ("truncated", 2, "not valid TOML"),
    ("wrong-content", 2, "not"),
    ("directory", 1, "is a directory"),
])
def test_run_broken_recipe(folder, invoke, how, code, fragment):
    recipe = folder / "recipe.toml"
    make_recipe(recipe)
    if how == "truncated":
        recipe.write_text('[[bake]]\ncommand = "normal"\ninput = "recipe-h.pn')
    elif how == "wrong-content":
        write_image(folder / "x.png", np.zeros((2, 2, 3), np.float32))
        recipe.write_bytes((folder / "x.png").read_bytes())
    else:
        BROKEN[how](recipe)
    before = snapshot(folder)
    assert_clean_failure(invoke("run", recipe), code, folder, before, "recipe.toml", fragment)


def test_run_entry_with_broken_input(folder, invoke):
    recipe = folder / "recipe.toml"
    make_recipe(recipe)
    truncated(folder / "recipe-h.png")
    before = snapshot(folder)
    assert_clean_failure(invoke("run", recipe, "--jobs", "1"), 1, folder, before, 'entry 1', "recipe-h.png")


# ---------------------------------------------------------------------------------------------------
# SIGINT in the middle of a bake: exit 130, one line, no partial output, the previous output untouched
# ---------------------------------------------------------------------------------------------------
def interrupt_when(args, cwd, ready: Callable[[], bool], timeout=60.0, delay=0.05):
    """Run ``python -m bakekit_cli ARGS``; send SIGINT ``delay`` s after ``ready()``; return (code, stderr, waited).

    ``ready`` sees the temporary output appear; the PNG write that follows takes about a second here
    (2048² noise, 16 bits, zlib level 9), so a short delay lands the signal well inside it."""
    proc = subprocess.Popen([sys.executable, "-m", "bakekit_cli", *map(str, args)], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    try:
        while not ready():
            if proc.poll() is not None:
                out, err = proc.communicate()
                pytest.fail(f"finished before it could be interrupted (exit {proc.returncode}): {err}")
            if time.monotonic() - t0 > timeout:
                pytest.fail("never got to the middle of the bake")
            time.sleep(0.005)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, err, time.monotonic() - t0


def interrupt_mid_write(args, folder: Path, out: Path, ready: Callable[[], bool], attempts: int = 3):
    """:func:`interrupt_when`, again (up to ``attempts`` times) when the signal came too late to test anything.

    On a loaded machine the test's own process may see the temporary late, and the SIGINT then lands
    after the bake's outputs were published (exit 0, death by the signal during interpreter exit, or 130
    "its outputs had been written"). Those runs did not exercise an interrupted write; they are repeated,
    and a test that never manages to interrupt the write fails. ``out`` is reset to b"previous output".
    """
    for _ in range(attempts):
        out.write_bytes(b"previous output")
        code, err, waited = interrupt_when(args, folder, ready)
        late = code in (0, -signal.SIGINT) or "outputs had been written" in err
        if not late:
            return code, err, waited
        assert out.read_bytes() != b"previous output", "a late signal must leave the new, complete output"
    pytest.fail(f"the bake finished before the SIGINT in {attempts} attempts: {err}")


def big_height(path: Path, size=2048):
    rng = np.random.default_rng(7)
    write_image(path, rng.random((size, size)).astype(np.float32), depth="16")


def temp_of(folder: Path, name: str):
    """True once the bake's temporary for ``name`` (``.bkPID-XXXXXX.EXT``, bakekit.io.publish) appears."""
    from bakekit.io.publish import is_temporary_name

    ext = Path(name).suffix
    return lambda: any(is_temporary_name(p.name) and p.name.endswith(ext) for p in folder.iterdir())


def check_interrupted(code, err, folder, before_out: Path):
    assert code == 130, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "interrupted" in lines[0] and ": error: " in lines[0], err
    assert "Traceback" not in err
    assert before_out.read_bytes() == b"previous output"
    assert not leftovers(folder), leftovers(folder)


@pytest.mark.skipif("normal" not in available_commands(), reason="bakekit normal has not landed")
def test_sigint_normal(folder):
    big_height(folder / "h.png")
    out = folder / "n.png"
    data = (folder / "h.png").read_bytes()
    code, err, _ = interrupt_mid_write(["normal", "h.png", "-o", "n.png", "--depth", "16", "--compression", "9"],
                                       folder, out, temp_of(folder, "n.png"))
    check_interrupted(code, err, folder, out)
    assert (folder / "h.png").read_bytes() == data


@pytest.mark.skipif("normal" not in available_commands(), reason="bakekit normal has not landed")
@pytest.mark.parametrize("jobs", ["1", "2"])
def test_sigint_run(folder, jobs):
    big_height(folder / "h.png")
    make_height(folder / "small.png")
    (folder / "r.toml").write_text(
        '[[bake]]\ncommand = "normal"\ninput = "small.png"\noutput = "s.png"\n\n'
        '[[bake]]\ncommand = "normal"\ninput = "h.png"\noutput = "n.png"\ndepth = 16\ncompression = 9\n')
    out = folder / "n.png"
    code, err, _ = interrupt_mid_write(["run", "r.toml", "--jobs", jobs], folder, out, temp_of(folder, "n.png"))
    check_interrupted(code, err, folder, out)
    assert "bakekit run: error: interrupted" in err


PAUSE_BEFORE_WRITE = """
import pathlib, sys, time
import bakekit.io.images as images
import bakekit.io.meshes as meshes
marker = pathlib.Path(sys.argv.pop(1))
def pausing(real):
    def paused(*args, **kwargs):
        marker.write_text("writing")
        time.sleep(60)  # the SIGINT arrives here: the bake is computed, nothing is written yet
        return real(*args, **kwargs)
    return paused
images.write_image = pausing(images.write_image)
meshes.write_mesh = pausing(meshes.write_mesh)
sys.argv[0] = "bakekit"
from bakekit_cli.main import main
main()
"""


HUNG_EXIT = """
import os, signal, sys, threading, time
import bakekit.io.images as images
import bakekit_cli.main as cli_main
cli_main.EXIT_GRACE_S = float(sys.argv.pop(1))
never = threading.Event()
threading.Thread(target=never.wait, name="stuck").start()  # not a daemon: a normal exit waits for it for ever
def interrupted(*args, **kwargs):
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(30)
images.write_image = interrupted
sys.argv[0] = "bakekit"
cli_main.main()
"""


def test_interrupted_process_ends_even_if_its_shutdown_hangs(folder):
    """After a SIGINT is handled (temporaries gone, the error line printed) the process ends within the grace
    period even when the interpreter's exit would wait for ever (here a thread that never ends; in the wild,
    a lock a KeyboardInterrupt left held in a thread pool)."""
    make_height(folder / "h.png")
    out = folder / "n.png"
    out.write_bytes(b"previous output")
    proc = subprocess.Popen([sys.executable, "-c", HUNG_EXIT, "0.5", "normal", "h.png", "-o", "n.png"], cwd=folder,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    check_interrupted(proc.returncode, err, folder, out)


@pytest.mark.parametrize("case", CASES, ids=ids(CASES))
def test_sigint_between_compute_and_write(folder, case):
    """Every command: SIGINT after the bake is computed (write_image / write_mesh paused) gives 130."""
    need(case)
    inp, out, _ = prepare(case, folder)
    out.write_bytes(b"previous output")
    before = snapshot(folder)
    marker = folder.parent / "marker"
    proc = subprocess.Popen([sys.executable, "-c", PAUSE_BEFORE_WRITE, str(marker), case.command,
                             *map(str, case.argv(folder, inp, out))], cwd=folder,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        while not marker.exists():
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() - t0 < 30, "never reached write_image"
            time.sleep(0.01)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    check_interrupted(proc.returncode, err, folder, out)
    assert snapshot(folder) == before


PAUSE_IN_PNG_WRITE = """
import pathlib, sys, time
import OpenImageIO as oiio
marker = pathlib.Path(sys.argv.pop(1))
real_create = oiio.ImageOutput.create
class Slow:
    def __init__(self, real):
        self.real = real
    def open(self, *a):
        return self.real.open(*a)
    def write_image(self, *a):  # the file is open, no pixel written yet: the SIGINT lands here
        marker.write_text("x")
        time.sleep(60)
        return self.real.write_image(*a)
    def close(self):
        return self.real.close()
    def geterror(self, *a):
        return self.real.geterror(*a)
oiio.ImageOutput.create = staticmethod(lambda *a: (lambda w: w and Slow(w))(real_create(*a)))
sys.argv[0] = "bakekit"
from bakekit_cli.main import main
main()
"""
# A file abandoned after ImageOutput.open() must not let the C library print its own complaints (libpng:
# "No IDATs written into file"). PNG outputs now go through bakekit's own encoder (covered by
# test_sigint_normal); OpenImageIO still writes TIFF and EXR, so the quiet close is exercised on TIFF.


@pytest.mark.skipif("normal" not in available_commands(), reason="bakekit normal has not landed")
def test_sigint_inside_an_openimageio_write_is_one_line(folder):
    make_height(folder / "h.png")
    out = folder / "n.tif"
    out.write_bytes(b"previous output")
    marker = folder.parent / "marker"
    proc = subprocess.Popen([sys.executable, "-c", PAUSE_IN_PNG_WRITE, str(marker), "normal", "h.png", "-o", "n.tif"],
                            cwd=folder, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        while not marker.exists():
            assert proc.poll() is None and time.monotonic() - t0 < 30
            time.sleep(0.01)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    check_interrupted(proc.returncode, err, folder, out)


@pytest.mark.parametrize("args", [
    ["mesh", "{d}/h.ply", "{d}/l.ply", "-o", "{d}/m.png", "--size", "65536"],
    ["cubemap", "{d}/sky.exr", "-o", "{d}/faces", "--size", "20000"],
    ["preview", "torus", "-o", "{d}/p.png", "--size", "65536"],
    ["lightvec", "teapot", "--light", "1,2,3", "-o", "{d}/l.glb", "--texture", "{d}/l.png", "--size", "65536"],
    ["bump", "--surface", "plane", "--bump", "0", "-o", "{d}/b.png", "--size", "65536"],
])
def test_absurd_output_sizes_are_refused_against_max_pixels(tmp_path, invoke, args):
    """An output size that would need gigabytes is a usage error naming --max-pixels, at once."""
    args = [a.replace("{d}", str(tmp_path)) for a in args]
    t0 = time.perf_counter()
    result = invoke(*args)
    assert time.perf_counter() - t0 < 10
    assert_one_line_error(result, 2, "--max-pixels")
    assert list(tmp_path.iterdir()) == []


def test_outputs_never_land_on_the_files_of_an_input_cube_folder(tmp_path, invoke):
    from bakekit.io.images import write_image

    pano = np.random.default_rng(5).random((32, 64, 3)).astype(np.float32)
    write_image(tmp_path / "sky.exr", pano, depth="float")
    faces = tmp_path / "F"
    assert invoke("cubemap", tmp_path / "sky.exr", "-o", faces, "--size", "8", "--from", "latlong").exit_code == 0
    before = snapshot(faces)
    assert_one_line_error(invoke("cubemap", faces, "-o", faces, "--format", "png"), 2, "holds the input", "posx.exr")
    assert_one_line_error(invoke("preview", "torus", "--size", "16", "-o", faces / "posx.exr", "--envmap", faces),
                          2, "posx.exr")
    assert snapshot(faces) == before
    dep = tmp_path / "m.d"
    assert invoke("preview", "torus", "--size", "16", "-o", tmp_path / "m.png", "--envmap", faces,
                  "--depfile", dep).exit_code == 0
    assert "posx.exr" in dep.read_text() and "cubemap.json" in dep.read_text()  # the files read, not the folder
