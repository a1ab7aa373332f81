"""The digest memo (bakekit.io.cache.DigestMemo): a file's hash is taken from the memo only while the file keeps
its identity and was last changed safely before it was hashed (the racy-git rule); a changed input, a damaged
output or a damaged cache is still found, and an unchanged re-run reads neither its inputs nor its blobs."""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from bakekit.io import cache as cache_mod
from bakekit.io.cache import MEMO_MARGIN_NS, BakeCache, DigestMemo, _identity
from bakekit.io.images import write_image
from bakekit_cli.rerun import all_hits

LATER = 3600 * 10**9  # a hash "taken an hour after the file changed": the memo may trust it


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _later(monkeypatch):
    """Hashes taken from now on stand for hashes taken an hour later (the files are then old enough)."""
    real = cache_mod._now
    monkeypatch.setattr(cache_mod, "_now", lambda: real() + LATER)


def _planted(memo: DigestMemo, path: Path, digest: str, hashed_at: int) -> None:
    """A memo entry for ``path`` as it is now, claiming ``digest``, hashed at ``hashed_at``."""
    folder, name = os.path.split(os.path.abspath(path))
    memo._entries(folder)[name] = [*_identity(os.stat(path)), hashed_at, digest]


def test_the_racy_rule_trusts_only_a_file_older_than_its_hash_by_the_margin(tmp_path):
    """The same identity is not enough: a file changed within the margin before its hash was taken may have
    been written again within the same timestamp step, so it is hashed again; one changed earlier is not."""
    f = tmp_path / "in.bin"
    f.write_bytes(b"B" * 100)
    st = os.stat(f)
    changed = max(st.st_mtime_ns, st.st_ctime_ns)
    stale = _sha(b"A" * 100)  # what the memo would say about an earlier state with the same identity
    memo = DigestMemo(tmp_path / "c")
    _planted(memo, f, stale, changed + MEMO_MARGIN_NS)  # racy: not strictly older than hash time - margin
    assert memo.sha256(f) == _sha(b"B" * 100)
    memo = DigestMemo(tmp_path / "c")
    _planted(memo, f, stale, changed + MEMO_MARGIN_NS + 1)  # safely older: the memo stands for the bytes
    assert memo.sha256(f) == stale


def test_a_fresh_hash_is_not_trusted_and_an_old_one_is(tmp_path, monkeypatch):
    f = tmp_path / "in.bin"
    f.write_bytes(b"x" * 1000)
    memo = DigestMemo(tmp_path / "c")
    assert memo.sha256(f) == _sha(b"x" * 1000)
    memo.save()
    reads = []
    real_open = open

    def counting_open(path, *args, **kwargs):
        reads.append(os.fspath(path))
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr("builtins.open", counting_open)
    DigestMemo(tmp_path / "c").sha256(f)
    assert str(f) in reads  # hashed just after it was written: racy, read again
    monkeypatch.undo()
    _later(monkeypatch)
    memo = DigestMemo(tmp_path / "c")
    memo.sha256(f)
    memo.save()
    monkeypatch.setattr("builtins.open", counting_open)
    reads.clear()
    assert DigestMemo(tmp_path / "c").sha256(f) == _sha(b"x" * 1000)
    assert str(f) not in reads  # an hour after the change: one stat, no read


def _remembered(tmp_path, monkeypatch):
    """A file of 1000 bytes hashed "an hour after" it was written, and the saved memo that trusts it."""
    f = tmp_path / "in.bin"
    f.write_bytes(b"x" * 1000)
    _later(monkeypatch)
    memo = DigestMemo(tmp_path / "c")
    memo.sha256(f)
    memo.save()
    return f, memo


@pytest.mark.parametrize("change", ["same size, time put back", "replaced", "truncated"])
def test_a_changed_file_is_hashed_again_whatever_its_times_say(tmp_path, monkeypatch, change):
    f, _ = _remembered(tmp_path, monkeypatch)
    st = os.stat(f)
    if change == "same size, time put back":  # ctime moves on: a write cannot hide behind utime
        with open(f, "r+b") as fh:
            fh.write(b"y")
        os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))
    elif change == "replaced":
        (tmp_path / "new").write_bytes(b"z" * 1000)
        os.replace(tmp_path / "new", f)
        os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))
    else:
        os.truncate(f, 999)
    assert DigestMemo(tmp_path / "c").sha256(f) == _sha(f.read_bytes())


@pytest.mark.parametrize("damage", ["truncated", "edited", "another folder's"])
def test_a_damaged_memo_file_is_ignored(tmp_path, monkeypatch, damage):
    f, memo = _remembered(tmp_path, monkeypatch)
    (memo_file,) = memo.folder.iterdir()
    text = memo_file.read_text()
    forged = _sha(b"something else")
    if damage == "truncated":
        memo_file.write_text(text[: len(text) // 2])
    elif damage == "edited":  # the stored hash no longer matches
        memo_file.write_text(text.replace(_sha(b"x" * 1000), forged))
    else:  # a valid memo file, but of another folder, under this folder's name
        data = json.loads(text)
        data["folder"] = "/elsewhere"
        memo_file.write_text(json.dumps(data))
    assert DigestMemo(tmp_path / "c").sha256(f) == _sha(b"x" * 1000)


def test_memos_of_earlier_boots_are_forgotten_after_a_month(tmp_path, monkeypatch):
    f = tmp_path / "in.bin"
    f.write_bytes(b"x")
    digests = tmp_path / "c" / "digests"
    stale, recent = digests / "an-earlier-boot", digests / "another-machine"
    for scope in (stale, recent):
        scope.mkdir(parents=True)
        (scope / "0.json").write_text("{}")
    month = cache_mod.MEMO_KEEP_DAYS * 86400
    os.utime(stale, (os.path.getmtime(stale) - month - 60,) * 2)
    _later(monkeypatch)
    memo = DigestMemo(tmp_path / "c")
    memo.sha256(f)
    memo.save()
    assert not stale.exists() and recent.is_dir() and memo.folder.is_dir()


# ---------------------------------------------------------------------------------------------------
# Through the all-hits re-run (cli/rerun.py)
# ---------------------------------------------------------------------------------------------------
def _heights(folder, n=3):
    y, x = np.mgrid[0:32, 0:40] / 32.0
    for i in range(n):
        write_image(folder / f"h{i}.png", (0.5 + 0.4 * np.sin((3 + i) * x) * np.cos(5.0 * y)).astype(np.float32),
                    depth="16")


@pytest.fixture
def remembered(tmp_path, invoke, monkeypatch):
    """A 3-entry recipe run once with --cache, and re-run once with the clock an hour on: every input and
    output is in the memo, trusted. Returns the bytes of every output."""
    monkeypatch.chdir(tmp_path)
    _heights(tmp_path)
    (tmp_path / "out").mkdir()
    (tmp_path / "r.toml").write_text("".join(
        f'[[bake]]\ncommand = "normal"\ninput = "h{i}.png"\noutput = "out/n{i}.png"\nstrength = {i + 1}\n\n'
        for i in range(3)))
    first = invoke("run", "r.toml", "--jobs", "1", "--cache", "c", "--json")
    assert first.exit_code == 0, first.stderr
    _later(monkeypatch)
    assert all_hits(["run", "r.toml", "--cache", "c"]) == 0
    return {p.name: p.read_bytes() for p in sorted((tmp_path / "out").iterdir())}


def _count_reads(monkeypatch):
    """Every file opened for reading from now on (the list grows)."""
    reads = []
    real_open = open

    def counting_open(path, mode="r", *args, **kwargs):
        if "r" in mode:
            reads.append(os.path.basename(os.fspath(path)))
        return real_open(path, mode, *args, **kwargs)

    monkeypatch.setattr("builtins.open", counting_open)
    monkeypatch.setattr(Path, "read_bytes", lambda self: (reads.append(self.name), real_open(self, "rb").read())[1])
    return reads


def test_an_unchanged_rerun_reads_no_input_output_or_blob(remembered, tmp_path, monkeypatch, capsys):
    stats = {p: os.stat(tmp_path / "out" / p) for p in remembered}
    reads = _count_reads(monkeypatch)
    assert all_hits(["run", "r.toml", "--cache", "c", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["stats"]["cache_hits"] == 3
    blobs = set(os.listdir(tmp_path / "c" / "v1" / "blobs"))
    assert not [r for r in reads if r.startswith("h") or r.startswith("n") or r in blobs], reads
    for p, st in stats.items():  # newer than its input and the recipe: left alone, not even touched
        now = os.stat(tmp_path / "out" / p)
        assert (now.st_ino, now.st_mtime_ns, now.st_ctime_ns) == (st.st_ino, st.st_mtime_ns, st.st_ctime_ns)


def test_an_output_older_than_the_recipe_is_touched(remembered, tmp_path, capsys):
    out = tmp_path / "out" / "n0.png"
    os.utime(out, (1_000_000_000, 1_000_000_000))
    recipe = os.stat(tmp_path / "r.toml")
    os.utime(tmp_path / "h0.png", (1_000_000_000, 1_000_000_000))  # older than its input no more: the recipe
    assert recipe.st_mtime_ns > 1_000_000_000 * 10**9
    assert all_hits(["run", "r.toml", "--cache", "c"]) == 0
    assert out.stat().st_mtime_ns >= recipe.st_mtime_ns and out.read_bytes() == remembered["n0.png"]


def test_a_changed_input_is_found_though_the_memo_trusted_it(remembered, tmp_path, capsys, invoke):
    y, x = np.mgrid[0:32, 0:40] / 32.0
    write_image(tmp_path / "h1.png", (0.5 + 0.3 * np.cos(7.0 * x)).astype(np.float32), depth="16")
    assert all_hits(["run", "r.toml", "--cache", "c"]) is None  # a miss: the full run bakes it
    full = invoke("run", "r.toml", "--cache", "c", "--json")
    assert json.loads(full.stdout)["stats"]["cache_misses"] == 1
    assert (tmp_path / "out" / "n1.png").read_bytes() != remembered["n1.png"]


@pytest.mark.parametrize("damage", ["same size, time put back", "truncated"])
def test_a_damaged_output_is_restored_though_the_memo_knew_it(remembered, tmp_path, capsys, damage):
    out = tmp_path / "out" / "n2.png"
    st = out.stat()
    if damage == "truncated":
        os.truncate(out, st.st_size - 1)
    else:
        with open(out, "r+b") as fh:
            fh.seek(st.st_size // 2)
            fh.write(b"\0\0\0\0")
        os.utime(out, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert all_hits(["run", "r.toml", "--cache", "c"]) == 0
    assert out.read_bytes() == remembered["n2.png"]
    assert out.stat().st_ino != st.st_ino  # restored by the publish step (a new file renamed in)


def test_a_needed_blob_is_hashed_even_when_the_memo_knows_it(remembered, tmp_path, capsys, invoke):
    """The memo never stands for the cache's own files: a damaged blob whose output must be restored is a miss."""
    blobs = tmp_path / "c" / "v1" / "blobs"
    for blob in blobs.iterdir():
        data = bytearray(blob.read_bytes())
        data[len(data) // 2] ^= 0xFF
        st = blob.stat()
        blob.write_bytes(bytes(data))
        os.utime(blob, ns=(st.st_atime_ns, st.st_mtime_ns))
    (tmp_path / "out" / "n0.png").unlink()
    assert all_hits(["run", "r.toml", "--cache", "c"]) is None
    assert not (tmp_path / "out" / "n0.png").exists()
    full = invoke("run", "r.toml", "--cache", "c", "--json")
    assert full.exit_code == 0, full.stderr
    assert (tmp_path / "out" / "n0.png").read_bytes() == remembered["n0.png"]


def test_a_blob_damaged_after_the_lookup_is_never_written(tmp_path):
    """restore() hashes the bytes of a blob the lookup did not read (the output was in place then)."""
    (tmp_path / "in").write_bytes(b"1")
    (tmp_path / "out").write_bytes(b"result")
    os.chmod(tmp_path / "out", 0o644 & ~_umask())
    cache = BakeCache(tmp_path / "c")
    key = cache_mod.command_key("0", "normal", ["x"])
    cache.store(key, {"in": _sha(b"1")}, [("out", "file")], {"command": "normal"}, cwd=tmp_path)
    hit = cache.lookup(key, cwd=tmp_path)
    assert hit.outputs[0].in_place is not None and not hit.outputs[0].verified
    (tmp_path / "out").write_bytes(b"stale!")  # changed between lookup and restore
    blob = next((tmp_path / "c" / "v1" / "blobs").iterdir())
    blob.write_bytes(b"rotten")
    with pytest.raises(cache_mod.CacheDamaged):
        cache.restore([(hit, tmp_path)])
    assert (tmp_path / "out").read_bytes() == b"stale!"  # nothing published


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_a_damaged_memo_file_is_dropped_when_merged_not_signed_again(tmp_path):
    """save() merges with the memo file on disk only when that file checks out (its stored hash, every
    entry's shape): a damaged entry is never re-signed into a file the next run would trust."""
    folder = tmp_path / "in"
    folder.mkdir()
    a, b = folder / "a.txt", folder / "b.txt"
    a.write_bytes(b"AAAA")
    b.write_bytes(b"BBBB")
    later = lambda: os.stat(b).st_ctime_ns + LATER  # noqa: E731 - hashed "long after" the writes
    memo = DigestMemo(tmp_path / "cache")
    memo.now = later
    memo.sha256(a)
    memo.save()
    memo_file = next((tmp_path / "cache" / "digests").rglob("*.json"))
    for damage in ("digest", "type"):
        data = json.loads(memo_file.read_text())
        if damage == "digest":
            data["files"]["a.txt"][6] = hashlib.sha256(b"something else").hexdigest()
        else:
            data["files"]["a.txt"][5] = "x"
        memo_file.write_text(json.dumps(data))
        merging = DigestMemo(tmp_path / "cache")
        merging.now = later
        merging.sha256(b)
        merging.save()  # merges with the damaged file on disk
        assert DigestMemo(tmp_path / "cache").sha256(a) == hashlib.sha256(b"AAAA").hexdigest()
        memo = DigestMemo(tmp_path / "cache")
        memo.now = later
        memo.sha256(a)
        memo.save()


def test_a_blob_gone_between_lookup_and_restore_is_a_miss(tmp_path):
    """A blob the lookup did not read (its output was in place) but that is gone when the output, changed
    since, must be restored: CacheDamaged (the command bakes again), never an OSError, nothing written."""
    (tmp_path / "in").write_bytes(b"1")
    (tmp_path / "out").write_bytes(b"result")
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path / "out", 0o644 & ~umask)
    cache = BakeCache(tmp_path / "c")
    key = cache_mod.command_key("0", "normal", ["x"])
    cache.store(key, {"in": hashlib.sha256(b"1").hexdigest()}, [("out", "file")], {"command": "normal"},
                cwd=tmp_path)
    hit = cache.lookup(key, cwd=tmp_path)
    (tmp_path / "out").write_bytes(b"stale!")
    for blob in (tmp_path / "c" / "v1" / "blobs").rglob("*"):
        if blob.is_file():
            blob.unlink()
    with pytest.raises(cache_mod.CacheDamaged):
        cache.restore([(hit, tmp_path)])
    assert (tmp_path / "out").read_bytes() == b"stale!"
