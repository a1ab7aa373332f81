"""The image I/O layer: formats, depths, data PNGs, determinism, atomic writes, checked errors."""
import os

import numpy as np
import pytest

from bakekit.errors import BakeError, ImageIOError, OptionError
from bakekit.io.images import read_image, resolve_output_format, select_channel, write_image
from bakekit.io.paths import atomic_path, check_outputs, write_depfile


def _png_chunks(path):
    data = open(path, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, chunks = 8, []
    while pos < len(data):
        length = int.from_bytes(data[pos:pos + 4], "big")
        chunks.append(data[pos + 4:pos + 8].decode())
        pos += 12 + length
    return chunks


@pytest.mark.parametrize("name,depth,exact", [("a.png", "8", 1 / 255), ("a.png", "16", 1 / 65535),
                                              ("a.exr", "half", 1e-3), ("a.exr", "float", 0.0),
                                              ("a.tif", "16", 1 / 65535)])
def test_round_trip_keeps_precision(tmp_path, rng, name, depth, exact):
    px = rng.random((7, 5, 3)).astype(np.float32)
    info = write_image(tmp_path / name, px, depth=depth)
    img = read_image(tmp_path / name)
    assert img.pixels.shape == (7, 5, 3) and img.depth == depth
    assert info["width"] == 5 and info["height"] == 7 and info["bytes"] == os.path.getsize(tmp_path / name)
    tolerance = exact / 2 + 1e-7 if depth in ("8", "16") else exact + 1e-7  # rounding: half a level
    assert np.abs(img.pixels - px).max() <= tolerance


def test_one_channel_image_is_not_scrambled(tmp_path):
    px = np.arange(12, dtype=np.float32).reshape(3, 4) / 11
    write_image(tmp_path / "g.png", px, depth="16")
    back = read_image(tmp_path / "g.png").pixels[..., 0]
    assert np.allclose(back, px, atol=1e-5)
    assert back[0, 1] > back[0, 0] and back[1, 0] > back[0, 3]  # row 0 first, rows in order


def test_data_png_has_no_colour_chunks_and_colour_png_has_srgb(tmp_path):
    write_image(tmp_path / "n.png", np.full((2, 2, 3), 0.5, np.float32))
    chunks = _png_chunks(tmp_path / "n.png")
    assert not {"sRGB", "gAMA", "cHRM", "iCCP", "tIME"} & set(chunks), chunks
    write_image(tmp_path / "c.png", np.full((2, 2, 3), 0.5, np.float32), colorspace="srgb")
    assert "sRGB" in _png_chunks(tmp_path / "c.png")


@pytest.mark.parametrize("name,depth", [("x.png", None), ("x.png", "16"), ("x.exr", None), ("x.exr", "float")])
def test_same_input_same_bytes(tmp_path, rng, name, depth):
    px = rng.random((16, 16, 3)).astype(np.float32)
    write_image(tmp_path / name, px, depth=depth)
    first = (tmp_path / name).read_bytes()
    os.utime(tmp_path / name, (0, 0))
    write_image(tmp_path / name, px, depth=depth)
    assert (tmp_path / name).read_bytes() == first


def test_exr_carries_no_datetime(tmp_path):
    write_image(tmp_path / "x.exr", np.zeros((2, 2, 3), np.float32))
    assert "DateTime" not in read_image(tmp_path / "x.exr").attributes


@pytest.mark.parametrize("name,depth", [("x.png", "half"), ("x.png", "float"), ("x.exr", "8"), ("x.exr", "16"),
                                        ("x.hdr", "8")])
def test_impossible_format_depth_pairs_are_usage_errors(name, depth):
    with pytest.raises(OptionError, match="cannot store depth"):
        resolve_output_format(name, depth)


def test_unknown_extension_and_compression_are_usage_errors():
    with pytest.raises(OptionError, match="cannot write .jpg"):
        resolve_output_format("x.jpg")
    with pytest.raises(OptionError, match="valid: none, rle"):
        resolve_output_format("x.exr", compression="lzma")
    assert resolve_output_format("x.exr") == ("exr", "half", "zip")
    assert resolve_output_format("x.png") == ("png", "8", "6")


def test_unreadable_inputs_name_the_file(tmp_path):
    (tmp_path / "empty.png").write_bytes(b"")
    (tmp_path / "junk.png").write_bytes(b"this is not a png at all")
    good = tmp_path / "good.png"
    write_image(good, np.random.default_rng(0).random((64, 64, 3)).astype(np.float32))
    (tmp_path / "trunc.png").write_bytes(good.read_bytes()[:200])
    for name, fragment in [("empty.png", "empty file"), ("junk.png", "cannot read"), ("trunc.png", "trunc.png"),
                           ("missing.png", "no such file")]:
        with pytest.raises(BakeError, match=fragment):
            read_image(tmp_path / name)
    with pytest.raises(BakeError, match="is a directory"):
        read_image(tmp_path)


def test_max_pixels_refuses_before_reading(tmp_path):
    write_image(tmp_path / "big.png", np.zeros((40, 50, 3), np.float32))
    with pytest.raises(ImageIOError, match="2000 pixels, over the limit of 1999"):
        read_image(tmp_path / "big.png", max_pixels=1999)


def test_select_channel(tmp_path):
    px = np.zeros((2, 2, 4), np.float32)
    px[..., 0], px[..., 1], px[..., 2], px[..., 3] = 1.0, 0.5, 0.25, 0.75
    write_image(tmp_path / "c.exr", px, depth="float")
    img = read_image(tmp_path / "c.exr")
    assert np.allclose(select_channel(img, "luma"), 0.2126 + 0.7152 * 0.5 + 0.0722 * 0.25)
    assert np.allclose(select_channel(img, "g"), 0.5)
    assert np.allclose(select_channel(img, "a"), 0.75)
    write_image(tmp_path / "rgb.png", px[..., :3])
    with pytest.raises(OptionError, match="no 'a' channel"):
        select_channel(read_image(tmp_path / "rgb.png"), "a")


def test_atomic_write_leaves_previous_output_on_failure(tmp_path):
    target = tmp_path / "out.png"
    write_image(target, np.zeros((2, 2, 3), np.float32))
    before = target.read_bytes()
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"partial")
            raise RuntimeError("bake failed half-way")
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.png"]


def test_failed_image_write_leaves_no_temporary(tmp_path, monkeypatch):
    import OpenImageIO as oiio

    class FailingOutput:
        def __init__(self, real):
            self.real = real

        def open(self, *a):
            return self.real.open(*a)

        def write_image(self, *a):
            return False

        def geterror(self):
            return "No space left on device"

        def close(self):
            return self.real.close()

    real_create = oiio.ImageOutput.create
    monkeypatch.setattr(oiio.ImageOutput, "create", lambda name: FailingOutput(real_create(name)))
    with pytest.raises(ImageIOError, match="No space left on device"):
        write_image(tmp_path / "x.tif", np.zeros((2, 2, 3), np.float32), depth="16")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ImageIOError, match="No space left on device"):  # an EXR OpenImageIO writes (attributes)
        write_image(tmp_path / "x.exr", np.zeros((2, 2, 3), np.float32), attributes={"bakekit:note": "x"})
    assert list(tmp_path.iterdir()) == []


def test_failed_openexr_write_leaves_no_temporary(tmp_path, monkeypatch):
    import OpenEXR

    class FailingFile:
        def __init__(self, *a):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *a):
            return False

        def write(self, name):
            with open(name, "wb") as fh:
                fh.write(b"v/1\x01")  # a few bytes, then the disk is full
            raise OSError("No space left on device")

    monkeypatch.setattr(OpenEXR, "File", FailingFile)
    with pytest.raises(ImageIOError, match="x.exr: cannot write OpenEXR: No space left on device"):
        write_image(tmp_path / "x.exr", np.zeros((2, 2, 3), np.float32))
    assert list(tmp_path.iterdir()) == []


def test_an_exr_cut_short_is_refused_not_published(tmp_path, monkeypatch):
    """The OpenEXR module does not report a failure of its last flush (a full disk at close): bakekit checks
    that every chunk the offset table lists is in the file."""
    import OpenEXR

    real = OpenEXR.File

    class ShortFile:
        def __init__(self, *a):
            self.real = real(*a)

        def __enter__(self):
            return self

        def __exit__(self, *a):
            return False

        def write(self, name):
            self.real.write(name)
            os.truncate(name, os.path.getsize(name) - 5)

    monkeypatch.setattr(OpenEXR, "File", ShortFile)
    with pytest.raises(ImageIOError, match="x.exr: cannot write pixels: the file came out incomplete"):
        write_image(tmp_path / "x.exr", np.random.default_rng(0).random((40, 40, 3)).astype(np.float32))
    assert list(tmp_path.iterdir()) == []


def test_failed_png_write_leaves_no_temporary(tmp_path, monkeypatch):
    import errno

    import bakekit.io.png as png

    def full_disk(fh, *args, **kwargs):
        fh.write(b"\x89PNG partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    (tmp_path / "x.png").write_bytes(b"previous")
    monkeypatch.setattr(png, "write_png", full_disk)
    with pytest.raises(ImageIOError, match="x.png: cannot write: No space left on device"):
        write_image(tmp_path / "x.png", np.zeros((2, 2, 3), np.float32))
    assert [p.name for p in tmp_path.iterdir()] == ["x.png"] and (tmp_path / "x.png").read_bytes() == b"previous"


@pytest.mark.parametrize("channels,depth", [(1, "8"), (2, "16"), (3, "8"), (3, "16"), (4, "8")])
def test_own_png_encoder_round_trips_through_openimageio(tmp_path, rng, channels, depth):
    """bakekit writes PNG itself (two cores); OpenImageIO and libpng must read back exactly what was stored."""
    from bakekit.io import png

    old = png.BLOCK_BYTES
    png.BLOCK_BYTES = 1000  # many deflate blocks and IDAT chunks even for a small image
    try:
        px = rng.random((67, 45, channels)).astype(np.float32)
        info = write_image(tmp_path / "x.png", px, depth=depth, attributes={"bakekit:note": "hello"})
    finally:
        png.BLOCK_BYTES = old
    img = read_image(tmp_path / "x.png")
    m = 255 if depth == "8" else 65535
    assert np.array_equal(np.round(img.pixels * m), np.floor(px * m + 0.5))
    assert img.attributes.get("bakekit:note") == "hello"
    assert info["bytes"] == (tmp_path / "x.png").stat().st_size
    chunks = _png_chunks(tmp_path / "x.png")
    assert chunks[0] == "IHDR" and chunks[-1] == "IEND" and chunks.count("IDAT") > 1
    # the IDAT chunks form one valid zlib stream: zlib itself checks the combined Adler-32
    import zlib

    data, pos, stream = (tmp_path / "x.png").read_bytes(), 8, b""
    while pos < len(data):
        length = int.from_bytes(data[pos:pos + 4], "big")
        if data[pos + 4:pos + 8] == b"IDAT":
            stream += data[pos + 8:pos + 8 + length]
        pos += 12 + length
    raw = zlib.decompress(stream)
    assert len(raw) == 67 * (1 + 45 * channels * (1 if depth == "8" else 2))


def test_check_outputs_refuses_inputs_and_missing_folders(tmp_path):
    inp = tmp_path / "in.png"
    inp.write_bytes(b"x")
    with pytest.raises(OptionError, match="would overwrite the input"):
        check_outputs([tmp_path / "." / "in.png"], [inp])
    os.symlink(inp, tmp_path / "link.png")
    with pytest.raises(OptionError, match="would overwrite the input"):
        check_outputs([tmp_path / "link.png"], [inp])
    with pytest.raises(BakeError, match="does not exist"):
        check_outputs([tmp_path / "nope" / "x.png"], [inp])
    with pytest.raises(OptionError, match="twice"):
        check_outputs([tmp_path / "a.png", tmp_path / "a.png"], [])


def test_depfile_escapes_spaces(tmp_path):
    write_depfile(tmp_path / "d.d", ["out dir/n.png"], ["in put.png", "in put.png", "b$.png"])
    assert (tmp_path / "d.d").read_text() == "out\\ dir/n.png: in\\ put.png b$$.png\n"


@pytest.mark.parametrize("channels", [2, 4])
def test_two_and_four_channel_pngs_keep_their_values(tmp_path, rng, channels):
    """A PNG's last channel is alpha to OpenImageIO; data maps must not be (un)premultiplied by it."""
    px = rng.random((5, 6, channels)).astype(np.float32)
    px[0, 0, -1] = 0.0  # zero "alpha" must not wipe the other channels
    write_image(tmp_path / "d.png", px, depth="8")
    back = read_image(tmp_path / "d.png").pixels
    assert np.abs(back - px).max() <= 0.5 / 255 + 1e-7


@pytest.mark.parametrize("name,oiio_type,exactness", [("h.tga", "uint8", 1 / 255), ("h.jpg", "uint8", 0.05),
                                                       ("h.hdr", "float", 0.01), ("h.tif", "uint16", 1 / 65535),
                                                       ("h.exr", "half", 1e-3)])
def test_reads_what_openimageio_writes(tmp_path, name, oiio_type, exactness):
    """Inputs in any format OpenImageIO reads, written here by OpenImageIO itself (not by bakekit)."""
    import OpenImageIO as oiio

    x = np.linspace(0.1, 0.9, 16, dtype=np.float32)
    px = np.repeat(np.stack([np.tile(x, (8, 1))] * 3, axis=-1), 1, axis=0)
    spec = oiio.ImageSpec(16, 8, 3, oiio_type)
    out = oiio.ImageOutput.create(str(tmp_path / name))
    assert out.open(str(tmp_path / name), spec) and out.write_image(px) and out.close()
    img = read_image(tmp_path / name)
    assert img.pixels.shape == (8, 16, 3) and img.pixels.dtype == np.float32
    assert np.abs(img.pixels - px).max() <= exactness
    assert img.is_integer == (oiio_type.startswith("uint"))


# ---------------------------------------------------------------------------------------------------
# EXR through the OpenEXR module: the same values and bytes OpenImageIO reads and writes
# ---------------------------------------------------------------------------------------------------


def _exr_attributes(data: bytes):
    """The header attributes of a single-part EXR, ``[(name, start, end)]``, and where the header ends."""
    import struct

    pos, out = 8, []
    while data[pos] != 0:
        start = pos
        name = data[pos:data.index(b"\0", pos)]
        type_end = data.index(b"\0", pos + len(name) + 1)
        pos = type_end + 5 + struct.unpack_from("<i", data, type_end + 1)[0]
        out.append((name, start, pos))
    return out, pos + 1


def _without_type_attribute(data: bytes) -> bytes:
    """The file without its ``type`` attribute, every offset in the chunk table moved back to match."""
    import struct

    attrs, end = _exr_attributes(data)
    (_, start, stop), = [a for a in attrs if a[0] == b"type"]
    cut = stop - start
    data = data[:start] + data[stop:]
    end -= cut
    count = (struct.unpack_from("<Q", data, end)[0] - cut - end) // 8
    offsets = struct.unpack_from(f"<{count}Q", data, end)
    return data[:end] + struct.pack(f"<{count}Q", *[o - cut for o in offsets]) + data[end + 8 * count:]


@pytest.mark.parametrize("compression", ["none", "rle", "zips", "zip", "piz", "pxr24", "b44", "b44a", "dwaa", "dwab"])
def test_openexr_writes_the_file_openimageio_would(tmp_path, monkeypatch, compression):
    """Same header (but OpenEXR's standard ``type`` attribute, which the module always adds) and the same
    pixel chunks, byte for byte, for every channel count, depth and colour space."""
    from bakekit.io import images

    rng = np.random.default_rng(0)
    for depth in ("half", "float"):
        for c in (1, 2, 3, 4, 5):
            cs = ("data", "linear", "srgb")[c % 3]
            px = (rng.random((70, 37, c)) * 4).astype(np.float32)
            write_image(tmp_path / "new.exr", px, depth=depth, compression=compression, colorspace=cs)
            with monkeypatch.context() as m:
                m.setattr(images, "_openexr_writes", lambda *a: False)
                write_image(tmp_path / "oiio.exr", px, depth=depth, compression=compression, colorspace=cs)
            new = (tmp_path / "new.exr").read_bytes()
            assert b"type\0string\0" in new
            assert _without_type_attribute(new) == (tmp_path / "oiio.exr").read_bytes(), (depth, c, cs)


def test_openexr_reads_what_openimageio_reads(tmp_path, monkeypatch):
    from bakekit.io import images
    from bakekit.io.envmaps import write_exr_envmap

    rng = np.random.default_rng(1)
    files = []
    for c in (1, 2, 3, 4, 5):
        for depth in ("half", "float"):
            px = (rng.random((13, 21, c)) * 5).astype(np.float32)
            px[0, 0, 0], px[1, 2, 0], px[2, 1, 0] = np.nan, np.inf, -3.0
            files.append(tmp_path / f"{c}{depth}.exr")
            write_image(files[-1], px, depth=depth, attributes={"bakekit:note": "x"} if c == 4 else None)
    files.append(tmp_path / "env.exr")
    write_exr_envmap(files[-1], rng.random((8, 16, 3)).astype(np.float32), "latlong")
    used = []
    real = images._read_plain_exr
    monkeypatch.setattr(images, "_read_plain_exr", lambda *a: used.append(real(*a) is not None) or real(*a))
    for path in files:
        for native in (False, True):
            ours = read_image(path, native=native)
            with monkeypatch.context() as m:
                m.setattr(images, "_read_plain_exr", lambda *a: None)
                theirs = read_image(path, native=native)
            assert ours.pixels.dtype == theirs.pixels.dtype and ours.pixels.shape == theirs.pixels.shape
            np.testing.assert_array_equal(ours.pixels, theirs.pixels)
            assert (ours.depth, ours.channel_names, ours.envmap) == (theirs.depth, theirs.channel_names, theirs.envmap)
            assert ours.attributes == theirs.attributes and dict(ours.attributes) == theirs.attributes
    # Y, R G, R G B, R G B A (with an attribute of its own) through the OpenEXR module; five channels not
    assert used == [c != 5 for c in (1, 2, 3, 4, 5) for _ in ("half", "float") for _ in (False, True)] + [True, True]
    env = read_image(files[-1])
    assert env.envmap == "latlong" and env.attributes["textureformat"].startswith("LatLong")
    assert read_image(files[7]).attributes["bakekit:note"] == "x" and "DateTime" not in read_image(files[7]).attributes


def test_exr_files_openexr_does_not_read_plainly_go_to_openimageio(tmp_path, monkeypatch):
    """Tiled files and data windows off the origin are OpenImageIO's; a truncated file keeps its message."""
    import OpenImageIO as oiio

    from bakekit.io import images

    px = np.random.default_rng(2).random((20, 24, 3)).astype(np.float32)
    tiled = tmp_path / "tiled.exr"
    spec = oiio.ImageSpec(24, 20, 3, "float")
    spec.tile_width = spec.tile_height = 16
    out = oiio.ImageOutput.create(str(tiled))
    assert out.open(str(tiled), spec) and out.write_image(px) and out.close()
    window = tmp_path / "window.exr"
    spec = oiio.ImageSpec(24, 20, 3, "float")
    spec.x, spec.y = 3, 2
    out = oiio.ImageOutput.create(str(window))
    assert out.open(str(window), spec) and out.write_image(px) and out.close()
    used = []
    real = images._read_plain_exr
    monkeypatch.setattr(images, "_read_plain_exr", lambda *a: used.append(real(*a) is not None) or real(*a))
    for path in (tiled, window):
        np.testing.assert_array_equal(read_image(path).pixels, px)
    assert used == [False, False]
    good = tmp_path / "good.exr"
    write_image(good, px, depth="float")
    (tmp_path / "cut.exr").write_bytes(good.read_bytes()[:-100])
    with pytest.raises(ImageIOError, match="cut.exr: cannot read"):
        read_image(tmp_path / "cut.exr")


def test_a_damaged_exr_is_one_error_and_nothing_on_stdout_or_stderr(tmp_path, capfd):
    """The OpenEXR module prints a warning on stdout for a damaged file and OpenEXR's core writes to fd 2:
    neither may reach the user (a --json summary is on stdout); the error is OpenImageIO's one line."""
    good = tmp_path / "good.exr"
    write_image(good, np.random.default_rng(4).random((200, 64, 3)).astype(np.float32), depth="float")
    data = good.read_bytes()
    for name, damaged in (("cut.exr", data[: len(data) // 2]), ("short.exr", data[:-100])):
        (tmp_path / name).write_bytes(damaged)
        capfd.readouterr()
        with pytest.raises(ImageIOError, match=f"{name}: cannot read"):
            read_image(tmp_path / name)
        out, err = capfd.readouterr()
        assert out == "" and err == ""
