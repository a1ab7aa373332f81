"""bakekit.io.publish: a bake's outputs staged as temporaries and published as one set."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bakekit.errors import BakeError, OptionError
from bakekit.io.images import write_image
from bakekit.io.paths import atomic_path, write_bytes_atomic
from bakekit.io.publish import (OutputSet, check_output_folder, current, is_temporary_name, process_alive,
                                remove_stale_temporaries)


def names(folder: Path) -> list[str]:
    return sorted(os.listdir(folder))


def test_files_publish_together_and_not_before(tmp_path):
    (tmp_path / "a.png").write_bytes(b"old a")
    with OutputSet() as outputs:
        write_bytes_atomic(tmp_path / "a.png", b"new a")
        assert (tmp_path / "a.png").read_bytes() == b"old a"  # staged, not yet published
        write_bytes_atomic(tmp_path / "b.exr", b"new b")
        assert not (tmp_path / "b.exr").exists()
        assert len([n for n in names(tmp_path) if is_temporary_name(n)]) == 2
        assert current() is outputs
    assert (tmp_path / "a.png").read_bytes() == b"new a"
    assert (tmp_path / "b.exr").read_bytes() == b"new b"
    assert names(tmp_path) == ["a.png", "b.exr"]
    assert current() is None


def test_a_failure_anywhere_discards_the_whole_set(tmp_path):
    (tmp_path / "a.png").write_bytes(b"old a")
    with pytest.raises(RuntimeError):
        with OutputSet():
            write_bytes_atomic(tmp_path / "a.png", b"new a")
            write_bytes_atomic(tmp_path / "b.png", b"new b")
            raise RuntimeError("the second output's check failed")
    assert names(tmp_path) == ["a.png"]
    assert (tmp_path / "a.png").read_bytes() == b"old a"


@pytest.mark.parametrize("via", ["exit", "publish"])
def test_a_signal_before_the_first_rename_leaves_no_temporary(tmp_path, monkeypatch, via):
    """SIGINT/SIGTERM between the checks of the final step and its renames (signals are not yet held
    there): nothing replaced and nothing left, whether the set publishes on leaving its block or is
    published by hand (a library caller, or a run worker's entry)."""
    import bakekit.io.publish as publish

    def interrupted_at(point):
        if point == "written":
            raise KeyboardInterrupt

    monkeypatch.setattr(publish, "_fault", interrupted_at)
    (tmp_path / "a.png").write_bytes(b"old a")
    outputs = OutputSet()
    with pytest.raises(KeyboardInterrupt):
        if via == "exit":
            with outputs:
                write_bytes_atomic(tmp_path / "a.png", b"new a")
                write_bytes_atomic(tmp_path / "b.png", b"new b")
        else:
            for name in ("a.png", "b.png"):
                outputs.file(tmp_path / name).write_bytes(b"new")
            outputs.publish()
    assert names(tmp_path) == ["a.png"]
    assert (tmp_path / "a.png").read_bytes() == b"old a"
    assert current() is None


def test_a_zombie_is_not_alive():
    """A process that ended but is not yet reaped (a SIGKILLed ``bakekit run`` whose shell has not waited
    for it) still answers ``kill(pid, 0)``: its workers must not take it for a live run, and its temporaries
    are stale."""
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    try:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            with open(f"/proc/{pid}/stat", "rb") as fh:
                if fh.read().rpartition(b")")[2].split()[0] == b"Z":
                    break
            time.sleep(0.005)
        os.kill(pid, 0)  # still there, as a zombie
        assert not process_alive(pid)
    finally:
        os.waitpid(pid, 0)
    assert not process_alive(pid)
    assert process_alive(os.getpid()) and process_alive(os.getppid())


def test_a_joined_set_publishes_with_its_owner(tmp_path):
    with OutputSet():
        with OutputSet.join() as inner:  # a library bake inside a command
            write_bytes_atomic(tmp_path / "x.png", b"x")
            inner.publish()  # only the owner publishes
        assert not (tmp_path / "x.png").exists()
        write_bytes_atomic(tmp_path / "x.d", b"depfile")
    assert names(tmp_path) == ["x.d", "x.png"]


def test_a_nested_new_set_publishes_on_its_own(tmp_path):
    with OutputSet():
        with OutputSet():  # one entry of `bakekit run --jobs 1`
            write_bytes_atomic(tmp_path / "first.png", b"1")
        assert (tmp_path / "first.png").read_bytes() == b"1"


def test_without_a_set_atomic_path_renames_at_once(tmp_path):
    with atomic_path(tmp_path / "n.png") as tmp:
        assert is_temporary_name(tmp.name) and tmp.suffix == ".png"
        tmp.write_bytes(b"n")
    assert names(tmp_path) == ["n.png"]
    assert oct((tmp_path / "n.png").stat().st_mode & 0o777) != oct(0o600)


def test_a_folder_is_swapped_as_a_whole(tmp_path):
    faces = tmp_path / "faces"
    faces.mkdir()
    for n in ("posx.png", "negx.png", "cubemap.json"):
        (faces / n).write_bytes(b"old " + n.encode())
    with OutputSet() as outputs:
        staged = outputs.folder(faces, marker="cubemap.json")
        assert is_temporary_name(staged.name) and staged.parent == tmp_path
        write_bytes_atomic(faces / "px.png", b"new px")
        write_bytes_atomic(faces / "cubemap.json", b"new manifest")
        assert names(faces) == ["cubemap.json", "negx.png", "posx.png"]  # untouched until the swap
        assert names(staged) == ["cubemap.json", "px.png"]
    assert names(faces) == ["cubemap.json", "px.png"]
    assert names(tmp_path) == ["faces"]


def test_a_new_folder_appears_only_when_complete(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with OutputSet() as outputs:
            outputs.folder(tmp_path / "new")
            write_bytes_atomic(tmp_path / "new" / "a.png", b"a")
            raise KeyboardInterrupt
    assert names(tmp_path) == []
    with OutputSet() as outputs:
        outputs.folder(tmp_path / "new")
        write_bytes_atomic(tmp_path / "new" / "a.png", b"a")
    assert names(tmp_path / "new") == ["a.png"]


def test_a_folder_of_other_files_is_refused(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    with pytest.raises(OptionError, match="cubemap.json"):
        check_output_folder(mine, marker="cubemap.json")
    (tmp_path / "file").write_text("x")
    with pytest.raises(OptionError, match="not a folder"):
        check_output_folder(tmp_path / "file")
    with pytest.raises(BakeError, match="does not exist"):
        check_output_folder(tmp_path / "no" / "faces")
    check_output_folder(tmp_path / "fresh", marker="cubemap.json")


def test_output_names_of_255_bytes(tmp_path):
    name = "n" * 251 + ".png"
    assert len(name.encode()) == 255
    write_bytes_atomic(tmp_path / name, b"long")
    assert names(tmp_path) == [name]


def test_stale_temporaries_of_dead_processes_are_removed(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    stale = [f".bk{dead}-abc123.png", f".bk{dead}-zzzzzz.d"]
    (tmp_path / stale[0]).write_bytes(b"partial")
    (tmp_path / stale[1]).mkdir()
    (tmp_path / stale[1] / "posx.png").write_bytes(b"partial")
    alive = f".bk{os.getpid()}-abc123.png"  # a live process's (ours): kept
    others = [alive, ".bkup.png", ".bk123-ABCDEF.png", "user.png"]  # not of our form: kept
    for n in others:
        (tmp_path / n).write_bytes(b"keep")
    write_bytes_atomic(tmp_path / "out.png", b"out")  # the next bake into this folder sweeps it
    assert names(tmp_path) == sorted(others + ["out.png"])
    assert remove_stale_temporaries(tmp_path) == []


def test_two_processes_publishing_one_folder_leave_one_complete_set(tmp_path):
    script = """
import sys
from pathlib import Path
from bakekit.io.paths import write_bytes_atomic
from bakekit.io.publish import OutputSet
folder, tag = Path(sys.argv[1]), sys.argv[2]
for _ in range(30):
    with OutputSet() as outputs:
        outputs.folder(folder)
        for k in range(6):
            write_bytes_atomic(folder / f"face{k}.png", tag.encode() * 100)
"""
    folder = tmp_path / "faces"
    procs = [subprocess.Popen([sys.executable, "-c", script, str(folder), tag]) for tag in "AB"]
    seen = set()
    while any(p.poll() is None for p in procs):
        try:  # one folder, opened once: the files of one set (a folder being removed may lose some)
            fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
        except FileNotFoundError:
            continue  # before the first publish (or, without renameat2, inside the rename-aside step)
        try:
            contents = set()
            for k in range(6):
                with open(f"face{k}.png", "rb", opener=lambda p, f: os.open(p, f, dir_fd=fd)) as fh:
                    contents.add(fh.read(1))
        except FileNotFoundError:
            continue
        finally:
            os.close(fd)
        assert len(contents) == 1, contents  # never a mix of two sets
        seen |= contents
    assert [p.returncode for p in procs] == [0, 0]
    assert len({(folder / f"face{k}.png").read_bytes() for k in range(6)}) == 1
    assert names(tmp_path) == ["faces"]


def test_folder_output_never_holds_an_input(tmp_path):
    """A folder output is replaced whole: one that holds an input (at any depth) is refused before any work,
    for every command that writes one (cubemap faces, ibl)."""
    out = tmp_path / "cube"
    (out / "src").mkdir(parents=True)
    (out / "cubemap.json").write_text("{}")
    source = out / "src" / "pano.exr"
    source.write_bytes(b"x")
    with pytest.raises(OptionError, match="holds the input"):
        check_output_folder(out, "cubemap.json", [source])
    check_output_folder(out, "cubemap.json", [tmp_path / "elsewhere.exr"])  # a previous output: fine
    check_output_folder(tmp_path / "cube2", "cubemap.json", [out / "cube2-lookalike"])  # prefix is not inside


def test_cubemap_refuses_an_output_folder_holding_its_source(tmp_path, invoke):
    out = tmp_path / "faces"
    out.mkdir()
    pano = out / "pano.png"
    write_image(pano, np.full((8, 16, 3), 0.5, np.float32))
    (out / "cubemap.json").write_text("{}")  # looks like an earlier output, but it holds the source
    r = invoke("cubemap", pano, "--from", "latlong", "-o", out, "--size", "4")
    assert r.exit_code == 2 and "holds the input" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert pano.exists()


def test_roll_forward_does_only_the_renames_still_to_do(tmp_path):
    """The journal of a set cut short: a pair already renamed is left, a pair still to do is done, and a
    target something else replaced since (or a temporary that is gone) is never touched."""
    from bakekit.io.publish import _roll_forward, _write_journals

    names = ("done", "todo", "replaced", "gone")
    targets = {n: tmp_path / f"{n}.png" for n in names}
    temps = {n: tmp_path / f".bk999999-{n[:4]:a<6}.png" for n in names}
    for n in names:
        targets[n].write_bytes(b"old " + n.encode())
        temps[n].write_bytes(b"new " + n.encode())
    journals = _write_journals([(temps[n], targets[n]) for n in names], [])
    assert len(journals) == 1 and journals[0].name.endswith(".publish")
    os.replace(temps["done"], targets["done"])  # the loop got this far before the SIGKILL
    targets["replaced"].unlink()
    targets["replaced"].write_bytes(b"someone else's")  # replaced after the kill
    temps["gone"].unlink()
    _roll_forward(journals[0])
    assert {n: targets[n].read_bytes() for n in names} == {
        "done": b"new done", "todo": b"new todo", "replaced": b"someone else's", "gone": b"old gone"}
    assert not journals[0].exists() and not temps["todo"].exists()


def test_a_journal_cut_short_is_removed_and_changes_nothing(tmp_path):
    from bakekit.io.publish import remove_stale_temporaries

    (tmp_path / "a.png").write_bytes(b"old")
    (tmp_path / ".bk999999-abcdef.png").write_bytes(b"new")
    (tmp_path / ".bk999999-ghijkl.publish").write_bytes(b'{"format": "bakekit-publish-jou')
    remove_stale_temporaries(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png"] and (tmp_path / "a.png").read_bytes() == b"old"


def test_roll_forward_leaves_a_target_touched_since(tmp_path):
    """A target that something kept and touched after the kill (a cache restore that found it already
    holding the wanted bytes refreshes its time) is never replaced by the dead process's temporary, even
    though its inode is the one the journal recorded."""
    from bakekit.io.publish import _roll_forward, _write_journals

    t1, t2 = tmp_path / "a.png", tmp_path / "b.png"
    x1, x2 = tmp_path / ".bk999999-xaaaaa.png", tmp_path / ".bk999999-xbbbbb.png"
    t1.write_bytes(b"W1")
    t2.write_bytes(b"W2")
    x1.write_bytes(b"X1")
    x2.write_bytes(b"X2")
    journal, = _write_journals([(x1, t1), (x2, t2)], [])
    os.replace(x1, t1)  # the killed publish got this far
    time.sleep(0.02)  # a later process (the file system's change clock may tick every few milliseconds)
    t1.write_bytes(b"W1")  # a later restore rewrote a.png ...
    os.utime(t2)  # ... and kept b.png, which already held W2, refreshing its time
    _roll_forward(journal)
    assert (t1.read_bytes(), t2.read_bytes()) == (b"W1", b"W2")


def test_an_error_after_the_first_rename_leaves_the_rest_to_the_journal(tmp_path, monkeypatch):
    """Past the first rename the set is finished by its journal (the next bake into the folder rolls it
    forward), so an error there (not a rename's OSError, which _publish reports itself) must not remove the
    temporaries still to be renamed."""
    import bakekit.io.publish as publish

    def broken_after_the_first(point):
        if point == "renamed":
            raise RuntimeError("after the first rename")

    monkeypatch.setattr(publish, "_fault", broken_after_the_first)
    for via in ("exit", "publish_current"):  # the second: how every command publishes, inside its block
        folder = tmp_path / via
        folder.mkdir()
        for name in ("a.png", "b.png"):
            (folder / name).write_bytes(b"old " + name.encode())
        with pytest.raises(RuntimeError):
            with OutputSet():
                write_bytes_atomic(folder / "a.png", b"new a")
                write_bytes_atomic(folder / "b.png", b"new b")
                if via == "publish_current":
                    publish.publish_current()
        left = [n for n in names(folder) if is_temporary_name(n)]
        assert (folder / "a.png").read_bytes() == b"new a" and (folder / "b.png").read_bytes() == b"old b.png"
        assert any(n.endswith(".publish") for n in left) and any(n.endswith(".png") for n in left), (via, left)
