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

import math
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .encode import ZERO_LENGTH
from .errors import InputError, OptionError
from .progress import report
from .parallel import map_blocks

KINDS = ("auto", "normal", "image", "cube")
SIDES = ("both", "a", "b")
CHANNEL_MODES = ("auto", "rgb", "rg")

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


def _row_blocks(height: int, rows: int = _BLOCK_ROWS) -> list[tuple[int, int]]:
    return [(r0, min(height, r0 + rows)) for r0 in range(0, height, rows)]




# ---------------------------------------------------------------------------------------------------
# Normal maps: the angle between two vector fields (encode.decode_vectors and angular_error_deg, fused)
# ---------------------------------------------------------------------------------------------------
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
    :func:`bakekit.encode.angular_error_deg` (``checked``: zero or non-finite vectors) are checked only where they can occur: a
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
        raise OptionError(f"unknown channel mode {mode!r}; valid: {', '.join(CHANNEL_MODES)}", "channels")
    if c < 2:
        raise InputError(f"{r.path}: has {c} channel; a normal map has 3 (rgb) or 2 (rg) channels")
    if mode == "rg" or (mode == "auto" and c == 2):
        return 2, [0, 1]
    if c < 3:
        raise InputError(f"{r.path}: has {c} channels; `channels` rgb needs 3 ({who})")
    return 3, [0, 1, 2]


def _check_signed(r: Raster, signed: bool, who: str) -> None:
    if signed and r.is_integer:
        raise InputError(
            f"{r.path}: is a {r.depth}-bit integer file, which cannot hold signed vectors; "
            f"`signed` is for half/float EXR ({who})"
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
                f"pass `signed_{'a' if k == 0 else 'b'}` (or `signed`) if it stores raw vectors"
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
                              f" (`kind`)", option)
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


# ---------------------------------------------------------------------------------------------------
# The file-to-file entry point
# ---------------------------------------------------------------------------------------------------


__all__ = [
    "KINDS",
    "THRESHOLDS",
    "Raster",
    "angle_stats",
    "check_thresholds",
    "heatmap_colours",
    "image_difference",
    "image_stats",
    "looks_like_normal_map",
    "normal_angle_map",
    "percentile_linear",
]
