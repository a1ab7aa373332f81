"""The CPU renderer: camera, ray casting, GL texture sampling, the teapot, and `bakekit preview` end to end."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bakekit import preview
from bakekit.errors import MeshError, OptionError
from bakekit.preview import Camera, RayCaster, render, sample_texture
from bakekit.raycast import interpolate
from conftest import assert_one_line_error


def _quad(z=0.0, extent=1.0):
    positions = np.array([[-extent, -extent, z], [extent, -extent, z], [extent, extent, z], [-extent, extent, z]])
    return {
        "positions": positions,
        "faces": np.array([[0, 1, 2], [0, 2, 3]]),
        "normals": np.tile([0.0, 0.0, 1.0], (4, 1)),
        "uvs": (positions[:, :2] + extent) / (2 * extent),
        "tangents": np.tile([1.0, 0.0, 0.0, 1.0], (4, 1)),
    }


# --- camera --------------------------------------------------------------------------------------------

def test_camera_rays_hit_pixel_centres_under_gl_projection():
    cam = Camera(eye=(1.0, 2.0, 5.0), target=(0.2, -0.1, 0.0), up=(0.0, 1.0, 0.0), fov=50.0, width=8, height=6)
    eye, d = cam.rays()
    points = eye + 3.0 * d  # any point along each ray
    clip = (cam.projection_matrix(0.1, 100.0) @ cam.view_matrix() @ np.column_stack([points, np.ones(len(d))]).T).T
    ndc = clip[:, :2] / clip[:, 3:4]
    col = (ndc[:, 0] + 1) / 2 * cam.width - 0.5
    row_from_bottom = (ndc[:, 1] + 1) / 2 * cam.height - 0.5
    rows, cols = np.divmod(np.arange(len(d)), cam.width)
    np.testing.assert_allclose(col, cols, atol=1e-9)
    np.testing.assert_allclose(row_from_bottom, cam.height - 1 - rows, atol=1e-9)  # row 0 is the top


def test_camera_centre_ray_looks_at_the_target():
    cam = Camera(eye=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0), width=3, height=3)
    _, d = cam.rays()
    np.testing.assert_allclose(d[4], [0.0, 0.0, -1.0], atol=1e-15)


@pytest.mark.parametrize("kwargs, option", [
    ({"fov": 0.0}, "fov"), ({"fov": 180.0}, "fov"), ({"target": (0.0, 0.0, 5.0)}, "target"),
    ({"up": (0.0, 0.0, 1.0)}, "up"), ({"width": 0}, "size"),
])
def test_camera_rejects_impossible_views(kwargs, option):
    with pytest.raises(OptionError, match=f"^{option}: "):
        Camera(eye=(0.0, 0.0, 5.0), **kwargs)


# --- ray casting ------------------------------------------------------------------------------------------

def test_raycaster_barycentrics_are_exact():
    q = _quad()
    caster = RayCaster(q["positions"], q["faces"])
    origins = np.array([[0.5, -0.25, 3.0], [-0.3, 0.6, 3.0], [5.0, 5.0, 3.0]])
    hits = caster.first_hits(origins, np.tile([0.0, 0.0, -1.0], (3, 1)))
    assert list(hits.hit) == [True, True, False]
    p = interpolate(q["positions"], q["faces"], hits.face[:2], hits.bary[:2])
    np.testing.assert_allclose(p, [[0.5, -0.25, 0.0], [-0.3, 0.6, 0.0]], atol=1e-12)
    np.testing.assert_allclose(hits.distance[:2], 3.0, atol=1e-12)
    assert np.isinf(hits.distance[2]) and hits.face[2] == -1


def test_raycaster_keeps_precision_far_from_the_origin():
    q = _quad()
    offset = np.array([1e5, -2e5, 3e5])
    caster = RayCaster(q["positions"] + offset, q["faces"])
    hits = caster.first_hits(offset + [0.123, 0.456, 2.0], np.array([[0.0, 0.0, -1.0]]))
    p = interpolate(q["positions"] + offset, q["faces"], hits.face, hits.bary)
    np.testing.assert_allclose(p[0] - offset, [0.123, 0.456, 0.0], atol=1e-9)


def test_raycaster_refuses_an_empty_mesh():
    with pytest.raises(MeshError):
        RayCaster(np.zeros((3, 3)), np.zeros((0, 3), dtype=int))


# --- textures as GL samples them --------------------------------------------------------------------------

def test_nearest_and_linear_at_texel_centres_return_the_texel(rng):
    img = rng.random((5, 7, 3)).astype(np.float32)
    r, c = np.meshgrid(np.arange(5), np.arange(7), indexing="ij")
    uv = np.column_stack([((c + 0.5) / 7).ravel(), (1 - (r + 0.5) / 5).ravel()])  # §1 texel centres
    for filt in ("nearest", "linear"):
        np.testing.assert_allclose(sample_texture(img, uv, filt), img.reshape(-1, 3), atol=1e-6)


def test_v_up_means_the_top_row_is_near_v_equal_one():
    img = np.zeros((4, 4, 1), dtype=np.float32)
    img[0] = 1.0  # the file's top row
    assert sample_texture(img, np.array([[0.5, 0.99]]), "nearest")[0, 0] == 1.0
    assert sample_texture(img, np.array([[0.5, 0.01]]), "nearest")[0, 0] == 0.0


def test_linear_halfway_and_repeat():
    img = np.array([[[0.0], [1.0]]], dtype=np.float32)  # 1 x 2
    np.testing.assert_allclose(sample_texture(img, np.array([[0.5, 0.5]]), "linear", unorm8=False), [[0.5]])
    # u = 0 lies halfway between texel 1 (wrapped) and texel 0
    np.testing.assert_allclose(sample_texture(img, np.array([[0.0, 0.5]]), "linear", unorm8=False), [[0.5]])
    np.testing.assert_allclose(sample_texture(img, np.array([[1.25, 0.5], [-0.75, 0.5]]), "nearest"), [[0.0], [0.0]])


def test_unorm8_linear_filtering_stays_on_the_8bit_grid(rng):
    img = (rng.integers(0, 256, (8, 8, 3)) / 255.0).astype(np.float32)
    assert preview.is_unorm8(img)
    uv = rng.random((500, 2))
    out = sample_texture(img, uv, "linear")
    np.testing.assert_allclose(out * 255, np.round(out * 255), atol=1e-4)
    # the same texels as float bilinear: three 8-bit lerps, each within one step (weight and result rounding)
    ref = sample_texture(img, uv, "linear", unorm8=False)
    assert np.abs(out - ref).max() <= 2 / 255 + 1e-6
    # worked by hand: halfway between texels 0 and 255 at a quarter: w = round(0.25 * 256) = 64,
    # 0 + ((255 * 64 + 128) >> 8) = 64, where float bilinear gives 63.75
    ramp = np.array([[[0.0], [1.0]]], dtype=np.float32)  # 1 x 2
    quarter = np.array([[0.375, 0.5]])  # u W - 0.5 = 0.25: a quarter of the way from texel 0 to texel 1
    assert sample_texture(ramp, quarter, "linear")[0, 0] * 255 == pytest.approx(64.0, abs=1e-4)
    assert sample_texture(ramp, quarter, "linear", unorm8=False)[0, 0] * 255 == pytest.approx(63.75, abs=1e-4)


def test_non_finite_uvs_sample_at_the_origin():
    img = np.arange(2 * 3 * 3, dtype=np.float32).reshape(2, 3, 3) / 17.0  # every texel different
    bad = np.array([[np.nan, np.inf], [-np.inf, np.nan], [np.nan, np.nan]])
    origin = np.zeros((3, 2))
    # nearest: texel (0, 0) of the upload, the file's bottom-left texel
    np.testing.assert_array_equal(sample_texture(img, bad, "nearest"), np.tile(img[-1, 0], (3, 1)))
    out = sample_texture(img, bad, "linear", unorm8=False)
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(out, sample_texture(img, origin, "linear", unorm8=False))


# --- the teapot ---------------------------------------------------------------------------------------------

def test_teapot_is_the_bezier_surface_with_unit_outward_normals():
    from bakekit.teapot import control_points, teapot

    m = teapot(4)
    assert m["positions"].shape == (32 * 25, 3) and m["faces"].shape == (32 * 32, 3)
    for key in ("positions", "normals", "uvs", "tangents"):
        assert np.all(np.isfinite(m[key])), key
    np.testing.assert_allclose(np.linalg.norm(m["normals"], axis=1), 1.0, atol=1e-12)
    # a Bezier patch interpolates its four corner control points
    cp = control_points()
    corners = m["positions"].reshape(32, 5, 5, 3)[:, [0, 0, -1, -1], [0, -1, 0, -1]]
    np.testing.assert_allclose(corners, cp[:, [0, 0, 3, 3], [0, 3, 0, 3]], atol=1e-12)
    # the body (patches 4 to 11) faces away from the axis
    body = slice(4 * 25, 12 * 25)
    radial = m["positions"][body] * [1.0, 0.0, 1.0]
    assert np.all(np.sum(m["normals"][body] * radial, axis=1) > 0)
    # triangles wind counter-clockwise about the normals
    p, f = m["positions"], m["faces"]
    fn = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    area = np.linalg.norm(fn, axis=1)
    agree = np.sum(fn * m["normals"][f].sum(axis=1), axis=1)
    assert np.all(agree[area > 1e-9] > 0)


def test_teapot_poles_have_finite_limit_normals():
    from bakekit.teapot import teapot

    m = teapot(6)
    top = m["positions"][:, 1].argmax()
    bottom_centre = np.nonzero(np.all(np.abs(m["positions"] - [0.0, -1.575, 0.0]) < 1e-12, axis=1))[0]
    assert len(bottom_centre) > 0
    np.testing.assert_allclose(m["normals"][top], [0.0, 1.0, 0.0], atol=1e-3)
    np.testing.assert_allclose(m["normals"][bottom_centre], np.tile([0.0, -1.0, 0.0], (len(bottom_centre), 1)), atol=1e-3)


def test_teapot_tangents_follow_increasing_u_and_v():
    from bakekit.teapot import teapot

    m = teapot(6)
    t, w, n = m["tangents"][:, :3], m["tangents"][:, 3], m["normals"]
    np.testing.assert_allclose(np.sum(t * n, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1.0, atol=1e-12)
    # per triangle: the UV gradient's u direction agrees with T and its v direction with B = w N x T
    p, uv, f = m["positions"], m["uvs"], m["faces"]
    e1, e2 = p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]
    d1, d2 = uv[f[:, 1]] - uv[f[:, 0]], uv[f[:, 2]] - uv[f[:, 0]]
    det = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    ok = (np.abs(det) > 1e-12) & (np.linalg.norm(np.cross(e1, e2), axis=1) > 1e-12)  # not collapsed at a pole
    assert np.all(det > 0) and np.all(w == 1.0)  # orientation-preserving UVs
    dp_du = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2])[ok] / det[ok, None]
    dp_dv = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1])[ok] / det[ok, None]
    t_face = t[f[ok, 0]]
    b_face = w[f[ok, 0], None] * np.cross(n[f[ok, 0]], t_face)
    assert np.all(np.sum(dp_du * t_face, axis=1) > 0)
    assert np.all(np.sum(dp_dv * b_face, axis=1) > 0)


# --- rendering -------------------------------------------------------------------------------------------------

def test_flat_quad_under_a_directional_light_is_lambert():
    cam = Camera(eye=(0.0, 0.0, 3.0), target=(0.0, 0.0, 0.0), fov=30.0, width=32, height=32)
    for angle in (0.0, 60.0):
        a = np.radians(angle)
        r = render(_quad(), cam, light=(np.sin(a), 0.0, np.cos(a)), directional=True)
        assert r.coverage.all()
        np.testing.assert_allclose(r.image, np.cos(a), atol=1e-6)


def test_background_where_nothing_is_hit_and_coverage():
    cam = Camera(eye=(0.0, 0.0, 10.0), target=(0.0, 0.0, 0.0), fov=30.0, width=32, height=32)
    r = render(_quad(), cam, light=(0.0, 0.0, 1.0), directional=True, background=(0.2, 0.4, 0.6))
    assert 0 < r.coverage.sum() < 32 * 32
    np.testing.assert_allclose(r.image[~r.coverage], np.tile([0.2, 0.4, 0.6], ((~r.coverage).sum(), 1)), atol=1e-7)


def test_per_pixel_light_is_exact_and_per_vertex_is_not_near_a_point_light():
    cam = Camera(eye=(0.0, 0.0, 3.0), target=(0.0, 0.0, 0.0), fov=30.0, width=33, height=33)
    light = (0.0, 0.0, 0.3)
    exact = render(_quad(), cam, light=light, light_vectors="pixel")
    vertex = render(_quad(), cam, light=light, light_vectors="vertex")
    # the centre pixel is straight under the light: exact N.L = 1; interpolated corners give less
    assert exact.image[16, 16, 0] == pytest.approx(1.0, abs=1e-3)
    assert vertex.image[16, 16, 0] < 0.5


def test_mesh_without_uvs_renders_without_maps_and_refuses_them():
    q = _quad()
    q.pop("uvs")
    q.pop("tangents")
    cam = Camera(eye=(0.0, 0.0, 3.0), width=16, height=16)
    r = render(q, cam, light=(0.0, 0.0, 1.0), directional=True)
    np.testing.assert_allclose(r.image[r.coverage], 1.0, atol=1e-6)  # L.N needs no tangent frame
    with pytest.raises(MeshError, match="no UVs"):
        render(q, cam, light=(0.0, 0.0, 1.0), normal_map=np.ones((2, 2, 3), dtype=np.float32))


def test_no_light_and_no_vertex_colours_is_an_option_error():
    with pytest.raises(OptionError, match="light"):
        render(_quad(), Camera(width=8, height=8))


def test_normals_shading_encodes_the_normal():
    cam = Camera(eye=(0.0, 0.0, 3.0), width=8, height=8)
    r = render(_quad(), cam, shading="normals")
    np.testing.assert_allclose(r.image[r.coverage], np.tile([0.5, 0.5, 1.0], (r.coverage.sum(), 1)), atol=1e-6)


# --- the command -----------------------------------------------------------------------------------------------

def test_preview_command_renders_the_teapot(invoke, tmp_path):
    from bakekit.io.images import read_image

    out = tmp_path / "teapot.png"
    r = invoke("preview", "teapot", "--light", "4,6,5", "--size", "64x48", "--alpha", "-o", out, "--json")
    assert r.exit_code == 0, r.stderr
    img = read_image(out)
    assert img.pixels.shape == (48, 64, 4)
    covered = img.pixels[..., 3] > 0.5
    assert 0.1 < covered.mean() < 0.9
    assert img.pixels[..., :3][covered].max() > 0.5


def test_preview_error_paths(invoke, tmp_path):
    out = tmp_path / "p.png"
    r = invoke("preview", "teapot", "-o", out)
    assert_one_line_error(r, 2, "--light")
    r = invoke("preview", "no-such-surface", "--light", "1,2,3", "-o", out)
    assert_one_line_error(r, 2, "no-such-surface")
    r = invoke("preview", "teapot", "--light", "1,2,3", "--normal-map", tmp_path / "missing.png", "-o", out)
    assert_one_line_error(r, 1, "missing.png")
    r = invoke("preview", "teapot", "--light", "1,2,3", "--fov", "200", "-o", out)
    assert_one_line_error(r, 2, "--fov")
    r = invoke("preview", "teapot", "--light", "1,2,3", "-o", tmp_path / "p.jpg")
    assert_one_line_error(r, 2, "p.jpg")
    r = invoke("preview", "teapot", "--light", "1,2,3", "--texenv", "blend", "-o", out)
    assert_one_line_error(r, 2, "--texenv")
    assert not list(tmp_path.iterdir())


def test_preview_of_a_mesh_without_uvs_with_a_normal_map_fails_cleanly(invoke, tmp_path):
    from bakekit.io.images import write_image
    from bakekit.io.meshes import MeshData, write_mesh

    q = _quad()
    write_mesh(tmp_path / "q.ply", MeshData(positions=q["positions"], faces=q["faces"], normals=q["normals"]))
    write_image(tmp_path / "n.png", np.full((4, 4, 3), 0.5, dtype=np.float32))
    r = invoke("preview", tmp_path / "q.ply", "--light", "0,0,1", "--normal-map", tmp_path / "n.png",
               "-o", tmp_path / "p.png")
    assert_one_line_error(r, 1, "no UVs")
    assert not (tmp_path / "p.png").exists()


# --- environment mapping ---------------------------------------------------------------------------------------

def _constant_faces(n=4):
    colours = np.array([[1, 0, 0], [0, 1, 1], [0, 1, 0], [1, 0, 1], [0, 0, 1], [1, 1, 0]], dtype=np.float32)
    return np.broadcast_to(colours[:, None, None, :], (6, n, n, 3)).copy()


def test_a_flat_mirror_reflects_the_face_behind_the_camera():
    # looking down -z at a mirror in z = 0: r = u - 2 (n.u) n has r.z > 0 everywhere, the +Z face
    cam = Camera(eye=(0.0, 0.0, 3.0), fov=30.0, width=16, height=16)
    r = render(_quad(), cam, shading="envmap", envmap=_constant_faces(), envmap_filter="nearest")
    assert r.coverage.all()
    np.testing.assert_array_equal(r.image.reshape(-1, 3), np.tile([0.0, 0.0, 1.0], (256, 1)))


def test_a_tilted_mirror_follows_the_reflection_law():
    # a mirror tilted 45 degrees about x reflects the view ray (0, 0, -1) to (0, -1, 0): the -Y face
    c = np.sqrt(0.5)
    q = _quad()
    rot = np.array([[1, 0, 0], [0, c, -c], [0, c, c]])
    q["positions"] = q["positions"] @ rot.T * 0.2
    q["normals"] = q["normals"] @ rot.T
    cam = Camera(eye=(0.0, 0.0, 5.0), fov=5.0, width=9, height=9)
    r = render(q, cam, shading="envmap", envmap=_constant_faces(), envmap_filter="nearest")
    centre = r.image[4, 4]
    np.testing.assert_array_equal(centre, [1.0, 0.0, 1.0])  # -Y face colour


def test_eye_space_lookup_turns_with_the_camera():
    # from +X looking at the origin, eye space's +z (towards the viewer) is world +X
    q = _quad()
    q["positions"] = q["positions"][:, [2, 1, 0]] * [1, 1, -1]  # the quad in x = 0, facing +x
    q["normals"] = np.tile([1.0, 0.0, 0.0], (4, 1))
    cam = Camera(eye=(3.0, 0.0, 0.0), fov=20.0, width=8, height=8)
    world = render(q, cam, shading="envmap", envmap=_constant_faces(), envmap_filter="nearest")
    eye = render(q, cam, shading="envmap", envmap=_constant_faces(), envmap_filter="nearest", envmap_space="eye")
    np.testing.assert_array_equal(world.image[4, 4], [1.0, 0.0, 0.0])  # +X face
    np.testing.assert_array_equal(eye.image[4, 4], [0.0, 0.0, 1.0])  # eye +z: the +Z face


def test_preview_envmap_command(invoke, tmp_path):
    from bakekit.io.images import read_image, write_image

    folder = tmp_path / "cube"
    folder.mkdir()
    for name, face in zip(("posx", "negx", "posy", "negy", "posz", "negz"), _constant_faces(8)):
        write_image(folder / f"{name}.png", face)
    out = tmp_path / "mirror.png"
    r = invoke("preview", "teapot", "--envmap", folder, "--size", "48", "-o", out)
    assert r.exit_code == 0, r.stderr
    img = read_image(out).pixels
    colours = {tuple(np.round(p).astype(int)) for p in img.reshape(-1, 3)}
    assert len(colours) >= 4  # the mirror shows several faces
    r = invoke("preview", "teapot", "--shading", "envmap", "-o", tmp_path / "x.png")
    assert_one_line_error(r, 2, "--envmap")


# --- built-in surfaces from bakekit.surfaces ---------------------------------------------------------------------

def test_preview_and_lightvec_of_the_torus(invoke, tmp_path):
    from bakekit.io.images import read_image
    from bakekit.io.meshes import read_mesh

    r = invoke("lightvec", "torus", "--tessellation", "24x12", "--light", "2,3,4", "-o", tmp_path / "torus.glb")
    assert r.exit_code == 0, r.stderr
    m = read_mesh(tmp_path / "torus.glb")
    assert m.n_faces == 2 * 24 * 12 and m.tangents is not None and m.colors is not None
    # looking down the torus's axis (+y): a lit ring around the hole, the same picture as --light gives
    view = ["--size", "32", "--eye", "0,4,0", "--target", "0,0,0", "--up", "0,0,1"]
    r = invoke("preview", tmp_path / "torus.glb", *view, "-o", tmp_path / "torus.png")
    assert r.exit_code == 0, r.stderr
    r = invoke("preview", "torus", "--tessellation", "24x12", "--light", "2,3,4", *view, "-o", tmp_path / "ref.png")
    assert r.exit_code == 0, r.stderr
    img, ref = read_image(tmp_path / "torus.png").pixels, read_image(tmp_path / "ref.png").pixels
    assert np.abs(img - ref).max() <= 1 / 255 + 1e-6  # float32 COLOR_0 against float64 vectors
    lit = img.max(axis=2) > 0
    assert not lit[15:17, 15:17].any()  # the hole (radius 0.75 around the axis) shows the background
    assert not lit[0, 0] and lit[16, 16 + 11]  # a corner is background; the ring (radius 1) is lit
    assert 0.2 < lit.mean() < 0.8


def test_baked_light_vectors_and_light_option_give_the_same_picture(invoke, tmp_path):
    from bakekit.io.images import read_image

    assert invoke("lightvec", "teapot", "--tessellation", "4", "--light", "4,6,5", "-o", tmp_path / "t.glb").exit_code == 0
    view = ["--size", "40", "--eye", "3,3,7", "--target", "0,0,0"]
    assert invoke("preview", tmp_path / "t.glb", *view, "-o", tmp_path / "a.png").exit_code == 0
    assert invoke("preview", "teapot", "--tessellation", "4", "--light", "4,6,5", *view, "-o", tmp_path / "b.png").exit_code == 0
    a, b = read_image(tmp_path / "a.png").pixels, read_image(tmp_path / "b.png").pixels
    assert np.abs(a - b).max() <= 1 / 255 + 1e-6  # float32 COLOR_0 against float64 vectors


def test_uv_scale_repeats_the_texture(invoke, tmp_path):
    from bakekit.io.meshes import read_mesh

    assert invoke("lightvec", "plane", "--tessellation", "2", "--light", "0,0,1", "--uv-scale", "3", "2",
                  "-o", tmp_path / "p.glb").exit_code == 0
    uv = read_mesh(tmp_path / "p.glb").uvs
    np.testing.assert_allclose(uv.max(axis=0), [3.0, 2.0], atol=1e-6)
    r = invoke("lightvec", "plane", "--light", "0,0,1", "--uv-scale", "0", "2", "-o", tmp_path / "q.glb")
    assert_one_line_error(r, 2, "--uv-scale")


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["vertex", "pixel"]), st.booleans())
def test_random_meshes_and_lights_never_give_nan(seed, mode, light_on_vertex):
    rng = np.random.default_rng(seed)
    positions = rng.normal(size=(9, 3))
    positions[3] = positions[4]  # a degenerate triangle
    faces = rng.integers(0, 9, size=(6, 3))
    normals = rng.normal(size=(9, 3))
    normals[0] = 0.0  # a zero normal
    tangents = np.column_stack([rng.normal(size=(9, 3)), np.sign(rng.normal(size=9))])
    tangents[1, :3] = normals[1]  # a tangent parallel to its normal
    mesh = {"positions": positions, "faces": faces, "normals": normals, "uvs": rng.random((9, 2)),
            "tangents": tangents}
    light = positions[2] if light_on_vertex else rng.normal(size=3) * 3
    cam = Camera(eye=(0.0, 0.5, 6.0), width=24, height=24)
    r = render(mesh, cam, light=tuple(light), light_vectors=mode,
               normal_map=rng.random((4, 4, 3)).astype(np.float32), filter="linear")
    assert np.all(np.isfinite(r.image)) and r.image.min() >= 0 and r.image.max() <= 1


def test_non_finite_textures_are_refused(tmp_path, invoke):
    from conftest import assert_one_line_error

    from bakekit.io.images import write_image

    tex = np.ones((4, 4, 3), np.float32)
    tex[1, 1, 1] = np.nan
    write_image(tmp_path / "nan.exr", tex, depth="float")
    for option in ("--color", "--normal-map"):
        result = invoke("preview", "plane", "--light", "0,0,1", option, tmp_path / "nan.exr", "-o", tmp_path / "o.exr",
                        "--size", "8")
        assert_one_line_error(result, 1, "nan.exr", "non-finite")
    assert not (tmp_path / "o.exr").exists()
