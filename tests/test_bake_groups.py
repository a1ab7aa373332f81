"""Name-matched bake groups: rays from a LOW object hit only its own HIGH objects."""
from __future__ import annotations

import numpy as np
import pytest

from bakekit.errors import OptionError
from bakekit.groups import match_meshes, match_parts, parse_suffixes
from bakekit.io.meshes import read_mesh
from bakekit.meshbake import bake_normals, prepare_low

TILT = np.radians(30.0)


def _quad(name, z, x0, u0, normal=(0.0, 0.0, 1.0), with_uv=True):
    """An OBJ object: the square [x0, x0 + 1] x [0, 1] at height z, uvs in [u0, u0 + 0.5] x [0, 1]."""
    lines = [f"o {name}"]
    for x, y in ((0, 0), (1, 0), (1, 1), (0, 1)):
        lines.append(f"v {x0 + x} {y} {z}")
    if with_uv:
        lines += [f"vt {u0 + 0.5 * x} {y}" for x, y in ((0, 0), (1, 0), (1, 1), (0, 1))]
    lines.append("vn {} {} {}".format(*normal))
    return lines


def _obj(objects) -> str:
    """OBJ text of quads with per-object relative (negative) indices."""
    out = []
    for lines in objects:
        out += lines
        with_uv = any(line.startswith("vt") for line in lines)
        corners = [f"{i}/{i}/-1" if with_uv else f"{i}//-1" for i in (-4, -3, -2, -1)]
        out.append("f " + " ".join(corners))
    return "\n".join(out) + "\n"


@pytest.fixture
def interpenetrating(tmp_path):
    """A and B overlap in x (0.5 <= x <= 1): B's HIGH lies 0.03 above A's LOW there, so an ungrouped ray from
    A (starting 0.1 above it) meets B's HIGH first. A's HIGH leans +x, B's -x."""
    tilt_a = (np.sin(TILT), 0.0, np.cos(TILT))
    tilt_b = (-np.sin(TILT), 0.0, np.cos(TILT))
    (tmp_path / "high.obj").write_text(_obj([_quad("A_high", 0.0, 0.0, 0, tilt_a, False),
                                             _quad("B_high", 0.03, 0.5, 0, tilt_b, False)]))
    (tmp_path / "low.obj").write_text(_obj([_quad("A_low", 0.0, 0.0, 0.0), _quad("B_low", 0.03, 0.5, 0.5)]))
    return read_mesh(tmp_path / "high.obj"), prepare_low(read_mesh(tmp_path / "low.obj"))[0]


def _x_of_texels(result, width):
    """The baked tangent-space x of every covered texel in the left (A) and right (B) half of the map."""
    covered = result.coverage > 0
    x = result.normals[:, :, 0]
    left, right = covered.copy(), covered.copy()
    left[:, width // 2:] = False
    right[:, :width // 2] = False
    return x[left], x[right]


def test_grouped_bake_stays_clean_where_ungrouped_bleeds(interpenetrating):
    high, low = interpenetrating
    groups = match_meshes(low, high)
    assert groups.names == ("A", "B")
    kwargs = dict(front=0.1, rear=0.1, threads=1)
    grouped = bake_normals(low, high, 32, 32, groups=groups, **kwargs)
    a, b = _x_of_texels(grouped, 32)
    assert a.size and b.size
    # every texel from its own HIGH: A leans +x (tangent +u), B -x
    np.testing.assert_allclose(a, np.sin(TILT), atol=1e-5)
    np.testing.assert_allclose(b, -np.sin(TILT), atol=1e-5)
    assert grouped.stats["misses"] == 0
    ungrouped = bake_normals(low, high, 32, 32, **kwargs)
    a, _ = _x_of_texels(ungrouped, 32)
    bled = np.isclose(a, -np.sin(TILT), atol=1e-5)
    assert 0.3 < bled.mean() < 0.7  # the half of A under B took B's normal


def test_grouped_bake_is_the_same_on_any_thread_count(interpenetrating):
    high, low = interpenetrating
    groups = match_meshes(low, high)
    one = bake_normals(low, high, 64, 64, groups=groups, front=0.1, rear=0.1, threads=1)
    two = bake_normals(low, high, 64, 64, groups=groups, front=0.1, rear=0.1, threads=2)
    assert one.normals.tobytes() == two.normals.tobytes()


def test_strict_names_every_unmatched_object():
    with pytest.raises(OptionError, match="'Bolt_low'.*'Nut_high'") as info:
        match_parts(("A_low", "Bolt_low"), [0, 1], ("A_high", "Nut_high"), [0, 1])
    assert info.value.param == "match_names"


def test_loose_bakes_unmatched_low_against_everything():
    g = match_parts(("A_low", "Bolt_low"), [0, 1, 1], ("A_HIGH", "A_high", "Nut_high"), [0, 1, 2], mode="loose")
    assert g.names == ("A",)
    np.testing.assert_array_equal(g.low_face_group, [0, -1, -1])
    np.testing.assert_array_equal(g.high_faces[0], [0, 1])  # suffix case is free
    assert g.unmatched_low == ("Bolt_low",) and g.unmatched_high == ("Nut_high",)


def test_custom_suffixes_and_bad_ones():
    assert parse_suffixes("LOW, HIGH") == ("LOW", "HIGH")
    g = match_parts(("wheelLP",), [0], ("wheelHP",), [0], suffixes=parse_suffixes("LP,HP"))
    assert g.names == ("wheel",)
    for bad in ("_low", "_low,", "_a,_A"):
        with pytest.raises(OptionError, match="match_suffix|two different"):
            parse_suffixes(bad)


def test_unnamed_mesh_is_a_usage_error():
    with pytest.raises(OptionError, match="LOW has no named objects"):
        match_parts(None, None, ("a_high",), [0])


def test_gltf_node_names_are_parts(tmp_path):
    import json
    import struct

    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "<f4").tobytes()
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0, 1]}],
           "nodes": [{"mesh": 0, "name": "Cap_high"}, {"mesh": 0, "translation": [0, 0, 1]}],
           "meshes": [{"name": "Tri", "primitives": [{"attributes": {"POSITION": 0}}]}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}],
           "bufferViews": [{"buffer": 0, "byteLength": len(positions)}], "buffers": [{"byteLength": len(positions)}]}
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    glb = struct.pack("<III", 0x46546C67, 2, 28 + len(text) + len(positions)) + struct.pack("<II", len(text), 0x4E4F534A) \
        + text + struct.pack("<II", len(positions), 0x004E4942) + positions
    (tmp_path / "h.glb").write_bytes(glb)
    m = read_mesh(tmp_path / "h.glb")
    assert m.part_names == ("Cap_high", "Tri")  # the node's name, else its mesh's
    np.testing.assert_array_equal(m.face_parts, [0, 1])
