"""``--cache DIR``: a bake whose inputs are unchanged is restored byte for byte, never from a corrupt entry."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest
from conftest import assert_one_line_error

from bakekit.io.cache import BakeCache, command_key, path_sha256
from bakekit.io.images import write_image


@pytest.fixture
def height(tmp_path):
    y, x = np.mgrid[0:40, 0:48] / 40.0
    write_image(tmp_path / "h.png", (0.5 + 0.4 * np.sin(6.0 * x) * np.cos(5.0 * y)).astype(np.float32), depth="16")
    return tmp_path / "h.png"


def bake(invoke, height, cache, *extra):
    out = height.parent / "n.png"
    result = invoke("normal", height, "-o", out, "--cache", cache, "--json", *extra)
    assert result.exit_code == 0, result.stderr
    return json.loads(result.stdout), out


def test_second_bake_is_a_hit_with_the_same_bytes(height, invoke, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    first, out = bake(invoke, height, tmp_path / "cache")
    assert first["cache"] == "miss"
    baked = out.read_bytes()
    out.unlink()
    second, _ = bake(invoke, height, tmp_path / "cache")
    assert second["cache"] == "hit"
    assert out.read_bytes() == baked
    assert second["outputs"] == first["outputs"] and second["inputs"] == first["inputs"]


def test_changed_input_or_option_is_a_miss(height, invoke, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    bake(invoke, height, tmp_path / "cache")
    assert bake(invoke, height, tmp_path / "cache", "--strength", "3")[0]["cache"] == "miss"
    y, x = np.mgrid[0:40, 0:48] / 40.0
    write_image(height, (0.5 + 0.3 * np.cos(4.0 * x)).astype(np.float32), depth="16")
    summary, out = bake(invoke, height, tmp_path / "cache")
    assert summary["cache"] == "miss"
    fresh = out.read_bytes()
    out.unlink()
    assert invoke("normal", height, "-o", out).exit_code == 0
    assert out.read_bytes() == fresh  # the miss baked the new input, not the old entry


def test_printing_options_do_not_change_the_key(height, invoke, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    bake(invoke, height, tmp_path / "cache")
    summary, _ = bake(invoke, height, tmp_path / "cache", "-v", "--depfile", tmp_path / "n.d")
    assert summary["cache"] == "hit"
    # the depfile is written on a hit too, in this invocation's spelling of the paths
    assert (tmp_path / "n.d").read_text() == f"{tmp_path / 'n.png'}: {height}\n"


@pytest.mark.parametrize("damage", ["blob", "entry", "truncate"])
def test_corrupt_entries_are_rebaked_never_used(height, invoke, tmp_path, monkeypatch, damage):
    monkeypatch.chdir(tmp_path)
    _, out = bake(invoke, height, tmp_path / "cache")
    baked = out.read_bytes()
    base = tmp_path / "cache" / "v1"
    if damage == "blob":
        blob = next((base / "blobs").iterdir())
        data = bytearray(blob.read_bytes())
        data[len(data) // 2] ^= 0xFF
        blob.write_bytes(bytes(data))
    else:
        entry = next((base / "entries").iterdir())
        text = entry.read_text()
        entry.write_text(text[: len(text) // 2] if damage == "truncate" else text.replace('"n.png"', '"x.png"'))
    out.unlink()
    summary, _ = bake(invoke, height, tmp_path / "cache")
    assert summary["cache"] == "miss"
    assert out.read_bytes() == baked
    assert bake(invoke, height, tmp_path / "cache")[0]["cache"] == "hit"  # the re-bake was stored again


def test_folder_outputs_restored_whole(tmp_path, invoke, monkeypatch):
    monkeypatch.chdir(tmp_path)
    h, w = 32, 64
    y, x = np.mgrid[0:h, 0:w]
    write_image(tmp_path / "pano.exr", np.dstack([x / w, y / h, 0.5 + 0 * x]).astype(np.float32), depth="float")
    args = ("cubemap", tmp_path / "pano.exr", "-o", tmp_path / "faces", "--size", "8", "--cache", tmp_path / "c",
            "--json")
    first = invoke(*args)
    assert first.exit_code == 0, first.stderr
    files = {p.name: p.read_bytes() for p in (tmp_path / "faces").iterdir()}
    for p in (tmp_path / "faces").iterdir():
        p.write_bytes(b"stale")
    (tmp_path / "faces" / "stray.png").write_bytes(b"not the cube's")  # the folder comes back whole
    second = invoke(*args)
    assert json.loads(second.stdout)["cache"] == "hit"
    assert {p.name: p.read_bytes() for p in (tmp_path / "faces").iterdir()} == files
    entry = next((tmp_path / "c" / "v1" / "entries").iterdir())
    assert [o["kind"] for o in json.loads(entry.read_text())["outputs"]] == ["folder"]


def test_hit_reports_its_own_time_and_keeps_max_pixels(height, invoke, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    first, _ = bake(invoke, height, tmp_path / "cache")
    second, _ = bake(invoke, height, tmp_path / "cache")
    assert set(second["timings"]) == {"restore"} and "compute" in first["timings"]
    refused = invoke("normal", height, "-o", tmp_path / "n.png", "--cache", tmp_path / "cache", "--max-pixels", "10")
    assert refused.exit_code != 0  # a limit the cached bake was not under is not skipped by a hit


def test_cache_inside_an_input_folder_is_refused(tmp_path, invoke):
    h, w = 32, 64
    y, x = np.mgrid[0:h, 0:w]
    write_image(tmp_path / "pano.exr", np.dstack([x / w, y / h, 0.5 + 0 * x]).astype(np.float32), depth="float")
    assert invoke("cubemap", tmp_path / "pano.exr", "-o", tmp_path / "faces", "--size", "8").exit_code == 0
    result = invoke("cubemap", tmp_path / "faces", "--to", "latlong", "-o", tmp_path / "l.exr",
                    "--cache", tmp_path / "faces" / "c")
    assert_one_line_error(result, 2, "--cache", "faces")
    assert not (tmp_path / "faces" / "c").exists()


def test_unusable_cache_names_the_option(height, invoke, tmp_path):
    result = invoke("normal", height, "-o", tmp_path / "n.png", "--cache", "/proc/no-such/cache")
    assert_one_line_error(result, 2, "--cache")


def test_cache_not_a_folder_is_one_line_error(height, invoke, tmp_path):
    (tmp_path / "c").write_text("x")
    result = invoke("normal", height, "-o", tmp_path / "n.png", "--cache", tmp_path / "c")
    assert_one_line_error(result, 2, "--cache")


def test_key_hashes_input_bytes_not_names(height, tmp_path, monkeypatch):
    """The command key holds the input's hash (its role read from the command's declaration), not its name."""
    from bakekit_cli.cache import _roles, key_words

    roles = _roles("normal")
    assert "input" in roles.values() and "output" in roles.values()
    words, inputs, outputs = key_words({"height": str(height), "output": str(tmp_path / "n.png"), "strength": 2.0},
                                       {k: roles.get(k, "value") for k in ("height", "output", "strength")},
                                       cwd=str(tmp_path))
    assert inputs == [str(height)] and outputs == ["n.png"]
    assert any(f"sha256:{path_sha256(height)}" in w for w in words)
    assert not any(str(height) in w for w in words)


def test_store_lookup_reads_list(tmp_path):
    """An entry is found only while every file it read hashes as it did (the second-level key)."""
    (tmp_path / "a").write_bytes(b"1")
    (tmp_path / "extra.bin").write_bytes(b"buffer")
    (tmp_path / "out").write_bytes(b"result")
    cache = BakeCache(tmp_path / "c")
    key = command_key("0", "mesh", ["x"])
    reads = {"a": path_sha256(tmp_path / "a"), "extra.bin": path_sha256(tmp_path / "extra.bin")}
    cache.store(key, reads, [("out", "file")], {"command": "mesh"}, cwd=tmp_path)
    hit = cache.lookup(key, cwd=tmp_path)
    assert hit is not None and cache.blob_bytes(hit.outputs[0].files[""]) == b"result"
    (tmp_path / "extra.bin").write_bytes(b"changed")  # a file the arguments never named
    assert cache.lookup(key, cwd=tmp_path) is None
    assert cache.lookup(command_key("0", "mesh", ["y"]), cwd=tmp_path) is None


def test_run_cache_rerun_is_all_hits(tmp_path, invoke, height):
    text = "".join(f'[[bake]]\ncommand = "normal"\ninput = "h.png"\noutput = "n{i}.png"\nstrength = {i + 1}\n\n'
                   for i in range(3))
    (tmp_path / "r.toml").write_text(text)
    first = invoke("run", tmp_path / "r.toml", "--jobs", "1", "--cache", tmp_path / "c", "--json")
    assert first.exit_code == 0, first.stderr
    assert json.loads(first.stdout)["stats"]["cache_misses"] == 3
    baked = [(tmp_path / f"n{i}.png").read_bytes() for i in range(3)]
    for i in range(3):
        os.unlink(tmp_path / f"n{i}.png")
    second = invoke("run", tmp_path / "r.toml", "--jobs", "2", "--cache", tmp_path / "c", "--json")
    stats = json.loads(second.stdout)["stats"]
    assert stats["cache_hits"] == 3 and stats["cache_misses"] == 0
    assert [(tmp_path / f"n{i}.png").read_bytes() for i in range(3)] == baked


def test_keys_change_with_the_output_revision(monkeypatch):
    """A change to what bakes write (OUTPUT_REVISION) invalidates every cached entry and plan, whatever the
    version string says: a cache never restores bytes this bakekit would no longer write."""
    from bakekit.io import cache

    before = cache.command_key("0.1.0", "normal", ["h.png", "-o", "n.png"]), cache.run_key("0.1.0", b"[[bake]]")
    monkeypatch.setattr(cache, "OUTPUT_REVISION", cache.OUTPUT_REVISION + 1)
    after = cache.command_key("0.1.0", "normal", ["h.png", "-o", "n.png"]), cache.run_key("0.1.0", b"[[bake]]")
    assert before[0] != after[0] and before[1] != after[1]
