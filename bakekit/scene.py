"""The small scene format ``bakekit cubemap --scene`` captures into six cube faces, by ray casting (Embree).

A scene file is text, one statement per line; ``#`` starts a comment; paths are relative to the scene
file. Statements (at most one ``background`` and one ``light``; any number of ``mesh``)::

    # bakekit scene 1
    background 0.25 0.35 0.6                    # an emissive colour (linear RGB) where rays miss
    background sky.exr convention=openexr       # ... or a panorama, in any --pano-convention
    light towards=-1,2,1 colour=1,1,1 ambient=0.15 shadows=no
    mesh teapot.obj colour=0.8,0.2,0.1 translate=0,0,-3 scale=1
    mesh floor.ply                              # its vertex colours (sRGB, as PLY stores them)
    mesh box.obj texture=bricks.png             # a base-colour texture (sRGB) through the mesh's UVs

``mesh FILE [colour=R,G,B] [texture=FILE] [translate=X,Y,Z] [scale=S]``: OBJ, PLY, STL, OFF, glTF/GLB.
The base colour is the texture (sampled bilinearly at the hit's UV, v up, CONVENTIONS.md §1) if given,
else the mesh's vertex colours, else ``colour`` (default 0.8 grey); colours in files are sRGB and are
decoded to linear, ``colour=`` is linear.

``light towards=X,Y,Z [colour=R,G,B] [ambient=A] [shadows=yes|no]``: one directional light, ``towards``
pointing from the surface to the light. Shading is fixed-function GL's diffuse term:
``base * (ambient + (1 - ambient) * colour * max(0, n . L))`` with the interpolated vertex normal turned
to face the ray; no light statement means unlit: ``base`` as it is. Shadows (a second ray towards the
light) are off by default, as in the seed's fixed-function pipeline.

Rays start at ``--at`` and go through every face texel (``--samples N``: an N x N grid of sub-texel
positions, averaged). Errors name the file and the line: ``room.scene:3: ...``.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import BakeError, InputError, OptionError

STATEMENTS = ("background", "light", "mesh")


@dataclass
class SceneMesh:
    positions: np.ndarray  # (V, 3) float64, transformed
    faces: np.ndarray  # (F, 3) int64
    normals: np.ndarray  # (V, 3) float64 unit
    base: str  # "texture" | "vertex" | "colour"
    colour: np.ndarray  # (3,) linear
    vertex_colours: np.ndarray | None = None  # (V, 3) linear
    uvs: np.ndarray | None = None  # (V, 2) v up
    texture: np.ndarray | None = None  # (H, W, 3) linear


@dataclass
class Scene:
    path: Path | None
    meshes: list[SceneMesh] = field(default_factory=list)
    background: np.ndarray = field(default_factory=lambda: np.zeros(3))
    panorama: np.ndarray | None = None
    panorama_convention: str = "openexr"
    light_towards: np.ndarray | None = None
    light_colour: np.ndarray = field(default_factory=lambda: np.ones(3))
    ambient: float = 0.0
    shadows: bool = False
    inputs: list[str] = field(default_factory=list)

    @property
    def triangles(self) -> int:
        return int(sum(len(m.faces) for m in self.meshes))

    @property
    def stats(self) -> dict:
        return {"meshes": len(self.meshes), "triangles": self.triangles}


class SceneError(InputError):
    """A scene file that cannot be read; the message names the file and line."""


def _numbers(text: str, count: int, where: str, what: str) -> np.ndarray:
    parts = text.split(",")
    try:
        values = np.array([float(p) for p in parts], dtype=np.float64)
    except ValueError:
        raise SceneError(f"{where}: {what}={text!r} is not {count} numbers separated by commas") from None
    if len(values) != count or not np.isfinite(values).all():
        raise SceneError(f"{where}: {what}={text!r} is not {count} finite numbers")
    return values


def _options(words: list[str], allowed: tuple[str, ...], where: str, statement: str) -> dict:
    out = {}
    for w in words:
        if "=" not in w:
            raise SceneError(f"{where}: {statement}: expected key=value, got {w!r}")
        key, value = w.split("=", 1)
        if key not in allowed:
            raise SceneError(f"{where}: {statement}: unknown option {key!r}; valid: {', '.join(allowed)}")
        if key in out:
            raise SceneError(f"{where}: {statement}: {key} given twice")
        out[key] = value
    return out


def parse_scene(text: str, path: str | os.PathLike | None = None, max_pixels: int | None = None) -> Scene:
    """Parse a scene's ``text`` (relative paths against ``path``'s folder); read its meshes and images."""
    from . import conventions as conv
    from .cubemap import sanitise_radiance
    from .encode import srgb_to_linear
    from .io.images import DEFAULT_MAX_PIXELS, read_image
    from .io.meshes import read_mesh, smooth_normals

    max_pixels = max_pixels or DEFAULT_MAX_PIXELS
    name = str(path) if path is not None else "<scene>"
    folder = Path(path).parent if path is not None else Path(".")
    scene = Scene(Path(path) if path is not None else None)
    seen = set()
    for number, raw in enumerate(text.splitlines(), start=1):
        where = f"{name}:{number}"
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        words = line.split()
        statement, args = words[0], words[1:]
        if statement not in STATEMENTS:
            raise SceneError(f"{where}: unknown statement {statement!r}; valid: {', '.join(STATEMENTS)}")
        if statement in ("background", "light") and statement in seen:
            raise SceneError(f"{where}: a scene has at most one {statement}")
        seen.add(statement)
        if statement == "background":
            if not args:
                raise SceneError(f"{where}: background needs R G B or a panorama file")
            try:
                rgb = [float(a) for a in args]
            except ValueError:
                rgb = None
            if rgb is not None:
                if len(rgb) != 3 or not all(np.isfinite(rgb)) or min(rgb) < 0:
                    raise SceneError(f"{where}: background colour is three finite numbers >= 0, not {' '.join(args)}")
                scene.background = np.array(rgb)
            else:
                opts = _options(args[1:], ("convention",), where, "background")
                convention = opts.get("convention", "openexr")
                if convention not in conv.PANORAMA_CONVENTIONS:
                    raise SceneError(f"{where}: unknown convention {convention!r}; valid: "
                                     f"{', '.join(conv.PANORAMA_CONVENTIONS)}")
                file = folder / args[0]
                try:
                    image = read_image(file, max_pixels=max_pixels)
                except BakeError as exc:
                    raise SceneError(f"{where}: {exc}") from None
                px = image.pixels[..., :3] if image.pixels.shape[2] >= 3 else np.repeat(image.pixels[..., :1], 3, -1)
                if image.is_integer:
                    px = srgb_to_linear(px)
                scene.panorama = sanitise_radiance(px)[0]
                scene.panorama_convention = convention
                scene.inputs.append(str(file))
        elif statement == "light":
            opts = _options(args, ("towards", "colour", "ambient", "shadows"), where, "light")
            if "towards" not in opts:
                raise SceneError(f"{where}: light needs towards=X,Y,Z (from the surface to the light)")
            towards = _numbers(opts["towards"], 3, where, "towards")
            if np.linalg.norm(towards) == 0:
                raise SceneError(f"{where}: towards=0,0,0 has no direction")
            scene.light_towards = towards / np.linalg.norm(towards)
            if "colour" in opts:
                scene.light_colour = _numbers(opts["colour"], 3, where, "colour")
            if "ambient" in opts:
                a = _numbers(opts["ambient"], 1, where, "ambient")[0]
                if not 0 <= a <= 1:
                    raise SceneError(f"{where}: ambient={a} is not in [0, 1]")
                scene.ambient = float(a)
            if "shadows" in opts:
                if opts["shadows"] not in ("yes", "no"):
                    raise SceneError(f"{where}: shadows is yes or no, not {opts['shadows']!r}")
                scene.shadows = opts["shadows"] == "yes"
        else:  # mesh
            if not args:
                raise SceneError(f"{where}: mesh needs a file")
            opts = _options(args[1:], ("colour", "texture", "translate", "scale"), where, "mesh")
            file = folder / args[0]
            try:
                data = read_mesh(file)
            except BakeError as exc:
                raise SceneError(f"{where}: {exc}") from None
            if len(data.faces) == 0:
                raise SceneError(f"{where}: {file} has no triangles")
            scene.inputs.append(str(file))
            scale = _numbers(opts["scale"], 1, where, "scale")[0] if "scale" in opts else 1.0
            if scale == 0:
                raise SceneError(f"{where}: scale=0 flattens the mesh")
            translate = _numbers(opts["translate"], 3, where, "translate") if "translate" in opts else np.zeros(3)
            positions = data.positions * scale + translate
            if not np.isfinite(positions).all():
                raise SceneError(f"{where}: {file} has non-finite vertices")
            normals = data.normals if data.normals is not None else smooth_normals(data.positions, data.faces)
            normals = normals * np.sign(scale)
            colour = _numbers(opts["colour"], 3, where, "colour") if "colour" in opts else np.full(3, 0.8)
            mesh = SceneMesh(positions, data.faces, normals, "colour", colour)
            if "texture" in opts:
                if data.uvs is None:
                    raise SceneError(f"{where}: texture= needs UVs, and {file} has none")
                tfile = folder / opts["texture"]
                try:
                    image = read_image(tfile, max_pixels=max_pixels)
                except BakeError as exc:
                    raise SceneError(f"{where}: {exc}") from None
                px = image.pixels[..., :3] if image.pixels.shape[2] >= 3 else np.repeat(image.pixels[..., :1], 3, -1)
                mesh.texture = srgb_to_linear(px) if image.is_integer else sanitise_radiance(px)[0]
                mesh.uvs = data.uvs
                mesh.base = "texture"
                scene.inputs.append(str(tfile))
            elif data.colors is not None:
                mesh.vertex_colours = srgb_to_linear(data.colors[:, :3]).astype(np.float64)
                mesh.base = "vertex"
            scene.meshes.append(mesh)
    return scene


def load_scene(path: str | os.PathLike, max_pixels: int | None = None) -> Scene:
    """Read and parse a scene file (see the module docstring)."""
    from .io.paths import check_readable_file

    p = check_readable_file(path, "scene")  # a folder, a FIFO, a link loop: each said as what it is
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read the scene: {exc}") from None
    scene = parse_scene(text, p, max_pixels)
    scene.inputs.insert(0, str(p))
    return scene


# ---------------------------------------------------------------------------------------------------
# Capture
# ---------------------------------------------------------------------------------------------------


class _Tracer:
    """Embree over all meshes of a scene, concatenated (:class:`bakekit.raycast.RayScene`: float32 inside
    Embree, geometry shifted to its centre, robust (watertight) triangle tests)."""

    def __init__(self, scene: Scene):
        from .raycast import RayScene

        offsets = np.cumsum([0] + [len(m.positions) for m in scene.meshes])
        self.positions = np.concatenate([m.positions for m in scene.meshes])
        self.faces = np.concatenate([m.faces + o for m, o in zip(scene.meshes, offsets)])
        self.face_mesh = np.concatenate([np.full(len(m.faces), k) for k, m in enumerate(scene.meshes)])
        self.face_base = np.cumsum([0] + [len(m.faces) for m in scene.meshes])
        self.rays = RayScene(self.positions, self.faces)
        self.centre = self.rays.centre

    def run(self, origins: np.ndarray, directions: np.ndarray):
        """Closest hits: ``(triangle (N,) int64, -1 a miss; u, v (N,) float32)``, Embree's barycentrics."""
        r = self.rays.cast(origins, directions)
        return r.triangle, r.u, r.v

    def occluded(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        return self.rays.occluded(origins, directions)


def _sample_texture(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear, repeating, v up (CONVENTIONS.md §1): texel (r, c) centre at u = (c+.5)/W, v = 1-(r+.5)/H."""
    h, w = texture.shape[:2]
    x = np.mod(uv[:, 0], 1.0) * w - 0.5
    y = np.mod(1.0 - uv[:, 1], 1.0) * h - 0.5
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    fx = (x - x0)[:, None]
    fy = (y - y0)[:, None]
    flat = texture.reshape(-1, texture.shape[2])

    def at(r, c):
        return flat[np.mod(r, h) * w + np.mod(c, w)]

    top = at(y0, x0) * (1 - fx) + at(y0, x0 + 1) * fx
    bottom = at(y0 + 1, x0) * (1 - fx) + at(y0 + 1, x0 + 1) * fx
    return top * (1 - fy) + bottom * fy


def shade_rays(scene: Scene, tracer: _Tracer | None, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Linear radiance ``(M, 3) float32`` seen along unit ``directions (M, 3)`` from ``origin``."""
    from .cubemap import sample_latlong

    m = len(directions)
    out = np.empty((m, 3), dtype=np.float64)
    if tracer is not None:
        prim, u, v = tracer.run(origin, directions)
    else:
        prim = np.full(m, -1)
        u = v = np.zeros(m, dtype=np.float32)
    miss = prim < 0
    if np.any(miss):
        if scene.panorama is not None:
            out[miss] = sample_latlong(scene.panorama, directions[miss], "bilinear", scene.panorama_convention)
        else:
            out[miss] = scene.background
    hit = np.flatnonzero(~miss)
    if len(hit):
        f = prim[hit]
        bary = np.stack([1.0 - u[hit] - v[hit], u[hit], v[hit]], axis=1).astype(np.float64)
        np.clip(bary, 0.0, 1.0, out=bary)
        bary /= bary.sum(axis=1, keepdims=True)
        base = np.empty((len(hit), 3))
        normal = np.empty((len(hit), 3))
        mesh_of = tracer.face_mesh[f]
        for k, mesh in enumerate(scene.meshes):
            sel = np.flatnonzero(mesh_of == k)
            if not len(sel):
                continue
            tri = mesh.faces[f[sel] - tracer.face_base[k]]
            b = bary[sel][:, :, None]
            normal[sel] = (mesh.normals[tri] * b).sum(axis=1)
            if mesh.base == "texture":
                uv = (mesh.uvs[tri] * b).sum(axis=1)
                base[sel] = _sample_texture(mesh.texture, uv)
            elif mesh.base == "vertex":
                base[sel] = (mesh.vertex_colours[tri] * b).sum(axis=1)
            else:
                base[sel] = mesh.colour
        d = directions[hit]
        length = np.linalg.norm(normal, axis=1, keepdims=True)
        normal = np.where(length > 0, normal / np.where(length > 0, length, 1.0), -d)
        facing = np.sum(normal * d, axis=1) > 0
        normal[facing] *= -1.0  # turn the normal towards the ray's origin
        if scene.light_towards is None:
            shade = np.ones((len(hit), 3))
        else:
            ndotl = np.clip(normal @ scene.light_towards, 0.0, None)
            if scene.shadows and tracer is not None:
                lit = np.flatnonzero(ndotl > 0)
                if len(lit):
                    t = np.asarray(scene.light_towards)
                    # the hit point, from the ray's distance along it, lifted off the surface
                    tri = tracer.faces[f[lit]]
                    p = (tracer.positions[tri] * bary[lit][:, :, None]).sum(axis=1)
                    scale = 1e-4 * max(1.0, float(np.abs(tracer.positions).max()))
                    blocked = tracer.occluded(p + normal[lit] * scale, np.broadcast_to(t, p.shape))
                    ndotl[lit[blocked]] = 0.0
            shade = scene.ambient + (1.0 - scene.ambient) * ndotl[:, None] * scene.light_colour[None, :]
        out[hit] = base * shade
    return out.astype(np.float32)


def capture_faces(scene: Scene, at, size: int, samples: int = 1, yaw_deg: float = 0.0, progress=None) -> np.ndarray:
    """Render ``scene`` from ``at`` into six ``size x size`` faces ``(6, N, N, 3) float32`` (CONVENTIONS.md §4).

    Each texel averages ``samples x samples`` rays through a regular grid of sub-texel positions (with
    ``samples = 1``, the ray through the texel centre). ``yaw_deg`` turns the captured environment about +Y,
    as ``--yaw`` does for panoramas.
    """
    from .conventions import cube_face_direction
    from .cubemap import yaw_matrix
    from .progress import report

    try:
        origin = np.asarray(at, dtype=np.float64)
    except (TypeError, ValueError):
        origin = None
    if origin is None or origin.shape != (3,) or not np.isfinite(origin).all():
        raise OptionError(f"{at!r} is not a finite point X,Y,Z", "--at")
    tracer = _Tracer(scene) if scene.meshes else None
    k = int(samples)
    offsets = (np.arange(k) + 0.5) / k
    faces = np.zeros((6, size, size, 3), dtype=np.float32)
    rot = yaw_matrix(yaw_deg) if yaw_deg else None
    idx = (np.arange(size, dtype=np.float64))
    for face in range(6):
        acc = np.zeros((size * size, 3), dtype=np.float64)
        for oy in offsets:
            for ox in offsets:
                sc = (idx[None, :] + ox) / size * 2 - 1
                tc = (idx[:, None] + oy) / size * 2 - 1
                d = cube_face_direction(face, *np.broadcast_arrays(sc, tc)).reshape(-1, 3)
                d /= np.linalg.norm(d, axis=1, keepdims=True)
                if rot is not None:
                    d = d @ rot  # out(d) = scene(R^T d)
                acc += shade_rays(scene, tracer, origin, d)
        faces[face] = (acc / (k * k)).reshape(size, size, 3)
        report(progress, (face + 1) / 6)
    return faces


def benchmark_scene(triangles: int = 100_000) -> Scene:
    """A generated scene of about ``triangles`` triangles around the origin (a torus ring, a floor, a dome)."""
    n_torus = int(triangles * 0.8)
    seg = max(8, int(np.sqrt(n_torus / 2 * 1.25)))
    sides = max(4, int(n_torus / 2 / seg))
    a = np.linspace(0, 2 * np.pi, seg, endpoint=False)
    b = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    A, Bm = np.meshgrid(a, b, indexing="ij")
    normal = np.stack([np.cos(A) * np.cos(Bm), np.sin(Bm), np.sin(A) * np.cos(Bm)], -1).reshape(-1, 3)
    pos = 3.0 * np.stack([np.cos(A), np.zeros_like(A), np.sin(A)], -1).reshape(-1, 3) + 0.8 * normal
    i, j = np.meshgrid(np.arange(seg), np.arange(sides), indexing="ij")
    v00 = i * sides + j
    v10 = ((i + 1) % seg) * sides + j
    v01 = i * sides + (j + 1) % sides
    v11 = ((i + 1) % seg) * sides + (j + 1) % sides
    tris = np.concatenate([np.stack([v00, v10, v01], -1).reshape(-1, 3), np.stack([v10, v11, v01], -1).reshape(-1, 3)])
    torus = SceneMesh(pos, tris, normal, "vertex", np.full(3, 0.8), vertex_colours=0.5 + 0.5 * np.abs(normal))
    g = max(2, int(np.sqrt((triangles - len(tris)) / 2)))
    xs = np.linspace(-10, 10, g + 1)
    X, Z = np.meshgrid(xs, xs, indexing="ij")
    fpos = np.stack([X, np.full_like(X, -1.5), Z], -1).reshape(-1, 3)
    fi, fj = np.meshgrid(np.arange(g), np.arange(g), indexing="ij")
    f00 = fi * (g + 1) + fj
    ftris = np.concatenate([np.stack([f00, f00 + 1, f00 + g + 1], -1).reshape(-1, 3),
                            np.stack([f00 + 1, f00 + g + 2, f00 + g + 1], -1).reshape(-1, 3)])
    floor = SceneMesh(fpos, ftris, np.tile([0.0, 1.0, 0.0], (len(fpos), 1)), "colour", np.array([0.6, 0.55, 0.5]))
    return Scene(None, [torus, floor], background=np.array([0.3, 0.45, 0.8]), light_towards=np.array([0.3, 0.9, 0.3]) /
                 np.linalg.norm([0.3, 0.9, 0.3]), ambient=0.2)


__all__ = ["Scene", "SceneError", "SceneMesh", "benchmark_scene", "capture_faces", "load_scene", "parse_scene",
           "shade_rays"]
