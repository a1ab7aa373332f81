"""Tangent-space light vectors and the DOT3 stages against analytic truth; `bakekit lightvec` end to end."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bakekit import lightvec
from bakekit.encode import angular_error_deg
from bakekit.errors import MeshError, OptionError
from conftest import assert_one_line_error


def _plane(n=5, extent=1.0):
    """A grid in z = 0 with T = +x, B = +y, N = +z and UVs = (x, y) mapped to [0, 1]."""
    from bakekit.io.meshes import MeshData

    g = np.linspace(-extent, extent, n)
    x, y = np.meshgrid(g, g, indexing="xy")
    positions = np.column_stack([x.ravel(), y.ravel(), np.zeros(n * n)])
    faces = []
    for r in range(n - 1):
        for c in range(n - 1):
            a = r * n + c
            faces += [[a, a + 1, a + n + 1], [a, a + n + 1, a + n]]
    uvs = (positions[:, :2] + extent) / (2 * extent)
    return MeshData(positions=positions, faces=np.array(faces), normals=np.tile([0.0, 0.0, 1.0], (n * n, 1)),
                    uvs=uvs, tangents=np.tile([1.0, 0.0, 0.0, 1.0], (n * n, 1)))


# --- light directions and frames -------------------------------------------------------------------

def test_point_light_on_a_plane_is_the_world_vector():
    m = _plane()
    light = np.array([0.3, -0.2, 0.8])
    L_ts, stats = lightvec.tangent_light_vectors(m.positions, m.normals, m.tangents, light)
    expected = light - m.positions
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    np.testing.assert_allclose(L_ts, expected, atol=1e-12)  # T, B, N are the world axes here
    assert stats["behind_surface"] == 0 and stats["light_at_vertex"] == 0


def test_directional_light_is_constant_and_normalised():
    m = _plane()
    L_ts, _ = lightvec.tangent_light_vectors(m.positions, m.normals, m.tangents, (0.0, 3.0, 4.0), directional=True)
    np.testing.assert_allclose(L_ts, np.tile([0.0, 0.6, 0.8], (len(L_ts), 1)), atol=1e-12)


def test_negative_tangent_sign_flips_the_bitangent():
    m = _plane()
    tangents = m.tangents.copy()
    tangents[:, 3] = -1.0
    a, _ = lightvec.tangent_light_vectors(m.positions, m.normals, m.tangents, (0.3, 0.4, 1.0))
    b, _ = lightvec.tangent_light_vectors(m.positions, m.normals, tangents, (0.3, 0.4, 1.0))
    np.testing.assert_allclose(b[:, [0, 2]], a[:, [0, 2]], atol=1e-12)
    np.testing.assert_allclose(b[:, 1], -a[:, 1], atol=1e-12)


def test_rotated_frame_matches_dot_products(rng):
    normals = rng.normal(size=(200, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    raw = rng.normal(size=(200, 3))
    t = raw - np.sum(raw * normals, axis=1, keepdims=True) * normals
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    w = np.where(rng.random(200) < 0.5, -1.0, 1.0)
    positions = rng.normal(size=(200, 3))
    light = np.array([2.0, -1.0, 3.0])
    L_ts, _ = lightvec.tangent_light_vectors(positions, normals, np.column_stack([t, w]), light)
    L = (light - positions) / np.linalg.norm(light - positions, axis=1, keepdims=True)
    b = w[:, None] * np.cross(normals, t)
    np.testing.assert_allclose(L_ts, np.column_stack([np.sum(L * t, 1), np.sum(L * b, 1), np.sum(L * normals, 1)]),
                               atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-10, 10), min_size=6, max_size=6), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))
def test_light_vectors_are_unit_for_any_frame(values, tx, ty, tz):
    p = np.array([values[:3]])
    light = np.array(values[3:])
    L_ts, stats = lightvec.tangent_light_vectors(p, np.array([[0.2, 0.3, 0.9]]), np.array([[tx, ty, tz, 1.0]]), light)
    assert np.all(np.isfinite(L_ts))
    assert abs(np.linalg.norm(L_ts) - 1.0) < 1e-9


# --- the singular places -----------------------------------------------------------------------------

def test_light_at_a_vertex_gives_the_normal_direction():
    m = _plane(3)
    light = m.positions[4]  # the centre vertex
    L_ts, stats = lightvec.tangent_light_vectors(m.positions, m.normals, m.tangents, light)
    np.testing.assert_array_equal(L_ts[4], [0.0, 0.0, 1.0])
    assert stats["light_at_vertex"] == 1
    assert np.all(np.isfinite(L_ts))
    # every other vertex sees the light in its own plane: z = 0
    assert np.all(np.abs(np.delete(L_ts, 4, axis=0)[:, 2]) < 1e-12)


def test_light_behind_the_surface_is_encoded_below_half_and_dot3_clamps():
    m = _plane(3)
    L_ts, stats = lightvec.tangent_light_vectors(m.positions, m.normals, m.tangents, (0.0, 0.0, -2.0))
    assert stats["behind_surface"] == 9
    encoded = lightvec.encode_light_vectors(L_ts)
    assert np.all(encoded[:, 2] < 0.5)
    flat = np.array([0.5, 0.5, 1.0], dtype=np.float32)
    np.testing.assert_array_equal(lightvec.dot3_rgb(flat, encoded), 0.0)
    # the Cg program lets N.L go negative before ambient: ambient 0.2 gives less than 0.2
    out = lightvec.cg_program(flat, encoded, np.ones(3), ambient=(0.2, 0.2, 0.2))
    assert np.all(out < 0.2 - 1e-3) and np.all(out >= 0.0)
    fixed = lightvec.fixed_function_dot3(flat, encoded, np.ones(3), "modulate", ambient=(0.2, 0.2, 0.2))
    np.testing.assert_allclose(fixed, 0.2, atol=1e-6)


def test_light_on_the_surface_plane_gives_zero_dot3():
    m = _plane(3)
    L_ts, _ = lightvec.tangent_light_vectors(m.positions, m.normals, m.tangents, (1.0, 0.0, 0.0), directional=True)
    assert np.all(L_ts[:, 2] == 0)
    flat = np.array([0.5, 0.5, 1.0], dtype=np.float32)
    np.testing.assert_allclose(lightvec.dot3_rgb(flat, lightvec.encode_light_vectors(L_ts)), 0.0, atol=1e-6)


@pytest.mark.parametrize("bad", [[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 5.0, 1.0], [np.nan, 0.0, 0.0, 1.0],
                                 [np.inf, 1.0, 0.0, -1.0]])
def test_degenerate_tangents_get_a_defined_orthonormal_frame(bad):
    normals = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    tangents = np.array([bad, bad])
    t, b, n, degenerate = lightvec.tangent_frames(normals, tangents)
    assert degenerate.all()
    for frame in (t, b, n):
        np.testing.assert_allclose(np.linalg.norm(frame, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(t * n, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(t, b), n, atol=1e-12)  # right-handed, w = +1
    L_ts, stats = lightvec.tangent_light_vectors(np.zeros((2, 3)), normals, tangents, (1.0, 2.0, 3.0))
    assert stats["degenerate_tangents"] == 2 and np.all(np.isfinite(L_ts))


def test_zero_normals_are_rebuilt_from_faces_or_defined():
    m = _plane(3)
    normals = m.normals.copy()
    normals[4] = 0.0
    L_ts, stats = lightvec.tangent_light_vectors(m.positions, normals, m.tangents, (0.0, 0.0, 1.0), faces=m.faces)
    assert stats["zero_normals"] == 0  # rebuilt from the faces around it
    np.testing.assert_allclose(L_ts[4], [0.0, 0.0, 1.0], atol=1e-12)
    L_ts, stats = lightvec.tangent_light_vectors(m.positions, normals, m.tangents, (0.3, 0.0, 1.0))
    assert stats["zero_normals"] == 1
    np.testing.assert_array_equal(L_ts[4], [0.0, 0.0, 1.0])


def test_zero_directional_light_is_an_option_error():
    with pytest.raises(OptionError, match="light"):
        lightvec.light_directions(np.zeros((1, 3)), (0.0, 0.0, 0.0), directional=True)


def test_mesh_without_uvs_uses_the_fallback_frame_and_keeps_l_dot_n():
    from dataclasses import replace

    from bakekit.summary import BakeSummary

    m = replace(_plane(3), uvs=None, tangents=None)
    summary = BakeSummary("lightvec")
    framed = lightvec.with_tangent_frame(m, summary)
    assert summary.warnings and "no UVs" in summary.warnings[0]
    L_ts, _ = lightvec.tangent_light_vectors(framed.positions, framed.normals, framed.tangents, (0.5, 0.5, 1.0))
    L = (np.array([0.5, 0.5, 1.0]) - m.positions)
    L /= np.linalg.norm(L, axis=1, keepdims=True)
    np.testing.assert_allclose(L_ts[:, 2], L[:, 2], atol=1e-12)
    with pytest.raises(MeshError, match="no UVs"):
        lightvec.bake_light_texture(framed, (0, 0, 1), False, 8, 8)


# --- the texture stages ------------------------------------------------------------------------------

def test_dot3_of_the_flat_normal_and_an_overhead_light_is_one():
    flat_8bit = np.array([128, 128, 255]) / 255.0  # the stored flat normal (CONVENTIONS.md §2)
    overhead = lightvec.encode_light_vectors(np.array([[0.0, 0.0, 1.0]]))
    assert lightvec.dot3_rgb(flat_8bit, overhead)[0] == pytest.approx(1.0)


def test_dot3_is_four_times_the_centred_dot_product_clamped():
    a = np.array([[0.9, 0.2, 0.7], [0.5, 0.5, 0.5], [1.0, 1.0, 1.0]])
    b = np.array([[0.6, 0.6, 0.6], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0]])
    raw = 4 * np.sum((a - 0.5) * (b - 0.5), axis=1)
    np.testing.assert_allclose(lightvec.dot3_rgb(a, b), np.clip(raw, 0, 1), atol=1e-6)
    assert raw[2] > 1  # clamped at the top too


def test_dot3_equals_cosine_for_unit_vectors(rng):
    n = rng.normal(size=(100, 3))
    n[:, 2] = np.abs(n[:, 2])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    light = rng.normal(size=(100, 3))
    light /= np.linalg.norm(light, axis=1, keepdims=True)
    out = lightvec.dot3_rgb(0.5 * n + 0.5, 0.5 * light + 0.5)
    np.testing.assert_allclose(out, np.clip(np.sum(n * light, axis=1), 0, 1), atol=1e-6)


def test_modulate_and_decal():
    prev = np.array([[0.5, 0.5, 0.5]])
    tex = np.array([[0.2, 0.4, 1.0]])
    np.testing.assert_allclose(lightvec.texenv(prev, tex, "modulate"), [[0.1, 0.2, 0.5]], atol=1e-7)
    np.testing.assert_allclose(lightvec.texenv(prev, tex, "decal"), tex, atol=1e-7)
    with pytest.raises(OptionError, match="texenv"):
        lightvec.texenv(prev, tex, "blend")


def test_cg_program_is_unclamped_before_ambient():
    n = np.array([0.5, 0.5, 1.0])
    light = lightvec.encode_light_vectors(np.array([[0.0, 0.6, 0.8]]))
    colour = np.array([0.5, 1.0, 0.25])
    np.testing.assert_allclose(lightvec.cg_program(n, light, colour, (0.1, 0.0, 0.0)), [[0.5, 0.8, 0.2]], atol=1e-6)


# --- per-vertex interpolation versus per texel --------------------------------------------------------

def test_interpolated_vertex_vectors_shorten_and_turn_near_a_point_light():
    # Two vertices at x = -a and x = +a, a light at height h above the first: the midpoint's interpolated
    # vector is shorter than 1 and turned from the exact direction.
    a, h = 1.0, 0.25
    p = np.array([[-a, 0, 0], [a, 0, 0]], dtype=float)
    L_ts, _ = lightvec.tangent_light_vectors(p, np.tile([0, 0, 1.0], (2, 1)), np.tile([1.0, 0, 0, 1], (2, 1)), (-a, 0, h))
    mid = L_ts.mean(axis=0)
    exact = np.array([-a, 0, h]) / np.linalg.norm([-a, 0, h])
    assert np.linalg.norm(mid) < 0.75
    assert angular_error_deg(mid / np.linalg.norm(mid), exact) > 20


def test_uv_texture_bake_matches_the_analytic_vectors():
    from bakekit.conventions import texel_centres_uv
    from bakekit.encode import decode_vectors

    m = _plane(3)
    light = np.array([0.2, 0.1, 0.5])
    encoded, covered, stats = lightvec.bake_light_texture(m, light, False, 32, 32)
    assert covered.all() and stats["texels_covered"] == 32 * 32
    u, v = texel_centres_uv(32, 32)
    p = np.stack([2 * u - 1, 2 * v - 1, np.zeros_like(u)], axis=-1)
    exact = (light - p) / np.linalg.norm(light - p, axis=-1, keepdims=True)
    err = angular_error_deg(decode_vectors(encoded), exact)
    assert err.max() < 1e-3  # float32 storage only; 8-bit quantisation comes at the writer


# --- the command ---------------------------------------------------------------------------------------

def test_lightvec_command_writes_glb_colours_and_tangents(invoke, tmp_path):
    from bakekit.io.meshes import read_mesh, write_mesh

    m = _plane(4)
    write_mesh(tmp_path / "plane.glb", m)
    out = tmp_path / "lv.glb"
    tex = tmp_path / "lv.png"
    r = invoke("lightvec", tmp_path / "plane.glb", "--light", "0.3,-0.2,0.8", "-o", out, "--texture", tex,
               "--size", "16", "--json")
    assert r.exit_code == 0, r.stderr
    back = read_mesh(out)
    L = np.array([0.3, -0.2, 0.8]) - back.positions
    L /= np.linalg.norm(L, axis=1, keepdims=True)
    np.testing.assert_allclose(back.colors[:, :3], 0.5 * L + 0.5, atol=1e-6)  # float32 COLOR_0
    np.testing.assert_allclose(back.tangents, np.tile([1.0, 0, 0, 1], (len(back.positions), 1)), atol=1e-7)
    assert tex.exists()
    import json

    summary = json.loads(r.stdout)
    assert summary["stats"]["vertices"] == 16 and len(summary["outputs"]) == 2


def test_lightvec_ply_colours_are_rounded_bytes(invoke, tmp_path):
    from bakekit.io.meshes import read_mesh

    out = tmp_path / "teapot.ply"
    r = invoke("lightvec", "teapot", "--tessellation", "3", "--light", "4,6,5", "-o", out)
    assert r.exit_code == 0, r.stderr
    back = read_mesh(out)
    np.testing.assert_allclose(back.colors * 255, np.round(back.colors * 255), atol=1e-6)
    assert back.tangents is not None and back.n_faces == 64 * 9


def test_lightvec_warns_for_a_light_on_a_vertex(invoke, tmp_path):
    from bakekit.io.meshes import write_mesh

    write_mesh(tmp_path / "plane.glb", _plane(3))
    r = invoke("lightvec", tmp_path / "plane.glb", "--light", "0,0,0", "-o", tmp_path / "lv.glb")
    assert r.exit_code == 0 and "warning" in r.stderr and "(0, 0, 1)" in r.stderr


def test_lightvec_refuses_obj_output(invoke, tmp_path):
    r = invoke("lightvec", "teapot", "--light", "1,2,3", "-o", tmp_path / "lv.obj")
    assert_one_line_error(r, 2, "--output", "OBJ cannot carry tangents")
    assert not list(tmp_path.iterdir())


def test_lightvec_missing_file_and_unknown_surface(invoke, tmp_path):
    r = invoke("lightvec", tmp_path / "missing.glb", "--light", "1,2,3", "-o", tmp_path / "lv.glb")
    assert_one_line_error(r, 1, "missing.glb")
    r = invoke("lightvec", "teapot", "--light", "1,2", "-o", tmp_path / "lv.glb")
    assert_one_line_error(r, 2, "--light")
    r = invoke("lightvec", "teapot", "--light", "0,0,0", "--directional", "-o", tmp_path / "lv.glb")
    assert_one_line_error(r, 2, "--light", "non-zero")
    r = invoke("lightvec", "teapot", "--light", "1,2,3", "-o", tmp_path / "lv.glb", "--texture", tmp_path / "t.jpg")
    assert_one_line_error(r, 2, "t.jpg")
    assert not list(tmp_path.iterdir())


def test_mesh_without_tangents_gets_mikktspace(invoke, tmp_path):
    from dataclasses import replace

    from bakekit.io.meshes import read_mesh, write_mesh

    write_mesh(tmp_path / "plane.glb", replace(_plane(4), tangents=None))
    r = invoke("lightvec", tmp_path / "plane.glb", "--light", "0.2,0.1,0.9", "-o", tmp_path / "lv.glb", "--json")
    assert r.exit_code == 0, r.stderr
    assert '"MikkTSpace"' in r.stdout
    back = read_mesh(tmp_path / "lv.glb")
    np.testing.assert_allclose(back.tangents, np.tile([1.0, 0.0, 0.0, 1.0], (back.n_vertices, 1)), atol=1e-6)


def test_zero_normals_are_repaired_alike_on_both_sides_of_a_uv_seam():
    # two equal triangles folded by phi along the seam x = 0; the seam's vertices are duplicated (a UV seam)
    phi = np.radians(40.0)
    c, s = np.cos(phi), np.sin(phi)
    positions = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.5, 0.0],   # side A, normal +Z
                          [0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [c, 0.5, s]])       # side B, normal (-s, 0, c)
    faces = np.array([[0, 1, 2], [3, 5, 4]])
    light = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    L_ts, stats = lightvec.tangent_light_vectors(positions, np.zeros((6, 3)), None, light, directional=True,
                                                 faces=faces)
    assert stats["zero_normals"] == 0
    np.testing.assert_allclose(L_ts[[0, 1]], L_ts[[3, 4]], atol=1e-12)  # one normal across the seam
    n_seam = np.array([-np.sin(phi / 2), 0.0, np.cos(phi / 2)])  # equal areas: the bisector of the two faces
    np.testing.assert_allclose(L_ts[[0, 1, 3, 4], 2], light @ n_seam, atol=1e-12)  # L_ts.z = L.N
    np.testing.assert_allclose(L_ts[2, 2], light[2], atol=1e-12)  # off the seam, each face's own normal
    np.testing.assert_allclose(L_ts[5, 2], light @ [-s, 0.0, c], atol=1e-12)


def test_uv_texture_padding_follows_the_raster_rule():
    """Uncovered texels: ring by ring, the renormalised mean of the filled 8-neighbours (bakekit.raster),
    the same rule as ``bakekit mesh``'s padding; covered texels: the lowest-index owner's exact vectors."""
    from dataclasses import replace

    from bakekit.encode import decode_vectors

    m = _plane(5)
    m = replace(m, uvs=m.uvs * 0.5)  # the island covers u, v in [0, 0.5]: columns 0-7, rows 8-15 of 16 x 16
    light = np.array([0.2, 0.1, 0.5])
    encoded, covered, stats = lightvec.bake_light_texture(m, light, False, 16, 16)
    assert covered[8:, :8].all() and not covered[:8].any() and not covered[:, 8:].any()
    L = decode_vectors(encoded)
    expected = L[8, 2:5].mean(axis=0)  # texel (7, 3), the first ring above the island
    np.testing.assert_allclose(L[7, 3], expected / np.linalg.norm(expected), atol=3e-7)
    np.testing.assert_allclose(L[7, 8], L[8, 7], atol=3e-7)  # first ring, (8, 7) its only filled neighbour
    assert np.abs(L[7, 3] - L[8, 3]).max() > 1e-4  # not the nearest texel's value (the old rule)
    np.testing.assert_allclose(np.linalg.norm(L, axis=-1), 1.0, atol=1e-6)
