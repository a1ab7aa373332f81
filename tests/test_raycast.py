"""bakekit.raycast: the one Embree scene and caster (both paths: ctypes 16-ray packets and embreex)."""
import numpy as np
import pytest

from bakekit import raycast
from bakekit.errors import MeshError
from bakekit.raycast import RayScene

UNIT = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
F32_EPS = float(np.finfo(np.float32).eps)


@pytest.fixture(params=["packets", "embreex"])
def path(request):
    if request.param == "packets" and RayScene(UNIT, [[0, 1, 2]], backend="packets").path != "packets":
        pytest.skip("the ctypes Embree 4 library is not usable here")
    return request.param


def scene(positions, faces, path):
    s = RayScene(positions, faces, backend=path)
    assert s.path == path
    return s


def _sphere(subdivisions=3):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(m.vertices, float), np.asarray(m.faces)


@pytest.mark.parametrize("refine", [False, True])
def test_unit_triangle_hit_and_misses(path, refine):
    s = scene(UNIT, [[0, 1, 2]], path)
    origins = np.array([[0.2, 0.3, 1.0], [2.0, 2.0, 1.0], [0.6, 0.6, 1.0], [0.2, 0.3, -1.0]])
    d = np.array([[0.0, 0.0, -1.0]] * 4)
    h = s.cast(origins, d, refine=refine)
    assert h.triangle.tolist() == [0, -1, -1, -1]  # inside, beside, beyond the hypotenuse, behind the ray
    assert h.triangle.dtype == np.int64
    # float32 Embree: t and (u, v) to a few ulps; refined: float64 exact
    tol = 1e-12 if refine else 4 * F32_EPS
    np.testing.assert_allclose(h.t[0], 1.0, atol=tol)
    np.testing.assert_allclose(h.bary[0], [0.5, 0.2, 0.3], atol=tol)
    assert np.isfinite(h.bary).all() and np.isfinite(h.t).all()
    assert h.ng[0, 2] > 0  # counter-clockwise seen from +z: Ng = cross(p1 - p0, p2 - p0) = +z
    assert (h.skipped == 0).all()


def test_tnear_and_tfar_bound_the_ray(path):
    # two parallel triangles, z = 0 and z = -1; rays from z = 1 down
    positions = np.concatenate([UNIT, UNIT - [0, 0, 1.0]])
    s = scene(positions, [[0, 1, 2], [3, 4, 5]], path)
    o = np.array([0.25, 0.25, 1.0])
    d = np.array([[0.0, 0.0, -1.0]] * 5)
    tnear = np.array([0.0, 0.5, 1.5, 2.5, 0.0])
    tfar = np.array([5.0, 5.0, 5.0, 5.0, 0.5])
    h = s.cast(o, d, tfar=tfar, tnear=tnear)
    assert h.triangle.tolist() == [0, 0, 1, -1, -1]
    np.testing.assert_allclose(h.t[:3], [1.0, 1.0, 2.0], atol=8 * F32_EPS)
    np.testing.assert_allclose(h.t[3:], tfar[3:], rtol=F32_EPS)  # a miss reports tfar
    # scalar bounds broadcast
    assert s.cast(o, d[:1], tfar=0.99).triangle.tolist() == [-1]
    assert s.cast(o, d[:1], tfar=1.01).triangle.tolist() == [0]
    assert s.cast(o, d[:1], tnear=1.01).triangle.tolist() == [1]


def test_centre_shift_keeps_precision_at_1e5(path, rng):
    positions, faces = _sphere()
    n = 2000
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    origins = rng.uniform(-0.3, 0.3, (n, 3))
    base = scene(positions, faces, path).cast(origins, d, refine=True)
    assert base.hit.all()
    for offset in (np.full(3, 1e5), np.array([1e5, -2e5, 3e5])):
        far = scene(positions + offset, faces, path).cast(origins + offset, d, refine=True)
        # same inputs in Embree's frame up to the float64 rounding of the offset (~1e-11): the same faces
        # and, refined in float64, the same hits to that rounding over a unit-size triangle
        assert (far.triangle == base.triangle).all()
        np.testing.assert_allclose(far.t, base.t, rtol=0, atol=1e-9)
        np.testing.assert_allclose(far.bary, base.bary, rtol=0, atol=1e-9)
        # Embree's own float32 answer is also offset-independent to ~ulps of the unit sphere
        raw = scene(positions + offset, faces, path).cast(origins + offset, d)
        np.testing.assert_allclose(raw.t, base.t, rtol=0, atol=1e-5)


def test_refined_hits_lie_on_the_ray_and_the_triangle(path, rng):
    positions, faces = _sphere(2)
    n = 500
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = rng.uniform(-0.2, 0.2, (n, 3))
    h = scene(positions, faces, path).cast(o, d, refine=True)
    p_bary = np.einsum("nk,nkc->nc", h.bary, positions[faces[h.triangle]])
    np.testing.assert_allclose(p_bary, o + h.t[:, None] * d, atol=1e-12)
    assert (h.bary >= 0).all()


def test_backface_skip_passes_over_faces_turned_away(path):
    # z = 0.5 turned away from rays going down (clockwise seen from above), z = 0 facing them
    positions = np.concatenate([UNIT + [0, 0, 0.5], UNIT])
    s = scene(positions, [[0, 2, 1], [3, 4, 5]], path)
    o, d = np.array([[0.25, 0.25, 1.0]]), np.array([[0.0, 0.0, -1.0]])
    accept = s.cast(o, d, tfar=5.0)
    assert accept.triangle.tolist() == [0] and accept.skipped.tolist() == [0]
    skip = s.cast(o, d, tfar=5.0, backfaces="skip")
    assert skip.triangle.tolist() == [1] and skip.skipped.tolist() == [1]
    np.testing.assert_allclose(skip.t, 1.0, atol=1e-5)
    assert s.cast(o, d, tfar=0.9, backfaces="skip").triangle.tolist() == [-1]  # ends before the front face


def test_occluded(path):
    s = scene(UNIT, [[0, 1, 2]], path)
    o = np.array([[0.2, 0.2, 1.0], [0.2, 0.2, 1.0], [3.0, 0.0, 1.0]])
    d = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    assert s.occluded(o, d).tolist() == [True, False, False]


def test_chunks_join_in_order(monkeypatch, path, rng):
    positions, faces = _sphere(2)
    n = 101
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    s = scene(positions, faces, path)
    whole = s.cast(np.zeros(3), d, tnear=np.full(n, 0.01))
    monkeypatch.setattr(raycast, "CHUNK", 7)
    parts = s.cast(np.zeros(3), d, tnear=np.full(n, 0.01))
    assert (parts.triangle == whole.triangle).all()
    np.testing.assert_array_equal(parts.t, whole.t)
    np.testing.assert_array_equal(parts.bary, whole.bary)


def test_both_paths_agree(rng):
    positions, faces = _sphere(3)
    if RayScene(positions, faces, backend="packets").path != "packets":
        pytest.skip("the ctypes Embree 4 library is not usable here")
    n = 3001  # not a multiple of 16: a partly filled last packet
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = rng.uniform(-0.5, 0.5, (n, 3))
    a = RayScene(positions, faces, backend="packets").cast(o, d)
    b = RayScene(positions, faces, backend="embreex").cast(o, d)
    assert (a.triangle == b.triangle).all()
    np.testing.assert_allclose(a.t, b.t, rtol=0, atol=1e-6)
    np.testing.assert_allclose(a.bary, b.bary, rtol=0, atol=1e-5)


def test_environment_selects_embreex(monkeypatch):
    monkeypatch.setenv("BAKEKIT_EMBREE", "embreex")
    assert RayScene(UNIT, [[0, 1, 2]]).path == "embreex"


def test_refuses_an_empty_mesh_and_unknown_options():
    with pytest.raises(MeshError):
        RayScene(np.zeros((3, 3)), np.zeros((0, 3), dtype=int))
    with pytest.raises(ValueError):
        RayScene(UNIT, [[0, 1, 2]], backend="optix")
    with pytest.raises(ValueError):
        RayScene(UNIT, [[0, 1, 2]]).cast(UNIT[:1], [[0, 0, -1.0]], backfaces="maybe")


def test_bounds_are_numpy_s_per_axis_minimum_and_maximum():
    from bakekit.geometry import bounds

    rng = np.random.default_rng(7)
    for points in (rng.normal(size=(1, 3)), rng.normal(size=(1000, 3)) * 1e6, rng.integers(-5, 5, (77, 3)) * 1.0):
        lo, hi = bounds(points)
        assert np.array_equal(lo, points.min(axis=0)) and np.array_equal(hi, points.max(axis=0))
        assert lo.shape == hi.shape == (3,) and lo.dtype == np.float64
