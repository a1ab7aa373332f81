"""How the console script starts a command: reading a large OBJ ahead (bakekit/io/readahead.py: it changes
when a file is read, never what is read) and BLAS kept to one thread.

The reader's result with a read-ahead must be the one without (bit for bit, or the same one-line error);
a file changed after the read-ahead began is read again; a command run through the console script gives
the same bytes as the library call, which never reads ahead.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bakekit.errors import MeshError
from bakekit.io import obj, readahead
from bakekit.io.meshes import read_mesh, write_mesh
from cli.bench.mesh import displaced_sphere, uv_sphere

ARRAYS = ("positions", "faces", "normals", "uvs", "colors", "face_parts")


@pytest.fixture
def small_files_too(monkeypatch):
    """Read ahead files of any size (the floor, 8 MB, would need large files in every test) and just
    written (the racy margin, 2 s, would need a wait in every test; its own test is below)."""
    monkeypatch.setattr(readahead, "MIN_BYTES", 0)
    monkeypatch.setattr(readahead, "RACY_MARGIN_NS", 0)
    yield
    readahead._pending.clear()


def _same(a, b):
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), name
    assert a.part_names == b.part_names and a.path == b.path


def _outcome(path: Path):
    try:
        return read_mesh(path)
    except MeshError as exc:
        return str(exc)


def test_read_ahead_gives_the_same_mesh(tmp_path, small_files_too):
    path = tmp_path / "high.obj"
    text = obj.mesh_bytes(displaced_sphere(40, 20)).decode()
    path.write_text(text.replace("\nf ", "\no part\nf ", 3))
    plain = read_mesh(path)
    readahead.start([str(path)])
    assert readahead._pending, "the file was not read ahead"
    readahead._pending[next(iter(readahead._pending))][0].join()
    assert readahead._pending[next(iter(readahead._pending))][1], "the read-ahead read nothing"
    ahead = read_mesh(path)
    assert not readahead._pending  # taken
    _same(ahead, plain)
    _same(read_mesh(path), plain)  # taken once; the next read reads the file itself


def test_a_file_changed_after_the_read_ahead_is_read_again(tmp_path, small_files_too):
    path = tmp_path / "high.obj"
    write_mesh(path, displaced_sphere(40, 20))
    readahead.start([str(path)])
    readahead._pending[next(iter(readahead._pending))][0].join()  # the read-ahead is complete
    time.sleep(0.01)
    changed = displaced_sphere(40, 20, a=0.07)
    write_mesh(path, changed)  # new bytes (a new inode or, in place, new times)
    assert readahead.take(path) is None
    readahead._pending.clear()
    readahead.start([str(path)])
    data = path.read_bytes()
    first = data.index(b"\nv ") + 3
    new_data = data[:first] + b"9" + data[first + 1:]  # the first position's x, one byte, same size
    with open(path, "r+b") as f:  # the same inode and size, rewritten in place after the read-ahead
        readahead._pending[next(iter(readahead._pending))][0].join()
        time.sleep(0.01)
        f.write(new_data)
    mesh = read_mesh(path)
    expected = obj.read_obj(path, data=new_data)
    assert mesh.positions.tobytes() == expected.positions.tobytes()
    assert mesh.positions.tobytes() != obj.read_obj(path, data=data).positions.tobytes()


def test_read_ahead_of_a_bad_file_keeps_its_error(tmp_path, small_files_too):
    path = tmp_path / "bad.obj"
    path.write_bytes(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n")
    plain = _outcome(path)
    assert isinstance(plain, str) and "line 4" in plain
    readahead.start([str(path)])
    assert _outcome(path) == plain


def test_only_leading_words_naming_large_obj_files_are_read_ahead(tmp_path):
    small, large, other = tmp_path / "low.obj", tmp_path / "high.obj", tmp_path / "high.ply"
    write_mesh(small, uv_sphere(8, 4))
    large.write_bytes(b"# padding\n" * (readahead.MIN_BYTES // 10 + 1))
    write_mesh(other, uv_sphere(8, 4))
    assert readahead.leading_words([str(large), str(small), "-o", "n.png", str(other)]) == [str(large), str(small)]
    try:
        readahead.start([str(small), str(other), str(tmp_path / "missing.obj"), str(tmp_path)])
        assert not readahead._pending
        readahead.start([str(large)])
        assert len(readahead._pending) == 1
        with pytest.raises(MeshError, match="no triangles"):  # the reader's own error, after the read-ahead
            read_mesh(large)
    finally:
        readahead._pending.clear()


def test_a_file_changed_just_before_is_not_read_ahead(tmp_path, monkeypatch):
    """The racy rule: a file whose last change is less than RACY_MARGIN_NS old is read by the reader itself
    (a same-tick rewrite after the read-ahead would be invisible to its stat check)."""
    monkeypatch.setattr(readahead, "MIN_BYTES", 0)
    path = tmp_path / "high.obj"
    write_mesh(path, displaced_sphere(20, 10))
    try:
        readahead.start([str(path)])
        thread, holder, _ = readahead._pending[next(iter(readahead._pending))]
        thread.join()
        assert holder == []  # just written: not trusted
        assert readahead.take(path) is None
        monkeypatch.setattr(readahead, "RACY_MARGIN_NS", 0)
        readahead.start([str(path)])
        assert readahead.take(path) is not None
    finally:
        readahead._pending.clear()


def test_a_read_ahead_of_a_file_replaced_since_is_dropped(tmp_path, small_files_too):
    path = tmp_path / "high.obj"
    write_mesh(path, displaced_sphere(20, 10))
    readahead.start([str(path)])
    replacement = tmp_path / "new.obj"
    write_mesh(replacement, displaced_sphere(20, 10, a=0.07))
    os.replace(replacement, path)  # another inode under the same name
    assert readahead.take(path) is None
    assert not readahead._pending  # the stale read-ahead is not kept


def test_console_script_reads_high_ahead_and_writes_the_library_bytes(tmp_path, monkeypatch):
    """``bakekit mesh HIGH LOW`` with HIGH above the floor: HIGH is read ahead and taken, and the map has the
    bytes ``bake_mesh`` (which never reads ahead) writes."""
    from bakekit.bakes.mesh import bake_mesh
    from cli import main as console

    high, low = tmp_path / "high.obj", tmp_path / "low.obj"
    write_mesh(high, displaced_sphere(260, 130))
    write_mesh(low, uv_sphere(16, 8))
    assert high.stat().st_size >= readahead.MIN_BYTES
    taken = []
    real_take = readahead.take

    def spy(path):
        found = real_take(path)
        taken.append((Path(path).name, found is not None and found[2] is not None))
        return found

    monkeypatch.setattr(obj, "take", spy)
    monkeypatch.setattr(readahead, "RACY_MARGIN_NS", 0)  # written just now
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["bakekit", "mesh", "high.obj", "low.obj", "-o", "cli.png", "--size", "64",
                                      "--front", "0.1", "--rear", "0.1", "-q"])
    with pytest.raises(SystemExit) as info:
        console.main()
    assert info.value.code in (0, None)
    assert ("high.obj", True) in taken and ("low.obj", False) in taken  # LOW is below the floor
    bake_mesh(high, low, tmp_path / "lib.png", size=(64, 64), front=0.1, rear=0.1)
    assert (tmp_path / "cli.png").read_bytes() == (tmp_path / "lib.png").read_bytes()


@pytest.mark.parametrize("preset", [None, "4"])
def test_console_script_keeps_blas_to_one_thread_unless_told(monkeypatch, preset):
    """The console script sets OPENBLAS_NUM_THREADS=1 before numpy loads (bakekit's own pool uses the cores),
    and keeps a value the user set."""
    from cli import main as console

    if preset is None:
        monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    else:
        monkeypatch.setenv("OPENBLAS_NUM_THREADS", preset)
    monkeypatch.setattr(sys, "argv", ["bakekit", "--version"])
    with pytest.raises(SystemExit):
        console.main()
    assert os.environ["OPENBLAS_NUM_THREADS"] == (preset or "1")


def test_read_file_adds_the_final_newline_and_notices_a_shorter_file(tmp_path):
    from bakekit import _objparse

    path = tmp_path / "a.obj"
    path.write_bytes(b"v 1 2 3")
    with open(path, "rb") as f:
        block, plain = _objparse.read_file(f.fileno(), 7)
        assert bytes(block) == b"v 1 2 3\n" and plain is True
        assert _objparse.read_file(f.fileno(), 8) is None  # the file is shorter than its size said
    path.write_bytes(b"")
    with open(path, "rb") as f:
        assert bytes(_objparse.read_file(f.fileno(), 0)[0]) == b"\n"
    big = tmp_path / "big.obj"
    data = bytes(range(256)) * (3 * (1 << 22) // 256 + 7)  # three 4 MiB parts and a little
    big.write_bytes(data)
    with open(big, "rb") as f:
        for threads in (1, 2, 3, 8):
            block, plain = _objparse.read_file(f.fileno(), len(data), threads)
            assert bytes(block) == data + b"\n" and plain is False  # it holds CR bytes
        assert _objparse.read_file(f.fileno(), len(data) + 1, 3) is None
    # the reading threads' own check agrees with plain_lines, a continuation cut between two parts included
    part = 1 << 22
    for name, body in (("clean", b"v 1 2 3\n" * (2 * part // 8 + 1)), ("cr", b"v 1 2 3\n" * (2 * part // 8) + b"v 1\r\n"),
                       ("cut", b"#" * (part - 1) + b"\\\n" + b"#" * (part - 2) + b"\n"),  # two parts: \\ | \n
                       ("end", b"v 1 2 3\n" * (2 * part // 8 + 1) + b"\\")):
        path = tmp_path / f"{name}.obj"
        path.write_bytes(body)
        with open(path, "rb") as f:
            for threads in (1, 2, 3):
                block, plain = _objparse.read_file(f.fileno(), len(body), threads)
                assert plain is _objparse.plain_lines(block), (name, threads)
                assert plain is (name == "clean"), (name, threads)
    for text, plain in ((b"v 1 2 3\n", True), (b"v 1 2 3\r\n", False), (b"v 1 \\\n2 3\n", False),
                        (b"# a \\ b\nv 1 2 3\n", True), (b"v 1 2 3\n\\", True)):
        assert _objparse.plain_lines(text) is plain, text
        assert (readahead.normalised_lines(text) == text) is plain or not text.endswith(b"\n"), text


@pytest.mark.parametrize("ending", [b"\r\n", b"\n"])
def test_read_ahead_of_crlf_and_continued_lines(tmp_path, small_files_too, ending):
    path = tmp_path / "high.obj"
    text = obj.mesh_bytes(displaced_sphere(30, 15)).replace(b"\nf ", b"\nf \\\n", 5)
    path.write_bytes(text.replace(b"\n", ending).rstrip(b"\n\r"))  # no final line end either
    plain = read_mesh(path)
    readahead.start([str(path)])
    assert readahead._pending
    _same(read_mesh(path), plain)
    assert not readahead._pending


PROBE_ASSEMBLER = """import sys
from bakekit.io import readahead
readahead.MIN_BYTES, readahead.RACY_MARGIN_NS = 0, 0
readahead.start([sys.argv[1]], **({{"assembler_module": "bakekit.io.obj"}} if sys.argv[2] == "named" else {{}}))
thread, holder, _ = next(iter(readahead._pending.values()))
thread.join({wait})
assembled = bool(holder) and holder[0][3] is not None
print(thread.is_alive(), assembled, "bakekit.io.obj" in sys.modules)
"""


def test_a_read_ahead_imports_the_assembly_it_was_named_rather_than_wait(tmp_path):
    """The console script names the assembly's module (bakekit.io.obj): a scan done before the main thread
    imports it imports it itself and assembles the mesh at once. Unnamed, the thread waits for the import
    (here one that never comes)."""
    path = tmp_path / "high.obj"
    write_mesh(path, displaced_sphere(40, 20))
    named = subprocess.run([sys.executable, "-c", PROBE_ASSEMBLER.format(wait=60), str(path), "named"],
                           capture_output=True, text=True, timeout=120)
    assert named.stdout.split() == ["False", "True", "True"], named.stderr
    unnamed = subprocess.run([sys.executable, "-c", PROBE_ASSEMBLER.format(wait=1), str(path), "unnamed"],
                             capture_output=True, text=True, timeout=120)
    assert unnamed.stdout.split() == ["True", "False", "False"], unnamed.stderr
