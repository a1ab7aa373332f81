"""The samples' asset Makefile: depfiles make re-bakes incremental; the regression target passes and can fail."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SAMPLES = Path(__file__).resolve().parent.parent / "samples"


def _bakekit() -> str:
    exe = Path(sys.executable).with_name("bakekit")
    if not exe.exists():
        pytest.fail(f"the bakekit console script is not installed beside {sys.executable}")
    return str(exe)


def _make(folder, *targets, check=True):
    args = ["make", "--no-print-directory", "-C", str(folder), f"BAKEKIT={_bakekit()}", f"PYTHON={sys.executable}",
            *targets]
    return subprocess.run(args, capture_output=True, text=True, check=check, timeout=300)


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    if shutil.which("make") is None:
        pytest.fail("make is needed by the samples and is not installed")
    folder = tmp_path_factory.mktemp("samples") / "samples with space"
    shutil.copytree(SAMPLES, folder, ignore=shutil.ignore_patterns("out"))
    _make(folder, "-j2", "all")
    return folder


def test_second_make_has_nothing_to_do(baked):
    assert _make(baked, "-q", "all", check=False).returncode == 0


def test_changing_an_input_rebakes_only_what_read_it(baked):
    height = baked / "rivets-height.png"
    import time

    now = time.time()
    for path in baked.rglob("*"):  # sources two hours old, bakes an hour old, the height map edited since
        age = 3600 if "out" in path.relative_to(baked).parts else 7200
        os.utime(path, (now - age, now - age))
    os.utime(height, (now - 60, now - 60))
    dry = _make(baked, "-n", "all").stdout
    assert "rivets-height.png" in dry
    commands = {line.split()[1] for line in dry.splitlines() if len(line.split()) > 1 and line.split()[0].endswith("bakekit")}
    assert "normal rivets-height.png" in dry and commands == {"normal"}, dry  # the words, not the venv's path
    _make(baked, "all")
    assert _make(baked, "-q", "all", check=False).returncode == 0


def test_depfiles_name_what_each_bake_read(baked):
    dep = (baked / "out" / ".deps" / "dot3_quad.png.d").read_text()
    target, inputs = dep.split(":", 1)
    assert target.strip().endswith("out/dot3_quad.png")
    for name in ("quad_lv.glb", "bricks_normal.png", "bricks_color.png"):
        assert name in inputs


def test_regression_target_passes_and_catches_a_change(baked, tmp_path):
    result = _make(baked, "regress", f"SCRATCH={tmp_path / 'a'}")
    assert "every bake matches its reference" in result.stdout
    # a reference that no longer matches (as if the convention changed): green flipped
    from bakekit.io.images import read_image, write_image

    ref = baked / "reference" / "rivets-normal.png"
    img = read_image(ref)
    img.pixels[..., 1] = 1.0 - img.pixels[..., 1]
    write_image(ref, img.pixels)
    failed = _make(baked, "regress", f"SCRATCH={tmp_path / 'b'}", check=False)
    assert failed.returncode != 0
    assert "FAIL" in failed.stderr + failed.stdout
