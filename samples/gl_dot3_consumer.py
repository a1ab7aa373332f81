"""A small OpenGL consumer of bakekit's files: the seed's DOT3 bump mapping in GLSL 330 (moderngl).

It loads what bakekit writes the way an engine would, with nothing of bakekit's own code:

* the normal map and the colour texture (PNG, read with Pillow), uploaded bottom row first so that
  texture coordinate t equals the v-up UV (CONVENTIONS.md §1);
* the mesh (GLB with POSITION, NORMAL, TEXCOORD_0, TANGENT and COLOR_0, parsed here from the glTF 2.0
  binary layout, glTF's v-down UVs converted to v-up on load; or a binary PLY), whose vertex colours carry
  the RGB-encoded tangent-space light vectors ``0.5 L + 0.5``.

and draws it with the seed's two texture stages translated to GLSL (``FIXED_FUNCTION``: clamped
``GL_DOT3_RGB``, then ``GL_MODULATE`` or ``GL_DECAL``, then an optional ``GL_ADD`` of an ambient colour), or
its Cg fragment program (``CG_PROGRAM``: unclamped N.L times colour plus ambient). ``per_pixel_light``
computes the light vector per fragment instead of interpolating the vertex colours.

Run it as a script to render a GLB to a PNG:

    python samples/gl_dot3_consumer.py mesh.glb --normal-map normal.png --color bricks.png -o gl.png

The tests (``tests/test_gl_dot3.py``) import :func:`render` and compare its pictures with
``bakekit preview`` pixel by pixel.
"""
from __future__ import annotations

import json
import struct

import numpy as np

VERTEX_SHADER = """
#version 330
uniform mat4 mvp;
uniform vec3 eye;
in vec3 in_position;
in vec3 in_normal;
in vec2 in_uv;
in vec4 in_tangent;
in vec3 in_color;
out vec3 position;
out vec3 normal;
out vec2 uv;
out vec4 tangent;
out vec3 light_color;   // glColor3f(L.x, L.y, L.z): 0.5 L + 0.5, interpolated, never renormalised
out vec3 vertex_reflection;  // GL_REFLECTION_MAP texgen per vertex, interpolated unnormalised
void main() {
    vec3 u = normalize(in_position - eye);
    vec3 n = normalize(in_normal);
    vertex_reflection = u - 2.0 * dot(n, u) * n;
    position = in_position;
    normal = in_normal;
    uv = in_uv;
    tangent = in_tangent;
    light_color = in_color;
    gl_Position = mvp * vec4(in_position, 1.0);
}
"""

_FRAGMENT_HEAD = """
#version 330
uniform sampler2D normal_map;    // texture unit 0
uniform sampler2D color_texture; // texture unit 1
uniform vec3 ambient;
uniform bool decal;
uniform bool per_pixel_light;
uniform bool light_from_texture;
uniform sampler2D light_texture; // texture unit 3: per-texel 0.5 L + 0.5 from `bakekit lightvec --texture`
uniform vec3 light;              // object space: a position, or the direction towards a light at infinity
uniform bool directional;
in vec3 position;
in vec3 normal;
in vec2 uv;
in vec4 tangent;
in vec3 light_color;
out vec4 frag;

vec3 light_vector_color() {
    if (light_from_texture) return texture(light_texture, uv).rgb;
    if (!per_pixel_light) return light_color;
    vec3 n = normalize(normal);
    vec3 t = tangent.xyz - dot(tangent.xyz, n) * n;
    t = length(t) > 0.0 ? normalize(t) : vec3(1.0, 0.0, 0.0);
    vec3 b = (tangent.w < 0.0 ? -1.0 : 1.0) * cross(n, t);
    vec3 to_light = directional ? light : light - position;
    vec3 l = length(to_light) > 0.0 ? normalize(to_light) : n;
    return 0.5 * vec3(dot(l, t), dot(l, b), dot(l, n)) + 0.5;
}
"""

FIXED_FUNCTION = _FRAGMENT_HEAD + """
void main() {
    // Stage 1: GL_COMBINE, GL_DOT3_RGB of Arg0 = the normal-map texel and Arg1 = the primary colour.
    vec3 a = texture(normal_map, uv).rgb;
    vec3 b = light_vector_color();
    float n_dot_l = clamp(4.0 * dot(a - 0.5, b - 0.5), 0.0, 1.0);
    // Stage 2: GL_MODULATE (previous * texture) or GL_DECAL (the texture's colour).
    vec3 texel = texture(color_texture, uv).rgb;
    vec3 color = decal ? texel : vec3(n_dot_l) * texel;
    // Optional stage 3: GL_ADD of a constant ambient colour (zero in the seed).
    frag = vec4(clamp(color + ambient, 0.0, 1.0), 1.0);
}
"""

CG_PROGRAM = _FRAGMENT_HEAD + """
void main() {
    vec3 color = texture(color_texture, uv).rgb;
    vec3 light_vector = 2.0 * (light_color_or_pixel() - 0.5);
    vec3 bump_normal = 2.0 * (texture(normal_map, uv).rgb - 0.5);
    float diffuse = dot(bump_normal, light_vector);       // not clamped
    frag = vec4(diffuse * color + ambient, 1.0);           // the framebuffer clamps
}
""".replace("light_color_or_pixel()", "light_vector_color()")


ENVMAP_PROGRAM = """
#version 330
uniform samplerCube environment;   // the six faces, row 0 of each file uploaded first (t = 0, no flip)
uniform vec3 eye;                  // the camera, in object (= world) space
uniform mat3 to_lookup;            // identity: world-space lookup; the view rotation: eye space (seed's texgen)
uniform bool per_vertex_reflection;
in vec3 position;
in vec3 normal;
in vec3 vertex_reflection;
out vec4 frag;
void main() {
    vec3 u = normalize(position - eye);
    vec3 n = normalize(normal);
    vec3 r = u - 2.0 * dot(n, u) * n;                 // GL_REFLECTION_MAP (CONVENTIONS.md section 5)
    if (per_vertex_reflection) r = vertex_reflection;
    frag = vec4(texture(environment, to_lookup * r).rgb, 1.0);
}
"""

FACE_FILES = ("posx", "negx", "posy", "negy", "posz", "negz")  # the GL target order


# ---------------------------------------------------------------------------------------------------
# Loading files
# ---------------------------------------------------------------------------------------------------


def read_png(path) -> np.ndarray:
    """An 8-bit PNG as ``(H, W, 3) uint8``, row 0 the top row of the file."""
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}
_TYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}


def read_glb(path) -> dict:
    """The first primitive of a GLB file: ``positions, normals, uvs (v up), tangents, colors, indices``.

    Normalised integer colours are scaled to [0, 1]; a missing attribute is ``None``.
    """
    data = open(path, "rb").read()
    magic, _version, _length = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF":
        raise ValueError(f"{path}: not a GLB file")
    offset, doc, binary = 12, None, b""
    while offset < len(data):
        chunk_length, chunk_type = struct.unpack_from("<II", data, offset)
        chunk = data[offset + 8 : offset + 8 + chunk_length]
        if chunk_type == 0x4E4F534A:  # JSON
            doc = json.loads(chunk)
        elif chunk_type == 0x004E4942:  # BIN
            binary = chunk
        offset += 8 + chunk_length

    def accessor(index):
        acc = doc["accessors"][index]
        view = doc["bufferViews"][acc["bufferView"]]
        dtype = np.dtype(_TYPES[acc["componentType"]])
        count, ncomp = acc["count"], _COMPONENTS[acc["type"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        stride = view.get("byteStride", ncomp * dtype.itemsize)
        rows = np.ndarray((count, ncomp), dtype=dtype, buffer=binary, offset=start, strides=(stride, dtype.itemsize))
        values = rows.astype(np.float64)
        if acc.get("normalized") and dtype.kind in "ui":
            values /= np.iinfo(dtype).max
        return values

    primitive = doc["meshes"][0]["primitives"][0]
    attributes = primitive["attributes"]
    get = lambda name: accessor(attributes[name]) if name in attributes else None  # noqa: E731
    uvs = get("TEXCOORD_0")
    if uvs is not None:
        uvs[:, 1] = 1.0 - uvs[:, 1]  # glTF's v grows down
    colors = get("COLOR_0")
    return {
        "positions": get("POSITION"),
        "normals": get("NORMAL"),
        "uvs": uvs,
        "tangents": get("TANGENT"),
        "colors": None if colors is None else colors[:, :3],
        "indices": accessor(primitive["indices"]).astype(np.int64).reshape(-1, 3),
    }


_PLY_TYPES = {"float": "<f4", "float32": "<f4", "double": "<f8", "uchar": "u1", "uint8": "u1", "int": "<i4",
              "uint": "<u4", "int32": "<i4", "uint32": "<u4", "short": "<i2", "ushort": "<u2"}


def read_ply(path) -> dict:
    """A binary little-endian triangle PLY, as :func:`read_glb` returns it (uchar colours scaled to [0, 1]).

    Vertex properties ``x y z``, ``nx ny nz``, ``s t`` (v up, as PLY stores it), ``tx ty tz tw``,
    ``red green blue``; faces as a ``uchar``-counted list of three ints.
    """
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    if "format binary_little_endian 1.0" not in header:
        raise ValueError(f"{path}: only binary little-endian PLY is read here")
    elements, current = [], None
    for line in header:
        words = line.split()
        if words[:1] == ["element"]:
            current = (words[1], int(words[2]), [])
            elements.append(current)
        elif words[:1] == ["property"] and words[1] != "list":
            current[2].append((words[2], _PLY_TYPES[words[1]]))
    (_, n_vertices, vertex_fields), (_, n_faces, _) = elements[0], elements[1]
    vertex = np.frombuffer(data, dtype=np.dtype(vertex_fields), count=n_vertices, offset=end)
    face = np.frombuffer(data, dtype=np.dtype([("n", "u1"), ("i", "<i4", (3,))]), count=n_faces,
                         offset=end + vertex.nbytes)
    names = vertex.dtype.names
    cols = lambda *keys: np.column_stack([vertex[k].astype(np.float64) for k in keys]) if keys[0] in names else None  # noqa: E731
    colors = cols("red", "green", "blue")
    return {
        "positions": cols("x", "y", "z"),
        "normals": cols("nx", "ny", "nz"),
        "uvs": cols("s", "t"),
        "tangents": cols("tx", "ty", "tz", "tw"),
        "colors": None if colors is None else colors / 255.0,
        "indices": face["i"].astype(np.int64),
    }


def read_cube_faces(folder) -> np.ndarray:
    """Six 8-bit PNG faces ``posx.png ... negz.png`` of ``folder`` as ``(6, N, N, 3) uint8``, rows as in the files."""
    import os

    return np.stack([read_png(os.path.join(folder, f"{name}.png")) for name in FACE_FILES])


def read_mesh(path) -> dict:
    """GLB or PLY, by the file's extension."""
    return read_ply(path) if str(path).lower().endswith(".ply") else read_glb(path)


# ---------------------------------------------------------------------------------------------------
# Drawing
# ---------------------------------------------------------------------------------------------------


def look_at(eye, target, up) -> np.ndarray:
    """``gluLookAt`` as a 4x4 matrix (column vectors)."""
    eye, target, up = (np.asarray(x, dtype=np.float64) for x in (eye, target, up))
    f = (target - eye) / np.linalg.norm(target - eye)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fov_deg, aspect, near, far) -> np.ndarray:
    """``gluPerspective`` as a 4x4 matrix."""
    f = 1.0 / np.tan(np.radians(fov_deg) / 2.0)
    return np.array(
        [[f / aspect, 0, 0, 0], [0, f, 0, 0], [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
         [0, 0, -1, 0]]
    )


def upload_texture(ctx, pixels: np.ndarray, filter: str = "nearest", flip: bool = True):
    """A ``GL_TEXTURE_2D`` from ``(H, W, 3) uint8``: bottom row first (t = v, §1), GL_REPEAT, no mipmaps."""
    import moderngl

    rows = pixels[::-1] if flip else pixels
    h, w = rows.shape[:2]
    texture = ctx.texture((w, h), rows.shape[2], np.ascontiguousarray(rows).tobytes(), alignment=1)
    gl_filter = moderngl.NEAREST if filter == "nearest" else moderngl.LINEAR
    texture.filter = (gl_filter, gl_filter)
    texture.repeat_x = texture.repeat_y = True
    return texture


def upload_cube(ctx, faces: np.ndarray, filter: str = "linear"):
    """A ``GL_TEXTURE_CUBE_MAP`` from ``(6, N, N, 3) uint8`` faces: each face's row 0 first (§4), CLAMP_TO_EDGE."""
    import moderngl

    n = faces.shape[1]
    texture = ctx.texture_cube((n, n), 3, np.ascontiguousarray(faces).tobytes(), alignment=1)
    gl_filter = moderngl.NEAREST if filter == "nearest" else moderngl.LINEAR
    texture.filter = (gl_filter, gl_filter)
    texture.repeat_x = texture.repeat_y = False
    return texture


def render(ctx, mesh: dict, normal_map=None, color_map=None, *, eye=(0, 0, 5), target=(0, 0, 0), up=(0, 1, 0),
           fov=45.0, size=(256, 256), texenv="modulate", program="fixed", ambient=(0, 0, 0), filter="nearest",
           light=None, directional=False, per_pixel_light=False, flip_upload=True, envmap=None, envmap_space="world",
           light_texture=None, reflect="pixel"):
    """Draw ``mesh`` (as :func:`read_glb` returns) and read it back.

    Returns ``(image (H, W, 3) uint8, coverage (H, W) bool)``, row 0 the top row (GL's framebuffer is read
    bottom row first and flipped). ``normal_map`` and ``color_map`` are ``(H, W, 3) uint8`` arrays (flat
    normal and white when absent). ``flip_upload=False`` is the classic mistake of uploading the file's
    top row first (kept for the tests' negative control). ``envmap``: ``(6, N, N, 3) uint8`` cube faces; the
    mesh is then drawn as a mirror reflecting them (``envmap_space="eye"``: the lookup in eye coordinates, as
    the seed's GL_REFLECTION_MAP texgen with an identity texture matrix). ``light_texture``: an
    ``(H, W, 3) uint8`` per-texel light-vector map used instead of the vertex colours.
    """
    width, height = size
    positions = np.asarray(mesh["positions"], dtype=np.float64)
    n = len(positions)
    columns = {
        "in_position": positions,
        "in_normal": mesh.get("normals") if mesh.get("normals") is not None else np.tile([0.0, 0.0, 1.0], (n, 1)),
        "in_uv": mesh.get("uvs") if mesh.get("uvs") is not None else np.zeros((n, 2)),
        "in_tangent": mesh.get("tangents") if mesh.get("tangents") is not None else np.tile([1.0, 0, 0, 1], (n, 1)),
        "in_color": mesh.get("colors") if mesh.get("colors") is not None else np.full((n, 3), 0.5),
    }
    shader = ENVMAP_PROGRAM if envmap is not None else CG_PROGRAM if program == "cg" else FIXED_FUNCTION
    prog = ctx.program(vertex_shader=VERTEX_SHADER, fragment_shader=shader)
    names = [name for name in columns if name in prog]
    interleaved = np.concatenate([np.asarray(columns[k], dtype=np.float32) for k in names], axis=1)
    layout = " ".join(f"{np.asarray(columns[k]).shape[1]}f" for k in names)
    vbo = ctx.buffer(np.ascontiguousarray(interleaved).tobytes())
    ibo = ctx.buffer(np.asarray(mesh["indices"], dtype=np.uint32).tobytes())
    vao = ctx.vertex_array(prog, [(vbo, layout, *names)], index_buffer=ibo, index_element_size=4)

    flat = np.full((1, 1, 3), (128, 128, 255), dtype=np.uint8)
    white = np.full((1, 1, 3), 255, dtype=np.uint8)
    textures = [
        upload_texture(ctx, normal_map if normal_map is not None else flat, filter, flip_upload),
        upload_texture(ctx, color_map if color_map is not None else white, filter, flip_upload),
    ]
    textures[0].use(location=0)
    textures[1].use(location=1)
    if envmap is not None:
        cube = upload_cube(ctx, envmap, filter)
        cube.use(location=2)
        textures.append(cube)
    if light_texture is not None:
        lights = upload_texture(ctx, light_texture, filter, flip_upload)
        lights.use(location=3)
        textures.append(lights)

    centre = 0.5 * (positions.min(axis=0) + positions.max(axis=0))
    radius = 0.5 * np.linalg.norm(positions.max(axis=0) - positions.min(axis=0))
    distance = np.linalg.norm(np.asarray(eye, dtype=np.float64) - centre)
    near = max(1e-3 * distance, distance - 1.01 * radius)
    far = distance + 1.01 * radius
    mvp = perspective(fov, width / height, near, far) @ look_at(eye, target, up)

    view = look_at(eye, target, up)
    to_lookup = view[:3, :3] if envmap_space == "eye" else np.eye(3)
    uniforms = {"mvp": tuple(mvp.T.ravel()), "normal_map": 0, "color_texture": 1, "ambient": tuple(ambient),
                "environment": 2, "light_texture": 3, "light_from_texture": light_texture is not None,
                "per_vertex_reflection": reflect == "vertex", "eye": tuple(float(x) for x in eye), "to_lookup": tuple(to_lookup.T.ravel()),
                "decal": texenv == "decal", "per_pixel_light": bool(per_pixel_light),
                "light": tuple(light) if light is not None else (0.0, 0.0, 1.0), "directional": bool(directional)}
    for name, value in uniforms.items():
        if name in prog:
            prog[name].value = value

    fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer((width, height), 4)],
                          depth_attachment=ctx.depth_renderbuffer((width, height)))
    fbo.use()
    ctx.viewport = (0, 0, width, height)
    ctx.enable(ctx.DEPTH_TEST)
    fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
    vao.render()
    rgba = np.frombuffer(fbo.read(components=4, alignment=1), dtype=np.uint8).reshape(height, width, 4)[::-1]
    ctx.disable(ctx.DEPTH_TEST)  # leave a shared context as found (a later draw without a cleared depth buffer)
    for obj in (vao, vbo, ibo, prog, fbo, *textures):
        obj.release()
    return np.ascontiguousarray(rgba[..., :3]), rgba[..., 3] > 0


def main(argv=None):
    import argparse

    import moderngl
    from PIL import Image

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mesh")
    parser.add_argument("--normal-map")
    parser.add_argument("--color")
    parser.add_argument("--eye", default="0,0,5")
    parser.add_argument("--target", default="0,0,0")
    parser.add_argument("--fov", type=float, default=45.0)
    parser.add_argument("--size", type=int, default=512)
    parser.add_argument("--program", choices=["fixed", "cg"], default="fixed")
    parser.add_argument("--texenv", choices=["modulate", "decal"], default="modulate")
    parser.add_argument("--filter", choices=["nearest", "linear"], default="linear")
    parser.add_argument("-o", "--output", required=True)
    args = parser.parse_args(argv)
    vec = lambda text: tuple(float(x) for x in text.split(","))  # noqa: E731
    ctx = moderngl.create_context(standalone=True, backend="egl", require=330)
    image, _ = render(ctx, read_mesh(args.mesh),
                      read_png(args.normal_map) if args.normal_map else None,
                      read_png(args.color) if args.color else None,
                      eye=vec(args.eye), target=vec(args.target), fov=args.fov, size=(args.size, args.size),
                      texenv=args.texenv, program=args.program, filter=args.filter)
    Image.fromarray(image).save(args.output)


if __name__ == "__main__":
    main()
