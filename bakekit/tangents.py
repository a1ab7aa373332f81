"""MikkTSpace tangent frames, the basis bakers and renderers share (CONVENTIONS.md §7).

This is bakekit's own vectorised implementation of Morten Mikkelsen's reference ``mikktspace.c``
(``genTangSpaceDefault``: angular threshold 180 degrees, triangles only). It follows the reference step by
step; the names below are the reference's so a reader can put the two side by side:

1. **Weld** (``GenerateSharedVerticesIndexList``): two corners are the same vertex only when position,
   normal and uv are all exactly equal, compared as the reference compares them, in float32 (so -0.0
   equals 0.0 and a corner with a NaN welds with nothing). There is no tolerance.
2. **Degenerate triangles** (``MARK_DEGENERATE``, ``DegenPrologue``): a triangle with two equal positions
   takes no part in steps 3-6; each of its corners later copies the frame of the first healthy corner
   (in face order) of the same welded vertex (``DegenEpilogue``), or gets the default frame.
3. **Per triangle** (``InitTriInfo``), with ``d1 = p2 - p1``, ``d2 = p3 - p1`` and uv edges t21, t31:
   ``vOs = t31y * d1 - t21y * d2``, ``vOt = -t31x * d1 + t21x * d2``; the signed uv area
   ``t21x * t31y - t21y * t31x`` gives the orientation (``ORIENT_PRESERVING`` when > 0); vOs and vOt are
   normalised and multiplied by the orientation sign, so vOs always points along +u. A triangle whose
   uv area, ``|vOs| / |area|`` or ``|vOt| / |area|`` is not above ``FLT_MIN`` is ``GROUP_WITH_ANY``:
   it contributes nothing and joins whichever group reaches it first. These decisions are taken on
   float32 arithmetic exactly as the reference does it, so a borderline sign or zero is decided alike.
4. **Neighbours** (``BuildNeighborsFast``): healthy triangles sharing a welded edge in opposite
   directions are neighbours. Where more than two triangles share an edge, the reference pairs them
   greedily in face order; that greedy pairing equals "the k-th forward use with the k-th backward use",
   which is what is computed here with one sort.
5. **Groups** (``Build4RuleGroups``/``AssignRecur``): the corners of one welded vertex, connected through
   neighbour edges around that vertex, with the same orientation. A mirrored uv island therefore never
   shares a group with its mirror image. Groups are made in the reference's order (by their first corner
   in face order); a ``GROUP_WITH_ANY`` triangle takes the orientation of the first group that reaches
   it, at any of its corners, and then joins only groups of that orientation, as in the reference (its one
   order dependency). Groups are connected components (``scipy.sparse.csgraph``); only the few groups
   that touch a ``GROUP_WITH_ANY`` triangle are resolved in that order one by one.
6. **Tangent per group** (``GenerateTSpaces``/``EvalTspace``): for each healthy corner of the group, the
   face's vOs is projected onto the plane of the vertex normal and normalised, weighted by the corner
   angle (between the two edges at the corner, both projected onto that plane) and summed; the sum is
   normalised. The output is that tangent T and ``w = +1`` for an orientation-preserving group, ``-1``
   for a mirrored one (``m_setTSpaceBasic``).

Conventions and policies:

* UVs are OpenGL/OBJ v-up (CONVENTIONS.md §1). glTF's v-down uvs flip every w (and mirror T's
  relation to B): convert them with ``bakekit.conventions.gltf_uv_to_gl`` first.
* Normals are used exactly as given, like the reference (which assumes unit normals and never
  normalises them). Pass unit normals, or the projection is not onto the tangent plane.
* Inputs are rounded to float32 on entry, as the reference's float callbacks receive them; the
  continuous arithmetic (projections, angles, sums) is then float64, so results agree with a float32 run
  of the reference to about 1e-6, and the discrete decisions (welds, degeneracy, orientation, zero
  tests) are the reference's.
* Never NaN. Where the reference has no frame for a corner (a ``GROUP_WITH_ANY`` triangle no group
  reached, a degenerate triangle whose welded vertex has no healthy corner) it writes the default frame
  T = (1, 0, 0), w = -1 regardless of the normal; where a group's sum is zero it writes a zero tangent,
  and with non-finite inputs NaN. bakekit instead writes the **fallback tangent**: the x axis (the
  y axis when ``|N.x| > 0.9``) made orthogonal to the unit normal by Gram-Schmidt, or (1, 0, 0) when the
  normal itself is zero or not finite; w stays the reference's (-1 for the default frame, the group's
  sign for a zero sum). These corners lie on triangles with no uv area or no area at all, so no texel
  depends on them.
* Differences from the reference that remain: (a) the angular-threshold subgroup split of
  ``GenerateTSpaces`` is not applied; at the default threshold of 180 degrees it only acts when two
  faces of one group have exactly antiparallel projected tangents (``fCos <= -1`` in float32), e.g. a
  surface folded flat back onto itself with shared normals; (b) the fallback above; (c) float64
  instead of float32 arithmetic in step 6 (last-bit differences).
"""
from __future__ import annotations

import numpy as np

from .errors import MeshError

FLT_MIN = np.float32(np.finfo(np.float32).tiny)  # the reference's NotZero threshold
_F32 = np.float32

__all__ = ["mikktspace", "mikktspace_corners", "bitangents", "fallback_tangents", "FLT_MIN"]


# ---------------------------------------------------------------------------------------------------
# Public functions
# ---------------------------------------------------------------------------------------------------


def mikktspace(positions, normals, uvs, faces) -> np.ndarray:
    """MikkTSpace tangents per face corner of an indexed triangle mesh (CONVENTIONS.md §7).

    ``positions (V, 3)``, ``normals (V, 3)`` (unit), ``uvs (V, 2)`` (OpenGL v-up, §1), ``faces (F, 3)``
    integer vertex indices, counter-clockwise front. Returns ``(F, 3, 4) float64``: per corner the unit
    tangent xyz and the sign w in {+1, -1} (``B = w * cross(N, T)``, :func:`bitangents`). Corners of one
    vertex index always get the same frame when position, normal and uv make them one welded vertex,
    which is always the case for one index (NaN aside).
    """
    positions = _coerce(positions, 3, "positions")
    normals = _coerce(normals, 3, "normals")
    uvs = _coerce(uvs, 2, "uvs")
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] != 3 or (faces.size and faces.dtype.kind not in "iu"):
        raise MeshError(f"faces have shape {faces.shape} and dtype {faces.dtype}, expected (F, 3) integers")
    n_vertices = len(positions)
    if len(normals) != n_vertices or len(uvs) != n_vertices:
        raise MeshError(f"positions, normals and uvs have {n_vertices}, {len(normals)} and {len(uvs)} rows; "
                        "they must match")
    faces = faces.astype(np.int64, copy=False)
    if faces.size and (faces.min() < 0 or faces.max() >= n_vertices):
        raise MeshError(f"faces index vertices {faces.min()}..{faces.max()} but the mesh has {n_vertices}")
    if len(faces) == 0:
        return np.zeros((0, 3, 4), dtype=np.float64)
    p32 = positions.astype(_F32)
    n32 = normals.astype(_F32)
    uv32 = uvs.astype(_F32)
    # Weld the V vertices once (one index is trivially one welded vertex), then map to corners. A
    # vertex holding a NaN welds with nothing, not even another corner using the same index.
    vertex_id, n_ids, vertex_nan = _weld_rows(np.concatenate([p32, n32, uv32], axis=1))
    corner_id = vertex_id[faces].ravel()
    nan_corner = vertex_nan[faces].ravel()
    if nan_corner.any():
        corner_id[nan_corner] = n_ids + np.arange(int(nan_corner.sum()))
        n_ids += int(nan_corner.sum())
    return _mikktspace(p32[faces], n32[faces], uv32[faces], corner_id.reshape(-1, 3), n_ids)


def mikktspace_corners(corner_positions, corner_normals, corner_uvs) -> np.ndarray:
    """MikkTSpace tangents of an unindexed triangle list (CONVENTIONS.md §7).

    ``corner_positions (F, 3, 3)``, ``corner_normals (F, 3, 3)`` (unit), ``corner_uvs (F, 3, 2)`` (OpenGL
    v-up, §1): the reference's own view of a mesh, one row per face corner. Corners are welded when all
    three attributes are exactly equal. Returns ``(F, 3, 4) float64`` as :func:`mikktspace`.
    """
    cp = _coerce_corners(corner_positions, 3, "corner_positions")
    cn = _coerce_corners(corner_normals, 3, "corner_normals")
    cuv = _coerce_corners(corner_uvs, 2, "corner_uvs")
    if not (len(cp) == len(cn) == len(cuv)):
        raise MeshError(f"corner arrays have {len(cp)}, {len(cn)} and {len(cuv)} faces; they must match")
    if len(cp) == 0:
        return np.zeros((0, 3, 4), dtype=np.float64)
    p32, n32, uv32 = cp.astype(_F32), cn.astype(_F32), cuv.astype(_F32)
    keys = np.concatenate([p32.reshape(-1, 3), n32.reshape(-1, 3), uv32.reshape(-1, 2)], axis=1)
    corner_id, n_ids, nan = _weld_rows(keys)
    if nan.any():
        corner_id[nan] = n_ids + np.arange(int(nan.sum()))
        n_ids += int(nan.sum())
    return _mikktspace(p32, n32, uv32, corner_id.reshape(-1, 3), n_ids)


def bitangents(normals, tangents) -> np.ndarray:
    """``B = w * cross(N, T)`` (CONVENTIONS.md §7), the bitangent a consumer rebuilds.

    ``normals (..., 3)`` and ``tangents (..., 4)`` (xyz and w) broadcast together; returns ``(..., 3)
    float64``. Not normalised: with unit N and a unit T orthogonal to it, B is unit too.
    """
    normals = np.asarray(normals, dtype=np.float64)
    tangents = np.asarray(tangents, dtype=np.float64)
    return tangents[..., 3:4] * np.cross(normals, tangents[..., :3])


def fallback_tangents(normals) -> np.ndarray:
    """The tangent bakekit writes where MikkTSpace has none: ``(..., 3)`` unit, orthogonal to N.

    The x axis, or the y axis where ``|N.x| > 0.9`` of the unit normal, minus its component along N,
    normalised. Where the normal is zero or not finite: (1, 0, 0).
    """
    normals = np.asarray(normals, dtype=np.float64)
    length = np.sqrt(np.einsum("...i,...i->...", normals, normals))
    ok = np.isfinite(length) & (length > 0)
    unit = np.where(ok[..., None], normals / np.where(ok, length, 1.0)[..., None], 0.0)
    axis = np.zeros(normals.shape, dtype=np.float64)
    use_y = np.abs(unit[..., 0]) > 0.9
    axis[..., 0] = ~use_y
    axis[..., 1] = use_y
    t = axis - np.einsum("...i,...i->...", axis, unit)[..., None] * unit
    t /= np.sqrt(np.einsum("...i,...i->...", t, t))[..., None]
    return t


# ---------------------------------------------------------------------------------------------------
# Input coercion
# ---------------------------------------------------------------------------------------------------


def _coerce(values, width: int, name: str) -> np.ndarray:
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MeshError(f"{name}: not numeric ({exc})") from None
    if array.ndim != 2 or array.shape[1] != width:
        raise MeshError(f"{name} have shape {array.shape}, expected (N, {width})")
    return array


def _coerce_corners(values, width: int, name: str) -> np.ndarray:
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MeshError(f"{name}: not numeric ({exc})") from None
    if array.ndim != 3 or array.shape[1:] != (3, width):
        raise MeshError(f"{name} have shape {array.shape}, expected (F, 3, {width})")
    return array


# ---------------------------------------------------------------------------------------------------
# Step 1: exact welding
# ---------------------------------------------------------------------------------------------------

_MIX = (np.uint64(0x9E3779B97F4A7C15), np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB))


def _weld_rows(keys32: np.ndarray) -> tuple[np.ndarray, int, np.ndarray]:
    """Ids of equal rows of ``keys32 (N, 8) float32`` compared as C compares floats.

    Returns ``(ids (N,) int64, number of ids, nan (N,) bool)``. Rows equal under float ``==`` (so -0.0
    and 0.0 agree) share an id; ids are not in any particular order. Rows holding a NaN are flagged and
    their ids must be replaced by the caller with ids of their own.
    """
    keys = keys32 + _F32(0.0)  # -0.0 + 0.0 is +0.0: equal floats now have equal bits
    nan = np.isnan(keys).any(axis=1)
    n = len(keys)
    if n == 0:
        return np.zeros(0, dtype=np.int64), 0, nan
    words = np.ascontiguousarray(keys).view(np.uint64)  # (N, 4): two floats per word
    h = words[:, 0] * _MIX[0]
    for j in range(1, words.shape[1]):
        h ^= words[:, j]
        h *= _MIX[1]
        h ^= h >> np.uint64(31)
    h *= _MIX[2]
    order = np.argsort(h)
    ws = words[order]
    key_changes = (ws[1:] != ws[:-1]).any(axis=1)
    hs = h[order]
    if np.any(key_changes & (hs[1:] == hs[:-1])):  # a 64-bit hash collision: sort the full keys
        _, inverse = np.unique(words.view(np.dtype((np.void, words.shape[1] * 8))).ravel(),
                               return_inverse=True)
        inverse = inverse.ravel().astype(np.int64)
        return inverse, int(inverse.max()) + 1, nan
    run = np.empty(n, dtype=np.int64)
    run[0] = 0
    np.cumsum(key_changes, out=run[1:])
    ids = np.empty(n, dtype=np.int64)
    ids[order] = run
    return ids, int(run[-1]) + 1, nan


# ---------------------------------------------------------------------------------------------------
# Steps 2-6
# ---------------------------------------------------------------------------------------------------


def _dot32(a: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
    """``a.x*b.x + a.y*b.y + a.z*b.z`` over the last axis, in the reference's evaluation order.

    With float32 input this is the reference's float arithmetic exactly (no fused or reordered sums).
    """
    if b is None:
        b = a
    return (a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]) + a[..., 2] * b[..., 2]


def _not_zero_vec(v: np.ndarray) -> np.ndarray:
    """The reference's ``VNotZero``: some component's magnitude above FLT_MIN. ``(..., 3) -> (...)``."""
    return (np.abs(v) > FLT_MIN).any(axis=-1)


def _normalise32(v: np.ndarray) -> np.ndarray:
    """``if (VNotZero(v)) v = vscale(1 / Length(v), v)`` on ``(..., 3) float32``; a new array."""
    keep = _not_zero_vec(v)
    inverse = _F32(1.0) / np.sqrt(_dot32(v))
    return np.where(keep[..., None], v * inverse[..., None], v)


def _project32(v: np.ndarray, n: np.ndarray) -> np.ndarray:
    """``vsub(v, vscale(vdot(n, v), n))`` in float32 (n used as given, like the reference)."""
    return v - _dot32(n, v)[..., None] * n


def _mikktspace(p32, n32, uv32, vid, n_ids) -> np.ndarray:
    """The algorithm on corner arrays ``(F, 3, 3|2) float32`` with welded ids ``vid (F, 3) int64``."""
    n_faces = len(p32)
    # Step 2: degenerate triangles (two equal positions, float ==).
    degenerate = ((p32[:, 0] == p32[:, 1]).all(axis=1) | (p32[:, 0] == p32[:, 2]).all(axis=1)
                  | (p32[:, 1] == p32[:, 2]).all(axis=1))
    good = np.flatnonzero(~degenerate)  # the reference keeps their order (DegenPrologue)
    n_good = len(good)

    tangent = np.zeros((n_good * 3, 3), dtype=np.float64)
    sign = np.full(n_good * 3, -1.0)  # the reference's default frame: bOrient = false
    valid = np.zeros(n_good * 3, dtype=bool)
    if n_good:
        _healthy_frames(p32[good], n32[good], uv32[good], vid[good], n_ids, tangent, sign, valid)

    out_t = np.zeros((n_faces, 3, 3), dtype=np.float64)
    out_w = np.full((n_faces, 3), -1.0)
    out_valid = np.zeros((n_faces, 3), dtype=bool)
    out_t[good] = tangent.reshape(-1, 3, 3)
    out_w[good] = sign.reshape(-1, 3)
    out_valid[good] = valid.reshape(-1, 3)

    bad = np.flatnonzero(degenerate)
    if len(bad) and n_good:
        # DegenEpilogue: copy the frame of the first healthy corner (face order) of the same welded vertex.
        good_ids = vid[good].ravel()
        unique_ids, first = np.unique(good_ids, return_index=True)
        bad_ids = vid[bad].ravel()
        at = np.searchsorted(unique_ids, bad_ids)
        at_clipped = np.minimum(at, len(unique_ids) - 1)
        found = unique_ids[at_clipped] == bad_ids
        source = first[at_clipped]
        t_bad = np.zeros((len(bad_ids), 3))
        w_bad = np.full(len(bad_ids), -1.0)
        v_bad = np.zeros(len(bad_ids), dtype=bool)
        t_bad[found] = tangent[source[found]]
        w_bad[found] = sign[source[found]]
        v_bad[found] = valid[source[found]]
        out_t[bad] = t_bad.reshape(-1, 3, 3)
        out_w[bad] = w_bad.reshape(-1, 3)
        out_valid[bad] = v_bad.reshape(-1, 3)

    # Never NaN: corners without a usable frame get the fallback orthogonal to their normal.
    usable = out_valid & np.isfinite(out_t).all(axis=2)
    if not usable.all():
        missing = ~usable
        out_t[missing] = fallback_tangents(n32[missing].astype(np.float64))
    # The float32 unit vectors, renormalised in float64 (a change below 1e-7) so |T| = 1 to 1e-15.
    out_t /= np.sqrt(np.einsum("fki,fki->fk", out_t, out_t))[..., None]
    result = np.empty((n_faces, 3, 4), dtype=np.float64)
    result[..., :3] = out_t
    result[..., 3] = out_w
    return result


def _healthy_frames(p32, n32, uv32, vid, n_ids, tangent, sign, valid) -> None:
    """Steps 3-6 on the G healthy triangles; fills ``tangent (3G, 3)``, ``sign (3G,)``, ``valid (3G,)``.

    Local corner ``3 g + k`` is corner k of healthy triangle g.
    """
    n_tri = len(p32)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore", under="ignore"):
        # Step 3, the discrete part in float32 exactly as InitTriInfo evaluates it.
        t21 = uv32[:, 1] - uv32[:, 0]
        t31 = uv32[:, 2] - uv32[:, 0]
        area = t21[:, 0] * t31[:, 1] - t21[:, 1] * t31[:, 0]
        d1 = p32[:, 1] - p32[:, 0]
        d2 = p32[:, 2] - p32[:, 0]
        os32 = t31[:, 1:2] * d1 - t21[:, 1:2] * d2
        ot32 = (-t31[:, 0:1]) * d1 + t21[:, 0:1] * d2
        abs_area = np.abs(area)
        mag_s = np.sqrt(_dot32(os32)) / abs_area
        mag_t = np.sqrt(_dot32(ot32)) / abs_area
        preserving = area > 0
        healthy = (abs_area > FLT_MIN) & (mag_s > FLT_MIN) & (mag_t > FLT_MIN)  # not GROUP_WITH_ANY

        # vOs and vOt normalised and times the orientation sign: vscale(fS / fLenOs, vOs).
        face_sign = np.where(preserving, _F32(1.0), _F32(-1.0))
        v_os = np.where((np.sqrt(_dot32(os32)) > FLT_MIN)[:, None],
                        (face_sign / np.sqrt(_dot32(os32)))[:, None] * os32, _F32(0.0))
        v_ot = np.where((np.sqrt(_dot32(ot32)) > FLT_MIN)[:, None],
                        (face_sign / np.sqrt(_dot32(ot32)))[:, None] * ot32, _F32(0.0))
    del os32, ot32, d1, d2, t21, t31

    # Step 4: neighbours through welded edges used in opposite directions.
    edge_start = vid.ravel()
    edge_end = vid[:, [1, 2, 0]].ravel()
    key = np.minimum(edge_start, edge_end) * np.int64(n_ids) + np.maximum(edge_start, edge_end)
    forward = edge_start < edge_end
    order = np.argsort(key, kind="stable")  # stable: face order within an edge, as the reference sorts
    key_sorted = key[order]
    fwd_sorted = forward[order]
    run_start = np.empty(len(order), dtype=bool)
    run_start[0] = True
    np.not_equal(key_sorted[1:], key_sorted[:-1], out=run_start[1:])
    run_id = np.cumsum(run_start) - 1
    starts = np.flatnonzero(run_start)
    count_fwd = np.cumsum(fwd_sorted)
    count_bwd = np.arange(1, len(order) + 1) - count_fwd
    fwd_before = (count_fwd - fwd_sorted)[starts]
    bwd_before = (count_bwd - ~fwd_sorted)[starts]
    run_length = np.diff(np.append(starts, len(order)))
    n_bwd_in_run = run_length - np.add.reduceat(fwd_sorted.astype(np.int64), starts)
    fwd_pos = np.flatnonzero(fwd_sorted)
    bwd_pos = np.flatnonzero(~fwd_sorted)
    rank = count_fwd[fwd_pos] - 1 - fwd_before[run_id[fwd_pos]]
    paired = rank < n_bwd_in_run[run_id[fwd_pos]]
    a_entry = order[fwd_pos[paired]]
    b_entry = order[bwd_pos[bwd_before[run_id[fwd_pos[paired]]] + rank[paired]]]
    del key, key_sorted, fwd_sorted, run_start, run_id, count_fwd, count_bwd, order
    # An edge k of triangle g runs from corner k to corner k+1; its partner runs the other way.
    a_tri, a_k = np.divmod(a_entry, 3)
    b_tri, b_k = np.divmod(b_entry, 3)
    link_a = np.concatenate([a_entry, 3 * a_tri + (a_k + 1) % 3])
    link_b = np.concatenate([3 * b_tri + (b_k + 1) % 3, b_entry])
    tri_a = np.concatenate([a_tri, a_tri])
    tri_b = np.concatenate([b_tri, b_tri])

    # Step 5: groups.
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n_corners = 3 * n_tri
    healthy_c = np.repeat(healthy, 3)
    preserving_c = np.repeat(preserving, 3)
    base = healthy[tri_a] & healthy[tri_b] & (preserving[tri_a] == preserving[tri_b])
    graph = coo_matrix((np.ones(int(base.sum()), dtype=np.int8), (link_a[base], link_b[base])),
                       shape=(n_corners, n_corners)).tocsr()
    n_comp, comp = connected_components(graph, directed=False)
    comp = comp.astype(np.int64)
    comp_preserving = np.zeros(n_comp, dtype=bool)
    comp_preserving[comp] = preserving_c
    group_of_comp = np.arange(n_comp, dtype=np.int64)
    if not healthy.all():
        group_of_comp[comp[~healthy_c]] = -1  # GROUP_WITH_ANY corners: no group until one reaches them
        touches_any = ~(healthy[tri_a] & healthy[tri_b])
        if touches_any.any():
            _resolve_group_with_any(comp[link_a[touches_any]], comp[link_b[touches_any]], comp,
                                    healthy_c, comp_preserving, group_of_comp)
    group = group_of_comp[comp]

    # Step 6: EvalTspace per group, in the reference's float32 arithmetic and summation order.
    corner = np.flatnonzero(healthy_c)  # healthy corners contribute; increasing = face order
    tri_of = corner // 3
    k = corner % 3
    n = n32.reshape(-1, 3)[corner]
    p_flat = p32.reshape(-1, 3)
    p_here = p_flat[corner]
    with np.errstate(invalid="ignore", over="ignore", under="ignore", divide="ignore"):
        s_proj = _normalise32(_project32(v_os[tri_of], n))
        edge_prev = _normalise32(_project32(p_flat[3 * tri_of + (k + 2) % 3] - p_here, n))
        edge_next = _normalise32(_project32(p_flat[3 * tri_of + (k + 1) % 3] - p_here, n))
        cos_angle = np.clip(_dot32(edge_prev, edge_next), _F32(-1.0), _F32(1.0))
        angle = np.arccos(cos_angle.astype(np.float64)).astype(_F32)  # (float) acos(fCos)
        contribution = angle[:, None] * s_proj
        del edge_prev, edge_next, cos_angle, angle, p_here
        g = group[corner]
        summed, order, first, size = _sequential_group_sums(g, contribution, n_comp)
        summed_ok = _not_zero_vec(summed)
        summed = _normalise32(summed)

    has_group = group >= 0
    tangent[has_group] = summed[group[has_group]]
    sign[has_group] = np.where(comp_preserving[group[has_group]], 1.0, -1.0)
    valid[has_group] = summed_ok[group[has_group]]

    # GenerateTSpaces' subgroups: a corner of group g sums only the members whose projected vOs and
    # vOt both have fCos > fThresCos (-1 at 180 degrees) with its own. Two unit vectors with fCos <= -1
    # cancel, so |sum of the members' unit vectors| <= size - 2 + 1e-3: only those groups are checked.
    with np.errstate(invalid="ignore", over="ignore", under="ignore", divide="ignore"):
        t_proj = _normalise32(_project32(v_ot[tri_of], n))
    candidates = np.zeros(n_comp, dtype=bool)
    for unit_vectors in (s_proj, t_proj):
        sums = np.stack([np.bincount(g, weights=unit_vectors[:, i], minlength=n_comp) for i in range(3)], 1)
        reach = np.sqrt(np.einsum("ij,ij->i", sums, sums))
        candidates |= (size >= 2) & ~(reach > size - 2 + 1e-3)
    if candidates.any():
        _split_subgroups(np.flatnonzero(candidates), order, first, size, corner, contribution, s_proj,
                         t_proj, tangent, valid)


def _sequential_group_sums(g, values, n_groups):
    """Per-group sums of ``values (M, 3) float32`` added one by one in row order, as the reference's
    ``res.vOs = vadd(res.vOs, ...)`` loop over the members sorted by triangle does.

    ``g (M,)`` group of each row (rows of one group in increasing triangle order). Returns
    ``(sums (n_groups, 3) float32, first (n_groups,) position of the group's first row in the stable
    group-sorted order, size (n_groups,))`` and that order, ``np.argsort(g, kind="stable")``.
    """
    order = np.argsort(g, kind="stable")
    size = np.bincount(g, minlength=n_groups)
    first = np.concatenate([[0], np.cumsum(size)[:-1]])
    rows = values[order]
    sums = np.zeros((n_groups, 3), dtype=_F32)
    by_size = np.argsort(-size, kind="stable")
    sizes_desc = size[by_size]
    longest = int(sizes_desc[0]) if n_groups else 0
    vectorised = min(longest, 64)
    for r in range(vectorised):
        active = by_size[:np.searchsorted(-sizes_desc, -r, side="left")]  # groups with size > r
        sums[active] += rows[first[active] + r]
    for group in by_size[:np.searchsorted(-sizes_desc, -vectorised, side="left")]:  # very long groups
        rest = rows[first[group] + vectorised:first[group] + size[group]]
        sums[group] = np.cumsum(np.concatenate([sums[group][None], rest]), axis=0, dtype=_F32)[-1]
    return sums, order, first, size


def _split_subgroups(groups, order, first, size, corner, contribution, s_proj, t_proj, tangent,
                     valid) -> None:
    """The exact subgroup rule for the few candidate groups; updates the per-corner results in place.

    Rows are healthy corners (``corner`` maps them to local corners); ``order``, ``first``, ``size``
    list each group's rows in triangle order. A member set is summed once, as the reference does.
    """
    threshold = _F32(-1.0)  # (float) cos(180 deg * pi / 180)
    for grp in groups.tolist():
        rows = order[first[grp]:first[grp] + size[grp]]  # healthy members in triangle order
        s, t = s_proj[rows], t_proj[rows]
        cos_s = _dot32(s[:, None, :], s[None, :, :])
        cos_t = _dot32(t[:, None, :], t[None, :, :])
        keep = (cos_s > threshold) & (cos_t > threshold)
        np.fill_diagonal(keep, True)
        if keep.all():
            continue
        members_value = {}
        for i, row in enumerate(rows.tolist()):
            members = keep[i]
            key = members.tobytes()
            if key not in members_value:
                total = np.cumsum(np.concatenate([np.zeros((1, 3), _F32), contribution[rows[members]]]),
                                  axis=0, dtype=_F32)[-1]
                ok = _not_zero_vec(total)
                members_value[key] = (_normalise32(total[None])[0], ok)
            value, ok = members_value[key]
            tangent[corner[row]] = value
            valid[corner[row]] = ok
def _resolve_group_with_any(node_a, node_b, comp, healthy_c, comp_preserving, group_of_comp) -> None:
    """Build4RuleGroups' order dependency, exactly: which group absorbs each GROUP_WITH_ANY corner.

    ``node_a``, ``node_b``: components linked through an edge around one vertex, at least one of them a
    GROUP_WITH_ANY corner (a singleton component). Components of healthy corners are processed in the
    order the reference creates their groups (their first corner in face order); each floods through
    GROUP_WITH_ANY corners it may take: an untouched triangle takes the flooding group's orientation,
    a touched one only admits groups of its orientation; a healthy component of the same orientation
    reached this way merges into the group. Updates ``group_of_comp`` in place (component -> group).
    This loop runs over the few components next to GROUP_WITH_ANY triangles only.
    """
    n_comp = len(group_of_comp)
    first_corner = np.full(n_comp, np.iinfo(np.int64).max)
    involved = np.zeros(n_comp, dtype=bool)
    involved[node_a] = True
    involved[node_b] = True
    in_nodes = involved[comp]
    np.minimum.at(first_corner, comp[in_nodes], np.flatnonzero(in_nodes))
    comp_is_any = np.zeros(n_comp, dtype=bool)
    comp_is_any[comp[~healthy_c]] = True
    comp_triangle = np.full(n_comp, -1, dtype=np.int64)
    comp_triangle[comp[in_nodes]] = np.flatnonzero(in_nodes) // 3  # any components are single corners

    both_a = np.concatenate([node_a, node_b])
    both_b = np.concatenate([node_b, node_a])
    order = np.argsort(both_a, kind="stable")
    both_a, both_b = both_a[order], both_b[order]
    nodes, first = np.unique(both_a, return_index=True)
    bounds = np.append(first, len(both_a))
    neighbours = {int(node): both_b[bounds[i]:bounds[i + 1]].tolist() for i, node in enumerate(nodes)}

    seeds = nodes[~comp_is_any[nodes]]
    seeds = seeds[np.argsort(first_corner[seeds], kind="stable")]
    assigned: dict[int, int] = {}
    triangle_orientation: dict[int, bool] = {}
    triangle_corners_taken: dict[int, int] = {}
    preserving = comp_preserving.tolist()
    is_any = comp_is_any.tolist()
    triangle = comp_triangle.tolist()
    for seed in seeds.tolist():
        if seed in assigned:
            continue
        orientation = preserving[seed]
        assigned[seed] = seed
        stack = [seed]
        while stack:
            x = stack.pop()
            for y in neighbours.get(x, ()):
                if y in assigned:
                    continue
                if is_any[y]:
                    t = triangle[y]
                    if triangle_corners_taken.get(t, 0) == 0:
                        triangle_orientation[t] = orientation
                    if triangle_orientation[t] != orientation:
                        continue
                    triangle_corners_taken[t] = triangle_corners_taken.get(t, 0) + 1
                    comp_preserving[y] = orientation
                elif preserving[y] != orientation:
                    continue
                assigned[y] = seed
                stack.append(y)
    if assigned:
        keys = np.fromiter(assigned.keys(), dtype=np.int64, count=len(assigned))
        values = np.fromiter(assigned.values(), dtype=np.int64, count=len(assigned))
        group_of_comp[keys] = values
