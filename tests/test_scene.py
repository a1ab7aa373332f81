"""Scene capture for ``bakekit cubemap --scene``: the format, its errors (naming the line), and what the rays see.

Analytic truths: an empty scene is its background (colour, or the panorama sampled by its convention);
a big box around the point fills every face with its (lit) colour; a unit sphere seen from outside
covers exactly the directions within asin(r / distance) of its centre, and a lit sphere's shading is
``ambient + (1 - ambient) max(0, n . L)`` with n the sphere's normal at the hit.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import assert_one_line_error

from bakekit import conventions as cv
from bakekit import scene as sc
from bakekit.bakes.cubemap import read_cube
from bakekit.encode import srgb_to_linear
from bakekit.errors import OptionError
from bakekit.io.images import write_image
from bakekit.io.scene import SceneError, load_scene, parse_scene
from bakekit.io.meshes import MeshData, write_mesh


def icosphere(subdivisions=3):
    t = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                  [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11],
                  [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(subdivisions):
        edges = {}
        verts = list(v)

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in edges:
                m = (verts[a] + verts[b]) / 2
                verts.append(m / np.linalg.norm(m))
                edges[key] = len(verts) - 1
            return edges[key]

        nf = []
        for a, b, c in f:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            nf += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        v, f = np.array(verts), np.array(nf)
    return v, f


@pytest.fixture
def sphere_ply(tmp_path):
    v, f = icosphere(4)
    path = tmp_path / "sphere.ply"
    write_mesh(path, MeshData(v, f, normals=v))
    return path


def box(tmp_path, half=5.0):
    c = np.array([[x, y, z] for x in (-half, half) for y in (-half, half) for z in (-half, half)])
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6],
                  [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    path = tmp_path / "box.ply"
    write_mesh(path, MeshData(c, f))
    return path


def test_empty_scene_is_its_background_colour(tmp_path):
    s = parse_scene("background 0.1 0.2 0.3\n")
    faces = sc.capture_faces(s, (0, 0, 0), 4)
    np.testing.assert_allclose(faces, np.broadcast_to([0.1, 0.2, 0.3], faces.shape), atol=1e-7)


def test_background_panorama_is_sampled_by_its_convention(tmp_path):
    h, w = 32, 64
    xf, yf = (np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h
    d = cv.latlong_to_direction(xf[None, :], yf[:, None], "x-centre")
    pano = (0.5 + 0.4 * d).astype(np.float32)
    write_image(tmp_path / "sky.exr", pano, depth="float")
    s = load_scene(_write(tmp_path, "background sky.exr convention=x-centre\n"))
    faces = sc.capture_faces(s, (0, 0, 0), 8)
    truth = np.stack([0.5 + 0.4 * cv.face_directions(k, 8) for k in range(6)])
    assert np.abs(faces - truth).max() < ((2 * math.pi / w) ** 2 + (math.pi / h) ** 2) / 8 * 0.4 + 1e-4


def _write(tmp_path, text, name="s.scene"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_box_around_the_point_fills_every_face(tmp_path):
    box(tmp_path)
    s = load_scene(_write(tmp_path, "background 1 0 0\nmesh box.ply colour=0.2,0.4,0.6\n"))
    faces = sc.capture_faces(s, (0.5, -0.2, 0.1), 6)
    np.testing.assert_allclose(faces, np.broadcast_to([0.2, 0.4, 0.6], faces.shape), atol=1e-6)  # unlit: base


def test_sphere_silhouette_and_lambert_shading(tmp_path, sphere_ply):
    s = load_scene(_write(tmp_path, "background 0 0 0\nlight towards=0,0,1 ambient=0.25\n"
                                       "mesh sphere.ply colour=1,1,1 translate=0,0,4\n"))
    n = 64
    faces = sc.capture_faces(s, (0, 0, 0), n)
    d = cv.face_directions(4, n)  # +Z face looks at the sphere
    angle = np.degrees(np.arccos(d[..., 2]))
    covered = faces[4, ..., 0] > 0
    radius_deg = math.degrees(math.asin(1 / 4))
    # the icosphere (level 4) is within 0.2% of the unit sphere; allow one texel (90/64 degrees)
    assert covered[angle < radius_deg - 1.5].all() and not covered[angle > radius_deg + 1.5].any()
    # Lambert: ray hits the sphere at p; n = p - c; shading = 0.25 + 0.75 max(0, n . (0, 0, 1))... facing us
    inner = angle < radius_deg - 2
    t = d[inner] @ np.array([0, 0, 4.0])
    disc = t * t - 16 + 1
    p = d[inner] * (t - np.sqrt(disc))[:, None]
    normal = p - np.array([0, 0, 4.0])
    expected = 0.25 + 0.75 * np.clip(normal @ np.array([0, 0, 1.0]), 0, None)
    # the sphere is seen from -Z side, so n . +Z < 0: only ambient
    np.testing.assert_allclose(faces[4, ..., 0][inner], expected, atol=0.02)
    assert np.all(faces[[0, 1, 2, 3, 5]] == 0)


def test_light_from_the_viewer_and_shadows(tmp_path, sphere_ply):
    s = load_scene(_write(tmp_path, "light towards=0,0,-1 ambient=0\nmesh sphere.ply translate=0,0,4\n"))
    faces = sc.capture_faces(s, (0, 0, 0), 32)
    centre = faces[4, 15:17, 15:17].mean(axis=(0, 1))
    np.testing.assert_allclose(centre, 0.8, atol=0.01)  # default colour 0.8, n . L = 1 at the centre
    # a floor under the sphere, lit from above: the shadow under the sphere only with shadows=yes
    floor = tmp_path / "floor.ply"
    g = np.array([[-6, -1.5, -2], [6, -1.5, -2], [6, -1.5, 10], [-6, -1.5, 10.0]])
    write_mesh(floor, MeshData(g, np.array([[0, 2, 1], [0, 3, 2]])))
    body = "mesh sphere.ply translate=0,0,4\nmesh floor.ply\n"
    lit = sc.capture_faces(load_scene(_write(tmp_path, "light towards=0,1,0\n" + body)), (0, 0, 0), 32)
    dark = sc.capture_faces(load_scene(_write(tmp_path, "light towards=0,1,0 shadows=yes\n" + body)), (0, 0, 0), 32)
    ray = np.array([[0.0, -1.5, 4.0]]) / np.linalg.norm([0, -1.5, 4.0])  # to the floor point under the sphere
    face, s_, t_ = cv.direction_to_cube_face(ray)
    i, j = int(s_[0] * 32), int(t_[0] * 32)
    assert lit[face[0], j, i, 0] > 0.7 and dark[face[0], j, i, 0] == 0.0


def test_vertex_colours_and_textures(tmp_path):
    half = 5.0
    c = np.array([[x, y, z] for x in (-half, half) for y in (-half, half) for z in (-half, half)])
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6],
                  [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    colours = np.full((8, 3), 0.5)
    write_mesh(tmp_path / "vc.ply", MeshData(c, f, colors=colours))
    s = load_scene(_write(tmp_path, "mesh vc.ply\n"))
    faces = sc.capture_faces(s, (0, 0, 0), 4)
    np.testing.assert_allclose(faces, srgb_to_linear(np.float32(128 / 255)), atol=2e-3)  # sRGB 0.5 -> linear
    # a quad in front of +Z with a texture: left half red, right half green (v up)
    quad = np.array([[-2, -2, 3], [2, -2, 3], [2, 2, 3], [-2, 2, 3.0]])
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])
    write_mesh(tmp_path / "quad.ply", MeshData(quad, np.array([[0, 1, 2], [0, 2, 3]]), uvs=uv))
    tex = np.zeros((8, 8, 3), np.float32)
    tex[:, :4, 0] = 1.0
    tex[:, 4:, 1] = 1.0
    write_image(tmp_path / "tex.exr", tex, depth="float")
    s = load_scene(_write(tmp_path, "mesh quad.ply texture=tex.exr\n"))
    face = sc.capture_faces(s, (0, 0, 0), 16)[4]
    # +Z face: column s grows with +x (Table 8.19: sc = +rx)
    assert face[8, 4, 0] == pytest.approx(1.0) and face[8, 11, 1] == pytest.approx(1.0)
    assert face[8, 4, 1] == 0 and face[8, 11, 0] == 0
    # v up: the texture's top rows (v near 1) sit on the quad's top (+y), which row 0 of +Z looks at
    tex = np.zeros((8, 8, 3), np.float32)
    tex[:4, :, 2] = 1.0  # top half of the file: blue
    tex[4:, :, 0] = 1.0  # bottom half: red
    write_image(tmp_path / "tex2.exr", tex, depth="float")
    s = load_scene(_write(tmp_path, "mesh quad.ply texture=tex2.exr\n"))
    face = sc.capture_faces(s, (0, 0, 0), 16)[4]
    assert face[4, 8, 2] == pytest.approx(1.0) and face[11, 8, 0] == pytest.approx(1.0)


def test_samples_antialias_an_edge(tmp_path, sphere_ply):
    s = load_scene(_write(tmp_path, "background 0 0 0\nmesh sphere.ply colour=1,1,1 translate=0,0,4\n"))
    one = sc.capture_faces(s, (0, 0, 0), 16, samples=1)
    four = sc.capture_faces(s, (0, 0, 0), 16, samples=4)
    assert set(np.unique(one[4])) <= {0.0, 1.0}
    partial = (four[4] > 0.01) & (four[4] < 0.99)
    assert partial.any()  # silhouette texels are partly covered
    assert abs(four[4].mean() - one[4].mean()) < 0.02


@pytest.mark.parametrize("text, fragment", [
    ("background 1 2\n", ":1: background colour"),
    ("\n\nfog 1\n", ":3: unknown statement 'fog'"),
    ("light towards=0,0,0\n", ":1: towards=0,0,0"),
    ("light colour=1,1,1\n", ":1: light needs towards"),
    ("mesh nothere.ply\n", ":1: "),
    ("background 0 0 0\nbackground 1 1 1\n", ":2: a scene has at most one background"),
    ("light towards=0,1,0 shadows=maybe\n", ":1: shadows is yes or no"),
    ("light towards=0,1,0 ambient=2\n", "ambient=2.0 is not in [0, 1]"),
    ("mesh sphere.ply glow=1\n", "unknown option 'glow'"),
    ("mesh sphere.ply texture=t.png\n", "needs UVs"),
    ("mesh sphere.ply translate=1,2\n", "translate='1,2' is not 3"),
])
def test_scene_errors_name_the_line(tmp_path, sphere_ply, text, fragment, invoke):
    path = _write(tmp_path, text)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert str(path) in str(info.value) and fragment in str(info.value)
    result = invoke("cubemap", "--scene", path, "-o", tmp_path / "out")
    assert_one_line_error(result, 1, fragment)
    assert not (tmp_path / "out").exists()


def test_cli_scene_capture(invoke, tmp_path, sphere_ply):
    path = _write(tmp_path, "# a lit sphere\nbackground 0.2 0.3 0.4\nlight towards=0,0,-1 ambient=0.1\n"
                            "mesh sphere.ply translate=0,0,4\n")
    r = invoke("cubemap", "--scene", path, "--at", "0,0,0", "-o", tmp_path / "faces", "--size", "16", "--samples", "4")
    assert r.exit_code == 0, r.stderr
    faces = read_cube(tmp_path / "faces")
    assert faces.shape == (6, 16, 16, 3)
    np.testing.assert_allclose(faces[0], np.broadcast_to([0.2, 0.3, 0.4], faces[0].shape), atol=1e-3)
    assert faces[4, 7:9, 7:9, 0].mean() > 0.7
    assert_one_line_error(invoke("cubemap", "--scene", tmp_path / "missing.scene", "-o", tmp_path / "o"), 1,
                          "missing.scene")
    assert_one_line_error(invoke("cubemap", path, "--scene", path, "-o", tmp_path / "o"), 2, "not both")


@pytest.mark.parametrize("at", [(math.nan, 0, 0), (0, math.inf, 0), (1, 2), "0,0,0"])
def test_bad_at_is_an_option_error(tmp_path, invoke, at):
    """A bad --at is a bad option value (exit 2, naming --at), not a failed input; nothing is traced."""
    s = parse_scene("background 0.1 0.2 0.3\n")
    with pytest.raises(OptionError) as info:
        sc.capture_faces(s, at, 4)
    assert info.value.param == "at" and info.value.exit_code == 2 and str(info.value).startswith("at: ")
    path = _write(tmp_path, "background 0.1 0.2 0.3\n")
    result = invoke("cubemap", "--scene", path, "--at", "nan,0,0", "-o", tmp_path / "out", "--size", "4")
    assert_one_line_error(result, 2, "--at")
    assert not (tmp_path / "out").exists()
