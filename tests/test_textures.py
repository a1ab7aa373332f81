"""KTX2 and DDS files checked by parsers written here from the specifications, not by the writers' code;
packed-float rounding against brute force; BCn blocks decoded by texture2ddecoder (an independent decoder)."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from bakekit import texformats as tf
from bakekit.encode import quantise
from bakekit.errors import OptionError
from bakekit.io.textures import write_texture

KTX2_ID = b"\xabKTX 20\xbb\r\n\x1a\n"
BLOCK = {"rgba8": (1, 4), "rg8": (1, 2), "rgba16f": (1, 8), "b10g11r11": (1, 4), "rgb9e5": (1, 4),
         "bc5": (4, 16), "bc7": (4, 16), "bc6h": (4, 16)}
VK = {"rgba8": 37, "rg8": 16, "rgba16f": 97, "b10g11r11": 122, "rgb9e5": 123, "bc5": 141, "bc7": 145, "bc6h": 143}
TYPE_SIZE = {"rgba8": 1, "rg8": 1, "rgba16f": 2, "b10g11r11": 4, "rgb9e5": 4, "bc5": 1, "bc7": 1}
DXGI = {"rgba8": 28, "rg8": 49, "rgba16f": 10, "b10g11r11": 26, "rgb9e5": 67, "bc5": 83, "bc7": 98, "bc6h": 95}


def parse_ktx2(data: bytes) -> dict:
    """Parse a KTX2 file and assert the specification's structural rules on the way."""
    assert data[:12] == KTX2_ID
    (vk, type_size, w, h, d, layers, faces, level_count, scheme) = struct.unpack_from("<9I", data, 12)
    dfd_off, dfd_len, kvd_off, kvd_len, sgd_off, sgd_len = struct.unpack_from("<4I2Q", data, 48)
    n_levels = max(1, level_count)
    index = [struct.unpack_from("<3Q", data, 80 + 24 * p) for p in range(n_levels)]
    assert d == 0 and layers == 0 and faces in (1, 6) and scheme == 0 and sgd_off == sgd_len == 0
    assert level_count <= math.floor(math.log2(max(w, h))) + 1
    # DFD right after the level index; dfdTotalSize == dfdByteLength == kvdByteOffset - dfdByteOffset
    assert dfd_off == 80 + 24 * n_levels
    (total,) = struct.unpack_from("<I", data, dfd_off)
    assert total == dfd_len == kvd_off - dfd_off
    word0, version, block_size = struct.unpack_from("<IHH", data, dfd_off + 4)
    assert word0 == 0 and version == 2 and block_size == total - 4 and (block_size - 24) % 16 == 0
    model, primaries, transfer, flags = struct.unpack_from("<4B", data, dfd_off + 12)
    dims = struct.unpack_from("<4B", data, dfd_off + 16)
    planes = struct.unpack_from("<8B", data, dfd_off + 20)
    samples = [struct.unpack_from("<HBB4BII", data, dfd_off + 28 + 16 * i) for i in range((block_size - 24) // 16)]
    # key/value data: the length rule, sorted keys, no repeats
    kv, pos = {}, kvd_off
    while pos < kvd_off + kvd_len:
        (n,) = struct.unpack_from("<I", data, pos)
        key, value = data[pos + 4:pos + 4 + n].split(b"\0", 1)
        kv[key.decode()] = value
        pos += 4 + n + (-n % 4)
    assert pos == kvd_off + kvd_len
    assert list(kv) == sorted(kv)
    return dict(vk=vk, type_size=type_size, w=w, h=h, faces=faces, levels=index, dfd=(model, primaries, transfer,
                flags, dims, planes, samples), kv=kv, kvd_end=kvd_off + kvd_len)


def check_level_layout(info: dict, data: bytes, block: int, block_bytes: int):
    """Level index rules: level 0 first in the index, smallest level first in the file, lcm alignment,
    byte lengths from the spec's block formula, zero padding, the file ending with level 0."""
    align = math.lcm(block_bytes, 4)
    w, h, faces = info["w"], info["h"], info["faces"]
    prev_end = info["kvd_end"]
    for p in reversed(range(len(info["levels"]))):
        offset, length, uncompressed = info["levels"][p]
        lw, lh = max(1, w >> p), max(1, h >> p)
        expect = faces * max(1, math.ceil(lw / block)) * max(1, math.ceil(lh / block)) * block_bytes
        assert length == uncompressed == expect, (p, length, expect)
        assert uncompressed % faces == 0
        assert offset % align == 0 and offset >= prev_end and offset - prev_end < align
        assert data[prev_end:offset] == b"\0" * (offset - prev_end)
        prev_end = offset + length
    assert prev_end == len(data)
    offsets = [lv[0] for lv in info["levels"]]
    assert offsets == sorted(offsets, reverse=True)  # level 0 is last in the file


def level_chain(shape, channels, rng, hdr=False):
    h, w = shape
    out = []
    for k in range(max(h, w).bit_length()):
        lh, lw = max(1, h >> k), max(1, w >> k)
        a = rng.random((lh, lw, channels)).astype(np.float32)
        out.append(a * 40.0 if hdr else a)
    return out


@pytest.mark.parametrize("name", ["rgba8", "rg8", "rgba16f", "b10g11r11", "rgb9e5"])
@pytest.mark.parametrize("shape", [(16, 16), (5, 12), (1, 3)])
def test_ktx2_2d_follows_the_spec_and_round_trips(tmp_path, rng, name, shape):
    fmt = tf.FORMATS[name]
    levels = level_chain(shape, fmt.channels, rng, hdr=fmt.hdr)
    path = tmp_path / "t.ktx2"
    write_texture(path, levels, name)
    data = path.read_bytes()
    info = parse_ktx2(data)
    assert (info["vk"], info["type_size"], info["w"], info["h"], info["faces"]) == (VK[name], TYPE_SIZE[name],
                                                                                     shape[1], shape[0], 1)
    assert info["kv"]["KTXorientation"] == b"ru\0"
    model, primaries, transfer, flags, dims, planes, samples = info["dfd"]
    assert (model, primaries, transfer, dims, planes[0]) == (1, 1, 1, (0, 0, 0, 0), BLOCK[name][1])
    assert sum(s[1] + 1 for s in samples if not s[2] & 0x20) + (5 if name == "rgb9e5" else 0) == 8 * BLOCK[name][1]
    check_level_layout(info, data, *BLOCK[name])
    for p, level in enumerate(levels):
        offset, length, _ = info["levels"][p]
        raw = data[offset:offset + length]
        lh, lw = level.shape[:2]
        first_row_is_bottom = level[::-1]
        if name in ("rgba8", "rg8"):
            got = np.frombuffer(raw, np.uint8).reshape(lh, lw, fmt.channels)
            assert (got == quantise(first_row_is_bottom, "8")).all()
        elif name == "rgba16f":
            got = np.frombuffer(raw, "<f2").reshape(lh, lw, 4)
            assert (got == first_row_is_bottom.astype(np.float16)).all()
        else:
            words = np.frombuffer(raw, "<u4").reshape(lh, lw)
            unpack = tf.unpack_b10g11r11 if name == "b10g11r11" else tf.unpack_rgb9e5
            rel = 2.0 ** -6 if name == "b10g11r11" else 2.0 ** -8
            np.testing.assert_allclose(unpack(words), first_row_is_bottom, rtol=rel, atol=40 * 2.0 ** -9)


def test_ktx2_cube_map_is_rd_faces_in_gl_order(tmp_path, rng):
    levels = [rng.random((6, 8 >> k, 8 >> k, 4)).astype(np.float32) for k in range(4)]
    path = tmp_path / "c.ktx2"
    write_texture(path, levels, "rgba8", cube=True)
    data = path.read_bytes()
    info = parse_ktx2(data)
    assert info["faces"] == 6 and info["kv"]["KTXorientation"] == b"rd\0"
    check_level_layout(info, data, 1, 4)
    offset, length, _ = info["levels"][1]
    got = np.frombuffer(data[offset:offset + length], np.uint8).reshape(6, 4, 4, 4)
    assert (got == quantise(levels[1], "8")).all()  # faces +X..-Z, row 0 first: no flip


def test_bad_chains_are_refused(tmp_path, rng):
    with pytest.raises(OptionError, match="level 1"):
        write_texture(tmp_path / "x.ktx2", [rng.random((8, 8, 4)), rng.random((3, 4, 4))], "rgba8")
    with pytest.raises(OptionError, match=r"\.ktx2 or \.dds"):
        write_texture(tmp_path / "x.png", [rng.random((8, 8, 4))], "rgba8")
    with pytest.raises(OptionError, match="texture_format"):
        write_texture(tmp_path / "x.ktx2", [rng.random((8, 8, 4))], "astc")
    assert not list(tmp_path.iterdir())


def parse_dds(data: bytes) -> dict:
    assert data[:4] == b"DDS "
    size, flags, h, w, pitch, depth, mips = struct.unpack_from("<7I", data, 4)
    assert size == 124
    pf_size, pf_flags, fourcc = struct.unpack_from("<II4s", data, 4 + 72)
    caps, caps2 = struct.unpack_from("<2I", data, 4 + 104)
    dxgi, dim, misc, array, misc2 = struct.unpack_from("<5I", data, 128)
    assert pf_size == 32 and pf_flags & 0x4 and fourcc == b"DX10" and dim == 3 and array == 1
    return dict(flags=flags, h=h, w=w, pitch=pitch, mips=mips, caps=caps, caps2=caps2, dxgi=dxgi, misc=misc)


@pytest.mark.parametrize("name", ["rgba8", "rgba16f", "rgb9e5"])
def test_dds_header_and_face_major_level_order(tmp_path, rng, name):
    fmt = tf.FORMATS[name]
    levels = [rng.random((6, 4 >> k, 4 >> k, fmt.channels)).astype(np.float32) for k in range(3)]
    path = tmp_path / "c.dds"
    write_texture(path, levels, name, cube=True)
    data = path.read_bytes()
    info = parse_dds(data)
    assert (info["w"], info["h"], info["mips"], info["dxgi"]) == (4, 4, 3, DXGI[name])
    assert info["misc"] == 0x4 and info["caps2"] == 0x200 | 0xFC00 and info["flags"] & 0x8
    assert info["pitch"] == 4 * BLOCK[name][1]
    per_face = sum(BLOCK[name][1] * (4 >> k) ** 2 for k in range(3))
    assert len(data) == 148 + 6 * per_face
    if name == "rgba8":  # face 1's level 2 (1x1) sits after face 0's three levels and face 1's first two
        pos = 148 + per_face + 4 * (16 + 4)
        assert data[pos:pos + 4] == quantise(levels[2][1], "8").tobytes()


def test_dds_2d_is_stored_top_row_first(tmp_path, rng):
    level = rng.random((4, 8, 4)).astype(np.float32)
    write_texture(tmp_path / "t.dds", [level], "rgba8")
    data = (tmp_path / "t.dds").read_bytes()
    info = parse_dds(data)
    assert info["mips"] == 1 and info["misc"] == 0 and info["caps2"] == 0
    assert data[148:] == quantise(level, "8").tobytes()


# ---------------------------------------------------------------------------------------------------
# packed floats
# ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("bits", [6, 5])
def test_ufloat_rounds_to_nearest_even_like_brute_force(bits, rng):
    codes = np.arange(31 << bits)  # every finite code
    values = tf.ufloat_to_float(codes, bits)
    assert (np.diff(values) > 0).all()
    assert values[-1] == (65024.0 if bits == 6 else 64512.0)
    x = np.concatenate([rng.random(4000) * 10.0 ** rng.uniform(-7, 4.8, 4000),
                        (values[:-1] + values[1:]) / 2,  # exact ties
                        values]).astype(np.float32)
    got = tf.float_to_ufloat(x, bits)
    xv = x.astype(np.float64)
    i = np.clip(np.searchsorted(values, xv), 1, len(values) - 1)
    lo, hi = values[i - 1], values[i]
    pick_hi = (xv - lo > hi - xv) | ((xv - lo == hi - xv) & (i % 2 == 0))
    expect = np.where(xv >= values[-1], len(values) - 1, np.where(pick_hi, i, i - 1))
    assert (got == expect).all()
    special = tf.float_to_ufloat(np.array([-1.0, -0.0, np.inf, np.nan, 1e9], dtype=np.float32), bits)
    assert special[0] == special[1] == 0 and special[2] == 31 << bits and special[4] == (31 << bits) - 1
    assert special[3] >> bits == 31 and special[3] & ((1 << bits) - 1)


def test_b10g11r11_bit_layout():
    word = tf.pack_b10g11r11(np.array([1.0, 2.0, 0.5], dtype=np.float32))
    assert word == (15 << 6) | ((16 << 6) << 11) | ((14 << 5) << 22)


def test_rgb9e5_follows_the_shared_exponent_rule(rng):
    one = tf.pack_rgb9e5(np.array([1.0, 0.0, 0.0], dtype=np.float32))
    assert one == 256 | (16 << 27)
    assert tf.unpack_rgb9e5(tf.pack_rgb9e5(np.array([1e6, np.nan, -3], dtype=np.float32))).tolist() == [65408, 0, 0]
    x = (rng.random((5000, 3)) * 10.0 ** rng.uniform(-6, 4.5, (5000, 1))).astype(np.float32)
    words = tf.pack_rgb9e5(x)
    e = (words >> 27).astype(np.int64)
    decoded = tf.unpack_rgb9e5(words)
    step = np.ldexp(1.0, e - 24)[:, None]
    assert (np.abs(decoded - x) <= step / 2 + 1e-12).all()  # each channel rounded in the shared step
    top = np.max(np.stack([words & 511, (words >> 9) & 511, (words >> 18) & 511], -1), -1)
    # the exponent is the smallest that holds the largest channel: its mantissa needs the top bit
    assert ((top >= 256) | (e == 0) | (x.max(axis=1) < np.ldexp(1.0, e - 16))).all()


# ---------------------------------------------------------------------------------------------------
# block compression, decoded by texture2ddecoder
# ---------------------------------------------------------------------------------------------------


def bgra_to_rgba(raw, h, w):
    a = np.frombuffer(raw, np.uint8).reshape(h, w, 4)
    return a[..., [2, 1, 0, 3]]


@pytest.mark.parametrize("shape", [(16, 16), (6, 10), (1, 1)])
def test_bc5_and_bc7_round_trip_through_texture2ddecoder(tmp_path, shape):
    t2d = pytest.importorskip("texture2ddecoder")
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    smooth = np.stack([(xx + 0.5) / w, (yy + 0.5) / h, 0.5 + 0 * xx, 1 + 0 * xx], -1).astype(np.float32)
    for name, decode in (("bc5", t2d.decode_bc5), ("bc7", t2d.decode_bc7)):
        path = tmp_path / f"{name}.ktx2"
        write_texture(path, [smooth], name)
        data = path.read_bytes()
        info = parse_ktx2(data)
        assert info["vk"] == VK[name] and info["dfd"][4][:2] == (3, 3) and info["dfd"][5][0] == 16
        check_level_layout(info, data, 4, 16)
        offset, length, _ = info["levels"][0]
        bw, bh = -(-w // 4) * 4, -(-h // 4) * 4
        got = bgra_to_rgba(decode(data[offset:offset + length], bw, bh), bh, bw)[:h, :w]
        want = quantise(smooth[::-1], "8")  # KTX2 rows: bottom first
        ch = 2 if name == "bc5" else 4
        err = np.abs(got[..., :ch].astype(int) - want[..., :ch].astype(int))
        # smooth ramps: BC5 interpolates 8 levels per channel per block (measured <= 4 here); etcpak's fast
        # BC7 (bc7enc defaults) quantises ramps coarser (measured 12); layout mistakes (channel swaps,
        # flipped blocks or rows) give errors of a large part of 255
        # BC5 bound: a 4-texel ramp of step s spans 3 s, split in 7 intervals (half of one at worst), plus
        # texture2ddecoder's truncation and the 8-bit rounding
        step = 255.0 / min(w, h)
        assert err.max() <= (3 * step / 14 + 1.5 if name == "bc5" else 16), (name, err.max())
        flipped = np.abs(got[..., :ch].astype(int) - want[::-1][..., :ch].astype(int)).max()
        assert h < 4 or flipped > 40


def test_dfd_samples_describe_the_texels(tmp_path, rng):
    """The basic DFD's samples (bitOffset, bitLength - 1, channelType | qualifiers, lower, upper), read back."""
    expect = {
        "rg8": [(0, 7, 0, 0, 255), (8, 7, 1, 0, 255)],
        "rgba16f": [(16 * i, 15, ch | 0xC0, 0xBF800000, 0x3F800000) for i, ch in enumerate((0, 1, 2, 15))],
        "b10g11r11": [(0, 10, 0x80, 0, 0x3F800000), (11, 10, 0x81, 0, 0x3F800000), (22, 9, 0x82, 0, 0x3F800000)],
        "bc5": [(0, 63, 0, 0, 0xFFFFFFFF), (64, 63, 1, 0, 0xFFFFFFFF)],
        "bc7": [(0, 127, 0, 0, 0xFFFFFFFF)],
    }
    models = {"rg8": 1, "rgba16f": 1, "b10g11r11": 1, "bc5": 132, "bc7": 134}
    for name, samples in expect.items():
        fmt = tf.FORMATS[name]
        write_texture(tmp_path / f"{name}.ktx2", [rng.random((8, 8, fmt.channels)).astype(np.float32)], name)
        info = parse_ktx2((tmp_path / f"{name}.ktx2").read_bytes())
        model, _, _, _, _, _, got = info["dfd"]
        assert model == models[name]
        assert [(s[0], s[1], s[2], s[7], s[8]) for s in got] == samples, name
        assert all(s[3:7] == (0, 0, 0, 0) for s in got)


# ---------------------------------------------------------------------------------------------------
# bakekit's BC5 (RGTC2) encoder, against the RGTC definition
# ---------------------------------------------------------------------------------------------------


def bc4_palettes(raw: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Every BC4 block of ``raw`` (red, green, red, ... for BC5) decoded from the definition (Khronos DFS,
    RGTC; exact arithmetic): ``(palette (N, 8), indices (N, 16))``."""
    b = np.frombuffer(bytes(raw), np.uint8).reshape(-1, 8).astype(np.int64)
    r0, r1 = b[:, 0].astype(float), b[:, 1].astype(float)
    bits = sum(b[:, 2 + i] << (8 * i) for i in range(6))
    idx = np.stack([(bits >> (3 * i)) & 7 for i in range(16)], 1)
    eight = np.stack([r0, r1] + [((8 - i) * r0 + (i - 1) * r1) / 7 for i in range(2, 8)], 1)
    six = np.stack([r0, r1] + [((6 - i) * r0 + (i - 1) * r1) / 5 for i in range(2, 6)] + [0 * r0, 0 * r0 + 255], 1)
    return np.where((r0 > r1)[:, None], eight, six), idx


def bc5_blocks_of(rg: np.ndarray) -> np.ndarray:
    """``(H, W, 2)`` (multiples of 4) as BC4 source blocks in file order: ``(N, 16)``, red then green per block."""
    h, w = rg.shape[:2]
    return rg.reshape(h // 4, 4, w // 4, 4, 2).transpose(0, 2, 4, 1, 3).reshape(-1, 16)


def test_bc5_encoder_is_lossless_on_narrow_blocks_and_nearest_otherwise(rng):
    from bakekit.blockcompress import bc5_encode

    h, w = 64, 64
    spread = rng.integers(0, 256, (h // 4, w // 4, 2))  # a range per block and channel, 0 .. 255
    base = rng.integers(0, 256, (h // 4, w // 4, 2))
    offsets = rng.random((h // 4, 4, w // 4, 4, 2)) * spread[:, None, :, None, :]
    rg = np.clip(base[:, None, :, None, :] + offsets - spread[:, None, :, None, :] // 2, 0, 255)
    rg = rg.reshape(h, w, 2).astype(np.uint8)
    rg[:8, :8] = 128  # flat blocks (the flat normal)
    rg[8:12, :4] = [250, 3]  # narrow blocks at both ends of the range
    rg[9, 1] = [255, 0]
    raw = bc5_encode(rg)
    assert len(raw) == (h // 4) * (w // 4) * 16
    palette, idx = bc4_palettes(raw)
    values = bc5_blocks_of(rg).astype(float)
    decoded = np.take_along_axis(palette, idx, 1)
    err = np.abs(decoded - values)
    span = values.max(1) - values.min(1)
    narrow = span <= 7
    assert narrow.sum() > 20 and (~narrow).sum() > 200
    assert (err[narrow] == 0).all()  # eight consecutive integers hold every value exactly
    best = np.abs(values[:, :, None] - palette[:, None, :]).min(2)  # the nearest entry of the block's palette
    assert np.allclose(err, best)
    assert (err <= span[:, None] / 14 + 1e-9).all()
    assert (palette[:, 0] > palette[:, 1]).all()  # always the eight-value mode
    assert (decoded.reshape(-1, 2, 16)[[0, 1, 16, 17]] == 128).all()  # the flat blocks stay exactly 128


def test_bc5_bytes_do_not_depend_on_the_thread_count(rng, monkeypatch):
    from bakekit import parallel
    from bakekit.blockcompress import bc5_encode

    rg = rng.integers(0, 256, (260, 36, 2)).astype(np.uint8)  # many row blocks, padded
    many = bytes(bc5_encode(rg))
    monkeypatch.setattr(parallel, "available_cpus", lambda: 1)
    assert bytes(bc5_encode(rg)) == many


def test_bc5_texture2ddecoder_reads_the_blocks_as_the_definition_does(rng):
    t2d = pytest.importorskip("texture2ddecoder")
    from bakekit.blockcompress import bc5_encode

    rg = rng.integers(0, 256, (32, 48, 2)).astype(np.uint8)
    raw = bytes(bc5_encode(rg))
    palette, idx = bc4_palettes(raw)
    exact = np.take_along_axis(palette, idx, 1).reshape(8, 12, 2, 4, 4).transpose(0, 3, 1, 4, 2).reshape(32, 48, 2)
    got = bgra_to_rgba(t2d.decode_bc5(raw, 48, 32), 32, 48)[..., :2]
    assert (got == np.floor(exact)).all()  # texture2ddecoder truncates the interpolation


# ---------------------------------------------------------------------------------------------------
# bakekit's BC6H encoder, against a decoder written here from the BPTC definition
# ---------------------------------------------------------------------------------------------------

BPTC_WEIGHTS_4 = [0, 4, 9, 13, 17, 21, 26, 30, 34, 38, 43, 47, 51, 55, 60, 64]


def bc6h_decode_mode11(raw: bytes) -> np.ndarray:
    """Unsigned BC6H blocks of mode 11 decoded bit by bit (Khronos DFS "BC6H"; D3D11 "BC6H format"), to half
    bit patterns ``(N, 16, 3)``: any other mode is a failure here."""
    out = []
    for k in range(len(raw) // 16):
        v = int.from_bytes(bytes(raw[16 * k:16 * k + 16]), "little")

        def bits(start, n):
            return (v >> start) & ((1 << n) - 1)

        assert bits(0, 2) == 3 and bits(2, 3) == 0, "mode 11 is 00011"
        e0 = [bits(5 + 10 * c, 10) for c in range(3)]
        e1 = [bits(35 + 10 * c, 10) for c in range(3)]
        index = [bits(65, 3)] + [bits(68 + 4 * (t - 1), 4) for t in range(1, 16)]

        def unquantise(x):
            return 0 if x == 0 else 0xFFFF if x == 1023 else ((x << 16) + 0x8000) >> 10

        block = []
        for i in index:
            wgt = BPTC_WEIGHTS_4[i]
            block.append([((((64 - wgt) * unquantise(a) + wgt * unquantise(b) + 32) >> 6) * 31) >> 6
                          for a, b in zip(e0, e1)])
        out.append(block)
    return np.array(out, dtype=np.uint16)


def bc6h_image(blocks: np.ndarray, h: int, w: int) -> np.ndarray:
    """Decoded blocks ``(N, 16, 3)`` in file order to an ``(h, w, 3) float32`` image."""
    bh, bw = -(-h // 4), -(-w // 4)
    pattern = blocks.reshape(bh, bw, 4, 4, 3).transpose(0, 2, 1, 3, 4).reshape(4 * bh, 4 * bw, 3)[:h, :w]
    return np.ascontiguousarray(pattern).view(np.float16).astype(np.float32)


def test_bc6h_decodes_to_the_source_halves_within_the_mode_11_bound(rng):
    """Texels on a line in half-bit space (grey ramps: r = g = b) are what one region represents; the error
    then comes from the 10-bit endpoints (at most 48 of the 16-bit interpolation domain, 48 * 31/64 half
    steps) and the nearest of 16 weights (the widest gap is 5/64 of the span), plus one step of rounding:
    the block's RMS error in half bits is within that."""
    from bakekit.blockcompress import bc6h_encode, half_bits

    n = 4 * 16
    grey = 10.0 ** rng.uniform(-3, 3.5, (n // 4, n // 4))[:, None, :, None] * (1 + 0.3 * rng.random((n // 4, 4, n // 4, 4)))
    img = np.repeat(grey.reshape(n, n)[..., None], 3, axis=2).astype(np.float32)
    decoded = bc6h_decode_mode11(bytes(bc6h_encode(img)))
    source = bc5_blocks_of_rgb(half_bits(img))
    d = decoded.astype(float) - source
    span = (source.max(1) - source.min(1)).max(1) * 64 / 31  # in the interpolation domain
    bound = (48 + 2.5 * span / 64 + 1) * 31 / 64 + 1
    rms = np.sqrt((d * d).mean(axis=(1, 2)))
    assert (rms <= bound).all(), (rms / bound).max()
    rel = np.abs(bc6h_image(decoded, n, n) - img.astype(np.float16)) / img.astype(np.float16)
    assert rel.mean() < 0.01  # figures for the record: about 0.3 % here


def bc5_blocks_of_rgb(a: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` (multiples of 4) as ``(N, 16, 3)`` blocks in file order, texel ``4 y + x``."""
    h, w = a.shape[:2]
    return a.reshape(h // 4, 4, w // 4, 4, 3).transpose(0, 2, 1, 3, 4).reshape(-1, 16, 3)


def test_bc6h_flat_blocks_and_the_unsigned_range():
    """Flat grey blocks: the codes just outside the value span one code step (64 in the 16-bit domain), which
    the 16 weights divide into gaps of at most 5: within 2.5 + 1/2 (rounding) there, 3 * 31/64 + 1 half steps
    after the final scaling and its floor, so at most 2. Flat colours share one index over three channels
    whose codes each span one step: up to half a step (32) apart, (32 + 3) * 31/64 + 1 half steps, at most 17.
    0 and 65504 are endpoints exactly. Negatives, NaN and -inf store 0, +inf and values past 65504 store
    65504 (the format is unsigned)."""
    from bakekit.blockcompress import bc6h_encode

    values = [0.0, 1e-5, 0.018, 0.5, 1.0, 3.3, 250.0, 4096.5, 65504.0, -2.0, np.nan, np.inf, -np.inf, 1e6, -0.0]
    row = np.repeat(np.array(values, np.float32), 4)  # one flat 4 x 4 block per value
    grey = np.broadcast_to(row[None, :, None], (4, row.size, 3)).copy()
    colour = grey * np.array([1.0, 0.5, 0.8], np.float32)
    for img, bound in ((grey, 2), (colour, 17)):
        decoded = bc6h_image(bc6h_decode_mode11(bytes(bc6h_encode(img))), 4, 4 * len(values))
        want = (np.nan_to_num(img, nan=0.0, posinf=65504.0, neginf=0.0).clip(0, 65504) + 0.0).astype(np.float16)
        got_bits = decoded.astype(np.float16).view(np.uint16).astype(int)
        assert np.abs(got_bits - want.view(np.uint16).astype(int)).max() <= bound
        assert (decoded[:, :4] == 0).all() and (decoded[:, 32:36, 0] == 65504).all()
        assert (decoded[:, 36:44] == 0).all() and (decoded[:, 48:52] == 0).all()  # -2, NaN; -inf
        assert (decoded[:, 44:48, 0] == 65504).all() and (decoded[:, 52:56, 0] == 65504).all()  # +inf; 1e6
        assert (decoded[:, 56:60] == 0).all()  # -0 stores 0 (its half pattern 0x8000 would decode as 65504)


def test_bc6h_anchor_index_fits_three_bits_and_bytes_are_deterministic(rng, monkeypatch):
    from bakekit import parallel
    from bakekit.blockcompress import bc6h_encode

    img = (rng.random((44, 20, 3)) * 10.0 ** rng.uniform(-2, 2, (44, 20, 1))).astype(np.float32)
    raw = bytes(bc6h_encode(img))
    assert len(raw) == 11 * 5 * 16
    blocks = bc6h_decode_mode11(raw)  # asserts mode 11 in every block
    assert blocks.shape == (55, 16, 3)
    monkeypatch.setattr(parallel, "available_cpus", lambda: 1)
    assert bytes(bc6h_encode(img)) == raw


def test_bc6h_texture2ddecoder_agrees_on_the_low_range(rng):
    """texture2ddecoder's BC6H decode gives 8-bit values (its own tone clamp at 1): within one step of
    the definition's decode, clamped, for values in [0, 1]."""
    t2d = pytest.importorskip("texture2ddecoder")
    from bakekit.blockcompress import bc6h_encode

    img = rng.random((16, 24, 3)).astype(np.float32)
    raw = bytes(bc6h_encode(img))
    exact = bc6h_image(bc6h_decode_mode11(raw), 16, 24)
    got = bgra_to_rgba(t2d.decode_bc6(raw, 24, 16), 16, 24)[..., :3].astype(float)
    assert np.abs(got - np.clip(exact, 0, 1) * 255).max() <= 1.0


@pytest.mark.parametrize("container", ["ktx2", "dds"])
def test_bc6h_containers(tmp_path, rng, container):
    from bakekit.blockcompress import bc6h_encode

    levels = [(rng.random((6, 16 >> k, 16 >> k, 3)) * 20).astype(np.float32) for k in range(5)]
    path = tmp_path / f"c.{container}"
    write_texture(path, levels, "bc6h", cube=True)
    data = path.read_bytes()
    if container == "ktx2":
        info = parse_ktx2(data)
        assert (info["vk"], info["faces"], info["dfd"][0]) == (VK["bc6h"], 6, 133)
        check_level_layout(info, data, 4, 16)
        offset, length, _ = info["levels"][1]
        assert data[offset:offset + length] == b"".join(bytes(bc6h_encode(f)) for f in levels[1])
    else:
        info = parse_dds(data)
        assert (info["dxgi"], info["mips"], info["misc"]) == (DXGI["bc6h"], 5, 0x4)
        assert data[148:148 + 256] == bytes(bc6h_encode(levels[0][0]))
