"""Real OpenGL as the consumer: bakekit's face files in a GL_TEXTURE_CUBE_MAP (Mesa llvmpipe through EGL).

The faces are written by the real ``bakekit cubemap`` command, read back by the sample consumer
(``samples/gl_cubemap_consumer.py``, OpenImageIO, no bakekit code), uploaded row 0 first and sampled in a
GLSL 330 shader along many directions. The results are compared with the source evaluated directly:

* with NEAREST, the texel GL picks must be the texel whose centre bakekit computed from Table 8.19, so
  GL's value equals bakekit's own nearest lookup bit for bit (face selection exact), and is within the
  nearest-texel error of the analytic environment;
* with LINEAR, GL's value is within the resampling error of the analytic environment (panorama bilinear
  plus face bilinear, each bounded by ``(h_1^2 + h_2^2) M2 / 8``);
* negative controls (rows flipped, faces transposed, +X and -X swapped) give errors many times the
  tolerance, so the comparison would catch each mistake.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from bakekit import conventions as cv
from bakekit import cubemap as cm
from bakekit.encode import srgb_to_linear
from bakekit.io.images import write_image

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "samples"))
import gl_cubemap_consumer as consumer  # noqa: E402

pytestmark = pytest.mark.gl


def env_fn(d):
    d = np.asarray(d, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    # distinct in every channel and every axis, so any mirror or swap shows; second derivatives <= 1
    return np.stack([0.5 + 0.4 * d[..., 0], 0.5 + 0.4 * d[..., 1] + 0.1 * d[..., 2], 0.5 + 0.4 * d[..., 2]], -1)


H, W, N = 128, 256, 64
GRAD = 0.45  # |grad| of each channel


def pano_of(convention):
    xf = (np.arange(W) + 0.5) / W
    yf = (np.arange(H) + 0.5) / H
    return env_fn(cv.latlong_to_direction(xf[None, :], yf[:, None], convention)).astype(np.float32)


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    """Faces baked by the CLI from a float EXR panorama of env_fn, read back as a consumer reads them."""
    from click.testing import CliRunner

    from bakekit_cli.main import cli

    tmp = tmp_path_factory.mktemp("glcube")
    out = {}
    for convention in ("openexr", "mirrored", "x-centre"):
        src = tmp / f"pano_{convention}.exr"
        write_image(src, pano_of(convention), depth="float")
        folder = tmp / f"faces_{convention}"
        r = CliRunner().invoke(cli, ["cubemap", str(src), "-o", str(folder), "--depth", "float", "--size", str(N),
                                     "--pano-convention", convention], catch_exceptions=False)
        assert r.exit_code == 0, r.stderr
        out[convention] = consumer.load_faces(str(folder))
    return out


@pytest.fixture(scope="module")
def directions():
    rng = np.random.default_rng(7)
    d = rng.normal(size=(60000, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def gl_lookup(ctx, faces, d, filter, seamless=False):
    tex = consumer.upload_cube(ctx, faces, filter, seamless)
    try:
        return consumer.sample_directions(ctx, tex, d)[:, :faces.shape[-1]]
    finally:
        tex.release()


def bilinear_bound(h1, h2, m2=1.0):
    return (h1 * h1 + h2 * h2) * m2 / 8


PANO_BILINEAR = bilinear_bound(2 * math.pi / W, math.pi / H)
FACE_BILINEAR = bilinear_bound(2.0 / N, 2.0 / N)  # face texels are at most 2/N radians apart
FACE_NEAREST = GRAD * math.hypot(1.0 / N, 1.0 / N)  # half a texel diagonal, at most sqrt(2)/N radians


def linear_tolerance(d, n=N, seamless=False):
    """Per direction: the bilinear bound inside a face; within half a texel of an edge (one texel, seamless,
    where the taps across the edge are not on the face's grid) GL_CLAMP_TO_EDGE holds the edge texel, so
    the error is that of a nearest lookup."""
    _, s, t = cv.direction_to_cube_face(d)
    edge = np.minimum(np.minimum(s, 1 - s), np.minimum(t, 1 - t)) * n
    near_edge = edge < (1.0 if seamless else 0.5)
    inside = PANO_BILINEAR + FACE_BILINEAR + 1e-4  # + GL's 8-bit filter weights on llvmpipe
    return np.where(near_edge, inside + FACE_NEAREST, inside)[:, None]


def as_gl_sees_it(d):
    return np.asarray(d, dtype=np.float32).astype(np.float64)  # GL gets float32 directions


def test_nearest_face_selection_is_exact(gl_context, baked, directions):
    faces = baked["openexr"]
    got = gl_lookup(gl_context, faces, directions, "nearest")
    d32 = as_gl_sees_it(directions)
    mine = cm.sample_cube(faces, d32, "nearest")
    face, s, t = cv.direction_to_cube_face(d32)
    assert (face == cv.direction_to_cube_face(directions)[0]).all()
    differ = np.any(got != mine, axis=1)
    # the same texel, bit for bit, except where s N or t N is within float32 rounding of a texel boundary
    # (GL divides in float32): measured here, 1 direction in 60000, 1.3e-6 texels from the boundary
    boundary = np.minimum(np.abs(s * N - np.round(s * N)), np.abs(t * N - np.round(t * N)))
    assert (boundary[differ] < 1e-4).all()
    assert differ.sum() <= 3
    assert np.abs(got - env_fn(directions)).max() <= FACE_NEAREST + PANO_BILINEAR + 1e-5


@pytest.mark.parametrize("convention", ["openexr", "mirrored", "x-centre"])
def test_linear_matches_the_environment_within_resampling_error(gl_context, baked, directions, convention):
    faces = baked[convention]
    got = gl_lookup(gl_context, faces, directions, "linear")
    # against the analytic environment
    err = np.abs(got - env_fn(directions))
    tol = linear_tolerance(directions)
    assert (err <= tol).all(), (err.max(), (err - tol).max())
    inside = tol[:, 0] < tol.max()
    assert err[inside].max() <= PANO_BILINEAR + FACE_BILINEAR + 1e-4
    # against the panorama sampled by its own convention
    pano = pano_of(convention)
    err_pano = np.abs(got - cm.sample_latlong(pano, directions, "bilinear", convention))
    assert (err_pano <= linear_tolerance(directions) + PANO_BILINEAR).all()
    # bakekit's own GL_LINEAR model agrees with GL
    assert np.abs(got - cm.sample_cube(faces, directions, "bilinear")).max() < 1e-4


def test_seamless_matches_bakekits_seamless_model(gl_context, baked, directions):
    faces = baked["openexr"]
    got = gl_lookup(gl_context, faces, directions, "linear", seamless=True)
    assert np.abs(got - cm.sample_cube(faces, directions, "bilinear", seamless=True)).max() < 1e-4
    assert (np.abs(got - env_fn(directions)) <= linear_tolerance(directions, seamless=True)).all()


@pytest.mark.parametrize("mistake", ["rows flipped", "faces transposed", "+X and -X swapped", "mirrored panorama"])
def test_negative_controls_are_caught(gl_context, baked, directions, mistake):
    faces = baked["openexr"].copy()
    if mistake == "rows flipped":
        faces = faces[:, ::-1].copy()
    elif mistake == "faces transposed":
        faces = faces.transpose(0, 2, 1, 3).copy()
    elif mistake == "+X and -X swapped":
        faces = faces[[1, 0, 2, 3, 4, 5]].copy()
    else:  # an OpenEXR-convention panorama read as if it were cmft's mirrored one
        faces = cm.environment_to_faces(cm.Environment("latlong", pano_of("openexr"), "mirrored"), N)
    got = gl_lookup(gl_context, faces, directions, "linear")
    err = np.abs(got - env_fn(directions)).max()
    tol = PANO_BILINEAR + FACE_BILINEAR + 1e-4 + FACE_NEAREST
    assert err > 20 * tol, (mistake, err, tol)


def test_edge_and_corner_directions_pick_the_same_texel(gl_context, baked):
    import itertools

    values = [-1, -0.5, 0, 0.5, 1]
    d = np.array([v for v in itertools.product(values, repeat=3) if max(abs(x) for x in v) == 1], float)
    faces = baked["openexr"]
    got = gl_lookup(gl_context, faces, d, "nearest")
    np.testing.assert_array_equal(got, cm.sample_cube(faces, d, "nearest"))  # ties: z, then y, then x
    lin = gl_lookup(gl_context, faces, d, "linear")
    assert (np.abs(lin - env_fn(d)) <= linear_tolerance(d)).all()


@pytest.mark.parametrize("n", [1, 2])
def test_tiny_faces_in_gl(gl_context, tmp_path, n, directions):
    src = tmp_path / "p.exr"
    write_image(src, pano_of("openexr"), depth="float")
    from click.testing import CliRunner

    from bakekit_cli.main import cli

    r = CliRunner().invoke(cli, ["cubemap", str(src), "-o", str(tmp_path / "f"), "--size", str(n), "--depth", "float"])
    assert r.exit_code == 0, r.stderr
    faces = consumer.load_faces(str(tmp_path / "f"))
    assert faces.shape == (6, n, n, 3)
    for filt, mine in (("nearest", "nearest"), ("linear", "bilinear")):
        got = gl_lookup(gl_context, faces, directions[:5000], filt)
        assert np.abs(got - cm.sample_cube(faces, directions[:5000], mine)).max() < 1e-4


def test_reflective_torus_renders_the_cube(gl_context, baked):
    # a constant cube reflects as that constant everywhere on the torus; the real cube gives a varied picture
    const = np.full((6, 4, 4, 3), 0.25, np.float32)
    tex = consumer.upload_cube(gl_context, const)
    img = consumer.render_reflective_torus(gl_context, tex, 96)
    tex.release()
    covered = img.sum(axis=-1) > 0
    assert 0.2 < covered.mean() < 0.8
    np.testing.assert_allclose(img[covered], 0.25, atol=1e-6)
    tex = consumer.upload_cube(gl_context, baked["openexr"])
    img = consumer.render_reflective_torus(gl_context, tex, 96)
    tex.release()
    assert np.ptp(img[img.sum(-1) > 0], axis=0).min() > 0.3


def test_srgb_png_faces_decode_in_gl(gl_context, tmp_path, directions):
    """8-bit PNG faces are sRGB-encoded colours: uploaded as GL_SRGB8, GL's lookups return the linear
    environment within one 8-bit sRGB step, measured in linear light, plus the resampling error."""
    from click.testing import CliRunner

    from bakekit_cli.main import cli

    src = tmp_path / "p.exr"
    write_image(src, pano_of("openexr"), depth="float")
    folder = tmp_path / "png"
    r = CliRunner().invoke(cli, ["cubemap", str(src), "-o", str(folder), "--format", "png", "--size", str(N)])
    assert r.exit_code == 0, r.stderr
    import OpenImageIO as oiio

    assert oiio.ImageInput.open(str(folder / "posx.png")).spec().format == oiio.TypeDesc("uint8")
    faces = consumer.load_faces(str(folder))  # stored values in [0, 1]
    data = np.clip(np.round(faces * 255), 0, 255).astype(np.uint8)
    GL_SRGB8 = 0x8C41
    tex = gl_context.texture_cube((N, N), 3, data.tobytes(), internal_format=GL_SRGB8)
    tex.filter = (0x2601, 0x2601)  # LINEAR
    try:
        got = consumer.sample_directions(gl_context, tex, directions)[:, :3]
    finally:
        tex.release()
    # the largest linear step between 8-bit sRGB codes up to the environment's largest value (0.95 = code 249):
    # rounding errs by half a step, GL's 8-bit sRGB decode and filter weights by less than the other half
    step = float(np.max(np.diff(srgb_to_linear(np.arange(256, dtype=np.float32) / 255)[:251])))
    err = np.abs(got - env_fn(directions))
    assert (err <= linear_tolerance(directions) + step).all(), err.max()
    # and the same files read with --linear-style raw values are visibly wrong (the transfer matters)
    assert np.abs(faces - np.stack([env_fn(cv.face_directions(k, N)) for k in range(6)])).max() > 0.1
