"""Environment maps on disk: the six-face cube-map folder (every naming scheme and the ``cubemap.json``
manifest) and OpenEXR environment maps (CONVENTIONS.md §4). One reader and one writer for every command
that takes or makes a cube-map folder (``cubemap``, ``compare``, ``preview``).

A folder's faces are found from its manifest when it has one (bakekit's, or any JSON that pairs a face -
``posx``, ``+x`` or a GL target name such as ``GL_TEXTURE_CUBE_MAP_POSITIVE_X`` - with a file name), else
from six files named by one of :data:`NAME_SCHEMES` with one extension of :data:`READ_EXTENSIONS`.
Faces come back as stored (GL order and orientation, §4); decoding sRGB and layouts is
:mod:`bakekit.cubemap`'s business.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..conventions import CUBE_FACE_NAMES, CUBE_FACES
from ..errors import BakeError, InputError
from .images import DEFAULT_MAX_PIXELS, read_image
from .paths import check_readable_file, write_bytes_atomic

FACE_FORMATS = ("exr", "png", "hdr")
FACE_EXTENSIONS = {"exr": ".exr", "png": ".png", "hdr": ".hdr"}
READ_EXTENSIONS = (".exr", ".png", ".hdr", ".tif", ".tiff", ".tga", ".jpg", ".jpeg")
MANIFEST = "cubemap.json"

# File stems of the six faces, in the GL order +X, -X, +Y, -Y, +Z, -Z (``--names``).
NAME_SCHEMES: dict[str, tuple[str, ...]] = {
    "posx": CUBE_FACE_NAMES,  # posx negx posy negy posz negz (bakekit's default)
    "px": ("px", "nx", "py", "ny", "pz", "nz"),  # three.js examples
    "right": ("right", "left", "top", "bottom", "front", "back"),  # skybox tutorials: front = +Z
}

# Keys a manifest may use for a face: GL target names (with or without the prefix), their enums in hex,
# bakekit's stems and +x ... -z.
_TARGET_TO_FACE = {f.target: f.name for f in CUBE_FACES}
_TARGET_TO_FACE.update({f.target.replace("GL_TEXTURE_CUBE_MAP_", ""): f.name for f in CUBE_FACES})
_TARGET_TO_FACE.update({hex(f.gl_enum): f.name for f in CUBE_FACES})
_TARGET_TO_FACE.update({f.name: f.name for f in CUBE_FACES})
_TARGET_TO_FACE.update({n: f for n, f in zip(("+x", "-x", "+y", "-y", "+z", "-z"), CUBE_FACE_NAMES)})


# ---------------------------------------------------------------------------------------------------
# Reading a folder of faces
# ---------------------------------------------------------------------------------------------------
def cube_face_paths(folder: str | os.PathLike, names: str | None = None) -> tuple[list[Path], str]:
    """The six face files of a cube-map folder in the order +X, -X, +Y, -Y, +Z, -Z (§4), and how they were
    found: ``"manifest"`` or the name of the scheme (``posx``, ``px``, ``right``).

    ``names`` restricts the search to one scheme of :data:`NAME_SCHEMES` (a manifest still wins). Where
    several extensions hold all six faces the first of :data:`READ_EXTENSIONS` is taken; a scheme with
    some faces present and others missing is an :class:`InputError` naming the missing files.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder; a cube map is a folder of six faces")
    manifest = folder / MANIFEST
    if manifest.is_file():
        return _manifest_faces(manifest), "manifest"
    schemes = [names] if names else list(NAME_SCHEMES)
    for scheme in schemes:
        for ext in READ_EXTENSIONS:
            paths = [folder / f"{stem}{ext}" for stem in NAME_SCHEMES[scheme]]
            if all(p.is_file() for p in paths):
                return paths, scheme
        for ext in READ_EXTENSIONS:
            present = [p for p in (folder / f"{stem}{ext}" for stem in NAME_SCHEMES[scheme]) if p.is_file()]
            if present:
                missing = [p.name for p in (folder / f"{s}{ext}" for s in NAME_SCHEMES[scheme]) if not p.is_file()]
                raise InputError(f"{folder}: face files missing: {', '.join(missing)}")
    valid = "; ".join(" ".join(v) for v in NAME_SCHEMES.values())
    raise InputError(f"{folder}: no {MANIFEST} and no six face files named {valid}")


def _manifest_faces(manifest: Path) -> list[Path]:
    try:
        data = json.loads(manifest.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{manifest}: not a readable JSON manifest: {exc}") from None
    found: dict[str, str] = {}
    _walk_manifest(data, found)
    missing = [n for n in CUBE_FACE_NAMES if n not in found]
    if missing:
        raise InputError(f"{manifest}: names no file for {', '.join(missing)}")
    files = [manifest.parent / found[n] for n in CUBE_FACE_NAMES]
    for f in files:
        check_readable_file(f, "cube face")
    return files


def _walk_manifest(node, found: dict) -> None:
    if isinstance(node, dict):
        file_value = next((node[k] for k in ("file", "path", "filename", "image") if isinstance(node.get(k), str)), None)
        face_value = next((node[k] for k in ("face", "target", "name", "gl_target") if isinstance(node.get(k), str)), None)
        if file_value and face_value and _face_key(face_value):
            found.setdefault(_face_key(face_value), file_value)
        for key, value in node.items():
            if isinstance(value, str) and _face_key(key) and _looks_like_file(value):
                found.setdefault(_face_key(key), value)
            else:
                _walk_manifest(value, found)
    elif isinstance(node, list):
        for item in node:
            _walk_manifest(item, found)


def _face_key(text: str) -> str | None:
    t = text.strip()
    return _TARGET_TO_FACE.get(t) or _TARGET_TO_FACE.get(t.lower()) or _TARGET_TO_FACE.get(t.upper())


def _looks_like_file(value: str) -> bool:
    return "." in Path(value).name


def cube_source_files(path: str | os.PathLike, names: str | None = None) -> list[Path]:
    """The files a cube map at ``path`` is read from: a folder's six faces (and its manifest), else the file
    itself (a cross, a strip, an OpenEXR cube or a panorama). A ``cubemap.json`` stands for its folder."""
    p = Path(path)
    if p.name == MANIFEST and p.is_file():
        p = p.parent
    if not p.is_dir():
        return [p]
    paths, how = cube_face_paths(p, names)
    return list(paths) + ([p / MANIFEST] if how == "manifest" else [])


@dataclass
class CubeFolder:
    """Six faces as read: ``pixels (6, N, N, C) float32`` in GL order, values as stored (integers scaled
    to [0, 1], no sRGB decoding); ``is_integer`` when every face is 8/16-bit; the first face's ``depth``;
    ``inputs`` the files read (faces, then the manifest); ``how`` as :func:`cube_face_paths`."""

    pixels: np.ndarray
    is_integer: bool
    depth: str
    inputs: list[str]
    how: str


def read_cube_folder(folder: str | os.PathLike, names: str | None = None,
                     max_pixels: int | None = None) -> CubeFolder:
    """Read the six faces of a cube-map folder (:func:`cube_face_paths`); they must be square and alike."""
    folder = Path(folder)
    paths, how = cube_face_paths(folder, names)
    images = [read_image(q, max_pixels=max_pixels or DEFAULT_MAX_PIXELS) for q in paths]
    first = images[0]
    for q, im in zip(paths, images):
        if im.width != im.height:
            raise InputError(f"{q}: a cube face must be square, not {im.width}x{im.height}")
        if (im.width, im.pixels.shape[2]) != (first.width, first.pixels.shape[2]):
            raise InputError(
                f"{q}: is {im.width}x{im.height} with {im.pixels.shape[2]} channels, but {paths[0].name} is "
                f"{first.width}x{first.height} with {first.pixels.shape[2]}: faces must match"
            )
    pixels = np.stack([im.pixels for im in images])
    is_integer = all(im.is_integer for im in images)
    inputs = [str(q) for q in paths] + ([str(folder / MANIFEST)] if how == "manifest" else [])
    return CubeFolder(pixels, is_integer, first.depth, inputs, how)


# ---------------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------------
def write_exr_envmap(path: str | os.PathLike, pixels: np.ndarray, envmap: str, depth: str = "half",
                     compression: str = "zip") -> dict:
    """Write an OpenEXR environment map (``envmap`` = ``latlong`` or ``cube``) through the OpenEXR module.

    OpenImageIO writes no file at all when asked for ``textureformat`` on a scanline EXR (seen here), so
    this writer sets OpenEXR's own ``envmap`` attribute. Atomic, no time stamp.
    """
    import OpenEXR

    from .images import exr_compression, write_exr_file


    px = np.asarray(pixels, dtype=np.float32)
    h, w, c = px.shape
    dtype = np.float16 if depth == "half" else np.float32
    header = {"compression": exr_compression(compression), "type": OpenEXR.scanlineimage,
              "envmap": OpenEXR.ENVMAP_CUBE if envmap == "cube" else OpenEXR.ENVMAP_LATLONG}
    names = {1: "Y", 2: "YA", 3: "RGB", 4: "RGBA"}.get(c)
    if names is None:
        raise BakeError(f"{path}: cannot write {c} channels as an OpenEXR environment map")
    data = np.ascontiguousarray(px.astype(dtype))
    channels = {"RGB" if c == 3 else "RGBA": data} if c in (3, 4) else {n: np.ascontiguousarray(data[..., k])
                                                                        for k, n in enumerate(names)}
    size = write_exr_file(path, header, channels)
    return {"path": str(path), "width": w, "height": h, "channels": c, "depth": depth, "bytes": size,
            "envmap": envmap}


def manifest_dict(files: list[str], size: int, depth: str, choices: dict) -> dict:
    """The ``cubemap.json`` manifest: each face's file and GL target, and the conventions used (§4)."""
    faces = []
    for f, file in zip(CUBE_FACES, files):
        axis = "xyz"
        faces.append({
            "file": file,
            "target": f.target,
            "gl_enum": f.gl_enum,
            "major_axis": f"{'+' if f.major_sign > 0 else '-'}r{axis[f.major_axis]}",
            "sc": f"{'+' if f.sc_sign > 0 else '-'}r{axis[f.sc_axis]}",
            "tc": f"{'+' if f.tc_sign > 0 else '-'}r{axis[f.tc_axis]}",
        })
    return {
        "format": "bakekit-cubemap",
        "version": 1,
        "size": size,
        "depth": depth,
        "faces": faces,
        "conventions": {
            "table": "OpenGL 4.6 core, section 8.13, Table 8.19; face order +X -X +Y -Y +Z -Z",
            "texel_centres": "s = (i + 0.5)/N, t = (j + 0.5)/N",
            "rows": "row 0 of each file is t = 0: upload it first, no flip",
            "world": "y up, right-handed",
            **choices,
        },
    }


def write_manifest(folder: str | os.PathLike, files: list[str], size: int, depth: str, choices: dict) -> dict:
    """Write ``folder/cubemap.json`` (:func:`manifest_dict`) atomically; returns ``{"path", "bytes"}``."""
    path = Path(folder) / MANIFEST
    data = (json.dumps(manifest_dict(files, size, depth, choices), indent=2) + "\n").encode()
    write_bytes_atomic(path, data)
    return {"path": str(path), "bytes": len(data)}
