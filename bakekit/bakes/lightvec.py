"""``bakekit lightvec`` file to file: per-vertex (and optionally per-texel) tangent-space light vectors
(:mod:`bakekit.lightvec`)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import OptionError
from ..lightvec import (
    DEFAULT_PER_TOLERANCE_DEG, PER_CHOICES, bake_light_texture, encode_light_vectors, interpolation_error_bound_deg,
    light_directions, tangent_light_vectors, with_tangent_frame,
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
    per: str = "vertex",
    tolerance: float = DEFAULT_PER_TOLERANCE_DEG,
    progress: ProgressFn | None = None,
    mip_options=None,
) -> BakeSummary:
    """``bakekit lightvec``: per-vertex RGB light vectors as vertex colours (GLB ``COLOR_0`` or PLY), written
    with the tangents they were computed in; optionally the same per texel into ``texture``.

    ``light``: the light's position in object space, or with ``directional`` the direction towards it.
    ``size``: ``(width, height)`` of the texture; ``uv_scale`` as :func:`load_source` (the written UVs are
    scaled). ``mip_options``: a :class:`bakekit.mipoutput.MipOptions` for ``texture`` (``--mips``, ``.ktx2``/``.dds``);
    its levels average the light vectors as directions and renormalise them. ``per``: ``vertex`` (the
    colours, and ``texture`` too when given), ``texel`` (``texture`` is required) or ``auto``: the
    per-triangle estimate :func:`~bakekit.lightvec.interpolation_error_bound_deg` decides; when every
    triangle is within ``tolerance`` degrees the colours suffice and ``texture`` is not written, else
    ``texture`` is baked for the whole mesh. Returns a :class:`BakeSummary`.
    """
    from dataclasses import replace

    from ..io.images import write_image
    from ..io.meshes import write_mesh
    from ..io.paths import check_outputs
    from ..mipoutput import planned_outputs, resolve_output, write_normal_output

    summary = BakeSummary("lightvec")
    if per not in PER_CHOICES:
        raise OptionError(f"unknown choice {per!r}; valid: {', '.join(PER_CHOICES)}", "per")
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise OptionError(f"must be a finite angle >= 0 degrees, not {tolerance!r}", "tolerance")
    if per in ("texel", "auto") and texture is None:
        raise OptionError(f"`per` {per} bakes per-texel vectors into `texture`: name the image", "texture")
    out_ext = Path(output).suffix.lower()
    IMAGE_EXTENSIONS = (".png", ".exr", ".tif", ".tiff", ".hdr", ".jpg", ".jpeg", ".tga")
    if out_ext not in MESH_OUTPUT_EXTENSIONS:
        why = (" (OBJ cannot carry tangents)" if out_ext == ".obj"
               else f"; an image of them is `texture` {Path(output).name}" if out_ext in IMAGE_EXTENSIONS else "")
        raise OptionError(f"{output}: -o writes a mesh: light vectors travel as vertex colours with their tangents; "
                          f"write {', '.join(MESH_OUTPUT_EXTENSIONS)}{why}", "output")
    source_is_file = str(source) != BUILTIN_TEAPOT and (Path(source).exists() or bool(Path(source).suffix))
    check_outputs([output, texture], [source] if source_is_file else [])
    mipped = False
    if texture is not None:
        tex_fmt, depth, compression, mipped = resolve_output(texture, mip_options, depth, compression, False, "vector")
        if mipped:
            check_outputs(planned_outputs(texture, mip_options, *size) + [output], [source] if source_is_file else [])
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
    if per == "auto":
        with summary.timer("compute"):
            estimate = interpolation_error_bound_deg(mesh.positions, mesh.faces, light, directional)
        worst = float(estimate.max()) if estimate.size else 0.0
        over = float(np.mean(estimate > tolerance)) if estimate.size else 0.0
        chosen = "vertex" if worst <= tolerance else "texel"
        summary.choices.update(per_requested="auto", per=chosen, tolerance_deg=tolerance, estimated_error_deg=worst,
                               triangles_over_tolerance=over)
        if chosen == "vertex":
            summary.note(f"`per` auto chose vertex: the vertex colours' estimated interpolation error is at most "
                         f"{worst:.3g} deg (tolerance {tolerance:g} deg); {texture} not written")
            texture = None
        else:
            summary.note(f"`per` auto chose texel: {100 * over:.3g}% of the triangles exceed the tolerance "
                         f"{tolerance:g} deg with per-vertex vectors (estimated up to {worst:.3g} deg, triangle "
                         f"size against light distance); {texture} baked for the whole mesh")
    elif per == "texel":
        summary.choices["per"] = per
    if texture is not None:
        width, height = size
        with summary.timer("compute"):
            encoded, covered, tstats = bake_light_texture(mesh, light, directional, width, height)
        summary.stats.update({f"texture_{k}": v for k, v in tstats.items()})
        report(progress, 0.8)
        with summary.timer("write"):
            if mipped:
                vectors = 2.0 * encoded.astype(np.float64) - 1.0  # exact for float32 encodings
                outputs, mip_stats = write_normal_output(
                    texture, vectors.astype(np.float32), mip_options,
                    depth=None if tex_fmt in ("ktx2", "dds") else depth, compression=compression, data="vector")
                summary.outputs.extend(outputs)
                summary.stats.update({f"texture_{k}": v for k, v in mip_stats.items()})
            else:
                summary.outputs.append(write_image(texture, encoded, depth=depth, compression=compression,
                                                   colorspace="data"))
    report(progress, 1.0)
    return summary
