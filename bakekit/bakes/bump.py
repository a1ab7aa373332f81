"""``bakekit bump`` file to file: perturbed normals of a bump on a surface (:mod:`bakekit.bump`), written with
optional heights and the tessellated surface."""
from __future__ import annotations

import os

import numpy as np

from .. import expr as expr_module
from ..bump import BumpMap, DEFAULT_TOLERANCE_DEG, _check_choices, bake_bump_arrays, seam_report
from ..errors import OptionError
from ..progress import ProgressFn
from ..surfaces import make_surface
from ..io.publish import publishes


def _height_out_format(path, depth):
    from ..io.images import resolve_output_format, format_of

    fmt = format_of(path)
    default = {"png": "16", "tiff": "float", "exr": "float", "hdr": "float"}[fmt]
    return resolve_output_format(path, depth or default, None, option="height_out")


@publishes
def bake_bump(
    output,
    surface: str = "plane",
    bump: str | None = None,
    bump_map=None,
    bump_scale: float = 1.0,
    bump_channel: str = "luma",
    surface_params: dict | None = None,
    size: tuple[int, int] = (512, 512),
    model: str = "exact",
    tolerance: float = DEFAULT_TOLERANCE_DEG,
    space: str = "tangent",
    on_fold: str = "clamp",
    y_down: bool = False,
    signed: bool = False,
    channels: str = "rgb",
    depth: str | None = None,
    compression: str | None = None,
    mesh=None,
    tessellation: tuple[int, int] = (64, 32),
    height_out=None,
    max_pixels: int | None = None,
    progress: ProgressFn | None = None,
    mip_options=None,
):
    """``bakekit bump`` as a function: bake the perturbed normals of a bump on a surface into ``output``.

    ``bump``: expression text (``--bump``) or ``bump_map``: a height image path (``--bump-map``), scaled by
    ``bump_scale``. ``surface_params``: e.g. ``{"radius": 2}``. ``size``: ``(width, height)``. ``mesh``:
    also write the tessellated surface (``.glb``, ``.gltf``, ``.ply``, ``.obj``) with tangents matching the
    baked frame. ``height_out``: also write d on the same grid (float formats store d; integer formats
    store ``(d - min) / (max - min)`` with the range in the summary and header attributes). ``mip_options``:
    a :class:`bakekit.mipoutput.MipOptions` for the normal map (``--mips``, ``.ktx2``/``.dds``, roughness).
    Returns a :class:`~bakekit.summary.BakeSummary`.
    """
    from ..io.images import DEFAULT_MAX_PIXELS, read_image, select_channel, write_image
    from ..io.paths import check_outputs
    from ..mipoutput import planned_outputs, resolve_output, write_normal_output
    from ..summary import BakeSummary

    summary = BakeSummary("bump")
    if (bump is None) == (bump_map is None):
        raise OptionError("give exactly one of `bump` EXPR and `bump_map` IMAGE", "bump")
    if not np.isfinite(bump_scale):
        raise OptionError(f"must be finite, not {bump_scale!r}", "bump_scale")
    if bump_map is None and bump_scale != 1.0:
        raise OptionError("applies only to `bump_map` (write the factor into the expression)", "bump_scale")
    surf = make_surface(surface, **(surface_params or {}))
    _check_choices(model, space, on_fold, tolerance)
    if channels not in ("rgb", "rg"):
        raise OptionError(f"unknown channel layout {channels!r}; valid: rgb, rg", "channels")
    if space == "object" and channels == "rg":
        raise OptionError("an object-space map needs all three channels (z is not implied)", "channels")
    if space == "object" and y_down:
        raise OptionError("applies to tangent-space maps only", "y_down")
    width, height = (int(size[0]), int(size[1]))
    if width < 1 or height < 1:
        raise OptionError(f"sizes run from 1 up, not {width}x{height}", "size")
    limit = max_pixels or DEFAULT_MAX_PIXELS
    if width * height > limit:
        raise OptionError(f"{width}x{height} = {width * height} texels is over the limit of {limit} "
                          "(`max_pixels`)", "size")
    fmt, depth, compression, mipped = resolve_output(output, mip_options, depth, compression, signed, "normal",
                                                        channels)
    if signed:
        from ..encode import check_signed_storage

        check_signed_storage(fmt, depth)
    if height_out is not None:
        h_fmt, h_depth, _ = _height_out_format(height_out, None)
        if h_fmt == "hdr":
            raise OptionError(f"{height_out}: Radiance HDR stores exactly 3 channels; write .exr, .tif or .png",
                              "height_out")
    if mesh is not None:
        from ..io.meshes import WRITE_EXTENSIONS

        ext = os.path.splitext(str(mesh))[1].lower()
        if ext not in WRITE_EXTENSIONS:
            raise OptionError(f"{mesh}: cannot write mesh format {ext or '(no extension)'}; valid: "
                              f"{', '.join(WRITE_EXTENSIONS)}", "mesh")
        nu, nv = int(tessellation[0]), int(tessellation[1])
        from ..limits import check_surface_quads

        check_surface_quads(nu * nv, f"{nu}x{nv}")  # before anything is computed
    check_outputs([output, mesh, height_out], [bump_map])
    if mipped:
        check_outputs(planned_outputs(output, mip_options, width, height) + [mesh, height_out], [bump_map])

    if bump_map is not None:
        with summary.timer("read"):
            image = read_image(bump_map, max_pixels=limit)
            h = select_channel(image, bump_channel)
        summary.add_input(bump_map)
        source = BumpMap(h, bump_scale, wrap_u=surf.periodic_u, wrap_v=surf.periodic_v, source=str(bump_map))
        summary.choices.update(bump_map=str(bump_map), bump_scale=bump_scale, bump_channel=bump_channel,
                               bump_map_derivative="bilinear central differences",
                               bump_map_edges={"u": "wrap" if surf.periodic_u else "clamp",
                                               "v": "wrap" if surf.periodic_v else "clamp"})
        if image.depth == "8":
            summary.warn(f"{bump_map}: 8-bit heights terrace; a 16-bit or float bump map gives smoother normals")
    else:
        source = expr_module.parse(bump, "bump")
        summary.choices["bump"] = bump
    summary.choices.update(surface=surf.name, surface_params=surf.params, model_requested=model, space=space,
                           on_fold=on_fold, depth=depth, channels=channels,
                           convention=("object space" if space == "object" else
                                       "y-down (DirectX)" if y_down else "y-up (OpenGL)"),
                           encoding="signed" if signed else "0.5 n + 0.5",
                           frame="T = p_u/|p_u|, B = n x T, N = n")
    if model == "auto":
        summary.choices["tolerance_deg"] = tolerance

    with summary.timer("compute"):
        seam_stats, seam_warnings = seam_report(surf, source)
        result = bake_bump_arrays(surf, source, width, height, model=model, tolerance=tolerance, space=space,
                                  on_fold=on_fold, y_down=y_down, keep_heights=height_out is not None,
                                  blinn_error=False, error_bound=True, progress=progress)
    summary.choices["model"] = result.model
    summary.stats.update(width=width, height=height, **result.stats, **seam_stats)
    for w in seam_warnings:
        summary.warn(w)
    if result.stats.get("folded_texels"):
        first = result.stats["first_fold"]
        summary.warn(f"the bump folds the surface at {result.stats['folded_texels']} texels "
                     f"({100 * result.stats['folded_fraction']:.3g}%), the first at (u, v) = "
                     f"({first['u']:.6g}, {first['v']:.6g}); `on_fold` {on_fold} applied")
    if model == "auto":
        bound = result.stats["blinn_error_bound_deg"]
        if result.model == "mixed":
            summary.note(f"`model` auto chose blinn on {100 * result.stats['blinn_fraction']:.3g}% of the texels "
                         f"(estimated error at most {result.stats['error_bound_deg']:.3g} deg) and exact elsewhere "
                         f"(blinn's estimate there reaches {bound:.3g} deg; tolerance {tolerance:g} deg)")
        else:
            summary.note(f"`model` auto chose {result.model}: blinn's estimated largest error against exact is "
                         f"{bound:.3g} deg (tolerance {tolerance:g} deg)")
        summary.choices["blinn_fraction"] = result.stats["blinn_fraction"]
        summary.choices["estimated_error_deg"] = (result.stats["error_bound_deg"] if result.model != "exact"
                                                  else 0.0)

    with summary.timer("encode"):
        normals = result.normals
        if channels == "rg":
            normals = normals[..., :2]
        from ..encode import encode_vectors

        pixels = None if mipped else encode_vectors(normals, signed=signed)
    with summary.timer("write"):
        if mipped:
            outputs, mip_stats = write_normal_output(
                output, result.normals, mip_options, depth=None if fmt in ("ktx2", "dds") else depth,
                compression=compression, channels=channels, signed=signed, assume_unit=False)
            summary.outputs.extend(outputs)
            summary.stats.update(mip_stats)
            summary.choices.update(mips=mip_options.mips, mip_filter=mip_options.mip_filter)
        else:
            summary.outputs.append(write_image(output, pixels, depth=depth, compression=compression,
                                               attributes={"bakekit:frame": "T=p_u/|p_u|,B=n x T,N=n"}))
        if height_out is not None:
            d = result.heights
            lo, hi = float(d.min()), float(d.max())
            summary.stats.update(height_min=lo, height_max=hi)
            if h_depth in ("half", "float"):
                stored = d.astype(np.float32)
            else:
                stored = ((d - lo) / (hi - lo) if hi > lo else np.zeros_like(d)).astype(np.float32)
            info = write_image(height_out, stored, depth=h_depth,
                               attributes={"bakekit:height_min": lo, "bakekit:height_max": hi})
            summary.outputs.append(info)
        if mesh is not None:
            from ..io.meshes import MeshData, write_mesh

            tess = surf.tessellate(nu, nv)
            info = write_mesh(mesh, MeshData(positions=tess["positions"], faces=tess["faces"],
                                             normals=tess["normals"], uvs=tess["uvs"], tangents=tess["tangents"]))
            summary.outputs.append(info)
            summary.choices["tessellation"] = f"{nu}x{nv}"
            if str(mesh).lower().endswith(".obj"):
                summary.warn(f"{mesh}: OBJ cannot carry tangents; write .glb for the exact baked frame")
    return summary
