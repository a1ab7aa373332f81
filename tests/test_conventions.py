"""bakekit.conventions against CONVENTIONS.md written out literally (not re-derived from the module's tables)."""
import numpy as np
import pytest

from bakekit.conventions import (CUBE_FACE_NAMES, CUBE_FACES, direction_to_cube_face, direction_to_latlong,
                                 face_directions, gltf_uv_to_gl, latlong_to_direction, reflect, sphere_map_st,
                                 texel_centre_axes, texel_centres_uv)

# §4: the direction of face coordinates (sc, tc), each face as CONVENTIONS.md writes it
LITERAL_FACES = {
    "posx": lambda sc, tc: (1, -tc, -sc),
    "negx": lambda sc, tc: (-1, -tc, sc),
    "posy": lambda sc, tc: (sc, 1, tc),
    "negy": lambda sc, tc: (sc, -1, -tc),
    "posz": lambda sc, tc: (sc, -tc, 1),
    "negz": lambda sc, tc: (-sc, -tc, -1),
}
GL_TARGETS = ["GL_TEXTURE_CUBE_MAP_POSITIVE_X", "GL_TEXTURE_CUBE_MAP_NEGATIVE_X", "GL_TEXTURE_CUBE_MAP_POSITIVE_Y",
              "GL_TEXTURE_CUBE_MAP_NEGATIVE_Y", "GL_TEXTURE_CUBE_MAP_POSITIVE_Z", "GL_TEXTURE_CUBE_MAP_NEGATIVE_Z"]


def test_face_order_and_targets():
    assert CUBE_FACE_NAMES == ("posx", "negx", "posy", "negy", "posz", "negz")
    assert [f.target for f in CUBE_FACES] == GL_TARGETS
    assert [f.gl_enum for f in CUBE_FACES] == list(range(0x8515, 0x851B))


@pytest.mark.parametrize("face", range(6))
def test_every_texel_direction_is_the_literal_formula(face):
    n = 5
    d = face_directions(face, n, normalise=False)
    for j in range(n):
        for i in range(n):
            sc, tc = 2 * (i + 0.5) / n - 1, 2 * (j + 0.5) / n - 1
            assert np.allclose(d[j, i], LITERAL_FACES[CUBE_FACE_NAMES[face]](sc, tc))


@pytest.mark.parametrize("face", range(6))
def test_lookup_inverts_the_face_grid_with_table_8_19(face):
    n = 8
    d = face_directions(face, n)
    f, s, t = direction_to_cube_face(d * 3.7)  # any length
    i, j = np.meshgrid(np.arange(n), np.arange(n))
    assert (f == face).all()
    assert np.allclose(s, (i + 0.5) / n) and np.allclose(t, (j + 0.5) / n)


def test_row_zero_of_side_faces_looks_up_and_of_the_caps_as_written():
    for face in range(4, 6):  # +Z, -Z: row 0 (t = 0) looks towards +Y
        assert face_directions(face, 4)[0, :, 1].min() > 0
    for face in range(0, 2):
        assert face_directions(face, 4)[0, :, 1].min() > 0
    assert face_directions(2, 4)[0, :, 2].max() < 0  # +Y: row 0 towards -Z
    assert face_directions(3, 4)[0, :, 2].min() > 0  # -Y: row 0 towards +Z


def test_texel_centres_and_gltf_flip():
    u, v = texel_centres_uv(2, 4)
    assert u[0].tolist() == [0.125, 0.375, 0.625, 0.875]
    assert v[:, 0].tolist() == [0.75, 0.25]  # row 0 is the top: v near 1
    assert gltf_uv_to_gl(np.array([[0.25, 0.1]])).tolist() == [[0.25, 0.9]]


def test_texel_centre_axes_are_the_grids_axes():
    u, v = texel_centre_axes(3, 4)
    assert u.shape == (4,) and v.shape == (3,)
    assert u.tolist() == [0.125, 0.375, 0.625, 0.875]
    np.testing.assert_allclose(v, [1 - 0.5 / 3, 0.5, 0.5 / 3], rtol=0, atol=1e-15)  # row 0 is the top
    u_grid, v_grid = texel_centres_uv(3, 4)
    np.testing.assert_array_equal(u_grid, np.broadcast_to(u[None, :], (3, 4)))
    np.testing.assert_array_equal(v_grid, np.broadcast_to(v[:, None], (3, 4)))


@pytest.mark.parametrize("convention,centre,quarter_left,quarter_right", [
    ("openexr", (0, 0, 1), (1, 0, 0), (-1, 0, 0)),
    ("mirrored", (0, 0, 1), (-1, 0, 0), (1, 0, 0)),
    ("x-centre", (1, 0, 0), (0, 0, -1), (0, 0, 1)),
])
def test_panorama_landmarks(convention, centre, quarter_left, quarter_right):
    """§6: where the image centre, a quarter left and a quarter right of it look; the top row is +Y."""
    d = latlong_to_direction(np.array([0.5, 0.25, 0.75]), np.array([0.5, 0.5, 0.5]), convention)
    assert np.allclose(d, [centre, quarter_left, quarter_right], atol=1e-12)
    assert np.allclose(latlong_to_direction(0.3, 0.0, convention), (0, 1, 0), atol=1e-12)
    x, y = direction_to_latlong(np.array([centre, quarter_left]), convention)
    assert np.allclose(x, [0.5, 0.25]) and np.allclose(y, [0.5, 0.5])


def test_openexr_formula_literally():
    x, y = 0.1234, 0.3
    lon, lat = -2 * np.pi * (x - 0.5), -np.pi * (y - 0.5)
    expected = (np.sin(lon) * np.cos(lat), np.sin(lat), np.cos(lon) * np.cos(lat))
    assert np.allclose(latlong_to_direction(x, y), expected)


def test_reflection_and_sphere_map():
    n = np.array([0.0, 0.0, 1.0])
    u = np.array([0.6, 0.0, -0.8])
    assert np.allclose(reflect(u, n), [0.6, 0.0, 0.8])
    r = np.array([0.0, 0.0, 1.0])  # straight back at the eye: the centre of the sphere map
    s, t = sphere_map_st(r)
    assert np.allclose([s, t], [0.5, 0.5])
    s, t = sphere_map_st(np.array([0.0, 0.0, -1.0]))  # the singular direction: defined, finite
    assert np.isfinite([s, t]).all()


def test_texel_centres_is_the_one_grid():
    from bakekit.conventions import texel_centre_axes, texel_centres

    np.testing.assert_array_equal(texel_centres(4), [0.125, 0.375, 0.625, 0.875])
    u, v = texel_centre_axes(3, 4)
    np.testing.assert_array_equal(u, texel_centres(4))
    np.testing.assert_allclose(v, [5 / 6, 0.5, 1 / 6], rtol=0, atol=1e-15)
    assert texel_centres(0).shape == (0,) and texel_centres(1)[0] == 0.5
