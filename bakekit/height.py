"""Height maps to tangent-space normal maps (CONVENTIONS.md §2).

For a height map ``h`` (``(H, W)``, h in [0, 1] for integer images, as stored for floats) and slope
multiplier ``S``, per texel::

    n = normalize(-S * dh/dx, -S * dh/dy, 1)

with x = +u (to the right, increasing column) and y = +v (towards row 0). Derivatives are per texel,
so a unit ramp (h grows by 1 per texel) reads slope 1 for every method ("gain-normalised").

Derivative methods (:data:`DERIVATIVE_METHODS`), each ``(h, edges) -> (dh_dx, dh_dy)``:

=========  =====================================================  ==========================================
name       stencil                                                error on a sinusoid of k cycles per texel
=========  =====================================================  ==========================================
central    ``(h[+1] - h[-1]) / 2``                                 second order: slope x sin(w)/w, w = 2 pi k
central4   ``(-h[+2] + 8 h[+1] - 8 h[-1] + h[-2]) / 12``          fourth order
sobel      central along one axis, ``[1, 2, 1] / 4`` across        second order plus cross-axis smoothing
scharr     central along one axis, ``[3, 10, 3] / 16`` across     as Sobel, better rotational symmetry
spectral   ``ifft(i k fft(h))`` (Nyquist term dropped)             exact for tileable maps below Nyquist
=========  =====================================================  ==========================================

Edges (``--edges``): ``clamp`` repeats the border texel (OpenGL CLAMP_TO_EDGE; border texels then see
a one-sided difference at half weight), ``wrap`` tiles (the output tiles seamlessly), ``mirror`` reflects
with the border texel repeated (OpenGL MIRRORED_REPEAT; the slope across the border is zero). ``spectral``
is periodic by nature: it implies ``wrap`` and refuses the others.
"""
from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np

from . import encode
from .errors import InputError, OptionError
from .mips import UnitRows
from .parallel import available_cpus, map_blocks
from .progress import ProgressFn, report

EDGE_MODES = ("clamp", "wrap", "mirror")
NAN_POLICIES = ("error", "fill")
MAX_SLOPE_MULTIPLIER = 1e6
"""|S| above this makes any height step of one 16-bit level a slope beyond 89.99 deg: refused, not NaN."""

# (derivative weights along the axis, offsets), (smoothing weights across the axis)
_STENCILS: dict[str, tuple[np.ndarray, np.ndarray]] = {
    "central": (np.array([-0.5, 0.0, 0.5]), np.array([1.0])),
    "central4": (np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / 12.0, np.array([1.0])),
    # sixth order: not offered as a method; the yardstick --method auto measures central4 against
    "central6": (np.array([-1.0, 9.0, -45.0, 0.0, 45.0, -9.0, 1.0]) / 60.0, np.array([1.0])),
    "sobel": (np.array([-0.5, 0.0, 0.5]), np.array([1.0, 2.0, 1.0]) / 4.0),
    "scharr": (np.array([-0.5, 0.0, 0.5]), np.array([3.0, 10.0, 3.0]) / 16.0),
}

DerivativeFn = Callable[[np.ndarray, str], tuple[np.ndarray, np.ndarray]]


def _stencil_method(name: str) -> DerivativeFn:
    def derivative(h: np.ndarray, edges: str) -> tuple[np.ndarray, np.ndarray]:
        h = np.ascontiguousarray(h, dtype=np.float32)
        dx = np.empty_like(h)
        dy = np.empty_like(h)

        def block(r0: int, r1: int) -> None:
            dx[r0:r1], dy[r0:r1] = _stencil_block(h, r0, r1, name, edges)

        _run_row_blocks(h.shape[0], block)
        return dx, dy

    derivative.__name__ = f"derivative_{name}"
    derivative.__doc__ = f"Per-texel (dh/dx, dh/dy) by the {name} stencil; see the module table."
    derivative.stencil = name
    return derivative


def edge_index(index: np.ndarray, n: int, edges: str) -> np.ndarray:
    """Map texel indices outside ``[0, n)`` back inside, per edge mode (clamp, wrap, symmetric mirror)."""
    if edges == "clamp":
        return np.clip(index, 0, n - 1)
    if edges == "wrap":
        return np.mod(index, n)
    j = np.mod(index, 2 * n)  # mirror: ... 1 0 | 0 1 ... n-1 | n-1 ...
    return np.where(j < n, j, 2 * n - 1 - j)


def _padded_rows(h: np.ndarray, r0: int, r1: int, margin: int, edges: str, scale=None) -> np.ndarray:
    """Rows ``r0 - margin : r1 + margin`` of ``h`` with ``margin`` columns either side, edges applied,
    ``float32``: integer heights times ``scale`` (:func:`integer_height_scale`)."""
    rows, cols = h.shape
    out = np.empty((r1 - r0 + 2 * margin, cols + 2 * margin), dtype=np.float32)
    lo, hi = r0 - margin, r1 + margin
    if lo >= 0 and hi <= rows:
        out[:, margin:margin + cols] = h[lo:hi]
    else:
        out[:, margin:margin + cols] = h[edge_index(np.arange(lo, hi), rows, edges)]
    if scale is not None:
        out[:, margin:margin + cols] *= scale
    if margin:
        left = edge_index(np.arange(-margin, 0), cols, edges)
        right = edge_index(np.arange(cols, cols + margin), cols, edges)
        out[:, :margin] = out[:, margin + left]
        out[:, margin + cols:] = out[:, margin + right]
    return out


def _stencil_block(h: np.ndarray, r0: int, r1: int, name: str, edges: str,
                   scale=None) -> tuple[np.ndarray, np.ndarray]:
    """(dh/dx, dh/dy) for rows ``r0:r1`` by the named separable stencil, ``(r1 - r0, W) float32`` each."""
    deriv, smooth = _STENCILS[name]
    margin = max(len(deriv), len(smooth)) // 2
    p = _padded_rows(h, r0, r1, margin, edges, scale)
    n_rows, cols = r1 - r0, h.shape[1]
    kd, ks = len(deriv) // 2, len(smooth) // 2

    def window(dr: int, dc: int) -> np.ndarray:
        return p[margin + dr:margin + dr + n_rows, margin + dc:margin + dc + cols]

    def combine(terms) -> np.ndarray:
        out = None
        for weight, arr in terms:
            if weight == 0.0:
                continue
            if out is None:
                out = arr * np.float32(weight)
            else:
                out += arr * np.float32(weight)
        return out

    # d/dcolumn, smoothed across rows; d/drow smoothed across columns. y = +v points to row 0: dh/dy = -dh/drow.
    dx = combine((wd * ws, window(j - ks, i - kd)) for i, wd in enumerate(deriv) for j, ws in enumerate(smooth))
    dy = combine((-wd * ws, window(i - kd, j - ks)) for i, wd in enumerate(deriv) for j, ws in enumerate(smooth))
    return dx, dy


_scratch = threading.local()


def _scratch_planes(rows: int, cols: int, count: int) -> list[np.ndarray]:
    """``count`` ``(rows, cols) float32`` arrays of this thread, the same ones on every call of that shape:
    the streamed chain's per-block temporaries reused instead of allocated and freed 128 times (each free
    of a half-megabyte array let the allocator hand its pages back, each new one fault them in again)."""
    key = (rows, cols, count)
    if getattr(_scratch, "key", None) != key:  # one shape kept per thread: the latest
        _scratch.key, _scratch.planes = key, [np.empty((rows, cols), dtype=np.float32) for _ in range(count)]
    return _scratch.planes


def _central_scaled(h: np.ndarray, r0: int, r1: int, edges: str, sx: np.float32, sy: np.float32, scale=None,
                    out=None):
    """``(sx (h[c+1] - h[c-1]), sy (h[r-1] - h[r+1]))`` for rows ``r0:r1``: central differences, each
    already times its slope factor (``-S/2`` and ``y_sign S/2``), ``(r1 - r0, W) float32`` each (into the
    two arrays ``out`` if given)."""
    p = _padded_rows(h, r0, r1, 1, edges, scale)
    x = np.subtract(p[1:-1, 2:], p[1:-1, :-2], out=None if out is None else out[0])
    x *= sx
    y = np.subtract(p[:-2, 1:-1], p[2:, 1:-1], out=None if out is None else out[1])
    y *= sy
    return x, y


def derivative_spectral(h: np.ndarray, edges: str = "wrap") -> tuple[np.ndarray, np.ndarray]:
    """Per-texel (dh/dx, dh/dy) by the FFT: exact for a tileable band-limited map.

    The map is taken as one period. For even sizes the Nyquist term's derivative is set to zero (its
    sign is ambiguous). ``edges`` must be ``wrap``.
    """
    if edges != "wrap":
        raise OptionError(f"the spectral method is periodic and needs `edges` wrap, not {edges}", "edges")
    from scipy import fft

    rows, cols = h.shape
    workers = available_cpus()
    spectrum = fft.rfft2(np.asarray(h, dtype=np.float64), workers=workers)
    kx = 2j * np.pi * np.fft.rfftfreq(cols)
    ky = 2j * np.pi * np.fft.fftfreq(rows)
    if cols % 2 == 0:
        kx[-1] = 0.0
    if rows % 2 == 0:
        ky[rows // 2] = 0.0
    dx = fft.irfft2(spectrum * kx[None, :], s=(rows, cols), workers=workers).astype(np.float32)
    spectrum *= -ky[:, None]  # y = +v points towards row 0
    dy = fft.irfft2(spectrum, s=(rows, cols), workers=workers).astype(np.float32)
    return dx, dy


DERIVATIVE_METHODS: dict[str, DerivativeFn] = {
    "central": _stencil_method("central"),
    "central4": _stencil_method("central4"),
    "sobel": _stencil_method("sobel"),
    "scharr": _stencil_method("scharr"),
    "spectral": derivative_spectral,
}


def get_method(name: str) -> DerivativeFn:
    """The derivative function called ``name``; :class:`OptionError` lists the valid names."""
    try:
        return DERIVATIVE_METHODS[name]
    except KeyError:
        raise OptionError(
            f"unknown method {name!r}; valid: {', '.join(DERIVATIVE_METHODS)}", "method"
        ) from None


AUTO_METHODS = ("central", "central4")
"""``--method auto`` tries these, cheapest first."""
DEFAULT_TOLERANCE_DEG = 0.1


def choose_method(height: np.ndarray, strength: float, edges: str, tolerance: float = DEFAULT_TOLERANCE_DEG):
    """The cheapest derivative method whose mean angular error on *this* map is within ``tolerance`` degrees.

    Each candidate (:data:`AUTO_METHODS`, cheapest first) is measured against the next stencil up in
    order (central against central4, central4 against a sixth-order stencil) on the same map and edges:
    the difference is the candidate's leading error term. The last candidate is taken when none is
    within tolerance. Returns ``(method, estimated mean error in degrees)``.

    Noise: when white noise in the heights (:func:`noise_sigma`, from the high-frequency residual) would
    give central more than ``NOISE_NEGLIGIBLE * tolerance`` degrees (:func:`noise_error_deg`), the map is
    noisy and every estimate becomes ``sqrt(truncation^2 + noise^2)``: truncation from the same stencil
    differences with their own noise taken out in quadrature (sobel and scharr add their cross-axis
    smoothing bias, measured against central), noise from the stencil's weight norm. The first of
    sobel, scharr, central, central4 within tolerance is taken (a smoothing stencil when the tolerance
    allows), else the one of least estimate.
    """
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise OptionError(f"must be a finite angle >= 0 degrees, not {tolerance!r}", "tolerance")
    from .encode import angular_error_deg

    ladder = (*AUTO_METHODS, "central6")
    normals = {}

    def normals_of(name: str) -> np.ndarray:
        if name not in normals:
            h = np.ascontiguousarray(height, dtype=np.float32)
            out = np.empty(h.shape + (3,), dtype=np.float32)
            _normals_into(lambda r0, r1: _stencil_block(h, r0, r1, name, edges), np.float32(strength), False,
                          out, None, signed=True)
            normals[name] = out
        return normals[name]

    sigma = noise_sigma(height)
    noise = {m: noise_error_deg(sigma, strength, m) for m in (*AUTO_METHODS, *SMOOTHING_METHODS)}
    if noise["central"] <= NOISE_NEGLIGIBLE * tolerance:
        # a clean map: the leading truncation term decides, as it always has
        for i, method in enumerate(AUTO_METHODS):
            error = float(angular_error_deg(normals_of(method), normals_of(ladder[i + 1])).mean())
            if error <= tolerance or method == AUTO_METHODS[-1]:
                return method, error
        raise AssertionError("unreachable")
    # a noisy map: each estimate is sqrt(truncation^2 + noise^2); a measured difference between two stencils
    # holds the noise of their difference too, which is taken out in quadrature
    def difference(a: str, b: str) -> float:
        d = float(angular_error_deg(normals_of(a), normals_of(b)).mean())
        return float(np.sqrt(max(0.0, d * d - noise_error_deg(sigma, strength, a, b) ** 2)))

    truncation = {"central": difference("central", "central4"), "central4": difference("central4", "central6")}
    for m in SMOOTHING_METHODS:
        truncation[m] = float(np.hypot(truncation["central"], difference(m, "central")))
    estimates = {m: float(np.hypot(truncation[m], noise[m])) for m in (*AUTO_METHODS, *SMOOTHING_METHODS)}
    for method in (*SMOOTHING_METHODS, *AUTO_METHODS):  # noisy: a smoothing stencil when the tolerance allows
        if estimates[method] <= tolerance:
            return method, estimates[method]
    best = min(estimates, key=estimates.get)
    return best, estimates[best]


SMOOTHING_METHODS = ("sobel", "scharr")
"""On a noisy map ``--method auto`` also weighs these (their cross-axis smoothing lowers the noise gain)."""
NOISE_NEGLIGIBLE = 0.1
"""Below this fraction of the tolerance, central's noise error leaves the clean-map rule unchanged."""


def noise_sigma(height: np.ndarray) -> float:
    """The standard deviation of white noise in ``height`` ``(H, W)``, from its high-frequency residual.

    Immerkaer's estimator (1996): the mask ``[[1,-2,1],[-2,4,-2],[1,-2,1]]`` (a product of second
    differences, blind to every polynomial of degree < 2 in each axis) leaves mostly noise, of standard
    deviation ``6 sigma``; ``sigma = sqrt(pi/2) mean|residual| / 6``. Smooth fields give nearly 0; a field
    with detail at one texel reads as noise, which it is to a derivative. Maps under 3 x 3 give 0.
    """
    h = np.asarray(height, dtype=np.float64)
    if h.ndim != 2 or min(h.shape) < 3:
        return 0.0
    r = (h[:-2, :-2] - 2 * h[:-2, 1:-1] + h[:-2, 2:] - 2 * h[1:-1, :-2] + 4 * h[1:-1, 1:-1] - 2 * h[1:-1, 2:]
         + h[2:, :-2] - 2 * h[2:, 1:-1] + h[2:, 2:])
    return float(np.sqrt(np.pi / 2) * np.mean(np.abs(r)) / 6.0)


def _stencil_2d(name: str) -> np.ndarray:
    """The x-derivative stencil of ``name`` as a 2-D array (rows across the axis), centred, 7 x 7."""
    along, across = _STENCILS[name]
    out = np.zeros((7, 7))
    a0, c0 = 3 - len(along) // 2, 3 - len(across) // 2
    out[c0:c0 + len(across), a0:a0 + len(along)] = np.outer(across, along)
    return out


def noise_error_deg(sigma: float, strength: float, method: str, minus: str | None = None) -> float:
    """The mean angle (deg) white height noise of ``sigma`` adds to the normals of ``method`` (or to the
    difference of two methods' normals): each slope component gets noise of ``sigma |S| k`` with ``k`` the
    stencil's weight norm (central 0.71, central4 0.95, sobel 0.43, scharr 0.48), and the angle of a
    2-D Gaussian tilt of that per-axis deviation has mean ``sqrt(pi/2)`` times it (small slopes)."""
    w = _stencil_2d(method) - (_stencil_2d(minus) if minus else 0.0)
    return float(np.degrees(np.sqrt(np.pi / 2) * sigma * abs(strength) * np.linalg.norm(w)))


def resolve_edges(method: str, edges: str | None) -> str:
    """The edge mode to use: ``edges``, or the method's natural one (``wrap`` for spectral, else ``clamp``)."""
    if method == "auto":
        method = AUTO_METHODS[0]
    get_method(method)
    if edges is None:
        return "wrap" if method == "spectral" else "clamp"
    if edges not in EDGE_MODES:
        raise OptionError(f"unknown edge mode {edges!r}; valid: {', '.join(EDGE_MODES)}", "edges")
    if method == "spectral" and edges != "wrap":
        raise OptionError(f"the spectral method is periodic and needs `edges` wrap, not {edges}", "edges")
    return edges


def slope_multiplier(
    strength: float | None = None, height_range: float | None = None, map_size: float | None = None, width: int = 1
) -> float:
    """The per-texel slope multiplier S.

    Either ``strength`` (S itself), or physical units: ``height_range`` D world units spanned by h from
    0 to 1 and ``map_size`` world units spanned by the image ``width``, giving ``S = D * width / map_size``
    (texels are square). Neither: S = 1.
    """
    if height_range is not None or map_size is not None:
        if strength is not None:
            raise OptionError("give `strength` or `height_range` with `map_size`, not both", "strength")
        if height_range is None or map_size is None:
            raise OptionError("`height_range` and `map_size` go together", "height_range")
        if not map_size > 0:
            raise OptionError(f"must be greater than 0, not {map_size}", "map_size")
        s = float(height_range) * width / float(map_size)
        option = "height_range"
    else:
        s = 1.0 if strength is None else float(strength)
        option = "strength"
    if not abs(s) <= MAX_SLOPE_MULTIPLIER:
        raise OptionError(f"a slope multiplier of {s:g} per texel is beyond {MAX_SLOPE_MULTIPLIER:g}: every sloped "
                          "texel would lie flat on the surface", option)
    return s


def check_finite_heights(h: np.ndarray, nan: str = "error", source: str = "height map") -> np.ndarray:
    """Refuse or fill non-finite heights.

    ``nan="error"``: :class:`InputError` with the count and the first (row, column). ``nan="fill"``: each
    non-finite texel takes the value of the nearest finite texel (a map with no finite texel is refused).
    """
    if nan not in NAN_POLICIES:
        raise OptionError(f"unknown policy {nan!r}; valid: {', '.join(NAN_POLICIES)}", "nan")
    counts = map_blocks(lambda r0, r1: int(np.count_nonzero(~np.isfinite(h[r0:r1]))), h.shape[0], 256)
    count = sum(counts)
    if count == 0:
        return h
    bad = ~np.isfinite(h)
    if nan == "error":
        r, c = np.argwhere(bad)[0]
        raise InputError(
            f"{source}: {count} non-finite height texel{'s' if count > 1 else ''}, the first at row {r}, "
            f"column {c} (`nan` fill replaces them with the nearest finite height)"
        )
    if count == h.size:
        raise InputError(f"{source}: every height texel is non-finite: there is nothing to fill from")
    from scipy import ndimage

    _, (ri, ci) = ndimage.distance_transform_edt(bad, return_indices=True)
    return h[ri, ci].astype(h.dtype)


def dequantise_heights(h: np.ndarray, levels: int = 255, edges: str = "clamp", iterations: int = 48) -> np.ndarray:
    """Undo the terracing of an integer height map by smoothing within its quantisation cells.

    ``h``: ``(H, W) float32`` in [0, 1] holding integer levels ``q / levels``. The result is the smooth
    field found by alternating a Gaussian smoothing with the projection back onto the cell
    ``[q - 0.5, q + 0.5] / levels`` every texel's true height lies in (projection onto convex sets), at
    coarse-to-fine scales so wide plateaus fill in. Every output texel re-quantises to its input level.
    """
    from scipy import ndimage

    mode = {"clamp": "nearest", "wrap": "wrap", "mirror": "reflect"}[edges]
    half = np.float32(0.499 / levels)  # just inside the cell, so every texel re-quantises to its level
    lo = h - half
    hi = h + half
    out = h.astype(np.float32, copy=True)
    for sigma in (8.0, 4.0, 2.0, 1.0):
        for _ in range(max(1, iterations // 4)):
            out = ndimage.gaussian_filter(out, sigma, mode=mode, truncate=3.0)
            np.clip(out, lo, hi, out=out)
    return out


def height_to_normals(
    height: np.ndarray,
    method: str = "central",
    strength: float = 1.0,
    edges: str | None = None,
    y_down: bool = False,
) -> np.ndarray:
    """Unit tangent-space normals of a height map (CONVENTIONS.md §2).

    ``height``: ``(H, W)`` finite floats. ``strength``: the slope multiplier S (negative inverts, as for
    depth maps). Returns ``(H, W, 3) float32`` unit vectors, OpenGL Y+ (``y_down`` negates y).
    """
    h = np.ascontiguousarray(height, dtype=np.float32)
    if h.ndim != 2 or h.size == 0:
        raise InputError(f"a height map is a non-empty (H, W) array, not shape {h.shape}")
    edges = resolve_edges(method, edges)
    out = np.empty(h.shape + (3,), dtype=np.float32)
    _normals_into(_gradient_source(h, method, edges), np.float32(strength), y_down, out, None, signed=True)
    return out


def _normals_into(gradient, strength, y_down, out, depth, signed, channels=3, progress=None):
    """Normals written (encoded and quantised if ``depth``) into ``out``, one row block at a time.

    ``gradient(r0, r1) -> (dh_dx, dh_dy)`` for rows ``r0:r1``: derivatives, encoding and quantisation
    happen block by block on a thread per core, so no full-size temporaries are made.
    """
    rows = out.shape[0]
    unit_rows = _unit_rows(gradient, strength, y_down)
    done = [0]

    def block(r0: int, r1: int) -> None:
        for k, comp in enumerate(unit_rows(r0, r1)[:channels]):
            if not signed:
                encode.encode_into(comp)  # 0.5 n + 0.5 (CONVENTIONS.md §2)
            if depth in encode.INTEGER_MAX:
                encode.quantise_into(comp, depth)  # clamp(floor(max x + 0.5)), exactly as encode.quantise
            out[r0:r1, :, k] = comp
        done[0] += r1 - r0
        report(progress, done[0] / rows)

    _run_row_blocks(rows, block)


def normal_rows(height: np.ndarray, method: str = "central", strength: float = 1.0, edges: str | None = None,
                y_down: bool = False) -> UnitRows:
    """The normals of :func:`height_to_normals`, row block by row block: a :data:`UnitRows` function.

    For code that consumes normals as they are made (the mip chain, :func:`bakekit.mips.box_normal_mips`)
    and never holds the ``(H, W, 3)`` array. Same arithmetic, same values. ``height`` may also be the
    ``uint8``/``uint16`` samples of an integer image: they become ``float32`` block by block, exactly as
    :func:`heights_as_float` makes them (a stencil method; the spectral one converts the whole map).
    """
    h = np.ascontiguousarray(height)
    if h.ndim != 2 or h.size == 0:
        raise InputError(f"a height map is a non-empty (H, W) array, not shape {h.shape}")
    scale = integer_height_scale(h.dtype)
    if scale is None:
        h = h.astype(np.float32, copy=False)
    elif method == "spectral":
        h, scale = heights_as_float(h), None
    edges = resolve_edges(method, edges)
    return _unit_rows(_gradient_source(h, method, edges, scale), np.float32(strength), y_down)


INTEGER_HEIGHT_SCALES = {np.dtype(np.uint8): np.float32(1.0 / 255.0), np.dtype(np.uint16): np.float32(1.0 / 65535.0)}
"""Integer samples to [0, 1]: ``float32(x) * float32(1 / max)``, OpenImageIO's conversion to float (the same
bits as reading the image as float; checked on every 8- and 16-bit value)."""


def integer_height_scale(dtype) -> np.float32 | None:
    """The factor of :data:`INTEGER_HEIGHT_SCALES` for an integer sample type, None for floats."""
    return INTEGER_HEIGHT_SCALES.get(np.dtype(dtype))


def heights_as_float(h: np.ndarray) -> np.ndarray:
    """Heights as ``float32``: integer samples scaled to [0, 1] (:data:`INTEGER_HEIGHT_SCALES`), floats as
    they are."""
    scale = integer_height_scale(h.dtype)
    if scale is None:
        return np.asarray(h, dtype=np.float32)
    return np.multiply(h, scale, dtype=np.float32)


def _unit_rows(gradient, strength: np.float32, y_down: bool) -> UnitRows:
    """``normalize(-S dh/dx, y_sign S dh/dy, 1)`` per row block from ``gradient(r0, r1)``.

    The central-difference path returns this thread's scratch arrays (:func:`_scratch_planes`): valid until
    the next call from the same thread, as every consumer here uses them (a block at a time)."""
    width = getattr(gradient, "width", None)
    y_sign = np.float32(1.0 if y_down else -1.0)
    scaled = getattr(gradient, "scaled_slopes", None)
    half = np.float32(0.5)
    # central differences fold their 1/2 into S: fl(fl(a - b) (S / 2)) is fl(fl(b / 2 - a / 2) (-S)) exactly
    # (halving is exact for normal floats), so the fast path gives the generic path's bits
    fast = scaled is not None and (strength == 0 or np.float32(1e-30) < abs(strength) < np.float32(1e30))

    def rows(r0: int, r1: int):
        if fast:
            dx, dy = None, None
            nx, ny, inv = _scratch_planes(r1 - r0, width, 3)
            scaled(r0, r1, -strength * half, y_sign * strength * half, (nx, ny))
        else:
            dx, dy = gradient(r0, r1)
            nx = dx * (-strength)
            ny = dy * (y_sign * strength)
            inv = np.empty_like(nx)
        np.multiply(nx, nx, out=inv)
        inv += ny * ny
        inv += np.float32(1.0)
        overflow = None if np.isfinite(inv.max()) else ~np.isfinite(inv)  # slopes of 1e19 and more
        np.sqrt(inv, out=inv)
        np.divide(np.float32(1.0), inv, out=inv)
        nx *= inv
        ny *= inv
        if overflow is not None:
            if dx is None:
                dx, dy = gradient(r0, r1)
            nx[overflow], ny[overflow], inv[overflow] = _range_safe_normals(
                dx[overflow], dy[overflow], float(strength), float(y_sign))
        return nx, ny, inv

    return rows


def _range_safe_normals(dx: np.ndarray, dy: np.ndarray, strength: float, y_sign: float):
    """``normalize(-S dx, y_sign S dy, 1)`` where the float32 sum of squares overflows: ``(N,)`` slopes in,
    three ``(N,)`` components out. Scaled by the largest component before normalising (float64), so a
    slope of 1e25 gives the tilted unit normal it is, not a zero vector; an infinite slope keeps its
    direction (the normal lies in the surface plane)."""
    x = dx.astype(np.float64) * -strength
    y = dy.astype(np.float64) * (y_sign * strength)
    infinite = np.isinf(x) | np.isinf(y)
    if infinite.any():
        x[infinite] = np.where(np.isinf(x[infinite]), np.sign(x[infinite]), 0.0)
        y[infinite] = np.where(np.isinf(y[infinite]), np.sign(y[infinite]), 0.0)
    m = np.maximum(np.maximum(np.abs(x), np.abs(y)), 1.0)
    z = np.where(infinite, 0.0, 1.0 / m)
    x /= m
    y /= m
    length = np.sqrt(x * x + y * y + z * z)
    return x / length, y / length, z / length


def _gradient_source(h: np.ndarray, method: str, edges: str, scale=None):
    """A ``gradient(r0, r1)`` function for :func:`_normals_into`: stencils per block, spectral precomputed."""
    fn = get_method(method)
    stencil = getattr(fn, "stencil", None)
    if stencil is not None:
        def gradient(r0: int, r1: int):
            return _stencil_block(h, r0, r1, stencil, edges, scale)

        if stencil == "central":
            gradient.scaled_slopes = lambda r0, r1, sx, sy, out: _central_scaled(h, r0, r1, edges, sx, sy, scale,
                                                                                 out)
            gradient.width = h.shape[1]
        return gradient
    dx, dy = fn(h, edges)
    return lambda r0, r1: (dx[r0:r1], dy[r0:r1])


def _run_row_blocks(rows: int, fn, threads: int | None = None, block_rows: int = 128) -> None:
    """Call ``fn(r0, r1)`` over row blocks on the one pool (:func:`bakekit.parallel.map_blocks`)."""
    map_blocks(fn, rows, block_rows, threads=threads)


def encode_normal_map(
    height: np.ndarray,
    method: str = "central",
    strength: float = 1.0,
    edges: str | None = None,
    y_down: bool = False,
    depth: str = "8",
    signed: bool = False,
    channels: str = "rgb",
    progress: ProgressFn | None = None,
) -> np.ndarray:
    """Height map to the stored pixels of a normal map in one pass (the fast path of ``bakekit normal``).

    Returns ``(H, W, C)``: ``uint8``/``uint16`` for integer depths (rounded, CONVENTIONS.md §2), ``float32``
    for half and float (the writer converts to half), C = 3 for ``rgb`` or 2 for ``rg``.
    """
    h = np.ascontiguousarray(height, dtype=np.float32)
    edges = resolve_edges(method, edges)
    depth = encode.check_depth(depth)
    gradient = _gradient_source(h, method, edges)
    nch = 3 if channels == "rgb" else 2
    dtype = encode.INTEGER_DTYPE.get(depth, np.float32)
    out = np.empty(h.shape + (nch,), dtype=dtype)
    _normals_into(gradient, np.float32(strength), y_down, out, depth, signed, channels=nch, progress=progress)
    return out


