"""Real OpenGL (Mesa llvmpipe through EGL) loads bakekit's KTX2 files level by level and face by face.

Each level is uploaded exactly as the file stores it, with ``glTexImage2D`` (uncompressed formats: GL_RGBA8,
GL_RG8, GL_RGBA16F, GL_R11F_G11F_B10F, GL_RGB9_E5) or ``glCompressedTexImage2D`` (RGTC2 for BC5, BPTC for
BC7 and BC6H), read by the test's own parser (``test_textures.parse_ktx2``, written from the specification),
then sampled with ``textureLod`` and NEAREST filtering at every texel centre of every level. The result must
equal the CPU decode of the same bytes (texture2ddecoder for BC5 and BC7, the test's own BPTC decoder for
BC6H, the packed-float unpackers otherwise),
and for 2-D textures the texel at (u, v) must be bakekit's image texel at (u, v) with v up.

moderngl exposes neither compressed uploads nor packed-float upload types, so these GL calls are made
through ctypes on the function pointers ``eglGetProcAddress`` returns for the current (moderngl) context;
PyOpenGL would do the same, but is one more dependency for six entry points.
"""
from __future__ import annotations

import ctypes
import ctypes.util

import numpy as np
import pytest

from bakekit import conventions as cv
from bakekit import texformats as tf
from bakekit.encode import quantise
from bakekit.io.textures import write_texture
from test_textures import parse_ktx2

pytestmark = pytest.mark.gl

GL_TEXTURE_2D, GL_TEXTURE_CUBE_MAP, GL_TEXTURE_CUBE_MAP_POSITIVE_X = 0x0DE1, 0x8513, 0x8515
GL_TEXTURE0, GL_UNPACK_ALIGNMENT = 0x84C0, 0x0CF5
GL_TEXTURE_MIN_FILTER, GL_TEXTURE_MAG_FILTER, GL_NEAREST, GL_NEAREST_MIPMAP_NEAREST = 0x2801, 0x2800, 0x2600, 0x2700
GL_TEXTURE_BASE_LEVEL, GL_TEXTURE_MAX_LEVEL = 0x813C, 0x813D
GL_RGBA, GL_RG, GL_RGB = 0x1908, 0x8227, 0x1907
GL_UNSIGNED_BYTE, GL_HALF_FLOAT = 0x1401, 0x140B
GL_UNSIGNED_INT_10F_11F_11F_REV, GL_UNSIGNED_INT_5_9_9_9_REV = 0x8C3B, 0x8C3E
UPLOAD = {"rgba8": (GL_RGBA, GL_UNSIGNED_BYTE), "rg8": (GL_RG, GL_UNSIGNED_BYTE), "rgba16f": (GL_RGBA, GL_HALF_FLOAT),
          "b10g11r11": (GL_RGB, GL_UNSIGNED_INT_10F_11F_11F_REV), "rgb9e5": (GL_RGB, GL_UNSIGNED_INT_5_9_9_9_REV)}


class GL:
    """The few GL 4.5 entry points the test needs, from eglGetProcAddress."""

    def __init__(self):
        egl = ctypes.CDLL(ctypes.util.find_library("EGL") or "libEGL.so.1")
        egl.eglGetProcAddress.restype = ctypes.c_void_p
        egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
        u, i, p = ctypes.c_uint, ctypes.c_int, ctypes.c_void_p

        def fn(name, *args):
            addr = egl.eglGetProcAddress(name.encode())
            assert addr, name
            return ctypes.CFUNCTYPE(None, *args)(addr)

        self.GenTextures = fn("glGenTextures", i, ctypes.POINTER(u))
        self.DeleteTextures = fn("glDeleteTextures", i, ctypes.POINTER(u))
        self.BindTexture = fn("glBindTexture", u, u)
        self.ActiveTexture = fn("glActiveTexture", u)
        self.TexParameteri = fn("glTexParameteri", u, u, i)
        self.PixelStorei = fn("glPixelStorei", u, i)
        self.TexImage2D = fn("glTexImage2D", u, i, i, i, i, i, u, u, p)
        self.CompressedTexImage2D = fn("glCompressedTexImage2D", u, i, u, i, i, i, i, p)


@pytest.fixture(scope="module")
def gl(gl_context):
    return GL()


@pytest.fixture(autouse=True)
def plain_state(gl_context):
    """The context is shared by the session: another test file may leave depth testing (or blending) on,
    which would discard these draws into framebuffers whose depth was never cleared."""
    gl_context.disable(gl_context.DEPTH_TEST | gl_context.BLEND | gl_context.CULL_FACE)


def upload(gl, fmt, info, data, cube):
    """A texture object holding every level (and face) of the parsed file, bound to unit 0."""
    name = ctypes.c_uint()
    gl.GenTextures(1, ctypes.byref(name))
    target = GL_TEXTURE_CUBE_MAP if cube else GL_TEXTURE_2D
    gl.ActiveTexture(GL_TEXTURE0)
    gl.BindTexture(target, name.value)
    gl.PixelStorei(GL_UNPACK_ALIGNMENT, 1)
    faces = 6 if cube else 1
    for k, (offset, length, _) in enumerate(info["levels"]):
        w, h = max(1, info["w"] >> k), max(1, info["h"] >> k)
        per_face = length // faces
        for f in range(faces):
            face_target = GL_TEXTURE_CUBE_MAP_POSITIVE_X + f if cube else GL_TEXTURE_2D
            chunk = ctypes.create_string_buffer(data[offset + f * per_face: offset + (f + 1) * per_face], per_face)
            if fmt.compressed:
                gl.CompressedTexImage2D(face_target, k, fmt.gl_internal_format, w, h, 0, per_face, chunk)
            else:
                gl_format, gl_type = UPLOAD[fmt.name]
                gl.TexImage2D(face_target, k, fmt.gl_internal_format, w, h, 0, gl_format, gl_type, chunk)
    gl.TexParameteri(target, GL_TEXTURE_MIN_FILTER, GL_NEAREST_MIPMAP_NEAREST)
    gl.TexParameteri(target, GL_TEXTURE_MAG_FILTER, GL_NEAREST)
    gl.TexParameteri(target, GL_TEXTURE_BASE_LEVEL, 0)
    gl.TexParameteri(target, GL_TEXTURE_MAX_LEVEL, len(info["levels"]) - 1)
    return name


VERT = """#version 330
in vec2 pos; void main() { gl_Position = vec4(pos, 0.0, 1.0); }"""
FRAG_2D = """#version 330
uniform sampler2D tex; uniform vec2 size; uniform float level; out vec4 colour;
void main() { colour = textureLod(tex, gl_FragCoord.xy / size, level); }"""
FRAG_CUBE = """#version 330
uniform samplerCube tex; uniform sampler2D dirs; uniform float level; out vec4 colour;
void main() { colour = textureLod(tex, texelFetch(dirs, ivec2(gl_FragCoord.xy), 0).xyz, level); }"""


def sample_levels(ctx, gl, fmt, path, cube=False):
    """GL's NEAREST samples at each texel centre: ``[(H_k, W_k, 4)]`` (2-D, row 0 = t lowest) or
    ``[(6, N_k, N_k, 4)]`` (cube, row j = face row j)."""
    data = path.read_bytes()
    info = parse_ktx2(data)
    name = upload(gl, fmt, info, data, cube)
    prog = ctx.program(vertex_shader=VERT, fragment_shader=FRAG_CUBE if cube else FRAG_2D)
    quad = ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], dtype="f4").tobytes())
    vao = ctx.vertex_array(prog, [(quad, "2f", "pos")])
    prog["tex"] = 0
    out = []
    try:
        for k in range(len(info["levels"])):
            w, h = max(1, info["w"] >> k), max(1, info["h"] >> k)
            fbo = ctx.simple_framebuffer((w, h), components=4, dtype="f4")
            fbo.use()
            prog["level"] = float(k)
            if not cube:
                prog["size"] = (float(w), float(h))
                vao.render(mode=5)  # GL_TRIANGLE_STRIP
                out.append(np.frombuffer(fbo.read(components=4, dtype="f4"), "f4").reshape(h, w, 4))
            else:
                faces = []
                for f in range(6):
                    dirs = ctx.texture((w, h), 3, cv.face_directions(f, w).astype("f4").tobytes(), dtype="f4")
                    dirs.use(1)
                    prog["dirs"] = 1
                    gl.ActiveTexture(GL_TEXTURE0)
                    gl.BindTexture(GL_TEXTURE_CUBE_MAP, name.value)
                    vao.render(mode=5)
                    faces.append(np.frombuffer(fbo.read(components=4, dtype="f4"), "f4").reshape(h, w, 4))
                    dirs.release()
                out.append(np.stack(faces))
            fbo.release()
    finally:
        gl.DeleteTextures(1, ctypes.byref(name))
        vao.release()
        quad.release()
        prog.release()
    return info, data, out


def cpu_decode(fmt, raw, w, h):
    """The CPU decode of one image's bytes, ``(h, w, 4) float64`` (missing channels 0, alpha 1): texture2ddecoder
    for BC5 and BC7, the test's own BPTC decoder for BC6H (texture2ddecoder's clamps to 8 bits)."""
    out = np.zeros((h, w, 4))
    out[..., 3] = 1.0
    if fmt.name in ("rgba8", "rg8"):
        out[..., :fmt.channels] = np.frombuffer(raw, np.uint8).reshape(h, w, fmt.channels) / 255.0
    elif fmt.name == "rgba16f":
        out[...] = np.frombuffer(raw, "<f2").reshape(h, w, 4)
    elif fmt.name in ("b10g11r11", "rgb9e5"):
        words = np.frombuffer(raw, "<u4").reshape(h, w)
        out[..., :3] = tf.unpack_b10g11r11(words) if fmt.name == "b10g11r11" else tf.unpack_rgb9e5(words)
    elif fmt.name == "bc6h":  # the test's own decoder, from the BPTC definition: half floats, unclamped
        from test_textures import bc6h_decode_mode11, bc6h_image

        out[..., :3] = bc6h_image(bc6h_decode_mode11(raw), h, w)
    else:
        import texture2ddecoder as t2d

        bw, bh = -(-w // 4) * 4, -(-h // 4) * 4
        decode = t2d.decode_bc5 if fmt.name == "bc5" else t2d.decode_bc7
        bgra = np.frombuffer(decode(raw, bw, bh), np.uint8).reshape(bh, bw, 4)[:h, :w]
        rgba = bgra[..., [2, 1, 0, 3]] / 255.0
        if fmt.name == "bc5":
            out[..., :2] = rgba[..., :2]
        else:
            out[...] = rgba
    return out


def rgtc2_exact(raw, w, h):
    """BC5 decoded from the RGTC2 definition (GL 4.6 Appendix D.1) in exact arithmetic, ``(h, w, 2)``.

    Per channel block: two endpoint bytes, then 16 three-bit indices; with ``r0 > r1`` eight values
    ``((7 - i) r0 + i r1) / 7``, else six ``((5 - i) r0 + i r1) / 5`` plus 0 and 255. Decoders round these
    to their output precision in their own way (texture2ddecoder truncates to 8 bits).
    """
    bw, bh = -(-w // 4), -(-h // 4)
    blocks = np.frombuffer(raw, np.uint8).reshape(bh, bw, 2, 8).astype(np.int64)
    out = np.zeros((bh, 4, bw, 4, 2))
    for c in range(2):
        r0, r1 = blocks[..., c, 0], blocks[..., c, 1]
        bits = sum(blocks[..., c, 2 + j] << (8 * j) for j in range(6))
        idx = np.stack([(bits >> (3 * t)) & 7 for t in range(16)], -1)  # (bh, bw, 16), texel t = 4 y + x
        i = idx.astype(np.float64)
        eight = np.where(idx == 0, r0[..., None], np.where(idx == 1, r1[..., None],
                         ((8 - i) * r0[..., None] + (i - 1) * r1[..., None]) / 7))
        six = np.where(idx == 0, r0[..., None], np.where(idx == 1, r1[..., None],
                       np.where(idx == 6, 0.0, np.where(idx == 7, 255.0,
                                ((6 - i) * r0[..., None] + (i - 1) * r1[..., None]) / 5))))
        value = np.where((r0 > r1)[..., None], eight, six).reshape(bh, bw, 4, 4)
        out[..., c] = value.transpose(0, 2, 1, 3)
    return out.reshape(bh * 4, bw * 4, 2)[:h, :w] / 255.0


LLVMPIPE_RGTC_STEPS = 1.6
"""llvmpipe decodes RGTC to 8 bits with an interpolation of its own: measured on random blocks (every endpoint
spread, both palette modes, test below) at most 1.6 8-bit steps from the exact value, growing with the spread."""


def test_gl_rgtc2_on_random_blocks_is_near_the_exact_decode(gl_context, gl):
    """Random bytes are valid BC5 blocks: both palette modes, every spread; GL and texture2ddecoder against
    the exact decode, and a transposed block order as the control that must fail."""
    pytest.importorskip("texture2ddecoder")  # cpu_decode below
    rng = np.random.default_rng(5)
    w = h = 64
    raw = rng.integers(0, 256, (h // 4) * (w // 4) * 16, dtype=np.uint8).tobytes()
    info = {"w": w, "h": h, "levels": [(0, len(raw), len(raw))]}
    fmt = tf.FORMATS["bc5"]
    name = upload(gl, fmt, info, raw, False)
    prog = gl_context.program(vertex_shader=VERT, fragment_shader=FRAG_2D)
    quad = gl_context.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], dtype="f4").tobytes())
    vao = gl_context.vertex_array(prog, [(quad, "2f", "pos")])
    fbo = gl_context.simple_framebuffer((w, h), components=4, dtype="f4")
    try:
        fbo.use()
        prog["tex"], prog["level"], prog["size"] = 0, 0.0, (float(w), float(h))
        vao.render(mode=5)
        got = np.frombuffer(fbo.read(components=4, dtype="f4"), "f4").reshape(h, w, 4)[..., :2]
    finally:
        gl.DeleteTextures(1, ctypes.byref(name))
        for obj in (fbo, vao, quad, prog):
            obj.release()
    exact = rgtc2_exact(raw, w, h)
    assert np.abs(got - exact).max() <= LLVMPIPE_RGTC_STEPS / 255 + 1e-6
    cpu = cpu_decode(fmt, raw, w, h)[..., :2]
    assert np.abs(cpu - exact).max() <= 1 / 255 + 1e-9  # texture2ddecoder truncates
    assert np.abs(got - exact.transpose(1, 0, 2)).max() > 50 / 255


def chain(shape, channels, rng, scale=1.0):
    h, w = shape
    return [(rng.random((max(1, h >> k), max(1, w >> k), channels)) * scale).astype(np.float32)
            for k in range(max(h, w).bit_length())]


@pytest.mark.parametrize("name", ["rgba8", "rg8", "rgba16f", "b10g11r11", "rgb9e5", "bc5", "bc7", "bc6h"])
def test_gl_samples_every_level_as_the_cpu_decodes_it(gl_context, gl, tmp_path, rng, name):
    fmt = tf.FORMATS[name]
    if fmt.compressed and name != "bc6h":
        pytest.importorskip("texture2ddecoder")
    levels = chain((16, 12), fmt.channels, rng, 30.0 if fmt.hdr else 1.0)
    path = tmp_path / "t.ktx2"
    write_texture(path, levels, name)
    info, data, sampled = sample_levels(gl_context, gl, fmt, path)
    for k, got in enumerate(sampled):
        offset, length, _ = info["levels"][k]
        h, w = got.shape[:2]
        raw = data[offset:offset + length]
        want = cpu_decode(fmt, raw, w, h)
        if name == "bc5":
            # RGTC interpolates between endpoints; GL and texture2ddecoder each round the exact value
            # (rgtc2_exact) to 8 bits their own way (texture2ddecoder truncates: within one step)
            exact = rgtc2_exact(raw, w, h)
            np.testing.assert_allclose(got[..., :2], exact, atol=LLVMPIPE_RGTC_STEPS / 255 + 1e-6,
                                       err_msg=f"GL level {k}")
            np.testing.assert_allclose(want[..., :2], exact, atol=1 / 255 + 1e-6, err_msg=f"t2d level {k}")
            assert (got[..., 2:] == [0, 1]).all()
        else:
            np.testing.assert_allclose(got, want, rtol=1e-6 if fmt.hdr else 0, atol=1e-6, err_msg=f"level {k}")
    if name == "rgba8":  # (u, v) with v up: GL's row t_j is bakekit's image row H - 1 - j
        assert (np.round(sampled[0] * 255).astype(np.uint8) == quantise(levels[0][::-1], "8")).all()
        assert not (np.round(sampled[0] * 255).astype(np.uint8) == quantise(levels[0], "8")).all()


@pytest.mark.parametrize("name", ["rgba16f", "bc7", "bc6h"])
def test_gl_cube_map_faces_and_levels(gl_context, gl, tmp_path, rng, name):
    fmt = tf.FORMATS[name]
    if name == "bc7":
        pytest.importorskip("texture2ddecoder")
    levels = [(rng.random((6, 16 >> k, 16 >> k, 4)) * (50.0 if fmt.hdr else 1.0)).astype(np.float32)
              for k in range(5)]
    path = tmp_path / "c.ktx2"
    write_texture(path, levels, name, cube=True)
    info, data, sampled = sample_levels(gl_context, gl, fmt, path, cube=True)
    for k, got in enumerate(sampled):
        offset, length, _ = info["levels"][k]
        n = got.shape[1]
        per_face = length // 6
        want = np.stack([cpu_decode(fmt, data[offset + f * per_face: offset + (f + 1) * per_face], n, n)
                         for f in range(6)])
        np.testing.assert_allclose(got, want, atol=1e-6, err_msg=f"level {k}")


def dds_as_ktx2_layout(data: bytes, fmt, cube: bool):
    """Re-lay a DDS file's data (faces each with levels largest first, after the 148-byte headers) as
    KTX2-style levels (all faces of a level together), using the test's own DDS header parse."""
    from test_textures import parse_dds

    info = parse_dds(data)
    faces = 6 if cube else 1
    w, h, count = info["w"], info["h"], info["mips"]
    sizes = [tf.level_byte_length(fmt, max(1, w >> k), max(1, h >> k)) for k in range(count)]
    per_face = sum(sizes)
    assert len(data) == 148 + faces * per_face
    levels, blob, pos = [], b"", 0
    for k in range(count):
        chunk = b"".join(data[148 + f * per_face + sum(sizes[:k]): 148 + f * per_face + sum(sizes[:k + 1])]
                         for f in range(faces))
        levels.append((pos, len(chunk), len(chunk)))
        blob += chunk
        pos += len(chunk)
    return {"w": w, "h": h, "levels": levels}, blob


@pytest.mark.parametrize("name, cube", [("bc5", False), ("rgba16f", True), ("rgb9e5", False), ("bc6h", True)])
def test_gl_loads_dds_levels_and_faces(gl_context, gl, tmp_path, rng, name, cube):
    fmt = tf.FORMATS[name]
    if cube:
        levels = [rng.random((6, 8 >> k, 8 >> k, 4)).astype(np.float32) for k in range(4)]
    else:
        levels = chain((8, 12), fmt.channels, rng, 10.0 if fmt.hdr else 1.0)
    path = tmp_path / "t.dds"
    write_texture(path, levels, name, cube=cube)
    info, blob = dds_as_ktx2_layout(path.read_bytes(), fmt, cube)
    ctx = gl_context
    tex = upload(gl, fmt, info, blob, cube)
    prog = ctx.program(vertex_shader=VERT, fragment_shader=FRAG_CUBE if cube else FRAG_2D)
    quad = ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], dtype="f4").tobytes())
    vao = ctx.vertex_array(prog, [(quad, "2f", "pos")])
    prog["tex"] = 0
    try:
        for k, (offset, length, _) in enumerate(info["levels"]):
            w, h = max(1, info["w"] >> k), max(1, info["h"] >> k)
            fbo = ctx.simple_framebuffer((w, h), components=4, dtype="f4")
            fbo.use()
            prog["level"] = float(k)
            per_face = length // (6 if cube else 1)
            for f in range(6 if cube else 1):
                if cube:
                    dirs = ctx.texture((w, h), 3, cv.face_directions(f, w).astype("f4").tobytes(), dtype="f4")
                    dirs.use(1)
                    prog["dirs"] = 1
                    gl.ActiveTexture(GL_TEXTURE0)
                    gl.BindTexture(GL_TEXTURE_CUBE_MAP, tex.value)
                else:
                    prog["size"] = (float(w), float(h))
                vao.render(mode=5)
                got = np.frombuffer(fbo.read(components=4, dtype="f4"), "f4").reshape(h, w, 4)
                raw = blob[offset + f * per_face: offset + (f + 1) * per_face]
                want = cpu_decode(fmt, raw, w, h)
                if name == "bc5":
                    exact = rgtc2_exact(raw, w, h)
                    assert np.abs(got[..., :2] - exact).max() <= LLVMPIPE_RGTC_STEPS / 255 + 1e-6
                else:
                    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6, err_msg=f"level {k} face {f}")
                if cube:
                    dirs.release()
            fbo.release()
    finally:
        gl.DeleteTextures(1, ctypes.byref(tex))
        for obj in (vao, quad, prog):
            obj.release()
