"""``bakekit lightvec`` file to file: per-vertex (and optionally per-texel) tangent-space light vectors
(:mod:`bakekit.lightvec`)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import OptionError
from ..lightvec import (
    bake_light_texture, encode_light_vectors, light_directions, tangent_light_vectors, with_tangent_frame,
)
from ..progress import ProgressFn, report
from ..summary import BakeSummary
from .sources import BUILTIN_TEAPOT, load_source
from ..io.publish import publishes


MESH_OUTPUT_EXTENSIONS = (".glb", ".gltf", ".ply")


@publishes
def bake_lightvec(
    source: str | os.PathLike,
    output: str | os.PathLike,
    *,
    light,
    directional: bool = False,
    texture: str | os.PathLike | None = None,
    size: tuple[int, int] = (256, 256),
    depth: str | None = None,
    compression: str | None = None,
    segments: tuple[int, int] | None = None,
    uv_scale=None,
    progress: ProgressFn | None = None,
) -> BakeSummary:
    """``bakekit lightvec``: per-vertex RGB light vectors as vertex colours (GLB ``COLOR_0`` or PLY), written
    with the tangents they were computed in; optionally the same per texel into ``texture``.

    ``light``: the light's position in object space, or with ``directional`` the direction towards it.
    ``size``: ``(width, height)`` of the texture; ``uv_scale`` as :func:`load_source` (the written UVs are
    scaled). Returns a :class:`BakeSummary`.
    """
    from dataclasses import replace

    from ..io.images import resolve_output_format, write_image
    from ..io.meshes import write_mesh
    from ..io.paths import check_outputs

    summary = BakeSummary("lightvec")
    out_ext = Path(output).suffix.lower()
    IMAGE_EXTENSIONS = (".png", ".exr", ".tif", ".tiff", ".hdr", ".jpg", ".jpeg", ".tga")
    if out_ext not in MESH_OUTPUT_EXTENSIONS:
        why = (" (OBJ cannot carry tangents)" if out_ext == ".obj"
               else f"; an image of them is `texture` {Path(output).name}" if out_ext in IMAGE_EXTENSIONS else "")
        raise OptionError(f"{output}: -o writes a mesh: light vectors travel as vertex colours with their tangents; "
                          f"write {', '.join(MESH_OUTPUT_EXTENSIONS)}{why}", "output")
    source_is_file = str(source) != BUILTIN_TEAPOT and (Path(source).exists() or bool(Path(source).suffix))
    check_outputs([output, texture], [source] if source_is_file else [])
    if texture is not None:
        _, depth, compression = resolve_output_format(texture, depth, compression)
    light_directions(np.zeros((1, 3)), light, directional)  # validates the light before any reading
    summary.choices.update({"light": tuple(float(x) for x in light), "directional": bool(directional)})

    with summary.timer("read"):
        mesh = load_source(source, segments, uv_scale)
    if source_is_file:
        summary.add_input(source)
    for extra in getattr(mesh, "sources", ()):  # a glTF's external buffers: the depfile names them too
        summary.add_input(extra)
    report(progress, 0.1)
    with summary.timer("compute"):
        mesh = with_tangent_frame(mesh, summary)
        L_ts, stats = tangent_light_vectors(mesh.positions, mesh.normals, mesh.tangents, light, directional, mesh.faces)
        mesh = replace(mesh, colors=encode_light_vectors(L_ts).astype(np.float64))
    summary.stats.update(stats)
    if stats["light_at_vertex"]:
        summary.warn(f"the light sits on {stats['light_at_vertex']} vertices; they get L = (0, 0, 1)")
    report(progress, 0.4)
    with summary.timer("write"):
        summary.outputs.append(write_mesh(output, mesh))
    if texture is not None:
        width, height = size
        with summary.timer("compute"):
            encoded, covered, tstats = bake_light_texture(mesh, light, directional, width, height)
        summary.stats.update({f"texture_{k}": v for k, v in tstats.items()})
        report(progress, 0.8)
        with summary.timer("write"):
            summary.outputs.append(write_image(texture, encoded, depth=depth, compression=compression, colorspace="data"))
    report(progress, 1.0)
    return summary
