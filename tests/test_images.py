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
        write_image(tmp_path / "x.exr", np.zeros((2, 2, 3), np.float32))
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
