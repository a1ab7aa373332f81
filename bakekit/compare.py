"""Compare two normal maps, two images or two cube-map folders: the figures a CI regression check needs.

Normal maps (CONVENTIONS.md §2) are decoded per their encoding: integer files (8/16-bit) and half/float
files hold ``0.5 n + 0.5``; ``signed`` float files hold n as it is; two-channel (``rg``) maps get z rebuilt
as ``sqrt(max(0, 1 - x^2 - y^2))``; a ``y_down`` (DirectX) map has y negated back. The per-texel figure
is the angle between the two decoded vectors, ``atan2(|a x b|, a . b)`` in degrees: it needs no
normalisation (it is the angle a consumer sees after ``normalize``) and it is accurate for tiny angles.
Where one vector is zero or not finite the angle is defined as 180° (and counted), where both are, 0°:
never NaN.

Images (colour or HDR) give the largest absolute difference, the RMSE over every channel, the PSNR
``20 log10(peak / RMSE)`` (peak 1 for integer files, whose values read as [0, 1], and ``max |A|`` for
float files) and the relative error ``sqrt(sum (a - b)^2 / sum a^2)``, A being the reference.

Cube maps are two folders of six faces (``posx negx posy negy posz negz`` plus an extension, or the files
named in a ``cubemap.json`` manifest), compared face by face in the order of CONVENTIONS.md §4.

The library never prints: :func:`compare_paths` returns a :class:`~bakekit.summary.BakeSummary` whose
``stats`` hold the figures and, when thresholds were given, ``verdict`` (``"pass"``/``"fail"``) and
``failures`` (one sentence each). The command line turns a failed verdict into exit status 1.
"""
from __future__ import annotations

import json
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .conventions import CUBE_FACE_NAMES, CUBE_FACES
from .errors import InputError, OptionError
from .io.images import DEFAULT_MAX_PIXELS, read_image, write_image
from .io.paths import check_outputs, check_readable_file
from .progress import report
from .summary import BakeSummary
from .parallel import map_blocks

KINDS = ("auto", "normal", "image", "cube")
SIDES = ("both", "a", "b")
CHANNEL_MODES = ("auto", "rgb", "rg")
ZERO_LENGTH = 1e-6
"""A decoded vector shorter than this is "no vector" (a zero texel of a signed map, say)."""

UNIT_TOLERANCE = 0.1
UNIT_FRACTION = 0.9
"""``kind="auto"`` calls a file a normal map when at least 90 % of its texels decode to vectors whose
length is within 0.1 of 1 (8-bit quantisation moves the length by < 0.01)."""

COVERAGE_FULL = 1.0 - 1.0 / 510.0
"""``coverage`` keeps texels whose coverage is 1 at 8 or 16 bits (>= 1 - half an 8-bit step)."""
MASK_THRESHOLD = 0.5
"""``mask`` keeps texels whose mask value (first channel) is at least 0.5."""

THRESHOLDS = {
    # key: (stat it tests, the option, what it measures, unit)
    "max_mean_deg": ("mean_deg", "--max-mean-deg", "mean angular error", "°"),
    "max_p95_deg": ("p95_deg", "--max-p95-deg", "95th-percentile angular error", "°"),
    "max_deg": ("max_deg", "--max-deg", "largest angular error", "°"),
    "max_rmse": ("rmse", "--max-rmse", "RMSE", ""),
    "max_abs": ("max_abs", "--max-abs", "largest absolute difference", ""),
    "max_rel": ("rel_error", "--max-rel", "relative error", ""),
    "min_psnr": ("psnr_db", "--min-psnr", "PSNR", " dB"),
}
NORMAL_THRESHOLDS = ("max_mean_deg", "max_p95_deg", "max_deg")
IMAGE_THRESHOLDS = ("max_rmse", "max_abs", "max_rel", "min_psnr")

# A perceptually ordered ramp (close to matplotlib's "inferno"): black-purple-red-orange-pale yellow.
# Excluded texels (outside the mask) are drawn mid-grey, a colour the ramp never takes.
HEATMAP_RAMP = np.array(
    [[0.0015, 0.0005, 0.0139], [0.2582, 0.0386, 0.4065], [0.5783, 0.1480, 0.4044],
     [0.8651, 0.3165, 0.2261], [0.9876, 0.6453, 0.0399], [0.9884, 0.9984, 0.6449]],
    dtype=np.float32,
)
HEATMAP_EXCLUDED = np.array([0.5, 0.5, 0.5], dtype=np.float32)

_BLOCK_ROWS = 8


# ---------------------------------------------------------------------------------------------------
# Reading: native sample types, so two 4096^2 8-bit maps take 100 MB, not 400 MB of float32
# ---------------------------------------------------------------------------------------------------
@dataclass
class Raster:
    """Pixels as stored: ``(H, W, C)`` ``uint8``/``uint16`` (``scale`` = 1/max), ``float16`` (half files)
    or ``float32`` (scale 1)."""

    pixels: np.ndarray
    depth: str
    channel_names: tuple[str, ...]
    path: Path

    @property
    def scale(self) -> float:
        return {np.dtype(np.uint8): 1 / 255, np.dtype(np.uint16): 1 / 65535}.get(self.pixels.dtype, 1.0)

    @property
    def is_integer(self) -> bool:
        return self.pixels.dtype in (np.uint8, np.uint16)

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.pixels.shape

    def block(self, r0: int, r1: int, channels: slice | list = slice(None)) -> np.ndarray:
        """Rows ``r0:r1`` as ``(rows, W, C') float32`` in [0, 1] (integer files) or as stored."""
        px = self.pixels[r0:r1][..., channels]
        out = px.astype(np.float32)
        if self.is_integer:
            out *= np.float32(self.scale)
        return out


def read_raster(path: str | os.PathLike, max_pixels: int = DEFAULT_MAX_PIXELS) -> Raster:
    """Read ``path`` keeping 8- and 16-bit samples as integers and half as float16 (everything else float32).

    :func:`bakekit.io.images.read_image` with ``native=True``: the same checks (missing, empty, truncated,
    unreadable, a header over ``max_pixels`` refused before allocating), in the type the file stores:
    comparing two 4096^2 PNGs this way reads each twice as fast and in a quarter of the memory.
    """
    image = read_image(path, max_pixels=max_pixels, native=True)
    return Raster(image.pixels, image.depth, image.channel_names, image.path)


def _row_blocks(height: int, rows: int = _BLOCK_ROWS) -> list[tuple[int, int]]:
    return [(r0, min(height, r0 + rows)) for r0 in range(0, height, rows)]


def _read_pair(path_a, path_b, max_pixels) -> tuple[Raster, Raster]:
    with ThreadPoolExecutor(2) as pool:  # PNG and EXR decoding release the GIL: read both at once
        fa = pool.submit(read_raster, path_a, max_pixels)
        fb = pool.submit(read_raster, path_b, max_pixels)
        return fa.result(), fb.result()


# ---------------------------------------------------------------------------------------------------
# Normal maps: decoding and the angle between two vector fields
# ---------------------------------------------------------------------------------------------------
def decode_normals(pixels: np.ndarray, signed: bool = False, y_down: bool = False) -> np.ndarray:
    """Pixel values ``(..., 2 or 3)`` in [0, 1] (or raw if ``signed``) to vectors ``(..., 3) float32`` (§2).

    ``2 p - 1`` (or p); two channels get ``z = sqrt(max(0, 1 - x^2 - y^2))``; ``y_down`` negates y so
    the result is in the Y+ (OpenGL) frame. The vectors are not normalised (angles do not need it).
    """
    p = np.asarray(pixels, dtype=np.float32)
    if signed:
        v = np.array(p, dtype=np.float32, copy=True)
    else:
        v = p * np.float32(2.0)
        v -= np.float32(1.0)
    if v.shape[-1] == 2:
        z = np.float32(1.0) - v[..., 0] * v[..., 0] - v[..., 1] * v[..., 1]
        np.maximum(z, 0, out=z)
        np.sqrt(z, out=z)
        v = np.concatenate([v, z[..., None]], axis=-1)
    if y_down:
        v[..., 1] *= np.float32(-1.0)
    return v


def angle_between_deg(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None,
                      ordinary: bool = False) -> np.ndarray:
    """Angle in degrees between vectors ``a`` and ``b`` ``(..., 3)``, any length: ``(...) float32``.

    ``atan2(|a x b|, a . b)``, exact for tiny angles. Where exactly one of the two is shorter than
    :data:`ZERO_LENGTH` or not finite the angle is 180°; where both are, 0°. Never NaN.
    ``ordinary=True`` skips those checks, for vectors known finite and far from zero (decoded 8/16-bit
    ``rgb``: ``2 q / max - 1`` is never 0 since max is odd, so each vector is at least 1/max long).
    """
    a = np.asarray(a, dtype=np.float32)
    b = np.asarray(b, dtype=np.float32)
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    with np.errstate(invalid="ignore", over="ignore"):
        cx = ay * bz
        cx -= az * by
        cy = az * bx
        cy -= ax * bz
        cz = ax * by
        cz -= ay * bx
        cx *= cx
        cy *= cy
        cz *= cz
        cx += cy
        cx += cz
        np.sqrt(cx, out=cx)
        dot = ax * bx
        dot += ay * by
        dot += az * bz
        if out is None:
            out = np.empty(dot.shape, dtype=np.float32)
        np.arctan2(cx, dot, out=out)
        out *= np.float32(180.0 / math.pi)
        if ordinary:
            return out
        la = ax * ax
        la += ay * ay
        la += az * az
        lb = bx * bx
        lb += by * by
        lb += bz * bz
        z2 = ZERO_LENGTH**2
        if out.size == 0:
            return out
        # fast check (NaN propagates through min, max and sum): is every texel an ordinary pair?
        if (z2 <= float(la.min()) and float(la.max()) < math.inf and z2 <= float(lb.min())
                and float(lb.max()) < math.inf and math.isfinite(float(out.sum()))):
            return out
        a_none = ~((la >= z2) & (la < np.inf))
        b_none = ~((lb >= z2) & (lb < np.inf))
        special = a_none | b_none | ~np.isfinite(out)
        out[special] = np.where(a_none[special] & b_none[special], 0.0, 180.0)
    return out


class _Scratch(threading.local):
    """Per-thread work arrays, allocated once: fresh 100+ kB temporaries per block cost more in page
    faults than the arithmetic (measured: 80 us to convert a block channel into a new array, 19 us into
    an existing one)."""

    def get(self, count: int, n: int) -> list[np.ndarray]:
        bufs = getattr(self, "bufs", None)
        if bufs is None or len(bufs) < count or bufs[0].size < n:
            self.bufs = bufs = [np.empty(n, dtype=np.float32) for _ in range(count)]
        return [b[:n] for b in bufs[:count]]


_SCRATCH = _Scratch()


def _angles_into(a: Raster, b: Raster, r0: int, r1: int, ia: list[int], ib: list[int],
                 signed: tuple[bool, bool], y_down: tuple[bool, bool], out: np.ndarray,
                 negative: list[bool]) -> None:
    """Angles of rows ``r0:r1`` of two normal maps into ``out`` (flat, contiguous), in scratch arrays.

    Vectors are decoded per file (§2): integer files as ``M v = 2 q - M`` (M = 255 or 65535: the
    angle does not depend on length, and these are exact in float32), half/float files as ``2 p - 1``,
    or as stored when ``signed``; two-channel maps get ``z = sqrt(max(0, S^2 - x^2 - y^2))`` (S = M or
    1); ``y_down`` negates y. Then ``atan2(|a x b|, a . b)`` in degrees. The special cases of
    :func:`angle_between_deg` (zero or non-finite vectors) are checked only where they can occur: a
    decoded 8/16-bit rgb vector is never zero (M is odd) and always finite. ``negative[k]`` is set when
    an unsigned float file holds a value below -1e-3, which its encoding cannot hold.
    """
    n = out.size
    ax, ay, az, bx, by, bz, c, t, u = _SCRATCH.get(9, n)
    checked = False
    for k, (r, idx, planes) in enumerate(((a, ia, (ax, ay, az)), (b, ib, (bx, by, bz)))):
        px = r.pixels[r0:r1]
        shape = px.shape[:2]
        if r.is_integer:
            m = np.float32(255 if r.pixels.dtype == np.uint8 else 65535)
            for ch, plane in zip(idx, planes):
                np.multiply(px[..., ch], np.float32(2.0), out=plane.reshape(shape), dtype=np.float32)
                plane -= m
        else:
            m = np.float32(1.0)
            for ch, plane in zip(idx, planes):
                np.copyto(plane.reshape(shape), px[..., ch], casting="unsafe")
                if not signed[k]:
                    if not negative[k] and float(plane.min()) < -1e-3:
                        negative[k] = True
                    plane *= np.float32(2.0)
                    plane -= m
            checked = True
        if len(idx) == 2:  # rg: rebuild z
            x, y, z = planes
            np.multiply(x, x, out=z)
            z += y * y
            np.subtract(m * m, z, out=z)
            np.maximum(z, 0, out=z)
            np.sqrt(z, out=z)
            checked = True
        if y_down[k]:
            np.negative(planes[1], out=planes[1])
    with np.errstate(invalid="ignore", over="ignore"):
        np.multiply(ay, bz, out=t)
        np.multiply(az, by, out=u)
        t -= u
        np.multiply(t, t, out=c)
        np.multiply(az, bx, out=t)
        np.multiply(ax, bz, out=u)
        t -= u
        t *= t
        c += t
        np.multiply(ax, by, out=t)
        np.multiply(ay, bx, out=u)
        t -= u
        t *= t
        c += t
        np.sqrt(c, out=c)
        np.multiply(ax, bx, out=t)
        np.multiply(ay, by, out=u)
        t += u
        np.multiply(az, bz, out=u)
        t += u
        np.arctan2(c, t, out=out)
        out *= np.float32(180.0 / math.pi)
        if not checked:
            return
        # lengths squared, relative to each file's scale, for the zero / non-finite cases
        np.multiply(ax, ax, out=t)
        t += ay * ay
        t += az * az
        np.multiply(bx, bx, out=u)
        u += by * by
        u += bz * bz
    sa = 1.0 if not a.is_integer else (255.0 if a.pixels.dtype == np.uint8 else 65535.0)
    sb = 1.0 if not b.is_integer else (255.0 if b.pixels.dtype == np.uint8 else 65535.0)
    za, zb = (ZERO_LENGTH * sa) ** 2, (ZERO_LENGTH * sb) ** 2
    if (za <= float(t.min()) and float(t.max()) < math.inf and zb <= float(u.min())
            and float(u.max()) < math.inf and math.isfinite(float(out.sum()))):
        return
    a_none = ~((t >= za) & (t < np.inf))
    b_none = ~((u >= zb) & (u < np.inf))
    special = a_none | b_none | ~np.isfinite(out)
    out[special] = np.where(a_none[special] & b_none[special], 0.0, 180.0)


def _channels_for(r: Raster, mode: str, who: str) -> tuple[int, list[int]]:
    c = r.shape[2]
    if mode not in CHANNEL_MODES:
        raise OptionError(f"unknown channel mode {mode!r}; valid: {', '.join(CHANNEL_MODES)}", "--channels")
    if c < 2:
        raise InputError(f"{r.path}: has {c} channel; a normal map has 3 (rgb) or 2 (rg) channels")
    if mode == "rg" or (mode == "auto" and c == 2):
        return 2, [0, 1]
    if c < 3:
        raise InputError(f"{r.path}: has {c} channels; --channels rgb needs 3 ({who})")
    return 3, [0, 1, 2]


def _check_signed(r: Raster, signed: bool, who: str) -> None:
    if signed and r.is_integer:
        raise InputError(
            f"{r.path}: is a {r.depth}-bit integer file, which cannot hold signed vectors; "
            f"--signed is for half/float EXR ({who})"
        )


def normal_angle_map(a: Raster, b: Raster, *, signed=(False, False), y_down=(False, False),
                     channels: str = "auto", progress=None) -> tuple[np.ndarray, dict]:
    """Per-texel angular error ``(H, W) float32`` in degrees between two decoded normal maps, and notes.

    ``signed`` and ``y_down`` are per file ``(a, b)``. Raises :class:`InputError` for sizes that differ,
    too few channels, ``signed`` on an integer file, or a [0, 1]-encoded float file holding negative
    values (which only a signed map can hold).
    """
    _check_same_size(a, b)
    _check_signed(a, signed[0], "A")
    _check_signed(b, signed[1], "B")
    ca, ia = _channels_for(a, channels, "A")
    cb, ib = _channels_for(b, channels, "B")
    h, w, _ = a.shape
    err = np.empty((h, w), dtype=np.float32)
    negative = [False, False]

    def block(r0, r1):
        _angles_into(a, b, r0, r1, ia, ib, signed, y_down, err[r0:r1].reshape(-1), negative)

    blocks = _row_blocks(h)
    index = {blk: i for i, blk in enumerate(blocks)}
    sums = np.zeros((len(blocks), 4), dtype=np.float64)  # sum, sum of squares, max, count >= 180

    def block_and_sums(r0, r1):
        block(r0, r1)  # then the figures of the block while it is in cache
        e = err[r0:r1].reshape(-1)
        (sq,) = _SCRATCH.get(1, e.size)
        np.multiply(e, e, out=sq)
        sums[index[(r0, r1)]] = (e.sum(dtype=np.float64), sq.sum(dtype=np.float64), e.max(),
                                 np.count_nonzero(e >= 180.0))

    map_blocks(block_and_sums, blocks, progress=progress)
    for k, r in enumerate((a, b)):
        if negative[k]:
            raise InputError(
                f"{r.path}: holds negative values, so it is not 0.5 n + 0.5 encoded; "
                f"pass --signed-{'a' if k == 0 else 'b'} (or --signed) if it stores raw vectors"
            )
    notes = {"channels_a": "rg" if ca == 2 else "rgb", "channels_b": "rg" if cb == 2 else "rgb",
             "_sums": sums.sum(axis=0)[[0, 1]].tolist() + [float(sums[:, 2].max()), int(sums[:, 3].sum())]}
    return err, notes


def percentile_linear(values: np.ndarray, q: float, overwrite: bool = False) -> float:
    """The ``q``-th percentile of ``values`` (1-D), numpy's default linear interpolation, by partition.

    ``overwrite=True`` partitions ``values`` in place (no copy; its order is lost)."""
    n = values.size
    if n == 0:
        return 0.0
    h = (q / 100.0) * (n - 1)
    lo = int(math.floor(h))
    hi = min(lo + 1, n - 1)
    if overwrite:
        values.partition(lo)
        part = values
    else:
        part = np.partition(values, lo)
    v_lo = float(part[lo])
    v_hi = float(part[lo + 1:].min()) if hi != lo else v_lo
    return v_lo + (h - lo) * (v_hi - v_lo)


def angle_stats(err: np.ndarray, keep: np.ndarray | None = None, sums: list | None = None,
                overwrite: bool = False) -> dict:
    """``mean_deg``, ``p95_deg``, ``max_deg``, ``rms_deg`` and ``texels`` of an angle map over ``keep``.

    ``sums``: ``[sum, sum of squares, max, count >= 180]`` of the whole map, already known (used when
    ``keep`` is None, so only the percentile needs another pass). ``overwrite``: ``err`` may be
    reordered (when nothing needs the map afterwards).
    """
    values = err.reshape(-1) if keep is None else err[keep]
    n = int(values.size)
    if n == 0:
        return {"texels": 0, "mean_deg": 0.0, "p95_deg": 0.0, "max_deg": 0.0, "rms_deg": 0.0,
                "degenerate_texels": 0}
    if sums is None or keep is not None:
        total = float(values.sum(dtype=np.float64))
        total_sq = float(np.einsum("i,i->", values, values, dtype=np.float64))
        largest = float(values.max())
        degenerate = int(np.count_nonzero(values >= 180.0))
    else:
        total, total_sq, largest, degenerate = sums
    return {
        "texels": n,
        "mean_deg": round(total / n, 6),
        "p95_deg": round(percentile_linear(values, 95.0, overwrite=overwrite or keep is not None), 6),
        "max_deg": round(float(largest), 6),
        "rms_deg": round(math.sqrt(max(total_sq, 0.0) / n), 6),
        "degenerate_texels": int(degenerate),
    }


# ---------------------------------------------------------------------------------------------------
# Images
# ---------------------------------------------------------------------------------------------------
def image_difference(a: Raster, b: Raster, progress=None) -> tuple[np.ndarray, dict]:
    """Per-texel largest absolute channel difference ``(H, W) float32`` and the sums the figures need.

    Values compare as read: [0, 1] for integer files, as stored for float files. A texel where either
    file holds a non-finite sample gets the difference 1e30 (counted in ``nonfinite``), so a threshold
    catches it and nothing is NaN; the sums skip such samples.
    """
    _check_same_size(a, b)
    if a.shape[2] != b.shape[2]:
        raise InputError(
            f"{a.path} has {a.shape[2]} channels ({','.join(a.channel_names)}), {b.path} has {b.shape[2]} "
            f"({','.join(b.channel_names)}): channels differ"
        )
    h, w, c = a.shape
    diff = np.empty((h, w), dtype=np.float32)
    blocks = _row_blocks(h)
    sums = np.zeros((len(blocks), 4), dtype=np.float64)  # sum d^2, sum a^2, max |a|, nonfinite
    index = {blk: i for i, blk in enumerate(blocks)}

    same_integer = a.is_integer and b.is_integer and a.pixels.dtype == b.pixels.dtype

    def integer_block(r0, r1):
        # integer samples in scratch float32 arrays (exact differences), nothing non-finite to look for
        qa, qb = a.pixels[r0:r1], b.pixels[r0:r1]
        d, sq = _SCRATCH.get(2, qa.size)
        d = d.reshape(qa.shape)
        sq = sq.reshape(qa.shape)
        np.subtract(qa, qb, out=d, dtype=np.float32)
        np.multiply(d, d, out=sq)
        i = index[(r0, r1)]
        sums[i, 0] = float(sq.sum(dtype=np.float64)) * a.scale**2
        np.multiply(qa, qa, out=sq, dtype=np.float32)
        sums[i, 1] = float(sq.sum(dtype=np.float64)) * a.scale**2
        sums[i, 2] = float(qa.max()) * a.scale
        np.abs(d, out=d)
        _channel_max(d, diff[r0:r1])
        diff[r0:r1] *= np.float32(a.scale)

    def block(r0, r1):
        if same_integer:
            return integer_block(r0, r1)
        pa = a.block(r0, r1)
        pb = b.block(r0, r1)
        d = pa - pb
        np.abs(d, out=d)
        bad = ~np.isfinite(d)
        if bad.any():  # the same NaN or the same infinity in both files is no difference
            bad &= ~((pa == pb) | (np.isnan(pa) & np.isnan(pb)))
            d[~np.isfinite(d) & ~bad] = 0.0
        nbad = int(np.count_nonzero(bad))
        if nbad:
            d[bad] = np.float32(1e30)
        i = index[(r0, r1)]
        ok_d = np.where(bad, 0, d) if nbad else d
        sums[i, 0] = np.einsum("ijk,ijk->", ok_d, ok_d, dtype=np.float64)
        fa = np.where(np.isfinite(pa), pa, 0) if nbad else pa
        sums[i, 1] = np.einsum("ijk,ijk->", fa, fa, dtype=np.float64)
        sums[i, 2] = float(np.abs(fa).max())
        sums[i, 3] = nbad
        _channel_max(d, diff[r0:r1])

    map_blocks(block, blocks, progress=progress)
    return diff, {"sum_d2": sums[:, 0], "sum_a2": sums[:, 1], "max_a": float(sums[:, 2].max()),
                  "nonfinite": int(sums[:, 3].sum()), "channels": c}


def _channel_max(d: np.ndarray, out: np.ndarray) -> None:
    """``out = d.max(axis=2)`` for ``(rows, W, C)``, channel by channel (numpy's reduction over a
    3-long last axis is 40x slower than elementwise maxima)."""
    np.copyto(out, d[..., 0])
    for ch in range(1, d.shape[2]):
        np.maximum(out, d[..., ch], out=out)


def image_stats(a: Raster, b: Raster, diff: np.ndarray, sums: dict, keep: np.ndarray | None = None) -> dict:
    """``max_abs``, ``rmse``, ``psnr_db`` (None when identical), ``rel_error``, ``peak`` over ``keep``."""
    c = sums["channels"]
    if keep is None:
        n = diff.size
        sum_d2 = float(sums["sum_d2"].sum())
        sum_a2 = float(sums["sum_a2"].sum())
        max_abs = float(diff.max()) if diff.size else 0.0
    else:
        # restricted: recompute the sums on the kept texels only (a mask is the unusual case)
        ka = a.pixels[keep].astype(np.float32) * np.float32(a.scale)
        kb = b.pixels[keep].astype(np.float32) * np.float32(b.scale)
        d = np.nan_to_num(ka - kb, nan=0.0, posinf=0.0, neginf=0.0)
        n = int(np.count_nonzero(keep))
        sum_d2 = float(np.einsum("ij,ij->", d, d, dtype=np.float64))
        fa = np.nan_to_num(ka, nan=0.0, posinf=0.0, neginf=0.0)
        sum_a2 = float(np.einsum("ij,ij->", fa, fa, dtype=np.float64))
        max_abs = float(diff[keep].max()) if n else 0.0
    samples = n * c
    rmse = math.sqrt(sum_d2 / samples) if samples else 0.0
    peak = 1.0 if (a.is_integer and b.is_integer) else max(sums["max_a"], 1e-30)
    psnr = None if rmse == 0.0 else 20.0 * math.log10(peak / rmse)
    rel = 0.0 if sum_d2 == 0.0 else (math.sqrt(sum_d2 / sum_a2) if sum_a2 > 0 else None)
    return {
        "texels": int(n),
        "max_abs": round(max_abs, 9),
        "rmse": round(rmse, 9),
        "psnr_db": None if psnr is None else round(psnr, 4),
        "rel_error": None if rel is None else round(rel, 9),
        "peak": peak,
        "nonfinite_samples": sums["nonfinite"],
    }


# ---------------------------------------------------------------------------------------------------
# Masks, guesses, sizes
# ---------------------------------------------------------------------------------------------------
def _check_same_size(a: Raster, b: Raster) -> None:
    (ha, wa, _), (hb, wb, _) = a.shape, b.shape
    if (ha, wa) != (hb, wb):
        raise InputError(f"{a.path} is {wa}x{ha}, {b.path} is {wb}x{hb}: sizes differ")


def load_keep_mask(mask=None, coverage=None, shape=None, max_pixels=DEFAULT_MAX_PIXELS) -> tuple[np.ndarray | None, list[str]]:
    """The texels to count ``(H, W) bool`` (None: all) from a ``mask`` and/or a ``coverage`` image.

    ``mask``: first channel >= 0.5. ``coverage``: first channel = 1 (fully covered, not padding nor a
    partly covered edge texel). Both: their intersection. Each must be ``shape``'s size.
    """
    keep = None
    inputs = []
    for path, option, threshold in ((mask, "--mask", MASK_THRESHOLD), (coverage, "--coverage", COVERAGE_FULL)):
        if path is None:
            continue
        r = read_raster(path, max_pixels)
        h, w, _ = r.shape
        if (h, w) != tuple(shape[:2]):
            raise InputError(f"{r.path} ({option}) is {w}x{h}, the images are {shape[1]}x{shape[0]}: sizes differ")
        first = r.pixels[..., 0]
        limit = threshold if not r.is_integer else math.ceil(threshold * (1 / r.scale) - 1e-9)
        k = first >= limit
        keep = k if keep is None else keep & k
        inputs.append(str(path))
    if keep is not None and not keep.any():
        raise InputError(f"{', '.join(inputs)}: the mask keeps no texels")
    return keep, inputs


def looks_like_normal_map(r: Raster, signed: bool = False) -> bool:
    """The :data:`UNIT_FRACTION` guess: do most texels decode (``2 p - 1``, or raw) to unit vectors?

    Looks at up to 65536 texels spread over the image; one-channel images are never normal maps,
    two-channel images always are (an ``rg`` map). A float file with negative values is read signed.
    """
    c = r.shape[2]
    if c < 2:
        return False
    if c == 2:
        return True
    h, w, _ = r.shape
    step = max(1, int(math.sqrt(h * w / 65536)))
    sample = r.pixels[::step, ::step, :3].astype(np.float32) * np.float32(r.scale)
    if not r.is_integer and (sample < -1e-3).any():
        signed = True
    v = sample if signed else sample * 2 - 1
    length = np.sqrt(np.einsum("...i,...i->...", v, v))
    return bool(np.mean(np.abs(length - 1) <= UNIT_TOLERANCE) >= UNIT_FRACTION)


def _sides(value, option: str) -> tuple[bool, bool]:
    """``None``/``False`` -> neither, ``True``/``"both"`` -> both, ``"a"``/``"b"`` -> that file only."""
    if value in (None, False, "none"):
        return False, False
    if value in (True, "both"):
        return True, True
    if value == "a":
        return True, False
    if value == "b":
        return False, True
    raise OptionError(f"{value!r} is not one of both, a, b", option)


# ---------------------------------------------------------------------------------------------------
# Heat maps
# ---------------------------------------------------------------------------------------------------
def heatmap_colours(values: np.ndarray, scale: float, keep: np.ndarray | None = None) -> np.ndarray:
    """Values ``(H, W)`` -> colours ``(H, W, 3) float32`` on :data:`HEATMAP_RAMP`, 0 -> black, ``scale`` and
    above -> pale yellow; texels outside ``keep`` are mid-grey."""
    t = np.asarray(values, dtype=np.float32) / np.float32(scale if scale > 0 else 1.0)
    np.clip(t, 0, 1, out=t)
    t *= np.float32(len(HEATMAP_RAMP) - 1)
    i0 = np.minimum(t.astype(np.int32), len(HEATMAP_RAMP) - 2)
    f = (t - i0)[..., None]
    out = HEATMAP_RAMP[i0] * (1 - f) + HEATMAP_RAMP[i0 + 1] * f
    if keep is not None:
        out[~keep] = HEATMAP_EXCLUDED
    return out.astype(np.float32, copy=False)


def _heatmap_scale(stats: dict, measure: str, thresholds: dict, scale: float | None) -> float:
    if scale is not None:
        return float(scale)
    if measure == "deg":
        for key in ("max_deg", "max_p95_deg", "max_mean_deg"):
            if thresholds.get(key) is not None:
                return float(thresholds[key])
        return max(float(stats.get("max_deg", 0.0)), 1e-6)
    if thresholds.get("max_abs") is not None:
        return float(thresholds["max_abs"])
    return max(float(stats.get("max_abs", 0.0)), 1e-9)


# ---------------------------------------------------------------------------------------------------
# Thresholds and the verdict
# ---------------------------------------------------------------------------------------------------
def check_thresholds(stats: dict, thresholds: dict, kind: str) -> list[str]:
    """One sentence per exceeded threshold (empty: pass). A threshold for the other kind is an OptionError."""
    failures = []
    for key, limit in thresholds.items():
        if limit is None:
            continue
        stat, option, what, unit = THRESHOLDS[key]
        if kind == "normal" and key not in NORMAL_THRESHOLDS or kind == "image" and key not in IMAGE_THRESHOLDS:
            raise OptionError(f"applies to {'normal maps' if key in NORMAL_THRESHOLDS else 'images'}, "
                              f"and these are compared as {'normal maps' if kind == 'normal' else 'images'}"
                              f" (--kind)", option)
        value = stats.get(stat)
        if stats.get("nonfinite_samples"):  # NaN or inf where the other file differs: no figure can pass
            failures.append(f"{stats['nonfinite_samples']} non-finite samples differ ({option} {limit:g})")
            continue
        if key == "min_psnr":
            if value is not None and value < limit:  # None: identical, infinite PSNR
                failures.append(f"{what} {value:g}{unit} < {option} {limit:g}")
        elif key == "max_rel" and value is None:
            failures.append(f"{what} is infinite (the reference is all zeros) > {option} {limit:g}")
        elif value > limit:
            failures.append(f"{what} {value:g}{unit} > {option} {limit:g}")
    return failures


# ---------------------------------------------------------------------------------------------------
# Cube-map folders
# ---------------------------------------------------------------------------------------------------
_TARGET_TO_FACE = {f.target: f.name for f in CUBE_FACES}
_TARGET_TO_FACE.update({f.target.replace("GL_TEXTURE_CUBE_MAP_", ""): f.name for f in CUBE_FACES})
_TARGET_TO_FACE.update({hex(f.gl_enum): f.name for f in CUBE_FACES})
_TARGET_TO_FACE.update({f.name: f.name for f in CUBE_FACES})
_TARGET_TO_FACE.update({n: f for n, f in zip(("+x", "-x", "+y", "-y", "+z", "-z"), CUBE_FACE_NAMES)})


def cube_face_files(folder: str | os.PathLike) -> list[Path]:
    """The six face files of a cube-map folder in the order +X, -X, +Y, -Y, +Z, -Z (§4).

    From ``cubemap.json`` when the folder has one (any object that pairs a face - ``posx`` or a GL
    target name such as ``GL_TEXTURE_CUBE_MAP_POSITIVE_X`` - with a file name), else the files
    ``posx.*`` ... ``negz.*`` (exactly one of each).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder; a cube map is a folder of six faces")
    manifest = folder / "cubemap.json"
    if manifest.exists():
        try:
            data = json.loads(manifest.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"{manifest}: not a readable JSON manifest: {exc}") from None
        found: dict[str, str] = {}
        _walk_manifest(data, found)
        missing = [n for n in CUBE_FACE_NAMES if n not in found]
        if missing:
            raise InputError(f"{manifest}: names no file for {', '.join(missing)}")
        files = [folder / found[n] for n in CUBE_FACE_NAMES]
    else:
        files = []
        for name in CUBE_FACE_NAMES:
            matches = sorted(p for p in folder.glob(f"{name}.*") if p.is_file() and not p.name.startswith("."))
            if len(matches) != 1:
                what = "no file" if not matches else f"{len(matches)} files ({', '.join(m.name for m in matches)})"
                raise InputError(f"{folder}: {what} for face {name}; expected {name}.EXT or a cubemap.json")
            files.append(matches[0])
    for f in files:
        check_readable_file(f, "cube face")
    return files


def _walk_manifest(node, found: dict) -> None:
    if isinstance(node, dict):
        file_value = next((node[k] for k in ("file", "path", "filename", "image") if isinstance(node.get(k), str)), None)
        face_value = next((node[k] for k in ("face", "target", "name", "gl_target") if isinstance(node.get(k), str)), None)
        if file_value and face_value and _face_key(face_value):
            found.setdefault(_face_key(face_value), file_value)
        for key, value in node.items():
            if isinstance(value, str) and _face_key(key) and _looks_like_file(value):
                found.setdefault(_face_key(key), value)
            else:
                _walk_manifest(value, found)
    elif isinstance(node, list):
        for item in node:
            _walk_manifest(item, found)


def _face_key(text: str) -> str | None:
    t = text.strip()
    return _TARGET_TO_FACE.get(t) or _TARGET_TO_FACE.get(t.lower()) or _TARGET_TO_FACE.get(t.upper())


def _looks_like_file(value: str) -> bool:
    return "." in Path(value).name


# ---------------------------------------------------------------------------------------------------
# The file-to-file entry point
# ---------------------------------------------------------------------------------------------------
def compare_paths(
    path_a: str | os.PathLike,
    path_b: str | os.PathLike,
    *,
    kind: str = "auto",
    signed=None,
    y_down=None,
    channels: str = "auto",
    mask: str | os.PathLike | None = None,
    coverage: str | os.PathLike | None = None,
    heatmap: str | os.PathLike | None = None,
    heatmap_scale: float | None = None,
    thresholds: dict | None = None,
    max_pixels: int = DEFAULT_MAX_PIXELS,
    progress=None,
) -> BakeSummary:
    """Compare ``path_a`` (the reference) with ``path_b``; return a summary with the figures in ``stats``.

    ``kind``: ``normal``, ``image``, ``cube`` (two folders) or ``auto``: folders are cube maps; files
    are normal maps when :func:`looks_like_normal_map` says so for both, else images. ``signed`` and
    ``y_down``: ``None``, ``"both"``, ``"a"`` or ``"b"``. ``thresholds``: keys of :data:`THRESHOLDS`.
    ``heatmap``: write where the files differ (angle or largest absolute difference on
    :data:`HEATMAP_RAMP`, 0 to ``heatmap_scale``, default the tightest threshold given or the maximum),
    as an 8-bit sRGB PNG; for cube maps a strip of the six faces +X -X +Y -Y +Z -Z.
    """
    if kind not in KINDS:
        raise OptionError(f"unknown kind {kind!r}; valid: {', '.join(KINDS)}", "--kind")
    thresholds = {k: v for k, v in (thresholds or {}).items() if v is not None}
    for key in thresholds:
        if key not in THRESHOLDS:
            raise OptionError(f"unknown threshold {key!r}; valid: {', '.join(THRESHOLDS)}")
    signed_ab = _sides(signed, "--signed")
    y_down_ab = _sides(y_down, "--y-down")
    if heatmap_scale is not None and not heatmap_scale > 0:
        raise OptionError("must be greater than 0", "--heatmap-scale")
    summary = BakeSummary("compare")
    a_dir, b_dir = Path(path_a).is_dir(), Path(path_b).is_dir()
    if kind == "cube" or (kind == "auto" and a_dir and b_dir):
        if not (a_dir and b_dir):
            which = path_a if not a_dir else path_b
            raise InputError(f"{which}: not a folder; --kind cube compares two folders of six faces")
        return _compare_cubes(path_a, path_b, summary, signed_ab, y_down_ab, channels, heatmap, heatmap_scale,
                              thresholds, max_pixels, progress)
    if heatmap is not None:
        check_outputs([heatmap], [path_a, path_b, mask, coverage])
        from .io.images import resolve_output_format

        resolve_output_format(heatmap, "8")
    with summary.timer("read"):
        a, b = _read_pair(path_a, path_b, max_pixels)
    summary.add_input(path_a)
    summary.add_input(path_b)
    with summary.timer("read"):
        keep, mask_inputs = load_keep_mask(mask, coverage, a.shape, max_pixels)
    for p in mask_inputs:
        summary.add_input(p)
    kind = _resolve_kind(kind, a, b, signed_ab, thresholds, summary)
    with summary.timer("compute"):
        values, stats = _compare_rasters(kind, a, b, keep, signed_ab, y_down_ab, channels, progress,
                                         keep_map=heatmap is not None)
    summary.stats.update(stats)
    _describe(summary, kind, a, b, signed_ab, y_down_ab, mask, coverage)
    if heatmap is not None:
        _write_heatmap(summary, heatmap, [values], None if keep is None else [keep], kind, thresholds, heatmap_scale)
    _verdict(summary, kind, thresholds)
    return summary


def _resolve_kind(kind, a, b, signed_ab, thresholds, summary) -> str:
    if kind != "auto":
        return kind
    if any(k in NORMAL_THRESHOLDS for k in thresholds) and not any(k in IMAGE_THRESHOLDS for k in thresholds):
        guess, why = "normal", "an angular threshold was given"
    elif any(k in IMAGE_THRESHOLDS for k in thresholds) and not any(k in NORMAL_THRESHOLDS for k in thresholds):
        guess, why = "image", "an image threshold was given"
    elif looks_like_normal_map(a, signed_ab[0]) and looks_like_normal_map(b, signed_ab[1]):
        guess, why = "normal", "both decode to unit vectors"
    else:
        guess, why = "image", "not both decode to unit vectors"
    summary.choices["kind_guess"] = f"{guess} ({why})"
    return guess


def _compare_rasters(kind, a, b, keep, signed_ab, y_down_ab, channels, progress,
                     keep_map: bool = True) -> tuple[np.ndarray | None, dict]:
    if kind == "normal":
        err, notes = normal_angle_map(a, b, signed=signed_ab, y_down=y_down_ab, channels=channels,
                                      progress=progress)
        stats = angle_stats(err, keep, notes.pop("_sums"), overwrite=not keep_map)
        if not keep_map:
            err = None
        stats.update(notes)
        return err, stats
    diff, sums = image_difference(a, b, progress)
    return diff, image_stats(a, b, diff, sums, keep)


def _describe(summary, kind, a, b, signed_ab, y_down_ab, mask, coverage) -> None:
    h, w, _ = a.shape
    summary.choices.update({
        "kind": kind,
        "size": f"{w}x{h}",
        "depth_a": a.depth,
        "depth_b": b.depth,
        "channels_a_count": a.shape[2],
        "channels_b_count": b.shape[2],
    })
    if kind == "normal":
        summary.choices["signed"] = _side_text(signed_ab)
        summary.choices["y_down"] = _side_text(y_down_ab)
    if mask is not None:
        summary.choices["mask"] = f"{mask} (first channel >= {MASK_THRESHOLD})"
    if coverage is not None:
        summary.choices["coverage"] = f"{coverage} (first channel = 1)"


def _side_text(ab) -> str:
    return {(False, False): "none", (True, True): "both", (True, False): "a", (False, True): "b"}[tuple(ab)]


def _write_heatmap(summary, path, value_maps, keeps, kind, thresholds, scale) -> None:
    measure = "deg" if kind == "normal" else "abs"
    scale = _heatmap_scale(summary.stats, measure, thresholds, scale)
    keeps = keeps or [None] * len(value_maps)
    with summary.timer("heatmap"):
        colours = np.concatenate([heatmap_colours(v, scale, k) for v, k in zip(value_maps, keeps)], axis=1)
        out = write_image(path, colours, depth="8", colorspace="srgb")
    summary.outputs.append(out)
    unit = "angular error, degrees" if measure == "deg" else "largest absolute channel difference"
    summary.stats["heatmap_scale"] = {"min": 0.0, "max": scale, "unit": unit,
                                      "ramp": "black-purple-red-orange-pale yellow; grey: not counted"}


def _verdict(summary, kind, thresholds) -> None:
    if not thresholds:
        return
    failures = check_thresholds(summary.stats, thresholds, kind)
    summary.stats["verdict"] = "fail" if failures else "pass"
    summary.stats["failures"] = failures


def _compare_cubes(path_a, path_b, summary, signed_ab, y_down_ab, channels, heatmap, heatmap_scale,
                   thresholds, max_pixels, progress) -> BakeSummary:
    files_a = cube_face_files(path_a)
    files_b = cube_face_files(path_b)
    if heatmap is not None:
        check_outputs([heatmap], files_a + files_b)
        from .io.images import resolve_output_format

        resolve_output_format(heatmap, "8")
    faces = {}
    value_maps = []
    face_kind = None
    stats_all: list[tuple[Raster, Raster, np.ndarray, dict]] = []
    for i, (fa, fb) in enumerate(zip(files_a, files_b)):
        with summary.timer("read"):
            a, b = _read_pair(fa, fb, max_pixels)
        summary.add_input(fa)
        summary.add_input(fb)
        if face_kind is None:
            face_kind = _resolve_kind("auto", a, b, signed_ab, thresholds, summary)
            summary.choices["face_kind"] = face_kind
        elif (a.shape[:2] != stats_all[0][0].shape[:2]) or (b.shape[:2] != stats_all[0][1].shape[:2]):
            raise InputError(f"{fa} or {fb}: face size differs from the +X face")
        sub = (lambda f: report(progress, (i + f) / 6)) if progress else None
        with summary.timer("compute"):
            try:
                values, stats = _compare_rasters(face_kind, a, b, None, signed_ab, y_down_ab, channels, sub)
            except InputError as exc:
                raise InputError(f"face {CUBE_FACE_NAMES[i]}: {exc}") from None
        faces[CUBE_FACE_NAMES[i]] = stats
        value_maps.append(values)
        stats_all.append((a, b, values, stats))
    # whole-cube figures from the per-face maps
    allv = np.concatenate([v.reshape(-1) for v in value_maps])
    if face_kind == "normal":
        whole = angle_stats(allv)
    else:
        n = sum(s["texels"] for *_, s in stats_all)
        c = stats_all[0][0].shape[2]
        sum_d2 = sum(s["rmse"] ** 2 * s["texels"] * c for *_, s in stats_all)
        rmse = math.sqrt(sum_d2 / (n * c))
        peak = max(s["peak"] for *_, s in stats_all)
        rels = [s["rel_error"] for *_, s in stats_all]
        sum_a2 = sum((s["rmse"] ** 2 * s["texels"] * c) / (s["rel_error"] ** 2)
                     for *_, s in stats_all if s["rel_error"])
        whole = {
            "texels": n,
            "max_abs": max(s["max_abs"] for *_, s in stats_all),
            "rmse": round(rmse, 9),
            "psnr_db": None if rmse == 0 else round(20 * math.log10(peak / rmse), 4),
            "rel_error": (0.0 if sum_d2 == 0 else (None if any(r is None for r in rels) or sum_a2 == 0
                                                    else round(math.sqrt(sum_d2 / sum_a2), 9))),
            "peak": peak,
            "nonfinite_samples": sum(s["nonfinite_samples"] for *_, s in stats_all),
        }
    summary.stats.update(whole)
    summary.stats["faces"] = faces
    a0, b0 = stats_all[0][0], stats_all[0][1]
    _describe(summary, face_kind, a0, b0, signed_ab, y_down_ab, None, None)
    summary.choices["kind"] = "cube"
    summary.choices["face_order"] = " ".join(CUBE_FACE_NAMES)
    if heatmap is not None:
        _write_heatmap(summary, heatmap, value_maps, None, face_kind, thresholds, heatmap_scale)
    _verdict(summary, face_kind, thresholds)
    return summary


__all__ = [
    "KINDS",
    "THRESHOLDS",
    "Raster",
    "angle_between_deg",
    "angle_stats",
    "check_thresholds",
    "compare_paths",
    "cube_face_files",
    "decode_normals",
    "heatmap_colours",
    "image_difference",
    "image_stats",
    "looks_like_normal_map",
    "normal_angle_map",
    "percentile_linear",
    "read_raster",
]
