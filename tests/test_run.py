"""``bakekit run RECIPE.toml``: validation up front (entry and key named), ordering by files, parallel
entries with the same bytes as one-by-one commands, and a failing entry that does not stop the others."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest
from conftest import assert_one_line_error

from bakekit.io.images import write_image


@pytest.fixture
def heights(tmp_path):
    y, x = np.mgrid[0:48, 0:40] / 40.0
    for i in range(3):
        write_image(tmp_path / f"h{i}.png", (0.5 + 0.4 * np.sin(6.0 * x + i) * np.cos(5.0 * y)).astype(np.float32),
                    depth="16")
    return tmp_path


def recipe(folder, text, name="r.toml"):
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


GOOD = """
[[bake]]
name = "plain"
command = "normal"
input = "h0.png"
output = "n0.png"

[[bake]]
command = "normal"
height = "h1.png"
output = "n1.png"
strength = 4
method = "sobel"
y-down = true

[[bake]]
command = "normal"
input = "h2.png"
output = "n2.exr"
depth = "float"
edges = "wrap"
y_down = false
"""


def test_recipe_equals_commands_one_by_one(heights, invoke, monkeypatch):
    r = recipe(heights, GOOD)
    monkeypatch.chdir(heights.parent)  # paths are relative to the recipe, not the current folder
    result = invoke("run", r, "--jobs", "1", "--json")
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    assert [e["exit_code"] for e in summary["entries"]] == [0, 0, 0]
    assert len(summary["outputs"]) == 3
    got = {n: (heights / n).read_bytes() for n in ("n0.png", "n1.png", "n2.exr")}
    monkeypatch.chdir(heights)
    for args, name in ((["h0.png", "-o", "m0.png"], "n0.png"),
                       (["h1.png", "-o", "m1.png", "--strength", "4", "--method", "sobel", "--y-down"], "n1.png"),
                       (["h2.png", "-o", "m2.exr", "--depth", "float", "--edges", "wrap"], "n2.exr")):
        assert invoke("normal", *args).exit_code == 0
        assert (heights / args[2]).read_bytes() == got[name], name


def test_parallel_jobs_same_bytes_and_order(heights, invoke):
    text = GOOD + """
[[bake]]
name = "check"
command = "compare"
a = "n0.png"
b = "n1.png"
y-down-b = true
max-mean-deg = 90
"""
    r = recipe(heights, text)
    one = invoke("run", r, "--jobs", "1", "--json")
    assert one.exit_code == 0, one.stderr
    first = {n: (heights / n).read_bytes() for n in ("n0.png", "n1.png", "n2.exr")}
    for n in first:
        (heights / n).unlink()
    two = invoke("run", r, "--jobs", "2", "--json")
    assert two.exit_code == 0, two.stderr
    assert {n: (heights / n).read_bytes() for n in first} == first
    entries = json.loads(two.stdout)["entries"]
    assert entries[3]["summary"]["stats"]["verdict"] == "pass"  # the compare ran after both bakes


def test_dependency_orders_entries(heights, invoke):
    text = """
[[bake]]
name = "uses-later"
command = "compare"
a = "n0.png"
b = "n0.png"

[[bake]]
name = "makes"
command = "normal"
input = "h0.png"
output = "n0.png"
"""
    result = invoke("run", recipe(heights, text), "--json", "--jobs", "2")
    assert result.exit_code == 0, result.stderr
    out = json.loads(result.stdout)
    assert out["choices"]["order"] == [2, 1]
    assert str(heights / "h0.png") not in out["outputs"]


def test_failing_entry_others_finish(heights, invoke):
    text = """
[[bake]]
name = "broken"
command = "normal"
input = "missing.png"
output = "x.png"

[[bake]]
name = "after-broken"
command = "normal"
input = "x.png"
output = "y.png"

[[bake]]
name = "fine"
command = "normal"
input = "h0.png"
output = "z.png"
"""
    result = invoke("run", recipe(heights, text), "--jobs", "2")
    assert_one_line_error(result, 1, 'entry 1 ("broken")', "missing.png", "skipped", "1 of 3")
    assert (heights / "z.png").exists()
    assert not (heights / "x.png").exists() and not (heights / "y.png").exists()


def test_failing_compare_verdict_fails_the_run(heights, invoke):
    text = """
[[bake]]
command = "normal"
input = "h0.png"
output = "a.png"

[[bake]]
command = "normal"
input = "h0.png"
output = "b.png"
strength = 5

[[bake]]
name = "regression"
command = "compare"
a = "a.png"
b = "b.png"
max-deg = 0.5
"""
    result = invoke("run", recipe(heights, text), "--jobs", "1")
    assert_one_line_error(result, 1, 'entry 3 ("regression")', "--max-deg 0.5")


BAD = [
    ('[[bake]]\ncommand = "nromal"\ninput = "h0.png"\noutput = "o.png"', ["entry 2", "'command'", "did you mean 'normal'"]),
    ('[[bake]]\ncommand = "normal"\ninput = "h0.png"\noutput = "o.png"\nstrenght = 2', ["entry 2", "'strenght'", "strength"]),
    ('[[bake]]\ncommand = "normal"\ninput = "h0.png"\noutput = "o.png"\nstrength = "big"', ["entry 2", "'strength'", "not a number"]),
    ('[[bake]]\ncommand = "normal"\ninput = "h0.png"\noutput = 7', ["entry 2", "'output'", "path"]),
    ('[[bake]]\ncommand = "normal"\ninput = "h0.png"\noutput = "o.png"\ninvert = "yes"', ["entry 2", "'invert'", "true or false"]),
    ('[[bake]]\ncommand = "normal"\ninput = "h0.png"\noutput = "o.png"\nmethod = "magic"', ["entry 2", "'method'", "magic"]),
    ('[[bake]]\nname = "nameless"\ncommand = "normal"\ninput = "h0.png"', ['entry 2 ("nameless")', "missing required key 'output'"]),
    ('[[bake]]\ncommand = "normal"\noutput = "o.png"', ["entry 2", "missing required key 'height'"]),
    ('[[bake]]\ninput = "h0.png"', ["entry 2", "missing key 'command'"]),
    ('[[bake]]\ncommand = "normal"\ninput = "h1.png"\noutput = "./first.png"', ["entry 2", "also the output of entry 1"]),
    ('[[bake]]\ncommand = "normal"\ninput = "h1.png"\noutput = "h1.png"', ["entry 2", "also one of its inputs"]),
    ('[[bake]]\ncommand = "normal"\ninput = "h0.png"\noutput = "o.png"\njson = true', ["entry 2", "'json'", "bakekit run itself"]),
    ('[[bake]]\ncommand = "run"\nrecipe = "r.toml"', ["entry 2", "unknown command 'run'"]),
    ('[[bake]]\ncommand = "normal"\ninput = "h0.png"\noutput = "o.png"\nstrength = 1\n"y-down" = true\ny_down = true',
     ["entry 2", "same option"]),
]


@pytest.mark.parametrize("second,fragments", BAD, ids=[f"bad{i}" for i in range(len(BAD))])
def test_validation_names_entry_and_key(heights, invoke, second, fragments):
    text = '[[bake]]\ncommand = "normal"\ninput = "h0.png"\noutput = "first.png"\n\n' + second + "\n"
    result = invoke("run", recipe(heights, text))
    assert_one_line_error(result, 2, "r.toml", *fragments)
    assert not (heights / "first.png").exists()  # nothing ran: validation comes first


def test_cycle_refused(heights, invoke):
    text = """
[[bake]]
command = "normal"
input = "b.png"
output = "a.png"

[[bake]]
command = "normal"
input = "a.png"
output = "b.png"
"""
    assert_one_line_error(invoke("run", recipe(heights, text)), 2, "cycle", "entry 1", "entry 2")


@pytest.mark.parametrize("text,fragment", [
    ("[[bake]\ncommand = 1", "not valid TOML"),
    ("title = 'x'", "unknown top-level key 'title'"),
    ("", "no [[bake]] entries"),
])
def test_bad_recipe_files(tmp_path, invoke, text, fragment):
    assert_one_line_error(invoke("run", recipe(tmp_path, text)), 2, fragment)


def test_missing_recipe(tmp_path, invoke):
    assert_one_line_error(invoke("run", tmp_path / "nope.toml"), 1, "no such file")


def test_every_command_has_a_schema():
    # keys come from each command's click parameters, so commands written later work unchanged
    from bakekit_cli.main import COMMANDS, cli
    from bakekit_cli.run import NOT_IN_RECIPES, command_spec

    available = cli.list_commands(None)
    assert "normal" in available and "compare" in available
    for name in available:
        spec = command_spec(name)
        if name in NOT_IN_RECIPES:
            assert spec is None
            continue
        assert spec is not None and spec.params, name
        outputs = [p for p in spec.params.values() if p.role == "output"]
        assert outputs or name == "compare", name
    assert command_spec("no-such") is None
    assert set(available) <= set(COMMANDS)


def test_vector_and_list_values_become_words():
    import click

    from bakekit_cli.options import SIZE, VEC3
    from bakekit_cli.run import _converter

    vec = click.Option(["--light"], type=VEC3)
    size = click.Option(["--size"], type=SIZE)
    many = click.Option(["--face"], multiple=True)
    assert _converter(vec)([1, 2.5, -3]) == ["--light", "1,2.5,-3"]
    assert _converter(vec)("1,2,3") == ["--light", "1,2,3"]
    assert _converter(size)([256, 128]) == ["--size", "256x128"]
    assert _converter(size)(64) == ["--size", "64"]
    assert _converter(many)(["a", "b"]) == ["--face", "a", "--face", "b"]
    with pytest.raises(ValueError, match="X,Y,Z"):
        _converter(vec)([1, 2])


def test_spaces_and_unicode_paths(tmp_path, invoke):
    folder = tmp_path / "dossier été"
    folder.mkdir()
    write_image(folder / "hauteur 1.png", np.full((8, 8), 0.5, np.float32))
    text = '[[bake]]\ncommand = "normal"\ninput = "hauteur 1.png"\noutput = "normale é.png"\n'
    result = invoke("run", recipe(folder, text, "recette ü.toml"), "--depfile", tmp_path / "dep d")
    assert result.exit_code == 0, result.stderr
    assert (folder / "normale é.png").exists()
    assert "normale\\ é.png" in (tmp_path / "dep d").read_text()


def test_run_as_module_subprocess(heights):
    # python -m bakekit_cli is the same program as the console script
    import subprocess
    import sys

    r = recipe(heights, GOOD)
    proc = subprocess.run([sys.executable, "-m", "bakekit_cli", "run", str(r), "--jobs", "2"],
                          capture_output=True, text=True, timeout=120, cwd=os.getcwd())
    assert proc.returncode == 0, proc.stderr
    assert (heights / "n2.exr").exists()


def test_run_max_pixels_reaches_entries(heights, invoke):
    text = '[[bake]]\ncommand = "normal"\ninput = "h0.png"\noutput = "x.png"\n'
    result = invoke("run", recipe(heights, text), "--max-pixels", "100")
    assert_one_line_error(result, 1, 'entry 1', "--max-pixels")
    assert not (heights / "x.png").exists()


def test_string_positional_is_an_input_for_ordering(tmp_path, invoke):
    # preview's SOURCE is a string (a file or a built-in surface name): reading lightvec's output orders it
    from bakekit_cli.main import cli

    if not {"lightvec", "preview"} <= set(cli.list_commands(None)):
        pytest.skip("needs lightvec and preview")
    write_image(tmp_path / "n.png", np.full((8, 8, 3), 0.5, np.float32))
    text = """
[[bake]]
command = "preview"
input = "o/lv.glb"
normal-map = "n.png"
size = 16
output = "o/p.png"

[[bake]]
command = "lightvec"
source = "teapot"
tessellation = 2
light = [1, 2, 3]
output = "o/lv.glb"
"""
    (tmp_path / "o").mkdir()
    result = invoke("run", recipe(tmp_path, text), "--jobs", "2", "--json")
    assert result.exit_code == 0, result.stderr
    assert json.loads(result.stdout)["choices"]["order"] == [2, 1]


def _die_or_succeed(command, argv, cwd):
    if command == "die":
        os._exit(3)  # a worker killed mid-entry (out of memory, say)
    return 0, "", ""


def test_dead_worker_fails_its_entry_not_the_run():
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from bakekit.recipe import Entry, run_entries

    entries = [Entry(1, "a", "ok", [], [], []), Entry(2, "b", "die", [], [], []), Entry(3, "c", "ok", [], [], [])]
    ctx = multiprocessing.get_context("forkserver")
    results = run_entries(entries, os.getcwd(), _die_or_succeed, jobs=2,
                          pool_factory=lambda n: ProcessPoolExecutor(n, mp_context=ctx))
    codes = {r.index: r.exit_code for r in results}
    assert codes[2] == 1 and "died" in results[1].stderr
    assert set(codes) == {1, 2, 3}


def test_an_entry_refused_as_a_usage_error_makes_run_a_usage_error(tmp_path, invoke):
    import numpy as np

    from bakekit.io.images import write_image

    write_image(tmp_path / "h.png", np.zeros((8, 8), np.float32), depth="16")
    (tmp_path / "r.toml").write_text('[[bake]]\ncommand = "normal"\ninput = "h.png"\noutput = "n.png"\n'
                                     'depth = "half"\n')
    result = invoke("run", tmp_path / "r.toml")
    assert result.exit_code == 2 and "PNG cannot store depth half" in result.stderr
    assert not (tmp_path / "n.png").exists()
