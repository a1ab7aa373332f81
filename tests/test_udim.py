"""UDIM tiles: numbering, refusals, and a bake whose tiles each match a single-tile bake."""
from __future__ import annotations

import numpy as np
import pytest

from bakekit.errors import MeshError, OptionError
from bakekit import udim


def test_tile_numbers_follow_mari():
    uvs = np.array([[0.1, 0.1], [0.9, 0.1], [0.5, 0.9], [3.1, 2.1], [3.9, 2.1], [3.5, 3.0], [9.0, 0.0], [10.0, 0.0],
                    [9.5, 1.0]])
    tiles = udim.tile_of_faces(uvs, np.arange(9).reshape(3, 3))
    np.testing.assert_array_equal(tiles, [1001, 1024, 1010])
    np.testing.assert_array_equal(udim.tile_offset(1024), [3, 2])
    assert udim.tile_path("n.<UDIM>.png", 1024) == "n.1024.png"


@pytest.mark.parametrize("uv, fragment", [
    ([[10.1, 0.1], [10.9, 0.1], [10.5, 0.9]], "outside the UDIM range"),
    ([[-0.5, 0.1], [0.5, 0.1], [0.5, 0.9]], "outside the UDIM range"),
    ([[0.5, 0.1], [1.5, 0.1], [1.0, 0.9]], "straddle"),
])
def test_refusals(uv, fragment):
    with pytest.raises(MeshError, match=fragment):
        udim.tile_of_faces(np.array(uv), np.array([[0, 1, 2]]))


def test_udim_flag_needs_the_token():
    assert udim.check_pattern("n.<UDIM>.png", udim=False)
    assert not udim.check_pattern("n.png", udim=False)
    with pytest.raises(OptionError, match="<UDIM>"):
        udim.check_pattern("n.png", udim=True)


def test_each_tile_bakes_like_its_faces_alone():
    from bakekit.io.meshes import MeshData
    from bakekit.meshbake import bake_normals, bake_udim_tiles, pad_normals

    # LOW: two unit squares side by side in space, the left in tile 1001, the right in tile 1011 (u0 0, v0 1)
    positions = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0], [1, 1, 0]],
                         float)
    faces = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    uvs = positions[:, :2] * 0.8 + 0.1
    uvs[4:] += np.array([0.0, 1.0]) - np.array([0.8, 0.0])  # the right square moved to tile 1011
    normals = np.tile([0.0, 0.0, 1.0], (8, 1))
    low = MeshData(positions, faces, normals=normals, uvs=uvs)
    # HIGH: a bumpy strip over both
    x = np.linspace(-0.5, 2.5, 61)
    y = np.linspace(-0.5, 1.5, 41)
    gx, gy = np.meshgrid(x, y, indexing="ij")
    z = 0.05 * np.sin(4 * gx) * np.cos(3 * gy)
    hp = np.column_stack([gx.ravel(), gy.ravel(), z.ravel()])
    i, j = np.meshgrid(np.arange(60), np.arange(40), indexing="ij")
    a = (i * 41 + j).ravel()
    hf = np.concatenate([np.column_stack([a, a + 41, a + 42]), np.column_stack([a, a + 42, a + 1])])
    high = MeshData(hp, hf)
    tiles = bake_udim_tiles(low, high, 32, 32, front=0.2, rear=0.2, threads=1)
    assert [t for t, _ in tiles] == [1001, 1011]
    for (tile, result), keep in zip(tiles, ([0, 1], [2, 3])):
        alone = MeshData(positions, faces[keep], normals=normals, uvs=uvs - udim.tile_offset(tile))
        from bakekit.tangents import mikktspace

        full = mikktspace(positions, normals, uvs, faces)
        single = bake_normals(alone, high, 32, 32, front=0.2, rear=0.2, threads=1, corner_tangents=full[keep])
        assert result.normals.tobytes() == single.normals.tobytes()
        assert result.coverage.sum() > 0.4 * 32 * 32
        padded = pad_normals(result.normals, result.coverage, 4)
        assert np.isfinite(padded).all()


def test_tiles_in_matches_the_pattern_only():
    names = ["out/n.1001.png", "out/n.1012.png", "out/n.0999.png", "out/n.1001.png.bak", "out/m.1002.png"]
    assert udim.tiles_in(names, "out/n.<UDIM>.png") == {1001: "out/n.1001.png", 1012: "out/n.1012.png"}
