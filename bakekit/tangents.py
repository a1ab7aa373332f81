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
   angle (between the two edges at the corner, both projected onto that plane) and summed, in face
   order; the sum is normalised. **Subgroups**: a corner sums only those members whose projected vOs
   and vOt both have ``fCos > fThresCos`` (``-1`` at 180 degrees) with its own, so faces of one group
   with exactly antiparallel projected tangents (a uv map winding twice round a vertex, a surface folded
   back onto itself) keep apart. The output is T and ``w = +1`` for an orientation-preserving group,
   ``-1`` for a mirrored one (``m_setTSpaceBasic``).

Conventions and policies:

* UVs are OpenGL/OBJ v-up (CONVENTIONS.md §1). glTF's v-down uvs flip every w (and mirror T's
  relation to B): convert them with ``bakekit.conventions.gltf_uv_to_gl`` first.
* Normals are used exactly as given, like the reference (which assumes unit normals and never
  normalises them). Pass unit normals, or the projection is not onto the tangent plane.
* Arithmetic is the reference's: inputs are rounded to float32 on entry (as its float callbacks receive
  them) and every step is evaluated in float32 in the reference's order of operations, sums included,
  with ``acos`` in double as in C. This deliberately departs from bakekit's float64 rule for geometry:
  the aim is to reproduce the reference's decisions (welds, degeneracy, orientation, zero tests,
  subgroup splits) and values, not to improve on them. The final unit vectors are renormalised in
  float64 (a change below 1e-7), so ``|T| = 1`` to 1e-15.
* Never NaN. Where the reference has no frame for a corner (a ``GROUP_WITH_ANY`` triangle no group
  reached, a degenerate triangle whose welded vertex has no healthy corner) it writes the default frame
  T = (1, 0, 0), w = -1 regardless of the normal; where a group's sum is zero it writes a zero tangent,
  and with non-finite inputs NaN. bakekit instead writes the **fallback tangent**: the x axis (the
  y axis when ``|N.x| > 0.9``) made orthogonal to the unit normal by Gram-Schmidt, or (1, 0, 0) when the
  normal itself is zero or not finite; w stays the reference's (-1 for the default frame, the group's
  sign for a zero sum). These corners lie on triangles with no uv area or no area at all, so no texel
  depends on them.
* Known differences from the reference: the fallback above; the float64 renormalisation (below 1e-7);
  numpy's double ``arccos`` against the C library's ``acos`` (rarely one float32 ulp); a reference built
  with fused multiply-adds or x87 arithmetic differs from its own SSE build in the last bits, and so
  from this. Quads are not accepted (triangulate first: the reference splits a quad along its shorter
  uv diagonal and averages the two halves' frames back into the quad's corners).
"""
from __future__ import annotations

import numpy as np

from .errors import MeshError
from .parallel import map_blocks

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
    tangent xyz and the sign w in {+1, -1} (``B = w * cross(N, T)``, :func:`bitangents`). The result is
    per corner because corners of one vertex can differ: a vertex on a mirror line belongs to one group
    per orientation, and a fan split into unconnected pieces, or by the subgroup rule, has one frame
    per piece. A renderer draws them by splitting vertices where corner frames differ. Vertices are
    welded by value (position, normal, uv exactly equal), so the index buffer's own sharing is irrelevant.
    Float inputs are rounded to float32 first, as the reference receives them.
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
    with np.errstate(over="ignore", invalid="ignore"):  # beyond float32 range: inf, as a float callback gets
        p32 = positions.astype(_F32)
        n32 = normals.astype(_F32)
        uv32 = uvs.astype(_F32)
    # Weld the V vertices once (one index is trivially one welded vertex), then map to corners. A
    # vertex holding a NaN welds with nothing, not even another corner using the same index.
    vertex_id, n_ids, vertex_nan = _weld_rows(np.concatenate([p32, n32, uv32], axis=1))
    faces_t = np.ascontiguousarray(faces.T)  # (corner, face)
    corner_id = vertex_id[faces_t]
    if vertex_nan.any():
        nan_corner = vertex_nan[faces_t]
        corner_id[nan_corner] = n_ids + np.arange(int(nan_corner.sum()))
        n_ids += int(nan_corner.sum())
    return _mikktspace(np.ascontiguousarray(p32.T), np.ascontiguousarray(n32.T), np.ascontiguousarray(uv32.T),
                       faces_t, corner_id, n_ids)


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
    with np.errstate(over="ignore", invalid="ignore"):
        p32, n32, uv32 = cp.astype(_F32), cn.astype(_F32), cuv.astype(_F32)
    keys = np.concatenate([p32.reshape(-1, 3), n32.reshape(-1, 3), uv32.reshape(-1, 2)], axis=1)
    corner_id, n_ids, nan = _weld_rows(keys)
    if nan.any():
        corner_id[nan] = n_ids + np.arange(int(nan.sum()))
        n_ids += int(nan.sum())
    # As the reference does, every corner of a welded vertex then reads one representative corner's
    # values (they are equal; at most the sign of a zero differs): an indexed mesh of welded vertices.
    # Vertices are numbered in order of first use, so the kernels' gathers stay local.
    used = np.zeros(n_ids, dtype=bool)
    used[corner_id] = True
    representative = np.zeros(n_ids, dtype=np.int64)
    representative[corner_id[::-1]] = np.arange(len(corner_id) - 1, -1, -1)  # some corner of each
    representative = np.sort(representative[used])
    n_ids = len(representative)
    renumber = np.empty(len(used), dtype=np.int64)
    renumber[corner_id[representative]] = np.arange(n_ids)
    faces_t = np.ascontiguousarray(renumber[corner_id].reshape(-1, 3).T)
    vertices = np.take(keys, representative, axis=0).T  # (8, V): position, normal, uv
    return _mikktspace(np.ascontiguousarray(vertices[0:3]), np.ascontiguousarray(vertices[3:6]),
                       np.ascontiguousarray(vertices[6:8]), faces_t, faces_t, n_ids)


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
    ids, n_ids = _ids_of_equal_words(words, h)
    return ids, n_ids, nan


def _ids_of_equal_words(words: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, int]:
    """Ids of equal rows of ``words (N, W) uint64`` given a hash ``h (N,) uint64`` of each row.

    Rows are sorted by the hash's high bits (packed with the row index, for one plain sort) and split
    where the row changes. A run of equal hash bits holding different rows (a collision) is resolved by
    sorting those rows in full. Returns ``(ids (N,) int64, bound)``: ids are below ``bound`` but not
    necessarily all used.
    """
    n = len(words)
    index_bits = max(int(n - 1).bit_length(), 1)
    packed = (h >> np.uint64(index_bits)) << np.uint64(index_bits)
    packed |= np.arange(n, dtype=np.uint64)
    packed.sort()
    order = (packed & np.uint64((1 << index_bits) - 1)).astype(np.int64)
    hash_changes = (packed[1:] >> np.uint64(index_bits)) != (packed[:-1] >> np.uint64(index_bits))
    del packed
    ws = np.take(words, order, axis=0)
    row_changes = ws[1:, 0] != ws[:-1, 0]
    for j in range(1, ws.shape[1]):
        row_changes |= ws[1:, j] != ws[:-1, j]
    run = np.empty(n, dtype=np.int64)
    run[0] = 0
    np.cumsum(row_changes | hash_changes, out=run[1:])
    bound = int(run[-1]) + 1
    collided = row_changes & ~hash_changes  # a different row inside one hash run
    if collided.any():
        hash_run = np.concatenate([[0], np.cumsum(hash_changes)])
        bad = np.zeros(int(hash_run[-1]) + 1, dtype=bool)
        bad[hash_run[1:][collided]] = True
        rows = np.flatnonzero(bad[hash_run])
        _, inverse = np.unique(ws[rows], axis=0, return_inverse=True)
        run[rows] = bound + inverse.ravel()
        bound += int(inverse.max()) + 1
    ids = np.empty(n, dtype=np.int64)
    ids[order] = run
    return ids, bound


# ---------------------------------------------------------------------------------------------------
# Float32 arithmetic in the reference's order, on component-major arrays: v[0], v[1], v[2] are x, y, z.
# ---------------------------------------------------------------------------------------------------


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``vdot``: ``a.x*b.x + a.y*b.y + a.z*b.z`` evaluated left to right, for ``(3, ...)`` arrays.

    On float32 this is the reference's float arithmetic exactly (numpy neither fuses nor reorders).
    """
    return (a[0] * b[0] + a[1] * b[1]) + a[2] * b[2]


def _not_zero3(v: np.ndarray) -> np.ndarray:
    """``VNotZero``: some component's magnitude above FLT_MIN. ``(3, ...) -> (...)``."""
    return (np.abs(v[0]) > FLT_MIN) | (np.abs(v[1]) > FLT_MIN) | (np.abs(v[2]) > FLT_MIN)


def _normalise3(v: np.ndarray) -> np.ndarray:
    """``if (VNotZero(v)) v = vscale(1 / Length(v), v)`` on ``(3, n) float32``; a new array.

    Only where ``Length(v)`` is 0 can VNotZero be false, so only those few columns are tested.
    """
    length_sq = _dot3(v, v)
    out = v * (_F32(1.0) / np.sqrt(length_sq))
    zero = np.flatnonzero(length_sq == 0)
    if zero.size:
        keep = zero[~_not_zero3(v[:, zero])]
        out[:, keep] = v[:, keep]
    return out


def _project3(v: np.ndarray, n: np.ndarray) -> np.ndarray:
    """``vsub(v, vscale(vdot(n, v), n))`` on ``(3, ...) float32`` (n used as given, like the reference)."""
    return v - _dot3(n, v) * n


# ---------------------------------------------------------------------------------------------------
# Steps 2-6
# ---------------------------------------------------------------------------------------------------


def _mikktspace(pT, nT, uT, faces_t, vid, n_ids) -> np.ndarray:
    """The algorithm on component-major vertex arrays ``pT (3, V)``, ``nT (3, V)``, ``uT (2, V)``
    float32 and ``faces_t (3, F)`` vertex indices (corner, face); ``vid (3, F) int64`` welded ids.

    Returns ``(F, 3, 4) float64``.
    """
    n_faces = faces_t.shape[1]
    # Step 2 (MARK_DEGENERATE, DegenPrologue) is evaluated in the triangle kernel: degenerate triangles
    # stay in place but take no part (no neighbours, no contribution, no group).
    slot, slot_tangent, slot_ok, slot_orient, degenerate = _healthy_frames(pT, nT, uT, faces_t, vid, n_ids)
    if degenerate.any():
        bad = np.flatnonzero(degenerate)
        slot[:, bad] = -1  # the reference's default frame (1, 0, 0), bOrient = false
        if not degenerate.all():
            # DegenEpilogue: copy from the first healthy corner (face order) of the same welded vertex.
            bad_ids = vid[:, bad]  # (corner, face)
            wanted = np.zeros(n_ids, dtype=bool)
            wanted[bad_ids] = True
            # Corners of non-degenerate faces at those vertices, in face order (face, then corner).
            c_face, c_corner = np.nonzero((wanted[vid] & ~degenerate).T)
            c_ids = vid[c_corner, c_face]
            unique_ids, first = np.unique(c_ids, return_index=True)
            if len(unique_ids):
                at = np.minimum(np.searchsorted(unique_ids, bad_ids), len(unique_ids) - 1)
                found = unique_ids[at] == bad_ids
                d_corner, d_face = np.nonzero(found)
                slot[d_corner, bad[d_face]] = slot[c_corner[first[at[found]]], c_face[first[at[found]]]]

    # One row per slot (group or subgroup): the float32 unit tangent renormalised in float64 (a change
    # below 1e-7, so |T| = 1 to 1e-15) and w; an extra last row for corners of no group (w = -1).
    n_slots = slot_tangent.shape[1]
    table = np.empty((n_slots + 1, 4), dtype=np.float64)
    t64 = slot_tangent.T.astype(np.float64)
    length = np.sqrt(np.einsum("si,si->s", t64, t64))
    usable = np.append(slot_ok & np.isfinite(length) & (length > 0), False)
    table[:n_slots, :3] = t64 / np.where(usable[:-1], length, 1.0)[:, None]
    table[:n_slots, 3] = np.where(slot_orient, 1.0, -1.0)
    table[n_slots] = (1.0, 0.0, 0.0, -1.0)
    corner_slot = np.where(slot < 0, n_slots, slot).T.ravel()  # (face, corner) order
    result = np.take(table, corner_slot, axis=0).reshape(n_faces, 3, 4)
    # Never NaN: corners without a usable frame get the fallback orthogonal to their normal.
    missing = ~usable[corner_slot]
    if missing.any():
        face, corner = np.divmod(np.flatnonzero(missing), 3)
        result[face, corner, :3] = fallback_tangents(nT[:, faces_t[corner, face]].T.astype(np.float64))
    return result


_CHUNK = 1 << 15  # triangles per block of the element-wise kernels (their temporaries stay in cache)


def _run_blocks(n: int, kernel) -> None:
    """Call ``kernel(start, stop)`` over blocks of ``range(n)`` on the one pool (numpy releases the GIL in
    the element-wise work, so every core is used)."""
    map_blocks(kernel, n, _CHUNK)


def _triangle_kernel(pT, uT, faces_t, v_os, v_ot, healthy, preserving, degenerate):
    """MARK_DEGENERATE and InitTriInfo for triangles ``[a, b)``, float32 as the reference evaluates it."""

    def kernel(a, b):
        f = faces_t[:, a:b]
        p0, p1, p2 = (np.take(pT, f[k], axis=1) for k in range(3))
        u0, u1, u2 = (np.take(uT, f[k], axis=1) for k in range(3))
        degenerate[a:b] = (p0 == p1).all(axis=0) | (p0 == p2).all(axis=0) | (p1 == p2).all(axis=0)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore", under="ignore"):
            t21 = u1 - u0
            t31 = u2 - u0
            area = t21[0] * t31[1] - t21[1] * t31[0]
            d1 = p1 - p0
            d2 = p2 - p0
            o_s = t31[1] * d1 - t21[1] * d2  # eq. 18
            o_t = (-t31[0]) * d1 + t21[0] * d2  # eq. 19
            len_s = np.sqrt(_dot3(o_s, o_s))
            len_t = np.sqrt(_dot3(o_t, o_t))
            abs_area = np.abs(area)
            preserving[a:b] = area > 0
            healthy[a:b] = ((abs_area > FLT_MIN) & (len_s / abs_area > FLT_MIN) & (len_t / abs_area > FLT_MIN)
                            & ~degenerate[a:b])
            face_sign = np.where(area > 0, _F32(1.0), _F32(-1.0))
            # if (NotZero(fLenOs)) vOs = vscale(fS / fLenOs, vOs), else zero: unit, pointing along +u
            # (meaningless where not healthy).
            np.multiply(o_s, np.where(len_s > FLT_MIN, face_sign / len_s, _F32(0.0)), out=v_os[:, a:b])
            np.multiply(o_t, np.where(len_t > FLT_MIN, face_sign / len_t, _F32(0.0)), out=v_ot[:, a:b])

    return kernel


def _corner_kernel(pT, nT, faces_t, v_os, v_ot, out):
    """Per corner of triangles ``[a, b)``: the projected, normalised face vOs and vOt and the corner
    angle, float32 in the reference's order (GenerateTSpaces / EvalTspace)."""

    def kernel(a, b):
        f = faces_t[:, a:b]
        p = tuple(np.take(pT, f[k], axis=1) for k in range(3))
        with np.errstate(over="ignore", divide="ignore", invalid="ignore", under="ignore"):
            for k in range(3):
                n = np.take(nT, f[k], axis=1)
                here = p[k]
                e_prev = _normalise3(_project3(p[(k + 2) % 3] - here, n))  # v1 = p0 - p1
                e_next = _normalise3(_project3(p[(k + 1) % 3] - here, n))  # v2 = p2 - p1
                cos_angle = np.clip(_dot3(e_prev, e_next), _F32(-1.0), _F32(1.0))
                angle = np.arccos(cos_angle.astype(np.float64)).astype(_F32)  # (float) acos(fCos)
                s = _normalise3(_project3(v_os[:, a:b], n))
                np.multiply(angle, s, out=out[0:3, k, a:b])  # the contribution to EvalTspace's sum
                out[3:6, k, a:b] = s
                out[6:9, k, a:b] = _normalise3(_project3(v_ot[:, a:b], n))

    return kernel


def _healthy_frames(pT, nT, uT, faces_t, vid, n_ids):
    """Steps 2-6 on the G triangles (see :func:`_mikktspace`).

    Returns ``slot (3, G) int64`` (corner, triangle): which frame each corner takes, -1 for none (the
    default frame); the frames, ``slot_tangent (3, S) float32`` unit tangents, ``slot_ok (S,) bool``
    (False: the sum was zero) and ``slot_orient (S,) bool`` (ORIENT_PRESERVING: w = +1); and
    ``degenerate (G,) bool`` (those corners are left for DegenEpilogue). A slot is a group, or a
    subgroup where GenerateTSpaces splits one. Corner ``(k, g)`` has the flat id ``k * G + g``; the
    reference's face order of corners is ``3 g + k``.
    """
    n_tri = faces_t.shape[1]
    n_corners = 3 * n_tri
    # Step 3 (InitTriInfo).
    v_os = np.empty((3, n_tri), dtype=_F32)
    v_ot = np.empty((3, n_tri), dtype=_F32)
    healthy = np.empty(n_tri, dtype=bool)  # not GROUP_WITH_ANY, not degenerate
    preserving = np.empty(n_tri, dtype=bool)  # ORIENT_PRESERVING
    degenerate = np.empty(n_tri, dtype=bool)  # MARK_DEGENERATE
    _run_blocks(n_tri, _triangle_kernel(pT, uT, faces_t, v_os, v_ot, healthy, preserving, degenerate))
    if not healthy.any():  # no group can form: every corner keeps the default frame
        return (np.full((3, n_tri), -1, dtype=np.int64), np.zeros((3, 0), dtype=_F32), np.zeros(0, dtype=bool),
                np.zeros(0, dtype=bool), degenerate)
    any_degenerate = bool(degenerate.any())
    all_healthy = bool(healthy.all())

    # Step 4 (BuildNeighborsFast): edge k of triangle g runs from corner k to corner k+1. Uses of one
    # welded edge sorted by (edge, direction); the k-th use in each direction, in face order, pair up.
    # One int64 per use: (edge key, direction, corner id k G + g) packed so that a plain sort orders them.
    end = vid[[1, 2, 0]]
    forward = vid < end
    corner_bits = max(int(n_corners - 1).bit_length(), 1)
    key_limit = np.int64(n_ids) * np.int64(n_ids) + (n_corners if any_degenerate else 0)
    packed = np.minimum(vid, end)
    packed *= np.int64(n_ids)
    packed += np.maximum(vid, end, out=end)
    del end
    corner_id = np.arange(n_corners, dtype=np.int64).reshape(3, n_tri)
    if any_degenerate:  # edges of degenerate triangles: keys of their own, never shared
        packed[:, degenerate] = np.int64(n_ids) * np.int64(n_ids) + corner_id[:, degenerate]
    if int(key_limit).bit_length() + corner_bits + 1 <= 63:
        packed <<= np.int64(corner_bits + 1)
        packed |= forward.astype(np.int64) << np.int64(corner_bits)
        packed |= corner_id
        del forward
        packed = packed.ravel()
        packed.sort()
        key_sorted = packed >> np.int64(corner_bits + 1)
        fwd_sorted = ((packed >> np.int64(corner_bits)) & 1).astype(bool)
        packed &= np.int64((1 << corner_bits) - 1)
        use_sorted = packed
    else:  # too many vertices to pack: sort by (edge, direction, corner) with a lexsort
        order = np.lexsort((corner_id.ravel(), forward.ravel(), packed.ravel()))
        key_sorted, fwd_sorted, use_sorted = packed.ravel()[order], forward.ravel()[order], order
        del order, forward
    del packed, corner_id
    same_as_next = key_sorted[1:] == key_sorted[:-1]
    # Runs of at most two uses (manifold edges and borders): a backward use followed by a forward one.
    pair_first = np.flatnonzero(same_as_next & ~fwd_sorted[:-1] & fwd_sorted[1:])
    a_here = use_sorted[pair_first]  # corner at the start of edge k of triangle a
    b_here = use_sorted[pair_first + 1]
    run_start = np.flatnonzero(np.concatenate([[True], ~same_as_next]))
    run_length = np.diff(np.append(run_start, len(key_sorted)))
    if (run_length > 2).any():  # non-manifold edges: k-th backward with k-th forward use, face order
        in_long = np.repeat(run_length > 2, run_length)
        keep = ~in_long[pair_first]
        a_here, b_here = a_here[keep], b_here[keep]
        extra_a, extra_b = [a_here], [b_here]
        for s, n in zip(run_start[run_length > 2].tolist(), run_length[run_length > 2].tolist()):
            uses = use_sorted[s:s + n]
            fwd = fwd_sorted[s:s + n]
            face_order = (uses % n_tri) * 3 + uses // n_tri
            bwd_uses = uses[~fwd][np.argsort(face_order[~fwd])]
            fwd_uses = uses[fwd][np.argsort(face_order[fwd])]
            m = min(len(bwd_uses), len(fwd_uses))
            extra_a.append(bwd_uses[:m])
            extra_b.append(fwd_uses[:m])
        a_here = np.concatenate(extra_a)
        b_here = np.concatenate(extra_b)
    del key_sorted, same_as_next, run_start, run_length, fwd_sorted, use_sorted, pair_first
    # The corners at the other end of each edge: corner k+1 of the same triangle.
    a_next = np.where(a_here >= 2 * n_tri, a_here - 2 * n_tri, a_here + n_tri)
    b_next = np.where(b_here >= 2 * n_tri, b_here - 2 * n_tri, b_here + n_tri)

    # Step 5 (Build4RuleGroups): connected components of corners linked around their vertex (corner k of
    # a is corner k+1 of b on the shared edge, and the other way round), between healthy triangles of
    # the same orientation.
    healthy_c = np.broadcast_to(healthy, (3, n_tri)).ravel()
    preserving_c = np.broadcast_to(preserving, (3, n_tri)).ravel()
    same_orientation = preserving_c[a_here] == preserving_c[b_here]
    if all_healthy:
        base = same_orientation
    else:
        both_healthy = healthy_c[a_here] & healthy_c[b_here]
        base = same_orientation & both_healthy
    if base.all():
        ka_here, ka_next, kb_here, kb_next = a_here, a_next, b_here, b_next
    else:
        ka_here, ka_next, kb_here, kb_next = a_here[base], a_next[base], b_here[base], b_next[base]
    # Around a vertex, "the corner across the edge leaving this corner" steps from face to face in one
    # rotational sense; every corner has at most one such successor and one predecessor, so the linked
    # corners form disjoint paths and cycles, no longer than the corners of one welded vertex. Their
    # components come from pointer doubling: a path is named by its last corner, a cycle by its least.
    successor = np.arange(n_corners, dtype=np.int64)  # itself: no successor
    successor[ka_here] = kb_next
    successor[kb_here] = ka_next
    del ka_here, ka_next, kb_here, kb_next, same_orientation, base
    longest = int(np.bincount(vid.ravel()).max())
    jump = successor.copy()
    least = np.minimum(successor, np.arange(n_corners, dtype=np.int64))
    for _ in range(max(int(np.ceil(np.log2(max(longest - 1, 1)))), 0)):
        np.minimum(least, least[jump], out=least)
        jump = jump[jump]
    comp = np.where(successor[jump] == jump, jump, least)  # a component label: one of its corner ids
    del jump, least, successor
    n_comp = n_corners
    comp_preserving = np.zeros(n_comp, dtype=bool)
    comp_preserving[comp] = preserving_c
    if all_healthy:
        group = comp
    else:
        group_of_comp = np.arange(n_comp, dtype=np.int64)
        group_of_comp[comp[~healthy_c]] = -1  # GROUP_WITH_ANY corners: no group until one reaches them
        touches_any = ~both_healthy
        if touches_any.any():
            x = np.concatenate([a_here[touches_any], a_next[touches_any]])
            y = np.concatenate([b_next[touches_any], b_here[touches_any]])
            _resolve_group_with_any(comp[x], comp[y], comp, n_tri, healthy_c, comp_preserving, group_of_comp)
        group = group_of_comp[comp]
    del a_here, a_next, b_here, b_next

    # Step 6 (GenerateTSpaces, EvalTspace): per healthy corner, the face's vOs projected onto the plane
    # of the vertex normal and normalised, times the corner angle between the two edges (projected and
    # normalised too); summed per group in face order, in float32, and normalised.
    per_corner = np.empty((9, 3, n_tri), dtype=_F32)  # contribution, projected vOs, projected vOt
    _run_blocks(n_tri, _corner_kernel(pT, nT, faces_t, v_os, v_ot, per_corner))
    per_corner = per_corner.reshape(9, n_corners)
    del v_os, v_ot

    # Rows: healthy corners, sorted by (group size, group, triangle): the reference's order within a
    # group (a group has at most one corner per triangle), and groups of one size side by side so they
    # sum as one (count, size) block. Packed as ((size, group, g) << 2) | k for one plain sort.
    size_of = np.bincount(group[healthy_c] if not all_healthy else group, minlength=n_comp)
    group_bits = max(int(n_comp - 1).bit_length(), 1)
    tri_bits = max(int(n_tri - 1).bit_length(), 1)
    total_bits = int(size_of.max()).bit_length() + group_bits + tri_bits + 2
    n_rows = int(size_of.sum())
    if total_bits <= 63:
        safe_group = group if all_healthy else np.maximum(group, 0)
        key = size_of[safe_group]
        key <<= np.int64(group_bits)
        key |= safe_group
        key = key.reshape(3, n_tri)
        key <<= np.int64(tri_bits + 2)
        key |= np.arange(n_tri, dtype=np.int64)[None, :] << np.int64(2)
        key |= np.arange(3, dtype=np.int64)[:, None]
        key = key.ravel()
        if not all_healthy:
            key[~healthy_c] = np.iinfo(np.int64).max  # sorts after every row; cut off below
        key.sort()
        key = key[:n_rows]
        corner_sorted = (key & np.int64(3)) * n_tri + ((key >> np.int64(2)) & np.int64((1 << tri_bits) - 1))
        group_sorted = (key >> np.int64(tri_bits + 2)) & np.int64((1 << group_bits) - 1)
        del key, safe_group
    else:
        row_corner = np.flatnonzero(healthy_c)
        row_group = group[row_corner]
        order = np.lexsort((row_corner % n_tri, row_group, size_of[row_group]))
        corner_sorted = row_corner[order]
        group_sorted = row_group[order]
        del order, row_corner, row_group
    first = np.flatnonzero(np.concatenate([[True], group_sorted[1:] != group_sorted[:-1]]))
    present = group_sorted[first]
    size = size_of[present]
    del group_sorted
    summed = np.empty((3, len(present)), dtype=_F32)
    unit_sums = np.empty((6, len(present)), dtype=_F32)
    bucket_sizes, bucket_first = np.unique(size, return_index=True)
    bucket_bounds = np.append(bucket_first, len(size))
    for i, s in enumerate(bucket_sizes.tolist()):
        g0, g1 = bucket_bounds[i], bucket_bounds[i + 1]
        for c0 in range(g0, g1, _CHUNK):  # blocks of groups, so the gathered rows stay small
            c1 = min(c0 + _CHUNK, g1)
            lo = first[c0]
            block = np.take(per_corner, corner_sorted[lo:lo + (c1 - c0) * s], axis=1).reshape(9, c1 - c0, s)
            if s <= 32:
                # res.vOs = vadd(res.vOs, ...) one member at a time, in float32.
                total = block[:, :, 0].copy()
                for r in range(1, s):
                    total += block[:, :, r]
                summed[:, c0:c1] = total[:3]
                unit_sums[:, c0:c1] = total[3:]
            else:  # long groups: a float32 cumulative sum is sequential too
                summed[:, c0:c1] = np.cumsum(block[:3], axis=2, dtype=_F32)[:, :, -1]
                unit_sums[:, c0:c1] = block[3:].sum(axis=2, dtype=_F32)
    summed += _F32(0.0)  # the reference starts its sums at +0.0: an all -0.0 sum ends +0.0, as there
    summed_ok = _not_zero3(summed)
    with np.errstate(invalid="ignore", over="ignore", under="ignore", divide="ignore"):
        summed = _normalise3(summed)

    slot_of_group = np.full(n_comp, -1, dtype=np.int64)
    slot_of_group[present] = np.arange(len(present))
    if all_healthy:
        corner_slot = slot_of_group[group]
    else:
        corner_slot = np.where(group >= 0, slot_of_group[np.maximum(group, 0)], -1)
    slot_orient = comp_preserving[present]

    # Subgroups (GenerateTSpaces): a corner sums only the members whose projected vOs and vOt both
    # have fCos > fThresCos (-1 at 180 degrees) with its own. Two unit vectors with fCos <= -1 cancel,
    # so a group can split only if |sum of its unit vectors| <= size - 2 + 1e-3 (float32 rounding of the
    # unit lengths and of fCos allows about 1e-3): only groups within 1e-2 of that are checked.
    reach_s = np.sqrt(_dot3(unit_sums[:3], unit_sums[:3]))
    reach_t = np.sqrt(_dot3(unit_sums[3:], unit_sums[3:]))
    candidates = (size >= 2) & ~((reach_s > size - 2 + 1e-2) & (reach_t > size - 2 + 1e-2))
    if candidates.any():
        extra_tangent, extra_ok, extra_orient = _split_subgroups(
            np.flatnonzero(candidates), first, size, corner_sorted, per_corner[0:3], per_corner[3:6],
            per_corner[6:9], corner_slot, slot_orient)
        if extra_ok.size:
            summed = np.concatenate([summed, extra_tangent], axis=1)
            summed_ok = np.concatenate([summed_ok, extra_ok])
            slot_orient = np.concatenate([slot_orient, extra_orient])
    return corner_slot.reshape(3, n_tri), summed, summed_ok, slot_orient, degenerate


def _split_subgroups(groups, first, size, corner_sorted, contribution, s_proj, t_proj, corner_slot, slot_orient):
    """The exact subgroup rule for candidate groups.

    Each member set of a group that really splits becomes a new slot, numbered after the existing
    ``len(slot_orient)`` ones; ``corner_slot`` is updated in place. Returns the new slots'
    ``(tangent (3, K) float32, ok (K,) bool, orient (K,) bool)``.

    ``groups`` index the present groups; each one's healthy corners, in face order, are
    ``corner_sorted[first:first + size]``. The pairwise fCos test runs vectorised per group size; only
    groups that really split are then evaluated one by one, each member set summed once, in order,
    as the reference does.
    """
    threshold = _F32(-1.0)  # (float) cos(180 deg * (float) pi / 180)
    budget = 1 << 22  # pairwise tests per array operation, to bound memory for large groups
    splitting = []
    for s in np.unique(size[groups]).tolist():
        of_size = groups[size[groups] == s]
        if s * s <= budget:
            step = budget // (s * s)
            for c0 in range(0, len(of_size), step):
                chunk = of_size[c0:c0 + step]
                members = corner_sorted[first[chunk][:, None] + np.arange(s)]  # (c, s)
                keep = np.ones((len(chunk), s, s), dtype=bool)
                for unit in (s_proj, t_proj):
                    u = unit[:, members]  # (3, c, s)
                    keep &= _dot3(u[:, :, :, None], u[:, :, None, :]) > threshold
                keep |= np.eye(s, dtype=bool)
                splitting.extend(chunk[~keep.all(axis=(1, 2))].tolist())
        else:  # a very large group (a fan of thousands of faces): rows of the pairwise test in blocks
            rows_per_block = max(1, budget // s)
            for grp in of_size.tolist():
                members_of = corner_sorted[first[grp]:first[grp] + s]
                su, tu = s_proj[:, members_of], t_proj[:, members_of]
                for r0 in range(0, s, rows_per_block):
                    r1 = min(r0 + rows_per_block, s)
                    keep = ((_dot3(su[:, r0:r1, None], su[:, None, :]) > threshold)
                            & (_dot3(tu[:, r0:r1, None], tu[:, None, :]) > threshold))
                    keep[np.arange(r1 - r0), np.arange(r0, r1)] = True
                    if not keep.all():
                        splitting.append(grp)
                        break
    tangents, oks, orients = [], [], []
    next_slot = len(slot_orient)
    for grp in splitting:
        members_of = corner_sorted[first[grp]:first[grp] + size[grp]]
        su, tu = s_proj[:, members_of], t_proj[:, members_of]
        orient = bool(slot_orient[corner_slot[members_of[0]]])
        computed = {}
        for i, corner in enumerate(members_of.tolist()):
            # members of corner i: fCos > fThresCos for both vOs and vOt, and itself (bSameOrgFace)
            keep = (_dot3(su[:, i:i + 1], su) > threshold) & (_dot3(tu[:, i:i + 1], tu) > threshold)
            keep[i] = True
            key = keep.tobytes()
            if key not in computed:
                total = np.cumsum(contribution[:, members_of[keep]], axis=1, dtype=_F32)[:, -1] + _F32(0.0)
                with np.errstate(invalid="ignore", over="ignore", under="ignore", divide="ignore"):
                    tangents.append(_normalise3(total[:, None])[:, 0])
                oks.append(bool(_not_zero3(total)))
                orients.append(orient)
                computed[key] = next_slot
                next_slot += 1
            corner_slot[corner] = computed[key]
    if not tangents:
        return np.zeros((3, 0), dtype=_F32), np.zeros(0, dtype=bool), np.zeros(0, dtype=bool)
    return np.stack(tangents, axis=1), np.array(oks), np.array(orients)


def _resolve_group_with_any(node_a, node_b, comp, n_tri, healthy_c, comp_preserving, group_of_comp) -> None:
    """Build4RuleGroups for GROUP_WITH_ANY corners: which group, if any, absorbs each of them.

    ``node_a``, ``node_b``: components linked through an edge around one vertex, at least one of them a
    GROUP_WITH_ANY corner (a singleton component). Updates ``group_of_comp`` (component -> group) in
    place. In the reference a GROUP_WITH_ANY triangle takes the orientation of the first group that
    reaches it, at any of its corners, and then admits only groups of that orientation. Where every
    group that can reach a cluster of such triangles (linked around vertices and through the triangles
    themselves) has one orientation, order cannot matter: each group absorbs the GROUP_WITH_ANY
    corners connected to it around its vertex, and healthy components joined that way merge; that is
    computed at once. Only clusters reached by both orientations are resolved in the reference's order.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    comp_is_any = np.zeros(len(group_of_comp), dtype=bool)
    comp_is_any[comp[~healthy_c]] = True
    # Compact the involved components; add links between the corners of each GROUP_WITH_ANY triangle.
    any_corner = np.flatnonzero(~healthy_c)
    touched = np.zeros(len(group_of_comp), dtype=bool)
    touched[node_a] = True
    touched[node_b] = True
    triangle_touched = np.zeros(n_tri, dtype=bool)
    triangle_touched[any_corner[touched[comp[any_corner]]] % n_tri] = True
    triangles = np.flatnonzero(triangle_touched)
    corner_nodes = comp[np.arange(3, dtype=np.int64)[:, None] * n_tri + triangles[None, :]]  # (3, T)
    touched[corner_nodes] = True
    nodes = np.flatnonzero(touched)
    compact = np.cumsum(touched) - 1  # component -> index among the involved ones
    la, lb = compact[node_a], compact[node_b]
    ta, tb = compact[corner_nodes[[0, 1]].ravel()], compact[corner_nodes[[1, 2]].ravel()]
    del compact
    m = len(nodes)

    def components(a, b):
        graph = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(m, m)).tocsr()
        return connected_components(graph, directed=False)[1]

    cluster = components(np.concatenate([la, ta]), np.concatenate([lb, tb]))
    healthy_node = ~comp_is_any[nodes]
    pres = comp_preserving[nodes]
    n_clusters = int(cluster.max()) + 1
    mixed = ((np.bincount(cluster[healthy_node & pres], minlength=n_clusters) > 0)
             & (np.bincount(cluster[healthy_node & ~pres], minlength=n_clusters) > 0))
    uniform_link = ~mixed[cluster[la]]
    # One orientation: groups are the components around each vertex; a healthy component names each.
    around = components(la[uniform_link], lb[uniform_link])
    name = np.full(int(around.max()) + 1, -1, dtype=np.int64)
    np.maximum.at(name, around[healthy_node], nodes[healthy_node])
    uniform_node = ~mixed[cluster]
    group_of_comp[nodes[uniform_node]] = name[around[uniform_node]]
    if mixed.any():
        _resolve_in_order(node_a[~uniform_link], node_b[~uniform_link], comp, n_tri, healthy_c, comp_preserving,
                          group_of_comp)


def _resolve_in_order(node_a, node_b, comp, n_tri, healthy_c, comp_preserving, group_of_comp) -> None:
    """The reference's order, exactly, for clusters reached by groups of both orientations.

    Components of healthy corners are processed in the order the reference creates their groups (their
    first corner in face order); each floods through GROUP_WITH_ANY corners it may take: an untouched
    triangle takes the flooding group's orientation, a touched one only admits groups of its
    orientation; a healthy component of the same orientation reached this way merges into the group.
    This loop runs over the components of those clusters only.
    """
    n_comp = len(group_of_comp)
    involved = np.zeros(n_comp, dtype=bool)
    involved[node_a] = True
    involved[node_b] = True
    corners_in = np.flatnonzero(involved[comp])
    face_order = (corners_in % n_tri) * 3 + corners_in // n_tri
    first_corner = np.full(n_comp, np.iinfo(np.int64).max)
    np.minimum.at(first_corner, comp[corners_in], face_order)
    comp_is_any = np.zeros(n_comp, dtype=bool)
    comp_is_any[comp[~healthy_c]] = True
    comp_triangle = np.full(n_comp, -1, dtype=np.int64)
    comp_triangle[comp[corners_in]] = corners_in % n_tri  # GROUP_WITH_ANY components are single corners

    both_a = np.concatenate([node_a, node_b])
    both_b = np.concatenate([node_b, node_a])
    order = np.argsort(both_a, kind="stable")
    both_a, both_b = both_a[order], both_b[order]
    nodes, start = np.unique(both_a, return_index=True)
    bounds = np.append(start, len(both_a))
    neighbours = {int(x): both_b[bounds[i]:bounds[i + 1]].tolist() for i, x in enumerate(nodes)}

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
                elif preserving[y] != orientation:
                    continue
                assigned[y] = seed
                stack.append(y)
    if assigned:
        keys = np.fromiter(assigned.keys(), dtype=np.int64, count=len(assigned))
        values = np.fromiter(assigned.values(), dtype=np.int64, count=len(assigned))
        group_of_comp[keys] = values
