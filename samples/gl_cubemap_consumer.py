"""A small OpenGL consumer of bakekit's cube maps: the seed's environment mapping in GLSL 330 (moderngl).

It loads the faces the way an engine would, with nothing of bakekit's own code:

* ``cubemap.json`` names the file of each GL target (or the six files are ``posx negx posy negy posz negz``);
* each face file (read with OpenImageIO) is handed to ``glTexImage2D`` of its target **top row first**: row 0
  of the file is t = 0 (CONVENTIONS.md section 4), no flip;
* the cube map is sampled along ``r = u - 2 (n . u) n``, the seed's ``GL_REFLECTION_MAP`` (section 5).

Run it as a script to render a mirror-like torus reflecting a folder of faces:

    python samples/gl_cubemap_consumer.py sky_faces -o torus.png

The tests (``tests/test_gl_cubemap.py``) import :func:`load_faces`, :func:`upload_cube`,
:func:`sample_directions` and :func:`render_reflective_torus`.
"""
from __future__ import annotations

import json
import os

import numpy as np

GL_TEXTURE_CUBE_MAP_SEAMLESS = 0x884F
FACE_FILES = ("posx", "negx", "posy", "negy", "posz", "negz")  # +X -X +Y -Y +Z -Z, the GL target order


def load_faces(folder: str) -> np.ndarray:
    """The six faces of ``folder`` as ``(6, N, N, C) float32``, in GL target order, rows as in the files."""
    import OpenImageIO as oiio

    manifest = os.path.join(folder, "cubemap.json")
    if os.path.exists(manifest):
        with open(manifest) as fh:
            files = [os.path.join(folder, f["file"]) for f in json.load(fh)["faces"]]
    else:
        names = os.listdir(folder)
        files = [os.path.join(folder, next(n for n in names if os.path.splitext(n)[0] == stem)) for stem in FACE_FILES]
    faces = []
    for path in files:
        inp = oiio.ImageInput.open(path)
        if inp is None:
            raise OSError(f"{path}: {oiio.geterror()}")
        spec = inp.spec()
        pixels = inp.read_image(0, 0, 0, spec.nchannels, "float")
        inp.close()
        faces.append(np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels))
    return np.stack(faces)


def upload_cube(ctx, faces: np.ndarray, filter: str = "linear", seamless: bool = False):
    """A ``GL_TEXTURE_CUBE_MAP`` (moderngl ``TextureCube``, float) holding ``faces (6, N, N, C)``.

    moderngl's ``texture_cube`` hands the data of each face to ``glTexImage2D`` of +X, -X, +Y, -Y, +Z, -Z in
    turn: row 0 of each array goes first, as t = 0. ``filter``: ``linear`` or ``nearest`` (magnification and
    minification, no mipmaps); wrap is GL_CLAMP_TO_EDGE; ``seamless`` switches
    GL_TEXTURE_CUBE_MAP_SEAMLESS on for the context (off otherwise).
    """
    import moderngl

    faces = np.ascontiguousarray(faces, dtype=np.float32)
    n, c = faces.shape[1], faces.shape[3]
    if c > 4:
        raise ValueError(f"a GL texture holds at most 4 channels, not {c}")
    tex = ctx.texture_cube((n, n), c, faces.tobytes(), dtype="f4")
    f = moderngl.LINEAR if filter == "linear" else moderngl.NEAREST
    tex.filter = (f, f)
    tex.repeat_x = tex.repeat_y = False  # CLAMP_TO_EDGE
    if seamless:
        ctx.enable_direct(GL_TEXTURE_CUBE_MAP_SEAMLESS)
    else:
        ctx.disable_direct(GL_TEXTURE_CUBE_MAP_SEAMLESS)
    return tex


_QUAD_VS = """
#version 330
in vec2 in_pos;
void main() { gl_Position = vec4(in_pos, 0.0, 1.0); }
"""

_SAMPLE_FS = """
#version 330
uniform sampler2D directions;   // one direction per fragment, RGB32F
uniform samplerCube cube;
out vec4 colour;
void main() {
    vec3 d = texelFetch(directions, ivec2(gl_FragCoord.xy), 0).xyz;
    colour = textureLod(cube, d, 0.0);
}
"""


def sample_directions(ctx, cube_tex, directions: np.ndarray) -> np.ndarray:
    """What GLSL's ``texture(cube, d)`` returns along ``directions (M, 3)``: ``(M, 4) float32``.

    Directions go in through an RGB32F texture, one per fragment of a float framebuffer; the result is
    read back from that framebuffer.
    """
    d = np.asarray(directions, dtype=np.float32).reshape(-1, 3)
    m = d.shape[0]
    width = min(m, 1024)
    height = -(-m // width)
    padded = np.zeros((height * width, 3), dtype=np.float32)
    padded[:, 0] = 1.0
    padded[:m] = d
    dir_tex = ctx.texture((width, height), 3, padded.tobytes(), dtype="f4")
    dir_tex.filter = (0x2600, 0x2600)  # NEAREST
    target = ctx.texture((width, height), 4, dtype="f4")
    fbo = ctx.framebuffer(color_attachments=[target])
    prog = ctx.program(vertex_shader=_QUAD_VS, fragment_shader=_SAMPLE_FS)
    quad = ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], dtype="f4").tobytes())
    vao = ctx.vertex_array(prog, [(quad, "2f", "in_pos")])
    dir_tex.use(0)
    cube_tex.use(1)
    prog["directions"].value = 0
    prog["cube"].value = 1
    fbo.use()
    fbo.viewport = (0, 0, width, height)
    vao.render(mode=5)  # TRIANGLE_STRIP
    out = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype=np.float32).reshape(-1, 4)[:m].copy()
    for obj in (vao, quad, prog, fbo, target, dir_tex):
        obj.release()
    return out


_TORUS_VS = """
#version 330
uniform mat4 mvp;
uniform mat4 model_view;
in vec3 in_position;
in vec3 in_normal;
out vec3 eye_position;
out vec3 eye_normal;
void main() {
    eye_position = (model_view * vec4(in_position, 1.0)).xyz;
    eye_normal = mat3(model_view) * in_normal;
    gl_Position = mvp * vec4(in_position, 1.0);
}
"""

_TORUS_FS = """
#version 330
uniform samplerCube cube;
in vec3 eye_position;
in vec3 eye_normal;
out vec4 colour;
void main() {
    vec3 u = normalize(eye_position);           // from the eye to the vertex, eye coordinates
    vec3 n = normalize(eye_normal);
    vec3 r = u - 2.0 * dot(n, u) * n;           // GL_REFLECTION_MAP
    colour = vec4(texture(cube, r).rgb, 1.0);
}
"""


def torus_mesh(major: float = 1.0, minor: float = 0.4, segments: int = 96, sides: int = 48):
    """Positions ``(V, 3)``, normals ``(V, 3)`` and triangle indices ``(T, 3)`` of a torus about +Y."""
    a = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    b = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    A, B = np.meshgrid(a, b, indexing="ij")
    centre = np.stack([np.cos(A), np.zeros_like(A), np.sin(A)], axis=-1)
    normal = np.stack([np.cos(A) * np.cos(B), np.sin(B), np.sin(A) * np.cos(B)], axis=-1)
    position = major * centre + minor * normal
    i, j = np.meshgrid(np.arange(segments), np.arange(sides), indexing="ij")
    v00 = i * sides + j
    v10 = ((i + 1) % segments) * sides + j
    v01 = i * sides + (j + 1) % sides
    v11 = ((i + 1) % segments) * sides + (j + 1) % sides
    tris = np.concatenate([np.stack([v00, v01, v10], -1).reshape(-1, 3), np.stack([v10, v01, v11], -1).reshape(-1, 3)])
    return position.reshape(-1, 3), normal.reshape(-1, 3), tris


def _perspective(fov_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    f = 1.0 / np.tan(np.radians(fov_deg) / 2)
    depth = (far + near) / (near - far), 2 * far * near / (near - far)
    return np.array([[f / aspect, 0, 0, 0], [0, f, 0, 0], [0, 0, depth[0], depth[1]],
                     [0, 0, -1, 0]])


def render_reflective_torus(ctx, cube_tex, size: int = 256, tilt_deg: float = 30.0) -> np.ndarray:
    """Draw a mirror torus reflecting ``cube_tex``; returns the picture ``(size, size, 3) float32``, row 0 on top.

    The camera sits on +Z looking at the origin with +Y up, so eye and world axes agree (the reflection
    vector in eye coordinates is the world lookup direction, as the seed's fixed-function pipeline does
    with an identity modelview for the texture).
    """
    import moderngl

    pos, nrm, tris = torus_mesh()
    c, s = np.cos(np.radians(tilt_deg)), np.sin(np.radians(tilt_deg))
    rot = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    pos = pos @ rot.T
    nrm = nrm @ rot.T
    view = np.eye(4)
    view[2, 3] = -3.5
    model_view = view
    mvp = _perspective(45.0, 1.0, 0.1, 20.0) @ model_view
    prog = ctx.program(vertex_shader=_TORUS_VS, fragment_shader=_TORUS_FS)
    prog["mvp"].write(mvp.T.astype("f4").tobytes())
    prog["model_view"].write(model_view.T.astype("f4").tobytes())
    vbo = ctx.buffer(np.hstack([pos, nrm]).astype("f4").tobytes())
    ibo = ctx.buffer(tris.astype("i4").tobytes())
    vao = ctx.vertex_array(prog, [(vbo, "3f 3f", "in_position", "in_normal")], ibo)
    target = ctx.texture((size, size), 4, dtype="f4")
    depth = ctx.depth_renderbuffer((size, size))
    fbo = ctx.framebuffer(color_attachments=[target], depth_attachment=depth)
    fbo.use()
    fbo.viewport = (0, 0, size, size)
    fbo.clear(0.0, 0.0, 0.0, 1.0, depth=1.0)
    ctx.enable(moderngl.DEPTH_TEST)
    cube_tex.use(0)
    prog["cube"].value = 0
    vao.render()
    ctx.disable(moderngl.DEPTH_TEST)
    img = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype=np.float32).reshape(size, size, 4)
    for obj in (vao, vbo, ibo, prog, fbo, target, depth):
        obj.release()
    return img[::-1, :, :3].copy()  # GL reads bottom row first; row 0 on top for an image file


def main(argv=None) -> int:
    import argparse

    import moderngl
    import OpenImageIO as oiio

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("faces", help="a folder of bakekit faces (with cubemap.json)")
    parser.add_argument("-o", "--output", default="torus.png")
    parser.add_argument("--size", type=int, default=512)
    args = parser.parse_args(argv)
    ctx = moderngl.create_context(standalone=True, backend="egl", require=330)
    faces = load_faces(args.faces)
    if faces.shape[-1] == 1:
        faces = np.repeat(faces, 3, axis=-1)
    img = render_reflective_torus(ctx, upload_cube(ctx, faces[..., :3]), args.size)
    depth = "half"
    manifest = os.path.join(args.faces, "cubemap.json")
    if os.path.exists(manifest):
        with open(manifest) as fh:
            depth = json.load(fh).get("depth", "half")
    if depth in ("8", "16"):  # PNG faces hold sRGB-encoded colours already, as an 8-bit framebuffer wants
        srgb = np.clip(img, 0, 1)
    else:  # linear radiance from EXR faces: encode for display
        srgb = np.where(img <= 0.0031308, 12.92 * img, 1.055 * np.clip(img, 0, 1) ** (1 / 2.4) - 0.055)
    out = oiio.ImageOutput.create(args.output)
    spec = oiio.ImageSpec(args.size, args.size, 3, "uint8")
    out.open(args.output, spec)
    out.write_image(np.clip(srgb * 255 + 0.5, 0, 255).astype(np.uint8))
    out.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
