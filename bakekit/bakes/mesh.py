"""``bakekit mesh`` file to file: read HIGH and LOW, ray-cast bake (:mod:`bakekit.meshbake`), pad, encode, write."""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from ..errors import MeshError, OptionError
from ..meshbake import (
    BACKFACES, BITANGENTS, HIGH_NORMALS, HighScene, SPACES, UNWRAPS, _mikktspace, _summed_stats, bake_normals,
    bake_udim_tiles, check_choice, pad_normals, prepare_low, ADAPTIVE_SAMPLES, DEFAULT_ADAPTIVE_TOLERANCE_DEG,
    bake_normals_adaptive,
)
from ..progress import ProgressFn
from ..raster import SAMPLE_COUNTS
from ..io.publish import publishes


@publishes
def bake_mesh(high_path, low_path, output, *, size=(1024, 1024), samples: int = 1, front: float | None = None,
              rear: float | None = None, cage_path=None, space: str = "tangent", bitangent: str = "per-pixel",
              high_normals: str = "smooth", backfaces: str = "skip", unwrap_mode: str = "auto", padding: int = 16,
              miss_mask=None, low_out=None, y_down: bool = False, signed: bool = False, channels: str = "rgb",
              depth: str | None = None, compression: str | None = None, threads: int | None = None,
              progress: ProgressFn | None = None, coverage_out=None, match_names: str | None = None,
              match_suffix="_low,_high", udim: bool = False, allow_external_uris: bool = False, mip_options=None,
              tolerance: float = DEFAULT_ADAPTIVE_TOLERANCE_DEG):
    """``bakekit mesh HIGH LOW -o OUT``: read, bake (:func:`bake_normals`), pad, encode, write.

    ``mip_options``: a :class:`bakekit.mipoutput.MipOptions` (``--mips``, ``.ktx2``/``.dds``, roughness), not
    with UDIM tiles; uncovered texels beyond the padding stay zero vectors and count as nothing in the means.

    ``miss_mask``: also write the fraction of each texel's rays that found no HIGH surface (1 = all missed).
    ``coverage_out``: also write the fraction of each texel's samples inside LOW's triangles, before padding
    (1 = covered, the polarity ``bakekit compare --mask`` / ``--coverage`` read).

    ``size``: ``(width, height)`` or an int. Returns a :class:`bakekit.summary.BakeSummary` whose stats count
    samples, rays, misses (samples and texels), backface skips, degenerate frames and rays per second.
    ``match_names``: ``"strict"`` or ``"loose"`` bake groups by name (:mod:`bakekit.groups`, suffixes
    ``match_suffix``), None for none. An ``output`` with the ``<UDIM>`` token (required with ``udim``)
    writes one image per UDIM tile (:mod:`bakekit.udim`); ``miss_mask`` then needs the token too.
    ``allow_external_uris``: read glTF buffers outside the asset's folder (listed as inputs).
    """
    from ..encode import encode_vectors
    from ..io.images import resolve_output_format, write_image
    from ..io.meshes import WRITE_EXTENSIONS, read_mesh, split_vertices_by_corner, write_mesh
    from ..io.paths import check_outputs
    from ..mipoutput import planned_outputs, resolve_output, write_normal_output
    from ..summary import BakeSummary

    summary = BakeSummary("mesh")
    width, height = (size, size) if isinstance(size, int) else (int(size[0]), int(size[1]))
    if samples != "auto" and samples not in SAMPLE_COUNTS:
        raise OptionError(f"{samples} samples per texel; valid: {', '.join(map(str, SAMPLE_COUNTS))}, auto", "samples")
    if samples == "auto" and not (np.isfinite(tolerance) and tolerance >= 0):
        raise OptionError(f"must be a finite angle >= 0 degrees, not {tolerance!r}", "tolerance")
    for value, valid, option in ((space, SPACES, "space"), (bitangent, BITANGENTS, "bitangent"),
                                 (high_normals, HIGH_NORMALS, "high_normals"), (backfaces, BACKFACES, "backfaces"),
                                 (unwrap_mode, UNWRAPS, "unwrap"), (channels, ("rgb", "rg"), "channels")):
        check_choice(value, valid, option)
    if not (isinstance(padding, int) and padding >= 0):
        raise OptionError(f"{padding!r} must be a whole number of texels >= 0", "padding")
    fmt, depth, compression, mipped = resolve_output(output, mip_options, depth, compression, signed, "normal",
                                                        channels)
    if signed:
        from ..encode import check_signed_storage

        check_signed_storage(fmt, depth)
    if space == "object" and y_down:
        raise OptionError("`y_down` flips the tangent-space green channel; it has no meaning with `space` object",
                          "y_down")
    if space == "object" and channels == "rg":
        raise OptionError("object-space normals need all three channels (z can be negative)", "channels")
    mask_format = None
    if miss_mask is not None:
        mask_format = resolve_output_format(miss_mask, None, None, option="miss_mask")
    coverage_format = None
    if coverage_out is not None:
        coverage_format = resolve_output_format(coverage_out, None, None, option="coverage_out")
    if low_out is not None and Path(low_out).suffix.lower() not in WRITE_EXTENSIONS:
        raise OptionError(f"{low_out}: cannot write mesh format {Path(low_out).suffix or '(none)'}; "
                          f"expected one of {', '.join(WRITE_EXTENSIONS)}", "low_out")
    from ..groups import match_meshes, parse_suffixes
    from ..udim import check_pattern, has_token, tile_path

    tiled = check_pattern(output, udim)
    if tiled and samples == "auto":
        raise OptionError("auto is not offered with UDIM tiles yet; give 1, 4 or 16", "samples")
    for mask, name in ((miss_mask, "miss_mask"), (coverage_out, "coverage_out")):
        if tiled and mask is not None and not has_token(mask):
            raise OptionError(f"{mask}: with UDIM tiles this mask needs the <UDIM> token too", name)
    suffixes = parse_suffixes(match_suffix) if match_names is not None else None
    check_outputs([output, miss_mask, coverage_out, low_out], [high_path, low_path, cage_path])
    if mipped:
        if tiled:
            raise OptionError("mip chains are written for one map, not for UDIM tiles", "udim")
        check_outputs(planned_outputs(output, mip_options, width, height) + [miss_mask, coverage_out, low_out],
                      [high_path, low_path, cage_path])

    def read(path):
        mesh = read_mesh(path, allow_external_uris=allow_external_uris)
        summary.add_input(path)
        for source in mesh.sources:  # a glTF's external buffers: the depfile must name them too
            summary.add_input(source)
        return mesh

    with summary.timer("read"):
        low_file = read(low_path)
        cage_file = None
        if cage_path is not None:
            cage_file = read(cage_path)
            if cage_file.n_vertices != low_file.n_vertices or not np.array_equal(cage_file.faces, low_file.faces):
                raise MeshError(f"{cage_path}: a cage must have LOW's topology ({low_file.n_vertices} vertices, "
                                f"the same faces); it has {cage_file.n_vertices} vertices and "
                                f"{cage_file.n_faces} faces")
    with summary.timer("prepare"):
        low, vmapping = prepare_low(low_file, unwrap_mode, summary)
        cage = None
        if cage_file is not None:
            cage = cage_file.positions if vmapping is None else cage_file.positions[vmapping]
    # LOW's tangents (and the import of their module's dependencies) run on a worker thread while HIGH is
    # read and built: both of those spend most of their time outside the GIL (file reads, Embree's build)
    pool = ThreadPoolExecutor(1)
    try:
        tangent_job = None
        if space == "tangent" or low_out is not None:
            tangent_job = pool.submit(_mikktspace, low)
        from ..raycast import prepare_backend

        prepare_backend()  # Embree loaded meanwhile: a large OBJ HIGH may still be read ahead (bakekit.io.readahead)
        with summary.timer("read"):
            high = read(high_path)
        groups = None if match_names is None else match_meshes(low, high, match_names, suffixes)
        with summary.timer("build"):
            scene = HighScene(high, high_normals)
        with summary.timer("tangents"):  # only the time left waiting for them
            corner_tangents = None if tangent_job is None else tangent_job.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    with summary.timer("compute"):
        options = dict(samples=samples, front=front, rear=rear, cage=cage, space=space, bitangent=bitangent,
                       backfaces=backfaces, corner_tangents=corner_tangents, threads=threads, progress=progress,
                       groups=groups)
        if samples == "auto":
            options.pop("samples")
            tiles = [(None, bake_normals_adaptive(low, scene, width, height, tolerance=tolerance, **options))]
        elif tiled:
            tiles = bake_udim_tiles(low, scene, width, height, **options)
        else:
            tiles = [(None, bake_normals(low, scene, width, height, **options))]
    stats = _summed_stats([result.stats for _, result in tiles])
    for tile, result in tiles:
        with summary.timer("pad"):
            padded = pad_normals(result.normals, result.coverage, padding, inplace=True)
        if space == "tangent":
            from ..conventions import apply_y_convention

            apply_y_convention(padded, y_down)
        with summary.timer("write"):
            if mipped:
                outputs, mip_stats = write_normal_output(
                    output, padded, mip_options, depth=None if fmt in ("ktx2", "dds") else depth,
                    compression=compression, channels=channels, signed=signed, assume_unit=True)
                summary.outputs.extend(outputs)
                summary.stats.update(mip_stats)
                summary.choices.update(mips=mip_options.mips, mip_filter=mip_options.mip_filter)
            else:
                stored = encode_vectors(padded if channels == "rgb" else padded[:, :, :2], signed=signed)
                summary.outputs.append(write_image(output if tile is None else tile_path(output, tile), stored,
                                                   depth=depth, compression=compression))
            if miss_mask is not None:
                summary.outputs.append(write_image(miss_mask if tile is None else tile_path(miss_mask, tile),
                                                   result.misses, depth=mask_format[1], compression=mask_format[2]))
            if coverage_out is not None:
                summary.outputs.append(write_image(coverage_out if tile is None else tile_path(coverage_out, tile),
                                                   result.coverage, depth=coverage_format[1],
                                                   compression=coverage_format[2]))
    with summary.timer("write"):
        if low_out is not None:
            exported = split_vertices_by_corner(low, corner_tangents)
            summary.outputs.append(write_mesh(low_out, exported))
            if Path(low_out).suffix.lower() == ".obj":
                summary.warn(f"{low_out}: OBJ carries no tangents; the consumer must regenerate MikkTSpace tangents "
                             "(write .glb to ship the exact ones)")
    compute = summary.timings.get("compute", 0.0)
    summary.choices.update(space=space, bitangent=bitangent if space == "tangent" else None, samples=samples,
                           high_normals=high_normals, backfaces=backfaces, cage=str(cage_path) if cage_path else None,
                           front=stats["front"], rear=stats["rear"], padding=padding, depth=depth, channels=channels,
                           convention=("y-down (DirectX)" if y_down else "y-up (OpenGL)") if space == "tangent"
                           else None, encoding="signed" if signed else "0.5 n + 0.5", tangents="MikkTSpace",
                           match_names=match_names, match_suffix=",".join(suffixes) if suffixes else None,
                           bake_groups=len(groups.names) if groups is not None else None,
                           udim_tiles=[t for t, _ in tiles] if tiled else None)
    summary.choices = {k: v for k, v in summary.choices.items() if v is not None}
    summary.stats.update(width=width, height=height, low_faces=low.n_faces, high_faces=high.n_faces,
                         covered_texels=stats["covered_texels"], samples=stats["samples"], rays=stats["rays"],
                         hits=stats["hits"], misses=stats["misses"], miss_texels=stats["miss_texels"],
                         backface_skips=stats["backface_skips"], degenerate_frames=stats["degenerate_frames"],
                         overlapped_samples=stats["overlapped_samples"],
                         rays_per_s=round(stats["rays"] / compute) if compute > 0 else None)
    if samples == "auto":
        summary.choices.update(samples_requested="auto", tolerance_deg=tolerance,
                               resampled_fraction=stats["resampled_fraction"],
                               estimated_error_deg=stats["estimated_error_deg"])
        summary.note(f"`samples` auto: 1 ray per texel, {ADAPTIVE_SAMPLES} on the "
                     f"{100 * stats['resampled_fraction']:.3g}% of texels whose normal turns by more than "
                     f"2 x {tolerance:g} deg to a neighbour (estimated error left at 1 sample: at most "
                     f"{stats['estimated_error_deg']:.3g} deg)")
    if stats["samples"] == 0:
        summary.warn(f"{low_path}: LOW's uvs cover no texel of the {width}x{height} map")
    if stats["misses"]:
        share = 100 * stats["misses"] / stats["samples"]
        summary.warn(f"{stats['misses']} of {stats['samples']} samples ({share:.3g} %) "
                     f"found no HIGH surface and are flat; increase `front`/`rear` or use `cage`")
    hits_or_back = stats["hits"] + stats["backface_first_hits"]
    if backfaces == "skip" and hits_or_back and stats["backface_first_hits"] > 0.5 * max(stats["samples"], 1):
        summary.warn(f"{stats['backface_first_hits']} rays first hit the back of HIGH's faces: HIGH's faces may "
                     "point inwards (try `backfaces` accept) or `front` is too small")
    if stats["overlapped_samples"]:
        summary.warn(f"{stats['overlapped_samples']} samples lie in overlapping uv islands; each keeps the bake of "
                     "its lowest-numbered triangle")
    if stats["degenerate_frames"]:
        summary.warn(f"{stats['degenerate_frames']} samples have a degenerate tangent frame and are flat")
    return summary
