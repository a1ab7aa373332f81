"""``bakekit cubemap`` file to file: read a panorama, cross, strip, cube or scene, resample
(:mod:`bakekit.cubemap`), write faces, a layout, a panorama or a sphere map."""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import conventions as conv
from ..cubemap import (
    SOURCE_KINDS, TARGET_KINDS, Environment, FaceGrid, _apply_transfer, _check_filter, _resample,
    environment_to_faces, environment_to_latlong, environment_to_sphere, exr_cube_to_faces, faces_to_exr_cube,
    faces_to_layout, guess_kind, layout_to_faces,
)
from ..encode import HALF_MAX, linear_to_srgb, sanitise_radiance, srgb_to_linear
from ..errors import InputError, OptionError
from ..io.envmaps import (
    FACE_EXTENSIONS, FACE_FORMATS, MANIFEST, NAME_SCHEMES, READ_EXTENSIONS, read_cube_folder, write_exr_envmap,
    write_manifest,
)
from ..io.images import DEFAULT_MAX_PIXELS, read_image
from ..parallel import map_blocks
from ..progress import report
from ..summary import BakeSummary
from ..io.publish import publishes


# ---------------------------------------------------------------------------------------------------
# Reading sources: files through bakekit.io.envmaps and .images, layouts through bakekit.cubemap
# ---------------------------------------------------------------------------------------------------
@dataclass
class Source:
    """What a reader found: the environment (linear), where it came from, and what was guessed."""

    env: Environment
    kind: str  # one of SOURCE_KINDS
    guessed: bool
    inputs: list[str]
    is_integer: bool  # all inputs 8/16-bit (then faces default to PNG)
    depth: str
    counts: dict


def load_source(path: str | os.PathLike, kind: str | None = None, names: str | None = None, linear: bool = False,
                convention: str = "openexr", yaw_deg: float = 0.0, max_pixels: int | None = None) -> Source:
    """Read a panorama, a cross or strip, an OpenEXR cube or a folder of six faces into a linear :class:`Source`.

    ``kind`` (``--from``) is guessed when None: a folder is ``faces``; a file by its envmap attribute, then
    its aspect ratio (2:1 latlong, 4:3 hcross, 3:4 vcross, 6:1 hstrip, 1:6 vstrip).
    """
    max_pixels = max_pixels or DEFAULT_MAX_PIXELS
    if kind is not None and kind not in SOURCE_KINDS:
        raise OptionError(f"unknown source layout {kind!r}; valid: {', '.join(SOURCE_KINDS)}", "source_kind")
    if names is not None and names not in NAME_SCHEMES:
        raise OptionError(f"unknown face naming {names!r}; valid: {', '.join(NAME_SCHEMES)}", "names")
    conv._check_convention(convention)
    p = Path(path)
    if p.name == MANIFEST and p.is_file():  # the manifest stands for its folder
        p = p.parent
    guessed = False
    if p.is_dir() or kind == "faces":
        if kind not in (None, "faces"):
            raise OptionError(f"{p}: is a folder, which holds faces, not a {kind}", "source_kind")
        if not p.is_dir():
            raise InputError(f"{p}: `source_kind` faces takes a folder of six face files")
        guessed = kind is None
        kind = "faces"
        cube = read_cube_folder(p, names, max_pixels)
        pixels, is_integer, depth, inputs = cube.pixels, cube.is_integer, cube.depth, cube.inputs
    else:
        image = read_image(p, max_pixels=max_pixels)
        if kind is None:
            kind = guess_kind(image.width, image.height, envmap=image.envmap)
            if kind is None:
                raise OptionError(
                    f"{p}: cannot tell the layout of a {image.width}x{image.height} image from its shape; "
                    f"say `source_kind` latlong|hcross|vcross|hstrip|vstrip|exr-cube", "source_kind"
                )
            # a layout the file declares (OpenEXR's envmap attribute) is read, not guessed
            guessed = image.envmap is None
        px = image.pixels
        if kind == "latlong":
            pixels = px
        elif kind == "exr-cube":
            pixels = exr_cube_to_faces(px, str(p))
        else:
            pixels = layout_to_faces(px, kind, str(p))
        is_integer = image.is_integer
        depth = image.depth
        inputs = [str(p)]
    if is_integer and not linear:
        pixels = _apply_transfer(pixels, srgb_to_linear)
    pixels, counts = sanitise_radiance(pixels)
    env = Environment("latlong" if kind == "latlong" else "cube", pixels, convention, yaw_deg)
    return Source(env, kind, guessed, inputs, is_integer, depth, counts)


def read_cube(path: str | os.PathLike, kind: str | None = None, names: str | None = None, linear: bool = True,
              max_pixels: int | None = None) -> np.ndarray:
    """A cube map from files, as ``(6, N, N, C) float32`` faces in GL order and orientation (§4).

    ``path``: a folder of faces (with or without ``cubemap.json``), a cross, a strip or an OpenEXR cube.
    Values are as stored (``linear=True``: no sRGB decoding; integers scaled to [0, 1]); pass
    ``linear=False`` to decode 8/16-bit colour files to linear light. A panorama is not a cube:
    :class:`InputError`.
    """
    src = load_source(path, kind=kind, names=names, linear=linear, max_pixels=max_pixels)
    if src.env.kind != "cube":
        raise InputError(f"{path}: is a lat-long panorama, not a cube map (convert it with bakekit cubemap)")
    return src.env.pixels


def _encode_for(pixels: np.ndarray, fmt: str, depth: str, linear: bool) -> tuple[np.ndarray, str]:
    """Pixels ready for ``write_image`` and their colour space: sRGB-encoded for integer files unless linear."""
    if depth in ("8", "16"):
        if linear:
            return np.clip(pixels, 0.0, 1.0), "linear"
        return _apply_transfer(pixels, linear_to_srgb), "srgb"
    if depth == "half" and pixels.size and (pixels.max() > HALF_MAX or pixels.min() < 0):
        return np.clip(pixels, 0.0, HALF_MAX), "linear"  # half has no room above 65504: clamp, never inf
    return pixels, "linear"


def _clamp_half_warning(pixels: np.ndarray) -> bool:
    return bool(np.any(pixels > HALF_MAX))


@publishes
def bake_cubemap(
    source: str | os.PathLike | None,
    output: str | os.PathLike,
    *,
    source_kind: str | None = None,
    to: str = "faces",
    size: int | tuple[int, int] | None = None,
    filter: str = "bilinear",
    face_format: str | None = None,
    depth: str | None = None,
    compression: str | None = None,
    names: str = "posx",
    pano_convention: str = "openexr",
    yaw_deg: float = 0.0,
    linear: bool = False,
    scene: str | os.PathLike | None = None,
    at: tuple[float, float, float] = (0.0, 0.0, 0.0),
    samples: int = 1,
    max_pixels: int | None = None,
    threads: int | None = None,
    progress=None,
    mip_options=None,
) -> BakeSummary:
    """Read ``source`` (or capture ``scene`` from ``at``), build the cube map, write ``output``.

    An ``output`` ending in ``.ktx2`` or ``.dds`` (with ``to="faces"``) is one GPU cube-map file: six faces of
    linear radiance, ``mip_options`` (a :class:`bakekit.mipoutput.MipOptions`) giving the texel format
    (default ``rgba16f``) and, with ``mips``, the whole chain (each face filtered on its own).

    ``to``: ``faces`` (a folder ``output`` of six files plus ``cubemap.json``), ``hcross`` ``vcross`` ``hstrip``
    ``vstrip`` (one image), ``latlong`` (a panorama; EXR carries ``envmap = latlong``), ``sphere`` (a
    GL_SPHERE_MAP image) or ``exr-cube`` (OpenEXR's cube, ``envmap = cube``). ``size``: face size N (for
    ``latlong`` the width, or ``(W, H)``; for ``sphere`` the side); default from the source. Returns a
    :class:`BakeSummary`; raises :class:`OptionError` for bad options before any work is done.
    """
    from ..io.images import resolve_output_format, write_image
    from ..io.paths import check_outputs

    summary = BakeSummary("cubemap")
    if to not in TARGET_KINDS:
        raise OptionError(f"unknown output layout {to!r}; valid: {', '.join(TARGET_KINDS)}", "to")
    if filter != "auto":
        _check_filter(filter)
    conv._check_convention(pano_convention)
    if names not in NAME_SCHEMES:
        raise OptionError(f"unknown face naming {names!r}; valid: {', '.join(NAME_SCHEMES)}", "names")
    if face_format is not None and face_format not in FACE_FORMATS:
        raise OptionError(f"unknown face format {face_format!r}; valid: {', '.join(FACE_FORMATS)}", "face_format")
    if face_format is not None and to != "faces":
        raise OptionError("`face_format` chooses the face files of `to` faces; other outputs take the format of "
                          "their file's extension", "face_format")
    if (source is None) == (scene is None):
        raise OptionError("give either a SOURCE image or `scene`, not both" if source is not None
                          else "give a SOURCE image or folder, or `scene` FILE", "scene")
    if not (math.isfinite(yaw_deg)):
        raise OptionError(f"{yaw_deg!r} is not finite", "yaw_deg")
    if samples < 1:
        raise OptionError(f"{samples} must be at least 1", "samples")
    out = Path(output)
    from ..io.textures import container_for
    from ..mipoutput import MipOptions, check_options

    container = container_for(out)
    if container is None and mip_options is not None and mip_options.wanted(out):
        raise OptionError("applies only to a .ktx2 or .dds cube-map output", "mips" if mip_options.mips
                          else "texture_format" if mip_options.texture_format else "roughness_out")
    if container is not None:
        mip_options = mip_options or MipOptions()
        if to != "faces":
            raise OptionError(f"{out.name}: a .ktx2/.dds output is a cube map of faces; `to` {to} writes images",
                              "to")
        for value, option in ((face_format, "face_format"), (depth, "depth"), (compression, "compression")):
            if value is not None:
                raise OptionError("applies to image outputs, not .ktx2/.dds (use `texture_format`)", option)
        texture_format = check_options(out, mip_options, "hdr")

    # Fail fast on the output side: format, depth and compression, before reading anything.
    if container is not None:
        pass
    elif to == "faces":
        if out.exists() and not out.is_dir():
            raise OptionError(f"{out}: exists and is not a folder; `to` faces writes a folder of six faces", "-o")
        if out.suffix.lower() in READ_EXTENSIONS:
            raise OptionError(f"{out}: `to` faces writes a folder; name a folder, or say `to` hcross/latlong/...",
                              "to")
    else:
        fmt, _, _ = resolve_output_format(out, depth, compression)
        if to == "exr-cube" and fmt != "exr":
            raise OptionError(f"{out.name}: `to` exr-cube writes an OpenEXR file (.exr)", "-o")

    # --- the source ---------------------------------------------------------------------------------
    with summary.timer("read"):
        if scene is not None:
            from ..io.scene import load_scene

            sc = load_scene(scene, max_pixels=max_pixels)
            for q in sc.inputs:
                summary.add_input(q)
            src = None
            is_integer, src_depth, counts = False, "float", {}
            kind_label = "scene"
        else:
            src = load_source(source, kind=source_kind, names=None, linear=linear, convention=pano_convention,
                              yaw_deg=yaw_deg, max_pixels=max_pixels)
            for q in src.inputs:
                summary.add_input(q)
            is_integer, src_depth, counts = src.is_integer, src.depth, src.counts
            kind_label = src.kind
            if src.guessed and src.kind != "faces":  # a folder can only be faces: nothing to say
                summary.note(f"{source}: read as {src.kind}, guessed from its shape (say `source_kind` to choose)")
    for what, count in counts.items():
        if count:
            label = {"nan": "NaN values set to 0", "inf": "infinite values set to 65504 (+inf) or 0 (-inf)",
                     "over_half": "values above 65504 (the largest half) set to 65504",
                     "negative": "negative values set to 0"}[what]
            summary.warn(f"{source}: {count} {label}")
    summary.stats["source_fixes"] = counts

    # --- sizes --------------------------------------------------------------------------------------
    if scene is not None:
        default_n = 256
    else:
        default_n = src.env.default_face_size()
    size_auto = isinstance(size, str)
    if size_auto:
        if size != "auto":
            raise OptionError(f"a size is N, WxH or auto, not {size!r}", "size")
        size = None
        summary.note(_auto_size_note(src.env if scene is None else None, default_n, to))
    if to in ("faces", "hcross", "vcross", "hstrip", "vstrip", "exr-cube"):
        n = _single_size(size, default_n, "face size")
        if scene is None and n > default_n:
            summary.warn(f"faces of {n} upsample a source that supports about {default_n} (`size`)")
        out_w = out_h = n
    elif to == "latlong":
        if size is None:
            out_w, out_h = 4 * default_n, 2 * default_n
        elif isinstance(size, tuple):
            out_w, out_h = int(size[0]), int(size[1])
        else:
            out_w, out_h = int(size), max(1, int(size) // 2)
        if scene is None and out_w > 4 * default_n:
            summary.warn(f"a {out_w}-wide panorama upsamples a source that supports about {4 * default_n} (`size`)")
        n = out_w
    else:  # sphere
        n = _single_size(size, 2 * default_n, "sphere-map size")
        out_w = out_h = n
    if filter == "auto":
        # a scene is captured at the output's own resolution (capture_n below): nothing is magnified
        supported = n if scene is not None else {"latlong": 4 * default_n, "sphere": 2 * default_n}.get(to, default_n)
        filter, ratio = choose_filter(n, supported)
        summary.note(f"`filter` auto chose {filter}: the output {'does not magnify' if ratio <= 1 else 'magnifies'} the "
                     f"source (size {n} against the {supported} its resolution supports, ratio {ratio:.3g})")
        summary.choices.update(filter_requested="auto", magnification=ratio)
    if size_auto:
        summary.choices["size_requested"] = "auto"
    summary.choices.update({"from": kind_label, "to": to, "filter": filter, "pano_convention": pano_convention,
                            "yaw_deg": yaw_deg})

    # --- output format ------------------------------------------------------------------------------
    if container is not None:
        ff, d, comp, outputs = container, texture_format, None, [out]
    elif to == "faces":
        ff = face_format or ("png" if is_integer else "exr")
        if ff == "png":
            d = depth or (src_depth if src_depth in ("8", "16") else "8")
        elif ff == "exr":
            d = depth or "half"
        else:
            d = depth or "float"
        ext = FACE_EXTENSIONS[ff]
        files = [f"{stem}{ext}" for stem in NAME_SCHEMES[names]]
        paths = [out / f for f in files]
        _, d, comp = resolve_output_format(paths[0], d, compression)
        if ff == "hdr" and scene is None and src.env.channels != 3:
            raise OptionError(f"Radiance HDR faces store 3 channels; the source has {src.env.channels}", "face_format")
        outputs = paths + [out / MANIFEST]
    else:
        ff, d, comp = resolve_output_format(out, depth if depth is not None else (
            (src_depth if src_depth in ("8", "16") else "8") if out.suffix.lower() == ".png" and is_integer else None),
            compression)
        outputs = [out]
    summary.choices["depth"] = d
    summary.choices["transfer"] = "srgb" if d in ("8", "16") and not linear else "linear"
    check_outputs([o for o in outputs] if to != "faces" or container is not None else [], summary.inputs)
    if to == "faces" and container is None:
        from ..io.publish import check_output_folder

        check_output_folder(out, MANIFEST, summary.inputs)  # replaced whole: a new folder or a previous cube map's
        input_keys = {os.path.realpath(i) for i in summary.inputs}
        for o in outputs:
            if os.path.realpath(o) in input_keys:
                raise OptionError(f"{o}: output would overwrite the input {o}")

    # --- compute ------------------------------------------------------------------------------------
    with summary.timer("compute"):
        if scene is not None:
            from ..scene import capture_faces

            capture_n = {"latlong": max(1, out_w // 4), "sphere": max(1, n // 2)}.get(to, n)
            faces = capture_faces(sc, at, capture_n, samples=samples, yaw_deg=yaw_deg, progress=progress)
            env = Environment("cube", faces, pano_convention, 0.0)
            summary.stats.update(sc.stats)
        else:
            env = src.env
        exact_copy = (scene is None and env.kind == "cube" and env.yaw_deg == 0.0
                      and to in ("faces", "hcross", "vcross", "hstrip", "vstrip", "exr-cube")
                      and n == env.pixels.shape[1])
        # faces resampled from a source: each face is computed and written by one task, so the writing of
        # one face overlaps the computing of the next (done in the write step below)
        pipelined = scene is None and to == "faces" and not exact_copy and container is None
        if pipelined:
            result = None
            if env.kind == "latlong" and filter == "bicubic":
                env.padded()  # made once, before the threads share it
        elif scene is not None and to in ("faces", "hcross", "vcross", "hstrip", "vstrip", "exr-cube"):
            result = env.pixels
        elif exact_copy:
            result = env.pixels
            summary.choices["filter"] = "none (same size: faces copied exactly)"
        elif to == "latlong":
            result = environment_to_latlong(env, out_w, out_h, filter, pano_convention, progress)
        elif to == "sphere":
            result = environment_to_sphere(env, n, filter, progress)
        else:
            result = environment_to_faces(env, n, filter, progress, threads=threads)
    summary.stats["size"] = n if to != "latlong" else [out_w, out_h]
    summary.stats["channels"] = int(env.channels if result is None else result.shape[-1])
    if result is not None and d == "half" and _clamp_half_warning(result):
        summary.warn("values above 65504 clamped to the largest half")

    # --- write --------------------------------------------------------------------------------------
    with summary.timer("write"):
        if container is not None:
            from ..mipoutput import write_color_output

            written, mip_stats = write_color_output(out, result, mip_options, hdr=True, cube=True)
            summary.outputs.extend(written)
            summary.stats.update(mip_stats)
            summary.choices.update(texture_format=d, mips=mip_options.mips, mip_filter=mip_options.mip_filter)
        elif to == "faces":
            from ..io.publish import current

            current().folder(out, marker=MANIFEST)  # the faces go to a temporary folder, swapped in whole
            face_seconds = [0.0] * 6
            done = [0]

            # Half EXR faces are rounded to half block by block as they are resampled (no float32 face to
            # convert afterwards; the same rounding, so the same bytes). Nothing needs the clamp of
            # _encode_for there: the source is sanitised to [0, 65504] and every filter's result lies within
            # its taps' range (bilinear's lerps and area's positive weights cannot leave it; bicubic is
            # clamped to its taps), which float16 holds.
            half_faces = ff == "exr" and d == "half"

            def write_one(k):
                if result is None:
                    start = time.perf_counter()
                    face = np.empty((n, n, env.channels), dtype=np.float16 if half_faces else np.float32)
                    _resample(env, FaceGrid(k, n), n, 2.0 / n, filter, out=face)
                    face_seconds[k] = time.perf_counter() - start
                else:
                    face = result[k]
                if face.dtype == np.float16:
                    px, cs = face, "linear"
                else:
                    px, cs = _encode_for(face, ff, d, linear)
                written = write_image(paths[k], px, depth=d, compression=comp, colorspace=cs)
                done[0] += 1
                report(progress, done[0] / 6.0)
                return written

            # one task per face on the one pool (a failure or Ctrl-C drops the faces not yet started)
            written = map_blocks(write_one, [(k,) for k in range(6)], threads=threads)
            summary.outputs.extend(written)
            if result is None:
                # thread-seconds spent resampling, inside the (overlapped) write step
                summary.timings["compute_in_write"] = round(sum(face_seconds), 6)
            choices = {"source": kind_label, "filter": summary.choices["filter"], "pano_convention": pano_convention,
                       "yaw_deg": yaw_deg, "transfer": summary.choices["transfer"], "names": names}
            summary.outputs.append(write_manifest(out, files, n, d, choices))
        elif to == "exr-cube":
            px, _ = _encode_for(faces_to_exr_cube(result), "exr", d, linear)
            summary.outputs.append(write_exr_envmap(out, px, "cube", d, comp))
        else:
            if to == "latlong" or to == "sphere":
                img = result
            else:
                img = faces_to_layout(result, to)
            if to == "latlong" and ff == "exr":
                px, _ = _encode_for(img, ff, d, linear)
                summary.outputs.append(write_exr_envmap(out, px, "latlong", d, comp))
            else:
                px, cs = _encode_for(img, ff, d, linear)
                summary.outputs.append(write_image(out, px, depth=d, compression=comp, colorspace=cs))
    return summary


def choose_filter(size: int, supported: int) -> tuple[str, float]:
    """``filter="auto"``: ``("area", ratio)`` when the output minifies the source (``size <= supported``,
    the size its angular resolution supports; area integrates each output texel's solid angle, where
    bilinear would alias), else ``("bicubic", ratio)`` (magnifying: a smooth interpolant, no blocks).
    ``ratio = size / supported``."""
    ratio = float(size) / float(max(1, supported))
    return ("area" if ratio <= 1.0 else "bicubic"), ratio


def _auto_size_note(env, default_n: int, to: str) -> str:
    """What ``size="auto"`` chose and why (the source's angular resolution)."""
    out = {"latlong": f"a {4 * default_n}x{2 * default_n} panorama", "sphere": f"a {2 * default_n} sphere map"}.get(
        to, f"faces of {default_n}")
    if env is None:
        return f"`size` auto chose {out}: a scene has no resolution of its own (the default face size 256)"
    if env.kind == "latlong":
        h, w = env.pixels.shape[:2]
        return (f"`size` auto chose {out}: a {w}x{h} panorama has 2 pi/{w} rad per texel along the equator and "
                f"pi/{h} along a meridian; four faces of N texels span the equator (pi/2 / N per texel on average), so "
                f"N = min(W/4, H/2) = {default_n} matches its mean pitch (coarser at face centres, finer at edges)")
    return f"`size` auto chose {out}: the source's own face size {default_n} (no resampling)"


def _single_size(size, default: int, what: str) -> int:
    if size is None:
        return default
    if isinstance(size, tuple):
        if size[0] != size[1]:
            raise OptionError(f"a {what} is one number N (square), not {size[0]}x{size[1]}", "size")
        return int(size[0])
    n = int(size)
    if n < 1:
        raise OptionError(f"a {what} must be at least 1, not {n}", "size")
    return n
