"""The small scene format ``bakekit cubemap --scene`` captures (:mod:`bakekit.scene`): its description
(:class:`Scene`, :class:`SceneMesh`) and the parser that reads a scene file and the meshes and images it names.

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

Errors name the file and the line: ``room.scene:3: ...``.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import conventions as conv
from ..encode import sanitise_radiance, srgb_to_linear
from ..errors import BakeError, InputError
from .images import DEFAULT_MAX_PIXELS, read_image
from .meshes import read_mesh, smooth_normals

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
    from .paths import check_readable_file

    p = check_readable_file(path, "scene")  # a folder, a FIFO, a link loop: each said as what it is
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read the scene: {exc}") from None
    scene = parse_scene(text, p, max_pixels)
    scene.inputs.insert(0, str(p))
    return scene


__all__ = ["STATEMENTS", "Scene", "SceneError", "SceneMesh", "load_scene", "parse_scene"]
