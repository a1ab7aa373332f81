"""High -> low ray-cast bakes against analytic truth, and every failure place on purpose."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_one_line_error

from bakekit_cli.bench.mesh import displaced_sphere, error_summary, sphere_errors, uv_sphere
from bakekit.encode import angular_error_deg, decode_vectors
from bakekit.errors import MeshError, OptionError
from bakekit.io.images import read_image
from bakekit.io.meshes import MeshData, read_mesh, write_mesh
from bakekit.meshbake import (HighScene, bake_normals, decode_tangent_space, encode_tangent_space,
                              encode_tangent_space_per_pixel, interpolated_frame, prepare_low)
from bakekit.raster import rasterise
from bakekit.tangents import mikktspace


def grid_plane(n: int, z=0.0, size=1.0, tilt=(0.0, 0.0), uv_flip=False) -> MeshData:
    """An n x n grid of quads on [0, size]^2 at height z + tilt . (x, y), uvs = (x, y) / size."""
    t = np.linspace(0.0, size, n + 1)
    x, y = np.meshgrid(t, t)
    zz = z + tilt[0] * x + tilt[1] * y
    positions = np.column_stack([x.ravel(), y.ravel(), zz.ravel()])
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = i * (n + 1) + j
    faces = np.concatenate([np.stack([a, a + 1, a + n + 2], -1).reshape(-1, 3),
                            np.stack([a, a + n + 2, a + n + 1], -1).reshape(-1, 3)])
    uv = positions[:, :2] / size
    if uv_flip:
        uv[:, 0] = 1.0 - uv[:, 0]
        faces = faces[:, [0, 2, 1]]  # keep the geometric front facing +z
        positions = positions.copy()
    normal = np.array([-tilt[0], -tilt[1], 1.0]) / np.linalg.norm([-tilt[0], -tilt[1], 1.0])
    return MeshData(positions, faces, normals=np.tile(normal, (len(positions), 1)), uvs=uv)


def decode_map(low: MeshData, baked: np.ndarray, tangents: np.ndarray):
    """Decode every covered texel centre through LOW's frame (per-pixel bitangent, §7)."""
    h, w, _ = baked.shape
    r = rasterise(low.uvs, low.faces, w, h, 1)
    t, b, n = interpolated_frame(low.normals[low.faces], tangents, r.triangle, r.bary)
    return r, decode_tangent_space(baked.reshape(-1, 3)[r.texel].astype(np.float64), t, b, n)


# ---------------------------------------------------------------------------------------------------
# Analytic truth
# ---------------------------------------------------------------------------------------------------
def test_plane_over_plane_is_flat_everywhere():
    low = grid_plane(2)
    high = grid_plane(8, z=0.1)
    result = bake_normals(low, high, 64, 64, front=0.2, rear=0.2)
    assert result.stats["misses"] == 0 and result.stats["samples"] == 64 * 64
    np.testing.assert_allclose(result.normals.reshape(-1, 3), np.tile([0, 0, 1], (64 * 64, 1)), atol=1e-6)
    obj = bake_normals(low, high, 32, 32, front=0.2, rear=0.2, space="object")
    np.testing.assert_allclose(obj.normals.reshape(-1, 3), np.tile([0, 0, 1], (32 * 32, 1)), atol=1e-6)


def test_tilted_plane_encodes_its_slope_in_tangent_space():
    # HIGH z = 0.1 + 0.3 x: normal (-0.3, 0, 1)/|.|; LOW's frame is T = +x, B = +y, N = +z
    low = grid_plane(2)
    high = grid_plane(4, z=0.1, tilt=(0.3, 0.0))
    result = bake_normals(low, high, 32, 32, front=0.5, rear=0.5)
    expected = np.array([-0.3, 0.0, 1.0]) / np.hypot(0.3, 1.0)
    np.testing.assert_allclose(result.normals.reshape(-1, 3), np.tile(expected, (32 * 32, 1)), atol=1e-6)


@pytest.fixture(scope="module")
def sphere_case():
    low = uv_sphere(32, 16)
    tangents = mikktspace(low.positions, low.normals, low.uvs, low.faces)
    scenes = {seg: HighScene(displaced_sphere(*seg)) for seg in ((180, 90), (360, 180))}
    return low, tangents, scenes


def test_displaced_sphere_against_the_analytic_normal(sphere_case):
    """HIGH's smooth normals are linear interpolations of the analytic ones: error O(h^2), h the segment.

    Measured through LOW's own MikkTSpace decode at every covered texel centre. At 360 x 180 segments the
    interpolation error is about 0.08 deg mean; halving h must cut it about four-fold (second order), so
    the halving test asks for at least three-fold. The max is set by the poles, where the displaced
    surface has a kink (the normal depends on the direction of approach).
    """
    low, tangents, scenes = sphere_case
    stats = {}
    for seg, scene in scenes.items():
        result = bake_normals(low, scene, 256, 256, front=0.1, rear=0.1, corner_tangents=tangents)
        assert result.stats["misses"] == 0 and result.stats["degenerate_frames"] == 0
        stats[seg] = error_summary(sphere_errors(low, result.normals, tangents))
    fine, coarse = stats[(360, 180)], stats[(180, 90)]
    assert fine["texels"] == 256 * 256 * 15 // 16  # the pole rows of LOW cover half their quads
    assert fine["mean_deg"] < 0.1 and fine["p99_deg"] < 0.5 and fine["max_deg"] < 2.0, fine
    assert coarse["mean_deg"] / fine["mean_deg"] > 3.0, (coarse, fine)


def test_four_samples_beat_one_against_the_box_filtered_truth(sphere_case):
    """A supersampled texel estimates the normal averaged over the texel; 4 stratified samples (no jitter)
    must be closer to that box-filtered analytic truth than 1 sample, in mean and p99."""
    low, tangents, scenes = sphere_case
    scene = scenes[(360, 180)]
    errs = {}
    for samples in (1, 4):
        result = bake_normals(low, scene, 256, 256, samples=samples, front=0.1, rear=0.1, corner_tangents=tangents)
        errs[samples] = error_summary(sphere_errors(low, result.normals, tangents, reference="box", box_samples=16))
    assert errs[4]["mean_deg"] < 0.85 * errs[1]["mean_deg"], errs
    assert errs[4]["p99_deg"] < errs[1]["p99_deg"], errs


def test_object_and_tangent_space_agree_after_decoding(sphere_case):
    low, tangents, scenes = sphere_case
    scene = scenes[(180, 90)]
    ts = bake_normals(low, scene, 128, 128, front=0.1, rear=0.1, corner_tangents=tangents)
    obj = bake_normals(low, scene, 128, 128, front=0.1, rear=0.1, space="object")
    r, decoded = decode_map(low, ts.normals, tangents)
    assert angular_error_deg(decoded, obj.normals.reshape(-1, 3)[r.texel]).max() < 1e-3
    per_vertex = bake_normals(low, scene, 128, 128, front=0.1, rear=0.1, corner_tangents=tangents,
                              bitangent="per-vertex")
    t, _, n = interpolated_frame(low.normals[low.faces], tangents, r.triangle, r.bary)
    cn, ct = low.normals[low.faces][r.triangle], tangents[r.triangle]
    b = np.einsum("nk,nkc->nc", r.bary, ct[:, :, 3:4] * np.cross(cn, ct[:, :, :3]))
    decoded_pv = decode_tangent_space(per_vertex.normals.reshape(-1, 3)[r.texel].astype(np.float64), t, b, n)
    assert angular_error_deg(decoded_pv, obj.normals.reshape(-1, 3)[r.texel]).max() < 1e-3


def test_encode_inverts_the_consumer_decode(rng):
    t, b, n = rng.normal(size=(3, 500, 3))
    n_obj = rng.normal(size=(500, 3))
    n_obj /= np.linalg.norm(n_obj, axis=1, keepdims=True)
    x, degenerate = encode_tangent_space(n_obj, t, b, n)
    assert not degenerate.any()
    np.testing.assert_allclose(np.linalg.norm(x, axis=1), 1.0)
    assert angular_error_deg(decode_tangent_space(x, t, b, n), n_obj).max() < 1e-6
    x, degenerate = encode_tangent_space(n_obj[:2], np.zeros((2, 3)), b[:2], n[:2])
    assert degenerate.all() and np.array_equal(x, [[0, 0, 1], [0, 0, 1]])
    # the closed form for the per-pixel bitangent agrees with the general inverse
    w = np.where(rng.random(500) < 0.5, -1.0, 1.0)
    x_pp, degenerate = encode_tangent_space_per_pixel(n_obj, t, n, w)
    x_general, _ = encode_tangent_space(n_obj, t, w[:, None] * np.cross(n, t), n)
    assert not degenerate.any()
    np.testing.assert_allclose(x_pp, x_general, atol=1e-9)
    x, degenerate = encode_tangent_space_per_pixel(n_obj[:2], n[:2], n[:2], w[:2])  # T parallel to N
    assert degenerate.all() and np.array_equal(x, [[0, 0, 1], [0, 0, 1]])


def test_mirrored_uvs_decode_on_both_halves():
    """Left half normal uvs, right half mirrored (u flipped, w = -1), separate islands; HIGH is a tilted
    plane, so the true normal is one constant vector that both halves must decode to."""
    left = grid_plane(2, size=1.0)
    left.uvs = left.uvs * [0.5, 1.0]
    right = grid_plane(2, size=1.0)
    right.positions = right.positions + [1.0, 0, 0]
    right.uvs = np.column_stack([1.0 - 0.5 * right.uvs[:, 0], right.uvs[:, 1]])  # mirrored, on u in [0.5, 1]
    low = MeshData(np.vstack([left.positions, right.positions]), np.vstack([left.faces, right.faces + 9]),
                   normals=np.vstack([left.normals, right.normals]), uvs=np.vstack([left.uvs, right.uvs]))
    tangents = mikktspace(low.positions, low.normals, low.uvs, low.faces)
    assert set(tangents[: len(left.faces), :, 3].ravel()) == {1.0}
    assert set(tangents[len(left.faces):, :, 3].ravel()) == {-1.0}
    high = grid_plane(4, z=0.1, size=2.0, tilt=(0.2, -0.1))
    result = bake_normals(low, high, 64, 32, front=0.5, rear=0.5, corner_tangents=tangents)
    r, decoded = decode_map(low, result.normals, tangents)
    expected = np.array([-0.2, 0.1, 1.0]) / np.linalg.norm([-0.2, 0.1, 1.0])
    assert angular_error_deg(decoded, expected).max() < 1e-4
    stored = result.normals.reshape(-1, 3)
    np.testing.assert_allclose(stored[r.texel[r.texel % 64 < 32]][:, 0], expected[0], atol=1e-6)
    np.testing.assert_allclose(stored[r.texel[r.texel % 64 >= 32]][:, 0], -expected[0], atol=1e-6)  # x mirrored


# ---------------------------------------------------------------------------------------------------
# Failure places
# ---------------------------------------------------------------------------------------------------
def test_misses_are_flat_and_counted():
    low = grid_plane(2)
    high = grid_plane(2, z=0.05, size=0.5, tilt=(0.5, 0))  # covers only the lower-left quarter
    result = bake_normals(low, high, 32, 32, front=0.3, rear=0.3)
    missed = result.misses > 0
    assert 0.6 < missed.mean() < 0.9 and result.stats["misses"] == missed.sum()
    np.testing.assert_allclose(result.normals[missed], np.tile([0, 0, 1], (missed.sum(), 1)), atol=0)
    obj = bake_normals(low, high, 32, 32, front=0.3, rear=0.3, space="object")
    np.testing.assert_allclose(obj.normals[missed], np.tile([0, 0, 1], (missed.sum(), 1)), atol=1e-7)


def test_backfaces_skipped_or_accepted():
    low = grid_plane(2)
    high = grid_plane(2, z=0.1)
    high.faces = high.faces[:, ::-1]  # inverted winding: the ray sees the back of every face
    skip = bake_normals(low, high, 16, 16, front=0.3, rear=0.3)
    assert skip.stats["backface_skips"] == 256 and skip.stats["misses"] == 256
    accept = bake_normals(low, high, 16, 16, front=0.3, rear=0.3, backfaces="accept")
    assert accept.stats["misses"] == 0
    np.testing.assert_allclose(accept.normals.reshape(-1, 3)[:, 2], 1.0, atol=1e-6)  # smooth normals kept


def _embree_backend(monkeypatch, backend):
    """Select the ctypes packet path (the default) or embreex's own bindings (``BAKEKIT_EMBREE=embreex``)."""
    if backend == "embreex":
        monkeypatch.setenv("BAKEKIT_EMBREE", "embreex")
    else:
        monkeypatch.delenv("BAKEKIT_EMBREE", raising=False)


def _check_backend(scene, backend):
    from bakekit.meshbake import _EmbreePackets

    if backend == "packets" and not isinstance(scene.scene, _EmbreePackets):
        pytest.skip("the ctypes Embree 4 library is not usable here")
    assert isinstance(scene.scene, _EmbreePackets) == (backend == "packets")


@pytest.mark.parametrize("backend", ["packets", "embreex"])
def test_far_from_the_origin_bakes_the_same(monkeypatch, backend):
    """The same bake moved by 0, 1e3 and 1e5 on every axis: no misses, one backface skip per ray, the same map.

    HIGH is a bumpy heightfield (smooth normals vary across every triangle, so the barycentrics matter)
    under a back-facing sheet every ray crosses first. Embree traces in float32 on HIGH shifted to its
    bounding-box centre (the rays too), so at every offset it sees the offset-0 inputs up to the float64
    rounding of the offset (<= 1e5 2^-53, about 1e-11), far below half a float32 ulp of the shifted
    coordinates (~3e-8 at 0.5): they round to the same floats, or one ulp apart next to a rounding boundary,
    which moves a hit's barycentrics by ~ulp / edge (6e-8 / 0.04 = 1.5e-6) and its normal by that times the
    normal's turn across one triangle (< 0.3 rad): < 1e-6, the tolerance. Unshifted, at 1e3 a float32 ulp
    (6e-5) outgrew the skip step, every ray re-hit the sheet four times and was a miss (errors of 12 deg).
    """
    _embree_backend(monkeypatch, backend)
    low = grid_plane(2)
    surface = grid_plane(24)
    x, y = surface.positions[:, 0], surface.positions[:, 1]
    surface.positions[:, 2] = 0.1 + 0.05 * np.sin(2 * np.pi * x) * np.cos(3 * np.pi * y)
    sheet = grid_plane(2, z=0.3, size=1.2)
    sheet.positions[:, :2] -= 0.1
    sheet.faces = sheet.faces[:, ::-1]  # facing away from LOW's rays: skipped
    positions = np.concatenate([surface.positions, sheet.positions])
    faces = np.concatenate([surface.faces, sheet.faces + len(surface.positions)])
    baked = {}
    for offset in (0.0, 1e3, 1e5):
        shift = np.full(3, offset)
        scene = HighScene(MeshData(positions + shift, faces))
        _check_backend(scene, backend)
        moved = MeshData(low.positions + shift, low.faces, normals=low.normals, uvs=low.uvs)
        for space in ("object", "tangent"):
            r = bake_normals(moved, scene, 32, 32, samples=4, front=0.5, rear=0.1, space=space)
            assert r.stats["misses"] == 0, (offset, space, r.stats)
            assert r.stats["backface_skips"] == r.stats["samples"] == 32 * 32 * 4, (offset, space, r.stats)
            baked[offset, space] = r.normals
    for (offset, space), normals in baked.items():
        np.testing.assert_allclose(normals, baked[0.0, space], rtol=0, atol=1e-6, err_msg=f"{offset} {space}")
    assert np.abs(baked[0.0, "object"][..., :2]).max() > 0.3  # the bumps are in the map


@pytest.mark.parametrize("backend", ["packets", "embreex"])
@pytest.mark.parametrize("cos_incidence", [0.5, 0.01, 0.001])
def test_backface_skip_at_grazing_incidence_far_from_the_origin(monkeypatch, backend, cos_incidence):
    """Rays cross the back of a tilted plane at angle acos(c) to its normal, 1e-3 before it across the
    plane, and must hit the front-facing plane 2e-3 past it after exactly one skip, at offsets 0 and 1e3.

    The restart point lies at least 16 float32 ulps (of coordinates up to 20) past the skipped plane
    *across* it, the step along the ray growing as 1/c; a fixed step along the ray (1e-6 of the diagonal)
    is only ~0.05 ulp across the plane at c = 0.001: the ray re-hits the plane it skipped (measured: a
    quarter of the rays at c = 0.01, some misses at c = 0.001). The plane is tilted so that rounding the
    restart point to float32 moves it across the plane (an axis-aligned plane hides that)."""
    _embree_backend(monkeypatch, backend)
    a, b = np.radians(37.0), np.radians(23.0)
    rotation = (np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
                @ np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]]))
    quad = 20.0 * np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0.0]])
    faces = np.array([[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6]])  # z = 0 faces +z (its back below), top -z
    m = 2048
    for offset in (0.0, 1e3):
        rng = np.random.default_rng(7)
        positions = np.concatenate([quad, quad + [0, 0, 2e-3]]) @ rotation.T + offset
        scene = HighScene(MeshData(positions, faces, normals=np.tile(rotation[:, 2], (8, 1))))
        _check_backend(scene, backend)
        phi = rng.uniform(0, 2 * np.pi, m)
        s = np.sqrt(1 - cos_incidence ** 2)
        d = np.column_stack([s * np.cos(phi), s * np.sin(phi), np.full(m, cos_incidence)])
        crossing = np.column_stack([rng.uniform(10, 15, m), rng.uniform(-2, 2, m), np.zeros(m)])
        origins = (crossing - 1e-3 / cos_incidence * d) @ rotation.T + offset
        triangle, bary, t, skipped = scene.cast(origins, d @ rotation.T, np.full(m, 4e-3 / cos_incidence))
        assert (skipped == 1).all(), (offset, np.bincount(skipped))
        assert np.isin(triangle, [2, 3]).all(), offset
        # the top plane, measured across the planes: Embree's float32 hit is good to a few ulps of 20 there
        np.testing.assert_allclose(t * cos_incidence, 3e-3, rtol=0, atol=8 * 20 * 2.0 ** -23)
        assert np.isfinite(bary).all()

def test_cage_gives_the_same_bake_as_front():
    low = grid_plane(2)
    high = grid_plane(6, z=0.1, tilt=(0.1, 0.2))
    cage = low.positions + [0, 0, 0.5]
    a = bake_normals(low, high, 32, 32, front=0.5, rear=0.1)
    b = bake_normals(low, high, 32, 32, cage=cage, rear=0.1)
    np.testing.assert_allclose(a.normals, b.normals, atol=1e-6)


def test_degenerate_and_zero_uv_area_triangles_give_no_nan():
    low = grid_plane(2)
    p = low.positions
    extra_p = np.array([[0.2, 0.2, 0], [0.2, 0.2, 0], [0.2, 0.2, 0], [0.5, 0.5, 0], [0.6, 0.5, 0], [0.5, 0.6, 0]])
    extra_uv = np.array([[0.1, 0.1], [0.3, 0.1], [0.2, 0.3], [0.4, 0.4], [0.4, 0.4], [0.4, 0.4]])
    low = MeshData(np.vstack([p, extra_p]), np.vstack([low.faces, [[9, 10, 11], [12, 13, 14]]]),
                   normals=np.vstack([low.normals, np.tile([0, 0, 1.0], (6, 1))]), uvs=np.vstack([low.uvs, extra_uv]))
    high = grid_plane(4, z=0.1, tilt=(0.2, 0))
    for samples in (1, 4):
        result = bake_normals(low, high, 32, 32, samples=samples, front=0.3, rear=0.3)
        assert np.isfinite(result.normals).all()
        np.testing.assert_allclose(np.linalg.norm(result.normals, axis=2), 1.0, atol=1e-6)


def test_options_are_checked():
    low, high = grid_plane(1), grid_plane(1, z=0.1)
    for kwargs, param in (({"samples": 2}, "samples"), ({"space": "world"}, "space"),
                          ({"bitangent": "x"}, "bitangent"), ({"backfaces": "x"}, "backfaces"),
                          ({"front": -1.0}, "front"), ({"front": 0.0, "rear": 0.0}, "front")):
        with pytest.raises(OptionError, match=f"^{param}: ") as info:
            bake_normals(low, high, 8, 8, **kwargs)
        assert info.value.param == param
    with pytest.raises(MeshError, match="uvs"):
        bake_normals(MeshData(low.positions, low.faces, normals=low.normals), high, 8, 8)


def test_prepare_low_unwraps_and_computes_normals():
    low = uv_sphere(12, 6)
    bare = MeshData(low.positions, low.faces)
    prepared, vmapping = prepare_low(bare, "auto")
    assert prepared.uvs is not None and vmapping is not None
    assert prepared.uvs.min() >= 0 and prepared.uvs.max() <= 1
    radial = prepared.positions / np.linalg.norm(prepared.positions, axis=1, keepdims=True)
    assert angular_error_deg(prepared.normals, radial).max() < 10  # area-weighted, welded across seams
    with pytest.raises(MeshError, match="no uvs"):
        prepare_low(bare, "never")


# ---------------------------------------------------------------------------------------------------
# The command
# ---------------------------------------------------------------------------------------------------
@pytest.fixture
def plane_files(tmp_path):
    write_mesh(tmp_path / "low.obj", grid_plane(2))
    write_mesh(tmp_path / "high.ply", grid_plane(8, z=0.1, tilt=(0.3, 0)))
    return tmp_path


def test_cli_writes_map_mask_and_low_mesh(invoke, plane_files):
    d = plane_files
    result = invoke("mesh", d / "high.ply", d / "low.obj", "-o", d / "n.png", "--size", "32", "--front", "0.5",
                    "--rear", "0.5", "--miss-mask", d / "miss.png", "--low-out", d / "baked.glb", "--depth", "16",
                    "--json")
    assert result.exit_code == 0, result.stderr
    image = read_image(d / "n.png")
    assert image.pixels.shape == (32, 32, 3) and image.depth == "16"
    expected = np.array([-0.3, 0.0, 1.0]) / np.hypot(0.3, 1.0)
    assert angular_error_deg(decode_vectors(image.pixels), expected).max() < 0.01
    assert read_image(d / "miss.png").pixels.max() == 0
    baked = read_mesh(d / "baked.glb")
    low = prepare_low(read_mesh(d / "low.obj"))[0]
    corner = mikktspace(low.positions, low.normals, low.uvs, low.faces)
    np.testing.assert_allclose(baked.tangents[baked.faces], corner, atol=1e-6)  # the exact tangents baked with
    np.testing.assert_allclose(baked.uvs[baked.faces], low.uvs[low.faces], atol=1e-7)


def test_cli_unwraps_a_mesh_without_uvs(invoke, tmp_path):
    sphere = uv_sphere(16, 8)
    write_mesh(tmp_path / "low.ply", MeshData(sphere.positions * 0.99, sphere.faces))  # no uvs, no normals
    write_mesh(tmp_path / "high.ply", displaced_sphere(64, 32, a=0.0))
    result = invoke("mesh", tmp_path / "high.ply", tmp_path / "low.ply", "-o", tmp_path / "n.exr", "--size", "64",
                    "--depth", "float", "--json")
    assert result.exit_code == 0, result.stderr
    assert '"unwrap": "xatlas"' in result.stdout
    px = read_image(tmp_path / "n.exr").pixels
    assert np.isfinite(px).all()
    result = invoke("mesh", tmp_path / "high.ply", tmp_path / "low.ply", "-o", tmp_path / "m.png", "--unwrap", "never")
    assert_one_line_error(result, 1, "no uvs")
    assert not (tmp_path / "m.png").exists()


def test_cli_high_not_enclosing_low_warns_and_is_flat(invoke, plane_files):
    d = plane_files
    write_mesh(d / "far.ply", grid_plane(2, z=5.0))
    result = invoke("mesh", d / "far.ply", d / "low.obj", "-o", d / "n.png", "--size", "16", "--front", "0.1",
                    "--rear", "0.1")
    assert result.exit_code == 0
    assert "found no HIGH surface" in result.stderr
    px = read_image(d / "n.png").pixels
    assert np.all(np.round(px * 255) == [128, 128, 255])


@pytest.mark.parametrize("content, fragment", [
    (b"", "empty file"),
    (b"v 0 0 0\nv nan 1 0\nv 0 1 0\nf 1 2 3\n", "non-finite"),
    (b"v 0 0 0\nv 1 0 0\n", "no triangles"),
])
def test_cli_bad_high_mesh(invoke, plane_files, content, fragment):
    d = plane_files
    (d / "bad.obj").write_bytes(content)
    result = invoke("mesh", d / "bad.obj", d / "low.obj", "-o", d / "n.png", "--size", "16")
    assert_one_line_error(result, 1, "bad.obj", fragment)
    assert not (d / "n.png").exists()


def test_cli_unreadable_and_usage_errors(invoke, plane_files):
    d = plane_files
    write_mesh(d / "far.ply", grid_plane(3, z=5.0))
    (d / "junk.glb").write_bytes(b"glTF\x02\x00\x00\x00junk")
    result = invoke("mesh", d / "high.ply", d / "junk.glb", "-o", d / "n.png")
    assert_one_line_error(result, 1, "junk.glb")
    result = invoke("mesh", d / "high.ply", d / "low.obj", "-o", d / "n.png", "--space", "object", "--y-down")
    assert_one_line_error(result, 2, "--y-down")
    result = invoke("mesh", d / "high.ply", d / "low.obj", "-o", d / "n.png", "--signed")
    assert_one_line_error(result, 2, "--signed")
    result = invoke("mesh", d / "high.ply", d / "low.obj", "-o", d / "n.png", "--low-out", d / "low.obj")
    assert_one_line_error(result, 2, "overwrite")
    result = invoke("mesh", d / "high.ply", d / "low.obj", "-o", d / "n.png", "--cage", d / "far.ply")
    assert_one_line_error(result, 1, "topology")
    assert not (d / "n.png").exists()


def cube_low(half=0.6) -> MeshData:
    """A cube with hard edges (one normal per face, 24 vertices) and each face its own uv cell (3 x 2)."""
    positions, normals, uvs, faces = [], [], [], []
    axes = [(0, 1, 2, 1), (0, 1, 2, -1), (1, 2, 0, 1), (1, 2, 0, -1), (2, 0, 1, 1), (2, 0, 1, -1)]
    for f, (a, b, c, sign) in enumerate(axes):
        cell = np.array([f % 3, f // 3]) * [1 / 3, 1 / 2]
        for k, (s, t) in enumerate([(-1, -1), (1, -1), (1, 1), (-1, 1)]):
            p = np.zeros(3)
            p[c], p[a], p[b] = sign * half, s * half * sign, t * half
            positions.append(p)
            n = np.zeros(3)
            n[c] = sign
            normals.append(n)
            uvs.append(cell + (np.array([s, t]) * 0.45 + 0.5) * [1 / 3, 1 / 2])
        o = 4 * f
        faces += [[o, o + 1, o + 2], [o, o + 2, o + 3]]
    return MeshData(np.array(positions), np.array(faces), normals=np.array(normals), uvs=np.array(uvs))


def test_hard_edged_cube_with_uv_seams_bakes_a_sphere():
    """LOW a cube (hard edges, six uv islands), HIGH the unit sphere: every ray runs along a face normal
    from outside, and the analytic answer is the sphere's normal where that ray meets it."""
    low = cube_low()
    assert (np.einsum("ij,ij->i", np.cross(*(low.positions[low.faces][:, 1:] - low.positions[low.faces][:, :1])
                                               .transpose(1, 0, 2)), low.normals[low.faces[:, 0]]) > 0).all()
    high = displaced_sphere(96, 48, a=0.0)
    tangents = mikktspace(low.positions, low.normals, low.uvs, low.faces)
    result = bake_normals(low, high, 96, 64, front=0.8, rear=0.8, corner_tangents=tangents)
    assert result.stats["misses"] == 0
    r, decoded = decode_map(low, result.normals, tangents)
    p = np.einsum("nk,nkc->nc", r.bary, low.positions[low.faces][r.triangle])
    n = low.normals[low.faces][r.triangle][:, 0]
    # the ray p + s n meets |x| = 1 where s = -p.n + sqrt((p.n)^2 - |p|^2 + 1)
    pn = np.einsum("ij,ij->i", p, n)
    s = -pn + np.sqrt(pn ** 2 - np.einsum("ij,ij->i", p, p) + 1.0)
    truth = p + s[:, None] * n
    err = angular_error_deg(decoded, truth)
    assert err.mean() < 0.05 and err.max() < 0.5, (err.mean(), err.max())


def test_high_without_normals_and_face_normals():
    low = grid_plane(2)
    tilted = grid_plane(3, z=0.1, tilt=(0.2, 0.1))
    bare = MeshData(tilted.positions, tilted.faces)
    expected = np.array([-0.2, -0.1, 1.0]) / np.linalg.norm([-0.2, -0.1, 1.0])
    for high, mode in ((bare, "smooth"), (tilted, "face")):
        result = bake_normals(low, high, 16, 16, front=0.5, rear=0.5, high_normals=mode)
        np.testing.assert_allclose(result.normals.reshape(-1, 3), np.tile(expected, (256, 1)), atol=1e-6)


def test_non_manifold_and_disconnected_high():
    low = grid_plane(2)
    plane = grid_plane(2, z=0.1)
    fin_p = np.array([[0.0, 0.5, 0.1], [1.0, 0.5, 0.1], [0.5, 0.5, 0.3], [3, 3, 3], [4, 3, 3], [3, 4, 3]])
    high = MeshData(np.vstack([plane.positions, fin_p]), np.vstack([plane.faces, [[9, 10, 11], [12, 13, 14]]]))
    # the rays (along z) run parallel to the fin and never meet the far triangle: every one hits the plane
    result = bake_normals(low, high, 16, 16, front=0.5, rear=0.5, high_normals="face")
    assert result.stats["misses"] == 0 and result.stats["hits"] == 256
    np.testing.assert_allclose(result.normals.reshape(-1, 3), np.tile([0.0, 0.0, 1.0], (256, 1)), atol=1e-6)
    # smooth normals weld the fin's base into the plane's vertices on y = 0.5: there the vertex normal is the
    # area-weighted sum of three plane triangles (0, 0, 0.25) each and the fin's (0, -0.2, 0)
    result = bake_normals(low, high, 16, 16, front=0.5, rear=0.5)
    assert np.isfinite(result.normals).all() and result.stats["misses"] == 0
    welded = np.array([0.0, -0.2, 0.75]) / np.hypot(0.2, 0.75)
    n = result.normals.reshape(-1, 3)
    assert np.all(n[:, 1] <= 1e-6) and np.all(n[:, 1] >= welded[1] - 1e-6) and np.all(n[:, 2] > 0.96)
    assert n[:, 1].min() < 0.8 * welded[1]  # texels near the welded vertices lean towards the fin


def test_cli_y_down_and_two_channels(invoke, tmp_path):
    write_mesh(tmp_path / "low.obj", grid_plane(2))
    write_mesh(tmp_path / "high.glb", grid_plane(4, z=0.1, tilt=(0.0, 0.3)))  # n = (0, -0.3, 1) / |.|
    ny = -0.3 / np.hypot(0.3, 1.0)
    for flags, expected_g in (((), ny), (("--y-down",), -ny)):
        result = invoke("mesh", tmp_path / "high.glb", tmp_path / "low.obj", "-o", tmp_path / "n.exr", "--size", "8",
                        "--front", "0.5", "--rear", "0.5", "--depth", "float", "--signed", *flags)
        assert result.exit_code == 0, result.stderr
        np.testing.assert_allclose(read_image(tmp_path / "n.exr").pixels[..., 1], expected_g, atol=1e-6)
    result = invoke("mesh", tmp_path / "high.glb", tmp_path / "low.obj", "-o", tmp_path / "rg.png", "--size", "8",
                    "--front", "0.5", "--rear", "0.5", "--layout", "rg", "--depth", "16")
    assert result.exit_code == 0, result.stderr
    px = read_image(tmp_path / "rg.png").pixels
    assert px.shape == (8, 8, 2)
    np.testing.assert_allclose(decode_vectors(px)[..., 1], ny, atol=1e-4)


def test_overlapping_uvs_keep_the_first_triangle_and_warn(invoke, tmp_path):
    a = grid_plane(1)
    b = grid_plane(1)
    b.positions = b.positions + [2.0, 0, 0]  # a second piece sharing the same uv square
    low = MeshData(np.vstack([a.positions, b.positions]), np.vstack([a.faces, b.faces + 4]),
                   normals=np.vstack([a.normals, b.normals]), uvs=np.vstack([a.uvs, b.uvs]))
    tilted = grid_plane(1, z=0.1, tilt=(0.5, 0)).positions + [2, 0, 0]
    high = MeshData(np.vstack([grid_plane(1, z=0.1).positions, tilted]), np.vstack([a.faces, a.faces + 4]))
    result = bake_normals(low, high, 16, 16, front=1.0, rear=1.0)
    assert result.stats["overlapped_samples"] > 200
    np.testing.assert_allclose(result.normals.reshape(-1, 3), np.tile([0, 0, 1], (256, 1)), atol=1e-6)  # piece a
    write_mesh(tmp_path / "low.glb", low)
    write_mesh(tmp_path / "high.glb", high)
    res = invoke("mesh", tmp_path / "high.glb", tmp_path / "low.glb", "-o", tmp_path / "n.png", "--size", "16",
                 "--front", "1", "--rear", "1")
    assert res.exit_code == 0 and "overlapping uv islands" in res.stderr


def test_cli_cage(invoke, plane_files):
    d = plane_files
    low = read_mesh(d / "low.obj")
    cage = MeshData(low.positions + [0, 0, 0.5], low.faces, normals=low.normals, uvs=low.uvs)
    write_mesh(d / "cage.obj", cage)
    result = invoke("mesh", d / "high.ply", d / "low.obj", "-o", d / "n.exr", "--size", "16", "--cage", d / "cage.obj",
                    "--rear", "0.2", "--depth", "float", "--signed")
    assert result.exit_code == 0, result.stderr
    expected = np.array([-0.3, 0.0, 1.0]) / np.hypot(0.3, 1.0)
    np.testing.assert_allclose(read_image(d / "n.exr").pixels.reshape(-1, 3), np.tile(expected, (256, 1)), atol=1e-6)


def test_unwrap_welds_a_triangle_soup_first():
    sphere = uv_sphere(16, 8)
    p = sphere.positions[sphere.faces].reshape(-1, 3)  # every triangle on its own, as STL stores them
    soup = MeshData(p, np.arange(len(p)).reshape(-1, 3))
    prepared, vmapping = prepare_low(soup, "auto")
    np.testing.assert_array_equal(prepared.positions, soup.positions[vmapping])
    # far fewer vertices than corners: charts span many triangles
    assert prepared.n_vertices < 0.6 * len(p)


# ---------------------------------------------------------------------------------------------------
# The compiled kernels (bakekit/_meshkernels.c) against the numpy reference, bit for bit
# ---------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def kernel_case():
    """A displaced sphere with every 7th face turned inwards inside four inward-facing shells (backface
    skips, up to the limit and past it) and a short ray reach (plain misses too), baked onto a 16 x 8 sphere."""
    surface = displaced_sphere(120, 60)
    surface.faces[::7] = surface.faces[::7, ::-1].copy()
    parts = [surface] + [uv_sphere(96, 48, radius=r) for r in (1.012, 1.016, 1.020, 1.024)]
    for shell in parts[1:]:
        shell.faces = shell.faces[:, ::-1].copy()
    offsets = np.cumsum([0] + [len(p.positions) for p in parts[:-1]])
    high = MeshData(np.concatenate([p.positions for p in parts]),
                    np.concatenate([p.faces + o for p, o in zip(parts, offsets)]),
                    normals=np.concatenate([p.normals for p in parts]))
    low = uv_sphere(16, 8)
    return high, low, mikktspace(low.positions, low.normals, low.uvs, low.faces)


def require_compiled_kernels():
    """bakekit._meshkernels, built by setup.py at install: its absence fails (it is what makes the bake fast)."""
    try:
        from bakekit import _meshkernels
    except ImportError as error:
        pytest.fail(f"bakekit._meshkernels is not built ({error}): reinstall bakekit (make .venv/.installed-test)")
    return _meshkernels


def _both_paths(monkeypatch, bake):
    """``bake()`` through the compiled kernels, then through the numpy reference (``_KERNELS`` = [None])."""
    from bakekit import raycast

    require_compiled_kernels()

    monkeypatch.setattr(raycast, "_KERNELS", [])
    assert raycast.compiled_kernels() is not None
    compiled = bake()
    monkeypatch.setattr(raycast, "_KERNELS", [None])
    return compiled, bake()


def _assert_same_bits(a, b):
    for name in ("normals", "coverage", "misses"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert np.array_equal(x.view(np.uint32), y.view(np.uint32)), (name, np.abs(x - y).max())
    assert a.stats == b.stats


@pytest.mark.parametrize("options", [
    dict(samples=1), dict(samples=4), dict(samples=16), dict(space="object"), dict(bitangent="per-vertex"),
    dict(backfaces="accept"), dict(high_normals="face"), dict(cage=1.06), dict(samples=4, space="object", cage=1.06),
], ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()))
def test_compiled_kernels_match_the_numpy_reference(monkeypatch, kernel_case, options):
    high, low, tangents = kernel_case
    options = dict(options)
    scene = HighScene(high, options.pop("high_normals", "smooth"))
    if "cage" in options:
        options["cage"] = low.positions * options["cage"]
    compiled, reference = _both_paths(monkeypatch, lambda: bake_normals(
        low, scene, 48, 40, front=0.03, rear=0.03, corner_tangents=tangents, threads=2, **options))
    _assert_same_bits(compiled, reference)
    stats = compiled.stats
    assert stats["misses"] > 0 and stats["hits"] > 0
    if options.get("backfaces") != "accept":
        assert stats["backface_skips"] > 4 * 0.1 * stats["backface_first_hits"] > 0  # some rays skip 4 times


def test_compiled_kernels_match_with_groups_masks_and_tiles(monkeypatch, kernel_case):
    """Bake groups (one empty, the rest of LOW against everything), the adaptive second pass's texel mask and
    UDIM tiles go through the same kernels."""
    from bakekit.groups import BakeGroups
    from bakekit.meshbake import bake_normals_adaptive, bake_udim_tiles

    high, low, tangents = kernel_case
    centres = high.positions[high.faces].mean(axis=1)
    low_centres = low.positions[low.faces].mean(axis=1)
    group = np.where(low_centres[:, 2] > 0.3, 0, np.where(low_centres[:, 2] < -0.3, 1, -1))
    group[::5] = 2  # rays from these faces can hit nothing
    groups = BakeGroups(names=("north", "south", "none"), low_face_group=group.astype(np.int64),
                        high_faces=[np.flatnonzero(centres[:, 2] > 0), np.flatnonzero(centres[:, 2] < 0),
                                    np.zeros(0, dtype=np.int64)])
    scene = HighScene(high)
    common = dict(front=0.03, rear=0.03, corner_tangents=tangents, threads=2)
    compiled, reference = _both_paths(monkeypatch, lambda: bake_normals(low, scene, 40, 40, groups=groups, **common))
    _assert_same_bits(compiled, reference)
    compiled, reference = _both_paths(monkeypatch, lambda: bake_normals_adaptive(low, scene, 40, 40, tolerance=1.0,
                                                                                 **common))
    assert compiled.stats["resampled_texels"] > 0
    _assert_same_bits(compiled, reference)
    tiled = MeshData(low.positions, low.faces, normals=low.normals, uvs=low.uvs * [2.0, 1.0])
    compiled, reference = _both_paths(monkeypatch, lambda: bake_udim_tiles(
        tiled, scene, 24, 24, front=0.03, rear=0.03, threads=2))
    assert [t for t, _ in compiled] == [t for t, _ in reference] == [1001, 1002]
    for (_, a), (_, b) in zip(compiled, reference):
        _assert_same_bits(a, b)


@pytest.mark.parametrize("samples", [1, 4, 16])
def test_compiled_rasteriser_matches_the_numpy_reference(monkeypatch, rng, samples):
    """Overlapping, out-of-range, zero-area and edge-sharing triangles: the same samples, weights and overlaps."""
    from bakekit.raster import Rasteriser

    uv = rng.uniform(-0.2, 1.2, (120, 2))
    faces = rng.integers(0, 120, (80, 3))
    faces[:4, 1] = faces[:4, 0]  # zero uv area
    grid = grid_plane(6)
    uv = np.concatenate([uv, grid.uvs])
    faces = np.concatenate([faces, grid.faces + 120])  # shared edges through texel centres
    for rows in (5, 64):
        raster = Rasteriser(uv, faces, 37, 24, samples, band_rows=rows)
        compiled, reference = _both_paths(monkeypatch, lambda: [raster.band(*b) for b in raster.bands()])
        assert sum(b.overlapped for b in compiled) > 0
        for a, b in zip(compiled, reference):
            for name in ("texel", "sample", "triangle", "inside"):
                assert np.array_equal(getattr(a, name), getattr(b, name)), name
            assert np.array_equal(a.bary.view(np.uint64), b.bary.view(np.uint64))
            assert a.overlapped == b.overlapped


def test_compiled_kernels_refuse_bad_buffers():
    """The C side checks what it is handed: lengths, index ranges, ascending texels (no out-of-bounds access)."""
    _meshkernels = require_compiled_kernels()

    z = np.zeros
    with pytest.raises(ValueError, match="texel"):
        _meshkernels.accumulate_texels(2, np.array([1, 0]), z((2, 3)), z(2, bool), z(2, bool), 1, 4,
                                       z((4, 3), np.float32), z(4, np.float32), z(4, np.float32))
    with pytest.raises(ValueError, match="bytes"):
        _meshkernels.accumulate_texels(3, np.array([0, 1]), z((2, 3)), z(2, bool), z(2, bool), 1, 4,
                                       z((4, 3), np.float32), z(4, np.float32), z(4, np.float32))
    with pytest.raises(ValueError, match="no Embree"):
        _meshkernels.trace8(0, 0, 1, z((1, 3), np.float32), z((1, 3), np.float32), None, z(1, np.float32),
                            z(1, np.int32), z(1, np.float32), z(1, np.float32), z(1, np.float32),
                            z((1, 3), np.float32))


def test_compiled_bake_is_the_same_on_any_thread_count(monkeypatch, kernel_case):
    """Bands are fixed by rows and each band's packets by its samples, so 1, 2 or 3 threads give the same bits
    (bands of 2 rows here, so the threads share 20 of them)."""
    from bakekit import meshbake

    require_compiled_kernels()
    monkeypatch.setattr(meshbake, "_SAMPLES_PER_BAND", 2 * 40 * 4)
    high, low, tangents = kernel_case
    scene = HighScene(high)
    results = [bake_normals(low, scene, 40, 40, samples=4, front=0.03, rear=0.03, corner_tangents=tangents,
                            threads=threads) for threads in (1, 2, 3)]
    for other in results[1:]:
        _assert_same_bits(results[0], other)
