"""``bakekit preview`` file to file: read a mesh and its textures, render (:mod:`bakekit.preview`), write a PNG."""
from __future__ import annotations

import numpy as np

from .. import lightvec
from ..errors import InputError, OptionError
from ..io.envmaps import cube_source_files
from ..preview import framing_camera, render
from . import sources
from .cubemap import read_cube
from ..io.publish import publishes


@publishes
def bake_preview(
    source,
    output,
    *,
    eye=None,
    target=None,
    up=None,
    fov: float = 40.0,
    size: tuple[int, int] = (512, 512),
    shading: str | None = None,
    normal_map=None,
    color=None,
    light=None,
    directional: bool = False,
    light_vectors: str = "vertex",
    texenv: str = "modulate",
    program: str = "fixed",
    ambient=(0.0, 0.0, 0.0),
    filter: str = "linear",
    background=(0.0, 0.0, 0.0),
    envmap=None,
    envmap_space: str = "world",
    reflect: str = "pixel",
    segments: tuple[int, int] | None = None,
    uv_scale=None,
    light_texture=None,
    alpha: bool = False,
    max_pixels: int | None = None,
    progress=None,
):
    """``bakekit preview``: render ``source`` (a mesh file or a built-in surface) to the PNG ``output``.

    ``shading`` defaults to ``envmap`` when ``envmap`` (a cube map: a folder of faces, a cross, a strip or an
    OpenEXR cube, read by :func:`bakekit.bakes.cubemap.read_cube`) is given and ``dot3`` otherwise; ``filter``
    applies to the cube map too (``linear`` is GL_LINEAR within a face, GL_CLAMP_TO_EDGE, not seamless). Images are read with
    :func:`bakekit.io.images.read_image`. ``alpha`` adds a fourth channel, 1 where a surface covers the
    pixel and 0 elsewhere. See :func:`render` for the rest. Returns a ``BakeSummary``.
    """
    from pathlib import Path

    from ..io.images import DEFAULT_MAX_PIXELS, read_image, resolve_output_format, write_image
    from ..io.paths import check_outputs
    from ..progress import report
    from ..summary import BakeSummary

    summary = BakeSummary("preview")
    max_pixels = max_pixels or DEFAULT_MAX_PIXELS
    if shading is None:
        shading = "envmap" if envmap is not None else "dot3"
    if shading == "envmap" and envmap is None:
        raise OptionError("shading envmap needs a cube map", "envmap")
    source_is_file = str(source) != sources.BUILTIN_TEAPOT and (Path(source).exists() or bool(Path(source).suffix))
    inputs = [p for p in (source if source_is_file else None, normal_map, color, light_texture) if p is not None]
    if envmap is not None:
        inputs += cube_source_files(envmap)  # the faces themselves: an output must not land on one
    check_outputs([output], inputs)
    _, depth, compression = resolve_output_format(output, None, None)
    summary.choices.update({"shading": shading, "filter": filter})

    with summary.timer("read"):
        mesh = sources.load_source(source, segments, uv_scale)
        normal_pixels = read_image(normal_map, max_pixels=max_pixels).pixels if normal_map is not None else None
        color_pixels = read_image(color, max_pixels=max_pixels).pixels if color is not None else None
        light_pixels = read_image(light_texture, max_pixels=max_pixels).pixels if light_texture is not None else None
        for path_, px in ((normal_map, normal_pixels), (color, color_pixels), (light_texture, light_pixels)):
            if px is not None and not np.isfinite(px).all():
                bad = int(np.count_nonzero(~np.isfinite(px)))
                raise InputError(f"{path_}: {bad} non-finite sample{'s' if bad > 1 else ''} (NaN or inf) in a texture")
        envmap_faces = None
        if envmap is not None:
            envmap_faces = read_cube(envmap)
    inputs += list(getattr(mesh, "sources", ()))  # a glTF's external buffers: the depfile names them too
    for p in inputs:
        summary.add_input(p)
    if shading == "dot3":
        summary.choices.update({"program": program, "texenv": texenv, "light_vectors": light_vectors,
                                "light": ("from the light-vector texture" if light_texture is not None else
                                          "from the mesh's vertex colours" if light is None else tuple(light))})
        if light is not None and (mesh.tangents is None or mesh.normals is None):
            with summary.timer("compute"):
                mesh = lightvec.with_tangent_frame(mesh, summary)
    report(progress, 0.2)
    width, height = size
    camera = framing_camera(mesh.positions, fov, width, height, eye, target, up)
    summary.choices["camera"] = {"eye": camera.eye, "target": camera.target, "up": camera.up, "fov": camera.fov}
    with summary.timer("compute"):
        result = render(
            mesh, camera, shading=shading, normal_map=normal_pixels, color_map=color_pixels, light=light,
            directional=directional, light_vectors=light_vectors, texenv=texenv, program=program, ambient=ambient,
            filter=filter, background=background, envmap=envmap_faces, envmap_space=envmap_space,
            envmap_filter="nearest" if filter == "nearest" else "bilinear", reflect=reflect,
            light_texture=light_pixels,
        )
    summary.stats.update(result.stats)
    report(progress, 0.8)
    pixels = result.image
    if alpha:
        pixels = np.concatenate([pixels, result.coverage[..., None].astype(np.float32)], axis=2)
    with summary.timer("write"):
        summary.outputs.append(write_image(output, pixels, depth=depth, compression=compression, colorspace="srgb"))
    report(progress, 1.0)
    return summary
