"""Perturbed normals against closed forms, an independent displaced mesh and high precision; folds, poles,
seams, bump images and the ``bakekit bump`` command."""
from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import assert_one_line_error
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bakekit import bump as B
from bakekit import expr as E
from bakekit.encode import angular_error_deg, decode_vectors
from bakekit.errors import BakeError, InputError, OptionError
from bakekit.surfaces import make_surface

THREE_TERMS = "0.02*sin(16*pi*u)*sin(8*pi*v) + 0.01*cos(12*pi*u)*cos(6*pi*v) + 0.005*sin(40*pi*(u+v))"
SURFACES = {
    "plane": {"width": 2.0, "height": 0.5},
    "sphere": {"radius": 1.5},
    "cylinder": {"radius": 0.7, "length": 3.0},
    "torus": {"major_radius": 2.0, "minor_radius": 0.6},
}


def grid(w, h):
    return ((np.arange(w) + 0.5) / w)[None, :], (1.0 - (np.arange(h) + 0.5) / h)[:, None]


# --------------------------------------------------------------------------------------------------
# Closed forms
# --------------------------------------------------------------------------------------------------
def test_plane_closed_form_to_rounding():
    """On the plane n' ~ (-d_u / W, -d_v / H, 1) in its frame (CONVENTIONS.md §2), for both models."""
    s = make_surface("plane", width=2.0, height=0.5)
    u, v = grid(64, 48)
    e = E.parse(THREE_TERMS)
    _, d_u, d_v = e.evaluate(u, v)
    expected = np.stack(np.broadcast_arrays(-d_u / 2.0, -d_v / 0.5, 1.0), axis=-1)
    expected /= np.linalg.norm(expected, axis=-1, keepdims=True)
    for model in ("exact", "blinn"):
        n = B.perturbed_normals(s, e, u, v, model=model)
        np.testing.assert_allclose(n, expected, rtol=0, atol=4e-16)
    np.testing.assert_allclose(B.perturbed_normals(s, e, u, v, space="object"), expected, atol=4e-16)


@pytest.mark.parametrize("name", ["sphere", "cylinder", "torus"])
def test_constant_bump_leaves_normals_unchanged(name):
    s = make_surface(name, **SURFACES[name])
    u, v = grid(32, 32)
    n = B.perturbed_normals(s, "0.1", u, v, model="exact")
    np.testing.assert_allclose(n, np.broadcast_to([0.0, 0.0, 1.0], n.shape), atol=1e-15)
    world = B.perturbed_normals(s, "0.1", u, v, model="exact", space="object")
    np.testing.assert_allclose(world, s.evaluate(u, v).n, atol=1e-15)


@pytest.mark.parametrize("name", list(SURFACES))
@pytest.mark.parametrize("model", ["exact", "blinn"])
def test_frame_formula_equals_vector_cross_product(name, model):
    """The per-texel formula is the seed's cross product written out, not an approximation."""
    s = make_surface(name, **SURFACES[name])
    rng = np.random.default_rng(5)
    u, v = rng.uniform(0, 1, 3000), rng.uniform(0.001, 0.999, 3000)
    e = E.parse(THREE_TERMS)
    d, d_u, d_v = e.evaluate(u, v)
    world, tangent = B.perturbed_normals_vector(s, d, d_u, d_v, u, v, model=model)
    assert np.max(angular_error_deg(B.perturbed_normals(s, e, u, v, model=model), tangent)) < 1e-11
    assert np.max(angular_error_deg(B.perturbed_normals(s, e, u, v, model=model, space="object"), world)) < 1e-11


@pytest.mark.parametrize("name", ["sphere", "torus"])
def test_exact_agrees_with_long_double_reference(name):
    """Long-double surface and cross product, complex-step derivatives: an independent evaluation."""
    s = make_surface(name, **SURFACES[name])
    rng = np.random.default_rng(11)
    u, v = rng.uniform(0, 1, 2000), rng.uniform(0.001, 0.999, 2000)
    e = E.parse(THREE_TERMS)
    ul, vl = u.astype(np.longdouble), v.astype(np.longdouble)
    d = np.asarray(e.value(ul, vl))
    c_u, c_v = E.complex_step_derivatives(e, ul, vl)
    _, reference = B.perturbed_normals_vector(s, d, c_u, c_v, ul, vl)
    err = angular_error_deg(B.perturbed_normals(s, e, u, v), reference.astype(np.float64))
    assert err.max() < 1e-9  # the target is 1e-6 deg; float64 rounding gives ~1e-12


@pytest.mark.parametrize("name", ["plane", "sphere", "cylinder", "torus"])
def test_agrees_with_face_normals_of_a_displaced_mesh(name):
    """Tessellate p + d n finely; each quad's face normal (its two triangles' area-weighted sum, the cross
    product of the diagonals) approximates the normal at the quad centre to second order in the spacing.
    Check the error is small and falls ~4x per halving: the agreement is the tessellation's own error."""
    s = make_surface(name, **SURFACES[name])
    e = E.parse("0.03*sin(6*pi*u)*sin(4*pi*v) + 0.02*cos(2*pi*(u+v))")
    errors, blinn_errors = [], []
    for n in (64, 128):
        m = s.tessellate(n, n)
        uv = m["uvs"]
        d = np.asarray(e.value(uv[:, 0], uv[:, 1]))
        p = (m["positions"] + d[:, None] * m["normals"]).reshape(n + 1, n + 1, 3)
        a, b, c, dd = p[:-1, :-1], p[:-1, 1:], p[1:, 1:], p[1:, :-1]
        face = np.cross(c - a, dd - b)
        face /= np.linalg.norm(face, axis=-1, keepdims=True)
        cu, cv = ((np.arange(n) + 0.5) / n)[None, :], ((np.arange(n) + 0.5) / n)[:, None]
        rows = slice(4, -4) if name == "sphere" else slice(None)  # the bump is not smooth at the poles
        errors.append(angular_error_deg(face, B.perturbed_normals(s, e, cu, cv, space="object"))[rows].max())
        blinn_errors.append(angular_error_deg(face, B.perturbed_normals(s, e, cu, cv, model="blinn",
                                                                         space="object"))[rows].max())
    assert errors[1] < 0.2  # ~ (spacing)^2 x third derivatives of p + d n; measured 0.01-0.1 deg at 128^2
    assert errors[0] / errors[1] > 3.5  # second order: the error is the tessellation's
    if name in ("sphere", "torus"):
        assert blinn_errors[1] > 3 * errors[1]  # blinn's error does not go away with refinement


# --------------------------------------------------------------------------------------------------
# Poles, seams, properties
# --------------------------------------------------------------------------------------------------
def test_sphere_pole_rows_finite_and_continuous():
    s = make_surface("sphere")
    # a bump smooth on the sphere: its u-dependence fades like cos(latitude)^2 at the poles
    bump = "0.02*cos(pi*(v-0.5))^2*sin(8*pi*u) + 0.03*cos(4*pi*v)"
    w, h = 256, 128
    res = B.bake_bump_arrays(s, bump, w, h)
    n = res.normals.astype(np.float64)
    assert np.isfinite(n).all()
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-6)
    for row, nxt in ((0, 1), (h - 1, h - 2)):
        along = angular_error_deg(n[row], np.roll(n[row], 1, axis=0))
        across = angular_error_deg(n[row], n[nxt])
        assert along.max() < 1.0 and across.max() < 2.0
    # exactly on the pole (a tessellation vertex), the meridian fallback: finite, unit
    u = np.linspace(0, 1, 33)
    for pole in (0.0, 1.0):
        n_pole = B.perturbed_normals(s, bump, u, np.full_like(u, pole))
        assert np.isfinite(n_pole).all()
        np.testing.assert_allclose(np.linalg.norm(n_pole, axis=-1), 1.0, atol=1e-15)
        inside = B.perturbed_normals(s, bump, u, np.full_like(u, 1e-7 if pole == 0 else 1 - 1e-7))
        assert angular_error_deg(n_pole, inside).max() < 1e-3


def test_sphere_poles_with_a_tearing_bump_stay_finite():
    s = make_surface("sphere")
    res = B.bake_bump_arrays(s, "0.05*sin(8*pi*u)", 128, 64)
    assert np.isfinite(res.normals).all()
    stats, warnings = B.seam_report(s, E.parse("0.05*sin(8*pi*u)"))
    assert any("pole v = 0" in w for w in warnings) and stats["pole_v0_spread"] > 0.09
    n = B.perturbed_normals(s, "0.05*sin(8*pi*u)", np.linspace(0, 1, 9), np.zeros(9))
    assert np.isfinite(n).all()


def _periodic_expressions():
    """Random grammar expressions over periodic inputs, so the bump itself is continuous across seams."""
    leaf = st.sampled_from(["cos(2*pi*u)", "sin(2*pi*u)", "cos(4*pi*u)", "cos(2*pi*v)", "sin(2*pi*v)",
                            "0.5", "2", "pi"])

    def extend(children):
        binary = st.tuples(children, st.sampled_from(["+", "-", "*"]), children).map(
            lambda t: f"({t[0]} {t[1]} {t[2]})")
        unary = st.tuples(st.sampled_from(["sin", "cos", "atan", "tanh"]), children).map(
            lambda t: f"{t[0]}({t[1]})")
        return st.one_of(binary, unary, children.map(lambda c: f"-{c}"))

    return st.recursive(leaf, extend, max_leaves=6)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=_periodic_expressions(), amplitude=st.floats(1e-4, 0.05), name=st.sampled_from(["sphere", "cylinder",
                                                                                            "torus"]))
def test_random_bumps_unit_finite_and_continuous_across_seams(text, amplitude, name):
    s = make_surface(name, **SURFACES[name])
    e = E.parse(f"{amplitude!r}*({text})")
    t = np.linspace(0.003, 0.997, 41)
    u, v = grid(24, 24)
    n = B.perturbed_normals(s, e, u, v)
    assert np.isfinite(n).all()
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-14)
    seams = [((np.zeros_like(t), t), (np.ones_like(t), t))]
    if name == "torus":
        seams.append(((t, np.zeros_like(t)), (t, np.ones_like(t))))
    for first, second in seams:
        for space in ("tangent", "object"):
            gap = angular_error_deg(B.perturbed_normals(s, e, *first, space=space),
                                    B.perturbed_normals(s, e, *second, space=space))
            assert gap.max() < 1e-6


_ANY = st.recursive(
    st.sampled_from(["u", "v", "0.5", "2", "pi"]),
    lambda c: st.one_of(
        st.tuples(c, st.sampled_from(["+", "-", "*", "/", "^"]), c).map(lambda t: f"({t[0]}{t[1]}{t[2]})"),
        st.tuples(st.sampled_from(["log", "sqrt", "sin", "exp", "tan", "abs", "acos"]), c).map(
            lambda t: f"{t[0]}({t[1]})")),
    max_leaves=6)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=_ANY, name=st.sampled_from(list(SURFACES)))
def test_any_grammar_bump_is_unit_and_finite_or_a_located_error(text, name):
    s = make_surface(name, **SURFACES[name])
    try:
        e = E.parse(f"0.01*({text})")
    except E.ExpressionError:
        return  # a constant that does not fold to a finite number
    try:
        res = B.bake_bump_arrays(s, e, 16, 16, on_fold="clamp")
    except E.ExpressionDomainError as err:
        assert "(u, v) = (" in str(err)
        assert 0 <= err.u <= 1 and 0 <= err.v <= 1
        return
    assert np.isfinite(res.normals).all()
    np.testing.assert_allclose(np.linalg.norm(res.normals.astype(np.float64), axis=-1), 1.0, atol=1e-6)
    assert res.normals[..., 2].min() >= 0.0  # clamp keeps every normal in the upper hemisphere


def test_seam_report_warns_about_non_periodic_bumps():
    s = make_surface("torus")
    _, warnings = B.seam_report(s, E.parse("0.01*sin(32*pi*u)*sin(8*pi*v)"))
    assert warnings == []
    _, warnings = B.seam_report(s, E.parse("0.01*u"))
    assert any("not periodic in u" in w for w in warnings)
    _, warnings = B.seam_report(s, E.parse("0.01*abs(u-0.5)"))  # continuous, slope jumps
    assert any("slope is not periodic in u" in w for w in warnings)


# --------------------------------------------------------------------------------------------------
# Folds and models
# --------------------------------------------------------------------------------------------------
def test_folds_counted_and_policies():
    """Torus tube r = 0.25 with d = 0.3 sin(2 pi v): where d <= -r the tube collapses and turns over."""
    s = make_surface("torus", major_radius=1.0, minor_radius=0.25)
    w, h = 32, 200
    _, v = grid(w, h)
    expected_rows = int(np.sum(1.0 + 0.3 * np.sin(2 * np.pi * v[:, 0]) / 0.25 <= B.FOLD_EPS * 1.5))
    assert expected_rows > 0
    keep = B.bake_bump_arrays(s, "0.3*sin(2*pi*v)", w, h, on_fold="keep")
    assert keep.stats["folded_texels"] == expected_rows * w
    assert keep.normals[..., 2].min() < 0  # the geometric normal of the folded sheet
    clamp = B.bake_bump_arrays(s, "0.3*sin(2*pi*v)", w, h, on_fold="clamp")
    assert clamp.normals[..., 2].min() >= 0
    np.testing.assert_allclose(np.linalg.norm(clamp.normals, axis=-1), 1.0, atol=1e-6)
    mirror = B.bake_bump_arrays(s, "0.3*sin(2*pi*v)", w, h, on_fold="mirror")
    np.testing.assert_allclose(mirror.normals[..., 2], np.abs(keep.normals[..., 2]), atol=1e-7)
    with pytest.raises(BakeError, match=r"folds the surface at \d+ texels.*\(u, v\) = \("):
        B.bake_bump_arrays(s, "0.3*sin(2*pi*v)", w, h, on_fold="error")
    first = keep.stats["first_fold"]
    assert 1.0 + 0.3 * np.sin(2 * np.pi * first["v"]) / 0.25 <= 0
    # blinn never folds
    assert B.bake_bump_arrays(s, "0.3*sin(2*pi*v)", w, h, model="blinn").stats["folded_texels"] == 0


def test_model_auto_picks_what_the_tolerance_allows():
    s = make_surface("torus")
    small = B.bake_bump_arrays(s, "0.0005*sin(8*pi*u)*sin(4*pi*v)", 64, 64, model="auto", tolerance=0.1)
    assert small.model == "blinn" and small.stats["blinn_max_error_deg"] <= 0.1
    big = B.bake_bump_arrays(s, "0.05*sin(8*pi*u)*sin(4*pi*v)", 64, 64, model="auto", tolerance=0.1)
    assert big.model == "exact" and big.stats["blinn_max_error_deg"] > 0.1
    exact = B.bake_bump_arrays(s, "0.05*sin(8*pi*u)*sin(4*pi*v)", 64, 64, model="exact")
    np.testing.assert_array_equal(big.normals, exact.normals)


def test_blinn_error_grows_with_amplitude_squared():
    """Dropping d n_u changes the tilt by O(d * slope): doubling the amplitude quadruples the error."""
    s = make_surface("sphere")
    errs = [B.bake_bump_arrays(s, f"{a}*sin(8*pi*u)*sin(4*pi*v)", 64, 64, model="blinn").stats[
        "blinn_max_error_deg"] for a in (0.001, 0.002)]
    assert 3.8 < errs[1] / errs[0] < 4.2


def test_bad_options():
    s = make_surface("plane")
    with pytest.raises(OptionError, match="^model:"):
        B.bake_bump_arrays(s, "u", 4, 4, model="phong")
    with pytest.raises(OptionError, match="^on_fold:"):
        B.bake_bump_arrays(s, "u", 4, 4, on_fold="ignore")
    with pytest.raises(OptionError, match="^space:"):
        B.bake_bump_arrays(s, "u", 4, 4, space="world")
    with pytest.raises(OptionError, match="^tolerance:"):
        B.bake_bump_arrays(s, "u", 4, 4, tolerance=-1)


def test_nan_bump_reports_uv():
    s = make_surface("sphere")
    with pytest.raises(E.ExpressionDomainError, match=r"^bump: column 6: log\(\(v - 0.5\)\) is NaN at \(u, v\)"):
        B.bake_bump_arrays(s, "0.01*log(v - 0.5)", 16, 16)


# --------------------------------------------------------------------------------------------------
# Bump images
# --------------------------------------------------------------------------------------------------
def test_bump_map_samples_and_derivatives():
    w, h = 32, 16
    u, v = grid(w, h)
    ramp = np.broadcast_to(3.0 * u + 2.0 * v, (h, w))  # linear in (u, v): derivatives exact inside
    bm = B.BumpMap(ramp, scale=0.5)
    d, d_u, d_v = bm.evaluate(u, v)
    np.testing.assert_allclose(d, 0.5 * ramp, atol=1e-14)
    np.testing.assert_allclose(d_u[:, 1:-1], 1.5, atol=1e-12)
    np.testing.assert_allclose(d_v[1:-1], 1.0, atol=1e-12)
    # between texel centres the bilinear value of a linear ramp is exact too
    uu, vv = np.array([0.3, 0.61]), np.array([0.4, 0.77])
    np.testing.assert_allclose(bm.evaluate(uu, vv)[0], 0.5 * (3 * uu + 2 * vv), atol=1e-12)


def test_bump_map_wraps_on_periodic_surfaces():
    w = 64
    u, v = grid(w, 8)
    field = np.broadcast_to(np.sin(2 * np.pi * u), (8, w))
    bm = B.BumpMap(field, wrap_u=True)
    _, d_u, _ = bm.evaluate(u, v)
    k = 2 * np.pi / w  # central differences: slope * sin(k)/k
    np.testing.assert_allclose(d_u, 2 * np.pi * np.cos(2 * np.pi * u) * np.sin(k) / k * np.ones((8, 1)), atol=1e-12)
    np.testing.assert_allclose(bm.evaluate(np.array([0.0]), np.array([0.5]))[0],
                               bm.evaluate(np.array([1.0]), np.array([0.5]))[0], atol=1e-15)
    with pytest.raises(InputError, match="not finite at row 1, column 2"):
        bad = np.zeros((3, 4))
        bad[1, 2] = np.nan
        B.BumpMap(bad)


# --------------------------------------------------------------------------------------------------
# The command
# --------------------------------------------------------------------------------------------------
def test_cli_bakes_what_the_library_computes(invoke, tmp_path):
    from bakekit.io.images import read_image

    out = tmp_path / "n.png"
    r = invoke("bump", "--surface", "torus", "--bump", THREE_TERMS, "--size", "64x32", "-o", out, "--json")
    assert r.exit_code == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["choices"]["model"] == "exact" and summary["stats"]["folded_texels"] == 0
    img = read_image(out)
    assert img.pixels.shape == (32, 64, 3) and img.depth == "8"
    u, v = grid(64, 32)
    expected = B.perturbed_normals(make_surface("torus"), THREE_TERMS, u, v)
    err = angular_error_deg(decode_vectors(img.pixels), expected)
    assert err.max() < 0.5  # 8-bit quantisation: at most half a step per component


def test_cli_object_space_y_down_and_float(invoke, tmp_path):
    from bakekit.io.images import read_image

    s = make_surface("sphere", radius=2.0)
    u, v = grid(32, 16)
    out = tmp_path / "o.exr"
    r = invoke("bump", "--surface", "sphere", "--radius", "2", "--bump", "0.01*cos(6*pi*v)", "--size", "32x16",
               "--space", "object", "--signed", "--depth", "float", "-o", out)
    assert r.exit_code == 0, r.stderr
    np.testing.assert_allclose(read_image(out).pixels, B.perturbed_normals(s, "0.01*cos(6*pi*v)", u, v,
                                                                           space="object"), atol=1e-6)
    out = tmp_path / "y.exr"
    r = invoke("bump", "--surface", "sphere", "--bump", "0.01*cos(6*pi*v)", "--size", "32x16", "--y-down",
               "--signed", "-o", out, "--layout", "rg")
    assert r.exit_code == 0, r.stderr
    px = read_image(out).pixels
    expected = B.perturbed_normals(make_surface("sphere"), "0.01*cos(6*pi*v)", u, v)
    np.testing.assert_allclose(px[..., 1], -expected[..., 1], atol=2e-3)  # half floats
    assert px.shape[-1] == 2


def test_cli_mesh_and_height_out(invoke, tmp_path):
    from bakekit.io.images import read_image
    from bakekit.io.meshes import read_mesh

    mesh, height = tmp_path / "t.glb", tmp_path / "h.exr"
    r = invoke("bump", "--surface", "torus", "--bump", "0.01*sin(4*pi*u)", "--size", "16", "-o",
               tmp_path / "n.png", "--mesh", mesh, "--tessellation", "12x6", "--height-out", height)
    assert r.exit_code == 0, r.stderr
    m = read_mesh(mesh)
    assert m.positions.shape == (13 * 7, 3) and m.tangents is not None
    np.testing.assert_array_equal(m.tangents[:, 3], 1.0)
    t, _, n = make_surface("torus").frame_vectors(m.uvs[:, 0], m.uvs[:, 1])
    np.testing.assert_allclose(m.tangents[:, :3], t, atol=1e-6)  # float32 in the file
    np.testing.assert_allclose(m.normals, n, atol=1e-6)
    u, v = grid(16, 16)
    np.testing.assert_allclose(read_image(height).pixels[..., 0], np.broadcast_to(0.01 * np.sin(4 * np.pi * u),
                                                                                 (16, 16)), atol=1e-8)


def test_cli_bump_map_round_trip(invoke, tmp_path):
    from bakekit.io.images import write_image

    u, v = grid(32, 32)
    h = 0.5 + 0.5 * np.sin(2 * np.pi * u) * np.cos(2 * np.pi * v)
    src = tmp_path / "h.exr"
    write_image(src, h.astype(np.float32), depth="float")
    out = tmp_path / "n.exr"
    r = invoke("bump", "--surface", "torus", "--bump-map", src, "--bump-scale", "0.02", "--size", "32", "--signed",
               "-o", out, "--json")
    assert r.exit_code == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["inputs"] == [str(src)]
    assert summary["choices"]["bump_map_edges"] == {"u": "wrap", "v": "wrap"}
    assert summary["warnings"] == []


def test_cli_auto_reports_choice(invoke, tmp_path):
    r = invoke("bump", "--surface", "sphere", "--bump", "0.0001*cos(6*pi*v)", "--size", "16", "--model", "auto",
               "-o", tmp_path / "n.png", "--json")
    assert r.exit_code == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["choices"]["model"] == "blinn" and summary["stats"]["blinn_max_error_deg"] < 0.1
    assert "--model auto chose blinn" in r.stderr


@pytest.mark.parametrize("args, code, fragments", [
    (["--bump", "u + x"], 2, ["--bump: column 5: unknown name 'x'"]),
    (["--bump", "0.1*log(u - 0.5)"], 2, ["--bump: column 5:", "is NaN at (u, v) = ("]),
    (["--bump", "sqrt(u"], 2, ["column 7", "missing ')'"]),
    ([], 2, ["give exactly one of --bump EXPR and --bump-map IMAGE"]),
    (["--bump", "u", "--bump-scale", "2"], 2, ["--bump-scale: applies only to --bump-map"]),
    (["--bump", "u", "--radius", "2"], 2, ["--radius: does not apply to the plane"]),
    (["--bump", "u", "--surface", "torus", "--minor-radius", "2"], 2, ["--minor-radius: must be less than"]),
    (["--bump", "u", "--surface", "cube"], 2, ["--surface"]),
    (["--bump", "u", "--signed"], 2, ["--signed: signed vectors need a half or float output"]),
    (["--bump", "u", "--space", "object", "--layout", "rg"], 2, ["--layout: an object-space map"]),
    (["--bump", "u", "--depth", "half"], 2, ["PNG cannot store depth half"]),
    (["--bump", "u", "--mesh", "MESH.fbx"], 2, ["--mesh", "cannot write mesh format .fbx"]),
    (["--bump", "u", "--size", "0"], 2, ["--size"]),
    (["--bump", "u", "--max-deg", "nan"], 2, ["--max-deg"]),
    (["--bump", "0.3*sin(2*pi*v)", "--surface", "torus", "--on-fold", "error"], 1, ["folds the surface at"]),
    (["--bump-map", "MISSING.png"], 1, ["no such file"]),
])
def test_cli_error_paths(invoke, tmp_path, args, code, fragments):
    out = tmp_path / "n.png"
    args = [str(tmp_path / a) if a.isupper() and "." in a else a for a in args]
    r = invoke("bump", "--size", "16", "-o", out, *args) if "--size" not in args else invoke("bump", "-o", out, *args)
    assert_one_line_error(r, code, *fragments)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_cli_refuses_to_overwrite_its_input(invoke, tmp_path):
    from bakekit.io.images import write_image

    src = tmp_path / "h.png"
    write_image(src, np.zeros((4, 4), np.float32))
    r = invoke("bump", "--bump-map", src, "-o", src)
    assert_one_line_error(r, 2, "would overwrite the input")


def test_cli_help_has_examples(invoke):
    r = invoke("bump", "--help")
    assert r.exit_code == 0 and "Examples:" in r.stdout and "--bump-map" in r.stdout


# --------------------------------------------------------------------------------------------------
# A real OpenGL consumer decodes the map with the --mesh frame and gets the exact normals back
# --------------------------------------------------------------------------------------------------
_VS = """
#version 330
in vec2 uv; in vec3 normal; in vec4 tangent;
out vec2 v_uv; out vec3 v_n; out vec4 v_t;
void main() { v_uv = uv; v_n = normal; v_t = tangent; gl_Position = vec4(uv * 2.0 - 1.0, 0.0, 1.0); }
"""
_FS = """
#version 330
uniform sampler2D normal_map; uniform float w_sign;
in vec2 v_uv; in vec3 v_n; in vec4 v_t;
out vec4 colour;
void main() {
    vec3 n_ts = texture(normal_map, v_uv).xyz;
    vec3 b = w_sign * v_t.w * cross(v_n, v_t.xyz);          // B = w cross(N, T), unnormalised (section 7)
    colour = vec4(normalize(n_ts.x * v_t.xyz + n_ts.y * b + n_ts.z * v_n), 1.0);
}
"""


@pytest.mark.gl
def test_opengl_consumer_reproduces_the_exact_normals(gl_context):
    """Rasterise the tessellated torus in UV space; each fragment decodes the baked tangent-space map with
    the interpolated vertex frame, as a shader does. Against the exact object-space normals the error is
    the frame's interpolation error across a quad (~ angle step^2 / 8), and a wrong tangent sign is caught."""
    ctx = gl_context
    surface = make_surface("torus", major_radius=1.0, minor_radius=0.25)
    w, h, nu, nv = 256, 128, 64, 32
    bump = "0.01*sin(16*pi*u)*sin(8*pi*v) + 0.005*cos(6*pi*u)"
    baked = B.bake_bump_arrays(surface, bump, w, h).normals          # (H, W, 3), row 0 = top (v = 1)
    u, v = grid(w, h)
    truth = B.perturbed_normals(surface, bump, u, v, space="object")
    mesh = surface.tessellate(nu, nv)
    data = np.concatenate([mesh["uvs"], mesh["normals"], mesh["tangents"]], axis=1).astype("f4")
    tex = ctx.texture((w, h), 3, np.ascontiguousarray(baked[::-1]).astype("f4").tobytes(), dtype="f4")
    tex.filter = (ctx.NEAREST, ctx.NEAREST)  # fragment centres are texel centres
    prog = ctx.program(vertex_shader=_VS, fragment_shader=_FS)
    vbo = ctx.buffer(data.tobytes())
    ibo = ctx.buffer(mesh["faces"].astype("i4").tobytes())
    vao = ctx.vertex_array(prog, [(vbo, "2f 3f 4f", "uv", "normal", "tangent")], index_buffer=ibo)
    fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer((w, h), 4, dtype="f4")])
    errors = {}
    try:
        for sign in (1.0, -1.0):
            fbo.use()
            fbo.clear()
            tex.use(0)
            prog["normal_map"].value = 0
            prog["w_sign"].value = sign
            vao.render()
            img = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype="f4").reshape(h, w, 4)[::-1, :, :3]
            errors[sign] = angular_error_deg(img.astype(np.float64), truth)
    finally:
        for obj in (vao, ibo, vbo, prog, tex, fbo):
            obj.release()
    step = max(2 * np.pi / nu, 2 * np.pi / nv)
    bound = np.degrees(step ** 2 / 8) * 1.5  # linear interpolation of a unit frame across one quad
    assert errors[1.0].max() < bound, (errors[1.0].max(), bound)
    assert np.median(errors[1.0]) < bound / 3
    assert errors[-1.0].max() > 5 * bound  # a consumer with the wrong bitangent sign is visibly wrong


def test_cli_output_is_deterministic(invoke, tmp_path):
    outs = []
    for name in ("a", "b"):
        out = tmp_path / f"{name}.exr"
        r = invoke("bump", "--surface", "sphere", "--bump", THREE_TERMS, "--size", "300x150", "-o", out,
                   "--mesh", tmp_path / f"{name}.glb", "--quiet")
        assert r.exit_code == 0 and r.stderr == "", r.stderr
        outs.append((out.read_bytes(), (tmp_path / f"{name}.glb").read_bytes()))
    assert outs[0] == outs[1]
