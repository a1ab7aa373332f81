"""bakekit ibl against analytic truth: constants, linear environments, narrow lobes, SH, the DFG LUT, seams.

Closed forms used (CONVENTIONS.md §8):

* a zonal normalised convolution of ``L(l) = c + a.l`` is ``c + (a.R) m``, with ``m = int t w(t) dt / int w(t) dt``
  over t = R.l in [-1, 1] (the lobe's mean cosine): exact for every kernel, computed here by 1-D quadrature;
* the irradiance cube of ``1 + a.l`` is ``1 + (2/3)(a.n)`` (the cosine lobe's mean cosine is 2/3);
* SH of ``c + a.l``: L00 = 2 sqrt(pi) c, L1m = sqrt(3/(4 pi)) (4 pi / 3) a_m; of ``max(0, y)``:
  L00 = sqrt(pi)/2, L1-1 = sqrt(3/(4 pi)) 2 pi/3, L20 = -Y20c pi/4, L22 = -Y22c pi/4, the rest 0;
* the DFG LUT tends to A + B = 1 as roughness goes to 0, and matches an independent Monte Carlo estimate.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from bakekit import cubemap as cm
from bakekit import dfg, ibl, sh
from bakekit import conventions as cv
from bakekit.io.images import read_image, write_image


def faces_of(fn, n):
    d = ibl.cube_directions(n)
    return fn(d).astype(np.float32)


def mean_cosine(kernel: ibl.Kernel) -> float:
    t = np.linspace(-1.0, 1.0, 2_000_001)
    w = kernel.weights64(t)
    return float(np.trapezoid(t * w, t) / np.trapezoid(w, t))


A = np.array([0.3, -0.5, 0.4])


def linear_env(d):
    return np.stack([1.0 + d @ A, 2.0 - 0.5 * (d @ A), np.full(d.shape[:-1], 0.7)], axis=-1)


def sun_panorama(width=64, height=32, ratio=500.0, diameter_deg=8.0, ss=4):
    """A small version of the bench's environment: sky gradient, ground, one coloured lobe and a sun."""
    xs = (np.arange(width * ss) + 0.5) / (width * ss)
    ys = (np.arange(height * ss) + 0.5) / (height * ss)
    d = cv.latlong_to_direction(xs[None, :], ys[:, None])
    y = d[..., 1:2]
    sky = np.where(y > 0, np.array([0.35, 0.55, 1.0]) * (0.4 + 0.6 * y), np.array([0.18, 0.14, 0.10]))
    sky = sky + np.array([2.0, 0.4, 0.2]) * np.exp(30 * (d @ np.array([-0.6, 0.0, 0.8]) - 1))[..., None]
    sun = np.array([0.45, 0.55, 0.70]) / np.linalg.norm([0.45, 0.55, 0.70])
    sky = sky + ((d @ sun) >= math.cos(math.radians(diameter_deg / 2)))[..., None] * ratio * 0.6
    return sky.reshape(height, ss, width, ss, 3).mean(axis=(1, 3)).astype(np.float32)


# ---------------------------------------------------------------------------------------------------
# levels, solid angles
# ---------------------------------------------------------------------------------------------------


def test_chain_and_roughness_maps():
    assert ibl.chain_sizes(256, 8) == [256, 128, 64, 32, 16, 8]
    assert ibl.chain_sizes(100, 8) == [100, 50, 25, 12]
    assert np.allclose(ibl.level_roughness(6, "gltf"), [0, 0.2, 0.4, 0.6, 0.8, 1.0])
    r = ibl.level_roughness(6, "filament")
    assert np.allclose(r * (2 - r), np.arange(6) / 5)  # cmgen: lod = r (2 - r)
    with pytest.raises(ValueError, match="gltf, filament"):
        ibl.level_roughness(6, "unreal")


@pytest.mark.parametrize("n", [1, 3, 16, 63])
def test_solid_angles_are_exact(n):
    omega = ibl.cube_solid_angles(n)
    assert abs(6 * omega.sum() - 4 * math.pi) < 1e-12
    assert (omega > 0).all() and np.allclose(omega, omega[::-1, ::-1]) and np.allclose(omega, omega.T)
    rows = ibl.latlong_solid_angles(32, 64)
    assert abs(rows.sum() * 64 - 4 * math.pi) < 1e-12


def test_pyramid_keeps_the_energy_exactly():
    faces = faces_of(linear_env, 32)
    pyr = ibl.build_pyramid(faces)
    assert [lv.size for lv in pyr] == [32, 16, 8, 4, 2, 1]
    for lv in pyr:
        assert np.allclose(lv.sums.sum(axis=0, dtype=np.float64), pyr[0].sums.sum(axis=0, dtype=np.float64), rtol=1e-5)


# ---------------------------------------------------------------------------------------------------
# specular and irradiance against closed forms
# ---------------------------------------------------------------------------------------------------


def test_constant_environment_stays_constant():
    faces = np.full((6, 32, 32, 3), 2.5, dtype=np.float32)
    pyr = ibl.build_pyramid(faces)
    for r in (0.1, 0.3, 0.6, 1.0):
        out = ibl.convolve_cube(pyr, 16, ibl.ggx_kernel(r * r))
        assert np.abs(out / 2.5 - 1).max() < 2e-3
    assert np.abs(ibl.convolve_cube(pyr, 8, ibl.COSINE) / 2.5 - 1).max() < 2e-3


@pytest.mark.parametrize("method", ["auto", "reference"])
@pytest.mark.parametrize("r", [0.2, 0.4, 0.7, 1.0])
def test_linear_environment_matches_the_closed_form(method, r):
    n_src, n_out = 48, 16
    faces = faces_of(linear_env, n_src)
    kernel = ibl.ggx_kernel(r * r)
    m = mean_cosine(kernel)
    if method == "auto":
        out = ibl.convolve_cube(ibl.build_pyramid(faces), n_out, kernel)
    else:
        env = cm.Environment("cube", faces)
        out = ibl.convolve_reference(*ibl.source_texels(env), n_out, kernel)
    d = ibl.cube_directions(n_out)
    expected = np.stack([1 + m * (d @ A), 2 - 0.5 * m * (d @ A), np.full(d.shape[:-1], 0.7)], axis=-1)
    # quadrature of the kernel over texels: well within 0.5 % for r >= 0.2 on 48^2 faces
    assert np.abs(out / expected - 1).max() < 5e-3, np.abs(out / expected - 1).max()


def test_irradiance_of_a_linear_environment():
    faces = faces_of(linear_env, 32)
    out = ibl.irradiance_cube(faces, 16)
    d = ibl.cube_directions(16)
    expected = np.stack([1 + (2 / 3) * (d @ A), 2 - (1 / 3) * (d @ A), np.full(d.shape[:-1], 0.7)], axis=-1)
    assert np.abs(out / expected - 1).max() < 5e-3


def test_irradiance_of_a_cosine_distributed_environment():
    """L = max(0, y): E/pi at +Y is (1/pi) int cos^2 = 2/3, at -Y it is 0, at +X (1/pi) int_{x, y > 0} x y
    = (1/pi) (int sin^3) (int cos sin) = (1/pi) (4/3) (1/2) = 2/(3 pi)."""
    faces = faces_of(lambda d: np.maximum(0.0, d[..., 1:2]), 32)
    out = ibl.irradiance_cube(faces, 15)  # odd: a texel centre sits on each face's axis
    assert abs(out[2, 7, 7, 0] - 2 / 3) < 3e-3  # +Y
    assert abs(out[3, 7, 7, 0]) < 1e-4  # -Y
    assert abs(out[0, 7, 7, 0] - 2 / (3 * math.pi)) < 3e-3  # +X, on the lobe's horizon


def test_narrow_lobe_of_a_small_bright_disc():
    """A disc of radius rho << alpha: P(R) ~ L_disc Omega_disc w(R.c) / int w (the lobe's own shape)."""
    n = 128
    centre = np.array([0.3, 0.8, -0.52])
    centre /= np.linalg.norm(centre)
    rho = 0.01
    d = ibl.cube_directions(n)
    # the disc, antialiased by its exact fraction of each texel (16 x 16 sub-samples)
    sub = (np.arange(16) + 0.5) / 16
    faces = np.zeros((6, n, n, 1), np.float32)
    for f in range(6):
        st = (np.arange(n)[:, None] + sub[None, :]).reshape(-1) / n * 2 - 1
        dd = cv.cube_face_direction(f, st[None, :], st[:, None])
        dd /= np.linalg.norm(dd, axis=-1, keepdims=True)
        inside = (dd @ centre) >= math.cos(rho)
        faces[f, :, :, 0] = inside.reshape(n, 16, n, 16).mean(axis=(1, 3))
    omega_disc = 2 * math.pi * (1 - math.cos(rho))
    pyr = ibl.build_pyramid(faces)
    for r in (0.3, 0.5):
        kernel = ibl.ggx_kernel(r * r)
        t = np.linspace(-1, 1, 2_000_001)
        norm = 2 * math.pi * np.trapezoid(kernel.weights64(t), t)
        out = ibl.convolve_cube(pyr, 32, kernel)
        rd = ibl.cube_directions(32)
        expected = omega_disc * kernel.weights64(rd @ centre) / norm
        peak = expected.max()
        assert np.abs(out[..., 0] - expected).max() < 0.02 * peak, (r, np.abs(out[..., 0] - expected).max() / peak)


def test_fast_method_matches_the_reference_on_a_sun_environment():
    pano = sun_panorama(256, 128, diameter_deg=2.0, ss=2)
    env = cm.Environment("latlong", pano)
    base = cm.environment_to_faces(env, 64, "area")
    src = ibl.source_texels(env)
    pyr = ibl.build_pyramid(base)
    for r in (0.3, 0.5, 0.8, 1.0):
        kernel = ibl.ggx_kernel(r * r)
        fast = ibl.convolve_cube(pyr, 8, kernel)
        ref = ibl.convolve_reference(*src, 8, kernel)
        assert ibl.relative_rmse(fast, ref) < 0.01, (r, ibl.relative_rmse(fast, ref))
    irr = ibl.irradiance_cube(base, 8, pyramid=pyr)
    assert ibl.relative_rmse(irr, ibl.irradiance_cube(None, 8, method="reference", source=src)) < 0.005


def test_energy_is_kept_and_nothing_is_noisy():
    """A zonal normalised convolution keeps the sphere's integral; two runs are identical (no sampling)."""
    pano = sun_panorama(ratio=5000.0)
    env = cm.Environment("latlong", pano)
    base = cm.environment_to_faces(env, 32, "area")
    omega32 = np.tile(ibl.cube_solid_angles(32)[None], (6, 1, 1))
    total = (base[..., 0] * omega32).sum()
    pyr = ibl.build_pyramid(base)
    for r in (0.3, 0.6, 1.0):
        a = ibl.convolve_cube(pyr, 16, ibl.ggx_kernel(r * r))
        b = ibl.convolve_cube(pyr, 16, ibl.ggx_kernel(r * r))
        assert np.array_equal(a, b)
        energy = (a[..., 0] * np.tile(ibl.cube_solid_angles(16)[None], (6, 1, 1))).sum()
        assert abs(energy / total - 1) < 0.01


# ---------------------------------------------------------------------------------------------------
# seams
# ---------------------------------------------------------------------------------------------------


def _inner(j, i, n):
    """The texel next to edge texel (j, i), one step into its face (not at corners)."""
    if i == 0:
        return j, 1
    if i == n - 1:
        return j, n - 2
    return (1, i) if j == 0 else (n - 2, i)


def test_adjacent_faces_agree_across_every_edge():
    """Each face, extrapolated linearly from its two outermost texels to the shared edge, gives the value
    the neighbouring face extrapolates there: one continuous function, no seam (corners left out)."""
    pano = sun_panorama(ratio=20.0)
    base = cm.environment_to_faces(cm.Environment("latlong", pano), 32, "area")
    pyr = ibl.build_pyramid(base)
    n = 16
    out = ibl.luminance(ibl.convolve_cube(pyr, n, ibl.ggx_kernel(0.16)))
    st = (np.arange(n) + 0.5) / n * 2 - 1
    raw, extrapolated, scale = [], [], []
    for f in range(6):
        for k in range(1, n - 1):
            for j, i, sc, tc, out_s, out_t in ((k, 0, -1.0, st[k], -1, 0), (k, n - 1, 1.0, st[k], 1, 0),
                                               (0, k, st[k], -1.0, 0, -1), (n - 1, k, st[k], 1.0, 0, 1)):
                edge = cv.cube_face_direction(f, sc, tc)
                push = cv.cube_face_direction(f, sc + 1e-6 * out_s, tc + 1e-6 * out_t)
                fb, s_b, t_b = cv.direction_to_cube_face(push[None])
                fb = int(fb[0])
                ib, jb = min(n - 1, int(s_b[0] * n)), min(n - 1, int(t_b[0] * n))
                assert fb != f and (ib in (0, n - 1) or jb in (0, n - 1))
                ja, ia = _inner(j, i, n)
                jb2, ib2 = _inner(jb, ib, n)
                e_a = 1.5 * out[f, j, i] - 0.5 * out[f, ja, ia]
                e_b = 1.5 * out[fb, jb, ib] - 0.5 * out[fb, jb2, ib2]
                raw.append(abs(out[f, j, i] - out[fb, jb, ib]))
                extrapolated.append(abs(e_a - e_b))
                scale.append(out[f, j, i])
                assert np.allclose(edge / np.abs(edge).max(), edge)
    raw, extrapolated, scale = map(np.asarray, (raw, extrapolated, scale))
    # what is left is the curvature across two half texels, far below the step between texel centres
    assert (extrapolated <= 0.35 * raw + 2e-3 * scale).all()
    assert extrapolated.mean() < 0.2 * raw.mean()


def test_warp_fixup_makes_edge_texels_equal():
    pano = sun_panorama(ratio=20.0)
    base = cm.environment_to_faces(cm.Environment("latlong", pano), 32, "area")
    n = 9
    out = ibl.convolve_cube(ibl.build_pyramid(base), n, ibl.ggx_kernel(0.3), edge_fixup="warp")
    d = ibl.cube_directions(n, "warp")
    edge = np.zeros((n, n), bool)
    edge[0, :] = edge[-1, :] = edge[:, 0] = edge[:, -1] = True
    dirs = d[:, edge].reshape(-1, 3)
    vals = out[:, edge].reshape(-1, 3)
    key = np.round(dirs * 1e6).astype(np.int64)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    assert (counts >= 2).all()  # every edge texel has a twin on the neighbouring face (corners: three)
    for g in range(counts.size):
        group = vals[inverse.reshape(-1) == g]
        assert np.abs(group - group[0]).max() <= 1e-5 * np.abs(group[0]).max() + 1e-7


# ---------------------------------------------------------------------------------------------------
# spherical harmonics
# ---------------------------------------------------------------------------------------------------


def _cube_texels(n):
    return ibl.cube_directions(n).reshape(-1, 3), np.tile(ibl.cube_solid_angles(n).reshape(-1), 6)


def test_sh_of_a_linear_function():
    d, omega = _cube_texels(64)
    c = sh.project(d, omega, (0.8 + d @ A)[:, None])[:, 0]
    expected = np.zeros(9)
    expected[0] = 2 * math.sqrt(math.pi) * 0.8
    k1 = math.sqrt(3 / (4 * math.pi)) * 4 * math.pi / 3
    expected[1], expected[2], expected[3] = k1 * A[1], k1 * A[2], k1 * A[0]  # y, z, x
    assert np.abs(c - expected).max() < 1e-4 * expected[0]


def test_sh_of_the_clamped_y_lobe():
    d, omega = _cube_texels(64)
    c = sh.project(d, omega, np.maximum(0.0, d[:, 1:2]))[:, 0]
    expected = np.zeros(9)
    expected[0] = math.sqrt(math.pi) / 2
    expected[1] = math.sqrt(3 / (4 * math.pi)) * 2 * math.pi / 3
    expected[6] = -0.25 * math.sqrt(5 / math.pi) * math.pi / 4
    expected[8] = -0.25 * math.sqrt(15 / math.pi) * math.pi / 4
    # the kink at y = 0 costs a little accuracy: still within 0.1 % of L00
    assert np.abs(c - expected).max() < 1e-3 * expected[0]


def test_sh_irradiance_of_a_constant_is_pi_times_it():
    d, omega = _cube_texels(16)
    e = sh.irradiance_coefficients(sh.project(d, omega, np.full((d.shape[0], 1), 3.0)))
    assert np.allclose(sh.evaluate(e, d)[:, 0], math.pi * 3.0, rtol=1e-6)
    basis = sh.sh_basis(np.array([[0.0, 0.0, 1.0]]))[0]
    assert np.allclose(basis[[0, 2, 6]], [0.282095, 0.488603, 0.315392 * 2], atol=1e-6)


# ---------------------------------------------------------------------------------------------------
# the DFG LUT
# ---------------------------------------------------------------------------------------------------


def _monte_carlo_dfg(nov, r, count=1 << 16, seed=3):
    """An independent estimate: GGX-importance-sampled h, plain random numbers, the same integrand."""
    rng = np.random.default_rng(seed)
    a = r * r
    u1, u2 = rng.random(count), rng.random(count)
    cos_t = np.sqrt((1 - u1) / (1 + (a * a - 1) * u1))
    sin_t = np.sqrt(1 - cos_t ** 2)
    phi = 2 * math.pi * u2
    h = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], -1)
    v = np.array([math.sqrt(1 - nov * nov), 0.0, nov])
    voh = h @ v
    l_ = 2 * voh[:, None] * h - v
    nol = l_[:, 2]
    ok = nol > 0
    a2 = a * a
    vis = 0.5 / (nov * np.sqrt(nol ** 2 * (1 - a2) + a2) + nol * np.sqrt(nov ** 2 * (1 - a2) + a2))
    g = np.where(ok, vis * 4 * voh * nol / cos_t, 0.0)
    fc = (1 - voh) ** 5
    return float(np.mean(g * (1 - fc))), float(np.mean(g * fc))


def test_lut_layout_and_limits():
    lut = dfg.dfg_lut(32)
    assert lut.shape == (32, 32, 2) and lut.dtype == np.float32
    assert np.abs(lut[0].sum(axis=-1) - 1).max() < 0.01  # r -> 0: A + B -> 1 (no shadowing, F sums to 1)
    assert (np.diff(lut[:, -1, 0]) <= 1e-6).all()  # at NoV = 1, A falls as roughness grows
    ms = dfg.dfg_lut(32, "multiscatter")
    assert np.allclose(ms[..., 0], lut[..., 1], atol=1e-6) and np.allclose(ms[..., 1], lut.sum(-1), atol=1e-6)


@pytest.mark.parametrize("nov,r", [(0.05, 0.5), (0.3, 0.2), (0.5, 0.8), (0.9, 0.4), (0.99, 1.0), (0.1, 0.95)])
def test_lut_matches_monte_carlo(nov, r):
    A_, B_ = dfg.dfg_terms(np.array([nov]), r)
    a_mc, b_mc = _monte_carlo_dfg(nov, r)
    assert abs(A_[0] - a_mc) < 0.01 and abs(B_[0] - b_mc) < 0.01


# ---------------------------------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------------------------------


@pytest.fixture
def panorama(tmp_path):
    p = tmp_path / "sun.exr"
    write_image(p, sun_panorama(), depth="float")
    return p


def test_command_writes_the_set_and_manifest(invoke, panorama, tmp_path):
    out = tmp_path / "ibl"
    r = invoke("ibl", panorama, "-o", out, "--size", 32, "--min-size", 4, "--irradiance-size", 8, "--lut-size", 16,
               "--depth", "float", "--quiet")
    assert r.exit_code == 0, r.stderr
    m = json.loads((out / "ibl.json").read_text())
    assert m["format"] == "bakekit-ibl" and m["version"] == 1
    levels = m["specular"]["levels"]
    assert [lv["size"] for lv in levels] == [32, 16, 8, 4]
    assert [lv["perceptual_roughness"] for lv in levels] == pytest.approx([0, 1 / 3, 2 / 3, 1])
    assert [lv["alpha"] for lv in levels] == pytest.approx([0, 1 / 9, 4 / 9, 1])
    assert levels[1]["faces"][0] == "specular/1/posx.exr" and len(levels[1]["faces"]) == 6
    assert len(m["sh"]["radiance"]) == 9 and len(m["sh"]["irradiance"][0]) == 3
    assert m["lut"]["file"] == "dfg.exr" and m["lut"]["size"] == 16
    # the files hold what the library computes
    env = cm.Environment("latlong", sun_panorama())
    base = cm.environment_to_faces(env, 32, "area")
    lib = ibl.convolve_cube(ibl.build_pyramid(base), 16, ibl.ggx_kernel(1 / 9))
    got = np.stack([read_image(out / p).pixels for p in levels[1]["faces"]])
    assert np.allclose(got, lib, rtol=1e-6)
    lut = read_image(out / "dfg.exr").pixels
    assert np.allclose(lut, dfg.dfg_lut(16), atol=1e-6)
    # SH radiance L00 of the source: 2 sqrt(pi) x its mean radiance
    d, omega, L = ibl.source_texels(env)
    assert m["sh"]["radiance"][0] == pytest.approx(list((omega[:, None] * L).sum(0) / (4 * math.pi)
                                                         * 2 * math.sqrt(math.pi)), rel=1e-5)


def test_command_png_lut_exr_cube_and_replacing(invoke, panorama, tmp_path):
    out = tmp_path / "ibl"
    args = ("ibl", panorama, "-o", out, "--size", 16, "--min-size", 4, "--irradiance-size", 4, "--lut-size", 8,
            "--quiet")
    assert invoke(*args).exit_code == 0
    r = invoke(*args, "--lut-format", "png", "--exr-cube", "--roughness-map", "filament", "--lut-kind", "multiscatter")
    assert r.exit_code == 0, r.stderr
    m = json.loads((out / "ibl.json").read_text())
    assert not (out / "specular" / "0").exists()  # the earlier set was replaced as a whole
    assert m["specular"]["levels"][2]["cube"] == "specular/2.exr" and m["irradiance"]["cube"] == "irradiance.exr"
    png = read_image(out / "dfg.png")
    assert png.depth == "16" and png.pixels.shape == (8, 8, 3)
    cube = read_image(out / "specular/2.exr")
    assert cube.pixels.shape[0] == 6 * cube.pixels.shape[1]


def test_command_errors_are_one_line(invoke, panorama, tmp_path):
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    r = invoke("ibl", panorama, "-o", other, "--size", 8, "--min-size", 4)
    assert r.exit_code == 2 and "did not write" in r.stderr and "Traceback" not in r.stderr
    assert (other / "keep.txt").read_text() == "mine"
    r = invoke("ibl", panorama, "-o", tmp_path / "x", "--size", 8, "--min-size", 16)
    assert r.exit_code == 2 and "--min-size" in r.stderr
    r = invoke("ibl", tmp_path / "missing.exr", "-o", tmp_path / "y")
    assert r.exit_code == 1 and "missing.exr" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "y").exists()
    r = invoke("ibl", panorama, "-o", tmp_path, "--size", 8, "--min-size", 4)
    assert r.exit_code == 2  # the source's own folder is never replaced
    assert panorama.exists()


def test_command_reference_method_hdr_faces_and_warp(invoke, tmp_path):
    src = tmp_path / "small.exr"
    write_image(src, sun_panorama(32, 16, ratio=20.0, diameter_deg=20.0), depth="float")
    out = tmp_path / "ref"
    r = invoke("ibl", src, "-o", out, "--size", 8, "--min-size", 4, "--irradiance-size", 4, "--lut-size", 8,
               "--method", "reference", "--format", "hdr", "--edge-fixup", "warp", "--quiet")
    assert r.exit_code == 0, r.stderr
    m = json.loads((out / "ibl.json").read_text())
    assert [lv["method"] for lv in m["specular"]["levels"]] == ["environment", "reference"]
    assert m["specular"]["levels"][1]["faces"][0].endswith(".hdr")
    assert "i/(N - 1)" in m["conventions"]["texel_centres"]
    faces = np.stack([read_image(out / f).pixels for f in m["specular"]["levels"][1]["faces"]])
    # the brute-force level against the library's brute force on the same source, through RGBE (a shared
    # exponent, 8-bit mantissas: steps of 2^-8 to 2^-7 of the pixel's largest channel)
    env = cm.Environment("latlong", sun_panorama(32, 16, ratio=20.0, diameter_deg=20.0))
    lib = ibl.convolve_reference(*ibl.source_texels(env), 4, ibl.ggx_kernel(1.0), edge_fixup="warp")
    assert (np.abs(faces - lib) <= 2.0 ** -7 * lib.max(axis=-1, keepdims=True)).all()
