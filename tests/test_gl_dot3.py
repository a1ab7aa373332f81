"""Real OpenGL as the consumer: bakekit's files drawn by samples/gl_dot3_consumer.py on Mesa llvmpipe.

Each scene is baked with the real commands (``bakekit normal`` for the bricks, ``bakekit lightvec`` for the
light vectors), drawn by the GLSL consumer from the files alone, and rendered by ``bakekit preview`` from
the same files. Over the pixels both cover, the two agree to 1/255 on at least 99.9 % of the pixels (the
rest are texel-boundary and depth ties). Negative controls make the three classic mistakes in the upload
(a flipped green channel, a transposed map, the file's top row uploaded first) and assert each is seen.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "samples"))

import gl_dot3_consumer as consumer  # noqa: E402

pytestmark = pytest.mark.gl

SIZE = 160
QUAD_VIEW = dict(eye=(0.9, -1.4, 2.2), target=(0.0, 0.0, 0.0), fov=50.0)
TEAPOT_VIEW = dict(eye=(3.5, 3.0, 7.0), target=(0.2, 0.0, 0.0), fov=42.0)


def _cli(*args):
    from bakekit_cli.main import cli

    result = CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == 0, (args, result.stdout, result.stderr)
    return result


def _quad_mesh():
    """A tilted 2 x 2 grid quad in the z = 0 plane, UVs repeating twice (tests GL_REPEAT), analytic tangents."""
    from bakekit.io.meshes import MeshData

    g = np.linspace(-1.0, 1.0, 3)
    x, y = np.meshgrid(g, g, indexing="xy")
    positions = np.column_stack([x.ravel(), y.ravel(), np.zeros(9)])
    uvs = np.column_stack([(x.ravel() + 1.0), (y.ravel() + 1.0)])  # 0..2: two repeats
    faces = []
    for r in range(2):
        for c in range(2):
            a = r * 3 + c
            faces += [[a, a + 1, a + 4], [a, a + 4, a + 3]]
    normals = np.tile([0.0, 0.0, 1.0], (9, 1))
    tangents = np.tile([1.0, 0.0, 0.0, 1.0], (9, 1))
    return MeshData(positions=positions, faces=np.array(faces), normals=normals, uvs=uvs, tangents=tangents)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Bricks (height, colour, normal map from `bakekit normal`) and light-vector meshes from `bakekit lightvec`."""
    from bakekit.io.meshes import write_mesh

    import make_bricks

    d = tmp_path_factory.mktemp("gl_dot3")
    assert make_bricks.main([str(d), "--size", "64"]) == 0
    _cli("normal", d / "bricks_height.png", "-o", d / "bricks_normal.png", "--strength", "4", "--edges", "wrap")
    write_mesh(d / "quad.glb", _quad_mesh())
    _cli("lightvec", d / "quad.glb", "--light", "0.4,0.3,0.7", "-o", d / "quad_lv.glb")
    _cli("lightvec", d / "quad.glb", "--light", "0.4,0.3,0.7", "-o", d / "quad_lv.ply")
    _cli("lightvec", "teapot", "--tessellation", "6", "--light", "4,6,5", "-o", d / "teapot_lv.glb",
         "--texture", d / "teapot_light.png", "--size", "128")
    return d


def _preview(d, mesh, view, *extra):
    out = d / f"preview_{abs(hash((str(mesh), extra)))}.png"
    _cli("preview", mesh, "-o", out, "--size", SIZE, "--alpha", "--eye", ",".join(map(str, view["eye"])),
         "--target", ",".join(map(str, view["target"])), "--fov", view["fov"], *extra)
    from PIL import Image

    with Image.open(out) as im:
        rgba = np.asarray(im.convert("RGBA"))
    return rgba[..., :3], rgba[..., 3] > 127


def _gl(ctx, d, mesh, view, normal_map="bricks_normal.png", color="bricks_color.png", **options):
    nm = consumer.read_png(d / normal_map) if isinstance(normal_map, str) else normal_map
    cm = consumer.read_png(d / color) if isinstance(color, str) else color
    return consumer.render(ctx, consumer.read_mesh(d / mesh), nm, cm, size=(SIZE, SIZE), **view, **options)


def _agreement(a, a_cov, b, b_cov):
    """Fraction of the commonly covered pixels within 1/255 in every channel, and how many there are."""
    both = a_cov & b_cov
    diff = np.abs(a.astype(np.int32) - b.astype(np.int32)).max(axis=2)[both]
    return float(np.mean(diff <= 1)), int(both.sum())


CASES = [
    # (mesh, view, preview options, consumer options)
    ("quad_lv.glb", QUAD_VIEW, ("--filter", "nearest"), dict(filter="nearest")),
    ("quad_lv.glb", QUAD_VIEW, ("--filter", "bilinear"), dict(filter="linear")),
    ("quad_lv.ply", QUAD_VIEW, ("--filter", "bilinear"), dict(filter="linear")),
    ("quad_lv.glb", QUAD_VIEW, ("--texenv", "decal"), dict(filter="linear", texenv="decal")),
    ("quad_lv.glb", QUAD_VIEW, ("--program", "cg", "--ambient", "0.1,0.05,0.0"),
     dict(filter="linear", program="cg", ambient=(0.1, 0.05, 0.0))),
    ("quad_lv.glb", QUAD_VIEW, ("--light", "0.4,0.3,0.7", "--light-vectors", "pixel"),
     dict(filter="linear", per_pixel_light=True, light=(0.4, 0.3, 0.7))),
    ("teapot_lv.glb", TEAPOT_VIEW, ("--filter", "nearest"), dict(filter="nearest")),
    ("teapot_lv.glb", TEAPOT_VIEW, ("--filter", "bilinear", "--program", "cg"), dict(filter="linear", program="cg")),
    ("teapot_lv.glb", TEAPOT_VIEW, ("--filter", "bilinear", "--light-texture", "LIGHT_TEXTURE"),
     dict(filter="linear", light_texture="teapot_light.png")),
]


@pytest.mark.parametrize("mesh, view, preview_options, gl_options", CASES,
                         ids=["quad-nearest", "quad-linear", "quad-ply", "quad-decal", "quad-cg", "quad-per-pixel",
                              "teapot-nearest", "teapot-cg", "teapot-light-texture"])
def test_preview_matches_opengl(gl_context, files, mesh, view, preview_options, gl_options):
    preview_options = [files / "teapot_light.png" if o == "LIGHT_TEXTURE" else o for o in preview_options]
    if "light_texture" in gl_options:
        gl_options = {**gl_options, "light_texture": consumer.read_png(files / gl_options["light_texture"])}
    cpu, cpu_cov = _preview(files, files / mesh, view, "--normal-map", files / "bricks_normal.png",
                            "--color", files / "bricks_color.png", *preview_options)
    gl, gl_cov = _gl(gl_context, files, mesh, view, **gl_options)
    fraction, count = _agreement(cpu, cpu_cov, gl, gl_cov)
    assert count > 0.15 * SIZE * SIZE  # the scene fills a good part of the frame
    # coverage agrees except along silhouettes (GL's edge rules against the float64 ray)
    assert np.mean(cpu_cov != gl_cov) < 0.01
    assert fraction >= 0.999, fraction


@pytest.fixture(scope="module")
def reference(files):
    """The preview of the quad with bricks, linear filtering: what a correct upload must show."""
    return _preview(files, files / "quad_lv.glb", QUAD_VIEW, "--normal-map", files / "bricks_normal.png",
                    "--color", files / "bricks_color.png", "--filter", "bilinear")


def _assert_caught(reference, gl_result):
    """A mistake is caught: far more than 0.1 % of the pixels are off, and by far more than 1/255."""
    fraction, _ = _agreement(*reference, *gl_result)
    assert fraction < 0.9, fraction  # a correct upload gives >= 0.999
    both = reference[1] & gl_result[1]
    worst = np.abs(reference[0].astype(np.int32) - gl_result[0].astype(np.int32)).max(axis=2)[both].max()
    assert worst >= 40, worst


def test_control_flipped_green_is_caught(gl_context, files, reference):
    nm = consumer.read_png(files / "bricks_normal.png").copy()
    nm[..., 1] = 255 - nm[..., 1]  # DirectX's Y- normal map fed to an OpenGL consumer
    _assert_caught(reference, _gl(gl_context, files, "quad_lv.glb", QUAD_VIEW, normal_map=nm, filter="linear"))


def test_control_transposed_map_is_caught(gl_context, files, reference):
    nm = np.ascontiguousarray(consumer.read_png(files / "bricks_normal.png").transpose(1, 0, 2))
    _assert_caught(reference, _gl(gl_context, files, "quad_lv.glb", QUAD_VIEW, normal_map=nm, filter="linear"))


def test_control_v_flip_in_upload_is_caught(gl_context, files, reference):
    _assert_caught(reference, _gl(gl_context, files, "quad_lv.glb", QUAD_VIEW, filter="linear", flip_upload=False))


def test_control_correct_upload_passes_the_same_check(gl_context, files, reference):
    fraction, _ = _agreement(*reference, *_gl(gl_context, files, "quad_lv.glb", QUAD_VIEW, filter="linear"))
    assert fraction >= 0.999


# --- environment mapping: a mirror teapot reflecting `bakekit cubemap` faces ----------------------------------

@pytest.fixture(scope="module")
def cube(files):
    """Six 8-bit faces from `bakekit cubemap` of a panorama whose colours differ along every axis."""
    from bakekit.conventions import latlong_to_direction
    from bakekit.io.images import write_image

    w, h = 256, 128
    d = latlong_to_direction(((np.arange(w) + 0.5) / w)[None, :], ((np.arange(h) + 0.5) / h)[:, None])
    pano = np.clip(0.5 + 0.45 * d, 0.0, 1.0)
    pano[..., 1] *= 0.6 + 0.4 * (np.sin(12.0 * d[..., 0]) > 0)  # stripes, so rotations and flips show
    write_image(files / "pano.png", pano.astype(np.float32), colorspace="srgb")
    _cli("cubemap", files / "pano.png", "--from", "latlong", "-o", files / "cube", "--size", 48)
    return files / "cube"


@pytest.mark.parametrize("filter_, space, reflect", [("nearest", "world", "pixel"), ("linear", "world", "pixel"),
                                                     ("linear", "eye", "pixel"), ("linear", "eye", "vertex")])
def test_mirror_teapot_matches_opengl(gl_context, files, cube, filter_, space, reflect):
    cpu, cpu_cov = _preview(files, files / "teapot_lv.glb", TEAPOT_VIEW, "--envmap", cube,
                            "--filter", {"linear": "bilinear"}.get(filter_, filter_),
                            "--envmap-space", space, "--reflect", reflect)
    gl, gl_cov = consumer.render(gl_context, consumer.read_mesh(files / "teapot_lv.glb"), size=(SIZE, SIZE),
                                 envmap=consumer.read_cube_faces(cube), filter=filter_, envmap_space=space,
                                 reflect=reflect, **TEAPOT_VIEW)
    fraction, count = _agreement(cpu, cpu_cov, gl, gl_cov)
    assert count > 0.15 * SIZE * SIZE
    assert fraction >= 0.999, fraction


@pytest.mark.parametrize("mistake", ["rows-flipped", "x-faces-swapped", "faces-transposed"])
def test_mirror_controls_are_caught(gl_context, files, cube, mistake):
    cpu = _preview(files, files / "teapot_lv.glb", TEAPOT_VIEW, "--envmap", cube, "--filter", "bilinear")
    faces = consumer.read_cube_faces(cube)
    if mistake == "rows-flipped":
        faces = faces[:, ::-1]
    elif mistake == "x-faces-swapped":
        faces = faces[[1, 0, 2, 3, 4, 5]]
    else:
        faces = faces.transpose(0, 2, 1, 3)
    gl = consumer.render(gl_context, consumer.read_mesh(files / "teapot_lv.glb"), size=(SIZE, SIZE),
                         envmap=np.ascontiguousarray(faces), filter="linear", **TEAPOT_VIEW)
    _assert_caught(cpu, gl)
