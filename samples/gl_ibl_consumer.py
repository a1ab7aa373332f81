"""A small OpenGL consumer of ``bakekit ibl``: split-sum PBR shading in GLSL 330 (moderngl), no bakekit code.

It loads the folder as an engine would:

* ``ibl.json`` lists each specular level's six face files (GL order +X -X +Y -Y +Z -Z), the irradiance cube
  and the DFG LUT; every face file is handed to ``glTexImage2D`` of its target and mip level **row 0 first**
  (row 0 is t = 0, CONVENTIONS.md section 4), into **one** mipmapped ``GL_TEXTURE_CUBE_MAP`` with
  ``GL_TEXTURE_MAX_LEVEL = levels - 1`` and seamless filtering;
* a shader picks the level of perceptual roughness r by the manifest's map (gltf: lod = r (levels - 1);
  filament: lod = r (2 - r) (levels - 1)) and reads ``textureLod(cube, R, lod)``;
* the LUT (column <-> NoV, row <-> r, row 0 first = t = 0) gives ``F0 A + B`` (single) or
  ``mix(R, G, F0)`` with the energy compensation ``1 + F0 (1/G - 1)`` (multiscatter);
* diffuse light is the irradiance cube (E/pi) times the albedo.

Run it as a script to render a row of gold spheres from roughness 0 to 1 (top) and white plastic ones
(bottom) in front of the environment:

    python samples/gl_ibl_consumer.py sky_ibl -o spheres.png

The tests (``tests/test_gl_ibl.py``) import :func:`load_ibl`, :func:`upload_mip_cube`, :func:`sample_lod`
and :func:`render_spheres`.
"""
from __future__ import annotations

import ctypes
import json
import os

import numpy as np

GL_TEXTURE_CUBE_MAP = 0x8513
GL_TEXTURE_CUBE_MAP_POSITIVE_X = 0x8515
GL_TEXTURE_CUBE_MAP_SEAMLESS = 0x884F
GL_TEXTURE_BASE_LEVEL = 0x813C
GL_TEXTURE_MAX_LEVEL = 0x813D
GL_RGB = 0x1907
GL_RGB32F = 0x8815
GL_FLOAT = 0x1406
GL_UNPACK_ALIGNMENT = 0x0CF5


def _read(path: str) -> np.ndarray:
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise OSError(f"{path}: {oiio.geterror()}")
    spec = inp.spec()
    pixels = inp.read_image(0, 0, 0, spec.nchannels, "float")
    inp.close()
    return np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)


def _faces(folder: str, entry: dict) -> np.ndarray:
    if "faces" not in entry:
        raise ValueError(f"{folder}: this consumer reads face files; bake without --exr-cube")
    return np.stack([_read(os.path.join(folder, f))[..., :3] for f in entry["faces"]])


def load_ibl(folder: str) -> dict:
    """The manifest and its arrays: ``specular`` (list of ``(6, N, N, 3)``), ``irradiance``, ``lut (N, N, 2)``."""
    with open(os.path.join(folder, "ibl.json")) as fh:
        manifest = json.load(fh)
    if manifest.get("format") != "bakekit-ibl" or manifest.get("version") != 1:
        raise ValueError(f"{folder}: not a bakekit-ibl version 1 folder")
    return {
        "manifest": manifest,
        "specular": [_faces(folder, lv) for lv in manifest["specular"]["levels"]],
        "irradiance": _faces(folder, manifest["irradiance"]),
        "lut": _read(os.path.join(folder, manifest["lut"]["file"]))[..., :2],
    }


def _gl_function(name: str, restype, *argtypes):
    """A GL entry point of the current (EGL) context, through eglGetProcAddress."""
    egl = ctypes.CDLL("libEGL.so.1")
    egl.eglGetProcAddress.restype = ctypes.c_void_p
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    address = egl.eglGetProcAddress(name.encode())
    if not address:
        raise OSError(f"no GL function {name}")
    return ctypes.CFUNCTYPE(restype, *argtypes)(address)


def upload_mip_cube(ctx, levels: list[np.ndarray], seamless: bool = True):
    """One ``GL_TEXTURE_CUBE_MAP`` whose mip level k holds ``levels[k]`` ``(6, N_k, N_k, 3)``, trilinear.

    Level 0 goes in through moderngl; levels 1... through ``glTexImage2D(face target, k, ...)``, row 0 of
    each face first. ``GL_TEXTURE_MAX_LEVEL`` = len(levels) - 1 makes a chain that stops above 1 x 1
    complete.
    """
    import moderngl

    tex_image = _gl_function("glTexImage2D", None, ctypes.c_uint, ctypes.c_int, ctypes.c_int, ctypes.c_int,
                             ctypes.c_int, ctypes.c_int, ctypes.c_uint, ctypes.c_uint, ctypes.c_void_p)
    tex_parameter = _gl_function("glTexParameteri", None, ctypes.c_uint, ctypes.c_uint, ctypes.c_int)
    pixel_store = _gl_function("glPixelStorei", None, ctypes.c_uint, ctypes.c_int)
    base = np.ascontiguousarray(levels[0], dtype=np.float32)
    n = base.shape[1]
    tex = ctx.texture_cube((n, n), 3, base.tobytes(), dtype="f4")
    tex.use(0)  # bound to GL_TEXTURE_CUBE_MAP on unit 0: the calls below act on it
    pixel_store(GL_UNPACK_ALIGNMENT, 1)
    for k, faces in enumerate(levels[1:], start=1):
        faces = np.ascontiguousarray(faces, dtype=np.float32)
        m = faces.shape[1]
        for f in range(6):
            tex_image(GL_TEXTURE_CUBE_MAP_POSITIVE_X + f, k, GL_RGB32F, m, m, 0, GL_RGB, GL_FLOAT,
                      faces[f].ctypes.data)
    tex_parameter(GL_TEXTURE_CUBE_MAP, GL_TEXTURE_BASE_LEVEL, 0)
    tex_parameter(GL_TEXTURE_CUBE_MAP, GL_TEXTURE_MAX_LEVEL, len(levels) - 1)
    tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
    tex.repeat_x = tex.repeat_y = False
    (ctx.enable_direct if seamless else ctx.disable_direct)(GL_TEXTURE_CUBE_MAP_SEAMLESS)
    return tex


_QUAD_VS = """
#version 330
in vec2 in_pos;
void main() { gl_Position = vec4(in_pos, 0.0, 1.0); }
"""

_LOD_FS = """
#version 330
uniform sampler2D directions;
uniform samplerCube cube;
uniform float lod;
out vec4 colour;
void main() {
    vec3 d = texelFetch(directions, ivec2(gl_FragCoord.xy), 0).xyz;
    colour = textureLod(cube, d, lod);
}
"""


def _quad(ctx, prog):
    quad = ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], dtype="f4").tobytes())
    return quad, ctx.vertex_array(prog, [(quad, "2f", "in_pos")])


def sample_lod(ctx, cube_tex, directions: np.ndarray, lod: float) -> np.ndarray:
    """``textureLod(cube, d, lod)`` along ``directions (M, 3)``: ``(M, 4) float32``."""
    d = np.asarray(directions, dtype=np.float32).reshape(-1, 3)
    m = d.shape[0]
    width = min(m, 1024)
    height = -(-m // width)
    padded = np.zeros((height * width, 3), dtype=np.float32)
    padded[:, 0] = 1.0
    padded[:m] = d
    dir_tex = ctx.texture((width, height), 3, padded.tobytes(), dtype="f4")
    dir_tex.filter = (0x2600, 0x2600)
    target = ctx.texture((width, height), 4, dtype="f4")
    fbo = ctx.framebuffer(color_attachments=[target])
    prog = ctx.program(vertex_shader=_QUAD_VS, fragment_shader=_LOD_FS)
    quad, vao = _quad(ctx, prog)
    dir_tex.use(0)
    cube_tex.use(1)
    prog["directions"].value = 0
    prog["cube"].value = 1
    prog["lod"].value = float(lod)
    fbo.use()
    fbo.viewport = (0, 0, width, height)
    vao.render(mode=5)
    out = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype=np.float32).reshape(-1, 4)[:m].copy()
    for obj in (vao, quad, prog, fbo, target, dir_tex):
        obj.release()
    return out


_SPHERES_FS = """
#version 330
uniform samplerCube specular;
uniform samplerCube irradiance;
uniform sampler2D lut;
uniform float max_lod;
uniform int filament_map;      // 0: lod = r (levels - 1); 1: lod = r (2 - r) (levels - 1)
uniform int multiscatter;      // 0: F0 A + B; 1: mix(R, G, F0) (1 + F0 (1/G - 1))
uniform vec2 viewport;
uniform int count;
out vec4 colour;

vec3 split_sum(vec3 f0, float nov, float r) {
    vec2 dfg = texture(lut, vec2(nov, r)).rg;   // column <-> NoV, row (t) <-> roughness
    if (multiscatter == 1)
        return mix(dfg.xxx, dfg.yyy, f0) * (1.0 + f0 * (1.0 / dfg.y - 1.0));
    return f0 * dfg.x + dfg.y;
}

void main() {
    vec2 p = (gl_FragCoord.xy / viewport) * 2.0 - 1.0;
    float aspect = viewport.x / viewport.y;
    vec3 eye = vec3(0.0, 0.0, 9.0);
    vec3 ray = normalize(vec3(p.x * aspect * 0.25, p.y * 0.25, -1.0));
    float best = 1e9; vec3 n = vec3(0.0); int hit = -1; int row = 0;
    for (int k = 0; k < 2 * count; ++k) {
        int column = k % count;
        vec3 c = vec3((float(column) - 0.5 * float(count - 1)) * 1.25, k < count ? 0.65 : -0.65, 0.0);
        vec3 oc = eye - c;
        float b = dot(oc, ray), q = dot(oc, oc) - 0.3;
        float disc = b * b - q;
        if (disc > 0.0) {
            float t = -b - sqrt(disc);
            if (t > 0.0 && t < best) { best = t; n = normalize(eye + t * ray - c); hit = column; row = k < count ? 0 : 1; }
        }
    }
    if (hit < 0) { colour = vec4(textureLod(specular, ray, 0.0).rgb, 1.0); return; }
    float r = count > 1 ? float(hit) / float(count - 1) : 0.0;
    vec3 v = -ray;
    vec3 refl = reflect(ray, n);
    float nov = clamp(dot(n, v), 1e-4, 1.0);
    float lod = (filament_map == 1 ? r * (2.0 - r) : r) * max_lod;
    vec3 prefiltered = textureLod(specular, refl, lod).rgb;
    vec3 f0 = row == 0 ? vec3(1.0, 0.78, 0.34) : vec3(0.04);
    vec3 albedo = row == 0 ? vec3(0.0) : vec3(0.8);
    vec3 spec = prefiltered * split_sum(f0, nov, r);
    vec3 diffuse = albedo * texture(irradiance, n).rgb;
    colour = vec4(spec + diffuse, 1.0);
}
"""


def render_spheres(ctx, data: dict, width: int = 960, height: int = 320, count: int = 6) -> np.ndarray:
    """Two rows of ``count`` spheres, roughness 0 to 1: gold (top), white dielectric (bottom).

    Returns linear radiance ``(height, width, 3) float32``, row 0 on top.
    """
    manifest = data["manifest"]
    spec_tex = upload_mip_cube(ctx, data["specular"])
    irr_tex = ctx.texture_cube(data["irradiance"].shape[1:3], 3,
                               np.ascontiguousarray(data["irradiance"], dtype=np.float32).tobytes(), dtype="f4")
    irr_tex.repeat_x = irr_tex.repeat_y = False
    lut = np.ascontiguousarray(data["lut"], dtype=np.float32)
    lut_tex = ctx.texture((lut.shape[1], lut.shape[0]), 2, lut.tobytes(), dtype="f4")  # row 0 first: t = 0
    lut_tex.repeat_x = lut_tex.repeat_y = False
    target = ctx.texture((width, height), 4, dtype="f4")
    fbo = ctx.framebuffer(color_attachments=[target])
    prog = ctx.program(vertex_shader=_QUAD_VS, fragment_shader=_SPHERES_FS)
    quad, vao = _quad(ctx, prog)
    spec_tex.use(0)
    irr_tex.use(1)
    lut_tex.use(2)
    prog["specular"].value, prog["irradiance"].value, prog["lut"].value = 0, 1, 2
    prog["max_lod"].value = float(len(data["specular"]) - 1)
    prog["filament_map"].value = int(manifest["specular"]["roughness_map"] == "filament")
    prog["multiscatter"].value = int(manifest["lut"]["kind"] == "multiscatter")
    prog["viewport"].value = (float(width), float(height))
    prog["count"].value = count
    fbo.use()
    fbo.viewport = (0, 0, width, height)
    vao.render(mode=5)
    img = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype=np.float32).reshape(height, width, 4)[::-1, :, :3]
    for obj in (vao, quad, prog, fbo, target, lut_tex, irr_tex, spec_tex):
        obj.release()
    return img.copy()


def tone_map(radiance: np.ndarray, exposure: float = 1.0) -> np.ndarray:
    """Reinhard on exposure-scaled radiance, then the sRGB transfer: 8-bit-ready values in [0, 1]."""
    x = radiance * exposure
    x = x / (1.0 + x)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(np.maximum(x, 0.0031308), 1 / 2.4) - 0.055)


def main(argv=None) -> int:
    import argparse

    import moderngl
    import OpenImageIO as oiio

    parser = argparse.ArgumentParser(description="Render split-sum spheres from a bakekit ibl folder.")
    parser.add_argument("folder")
    parser.add_argument("-o", "--output", default="spheres.png")
    parser.add_argument("--exposure", type=float, default=1.0)
    args = parser.parse_args(argv)
    ctx = moderngl.create_context(standalone=True, backend="egl", require=330)
    img = tone_map(render_spheres(ctx, load_ibl(args.folder)), args.exposure)
    out = oiio.ImageOutput.create(args.output)
    spec = oiio.ImageSpec(img.shape[1], img.shape[0], 3, "uint8")
    spec.attribute("DateTime", "")
    if out is None or not out.open(args.output, spec) or not out.write_image(
            np.clip(np.floor(img * 255 + 0.5), 0, 255).astype(np.uint8)) or not out.close():
        raise SystemExit(f"{args.output}: {oiio.geterror()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
