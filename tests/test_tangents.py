"""MikkTSpace tangents (bakekit/tangents.py, CONVENTIONS.md §7).

The strongest check here is ``_reference``: a slow, sequential re-statement of the reference
``mikktspace.c`` algorithm (genTangSpaceDefault, triangles only) written for these tests in float32
scalar arithmetic, one corner, one edge, one recursive group at a time, with the angular-threshold
subgroup split and the degenerate-triangle epilogue. The vectorised implementation must agree with it
corner by corner on random meshes built to contain every special case (mirrored islands, zero uv area,
degenerate triangles, welds, hard edges, non-manifold edges, flipped windings).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bakekit.errors import MeshError
from bakekit.tangents import bitangents, fallback_tangents, mikktspace, mikktspace_corners

f32 = np.float32
FLT_MIN = f32(np.finfo(np.float32).tiny)


# ---------------------------------------------------------------------------------------------------
# A sequential statement of the reference algorithm, in float32, for small meshes
# ---------------------------------------------------------------------------------------------------


def _dot(a, b):
    return (a[0] * b[0] + a[1] * b[1]) + a[2] * b[2]


def _length(v):
    return np.sqrt(_dot(v, v))


def _not_zero(v):
    return bool((np.abs(v) > FLT_MIN).any())


def _normalise(v):
    return v * (f32(1.0) / _length(v))


def _project(v, n):
    return v - _dot(n, v) * n


def _reference(cp, cn, cuv, angular_threshold=180.0):
    """Sequential MikkTSpace on corner arrays. Returns ``(tangents (F, 3, 4), has_frame (F, 3))``.

    ``has_frame`` is False where the reference leaves its default frame or a zero tangent.
    """
    P = np.asarray(cp, dtype=f32).reshape(-1, 3)
    N = np.asarray(cn, dtype=f32).reshape(-1, 3)
    UV = np.asarray(cuv, dtype=f32).reshape(-1, 2)
    n_corners = len(P)
    n_faces = n_corners // 3

    # Weld: a corner takes the index of the first earlier corner with equal position, normal, uv.
    rep = list(range(n_corners))
    seen = {}
    for c in range(n_corners):
        key = tuple(float(x) for x in (*P[c], *N[c], *UV[c]))
        if any(x != x for x in key):
            continue
        if key in seen:
            rep[c] = seen[key]
        else:
            seen[key] = c
    tri = [[rep[3 * f + k] for k in range(3)] for f in range(n_faces)]

    def veq(a, b):
        return bool((P[a] == P[b]).all())

    degenerate = [veq(t[0], t[1]) or veq(t[0], t[2]) or veq(t[1], t[2]) for t in tri]
    good = [f for f in range(n_faces) if not degenerate[f]]
    G = len(good)
    tg = [tri[f] for f in good]

    # InitTriInfo
    v_os, v_ot, orient, group_any = [], [], [], []
    for t in tg:
        p1, p2, p3 = P[t[0]], P[t[1]], P[t[2]]
        u1, u2, u3 = UV[t[0]], UV[t[1]], UV[t[2]]
        t21x, t21y = u2[0] - u1[0], u2[1] - u1[1]
        t31x, t31y = u3[0] - u1[0], u3[1] - u1[1]
        d1, d2 = p2 - p1, p3 - p1
        area = t21x * t31y - t21y * t31x
        os_ = t31y * d1 - t21y * d2
        ot_ = (-t31x) * d1 + t21x * d2
        preserving = bool(area > 0)
        is_any = True
        o_s = np.zeros(3, f32)
        o_t = np.zeros(3, f32)
        if abs(area) > FLT_MIN:
            len_s, len_t = _length(os_), _length(ot_)
            sign = f32(1.0) if preserving else f32(-1.0)
            if len_s > FLT_MIN:
                o_s = (sign / len_s) * os_
            if len_t > FLT_MIN:
                o_t = (sign / len_t) * ot_
            if len_s / abs(area) > FLT_MIN and len_t / abs(area) > FLT_MIN:
                is_any = False
        v_os.append(o_s)
        v_ot.append(o_t)
        orient.append(preserving)
        group_any.append(is_any)

    # BuildNeighbors: edges sorted by (min, max, triangle); greedy pairing of opposite directions.
    def edge_slot(t, a, b):
        for i in range(3):
            if {t[i], t[(i + 1) % 3]} == {a, b}:
                return i
        raise AssertionError

    edges = sorted((min(t[i], t[(i + 1) % 3]), max(t[i], t[(i + 1) % 3]), g)
                   for g, t in enumerate(tg) for i in range(3))
    neigh = [[-1, -1, -1] for _ in range(G)]
    for e, (a, b, g) in enumerate(edges):
        ka = edge_slot(tg[g], a, b)
        if neigh[g][ka] != -1:
            continue
        a_start, a_end = tg[g][ka], tg[g][(ka + 1) % 3]
        j = e + 1
        while j < len(edges) and edges[j][:2] == (a, b):
            t = edges[j][2]
            kb = edge_slot(tg[t], a, b)
            b_start, b_end = tg[t][kb], tg[t][(kb + 1) % 3]
            if a_start == b_end and a_end == b_start and neigh[t][kb] == -1:
                neigh[g][ka] = t
                neigh[t][kb] = g
                break
            j += 1

    # Build4RuleGroups with the recursive AssignRecur.
    assigned = [[None, None, None] for _ in range(G)]
    groups = []

    def assign(g, group):
        i = tg[g].index(group["rep"])
        if assigned[g][i] is group:
            return True
        if assigned[g][i] is not None:
            return False
        if group_any[g] and all(a is None for a in assigned[g]):
            orient[g] = group["orient"]
        if orient[g] != group["orient"]:
            return False
        group["faces"].append(g)
        assigned[g][i] = group
        left, right = neigh[g][i], neigh[g][(i + 2) % 3]
        if left >= 0:
            assign(left, group)
        if right >= 0:
            assign(right, group)
        return True

    for g in range(G):
        for i in range(3):
            if not group_any[g] and assigned[g][i] is None:
                group = {"rep": tg[g][i], "orient": orient[g], "faces": [g]}
                groups.append(group)
                assigned[g][i] = group
                left, right = neigh[g][i], neigh[g][(i + 2) % 3]
                if left >= 0:
                    assign(left, group)
                if right >= 0:
                    assign(right, group)

    # GenerateTSpaces / EvalTspace.
    thres_cos = f32(math.cos(float(f32(f32(angular_threshold) * f32(math.pi)) / f32(180.0))))
    out = np.zeros((n_faces, 3, 4), dtype=np.float64)
    out[..., 0] = 1.0
    out[..., 3] = -1.0
    has_frame = np.zeros((n_faces, 3), dtype=bool)

    def eval_tspace(members, vrep):
        res = np.zeros(3, f32)
        for f in members:
            if group_any[f]:
                continue
            i = tg[f].index(vrep)
            n = N[vrep]
            o_s = _project(v_os[f], n)
            if _not_zero(o_s):
                o_s = _normalise(o_s)
            i0, i1, i2 = tg[f][(i + 2) % 3], tg[f][i], tg[f][(i + 1) % 3]
            e1 = _project(P[i0] - P[i1], n)
            e2 = _project(P[i2] - P[i1], n)
            if _not_zero(e1):
                e1 = _normalise(e1)
            if _not_zero(e2):
                e2 = _normalise(e2)
            c = _dot(e1, e2)
            c = f32(1.0) if c > 1 else (f32(-1.0) if c < -1 else c)
            res = res + f32(math.acos(float(c))) * o_s
        ok = _not_zero(res)
        return (_normalise(res) if ok else res), ok

    for group in groups:
        n = N[group["rep"]]
        subgroups = []
        for f in group["faces"]:
            index = [a is group for a in assigned[f]].index(True)
            o_s = _project(v_os[f], n)
            o_t = _project(v_ot[f], n)
            o_s = _normalise(o_s) if _not_zero(o_s) else o_s
            o_t = _normalise(o_t) if _not_zero(o_t) else o_t
            members = []
            for t in group["faces"]:
                o_s2 = _project(v_os[t], n)
                o_t2 = _project(v_ot[t], n)
                o_s2 = _normalise(o_s2) if _not_zero(o_s2) else o_s2
                o_t2 = _normalise(o_t2) if _not_zero(o_t2) else o_t2
                if (group_any[f] or group_any[t] or f == t
                        or (_dot(o_s, o_s2) > thres_cos and _dot(o_t, o_t2) > thres_cos)):
                    members.append(t)
            members.sort()
            for sub_members, sub_value in subgroups:
                if sub_members == members:
                    value = sub_value
                    break
            else:
                value = eval_tspace(members, group["rep"])
                subgroups.append((members, value))
            face = good[f]
            out[face, index, :3] = value[0]
            out[face, index, 3] = 1.0 if group["orient"] else -1.0
            has_frame[face, index] = value[1]

    # DegenEpilogue: copy from the first healthy corner (in healthy-face order) with the same index.
    for f in range(n_faces):
        if not degenerate[f]:
            continue
        for i in range(3):
            for g, t in enumerate(tg):
                if tri[f][i] in t:
                    k = t.index(tri[f][i])
                    out[f, i] = out[good[g], k]
                    has_frame[f, i] = has_frame[good[g], k]
                    break
    return out, has_frame


# ---------------------------------------------------------------------------------------------------
# Meshes
# ---------------------------------------------------------------------------------------------------


def grid(nx, ny, size=(1.0, 1.0)):
    """A plane z = 0 of ``nx x ny`` quads, two triangles each; uv = (x/size_x, y/size_y)."""
    u, v = np.meshgrid(np.linspace(0, 1, nx + 1), np.linspace(0, 1, ny + 1))
    positions = np.stack([u.ravel() * size[0], v.ravel() * size[1], np.zeros(u.size)], axis=1)
    normals = np.tile([0.0, 0.0, 1.0], (len(positions), 1))
    uvs = np.stack([u.ravel(), v.ravel()], axis=1)
    idx = np.arange((nx + 1) * (ny + 1)).reshape(ny + 1, nx + 1)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return positions, normals, uvs, faces


def uv_sphere(n_lon, n_lat):
    """A UV sphere with a seam at u = 0/1 (duplicated column) and pole rings; unit normals = positions.

    u = phi / 2 pi (longitude), v = 1 - theta / pi (v up, colatitude theta from +z).
    """
    phi = np.linspace(0, 2 * np.pi, n_lon + 1)
    theta = np.linspace(0, np.pi, n_lat + 1)
    T, PH = np.meshgrid(theta, phi, indexing="ij")
    sin_t, cos_t = np.sin(T), np.cos(T)
    sin_t[[0, -1]] = 0.0  # exact poles: sin(pi) is 1.2e-16, which would make slivers, not degenerates
    cos_t[[0, -1]] = [[1.0], [-1.0]]
    positions = np.stack([sin_t * np.cos(PH), sin_t * np.sin(PH), cos_t], -1).reshape(-1, 3)
    uvs = np.stack([PH / (2 * np.pi), 1 - T / np.pi], -1).reshape(-1, 2)
    idx = np.arange((n_lat + 1) * (n_lon + 1)).reshape(n_lat + 1, n_lon + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return positions, positions.copy(), uvs, faces


def corners(positions, normals, uvs, faces):
    return positions[faces], normals[faces], uvs[faces]


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(unit(a) * unit(b), axis=-1), -1, 1)))


def assert_valid_frames(tangents, corner_normals, orthogonal=True):
    assert tangents.shape == corner_normals.shape[:-1] + (4,)
    assert np.isfinite(tangents).all()
    np.testing.assert_allclose(np.linalg.norm(tangents[..., :3], axis=-1), 1.0, atol=1e-12)
    assert set(np.unique(tangents[..., 3])) <= {-1.0, 1.0}
    if orthogonal:
        n = unit(corner_normals)
        assert np.abs(np.sum(n * tangents[..., :3], axis=-1)).max() < 1e-6


def random_messy_mesh(rng, nx=5, ny=4):
    """A bumpy grid with per-face random uv defects: every special case the reference handles.

    Returns corner arrays (F, 3, k). Some triangles get mirrored uvs, some zero uv area (collapsed uvs
    or collinear uvs), some two equal positions (degenerate), some duplicated faces (non-manifold edges),
    some flipped winding, some hard edges (normals not shared), and uvs are shared so welds happen.
    """
    positions, _, uvs, faces = grid(nx, ny)
    positions = positions.copy()
    positions[:, 2] = 0.2 * np.sin(3 * positions[:, 0]) * np.cos(2 * positions[:, 1])
    normals = unit(np.stack([-0.6 * np.cos(3 * positions[:, 0]) * np.cos(2 * positions[:, 1]),
                             0.4 * np.sin(3 * positions[:, 0]) * np.sin(2 * positions[:, 1]),
                             np.ones(len(positions))], axis=1))
    # Quantise so float32 rounding does not matter and exact equalities are easy to produce.
    positions = np.round(positions * 64) / 64
    normals = np.round(normals * 1024) / 1024
    cp, cn, cuv = (a.copy() for a in corners(positions, normals, uvs, faces))
    n_faces = len(faces)
    choice = rng.integers(0, 10, n_faces)
    for f in range(n_faces):
        kind = choice[f]
        if kind == 1:  # mirrored island piece: u -> 1 - u on this face
            cuv[f, :, 0] = 1 - cuv[f, :, 0]
        elif kind == 2:  # zero uv area: all three uvs equal
            cuv[f] = cuv[f, 0]
        elif kind == 3:  # zero uv area: collinear uvs
            cuv[f, 2] = 2 * cuv[f, 1] - cuv[f, 0]
        elif kind == 4:  # degenerate: two equal positions
            cp[f, 1] = cp[f, 0]
        elif kind == 5:  # hard edge: this face's normals differ
            cn[f] = unit(cn[f] + np.array([0.25, 0.0, 0.0]))
            cn[f] = np.round(cn[f] * 1024) / 1024
        elif kind == 6:  # flipped winding
            cp[f], cn[f], cuv[f] = cp[f, ::-1].copy(), cn[f, ::-1].copy(), cuv[f, ::-1].copy()
    extra = rng.choice(n_faces, size=3, replace=False)  # non-manifold: the same face again
    cp = np.concatenate([cp, cp[extra]])
    cn = np.concatenate([cn, cn[extra]])
    cuv = np.concatenate([cuv, cuv[extra]])
    order = rng.permutation(len(cp))
    return cp[order], cn[order], cuv[order]


def assert_matches_reference(cp, cn, cuv, atol=5e-7):
    ours = mikktspace_corners(cp, cn, cuv)
    ref, has_frame = _reference(cp, cn, cuv)
    np.testing.assert_array_equal(ours[..., 3], ref[..., 3])
    np.testing.assert_allclose(ours[has_frame][:, :3], ref[has_frame][:, :3], atol=atol)
    if (~has_frame).any():  # the documented fallback where the reference has no frame
        np.testing.assert_allclose(ours[~has_frame][:, :3], fallback_tangents(cn[~has_frame]), atol=1e-12)
    assert np.isfinite(ours).all()
    return ours, has_frame


# ---------------------------------------------------------------------------------------------------
# Hand-worked values, derived by following the reference algorithm step by step
# ---------------------------------------------------------------------------------------------------


def _two_triangle_fan(normal_at_o=(0.0, 0.0, 1.0)):
    """Triangles A = (O, X, Y) and B = (O, Y, W) sharing the edge O-Y, in the plane z = 0.

    O = (0,0,0), X = (1,0,0), Y = (0,1,0), W = (-1,-1,0); uv O (0,0), X (1,0), Y (0,1), W (-1,0).
    """
    O, X, Y, W = (0, 0, 0), (1, 0, 0), (0, 1, 0), (-1, -1, 0)
    cp = np.array([[O, X, Y], [O, Y, W]], dtype=float)
    cuv = np.array([[(0, 0), (1, 0), (0, 1)], [(0, 0), (0, 1), (-1, 0)]], dtype=float)
    cn = np.tile([0.0, 0.0, 1.0], (2, 3, 1))
    cn[0, 0] = cn[1, 0] = normal_at_o
    return cp, cn, cuv


def test_hand_worked_fan_flat_normals():
    # A: t21 = (1,0), t31 = (0,1), d1 = X-O, d2 = Y-O: area = 1 > 0 (preserving), vOs = d1 = (1,0,0).
    # B: t21 = (0,1), t31 = (-1,0), d1 = Y-O = (0,1,0), d2 = W-O = (-1,-1,0): area = 0*0 - 1*(-1) = 1,
    #    vOs = t31y*d1 - t21y*d2 = -d2 = (1,1,0) -> (1,1,0)/sqrt 2.
    # O is one welded vertex for both (same p, n, uv) and A, B are neighbours across O-Y with the same
    # orientation, so one group. Angles at O: A 90 deg, B between OY and OW = 135 deg.
    # T(O) = normalize(pi/2 (1,0,0) + 3pi/4 (1,1,0)/sqrt2) = (3.236877, 1.666081, 0) / 3.640495
    #      = (0.889131, 0.457652, 0).
    # At Y (also welded): A's angle between Y->O (0,-1) and Y->X (1,-1) = 45 deg; B's between Y->W
    # (-1,-2) and Y->O (0,-1) = atan(1/2) = 26.565 deg.
    # X and W each belong to one triangle: T = that triangle's vOs.
    cp, cn, cuv = _two_triangle_fan()
    t = mikktspace_corners(cp, cn, cuv)
    t_o = np.array([0.8891312, 0.4576524, 0.0])
    b_at_y = math.atan(0.5)
    t_y = unit(np.array([math.pi / 4 + b_at_y / math.sqrt(2), b_at_y / math.sqrt(2), 0.0]))
    np.testing.assert_allclose(t[0, 0, :3], t_o, atol=1e-7)
    np.testing.assert_allclose(t[1, 0, :3], t_o, atol=1e-7)
    np.testing.assert_allclose(t[0, 2, :3], t_y, atol=1e-7)
    np.testing.assert_allclose(t[1, 1, :3], t_y, atol=1e-7)
    np.testing.assert_allclose(t[0, 1, :3], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(t[1, 2, :3], np.array([1, 1, 0]) / math.sqrt(2), atol=1e-12)
    np.testing.assert_array_equal(t[..., 3], 1.0)
    assert_matches_reference(cp, cn, cuv)


def test_hand_worked_fan_tilted_normal_projects_before_weighting():
    # With N(O) = (0.6, 0, 0.8) on both corners at O, each face tangent is projected onto N's plane and
    # renormalised, and so are the two edges that give the corner angle; only then weighted and summed.
    n = np.array([0.6, 0.0, 0.8])
    cp, cn, cuv = _two_triangle_fan(n)

    def proj(v):
        v = np.asarray(v, float)
        return unit(v - (v @ n) * n)

    def corner_angle(a, b):
        return math.acos(np.clip(proj(a) @ proj(b), -1, 1))

    a_angle = corner_angle([1, 0, 0], [0, 1, 0])  # A at O: edges O->Y (previous) and O->X (next)
    b_angle = corner_angle([-1, -1, 0], [0, 1, 0])  # B at O: edges O->W and O->Y
    expected = unit(a_angle * proj([1, 0, 0]) + b_angle * proj(np.array([1, 1, 0]) / math.sqrt(2)))
    t = mikktspace_corners(cp, cn, cuv)
    np.testing.assert_allclose(t[0, 0, :3], expected, atol=1e-7)
    np.testing.assert_allclose(t[1, 0, :3], expected, atol=1e-7)
    assert abs(t[0, 0, :3] @ n) < 1e-7
    assert_matches_reference(cp, cn, cuv)


def test_mirrored_neighbour_splits_the_group():
    # B's uv mirrored (W at u = +1): B's area becomes 0*0 - 1*1 = -1 < 0, not preserving, so at O and Y
    # the two faces fall in different groups: A keeps its own vOs, B gets its own with w = -1.
    cp, cn, cuv = _two_triangle_fan()
    cuv[1, 2] = (1, 0)
    t = mikktspace_corners(cp, cn, cuv)
    np.testing.assert_array_equal(t[0, :, 3], 1.0)
    np.testing.assert_array_equal(t[1, :, 3], -1.0)
    np.testing.assert_allclose(t[0, :, :3], np.tile([1, 0, 0], (3, 1)), atol=1e-12)
    # B mirrored: vOs = t31y*d1 - t21y*d2 = -d2 = (1,1,0), times sign -1 -> (-1,-1,0)/sqrt2 (towards +u).
    np.testing.assert_allclose(t[1, :, :3], np.tile(np.array([-1, -1, 0]) / math.sqrt(2), (3, 1)), atol=1e-12)
    assert_matches_reference(cp, cn, cuv)


def test_zero_area_triangle_joins_first_group_and_contributes_nothing():
    # Third triangle C = (O, W, V) with all uvs at (-1, 0)... its uv area is zero: GROUP_WITH_ANY.
    # At O it is reached from B through the edge O-W (O, W welded since uvs agree at those corners).
    cp, cn, cuv = _two_triangle_fan()
    cp = np.concatenate([cp, [[(0, 0, 0), (-1, -1, 0), (0, -1, 0)]]])
    cn = np.concatenate([cn, np.tile([0.0, 0.0, 1.0], (1, 3, 1))])
    cuv = np.concatenate([cuv, [[(0, 0), (-1, 0), (-0.5, 0)]]])  # collinear uvs: zero area
    t = mikktspace_corners(cp, cn, cuv)
    fan = mikktspace_corners(*_two_triangle_fan())
    np.testing.assert_allclose(t[2, 0], t[1, 0], atol=0)  # C at O shares B's group at O
    np.testing.assert_allclose(t[:2], fan, atol=1e-12)  # and adds nothing to it
    ours, has_frame = assert_matches_reference(cp, cn, cuv)
    assert not has_frame[2, 2]  # C's lone corner: no group reaches it, fallback
    np.testing.assert_allclose(ours[2, 2, :3], fallback_tangents([0, 0, 1.0]), atol=0)
    assert ours[2, 2, 3] == -1.0


# ---------------------------------------------------------------------------------------------------
# Agreement with the sequential reference on messy random meshes
# ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(12))
def test_matches_sequential_reference_on_messy_meshes(seed):
    rng = np.random.default_rng(seed)
    cp, cn, cuv = random_messy_mesh(rng)
    assert_matches_reference(cp, cn, cuv)


def test_matches_sequential_reference_on_sphere_with_poles_and_seam():
    cp, cn, cuv = corners(*uv_sphere(10, 6))
    ours, has_frame = assert_matches_reference(cp, cn, cuv)
    # Pole triangles with two pole corners are degenerate and copy from a healthy corner of the same
    # welded vertex; the pole vertex of the last column (u = 1) has none: default frame, two corners.
    assert (~has_frame).sum() == 2
    assert (np.abs(cp[~has_frame][:, 2]) == 1).all()


def mirror_seam_with_collapsed_strip(rng, nx=6, ny=5):
    """u = |x| on x in [-1, 1] (mirror seam at x = 0, welded), one row of vertices given the v of the
    row below, so the strip of quads between them has zero uv area (GROUP_WITH_ANY) and crosses the
    seam: which group reaches those triangles first decides their orientation (the reference's one
    order dependency). Faces shuffled and corners rotated at random. Returns corner arrays."""
    positions, normals, uvs, faces = grid(nx, ny, size=(2.0, 1.0))
    positions[:, 0] -= 1.0
    v = uvs[:, 1].copy()
    rows = np.unique(v)
    j = rng.integers(1, ny)
    v[v == rows[j]] = rows[j - 1]
    uvs = np.column_stack([np.abs(positions[:, 0]), v])
    positions[:, 2] = 0.1 * np.cos(2 * positions[:, 0]) * positions[:, 1]
    faces = faces[rng.permutation(len(faces))]
    shift = rng.integers(0, 3, len(faces))
    faces = np.array([np.roll(f, -s) for f, s in zip(faces, shift)])
    return corners(positions, normals, uvs, faces)


@pytest.mark.parametrize("seed", range(6))
def test_matches_sequential_reference_where_zero_area_strip_crosses_a_mirror_seam(seed):
    cp, cn, cuv = mirror_seam_with_collapsed_strip(np.random.default_rng(seed))
    ours, has_frame = assert_matches_reference(cp, cn, cuv)
    assert set(np.unique(ours[..., 3])) == {-1.0, 1.0}


def test_subgroup_split_for_exactly_antiparallel_tangents():
    # A = (O, X, Y) flat; B = (O, Y, W) folded back over A with W = (1, 0, 0.5), uv W = (-1, 0). Both
    # preserving (uv area 1), neighbours across O-Y, normals (0,0,1) shared: one group at O and at Y.
    # A's vOs = (1,0,0); B's vOs = -(W - O) -> projected onto N's plane: (-1,0,0). fCosS = -1 is not
    # > fThresCos = -1, so GenerateTSpaces splits the group: each face keeps its own tangent. Without
    # the split the angle-weighted sum would be zero (90 deg each).
    cp = np.array([[(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 0, 0), (0, 1, 0), (1, 0, 0.5)]], float)
    cuv = np.array([[(0, 0), (1, 0), (0, 1)], [(0, 0), (0, 1), (-1, 0)]], float)
    cn = np.tile([0.0, 0.0, 1.0], (2, 3, 1))
    t = mikktspace_corners(cp, cn, cuv)
    np.testing.assert_allclose(t[0, :, :3], np.tile([1, 0, 0], (3, 1)), atol=1e-7)
    np.testing.assert_allclose(t[1, :, :3], np.tile([-1, 0, 0], (3, 1)), atol=1e-7)
    np.testing.assert_array_equal(t[..., 3], 1.0)
    assert_matches_reference(cp, cn, cuv)


def _z_squared_fan(n):
    """n triangles around a centre, uv = centre + 0.4 (cos 2 theta, sin 2 theta) on the ring: the uv map
    winds twice, so face tangents turn through 720 degrees around the centre, and faces half a turn of
    uv apart have (nearly or exactly) antiparallel tangents."""
    theta = 2 * np.pi * np.arange(n) / n
    ring = np.stack([np.cos(theta), np.sin(theta), np.zeros(n)], 1)
    uv_ring = np.stack([0.5 + 0.4 * np.cos(2 * theta), 0.5 + 0.4 * np.sin(2 * theta)], 1)
    nxt = (np.arange(n) + 1) % n
    cp = np.stack([np.zeros((n, 3)), ring, ring[nxt]], axis=1)
    cuv = np.stack([np.full((n, 2), 0.5), uv_ring, uv_ring[nxt]], axis=1)
    return cp, np.tile([0.0, 0.0, 1.0], (n, 3, 1)), cuv


@pytest.mark.parametrize("n", [8, 9, 12, 16])
def test_subgroups_at_a_vertex_where_tangents_turn_twice(n):
    cp, cn, cuv = _z_squared_fan(n)
    ours, has_frame = assert_matches_reference(cp, cn, cuv)
    centre = ours[:, 0, :3]
    assert np.ptp(centre, axis=0).max() > 0.5  # the centre's one group was split into subgroups


# ---------------------------------------------------------------------------------------------------
# Analytic truth
# ---------------------------------------------------------------------------------------------------


def test_affine_uv_on_plane_gives_dp_du():
    # p = A (u, v) for an invertible 2x2 A embedded in z = 0: dp/du = A[:, 0], dp/dv = A[:, 1].
    positions, normals, uvs, faces = grid(6, 5)
    A = np.array([[2.0, 0.7], [-0.4, 1.5]])
    positions = np.column_stack([uvs @ A.T, np.zeros(len(uvs))])
    t = mikktspace(positions, normals, uvs, faces)
    dp_du = unit(np.array([A[0, 0], A[1, 0], 0.0]))
    np.testing.assert_allclose(t[..., :3].reshape(-1, 3), np.tile(dp_du, (t.size // 4, 1)), atol=1e-6)
    np.testing.assert_array_equal(t[..., 3], 1.0)
    b = bitangents(normals[faces], t)
    dp_dv = np.array([A[0, 1], A[1, 1], 0.0])
    # B = w N x T is the part of dp/dv orthogonal to T, so it points within 90 deg of dp/dv.
    assert (b.reshape(-1, 3) @ dp_dv > 0).all()


def test_uv_sphere_tangent_converges_to_dp_dphi():
    # Away from the poles, dp/du on the unit sphere is along (-sin phi, cos phi, 0). The discrete
    # tangent is an angle-weighted average of face derivatives around the vertex, first-order accurate
    # in the segment angle; the error must fall like h when the resolution doubles.
    errors = []
    for n_lon, n_lat in ((16, 8), (32, 16), (64, 32)):
        positions, normals, uvs, faces = uv_sphere(n_lon, n_lat)
        t = mikktspace(positions, normals, uvs, faces)
        p = positions[faces]
        ring = np.abs(p[..., 2]) < 0.9  # away from the poles
        phi = np.arctan2(p[..., 1], p[..., 0])
        analytic = np.stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)], -1)
        errors.append(angle_deg(t[..., :3][ring], analytic[ring]).max())
        healthy = (np.abs(p[..., 2]) == 1).sum(axis=1) < 2  # not a pole triangle with two pole corners
        assert (t[healthy, :, 3] == 1.0).all()
        assert_valid_frames(t, normals[faces])
    assert errors[0] < 360 / 16 / 2  # below half a segment at the coarsest resolution
    # First order: measured 8.0, 4.7, 2.5 deg (ratios 1.71, 1.89, tending to 2).
    assert errors[1] <= errors[0] / 1.6 and errors[2] <= errors[1] / 1.8, errors


def test_mirrored_uv_plane_signs_and_tangents():
    # x in [-1, 1], u = |x| (mirror line at x = 0, seam vertices shared and welded), v = y.
    positions, normals, uvs, faces = grid(8, 3, size=(2.0, 1.0))
    positions[:, 0] -= 1.0
    uvs = np.column_stack([np.abs(positions[:, 0]), uvs[:, 1]])
    t = mikktspace(positions, normals, uvs, faces)
    centre_x = positions[faces][:, :, 0].mean(axis=1)
    left = centre_x < 0
    np.testing.assert_array_equal(t[left, :, 3], -1.0)
    np.testing.assert_array_equal(t[~left, :, 3], 1.0)
    np.testing.assert_allclose(t[left, :, :3].reshape(-1, 3), np.tile([-1, 0, 0], (3 * left.sum(), 1)), atol=1e-12)
    np.testing.assert_allclose(t[~left, :, :3].reshape(-1, 3), np.tile([1, 0, 0], (3 * (~left).sum(), 1)), atol=1e-12)
    # The bitangent follows +v on both halves: w flips it back.
    b = bitangents(normals[faces], t)
    np.testing.assert_allclose(b.reshape(-1, 3), np.tile([0, 1, 0], (t.size // 4, 1)), atol=1e-12)


def test_mirrored_uv_cylinder():
    # A cylinder around z; u = |phi| / pi mirrors the back half onto the front, v = z.
    n_lon, n_z = 24, 4
    phi = np.linspace(-np.pi, np.pi, n_lon + 1)
    z = np.linspace(0, 1, n_z + 1)
    Z, PH = np.meshgrid(z, phi, indexing="ij")
    positions = np.stack([np.cos(PH), np.sin(PH), Z], -1).reshape(-1, 3)
    normals = np.stack([np.cos(PH), np.sin(PH), 0 * Z], -1).reshape(-1, 3)
    uvs = np.stack([np.abs(PH) / np.pi, Z], -1).reshape(-1, 2)
    idx = np.arange((n_z + 1) * (n_lon + 1)).reshape(n_z + 1, n_lon + 1)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    t = mikktspace(positions, normals, uvs, faces)
    face_phi = PH.ravel()[faces].mean(axis=1)
    np.testing.assert_array_equal(t[face_phi < 0, :, 3], -1.0)
    np.testing.assert_array_equal(t[face_phi > 0, :, 3], 1.0)
    # T points along increasing u = |phi|/pi: +dp/dphi on the front half, -dp/dphi on the back.
    p = positions[faces]
    ph = np.arctan2(p[..., 1], p[..., 0])
    dp_dphi = np.stack([-np.sin(ph), np.cos(ph), 0 * ph], -1)
    direction = np.where((face_phi > 0)[:, None, None], dp_dphi, -dp_dphi)
    assert angle_deg(t[..., :3], direction).max() < 1e-5
    assert_valid_frames(t, normals[faces])


def test_hard_edge_seam_keeps_sides_apart():
    # Two faces of a box meeting at a 90-degree edge with shared positions and uvs but per-face normals:
    # the edge corners are not welded (normals differ), so each side keeps its own frame.
    top = np.array([[(0, 0, 1), (1, 0, 1), (1, 1, 1)], [(0, 0, 1), (1, 1, 1), (0, 1, 1)]], float)
    side = np.array([[(0, 0, 0), (1, 0, 0), (1, 0, 1)], [(0, 0, 0), (1, 0, 1), (0, 0, 1)]], float)
    cp = np.concatenate([top, side])
    cn = np.concatenate([np.tile([0, 0, 1.0], (2, 3, 1)), np.tile([0, -1, 0.0], (2, 3, 1))])
    cuv = np.array([[(0, 1), (1, 1), (1, 2)], [(0, 1), (1, 2), (0, 2)],
                    [(0, 0), (1, 0), (1, 1)], [(0, 0), (1, 1), (0, 1)]], float)
    t = mikktspace_corners(cp, cn, cuv)
    np.testing.assert_allclose(t[..., :3].reshape(-1, 3), np.tile([1, 0, 0], (12, 1)), atol=1e-12)
    assert_valid_frames(t, cn)
    assert_matches_reference(cp, cn, cuv)
    # Now share one normal along the edge (smooth): the edge corners weld, one group spans both faces
    # there, and the tangent is still x (both faces have dp/du = x), orthogonal to the shared normal.
    shared = unit(np.array([0.0, -1.0, 1.0]))
    cn_smooth = cn.copy()
    on_edge = (cp[..., 1] == 0) & (cp[..., 2] == 1)
    cn_smooth[on_edge] = np.round(shared * 1024) / 1024
    t_smooth = mikktspace_corners(cp, cn_smooth, cuv)
    np.testing.assert_allclose(t_smooth[..., :3].reshape(-1, 3), np.tile([1, 0, 0], (12, 1)), atol=1e-7)
    assert_matches_reference(cp, cn_smooth, cuv)
    # And with the side face's u reversed, the edge splits by orientation as well.
    cuv2 = cuv.copy()
    cuv2[2:, :, 0] = 1 - cuv2[2:, :, 0]
    t2 = mikktspace_corners(cp, cn, cuv2)
    np.testing.assert_array_equal(t2[2:, :, 3], -1.0)
    np.testing.assert_allclose(t2[2:, :, :3].reshape(-1, 3), np.tile([-1, 0, 0], (6, 1)), atol=1e-12)


# ---------------------------------------------------------------------------------------------------
# Invariances
# ---------------------------------------------------------------------------------------------------


def _bumpy_sphere():
    positions, normals, uvs, faces = uv_sphere(12, 7)
    r = 1 + 0.1 * np.sin(3 * positions[:, 0]) * np.cos(2 * positions[:, 2])
    positions = positions * r[:, None]
    return positions, normals, uvs, faces


def test_invariant_to_corner_rotation_face_order_and_reindexing():
    positions, normals, uvs, faces = _bumpy_sphere()
    reference = mikktspace(positions, normals, uvs, faces)
    rng = np.random.default_rng(3)
    # Rotating the corners of each face (same winding) rotates the output with them.
    shift = rng.integers(0, 3, len(faces))
    rolled = np.array([np.roll(f, -s) for f, s in zip(faces, shift)])
    out = mikktspace(positions, normals, uvs, rolled)
    back = np.array([np.roll(o, s, axis=0) for o, s in zip(out, shift)])
    np.testing.assert_allclose(back, reference, atol=1e-6)
    # Face order.
    perm = rng.permutation(len(faces))
    # Float32 sums in a different order: equal to float32 rounding, as in the reference.
    np.testing.assert_allclose(mikktspace(positions, normals, uvs, faces[perm]), reference[perm], atol=1e-6)
    # Re-indexing: shuffled, duplicated vertices (each corner its own index) weld back by value.
    vperm = rng.permutation(len(positions))
    inverse = np.argsort(vperm)
    out = mikktspace(positions[vperm], normals[vperm], uvs[vperm], inverse[faces])
    np.testing.assert_allclose(out, reference, atol=1e-12)
    cp, cn, cuv = corners(positions, normals, uvs, faces)
    np.testing.assert_allclose(mikktspace_corners(cp, cn, cuv), reference, atol=1e-12)
    flat = np.arange(3 * len(faces)).reshape(-1, 3)
    out = mikktspace(cp.reshape(-1, 3), cn.reshape(-1, 3), cuv.reshape(-1, 2), flat)
    np.testing.assert_allclose(out, reference, atol=1e-12)


def test_negative_zero_welds_with_zero():
    positions, normals, uvs, faces = grid(3, 3)
    reference = mikktspace(positions, normals, uvs, faces)
    cp, cn, cuv = corners(positions, normals, uvs, faces)
    cn = cn.copy()
    cn[::2, :, 0] = -0.0  # same value for C's ==, different bits
    np.testing.assert_allclose(mikktspace_corners(cp, cn, cuv), reference, atol=0)


# ---------------------------------------------------------------------------------------------------
# Failure places: degenerate input, NaN, bad arrays
# ---------------------------------------------------------------------------------------------------


def test_degenerate_and_zero_area_triangles_are_finite():
    positions, normals, uvs, faces = grid(4, 4)
    positions = positions.copy()
    uvs = uvs.copy()
    faces = faces.copy()
    faces[3] = [faces[3][0], faces[3][0], faces[3][1]]  # repeated index: degenerate
    uvs[faces[7]] = uvs[faces[7][0]]  # all corners of one face at one uv: zero area
    t = mikktspace(positions, normals, uvs, faces)
    assert_valid_frames(t, normals[faces])
    # A mesh that is nothing but degenerate and zero-area triangles.
    cp = np.zeros((4, 3, 3))
    cp[:, 1, 0] = 1.0
    cn = np.tile([0, 0.6, 0.8], (4, 3, 1))
    cuv = np.zeros((4, 3, 2))
    t = mikktspace_corners(cp, cn, cuv)
    assert_valid_frames(t, cn)
    np.testing.assert_array_equal(t[..., 3], -1.0)  # the reference's default sign


def test_nan_inputs_give_finite_frames():
    positions, normals, uvs, faces = grid(3, 3)
    normals = normals.copy()
    positions = positions.copy()
    normals[4] = np.nan
    positions[9, 1] = np.nan
    uvs = uvs.copy()
    uvs[2, 0] = np.inf
    t = mikktspace(positions, normals, uvs, faces)
    assert np.isfinite(t).all()
    np.testing.assert_allclose(np.linalg.norm(t[..., :3], axis=-1), 1.0)
    untouched = ~np.isin(faces, [2, 4, 9]).any(axis=1)
    np.testing.assert_allclose(t[untouched, :, :3].reshape(-1, 3)[:, 0], 1.0, atol=1e-12)


def test_fallback_tangents_are_orthogonal_unit():
    n = unit(np.random.default_rng(0).normal(size=(200, 3)))
    n = np.concatenate([n, [[1, 0, 0], [-1, 0, 0], [0, 0, 0], [np.nan, 0, 0]]])
    t = fallback_tangents(n)
    np.testing.assert_allclose(np.linalg.norm(t, axis=-1), 1.0)
    assert np.abs(np.sum(t[:-2] * n[:-2], axis=-1)).max() < 1e-12
    np.testing.assert_array_equal(t[-2:], [[1, 0, 0], [1, 0, 0]])


def test_bad_arrays_raise_mesh_error():
    positions, normals, uvs, faces = grid(2, 2)
    with pytest.raises(MeshError, match="faces index vertices"):
        mikktspace(positions, normals, uvs, faces + 100)
    with pytest.raises(MeshError, match="expected"):
        mikktspace(positions[:, :2], normals, uvs, faces)
    with pytest.raises(MeshError, match="must match"):
        mikktspace(positions, normals[:-1], uvs, faces)
    with pytest.raises(MeshError, match="faces"):
        mikktspace(positions, normals, uvs, faces.astype(float))
    with pytest.raises(MeshError, match="expected"):
        mikktspace_corners(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 2)))
    assert mikktspace(positions, normals, uvs, np.zeros((0, 3), int)).shape == (0, 3, 4)


def test_weld_survives_hash_collisions():
    # Every row given the same hash: the exact full-row sort must still separate the distinct rows.
    from bakekit.tangents import _ids_of_equal_words

    rng = np.random.default_rng(5)
    rows = rng.integers(0, 4, size=(300, 4)).astype(np.uint64)
    _, expected = np.unique(rows, axis=0, return_inverse=True)
    # Some rows in runs of their own hash, the others all sharing one: both paths at once.
    code = ((rows[:, 0] * 4 + rows[:, 1]) * 4 + rows[:, 2]) * 4 + rows[:, 3]  # a function of the row
    h = np.where(rows[:, 0] < 2, np.uint64(0), code << np.uint64(40))
    ids, n_ids = _ids_of_equal_words(rows, h)
    assert ids.min() >= 0 and ids.max() < n_ids
    np.testing.assert_array_equal(ids[:, None] == ids[None, :], expected.ravel()[:, None] == expected.ravel()[None, :])
    ids, n_ids = _ids_of_equal_words(rows, np.zeros(len(rows), dtype=np.uint64))
    assert ids.min() >= 0 and ids.max() < n_ids
    # same partition: equal rows <=> equal ids
    np.testing.assert_array_equal(ids[:, None] == ids[None, :], expected.ravel()[:, None] == expected.ravel()[None, :])


def test_unpackable_edge_keys_fall_back_to_lexsort():
    # With more welded ids than fit beside the corner index in one int64, the edge sort takes the
    # lexsort path; the result must not change.
    from bakekit.tangents import _mikktspace

    cp, cn, cuv = random_messy_mesh(np.random.default_rng(11), nx=40, ny=40)
    expected = mikktspace_corners(cp, cn, cuv)
    keys = np.concatenate([cp.reshape(-1, 3), cn.reshape(-1, 3), cuv.reshape(-1, 2)], axis=1).astype(np.float32)
    from bakekit.tangents import _weld_rows

    ids, n_ids, _ = _weld_rows(keys)
    n_faces = len(cp)
    f32c = np.float32
    out = _mikktspace(np.ascontiguousarray(cp.reshape(-1, 3).T.astype(f32c)),
                      np.ascontiguousarray(cn.reshape(-1, 3).T.astype(f32c)),
                      np.ascontiguousarray(cuv.reshape(-1, 2).T.astype(f32c)),
                      np.arange(3 * n_faces).reshape(n_faces, 3).T.copy(), ids.reshape(-1, 3).T.copy(), 2**26)
    np.testing.assert_array_equal(out, expected)


def test_long_groups_and_small_blocks_give_the_same_answer(monkeypatch):
    # A fan of 40 triangles around one vertex (a group longer than the 32 members summed step by step)
    # and the block size of the kernels shrunk to a few triangles: both paths must match the reference.
    import bakekit.tangents as tangents_module

    n = 40
    theta = 2 * np.pi * np.arange(n) / n
    ring = np.stack([np.cos(theta), np.sin(theta), 0.1 * np.sin(3 * theta)], 1)
    nxt = (np.arange(n) + 1) % n
    cp = np.stack([np.zeros((n, 3)), ring, ring[nxt]], axis=1)
    cuv = 0.5 + 0.4 * cp[..., :2]
    cn = np.tile(unit(np.array([0.1, 0.2, 1.0])), (n, 3, 1))
    assert_matches_reference(cp, cn, cuv)
    messy = random_messy_mesh(np.random.default_rng(21))
    expected = mikktspace_corners(*messy)
    monkeypatch.setattr(tangents_module, "_CHUNK", 7)
    np.testing.assert_array_equal(mikktspace_corners(*messy), expected)
    assert_matches_reference(cp, cn, cuv)


# ---------------------------------------------------------------------------------------------------
# Property test: random tiny meshes full of coincidences, against the sequential reference
# ---------------------------------------------------------------------------------------------------

_NORMALS = np.round(unit(np.array([[0, 0, 1], [0, 0.6, 0.8], [0.6, 0, 0.8], [0, 0, -1], [1, 1, 1.0]])) * 1024) / 1024


@settings(max_examples=60, deadline=None)
@given(st.integers(min_value=0, max_value=2**32 - 1))
def test_random_tiny_meshes_match_the_sequential_reference(seed):
    # Few vertices on a coarse grid, normals and uvs from small sets, random index triples: repeated
    # indices (degenerate), equal positions with different attributes (hard edges, uv seams), zero and
    # negative uv areas, edges shared by three or more faces in either direction, isolated faces.
    rng = np.random.default_rng(seed)
    n_vertices = int(rng.integers(4, 10))
    positions = rng.integers(0, 3, size=(n_vertices, 3)).astype(float)
    normals = _NORMALS[rng.integers(0, len(_NORMALS), n_vertices)]
    uvs = rng.integers(0, 3, size=(n_vertices, 2)) / 2.0
    faces = rng.integers(0, n_vertices, size=(int(rng.integers(1, 16)), 3))
    ours = mikktspace(positions, normals, uvs, faces)
    ref, has_frame = _reference(positions[faces], normals[faces], uvs[faces])
    np.testing.assert_array_equal(ours[..., 3], ref[..., 3])
    np.testing.assert_allclose(ours[has_frame][:, :3], ref[has_frame][:, :3], atol=5e-7)
    np.testing.assert_allclose(ours[~has_frame][:, :3], fallback_tangents(normals[faces][~has_frame]), atol=1e-12)
    assert np.isfinite(ours).all()
