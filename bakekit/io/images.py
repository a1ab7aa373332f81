"""Reading and writing images through OpenImageIO, checked at every call.

In memory an image is ``(H, W, C) float32``, row 0 the file's first row (CONVENTIONS.md §1). Integer
files read as ``value / max`` in [0, 1], so 8- and 16-bit precision is kept exactly; half and float files
read as stored. Writing quantises by rounding (:mod:`bakekit.encode`), never lets OpenImageIO pick a
different format or depth, stamps no time (so the same inputs give the same bytes) and goes through
:func:`bakekit.io.paths.atomic_path`.

Data maps (normal maps, light vectors, heights) are written as data: a PNG of them carries no sRGB, gAMA
or cHRM chunk (CONVENTIONS.md §2). Colour images may ask for ``colorspace="srgb"``.
"""
from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..encode import DEPTHS, INTEGER_DTYPE, check_depth, quantise
from ..errors import ImageIOError, OptionError
from .paths import atomic_path, check_readable_file

DEFAULT_MAX_PIXELS = 16384 * 16384
"""Refuse images larger than this many pixels (``--max-pixels``) before allocating them."""

# format name -> (extensions, depths it can store, default depth)
WRITE_FORMATS: dict[str, tuple[tuple[str, ...], tuple[str, ...], str]] = {
    "png": ((".png",), ("8", "16"), "8"),
    "exr": ((".exr",), ("half", "float"), "half"),
    "tiff": ((".tif", ".tiff"), ("8", "16", "float"), "16"),
    "hdr": ((".hdr",), ("float",), "float"),
}
EXR_COMPRESSIONS = ("none", "rle", "zips", "zip", "piz", "pxr24", "b44", "b44a", "dwaa", "dwab")
PNG_COMPRESSIONS = tuple(str(level) for level in range(10))
DEFAULT_PNG_LEVEL = "6"
COLORSPACES = ("data", "srgb", "linear")

_OIIO_TYPE = {"8": "uint8", "16": "uint16", "half": "half", "float": "float"}
_LUMA_REC709 = np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)


@dataclass
class Image:
    """An image read from a file.

    ``pixels``: ``(H, W, C) float32``; integer formats scaled to [0, 1]. ``depth``: the stored depth, one of
    ``"8"``, ``"16"``, ``"half"``, ``"float"`` (or ``"32"`` for 32-bit integers, another number of bits
    for odd integer files). ``channel_names``: as the file names them. ``attributes``: the header as
    OpenImageIO names it (for a plain EXR read through the OpenEXR module, OpenImageIO reads it when it is
    first looked at). ``envmap``: an OpenEXR environment map's layout.
    """

    pixels: np.ndarray
    depth: str
    channel_names: tuple[str, ...]
    path: Path
    attributes: Mapping = field(default_factory=dict)  # the header, by OpenImageIO's names
    envmap: str | None = None  # OpenEXR's envmap attribute: "latlong", "cube" or None

    @property
    def is_integer(self) -> bool:
        return self.depth not in ("half", "float")

    @property
    def height(self) -> int:
        return self.pixels.shape[0]

    @property
    def width(self) -> int:
        return self.pixels.shape[1]


def _oiio():
    import OpenImageIO as oiio

    # bakekit refuses oversized images itself, against --max-pixels and with a message naming it; OpenImageIO's
    # own guess (its memory limit) would refuse first, with a message that names neither.
    oiio.attribute("limits:imagesize_MB", 1 << 30)
    return oiio


def _error_text(obj=None) -> str:
    oiio = _oiio()
    parts = []
    if obj is not None:
        try:
            parts.append(obj.geterror())
        except Exception:  # noqa: BLE001 - a failed geterror must not hide the original failure
            pass
    parts.append(oiio.geterror())
    text = " ".join(p.strip().replace("\n", " ") for p in parts if p and p.strip())
    return text or "unknown error"


def read_image(path: str | os.PathLike, max_pixels: int = DEFAULT_MAX_PIXELS, native: bool = False) -> Image:
    """Read ``path`` (anything OpenImageIO reads: PNG, TIFF, EXR, HDR, TGA, JPEG, ...).

    ``native=True`` keeps 8-bit, 16-bit and half samples in the stored type (``uint8``, ``uint16``,
    ``float16``, unscaled) instead of ``float32`` in [0, 1]: a quarter of the memory, for readers that
    convert block by block (``bakekit compare``). Values are read as stored: a PNG's second or fourth channel is never treated as alpha to
    premultiply by (data maps use them for data). Raises :class:`ImageIOError` naming the file for a missing, empty, truncated or unreadable file, and
    for one whose header declares more than ``max_pixels`` pixels (checked before any allocation).
    """
    path = check_readable_file(path, "image")
    if path.stat().st_size == 0:
        raise ImageIOError(f"{path}: empty file (0 bytes)")
    declared = _declared_png_size(path)
    if declared is not None and declared[0] * declared[1] > max_pixels:
        w, h = declared
        raise ImageIOError(f"{path}: image is {w}x{h} = {w * h} pixels, over the limit of {max_pixels} (`max_pixels`)")
    plain = _read_plain_exr(path, max_pixels, native)
    if plain is not None:
        return plain
    oiio = _oiio()
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)  # keep stored values: a 2-channel data PNG is not "Y + alpha"
    with _quiet_stderr():  # libpng prints its own complaint on fd 2; the one line is bakekit's, below
        inp = oiio.ImageInput.open(str(path), config)
    if inp is None:
        raise ImageIOError(f"{path}: cannot read image: {_error_text()}")
    try:
        spec = inp.spec()
        w, h, c = spec.width, spec.height, spec.nchannels
        if w <= 0 or h <= 0 or c <= 0:
            raise ImageIOError(f"{path}: image has no pixels ({w}x{h}, {c} channels)")
        if w * h > max_pixels:
            raise ImageIOError(
                f"{path}: image is {w}x{h} = {w * h} pixels, over the limit of {max_pixels} (`max_pixels`)"
            )
        depth = _depth_of(spec)
        fmt = "float"
        if native and depth in ("8", "16"):
            fmt = {"8": "uint8", "16": "uint16"}[depth]
        elif native and depth == "half" and all(f == oiio.TypeDesc("half") for f in spec.channelformats):
            fmt = "half"
        with _quiet_stderr():
            pixels = inp.read_image(0, 0, 0, c, fmt)
        if pixels is None:
            raise ImageIOError(f"{path}: cannot read pixels: {_error_text(inp)}")
        err = inp.geterror()
        if err:
            raise ImageIOError(f"{path}: cannot read pixels: {err.strip()}")
        pixels = np.asarray(pixels).reshape(h, w, c)
        if pixels.dtype not in (np.uint8, np.uint16, np.float16):
            pixels = pixels.astype(np.float32, copy=False)
        names = tuple(spec.channelnames)
        attributes = {a.name: a.value for a in spec.extra_attribs}
    finally:
        with _quiet_stderr():
            inp.close()
    textureformat = str(attributes.get("textureformat", ""))
    envmap = "latlong" if textureformat.startswith("LatLong") else "cube" if textureformat.startswith("CubeFace") else None
    return Image(np.ascontiguousarray(pixels), depth, names, path, attributes, envmap)


_EXR_MAGIC = b"v/1\x01"
# a plain EXR's channels (sorted, as the file lists them) -> the order OpenImageIO gives them
_PLAIN_EXR_CHANNELS = {("B", "G", "R"): ("R", "G", "B"), ("A", "B", "G", "R"): ("R", "G", "B", "A"), ("Y",): ("Y",),
                       ("G", "R"): ("R", "G")}


class _HeaderAttributes(Mapping):
    """The header attributes of ``path`` as OpenImageIO names them, read by OpenImageIO when first looked at
    (a plain EXR read through the OpenEXR module needs neither OpenImageIO nor its header otherwise)."""

    def __init__(self, path: Path):
        self._path, self._items = path, None

    def _load(self) -> dict:
        if self._items is None:
            oiio = _oiio()
            with _quiet_stderr():
                inp = oiio.ImageInput.open(str(self._path))
            if inp is None:
                raise ImageIOError(f"{self._path}: cannot read image: {_error_text()}")
            self._items = {a.name: a.value for a in inp.spec().extra_attribs}
            with _quiet_stderr():
                inp.close()
        return self._items

    def __getitem__(self, key):
        return self._load()[key]

    def __iter__(self):
        return iter(self._load())

    def __len__(self):
        return len(self._load())


def _read_plain_exr(path: Path, max_pixels: int, native: bool) -> Image | None:
    """A plain OpenEXR file read through the OpenEXR module, or None for a file OpenImageIO should read.

    Why: OpenImageIO spends about 2.8 times the CPU time of the OpenEXR module on the same file (measured
    here on a 4096 x 2048 float ZIP panorama: 0.8-0.9 s against 0.30 s, one thread each), and reading is most
    of a panorama-to-cube conversion; nor is OpenImageIO imported. Plain means: one part, scanlines, the data
    window is the display window at the origin, channels R G B, R G B A, Y or R G of one type (half or float)
    at full resolution. Everything :func:`read_image` returns is what OpenImageIO gives for such a file (the
    pixels, in its channel order, the depth, the attributes, looked up by OpenImageIO when wanted; tested).
    Anything else, and any error, goes to OpenImageIO, whose messages and conversions are the reference.
    """
    with open(path, "rb") as fh:
        if fh.read(4) != _EXR_MAGIC:
            return None
    try:
        OpenEXR = _openexr()

        # a damaged file makes the module print a warning on sys.stdout and OpenEXR's core on fd 2
        with _quiet_stderr(), _quiet_stdout():
            head = OpenEXR.File(str(path), header_only=True)
            if len(head.parts) != 1:
                return None
            header = head.header()
            (x0, y0), (x1, y1) = (tuple(int(v) for v in corner) for corner in header["dataWindow"])
            display = tuple(tuple(int(v) for v in corner) for corner in header["displayWindow"])
            names = tuple(sorted(c.name for c in header["channels"]))
            order = _PLAIN_EXR_CHANNELS.get(names)
            if (header.get("type") != OpenEXR.scanlineimage or (x0, y0) != (0, 0) or display != ((0, 0), (x1, y1))
                    or order is None or any(c.xSampling != 1 or c.ySampling != 1 for c in header["channels"])):
                return None
            w, h = x1 + 1, y1 + 1
            if w * h > max_pixels:
                return None  # OpenImageIO refuses it, in the words every reader uses
            envmap = {OpenEXR.ENVMAP_LATLONG: "latlong", OpenEXR.ENVMAP_CUBE: "cube"}.get(header.get("envmap"))
            merged = order in (("R", "G", "B"), ("R", "G", "B", "A"))
            with OpenEXR.File(str(path), separate_channels=not merged) as exr:
                channels = exr.channels()
                planes = [channels.get("".join(order))] if merged else [channels.get(n) for n in order]
                if any(p is None for p in planes):
                    return None
                arrays = [p.pixels for p in planes]
    except Exception:  # noqa: BLE001 - any trouble: OpenImageIO reads it and words the error
        return None
    kinds = {a.dtype for a in arrays}
    if len(kinds) != 1 or kinds - {np.dtype(np.float16), np.dtype(np.float32)} \
            or any(a.shape[:2] != (h, w) for a in arrays):
        return None
    half = kinds == {np.dtype(np.float16)}
    want = np.float16 if native and half else np.float32
    if merged:
        pixels = np.ascontiguousarray(arrays[0], dtype=want)
    else:
        pixels = np.empty((h, w, len(arrays)), dtype=want)
        for k, a in enumerate(arrays):
            pixels[..., k] = a
    return Image(pixels, "half" if half else "float", order, path, _HeaderAttributes(path), envmap)


class _SharedRedirect:
    """A process-wide redirection that threads reading at once share (compare reads both files together):
    the first to enter applies it, the last to leave undoes it. Two threads saving and restoring on their
    own could leave it applied for good, and every later message would be lost. Use: ``with redirect():``.
    """

    def __init__(self, apply, undo):
        self._apply, self._undo = apply, undo  # apply() -> what undo(saved) needs
        self._lock = threading.Lock()
        self._depth = 0
        self._saved = None

    @contextlib.contextmanager
    def __call__(self):
        with self._lock:
            if self._depth == 0:
                self._saved = self._apply()
            self._depth += 1
        try:
            yield
        finally:
            with self._lock:
                self._depth -= 1
                if self._depth == 0:
                    self._undo(self._saved)
                    self._saved = None


def _fd2_to_devnull() -> int | None:
    try:
        saved = os.dup(2)
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 2)
        os.close(null)
    except OSError:
        return None
    return saved


def _fd2_back(saved: int | None) -> None:
    if saved is not None:
        os.dup2(saved, 2)
        os.close(saved)


def _stdout_to_sink():
    import io
    import sys

    saved, sys.stdout = sys.stdout, io.StringIO()
    return saved


def _stdout_back(saved) -> None:
    import sys

    sys.stdout = saved


# file descriptor 2 to /dev/null for the block: C libraries (libpng, OpenEXR's core) write there directly
_quiet_stderr = _SharedRedirect(_fd2_to_devnull, _fd2_back)
# Python's sys.stdout to a sink: the OpenEXR module prints its warnings there, which would corrupt --json
_quiet_stdout = _SharedRedirect(_stdout_to_sink, _stdout_back)


_OPENEXR: list = []


def _openexr():
    """The OpenEXR module, its thread pool sized to this process's CPUs (once): chunks of a file are
    (de)compressed on every core, each chunk alone, so the bytes do not depend on the thread count. A
    4096x2048 float ZIP panorama decodes in 0.11 s on two threads against 0.18 s on one."""
    if not _OPENEXR:
        import OpenEXR

        from ..parallel import available_cpus

        OpenEXR.set_global_thread_count(available_cpus())
        _OPENEXR.append(OpenEXR)
    return _OPENEXR[0]


def _write_png(path, stored: np.ndarray, colorspace: str, level: int, attributes: dict | None, progress=None) -> dict:
    """PNG through bakekit's own two-core encoder (:mod:`bakekit.io.png`), atomically."""
    from .png import write_png

    h, w, c = stored.shape
    with atomic_path(path) as tmp:
        try:
            with open(tmp, "wb") as fh:
                size = write_png(fh, stored, srgb=colorspace == "srgb", level=level, text=attributes,
                                 progress=progress)
        except OSError as exc:
            raise ImageIOError(f"{path}: cannot write: {exc.strerror or exc}") from None
    return {"path": str(path), "width": w, "height": h, "channels": c,
            "depth": "8" if stored.dtype == np.uint8 else "16", "bytes": size}


def _declared_png_size(path: Path) -> tuple[int, int] | None:
    """The width and height a PNG's IHDR declares (read before OpenImageIO, whose own plausibility check
    would refuse a huge header without naming --max-pixels), or None for other files."""
    with open(path, "rb") as fh:
        head = fh.read(24)
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def _depth_of(spec) -> str:
    oiio = _oiio()
    fmt = spec.format
    if fmt == oiio.TypeDesc("half"):
        return "half"
    if fmt == oiio.TypeDesc("float") or fmt == oiio.TypeDesc("double"):
        return "float"
    bits = spec.get_int_attribute("oiio:BitsPerSample", 0)
    if fmt == oiio.TypeDesc("uint8"):
        return str(bits) if 0 < bits < 8 else "8"
    if fmt == oiio.TypeDesc("uint16"):
        return str(bits) if 8 < bits < 16 else "16"
    return str(bits or fmt.size() * 8)


CHANNELS = ("luma", "r", "g", "b", "a")


def select_channel(image: Image, channel: str = "luma") -> np.ndarray:
    """One channel of ``image`` as ``(H, W) float32``.

    ``luma``: Rec. 709 luma of R, G, B (a one- or two-channel image gives its first channel); ``r``, ``g``,
    ``b``, ``a`` pick by name (R/G/B/A, case-insensitive) or by position. A channel the image lacks is an
    :class:`OptionError` naming the channels it has.
    """
    if channel not in CHANNELS:
        raise OptionError(f"unknown channel {channel!r}; valid: {', '.join(CHANNELS)}", "channel")
    px = image.pixels
    c = px.shape[2]
    names = [n.upper().split(".")[-1] for n in image.channel_names]
    if channel == "luma":
        if c >= 3:
            return np.ascontiguousarray(np.tensordot(px[..., :3], _LUMA_REC709, axes=([2], [0])).astype(np.float32))
        return np.ascontiguousarray(px[..., 0])
    want = channel.upper()
    if want in names:
        return np.ascontiguousarray(px[..., names.index(want)])
    position = "RGBA".index(want)
    if want != "A" and position < c and c >= 3:
        return np.ascontiguousarray(px[..., position])
    raise OptionError(
        f"{image.path}: has no {channel!r} channel (it has {', '.join(image.channel_names) or c})", "channel"
    )


def format_of(path: str | os.PathLike) -> str:
    """The write format of ``path``'s extension (``png``, ``exr``, ``tiff``, ``hdr``), else :class:`OptionError`."""
    ext = Path(path).suffix.lower()
    for name, (exts, _, _) in WRITE_FORMATS.items():
        if ext in exts:
            return name
    valid = ", ".join(e for exts, _, _ in WRITE_FORMATS.values() for e in exts)
    raise OptionError(f"{path}: cannot write {ext or 'files without an extension'}; valid extensions: {valid}")


def resolve_output_format(
    path: str | os.PathLike, depth: str | None = None, compression: str | None = None, option: str = "depth"
) -> tuple[str, str, str | None]:
    """Check that ``path``'s format can store ``depth`` with ``compression``; fill in the defaults.

    Returns ``(format, depth, compression)``. A pair the writer cannot do (8-bit EXR, half PNG) is an
    :class:`OptionError`, never a silent substitution.
    """
    fmt = format_of(path)
    _, depths, default_depth = WRITE_FORMATS[fmt]
    depth = default_depth if depth is None else check_depth(depth)
    if depth not in depths:
        raise OptionError(
            f"{Path(path).name}: {fmt.upper()} cannot store depth {depth}; it stores {', '.join(depths)}", option
        )
    if fmt == "exr":
        compression = "zip" if compression is None else compression
        if compression not in EXR_COMPRESSIONS:
            raise OptionError(
                f"unknown EXR compression {compression!r}; valid: {', '.join(EXR_COMPRESSIONS)}", "compression"
            )
    elif fmt == "png":
        compression = DEFAULT_PNG_LEVEL if compression is None else compression
        if compression not in PNG_COMPRESSIONS:
            raise OptionError(f"PNG compression is a zlib level 0-9, not {compression!r}", "compression")
    elif compression is not None:
        raise OptionError(f"{fmt.upper()} output takes no `compression`", "compression")
    return fmt, depth, compression


def default_channel_names(nchannels: int) -> tuple[str, ...]:
    return {1: ("Y",), 2: ("R", "G"), 3: ("R", "G", "B"), 4: ("R", "G", "B", "A")}.get(
        nchannels, tuple(f"channel{i}" for i in range(nchannels))
    )


def write_image(
    path: str | os.PathLike,
    pixels: np.ndarray,
    depth: str | None = None,
    compression: str | None = None,
    colorspace: str = "data",
    channel_names: tuple[str, ...] | None = None,
    attributes: dict | None = None,
    progress=None,
) -> dict:
    """Write ``pixels`` to ``path`` atomically; return ``{"path", "width", "height", "channels", "depth", "bytes"}``.

    ``pixels``: ``(H, W)`` or ``(H, W, C)``, values in [0, 1] for integer depths (quantised by rounding,
    CONVENTIONS.md §2) or as they should be stored for half and float; ``uint8``/``uint16`` arrays are
    taken as already quantised for depth 8/16, ``float16`` arrays as already rounded for depth half.
    ``colorspace``: ``"data"`` (no colour chunks, the default, for normal maps), ``"srgb"`` (values already
    sRGB-encoded; PNG gets the sRGB chunk) or ``"linear"``. ``attributes``: extra header attributes (name -> int, float or str).
    ``progress(fraction)``: called as the file is written (PNG block by block; other formats at the end).
    """
    fmt, depth, compression = resolve_output_format(path, depth, compression)
    if colorspace not in COLORSPACES:
        raise OptionError(f"unknown colour space {colorspace!r}; valid: {', '.join(COLORSPACES)}")
    px = np.asarray(pixels)
    if px.ndim == 2:
        px = px[:, :, None]  # OpenImageIO scrambles a 2-D array for a one-channel image (§1)
    if px.ndim != 3 or px.shape[0] == 0 or px.shape[1] == 0:
        raise ImageIOError(f"{path}: cannot write an image of shape {px.shape}")
    h, w, c = px.shape
    if fmt == "hdr" and c != 3:
        raise OptionError(f"{Path(path).name}: Radiance HDR stores exactly 3 channels, not {c}")
    if px.dtype.kind in "ui":
        # already quantised by the caller (e.g. a fused bake): it must be the stored type exactly
        if INTEGER_DTYPE.get(depth) != px.dtype:
            raise ImageIOError(f"{path}: {px.dtype} pixels cannot be stored at depth {depth}")
        stored = np.ascontiguousarray(px)
    elif px.dtype == np.float16 and depth == "half":  # already half (a bake that rounded as it went)
        stored = np.ascontiguousarray(px)
    else:
        stored = np.ascontiguousarray(quantise(px, depth))
    if fmt == "png":  # bakekit's own two-core encoder (bakekit/io/png.py)
        return _write_png(path, stored, colorspace, int(compression), attributes, progress)
    if fmt == "exr" and _openexr_writes(attributes, channel_names, c):
        return _write_exr(path, stored, compression, colorspace, progress)
    oiio = _oiio()
    spec = oiio.ImageSpec(w, h, c, _OIIO_TYPE[depth])
    spec.channelnames = channel_names or default_channel_names(c)
    spec.attribute("DateTime", "")  # no time stamp: same inputs, same bytes (§1)
    if c in (2, 4):
        spec.attribute("oiio:UnassociatedAlpha", 1)  # store values as given, never (un)premultiplied
    spec.attribute("oiio:ColorSpace", {"data": "raw", "srgb": "srgb_rec709_scene", "linear": "lin_rec709_scene"}[colorspace])
    if fmt == "exr":
        spec.attribute("compression", compression)
    for name, value in (attributes or {}).items():
        spec.attribute(name, value)
    with atomic_path(path) as tmp:

        def why(obj=None) -> str:  # OpenImageIO's error text, naming the target, not the hidden temporary
            return _error_text(obj).replace(str(tmp), str(path)).replace(tmp.name, Path(path).name)

        out = oiio.ImageOutput.create(str(tmp))
        if out is None:
            raise ImageIOError(f"{path}: cannot create a {fmt.upper()} writer: {why()}")
        written = False
        try:
            if not out.open(str(tmp), spec):
                raise ImageIOError(f"{path}: cannot open for writing: {why(out)}")
            if not out.write_image(stored):
                raise ImageIOError(f"{path}: cannot write pixels: {why(out)}")
            written = True
        finally:
            if not written:
                # abandoning the file (a failure or an interrupt): close it quietly, since libpng and libtiff
                # print their own complaints straight to stderr, which would break the one-line error
                with _quiet_stderr():
                    out.close()
        closed = out.close()
        if not closed:
            raise ImageIOError(f"{path}: cannot finish writing: {why(out)}")
        size = tmp.stat().st_size
        if size == 0:  # OpenImageIO can report success and write nothing (e.g. "textureformat" on scanline EXR)
            raise ImageIOError(f"{path}: the {fmt.upper()} writer wrote nothing: {why(out)}")
    if progress is not None:
        progress(1.0)
    return {"path": str(path), "width": w, "height": h, "channels": c, "depth": depth, "bytes": size}


_EXR_COMPRESSION_NAMES = {"none": "NO_COMPRESSION", "rle": "RLE_COMPRESSION", "zips": "ZIPS_COMPRESSION",
                          "zip": "ZIP_COMPRESSION", "piz": "PIZ_COMPRESSION", "pxr24": "PXR24_COMPRESSION",
                          "b44": "B44_COMPRESSION", "b44a": "B44A_COMPRESSION", "dwaa": "DWAA_COMPRESSION",
                          "dwab": "DWAB_COMPRESSION"}
_EXR_COLOR_INTEROP = {"data": "data", "srgb": "srgb_rec709_scene", "linear": "lin_rec709_scene"}


def _openexr_writes(attributes, channel_names, nchannels: int) -> bool:
    """Whether an EXR goes through :func:`_write_exr`: no extra attributes, the default channel names."""
    return not attributes and channel_names in (None, default_channel_names(nchannels))


def _write_exr(path, stored: np.ndarray, compression: str, colorspace: str, progress=None) -> dict:
    """A scanline EXR of ``stored`` ``(H, W, C)`` float16/float32 through the OpenEXR module, atomically.

    The file OpenImageIO would write, less its cost: the same channels (Y / R G / R G B / R G B A / channel0...),
    compression and ``colorInteropID``, and pixel chunks byte for byte the same (tests/test_images.py checks
    it); the header also carries OpenEXR's standard ``type`` attribute (``scanlineimage``), which the module
    always writes. Why: the OpenEXR module encodes a 1024^2 half RGB face in about half the CPU time of
    OpenImageIO's writer (0.05 s against 0.10 s here), and six faces are a third of a panorama-to-cube run.
    """
    h, w, c = stored.shape
    names = default_channel_names(c)
    if names in (("R", "G", "B"), ("R", "G", "B", "A")):
        channels = {"".join(names): stored}
    else:
        channels = {name: np.ascontiguousarray(stored[..., k]) for k, name in enumerate(names)}
    header = {"compression": exr_compression(compression), "colorInteropID": _EXR_COLOR_INTEROP[colorspace]}
    size = write_exr_file(path, header, channels)
    if progress is not None:
        progress(1.0)
    return {"path": str(path), "width": w, "height": h, "channels": c,
            "depth": "half" if stored.dtype == np.float16 else "float", "bytes": size}


def exr_compression(name: str):
    """The OpenEXR module's compression constant for bakekit's name of it (``zip``, ``piz``, ...)."""
    return getattr(_openexr(), _EXR_COMPRESSION_NAMES[name])


def write_exr_file(path, header: dict, channels: dict) -> int:
    """Write ``channels`` (name -> ``(H, W)`` or, for ``"RGB"``/``"RGBA"``, ``(H, W, 3|4)`` arrays) with
    ``header`` to ``path`` through the OpenEXR module, atomically (the one publish step); return the bytes
    written. The module flushes its last buffer on close without reporting a failure there (a full disk),
    so the file's chunk table is checked (:func:`_exr_chunks_complete`)."""
    OpenEXR = _openexr()
    with atomic_path(path) as tmp:
        try:
            with OpenEXR.File(header, channels) as exr:
                exr.write(str(tmp))
        except Exception as exc:  # noqa: BLE001 - the OpenEXR module raises plain exceptions
            raise ImageIOError(f"{path}: cannot write OpenEXR: {str(exc).replace(str(tmp), str(path))}") from None
        size = tmp.stat().st_size
        if not _exr_chunks_complete(tmp, size):
            raise ImageIOError(f"{path}: cannot write pixels: the file came out incomplete ({size} bytes; disk full?)")
    return size


def _exr_chunks_complete(path, size: int) -> bool:
    """Whether a single-part scanline EXR of ``size`` bytes holds its whole offset table and every chunk it
    lists, the last one ending at the end of the file (OpenEXR file layout: magic, version, header
    attributes ``name\0 type\0 int32 size, value``, a null byte, one uint64 offset per chunk, then chunks
    of ``int32 y, int32 data size, data``)."""
    import struct

    try:
        with open(path, "rb") as fh:
            data = fh.read(min(size, 1 << 16))
            pos = 8
            while data[pos] != 0:
                type_end = data.index(b"\0", data.index(b"\0", pos) + 1)
                pos = type_end + 5 + struct.unpack_from("<i", data, type_end + 1)[0]
            table = pos + 1
            first = struct.unpack_from("<Q", data, table)[0]
            count = (first - table) // 8
            if count < 1 or first > size:
                return False
            fh.seek(table)
            offsets = struct.unpack(f"<{count}Q", fh.read(8 * count))
            last = max(offsets)
            if any(o < first or o + 8 > size for o in offsets):
                return False
            fh.seek(last)
            _, length = struct.unpack("<ii", fh.read(8))
            return last + 8 + length == size
    except (OSError, IndexError, ValueError, struct.error):
        return False


__all__ = [
    "CHANNELS",
    "COLORSPACES",
    "DEFAULT_MAX_PIXELS",
    "DEPTHS",
    "Image",
    "format_of",
    "read_image",
    "resolve_output_format",
    "select_channel",
    "write_image",
]
