"""Mip chains built from level 0: sizes by GL's floor rule, vector-domain normal maps, variance into roughness.

Sizes (OpenGL 4.6 §8.14.3, "mipmapping"): level k of a ``W x H`` texture is
``max(1, floor(W / 2^k)) x max(1, floor(H / 2^k))``, down to 1 x 1, so a full chain has
``floor(log2(max(W, H))) + 1`` levels. This holds for non-power-of-two sizes too.

Footprints. Every level k is computed from level 0, never from level k - 1 after rounding or
renormalising (the "mip from mip" that shortens normals twice and lets 8-bit values drift):

* ``box`` (the default): level-k texel ``i`` along an axis of ``n0`` level-0 texels and ``nk`` level-k
  texels covers ``[i n0/nk, (i + 1) n0/nk)`` in level-0 texel units; its footprint is the set of level-0
  texels whose centres ``c + 0.5`` fall in that interval, i.e. ``i = floor((2c + 1) nk / (2 n0))``. For a
  power-of-two axis this is exactly the ``2^k`` texels ``[i 2^k, (i + 1) 2^k)``; for any size the
  footprints of one level tile level 0 (every level-0 texel belongs to exactly one), with equal weights.
  The 2-D footprint is the product of the two axes' footprints. Where a level's footprints are unions of
  the previous level's (always for power-of-two sizes) the footprint *sums* are accumulated from the
  previous level's sums: the same sum over the same level-0 texels, only cheaper.
* ``kaiser`` (as NVIDIA Texture Tools' Kaiser mip filter): a windowed sinc in level-k texel units,
  ``K(t) = sinc(t) I0(alpha sqrt(1 - (t/R)^2)) / I0(alpha)`` for ``|t| < R``, with ``R = 3`` level-k texels,
  ``alpha = 4`` and stretch 1 (NVTT's defaults); the weight of level-0 texel centre ``x`` for the level-k
  texel centred at ``x_k`` is ``K((x - x_k) / s)`` with ``s = n0 / nk``, the weights normalised to sum 1 per
  texel; outside the image the edge texel repeats (clamp). Separable. It has negative lobes: colour
  results clamp at 0 (radiance is not negative), normal averages are renormalised as with ``box``.

Streaming. For the box filter on power-of-two sides (every footprint an aligned ``2^k`` block),
:func:`box_normal_mips` builds the normal chain row block by row block from a function that gives level
0's unit vectors (a height map's normals as they are computed): each block of 32 level-0 rows finishes
levels 1 to 5 itself, the rest follow from level 5's sums. The sums are the same sums added in the same
order as :func:`normal_mips`' (rows first, then columns, level by level), so the chain has the same bits,
and no level's float vectors are ever held whole.

Normal maps are averaged as vectors: level 0's unit vectors are averaged over the footprint, the mean
length ``r = |mean|`` (1 where all agree, less where they spread) is kept for roughness, and the mean is
renormalised. Quantisation happens once, at the writer, by rounding (:mod:`bakekit.encode`), so the flat
normal stays (0, 0, 1), i.e. (128, 128, 255) in 8 bits, at every level.

Variance into roughness (GGX, ``alpha = roughness^2``, CONVENTIONS.md §8). The spread lost by averaging
is folded into the level's roughness, from ``r``:

* ``vmf`` (Filament's ``roughness-prefilter``; Karis, "Specular Showdown", 2014): a von Mises-Fisher lobe
  fitted to the averaged normals, ``kappa = (3 r - r^3) / (1 - r^2)`` (Banerjee et al.'s approximation),
  ``alpha'^2 = alpha^2 + 2 / kappa``;
* ``toksvig`` (Toksvig 2005 in GGX form): the variance ``sigma^2 = (1 - r) / r`` added to ``alpha^2``.

``alpha'`` is clamped to 1. The base roughness is a constant or a map; a map is filtered like colour in the
``alpha^2`` domain (the variance domain the two models add to).
"""
from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import OptionError
from .parallel import map_blocks

MIP_FILTERS = ("box", "kaiser")
VARIANCE_MODELS = ("vmf", "toksvig")
KAISER_RADIUS = 3.0
"""Half-width of the Kaiser kernel in level-k texels (NVTT's Kaiser filter width)."""
KAISER_ALPHA = 4.0
"""The Kaiser window's shape parameter (NVTT's default)."""


def check_filter(filter: str) -> str:
    """Return ``filter`` if it is one of :data:`MIP_FILTERS`, else raise :class:`OptionError` listing them."""
    if filter not in MIP_FILTERS:
        raise OptionError(f"unknown mip filter {filter!r}; valid: {', '.join(MIP_FILTERS)}", "mip_filter")
    return filter


def check_variance(model: str) -> str:
    """Return ``model`` if it is one of :data:`VARIANCE_MODELS`, else raise :class:`OptionError`."""
    if model not in VARIANCE_MODELS:
        raise OptionError(f"unknown variance model {model!r}; valid: {', '.join(VARIANCE_MODELS)}", "variance")
    return model


def mip_count(width: int, height: int) -> int:
    """Levels in a full chain of a ``width x height`` texture: ``floor(log2(max(width, height))) + 1``."""
    if int(width) < 1 or int(height) < 1:
        raise OptionError(f"texture size {width}x{height}: both sides must be at least 1", "width, height")
    return int(max(int(width), int(height))).bit_length()


def level_sizes(width: int, height: int, levels: int | None = None) -> list[tuple[int, int]]:
    """``[(width_k, height_k)]`` for k = 0 .. levels - 1 by GL's floor rule ``max(1, floor(n / 2^k))``.

    ``levels=None``: the full chain (:func:`mip_count`). More levels than the full chain is an error.
    """
    full = mip_count(width, height)
    levels = full if levels is None else int(levels)
    if not 1 <= levels <= full:
        raise OptionError(f"{levels} levels: a {width}x{height} texture has 1 to {full}", "levels")
    return [(max(1, int(width) >> k), max(1, int(height) >> k)) for k in range(levels)]


def footprint_starts(n0: int, nk: int) -> np.ndarray:
    """First level-0 texel of each level-k footprint along one axis, ``(nk,) int64`` (the box rule above).

    Level-0 texel ``c`` belongs to level-k texel ``floor((2c + 1) nk / (2 n0))``; footprints are contiguous,
    non-empty (``n0 / nk >= 1``) and tile ``[0, n0)``.
    """
    c = np.arange(n0, dtype=np.int64)
    label = ((2 * c + 1) * nk) // (2 * n0)
    return np.flatnonzero(np.r_[True, label[1:] != label[:-1]])


def _kaiser(t: np.ndarray) -> np.ndarray:
    inside = np.abs(t) < KAISER_RADIUS
    window = np.i0(KAISER_ALPHA * np.sqrt(np.clip(1.0 - (t / KAISER_RADIUS) ** 2, 0.0, 1.0))) / np.i0(KAISER_ALPHA)
    return np.where(inside, np.sinc(t) * window, 0.0)


def kaiser_weights(n0: int, nk: int):
    """The Kaiser resampling matrix from ``n0`` to ``nk`` texels along one axis, ``(nk, n0)`` scipy CSR.

    Rows sum to 1; taps beyond the edge fold onto the edge texel (clamp).
    """
    from scipy import sparse

    s = n0 / nk
    centres = (np.arange(nk) + 0.5) * s  # level-k texel centres in level-0 units
    reach = int(np.ceil(KAISER_RADIUS * s)) + 1
    offsets = np.arange(-reach, reach + 1)
    first = np.floor(centres - 0.5).astype(np.int64)  # the level-0 texel whose centre is just left of x_k
    taps = first[:, None] + offsets[None, :]  # (nk, T) level-0 indices, maybe outside
    w = _kaiser(((taps + 0.5) - centres[:, None]) / s)
    w /= w.sum(axis=1, keepdims=True)
    cols = np.clip(taps, 0, n0 - 1)
    rows = np.broadcast_to(np.arange(nk)[:, None], taps.shape)
    m = sparse.coo_matrix((w.ravel(), (rows.ravel(), cols.ravel())), shape=(nk, n0)).tocsr()
    m.sum_duplicates()
    return m


def filtered_means(image: np.ndarray, levels: int | None = None, filter: str = "box") -> list[np.ndarray]:
    """The filtered mean of ``image`` over each level's footprint, levels 0 .. levels - 1.

    ``image``: ``(H, W, C)`` (or ``(H, W)``) finite float values. Returns ``[(H_k, W_k, C) float32]``; level 0
    is ``image`` itself (as ``float32``). See the module docstring for the footprints.
    """
    sums = _footprint_sums(image, levels, filter)
    return [s if k == 0 else s / w[..., None] if s.ndim == 3 else s / w for k, (s, w) in enumerate(sums)]


def _footprint_sums(image: np.ndarray, levels: int | None, filter: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per level, the weighted footprint sums ``(H_k, W_k, C)`` and their total weights ``(H_k, W_k)``
    (texel counts for ``box``, 1 for ``kaiser``, whose weights are normalised); level 0 with weight 1."""
    check_filter(filter)
    a = np.asarray(image, dtype=np.float32)
    squeeze = a.ndim == 2
    if squeeze:
        a = a[..., None]
    if a.ndim != 3:
        raise OptionError(f"image of shape {a.shape}: expected (H, W) or (H, W, C)", "image")
    h0, w0 = a.shape[:2]
    sizes = level_sizes(w0, h0, levels)
    out = [(np.ascontiguousarray(a), np.ones((h0, w0), dtype=np.float32))]
    if filter == "box":
        sums, ys_prev, xs_prev = a, np.arange(h0), np.arange(w0)
        running_rows = None
        for wk, hk in sizes[1:]:
            ys, xs = footprint_starts(h0, hk), footprint_starts(w0, wk)
            if (2 * len(ys) == sums.shape[0] and 2 * len(xs) == sums.shape[1] and (ys == ys_prev[0::2]).all()
                    and (xs == xs_prev[0::2]).all()):
                sums = _pair_sums(sums)  # each footprint is 2 x 2 of the previous level's
            elif np.isin(ys, ys_prev).all() and np.isin(xs, xs_prev).all():
                # footprints are unions of the previous level's: sum the previous sums (same level-0 texels)
                iy, ix = np.searchsorted(ys_prev, ys), np.searchsorted(xs_prev, xs)
                sums = _bin_sums(_bin_sums(sums, iy, sums.shape[0], axis=0), ix, sums.shape[1], axis=1)
            else:
                if running_rows is None:  # level 0's running sum down the columns, once for all such levels
                    running_rows = np.concatenate([np.zeros((1,) + a.shape[1:]), np.cumsum(a, axis=0, dtype=np.float64)])
                rows = running_rows[np.r_[ys[1:], h0]] - running_rows[ys]
                sums = _bin_sums(rows, xs, w0, axis=1).astype(np.float32)
            count_y = np.diff(np.r_[ys, h0]).astype(np.float32)
            count_x = np.diff(np.r_[xs, w0]).astype(np.float32)
            out.append((sums, count_y[:, None] * count_x[None, :]))
            ys_prev, xs_prev = ys, xs
    else:
        c = a.shape[2]
        for wk, hk in sizes[1:]:
            rows = kaiser_weights(h0, hk) @ a.reshape(h0, w0 * c)  # (hk, w0 * c)
            rows = rows.reshape(hk, w0, c).transpose(1, 0, 2).reshape(w0, hk * c)
            level = (kaiser_weights(w0, wk) @ rows).reshape(wk, hk, c).transpose(1, 0, 2)
            out.append((np.ascontiguousarray(level, dtype=np.float32), np.ones((hk, wk), dtype=np.float32)))
    return [(m[..., 0], w) for m, w in out] if squeeze else out


def _pair_sums(a: np.ndarray) -> np.ndarray:
    """Sums over 2 x 2 texel blocks of an even-sized ``(H, W, C)`` array, ``(H/2, W/2, C)``, in row blocks."""
    h, w, c = a.shape
    out = np.empty((h // 2, w // 2, c), dtype=np.float32)

    def block(r0: int, r1: int) -> None:
        rows = a[2 * r0:2 * r1:2] + a[2 * r0 + 1:2 * r1:2]
        np.add(rows[:, 0::2], rows[:, 1::2], out=out[r0:r1])

    map_blocks(block, h // 2, 64)
    return out


def _bin_sums(a: np.ndarray, starts: np.ndarray, n: int, axis: int) -> np.ndarray:
    """Sums of ``a`` over the contiguous bins ``[starts[i], starts[i + 1])`` (the last to ``n``) along ``axis``.

    Bins of exactly two (the power-of-two case) add the even and odd slices; others difference a
    ``float64`` running sum. Both are the plain sum over the bin.
    """
    if len(starts) == n:
        return a
    if 2 * len(starts) == n and (starts == np.arange(0, n, 2)).all():
        if axis == 0:
            return a[0::2] + a[1::2]
        return a[:, 0::2] + a[:, 1::2]
    running = np.cumsum(a, axis=axis, dtype=np.float64)
    zero = np.zeros_like(running.take([0], axis=axis))
    running = np.concatenate([zero, running], axis=axis)
    ends = np.r_[starts[1:], n]
    return (running.take(ends, axis=axis) - running.take(starts, axis=axis)).astype(np.float32)


@dataclass
class NormalMips:
    """A normal map's mip chain.

    ``normals[k]``: ``(H_k, W_k, 3) float32`` unit vectors (the renormalised footprint means; level 0 is the
    input, normalised). ``mean_length[k]``: ``(H_k, W_k) float32`` in [0, 1], the length ``r`` of the
    footprint mean of the unit vectors before renormalising (1 at level 0).
    """

    normals: list[np.ndarray]
    mean_length: list[np.ndarray]


def normal_mips(normals: np.ndarray, levels: int | None = None, filter: str = "box",
                assume_unit: bool = False) -> NormalMips:
    """Mip chain of a tangent-space normal map in the vector domain.

    ``normals``: ``(H, W, 3)`` vectors (decoded, not ``0.5 n + 0.5``); normalised on entry (zero or non-finite
    vectors become (0, 0, 1)) unless ``assume_unit`` says they already are unit vectors (a bake's output).
    Each level: the footprint mean of the unit vectors, its length ``r``, and the mean renormalised. A zero
    mean (a footprint of zero vectors, such as a mesh bake's uncovered background, or of exactly opposite
    normals) stays zero, with ``r = 0``. With ``assume_unit``, zero vectors at level 0 stay zero and count as
    nothing in the means (they shorten ``r``).
    """
    n = np.asarray(normals, dtype=np.float32)
    if n.ndim != 3 or n.shape[2] != 3:
        raise OptionError(f"normals of shape {n.shape}: expected (H, W, 3)", "normals")
    unit = n if assume_unit else _normalise(n)
    sums = _footprint_sums(unit, levels, filter)
    out_n, out_r = [unit], [np.ones(unit.shape[:2], dtype=np.float32)]
    for total, weight in sums[1:]:
        length = _length(total)  # |sum| = weight |mean|: the direction needs no division
        out_r.append(np.minimum(length / weight, np.float32(1.0)))
        out_n.append(_normalise(total, length, fallback=(0.0, 0.0, 0.0)))
    return NormalMips(out_n, out_r)


UnitRows = Callable[[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]]
"""``(r0, r1) -> (x, y, z)``: level 0's unit vectors of rows ``r0:r1``, three ``(r1 - r0, W) float32`` arrays
the caller may overwrite, valid until its next call from the same thread (they may be that thread's
scratch arrays; :func:`bakekit.height.normal_rows` is one)."""
EmitRows = Callable[[int, int, int, np.ndarray, np.ndarray, np.ndarray], None]
"""``(k, r0, r1, x, y, z)``: rows ``r0:r1`` of level ``k`` are done, its unit vectors (renormalised footprint
means) as three ``(r1 - r0, W_k) float32`` arrays the receiver may overwrite."""
@dataclass(frozen=True)
class NormalRows:
    """Level 0 of a normal map given row block by row block: ``rows`` a :data:`UnitRows`, ``height x width``."""

    rows: UnitRows
    height: int
    width: int

    def whole(self, block_rows: int = 64) -> np.ndarray:
        """The whole ``(height, width, 3) float32`` array, filled block by block on the pool."""
        out = np.empty((self.height, self.width, 3), dtype=np.float32)

        def block(r0: int, r1: int) -> None:
            for c, plane in enumerate(self.rows(r0, r1)):
                out[r0:r1, :, c] = plane

        map_blocks(block, self.height, block_rows)
        return out


STREAM_LEVELS = 5
"""Levels a row block of :func:`box_normal_mips` finishes on its own: blocks of ``2^5 = 32`` level-0 rows."""


def is_power_of_two(n: int) -> bool:
    return n >= 1 and n & (n - 1) == 0


def streams(width: int, height: int, filter: str = "box") -> bool:
    """Whether :func:`box_normal_mips` builds this chain: the ``box`` filter on power-of-two sides, where
    every footprint is an aligned ``2^k`` block and sums of sums are footprint sums."""
    return filter == "box" and is_power_of_two(int(width)) and is_power_of_two(int(height))


def box_normal_mips(unit_rows: UnitRows, width: int, height: int, levels: int | None, emit: EmitRows,
                    lengths: bool = False) -> list[np.ndarray] | None:
    """The box-filtered normal mip chain of a power-of-two map, made row block by row block.

    The same chain as :func:`normal_mips` with ``assume_unit`` (the same sums, in the same order, so the same
    bits), without holding level 0 or any level's float vectors whole: each block of ``2^b`` level-0 rows
    (``b = min(5, levels - 1, log2 of the shorter side)``) takes its unit vectors from ``unit_rows``, sums
    them over 2 x 2 footprints (rows first, then columns) into level 1's sums, those into level 2's, and so
    on to level ``b``, renormalising each level's sums as it goes; the levels below ``b`` are built the same
    way from level ``b``'s sums once every block is done. Every level's sums are exact sums over its
    ``2^k`` footprint in level 0, accumulated hierarchically. Blocks run on the one pool
    (:func:`bakekit.parallel.map_blocks`); each is computed alone, so nothing depends on the thread count.

    Each level's rows go to ``emit`` as soon as they are done (level 0 first within a block). Zero sums (a
    footprint of zero vectors) give zero vectors. Returns, with ``lengths``, the mean lengths ``r``
    ``[(H_k, W_k) float32]`` (1 at level 0) as :attr:`NormalMips.mean_length`; else None.
    """
    width, height = int(width), int(height)
    if not streams(width, height):
        raise OptionError(f"{width}x{height}: the streamed chain needs power-of-two sides", "width, height")
    sizes = level_sizes(width, height, levels)
    b = min(STREAM_LEVELS, len(sizes) - 1, min(width, height).bit_length() - 1)
    block_rows = 1 << b
    wb, hb = sizes[b]
    tail = np.empty((3, hb, wb), dtype=np.float32) if len(sizes) > b + 1 else None
    means = [np.ones((height, width), dtype=np.float32)] + [np.empty((hk, wk), dtype=np.float32)
                                                            for wk, hk in sizes[1:]] if lengths else None

    def level_done(k: int, r0: int, r1: int, sums: tuple[np.ndarray, ...]) -> None:
        length = _plane_length(sums)
        if means is not None:
            np.minimum(length / np.float32((width // sizes[k][0]) * (height // sizes[k][1])), np.float32(1.0),
                       out=means[k][r0:r1])
        emit(k, r0, r1, *_plane_normalise(sums, length))

    def block(r0: int, r1: int) -> None:
        planes = unit_rows(r0, r1)
        sums = _level1_sums(planes) if b else None
        if b == 0 and tail is not None:  # a side of 1: the later levels sum level 0 itself
            for c in range(3):
                tail[c, r0:r1] = planes[c]
        emit(0, r0, r1, *planes)
        for k in range(1, b + 1):
            if k < b:
                next_sums = tuple(_pair_plane(p, True, True) for p in sums)
            elif tail is not None:
                for c in range(3):
                    tail[c, r0 >> b:r1 >> b] = sums[c]
            level_done(k, r0 >> k, r1 >> k, sums)
            if k < b:
                sums = next_sums

    map_blocks(block, height, block_rows)
    if tail is not None:
        sums = tuple(tail)
        for k in range(b + 1, len(sizes)):
            (wp, hp), (wk, hk) = sizes[k - 1], sizes[k]
            sums = tuple(_pair_plane(p, hk < hp, wk < wp) for p in sums)
            level_done(k, 0, hk, sums)
    return means


_scratch = threading.local()


def _level1_sums(planes: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """:func:`_pair_plane` of level 0's three planes over 2 x 2, into this thread's scratch arrays (the largest
    per-block temporaries, reused rather than allocated for every block; valid until the thread's next call)."""
    rows, cols = planes[0].shape
    key = (rows, cols)
    if getattr(_scratch, "key", None) != key:
        _scratch.key = key
        _scratch.rows = [np.empty((rows // 2, cols), dtype=np.float32) for _ in range(3)]
        _scratch.sums = [np.empty((rows // 2, cols // 2), dtype=np.float32) for _ in range(3)]
    for p, pair, total in zip(planes, _scratch.rows, _scratch.sums):
        np.add(p[0::2], p[1::2], out=pair)
        np.add(pair[:, 0::2], pair[:, 1::2], out=total)
    return tuple(_scratch.sums)


def _pair_plane(a: np.ndarray, rows: bool, cols: bool) -> np.ndarray:
    """Sums over pairs of rows and/or columns of a ``(H, W)`` plane: rows first, then columns, as
    :func:`_pair_sums` and :func:`_bin_sums` add them."""
    if rows:
        a = a[0::2] + a[1::2]
    if cols:
        a = a[:, 0::2] + a[:, 1::2]
    return a


def _plane_length(v: tuple[np.ndarray, ...]) -> np.ndarray:
    """``|v|`` of vectors held as three planes, computed as :func:`_length` does."""
    length = v[0] * v[0]
    length += v[1] * v[1]
    length += v[2] * v[2]
    return np.sqrt(length, out=length)


def _plane_normalise(v: tuple[np.ndarray, ...], length: np.ndarray) -> tuple[np.ndarray, ...]:
    """``v / |v|`` per plane (fresh arrays), zero where ``|v|`` is zero or not finite, as :func:`_normalise`
    with the zero fallback."""
    ok = np.isfinite(length) & (length > 0)
    whole = bool(ok.all())
    divisor = length if whole else np.where(ok, length, np.float32(1.0))
    out = tuple(p / divisor for p in v)
    if not whole:
        for p in out:
            p[~ok] = 0.0
    return out


def _length(v: np.ndarray) -> np.ndarray:
    """``|v|`` of ``(H, W, 3) float32`` vectors, ``(H, W) float32``."""
    length = v[..., 0] * v[..., 0]
    length += v[..., 1] * v[..., 1]
    length += v[..., 2] * v[..., 2]
    return np.sqrt(length, out=length)


def _normalise(v: np.ndarray, length: np.ndarray | None = None,
               fallback: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Unit vectors along ``v`` ``(H, W, 3) float32``; zero or non-finite vectors become ``fallback``."""
    if length is None:
        length = _length(v)
    ok = np.isfinite(length) & (length > 0)
    out = v / np.where(ok, length, np.float32(1.0))[..., None]
    if not ok.all():
        out[~ok] = fallback
    return out.astype(np.float32, copy=False)


def color_mips(image: np.ndarray, levels: int | None = None, filter: str = "box") -> list[np.ndarray]:
    """Mip chain of linear colour or radiance ``(H, W, C)``: the filtered footprint means, ``float32``.

    The input must be linear (decode sRGB first: averaging encoded values darkens). Kaiser's negative lobes
    can undershoot near sharp edges; results clamp at 0.
    """
    means = filtered_means(image, levels, filter)
    if filter == "kaiser":
        means = [means[0]] + [np.maximum(m, 0.0) for m in means[1:]]
    return means


def vmf_kappa(mean_length: np.ndarray) -> np.ndarray:
    """The vMF concentration fitted to a mean length ``r`` in [0, 1]: ``(3 r - r^3) / (1 - r^2)``, ``float64``.

    ``r = 1`` gives ``inf`` (no spread); ``r = 0`` gives 0.
    """
    r = np.clip(np.asarray(mean_length, dtype=np.float64), 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(r >= 1.0, np.inf, (3.0 * r - r ** 3) / (1.0 - r * r))


def added_alpha_squared(mean_length: np.ndarray, model: str = "vmf") -> np.ndarray:
    """The term added to ``alpha^2`` for a mean length ``r``: ``2 / kappa`` (vmf) or ``(1 - r) / r`` (toksvig).

    ``(...) float64``, 0 where ``r = 1``, ``inf`` where ``r = 0``.
    """
    check_variance(model)
    r = np.clip(np.asarray(mean_length, dtype=np.float64), 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        if model == "vmf":
            return np.where(r >= 1.0, 0.0, 2.0 / vmf_kappa(r))
        return np.where(r >= 1.0, 0.0, (1.0 - r) / r)


def roughness_mips(mean_length: list[np.ndarray], roughness: float | np.ndarray = 0.5, model: str = "vmf",
                   filter: str = "box") -> list[np.ndarray]:
    """Per-level perceptual GGX roughness with the normals' lost spread folded in.

    ``mean_length``: :attr:`NormalMips.mean_length`. ``roughness``: the base perceptual roughness in [0, 1],
    a constant or an ``(H, W)`` map the size of level 0 (filtered like colour, in the ``alpha^2`` domain).
    Returns ``[(H_k, W_k) float32]`` of ``sqrt(alpha')`` with ``alpha'^2 = min(1, alpha^2 + added)``.
    """
    check_variance(model)
    h0, w0 = mean_length[0].shape
    if np.ndim(roughness) == 0:
        r = float(roughness)
        if not 0.0 <= r <= 1.0:
            raise OptionError(f"{roughness!r} is not in [0, 1]", "roughness")
        base = [np.float64((r * r) ** 2)] * len(mean_length)  # one alpha^2 for every texel
    else:
        rmap = np.asarray(roughness, dtype=np.float32)
        if rmap.shape != (h0, w0):
            raise OptionError(f"roughness map of shape {rmap.shape}: expected {(h0, w0)}", "roughness")
        if not np.isfinite(rmap).all() or rmap.min() < 0 or rmap.max() > 1:
            raise OptionError("roughness map values must be finite and in [0, 1]", "roughness")
        base = [np.clip(m, 0.0, 1.0).astype(np.float64)
                for m in filtered_means(rmap.astype(np.float64) ** 4, len(mean_length), filter)]
    out = []
    for alpha2, r in zip(base, mean_length):
        level = np.empty(r.shape, dtype=np.float32)

        def rows(r0: int, r1: int, alpha2=alpha2, r=r, level=level) -> None:
            # per texel, so row blocks give the whole array's values (and a 4096² level no float64 copies)
            a = alpha2 if np.ndim(alpha2) == 0 else alpha2[r0:r1]
            a2 = np.minimum(1.0, a + added_alpha_squared(r[r0:r1], model))
            level[r0:r1] = np.sqrt(np.sqrt(a2))

        map_blocks(rows, r.shape[0], 128)
        out.append(level)
    return out
