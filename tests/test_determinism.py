"""Determinism: every command run twice gives the same bytes in every file it writes, and a recipe gives
the same bytes with --jobs 1 and --jobs 2.

The two runs are separate processes with different ``PYTHONHASHSEED`` values, so set or dict ordering,
time stamps, thread scheduling or temporary names leaking into an output would show here.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_hostile import available_commands, make_height, make_mesh, make_normal_map, make_panorama

# command -> (inputs to make, argv with {d} the folder); every file under out/ is compared
RUNS = {
    "normal": (["height.png"], ["{d}/height.png", "-o", "{d}/out/n.png", "--strength", "3"]),
    "normal-exr": (["height.png"], ["{d}/height.png", "-o", "{d}/out/n.exr", "--method", "spectral",
                                    "--depth", "float", "--layout", "rg"]),
    "bump": ([], ["--surface", "torus", "--bump", "0.02*sin(12*tau*u)*cos(3*tau*v)", "--size", "32", "-o",
                  "{d}/out/b.png", "--mesh", "{d}/out/b.glb", "--height-out", "{d}/out/h.exr"]),
    "compare": (["normalmap.png", "height.png"], ["{d}/normalmap.png", "{d}/other.png", "--heatmap",
                                                  "{d}/out/heat.png"]),
    "cubemap": (["pano.png"], ["{d}/pano.png", "--from", "latlong", "-o", "{d}/out/cube", "--size", "16"]),
    "cubemap-cross": (["pano.png"], ["{d}/pano.png", "--from", "latlong", "--to", "hcross", "-o",
                                     "{d}/out/cross.exr", "--size", "8", "--filter", "area"]),
    "lightvec": (["mesh.glb"], ["{d}/mesh.glb", "--light", "1,2,3", "-o", "{d}/out/lv.glb", "--texture",
                                "{d}/out/lv.png", "--size", "32"]),
    "preview": (["normalmap.png"], ["teapot", "--tessellation", "2", "--normal-map", "{d}/normalmap.png", "--light",
                                    "1,2,3", "--size", "24", "-o", "{d}/out/p.png"]),
    "mesh": (["mesh.glb"], ["{d}/mesh.glb", "{d}/mesh.glb", "-o", "{d}/out/m.png", "--size", "32",
                            "--miss-mask", "{d}/out/miss.png", "--low-out", "{d}/out/low.glb"]),
}
MAKERS = {"height.png": make_height, "normalmap.png": make_normal_map, "pano.png": make_panorama,
          "mesh.glb": make_mesh}


def bakekit(args, seed: int, cwd=None):
    env = dict(os.environ, PYTHONHASHSEED=str(seed))
    return subprocess.run([sys.executable, "-m", "bakekit_cli", *map(str, args)], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def tree_bytes(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("name", list(RUNS))
def test_command_twice_same_bytes(tmp_path, name):
    command = name.split("-")[0]
    if command not in available_commands():
        pytest.skip(f"bakekit {command} has not landed yet")
    makes, argv = RUNS[name]
    for m in makes:
        MAKERS[m](tmp_path / m)
    if command == "compare":
        n = np.full((32, 32, 3), 0.5, np.float32)
        n[..., 2] = 1.0
        n[4:9, 3:20, 0] = 0.6
        from bakekit.io.images import write_image

        write_image(tmp_path / "other.png", n)
    args = [a.format(d=tmp_path) for a in argv]
    results = []
    for seed in (1, 2):
        out = tmp_path / "out"
        if out.exists():
            import shutil

            shutil.rmtree(out)
        out.mkdir()
        proc = bakekit([command, *args], seed)
        assert proc.returncode == 0, proc.stderr
        results.append(tree_bytes(out))
    assert results[0], "wrote nothing"
    assert list(results[0]) == list(results[1])
    for key in results[0]:
        assert results[0][key] == results[1][key], f"{name}: {key} differs between two runs"


def test_recipe_jobs_1_and_2_same_bytes(tmp_path):
    have = available_commands()
    make_height(tmp_path / "h.png")
    make_panorama(tmp_path / "pano.png")
    entries = []
    for i, strength in enumerate((1, 2, 4, 8)):
        entries.append(f'[[bake]]\ncommand = "normal"\ninput = "h.png"\noutput = "OUT/n{i}.png"\n'
                       f'strength = {strength}\nmethod = "{("central", "sobel", "scharr", "central4")[i]}"\n')
    entries.append('[[bake]]\ncommand = "compare"\na = "OUT/n0.png"\nb = "OUT/n3.png"\nheatmap = "OUT/heat.png"\n')
    if "cubemap" in have:
        entries.append('[[bake]]\ncommand = "cubemap"\ninput = "pano.png"\nfrom = "latlong"\noutput = "OUT/cube"\n'
                       'size = 8\n')
    if "bump" in have:
        entries.append('[[bake]]\ncommand = "bump"\nsurface = "sphere"\nbump = "0.01*sin(8*tau*u)"\nsize = 16\n'
                       'output = "OUT/bump.png"\n')
    trees = []
    for jobs in (1, 2):
        out = f"out{jobs}"
        (tmp_path / out).mkdir()
        (tmp_path / f"r{jobs}.toml").write_text("\n".join(e.replace("OUT/", f"{out}/") for e in entries))
        proc = bakekit(["run", f"r{jobs}.toml", "--jobs", str(jobs)], seed=jobs, cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
        trees.append(tree_bytes(tmp_path / out))
    assert len(trees[0]) >= 6
    assert trees[0].keys() == trees[1].keys()
    for key in trees[0]:
        assert trees[0][key] == trees[1][key], key
