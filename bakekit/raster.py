"""UV-space rasterisation of triangles: which triangle covers each sub-texel sample, and where.

A ``W x H`` map has its texel (row r, column c) centred at ``u = (c + 0.5) / W``, ``v = 1 - (r + 0.5) / H``
(CONVENTIONS.md §1); in pixel coordinates ``x = u W``, ``y = (1 - v) H`` that centre is ``(c + 0.5, r + 0.5)``.
With ``samples`` = S = n^2 in {1, 4, 16}, each texel carries an n x n stratified grid of samples at the
centres of its n x n strata, ``(c + (i + 0.5)/n, r + (j + 0.5)/n)``: deterministic (no jitter, so no noise
to average away) and, for S = 1, the texel centre itself.

This module is the one home of the coverage and padding rules of every UV-space bake (``bakekit mesh``,
``bakekit lightvec --texture``):

- **Coverage**: the barycentric test ``lambda_k >= 0`` at the sample (edges inclusive). A sample inside
  several triangles (overlapping UV islands, or exactly on a shared edge or vertex) belongs to the one
  with the **lowest index**, so the result is deterministic and independent of any ray caster; samples
  strictly inside two or more triangles are counted as *overlapped*. Triangles with zero UV area cover
  nothing. :func:`texel_coverage` gives the owner and weights at each texel centre.
- **Edge padding** (:func:`pad_texels`, built on :func:`dilate`): uncovered texels are filled ring by ring
  outward from the islands; each new texel is the mean of its already-filled 8-neighbours (the rings are
  synchronous, so where two islands meet the texel between them averages both); vectors are renormalised
  when asked; texels the rings do not reach get a background value. So bilinear filtering and mipmaps
  never pull in background across an island's border.

The work is vectorised over (triangle, sample row) spans inside the triangles' bounding boxes, never a
loop over texels or triangles.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .conventions import texel_centres

SAMPLE_COUNTS = (1, 4, 16)
EDGE_SLACK = 1e-7
"""Pixels (or barycentric units) by which the inclusive edge test is widened so shared edges leave no crack."""


def sample_offsets(samples: int) -> np.ndarray:
    """Sub-texel offsets ``(S, 2) float64`` (x right, y down the rows) in [0, 1), stratum centres.

    Sample s sits at ``(c + ox[s], r + oy[s])`` in pixel coordinates; S = 1 is the texel centre (0.5, 0.5).
    """
    n = int(round(np.sqrt(samples))) if samples > 0 else 0
    if n * n != samples:  # the bake offers SAMPLE_COUNTS; tests and benches may use any square
        from .errors import OptionError

        raise OptionError(f"{samples} samples per texel; valid: {', '.join(map(str, SAMPLE_COUNTS))}", "samples")
    k = texel_centres(n)
    oy, ox = np.meshgrid(k, k, indexing="ij")
    return np.column_stack([ox.ravel(), oy.ravel()])


@dataclass
class RasterSamples:
    """The samples of a band of rows ``[row0, row1)`` of a ``width x height`` map that the bake shades.

    ``texel``: ``(N,) int64`` flat texel index ``r * width + c`` (r over the whole map), ascending.
    ``sample``: ``(N,) int64`` sample index in ``[0, samples)``. ``triangle``: ``(N,) int64``.
    ``bary``: ``(N, 3) float64`` barycentric weights of the triangle's corners (sum 1).
    ``inside``: ``(N,) bool``: the sample lies inside its triangle (weights >= 0). With several samples per
    texel, a texel that has some samples inside LOW gets the others too, *extrapolated* on the plane of
    the texel's lowest-index covering triangle (``inside`` False, weights may be slightly negative): so
    every shaded texel is sampled symmetrically about its centre, and an island's edge texels are
    not biased towards the island's interior.
    ``overlapped``: extra claims on samples strictly inside more than one triangle.
    """

    width: int
    height: int
    samples: int
    row0: int
    row1: int
    texel: np.ndarray
    sample: np.ndarray
    triangle: np.ndarray
    bary: np.ndarray
    inside: np.ndarray
    overlapped: int

    def __len__(self) -> int:
        return len(self.texel)


def uv_to_pixel_xy(uv: np.ndarray, width: int, height: int) -> np.ndarray:
    """``(N, 2)`` OpenGL uvs to continuous pixel coordinates ``x = u W``, ``y = (1 - v) H`` (§1)."""
    uv = np.asarray(uv, dtype=np.float64)
    return np.column_stack([uv[:, 0] * width, (1.0 - uv[:, 1]) * height])


class Rasteriser:
    """Triangles set up once for a ``width x height`` map at ``samples`` per texel; :meth:`band` rasterises rows.

    Per live triangle (finite, nonzero uv area, touching the map) the barycentric weights as planes in
    pixel coordinates, ``lambda_k(x, y) = a_k x + b_k y + g_k``, and the rows it spans; triangles are
    bucketed by ``band_rows``-row bands so a band only looks at its own triangles.
    """

    def __init__(self, uvs: np.ndarray, faces: np.ndarray, width: int, height: int, samples: int = 1,
                 band_rows: int | None = None):
        self.width, self.height, self.samples = int(width), int(height), int(samples)
        self.n = int(round(np.sqrt(samples)))
        self.sub = sample_offsets(samples)[: self.n, 0]  # the n stratum offsets, the same along x and y
        self.band_rows = int(band_rows or height)
        faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        xy = uv_to_pixel_xy(uvs, width, height)
        corner = xy[faces]  # (F, 3, 2)
        xs, ys = corner[:, :, 0], corner[:, :, 1]
        area2 = (xs[:, 1] - xs[:, 0]) * (ys[:, 2] - ys[:, 0]) - (ys[:, 1] - ys[:, 0]) * (xs[:, 2] - xs[:, 0])
        with np.errstate(invalid="ignore"):
            live = (np.isfinite(corner).all(axis=(1, 2)) & np.isfinite(area2) & (area2 != 0)
                    & (xs.max(axis=1) >= 0) & (xs.min(axis=1) <= width)
                    & (ys.max(axis=1) >= 0) & (ys.min(axis=1) <= height))
        self.n_faces = len(faces)
        self.tri = np.flatnonzero(live)
        self.slot_of = np.full(len(faces), -1, dtype=np.int64)  # face id -> row in the arrays below
        self.slot_of[self.tri] = np.arange(len(self.tri))
        X, Y, A = xs[self.tri], ys[self.tri], area2[self.tri]
        nxt, prv = [1, 2, 0], [2, 0, 1]
        # lambda_k = cross(x_next - p, x_prev - p) / A, expanded in p = (x, y)
        self.a = (Y[:, nxt] - Y[:, prv]) / A[:, None]  # (T, 3)
        self.b = (X[:, prv] - X[:, nxt]) / A[:, None]
        self.g = (X[:, nxt] * Y[:, prv] - X[:, prv] * Y[:, nxt]) / A[:, None]
        self.x_lo, self.x_hi = X.min(axis=1), X.max(axis=1)
        self.r_lo = np.clip(np.floor(Y.min(axis=1) - self.sub[-1]), 0, height - 1).astype(np.int64)
        self.r_hi = np.clip(np.floor(Y.max(axis=1) - self.sub[0]), 0, height - 1).astype(np.int64)
        # bucket the triangles by band: (band, slot) pairs sorted by band
        b_lo, b_hi = self.r_lo // self.band_rows, self.r_hi // self.band_rows
        spans = b_hi - b_lo + 1
        slot = np.repeat(np.arange(len(self.tri)), spans)
        band = np.repeat(b_lo, spans) + (np.arange(spans.sum()) - np.repeat(np.cumsum(spans) - spans, spans))
        order = np.argsort(band, kind="stable")
        self._band_slots = slot[order]
        n_bands = -(-height // self.band_rows)
        self._band_start = np.searchsorted(band[order], np.arange(n_bands + 1))

    def bands(self) -> list[tuple[int, int]]:
        return [(r0, min(self.height, r0 + self.band_rows)) for r0 in range(0, self.height, self.band_rows)]

    def band(self, row0: int, row1: int) -> RasterSamples:
        """The samples of rows ``[row0, row1)`` (a band of :meth:`bands`, or any range within one)."""
        width, samples, n, sub = self.width, self.samples, self.n, self.sub
        k = row0 // self.band_rows
        slots = self._band_slots[self._band_start[k]:self._band_start[k + 1]]
        r_lo = np.maximum(self.r_lo[slots], row0)
        r_hi = np.minimum(self.r_hi[slots], row1 - 1)
        keep = r_hi >= r_lo
        slots, r_lo, r_hi = slots[keep], r_lo[keep], r_hi[keep]
        band_keys = (row1 - row0) * width * samples
        if len(slots) == 0:
            return _empty(self, row0, row1)
        # (triangle, sample row) pairs
        per_tri = (r_hi - r_lo + 1) * n
        t_of = np.repeat(slots, per_tri)
        local = np.arange(per_tri.sum()) - np.repeat(np.cumsum(per_tri) - per_tri, per_tri)
        j = local % n if n > 1 else np.zeros(len(local), dtype=np.int64)
        r = np.repeat(r_lo, per_tri) + (local // n if n > 1 else local)
        y = r + sub[j]
        # x interval where every lambda_k >= 0 on the row: lambda_k = a_k x + rest_k
        at = self.a[t_of]
        rest = self.b[t_of] * y[:, None] + self.g[t_of]
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = -rest / at
        # edges inclusive, watertight: each triangle evaluates a shared edge with its own rounding, so a
        # sample exactly on it could fall outside both; EDGE_SLACK (far below any texel, far above the
        # rounding) lets both claim it and the lowest index owns it, as the rule says
        lo = np.maximum(np.where(at > 0, bound, -np.inf).max(axis=1), self.x_lo[t_of]) - EDGE_SLACK
        hi = np.minimum(np.where(at < 0, bound, np.inf).min(axis=1), self.x_hi[t_of]) + EDGE_SLACK
        flat_ok = np.where(at == 0, rest >= -EDGE_SLACK, True).all(axis=1)
        # per sub-column i: columns c with lo <= c + sub[i] <= hi
        c_first = np.clip(np.ceil(lo[:, None] - sub[None, :]), 0, width).astype(np.int64)  # (P, n)
        c_last = np.clip(np.floor(hi[:, None] - sub[None, :]), -1, width - 1).astype(np.int64)
        count = np.where(flat_ok[:, None], np.maximum(c_last - c_first + 1, 0), 0).reshape(-1)
        total = int(count.sum())
        if total == 0:
            return _empty(self, row0, row1)
        from .raycast import compiled_kernels

        kernels = compiled_kernels()
        if kernels is not None:  # the rest in one C pass (bakekit._meshkernels.raster_emit), the same bits
            return self._emit_compiled(kernels, row0, row1, band_keys, t_of, r, j, c_first, c_last, flat_ok)
        span = np.repeat(np.arange(len(count)), count)
        c = np.repeat(c_first.reshape(-1), count) + (np.arange(total) - np.repeat(np.cumsum(count) - count, count))
        pair = span // n if n > 1 else span
        key = ((r[pair] - row0) * width + c) * samples
        if n > 1:
            key += j[pair] * n + span % n
        slot = t_of[pair]
        triangle = self.tri[slot]
        # the lowest triangle index owns a sample
        big = np.iinfo(np.int64).max
        owner = np.full(band_keys, big, dtype=np.int64)
        np.minimum.at(owner, key, triangle)
        win = owner[key] == triangle
        # extra claims strictly inside (not on a shared edge) count as overlaps
        overlapped = 0
        if not win.all():
            loser = np.flatnonzero(~win)
            lam = self._weights(slot[loser], c[loser] + sub[span[loser] % n], y[pair[loser]])
            overlapped = int(np.count_nonzero((lam > 1e-9).all(axis=1)))
        inside = owner != big
        if samples > 1:  # extrapolate the missing samples of partly covered texels (class docstring)
            per_texel = owner.reshape(-1, samples)
            first = per_texel.min(axis=1)
            partial = (first != big) & (per_texel == big).any(axis=1)
            if partial.any():
                fill = np.where(per_texel[partial] == big, first[partial, None], per_texel[partial])
                per_texel[partial] = fill
        shaded = np.flatnonzero(owner != big)
        tex_local = shaded // samples
        s = shaded % samples
        rr = row0 + tex_local // width
        cc = tex_local % width
        off = sample_offsets(samples)
        bary = self._weights(self.slot_of[owner[shaded]], cc + off[s, 0], rr + off[s, 1])
        ins = inside[shaded]
        np.maximum(bary, 0.0, out=bary, where=ins[:, None])  # rounding at the edges of inside samples
        bary /= bary.sum(axis=1, keepdims=True)
        return RasterSamples(width=width, height=self.height, samples=samples, row0=row0, row1=row1,
                             texel=tex_local + row0 * width, sample=s, triangle=owner[shaded], bary=bary,
                             inside=ins, overlapped=overlapped)

    def _emit_compiled(self, kernels, row0, row1, band_keys, t_of, r, j, c_first, c_last, flat_ok) -> RasterSamples:
        """The rest of :meth:`band` (ownership, overlaps, extrapolation, weights) in one C pass over the band's
        (triangle, sample row) pairs ``t_of``, ``r``, ``j`` and their column spans ``c_first``, ``c_last``
        ``(P, n)``; the numpy code after the call in :meth:`band` is its reference."""
        def i64(a):
            return np.ascontiguousarray(a, dtype=np.int64)

        texel = np.empty(band_keys, dtype=np.int64)
        sample = np.empty(band_keys, dtype=np.int64)
        triangle = np.empty(band_keys, dtype=np.int64)
        bary = np.empty((band_keys, 3))
        inside = np.empty(band_keys, dtype=bool)
        if not hasattr(self, "_planes"):
            self._planes = tuple(np.ascontiguousarray(p, dtype=np.float64) for p in (self.a, self.b, self.g, self.sub))
        count, overlapped = kernels.raster_emit(
            len(t_of), self.n, self.samples, self.width, row0, band_keys, len(self.tri), len(self.slot_of), i64(t_of),
            i64(self.tri[t_of]), i64(r), i64(j), i64(c_first), i64(c_last), np.ascontiguousarray(flat_ok, dtype=bool),
            *self._planes, i64(self.slot_of), texel, sample, triangle, bary, inside)
        return RasterSamples(width=self.width, height=self.height, samples=self.samples, row0=row0, row1=row1,
                             texel=texel[:count], sample=sample[:count], triangle=triangle[:count], bary=bary[:count],
                             inside=inside[:count], overlapped=overlapped)

    def _weights(self, slot: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Barycentric weights ``(N, 3)`` of points (x, y) on the planes of triangles ``slot``."""
        return self.a[slot] * x[:, None] + (self.b[slot] * y[:, None] + self.g[slot])


def _empty(r: Rasteriser, row0: int, row1: int) -> RasterSamples:
    z = np.zeros(0, dtype=np.int64)
    return RasterSamples(r.width, r.height, r.samples, row0, row1, z, z, z, np.zeros((0, 3)),
                         np.zeros(0, dtype=bool), 0)


def rasterise(uvs: np.ndarray, faces: np.ndarray, width: int, height: int, samples: int = 1,
              rows: tuple[int, int] | None = None) -> RasterSamples:
    """Rasterise triangles ``faces (F, 3)`` with corner uvs ``uvs (V, 2)`` (v-up, §1) into a map.

    ``rows = (row0, row1)`` restricts the work to a band of rows. Returns the shaded samples in texel
    order (:class:`RasterSamples`). For many bands, build one :class:`Rasteriser` and call its ``band``.

    Method: every (triangle, sample row) pair inside the triangle's bounding box gets the x interval where
    all three barycentric weights are >= 0 (each weight is linear in x along the row); the samples in
    that interval are emitted directly, so the work is proportional to the covered samples, not to the
    bounding boxes.
    """
    row0, row1 = (0, height) if rows is None else (int(rows[0]), int(rows[1]))
    r = Rasteriser(uvs, faces, width, height, samples, band_rows=height)
    return r.band(row0, row1) if row1 > row0 else _empty(r, row0, row1)


def texel_coverage(uvs: np.ndarray, faces: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Which triangle owns each texel centre of a ``width x height`` map, and where (the module's rule).

    ``uvs (V, 2)`` v up (§1), ``faces (F, 3)``. Returns ``(face (H, W) int64, -1 where uncovered;
    bary (H, W, 3) float64)``, row 0 the top row (v near 1); the weights of a covered texel are >= 0 and
    sum to 1. A centre on a shared edge, or inside overlapping islands, belongs to the lowest-index face.
    """
    r = rasterise(uvs, faces, width, height, samples=1)
    face = np.full(height * width, -1, dtype=np.int64)
    bary = np.zeros((height * width, 3), dtype=np.float64)
    face[r.texel] = r.triangle
    bary[r.texel] = r.bary
    return face.reshape(height, width), bary.reshape(height, width, 3)


def pad_texels(values: np.ndarray, filled: np.ndarray, padding: int | None = None, *, renormalise: bool = False,
               background=None, inplace: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Edge padding by the module's rule: ``values (H, W, C)`` extended from the ``filled (H, W) bool`` texels.

    ``padding``: rings of texels to add (``None``: until every texel an island can reach is filled).
    ``renormalise``: the new texels are vectors, rescaled to unit length (a zero mean gets ``background``).
    ``background`` (``(C,)``, optional): the value of texels neither filled nor reached, set before the
    padding too. Returns ``(values, reached)`` (``values`` itself when ``inplace``); ``reached`` marks the
    filled and the padded texels.
    """
    out = values if inplace else values.copy()
    if background is not None:
        _texel_rows(out)[np.flatnonzero(~filled)] = background  # a quarter of out[~filled]'s time
    rings = max(filled.shape) if padding is None else int(padding)
    if rings <= 0:
        return out, filled.copy()
    out, grown = dilate(out, filled, rings, inplace=True)
    if renormalise:
        new = np.flatnonzero(grown & ~filled)
        flat = _texel_rows(out)
        v = flat[new]
        length = np.sqrt(np.einsum("ij,ij->i", v, v))[:, None]
        ok = length > 1e-12
        fallback = np.zeros(out.shape[-1], dtype=out.dtype) if background is None else \
            np.asarray(background, dtype=out.dtype)
        flat[new] = np.where(ok, v / np.where(ok, length, 1.0), fallback)
    if background is not None:
        _texel_rows(out)[np.flatnonzero(~grown)] = background
    return out, grown


class _TexelRows:
    """``values (H, W, C)`` indexed by flat texel number (rows of ``(H * W, C)``), written through to
    ``values`` whether or not it is contiguous."""

    def __init__(self, values: np.ndarray):
        self.values = values
        self.rows = values.reshape(-1, values.shape[-1]) if values.flags.c_contiguous else None

    def __getitem__(self, texels):
        if self.rows is not None:
            return self.rows[texels]
        return self.values[np.unravel_index(texels, self.values.shape[:2])]

    def __setitem__(self, texels, value):
        if self.rows is not None:
            self.rows[texels] = value
        else:
            self.values[np.unravel_index(texels, self.values.shape[:2])] = value


def _texel_rows(values: np.ndarray) -> _TexelRows:
    return _TexelRows(values)


def dilate(values: np.ndarray, filled: np.ndarray, iterations: int,
           inplace: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Extend the filled texels of ``values (H, W, C)`` outward by ``iterations`` texels (edge padding).

    Each pass gives every empty texel with a filled 8-neighbour the mean of its filled neighbours; the
    passes are synchronous, so an island grows by one texel per pass in every direction and where two
    islands meet the texel between them averages both. Only the moving front is touched (sparse work,
    proportional to the islands' perimeters); neighbours never wrap across the image's edges. Returns
    ``(values, filled)``: new arrays, or ``values`` itself when ``inplace``. Vectors are averaged, not
    renormalised: callers renormalise.
    """
    h, w = filled.shape
    c = values.shape[2]
    out = values if inplace else values.copy()
    grown = filled.copy()
    flat_values = out.reshape(-1, c)
    flat_filled = grown.reshape(-1)
    dr = np.array([-1, -1, -1, 0, 0, 1, 1, 1])
    dc = np.array([-1, 0, 1, -1, 1, -1, 0, 1])
    # the first front: empty texels next to filled ones
    near = np.zeros_like(grown)
    near[1:] |= grown[:-1]
    near[:-1] |= grown[1:]
    near[:, 1:] |= grown[:, :-1]
    near[:, :-1] |= grown[:, 1:]
    near[1:, 1:] |= grown[:-1, :-1]
    near[1:, :-1] |= grown[:-1, 1:]
    near[:-1, 1:] |= grown[1:, :-1]
    near[:-1, :-1] |= grown[1:, 1:]
    front = np.flatnonzero(near & ~grown)
    from .raycast import compiled_kernels

    kernels = compiled_kernels()
    if (kernels is not None and out.dtype == np.float32 and c >= 2 and out.flags.c_contiguous
            and grown.flags.c_contiguous):
        # the rings below in one C pass (bakekit._meshkernels.dilate), the same bits: the neighbours summed in
        # order, as einsum sums them when C >= 2 (with C = 1 it takes its SIMD order: kept on numpy)
        kernels.dilate(out, grown, h, w, c, int(iterations), np.ascontiguousarray(front, dtype=np.int64))
        return out, grown
    for _ in range(int(iterations)):
        if len(front) == 0:
            break
        r = front // w
        col = front % w
        nr = r[:, None] + dr[None, :]
        nc = col[:, None] + dc[None, :]
        inside = (nr >= 0) & (nr < h) & (nc >= 0) & (nc < w)
        idx = np.where(inside, nr * w + nc, 0)  # (K, 8); outside neighbours masked below
        weight = (flat_filled[idx] & inside).astype(values.dtype)
        total = np.einsum("kn,knc->kc", weight, flat_values[idx])
        count = weight.sum(axis=1, keepdims=True)
        flat_values[front] = total / np.maximum(count, 1)
        flat_filled[front] = True
        candidates = idx[inside]
        fresh = np.sort(candidates[~flat_filled[candidates]])  # np.unique's answer, without its numpy.ma import
        front = fresh[np.r_[True, fresh[1:] != fresh[:-1]]] if len(fresh) else fresh
    return out, grown
