"""An unchanged ``bakekit run --cache`` (cli/rerun.py): restored from the recipe's plan, with no bake, numpy
or click imported, reporting what the full run reports; any change, miss or damage hands over to the full run."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from bakekit.io.images import write_image
from bakekit_cli.rerun import all_hits, parse_words


def _heights(folder, n=3):
    y, x = np.mgrid[0:32, 0:40] / 32.0
    for i in range(n):
        write_image(folder / f"h{i}.png", (0.5 + 0.4 * np.sin((3 + i) * x) * np.cos(5.0 * y)).astype(np.float32),
                    depth="16")


def _recipe(folder, n=3, chained=False):
    text = "".join(f'[[bake]]\ncommand = "normal"\ninput = "h{i}.png"\noutput = "out/n{i}.png"\nstrength = {i + 1}\n\n'
                   for i in range(n))
    if chained:  # an entry reading another's output runs (and is restored) after it
        text += '[[bake]]\ncommand = "normal"\ninput = "out/n0.png"\noutput = "out/nn.png"\n\n'
    (folder / "out").mkdir(exist_ok=True)
    (folder / "r.toml").write_text(text)
    return folder / "r.toml"


@pytest.fixture
def baked(tmp_path, invoke, monkeypatch):
    """A recipe run once with --cache (the full run): its folder, and the bytes of every output."""
    monkeypatch.chdir(tmp_path)
    _heights(tmp_path)
    _recipe(tmp_path, chained=True)
    first = invoke("run", "r.toml", "--jobs", "1", "--cache", "c", "--json")
    assert first.exit_code == 0, first.stderr
    assert json.loads(first.stdout)["stats"]["cache_misses"] == 4
    return {p.name: p.read_bytes() for p in sorted((tmp_path / "out").iterdir())}


def _fast(capsys, *words):
    """``all_hits`` on ``run r.toml --cache c WORDS``: (exit code or None, stdout, stderr)."""
    code = all_hits(["run", "r.toml", "--cache", "c", *map(str, words)])
    out, err = capsys.readouterr()
    return code, out, err


def _outputs(folder):
    return {p.name: p.read_bytes() for p in sorted((folder / "out").iterdir())}


def _without_times(text: str) -> str:
    return re.sub(r'("(seconds|total|restore)": )[0-9.e-]+|done in [0-9.]+ s|total [0-9.]+ s', r"\1T", text)


def test_rerun_restores_every_output_byte_for_byte(baked, tmp_path, capsys):
    for p in (tmp_path / "out").iterdir():
        p.write_bytes(b"stale")
    code, out, err = _fast(capsys, "--json")
    assert code == 0, err
    assert _outputs(tmp_path) == baked
    summary = json.loads(out)
    assert summary["stats"] == {"failed": 0, "skipped": 0, "cache_hits": 4, "cache_misses": 0}
    assert [e["cache"] for e in summary["entries"]] == ["hit"] * 4
    assert not [n for n in os.listdir(tmp_path / "out") if n.startswith(".bk")]  # no temporary left


@pytest.mark.parametrize("words", [["--json"], ["-v"], ["--jobs", "2", "--json", "--depfile", "run.d"], []])
def test_rerun_reports_what_the_full_run_reports(baked, tmp_path, capsys, invoke, words):
    code, fast_out, fast_err = _fast(capsys, *words)
    assert code == 0
    fast_dep = (tmp_path / "run.d").read_text() if "--depfile" in words else None
    full = invoke("run", "r.toml", "--cache", "c", *words, prog_name="bakekit")
    assert full.exit_code == 0, full.stderr
    assert _without_times(fast_out) == _without_times(full.stdout)
    # the same lines (the full run says "done" as entries finish: with --jobs 2, in either order)
    assert sorted(_without_times(fast_err).splitlines()) == sorted(_without_times(full.stderr).splitlines())
    if fast_dep is not None:
        assert fast_dep == (tmp_path / "run.d").read_text()


def test_an_all_hits_rerun_imports_no_bake_numpy_or_click(baked, tmp_path):
    """The console script in a fresh process: the modules loaded at its end."""
    probe = ("import os, sys, json\nfrom bakekit_cli.main import main\nsys.argv = ['bakekit', 'run', 'r.toml', '--cache', 'c']\n"
             "def seen(code):\n    json.dump({'code': code, 'modules': sorted(sys.modules)}, open('mods.json', 'w'))\n"
             "end = os._exit\nos._exit = lambda code: (seen(code), end(code))  # the all-hits path ends so\n"
             "try:\n    main()\nexcept SystemExit as exc:\n    seen(exc.code)\n")
    subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, check=True, timeout=60)
    seen = json.loads((tmp_path / "mods.json").read_text())
    assert seen["code"] == 0
    heavy = [m for m in seen["modules"] if m.split(".")[0] in ("numpy", "OpenImageIO", "click", "distributed")
             or m.startswith(("bakekit.bakes", "bakekit.height", "bakekit_cli.run", "bakekit_cli.group"))]
    assert heavy == []
    # the same probe on a miss falls through to the full run, which does import them
    (tmp_path / "h1.png").write_bytes((tmp_path / "h2.png").read_bytes())
    subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, check=True, timeout=120)
    seen = json.loads((tmp_path / "mods.json").read_text())
    assert seen["code"] == 0 and "numpy" in seen["modules"] and "click" in seen["modules"]


def test_an_all_hits_rerun_ends_with_its_output_whole_and_exit_handlers_run(baked, tmp_path):
    """The all-hits path skips the interpreter's teardown (os._exit) only after flushing and running the exit
    handlers, and only in the console script's process: its --json arrives whole through a pipe, and a
    registered handler still runs."""
    proc = subprocess.run([sys.executable, "-m", "bakekit_cli", "run", "r.toml", "--cache", "c", "--json"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["stats"]["cache_hits"] == 4
    probe = ("import atexit, pathlib, sys\nfrom bakekit_cli.main import main\n"
             "atexit.register(lambda: pathlib.Path('handled').write_text('yes'))\n"
             "sys.argv = ['bakekit', 'run', 'r.toml', '--cache', 'c', '--json']\nmain()\n")
    proc = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["stats"]["cache_hits"] == 4
    assert (tmp_path / "handled").read_text() == "yes"


def test_a_changed_input_hands_over_to_the_full_run(baked, tmp_path, capsys, invoke):
    y, x = np.mgrid[0:32, 0:40] / 32.0
    write_image(tmp_path / "h2.png", (0.5 + 0.3 * np.cos(7.0 * x)).astype(np.float32), depth="16")
    assert _fast(capsys, "--json")[0] is None
    full = invoke("run", "r.toml", "--cache", "c", "--json")
    stats = json.loads(full.stdout)["stats"]
    assert stats["cache_hits"] == 3 and stats["cache_misses"] == 1
    fresh = (tmp_path / "out" / "n2.png").read_bytes()
    assert fresh != baked["n2.png"]
    # the full run kept the new state in the plan: now all hits again, through the plan
    code, out, _ = _fast(capsys, "--json")
    assert code == 0 and (tmp_path / "out" / "n2.png").read_bytes() == fresh
    # and the old state is remembered too (an input switching back, a branch checked out again)
    write_image(tmp_path / "h2.png", (0.5 + 0.4 * np.sin(5 * x) * np.cos(5.0 * y)).astype(np.float32), depth="16")
    code, _, _ = _fast(capsys, "--json")
    assert code == 0 and _outputs(tmp_path) == baked


def test_an_output_read_by_another_entry_is_restored_before_that_entry_is_checked(baked, tmp_path, capsys):
    """out/n0.png is entry 4's input: hashed after entry 1 restored it, not as the stale file on disk."""
    (tmp_path / "out" / "n0.png").write_bytes(b"not what entry 1 writes")
    code, out, _ = _fast(capsys, "--json")
    assert code == 0
    assert json.loads(out)["choices"]["order"] == [1, 2, 3, 4]
    assert _outputs(tmp_path) == baked


@pytest.mark.parametrize("damage", ["blob", "entry", "plan"])
def test_damage_is_detected_and_rebaked(baked, tmp_path, capsys, invoke, damage):
    base = tmp_path / "c" / "v1"
    folder = {"blob": "blobs", "entry": "entries", "plan": "runs"}[damage]
    for victim in (base / folder).iterdir():
        data = victim.read_bytes()
        victim.write_bytes(data[: len(data) // 2])  # truncated
    for p in (tmp_path / "out").iterdir():
        p.unlink()
    assert _fast(capsys, "--json")[0] is None  # never restored from a damaged cache
    assert not (tmp_path / "out" / "n0.png").exists() or damage == "plan"
    full = invoke("run", "r.toml", "--cache", "c", "--json")
    assert full.exit_code == 0, full.stderr
    assert _outputs(tmp_path) == baked
    if damage != "plan":
        assert json.loads(full.stdout)["stats"]["cache_misses"] > 0


def test_a_changed_recipe_or_missing_output_folder_hands_over(baked, tmp_path, capsys):
    for p in (tmp_path / "out").iterdir():
        p.unlink()
    (tmp_path / "out").rmdir()
    assert _fast(capsys)[0] is None  # the full run says which folder is missing
    (tmp_path / "out").mkdir()
    with open(tmp_path / "r.toml", "a") as fh:
        fh.write("# a comment changes the bytes: plan again\n")
    assert _fast(capsys)[0] is None


@pytest.mark.parametrize("words", [
    ["run", "r.toml", "--cache", "c", "--cluster", "local:2"], ["run", "r.toml", "--cache", "c", "--max-pixels", "9"],
    ["run", "r.toml"], ["run", "r.toml", "--cache", "c", "--jobs", "0"], ["run", "r.toml", "x.toml", "--cache", "c"],
    ["normal", "h.png", "--cache", "c"], ["run", "r.toml", "--cache"], ["run", "r.toml", "--cache", "c", "-qv2"],
])
def test_words_it_does_not_know_go_to_the_full_run(words):
    assert parse_words(words) is None


def test_words_it_knows():
    assert parse_words(["run", "r.toml", "--cache=c", "-j", "3", "--json", "-q", "--depfile", "d"]) == {
        "recipe": "r.toml", "cache": "c", "jobs": 3, "as_json": True, "quiet": True, "verbose": False, "depfile": "d"}


def test_an_output_already_holding_the_bytes_is_kept_and_touched(baked, tmp_path, capsys):
    """Replacing a file costs an ext4 flush: one that already holds the cached bytes stays (same inode), with
    its time set to now as a write would; one with other bytes, or another mode, is replaced."""
    same, other, mode = (tmp_path / "out" / n for n in ("n0.png", "n1.png", "n2.png"))
    other.write_bytes(b"stale")
    os.chmod(mode, 0o600)
    past = 1_000_000_000
    for p in (same, other, mode):
        os.utime(p, (past, past))
    inodes = {p: p.stat().st_ino for p in (same, other, mode)}
    assert _fast(capsys)[0] == 0
    assert _outputs(tmp_path) == baked
    assert same.stat().st_ino == inodes[same] and same.stat().st_mtime > past
    assert other.stat().st_ino != inodes[other] and mode.stat().st_ino != inodes[mode]
    assert (mode.stat().st_mode & 0o777) == 0o644 & ~_umask()


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_an_all_hits_rerun_called_by_another_program_returns_to_it(baked, tmp_path):
    """main() called in another program's process (here a script of its own) ends an all-hits re-run with
    SystemExit, which the program catches and goes on from: never os._exit there."""
    host = tmp_path / "host.py"
    host.write_text("import os, sys\nfrom bakekit_cli.main import main\n"
                    "os._exit = lambda code: (print('os._exit', code), sys.stdout.flush(), os.abort())\n"
                    "sys.argv = ['bakekit', 'run', 'r.toml', '--cache', 'c']\n"
                    "try:\n    main()\nexcept SystemExit as exc:\n    print('caught', exc.code)\nprint('goes on')\n")
    proc = subprocess.run([sys.executable, str(host)], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split("\n")[:2] == ["caught 0", "goes on"], proc.stdout
