"""Parametric surfaces: analytic derivatives against long-double differences, frames, seams, poles, meshes."""
from __future__ import annotations

import numpy as np
import pytest

from bakekit.errors import OptionError
from bakekit.surfaces import SURFACE_TABLE, SURFACES, make_surface

PARAMS = {
    "plane": {"width": 2.0, "height": 0.5},
    "sphere": {"radius": 1.5},
    "cylinder": {"radius": 0.7, "length": 3.0},
    "torus": {"major_radius": 2.0, "minor_radius": 0.6},
}
NAMES = sorted(SURFACES)


def _points(n=300, seed=3):
    rng = np.random.default_rng(seed)
    return rng.uniform(0, 1, n), rng.uniform(0.001, 0.999, n)


@pytest.mark.parametrize("name", NAMES)
def test_derivatives_match_long_double_differences(name):
    """p_u, p_v, n_u, n_v against central differences in long double (error ~ h^2 f''' + eps/h ~ 1e-12)."""
    s = make_surface(name, **PARAMS[name])
    u, v = _points()
    pt = s.evaluate(u, v)
    ul, vl = u.astype(np.longdouble), v.astype(np.longdouble)
    h = np.longdouble(1e-7)
    plus_u, minus_u = s.evaluate(ul + h, vl), s.evaluate(ul - h, vl)
    plus_v, minus_v = s.evaluate(ul, vl + h), s.evaluate(ul, vl - h)
    for field, plus, minus in (("p_u", plus_u.p, minus_u.p), ("p_v", plus_v.p, minus_v.p),
                               ("n_u", plus_u.n, minus_u.n), ("n_v", plus_v.n, minus_v.n)):
        fd = ((plus - minus) / (2 * h)).astype(np.float64)
        np.testing.assert_allclose(getattr(pt, field), fd, rtol=0, atol=1e-8, err_msg=field)


@pytest.mark.parametrize("name", NAMES)
def test_normal_is_unit_cross_product_and_outward(name):
    s = make_surface(name, **PARAMS[name])
    u, v = _points()
    pt = s.evaluate(u, v)
    cross = np.cross(pt.p_u, pt.p_v)
    expected = cross / np.linalg.norm(cross, axis=-1, keepdims=True)
    np.testing.assert_allclose(pt.n, expected, rtol=0, atol=1e-14)
    if name == "sphere":
        np.testing.assert_allclose(pt.p, 1.5 * pt.n, atol=1e-14)
    if name == "cylinder":
        assert np.all(np.sum(pt.n * pt.p, -1) > 0)
    if name == "torus":
        ring = pt.p.copy()
        ring[:, 1] = 0
        centre = 2.0 * ring / np.linalg.norm(ring, axis=-1, keepdims=True)  # tube centre circle
        np.testing.assert_allclose(pt.p - centre, 0.6 * pt.n, atol=1e-14)


@pytest.mark.parametrize("name", NAMES)
def test_frame_and_coefficients(name):
    """T = p_u/|p_u|, B = n x T, N = n, orthonormal, right-handed; p_u = a T, p_v = b B, n_u = alpha T, n_v = beta B."""
    s = make_surface(name, **PARAMS[name])
    u, v = _points()
    pt = s.evaluate(u, v)
    t, b, n = s.frame_vectors(u, v)
    np.testing.assert_allclose(t, pt.p_u / np.linalg.norm(pt.p_u, axis=-1, keepdims=True), atol=1e-14)
    np.testing.assert_allclose(b, np.cross(n, t), atol=1e-15)
    np.testing.assert_allclose(n, pt.n, atol=0)
    np.testing.assert_allclose(np.einsum("ij,ij->i", t, b), 0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(np.stack([t, b, n], axis=-1)), 1.0, atol=1e-14)
    co = s.coefficients(u, v)
    for field, coef, axis in (("p_u", co.a, t), ("p_v", co.b, b), ("n_u", co.alpha, t), ("n_v", co.beta, b)):
        np.testing.assert_allclose(getattr(pt, field), np.asarray(coef)[..., None] * axis, atol=1e-13,
                                   err_msg=field)
    assert np.all(np.asarray(co.a) > 0) and np.all(np.asarray(co.b) > 0)


@pytest.mark.parametrize("name", ["sphere", "cylinder", "torus"])
def test_periodic_seams_match(name):
    s = make_surface(name, **PARAMS[name])
    t = np.linspace(0.001, 0.999, 101)
    seams = [((np.zeros_like(t), t), (np.ones_like(t), t))]
    if name == "torus":
        seams.append(((t, np.zeros_like(t)), (t, np.ones_like(t))))
    for first, second in seams:
        a, b = s.evaluate(*first), s.evaluate(*second)
        for field in ("p", "p_u", "p_v", "n", "n_u", "n_v"):
            np.testing.assert_allclose(getattr(a, field), getattr(b, field), atol=1e-14, err_msg=field)
        for fa, fb in zip(s.frame_vectors(*first), s.frame_vectors(*second)):
            np.testing.assert_allclose(fa, fb, atol=1e-15)


def test_sphere_poles_fallback_frame_is_finite_and_continuous():
    s = make_surface("sphere", radius=1.0)
    u = np.linspace(0, 1, 257)
    for pole, sign in ((0.0, -1.0), (1.0, 1.0)):
        pt = s.evaluate(u, np.full_like(u, pole))
        np.testing.assert_allclose(pt.p_u, 0, atol=1e-15)  # the singularity is real
        np.testing.assert_allclose(pt.p, [[0, sign, 0]] * len(u), atol=1e-15)  # one point for every u
        t, b, n = s.frame_vectors(u, np.full_like(u, pole))
        for vec in (t, b, n):
            assert np.isfinite(vec).all()
            np.testing.assert_allclose(np.linalg.norm(vec, axis=-1), 1, atol=1e-15)
        np.testing.assert_allclose(n, [[0, sign, 0]] * len(u), atol=1e-15)
        np.testing.assert_allclose(t, np.stack([np.cos(2 * np.pi * u), 0 * u, -np.sin(2 * np.pi * u)], -1),
                                   atol=1e-15)
        # the pole frame is the limit of the frame inside: continuous in v
        inside = 1e-9 if pole == 0 else 1 - 1e-9
        for f_pole, f_in in zip((t, b, n), s.frame_vectors(u, np.full_like(u, inside))):
            assert np.max(np.linalg.norm(f_pole - f_in, axis=-1)) < 1e-8
        # and continuous along the pole row: neighbours differ by the row step's angle
        step = np.linalg.norm(np.diff(t, axis=0), axis=-1)
        assert np.max(step) < 2 * np.pi / 256 * 1.001


@pytest.mark.parametrize("name", NAMES)
def test_long_double_evaluation(name):
    s = make_surface(name, **PARAMS[name])
    u, v = _points(20)
    pt = s.evaluate(u.astype(np.longdouble), v.astype(np.longdouble))
    assert pt.p.dtype == np.longdouble and pt.n_v.dtype == np.longdouble
    np.testing.assert_allclose(pt.p.astype(np.float64), s.evaluate(u, v).p, atol=1e-14)


@pytest.mark.parametrize("name", NAMES)
def test_tessellation_matches_the_surface_and_frame(name):
    s = make_surface(name, **PARAMS[name])
    nu, nv = 24, 12
    m = s.tessellate(nu, nv)
    assert m["positions"].shape == ((nu + 1) * (nv + 1), 3)
    assert m["faces"].dtype == np.int64 and m["faces"].shape[1] == 3
    assert m["faces"].min() >= 0 and m["faces"].max() < len(m["positions"])
    expected_faces = 2 * nu * nv - (2 * nu if name == "sphere" else 0)
    assert len(m["faces"]) == expected_faces
    uv = m["uvs"]
    assert uv.min() == 0.0 and uv.max() == 1.0
    pt = s.evaluate(uv[:, 0], uv[:, 1])
    np.testing.assert_allclose(m["positions"], pt.p, atol=0)
    np.testing.assert_allclose(m["normals"], pt.n, atol=0)
    t, b, n = s.frame_vectors(uv[:, 0], uv[:, 1])
    np.testing.assert_allclose(m["tangents"][:, :3], t, atol=0)
    np.testing.assert_array_equal(m["tangents"][:, 3], 1.0)  # B = n x T: w = +1 everywhere
    # what a consumer rebuilds, B = w cross(N, T), is the baked frame
    np.testing.assert_allclose(m["tangents"][:, 3:] * np.cross(m["normals"], m["tangents"][:, :3]), b, atol=1e-15)
    # counter-clockwise seen from outside, and no degenerate triangle (pole triangles dropped)
    p = m["positions"]
    f = m["faces"]
    face_n = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    area = np.linalg.norm(face_n, axis=-1)
    assert area.min() > 1e-6
    centroid_n = m["normals"][f].sum(axis=1)
    assert np.all(np.einsum("ij,ij->i", face_n, centroid_n) > 0)


@pytest.mark.parametrize("name", ["sphere", "cylinder", "torus"])
def test_tessellation_duplicates_seams(name):
    s = make_surface(name, **PARAMS[name])
    m = s.tessellate(8, 6)
    grid = m["positions"].reshape(7, 9, 3)
    uvs = m["uvs"].reshape(7, 9, 2)
    np.testing.assert_allclose(grid[:, 0], grid[:, -1], atol=1e-14)  # same place ...
    assert np.all(uvs[:, 0, 0] == 0) and np.all(uvs[:, -1, 0] == 1)   # ... different, continuous UVs
    if name == "torus":
        np.testing.assert_allclose(grid[0], grid[-1], atol=1e-14)


def test_make_surface_errors():
    with pytest.raises(OptionError, match=r"^surface: unknown surface 'cube'; valid: plane, sphere"):
        make_surface("cube")
    with pytest.raises(OptionError, match=r"^radius: does not apply to the plane"):
        make_surface("plane", radius=2)
    with pytest.raises(OptionError, match=r"^minor_radius: must be less than major_radius"):
        make_surface("torus", major_radius=1, minor_radius=1)
    for bad in (0, -1, float("nan"), float("inf")):
        with pytest.raises(OptionError, match=r"^radius: must be a finite number greater than 0"):
            make_surface("sphere", radius=bad)
    with pytest.raises(OptionError, match="tessellation"):
        make_surface("torus").tessellate(2, 8)
    assert make_surface("cylinder", radius=None).radius == 1.0  # None takes the default


def test_table_lists_every_surface():
    assert [row["surface"] for row in SURFACE_TABLE] == list(SURFACES)
    for row in SURFACE_TABLE:
        assert {"p", "domain", "coefficients", "singular"} <= set(row)
