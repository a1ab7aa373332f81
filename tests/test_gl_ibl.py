"""Real OpenGL as the consumer of ``bakekit ibl``: the specular chain as one mipmapped GL_TEXTURE_CUBE_MAP.

The set is baked by the real command, read back by the sample consumer (``samples/gl_ibl_consumer.py``,
OpenImageIO and moderngl, no bakekit code), uploaded level by level (row 0 first) into one cube texture
with GL_TEXTURE_MAX_LEVEL = levels - 1, trilinear and seamless, and sampled with ``textureLod(cube, R, k)``:

* at integer k, GL's value is level k sampled bilinearly (seamless) along R, as bakekit's own model of
  GL_LINEAR computes it from the CPU arrays, to GL's filter precision;
* between levels GL blends the two neighbours linearly (trilinear), so lod k + 0.5 is their mean;
* a negative control: the faces of one level uploaded in the wrong order differ by far more.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from bakekit import cubemap as cm
from bakekit.io.images import write_image

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "samples"))
import gl_ibl_consumer as consumer  # noqa: E402
from test_ibl import sun_panorama  # noqa: E402

pytestmark = pytest.mark.gl


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    from click.testing import CliRunner

    from bakekit_cli.main import cli

    tmp = tmp_path_factory.mktemp("glibl")
    src = tmp / "sun.exr"
    write_image(src, sun_panorama(128, 64, ratio=50.0), depth="float")
    out = tmp / "ibl"
    r = CliRunner().invoke(cli, ["ibl", str(src), "-o", str(out), "--size", "32", "--min-size", "4",
                                 "--irradiance-size", "8", "--lut-size", "16", "--depth", "float", "--quiet"],
                           catch_exceptions=False)
    assert r.exit_code == 0, r.stderr
    return consumer.load_ibl(str(out))


@pytest.fixture(scope="module")
def directions():
    rng = np.random.default_rng(11)
    d = rng.normal(size=(20000, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _relative(a, b):
    return np.abs(a - b) / (np.abs(b) + 1e-3 * np.abs(b).max())


def test_texture_lod_reads_each_cpu_level(gl_context, baked, directions):
    levels = baked["specular"]
    assert [lv.shape[1] for lv in levels] == [32, 16, 8, 4]
    tex = consumer.upload_mip_cube(gl_context, levels)
    try:
        for k, faces in enumerate(levels):
            got = consumer.sample_lod(gl_context, tex, directions, float(k))[:, :3]
            cpu = cm.sample_cube(faces, directions, "bilinear", seamless=True)
            # llvmpipe filters with 8-bit weights: within 1 % of the local value (and of the level's range)
            assert (_relative(got, cpu) < 0.01).all(), (k, _relative(got, cpu).max())
            # and the levels do differ: level k is not level k - 1
            if k:
                prev = cm.sample_cube(levels[k - 1], directions, "bilinear", seamless=True)
                assert _relative(got, prev).max() > 0.05
        # trilinear: halfway between levels 1 and 2 is their mean
        mid = consumer.sample_lod(gl_context, tex, directions, 1.5)[:, :3]
        mean = 0.5 * (cm.sample_cube(levels[1], directions, "bilinear", seamless=True)
                      + cm.sample_cube(levels[2], directions, "bilinear", seamless=True))
        assert (_relative(mid, mean) < 0.01).all()
    finally:
        tex.release()


def test_wrong_face_order_is_caught(gl_context, baked, directions):
    levels = [lv.copy() for lv in baked["specular"]]
    levels[2] = levels[2][[1, 0, 2, 3, 4, 5]]  # +X and -X swapped on level 2
    tex = consumer.upload_mip_cube(gl_context, levels)
    try:
        got = consumer.sample_lod(gl_context, tex, directions, 2.0)[:, :3]
    finally:
        tex.release()
    cpu = cm.sample_cube(baked["specular"][2], directions, "bilinear", seamless=True)
    assert _relative(got, cpu).max() > 0.1


def test_spheres_render_with_the_split_sum(gl_context, baked):
    img = consumer.render_spheres(gl_context, baked, width=240, height=80, count=6)
    assert img.shape == (80, 240, 3) and np.isfinite(img).all()
    # the gold row: a mirror sphere (r = 0) shows the environment's detail, the roughest one is smooth.
    # Sphere c of the top row is centred at x = 1.25 (c - 2.5), y = 0.65, seen from z = 9 with tan = 0.25 p.
    def patch(c):
        px = (1.25 * (c - 2.5)) / (9 * 0.25 * 3)
        py = 0.65 / (9 * 0.25)
        col, row = int((px + 1) / 2 * 240), int((1 - (py + 1) / 2) * 80)
        return ibl_luminance(img[row - 4:row + 5, col - 4:col + 5])

    assert np.std(patch(0)) > 3 * np.std(patch(5))


def ibl_luminance(rgb):
    return rgb @ np.array([0.2126, 0.7152, 0.0722])
