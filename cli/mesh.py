"""``bakekit mesh HIGH LOW -o OUT``: a thin front on :func:`bakekit.bakes.mesh.bake_mesh`."""
from __future__ import annotations

import click

from .options import library_params, SIZE, applies_only, BakeCommand, check_output_size, encoding_options, FiniteFloat, given, output_option, report_options, recipe_roles


@library_params(channels="layout", cage_path="cage")
@recipe_roles(high="input", low="input", cage="input", miss_mask="output", coverage_out="output", low_out="output")
@click.command(
    cls=BakeCommand,
    epilog="""Examples:
  bakekit mesh high.ply low.glb -o normal.png --size 2048 --low-out baked_low.glb
  bakekit mesh high.obj low.obj -o normal.exr --depth float --samples 4 --front 0.02 --rear 0.02 \\
      --miss-mask miss.png""",
)
@click.argument("high", type=click.Path(dir_okay=True))
@click.argument("low", type=click.Path(dir_okay=True))
@output_option
@click.option("--size", type=SIZE, default="1024", show_default=True, help="Map size: N or WxH texels.")
@click.option("--samples", type=click.Choice(["1", "4", "16"]), default="1", show_default=True,
              help="Samples per texel (a 1 x 1, 2 x 2 or 4 x 4 stratified grid), averaged in the output space.")
@click.option("--front", type=FiniteFloat(lo=0.0), default=None,
              help="Rays start this far outside LOW along its normal [default: 5% of LOW's bounding-box diagonal].")
@click.option("--rear", type=FiniteFloat(lo=0.0), default=None,
              help="... and end this far inside it [default: 5% of LOW's bounding-box diagonal].")
@click.option("--cage", type=click.Path(dir_okay=True), default=None,
              help="A mesh of LOW's topology: rays start on it and run through LOW (plus --rear).")
@click.option("--space", type=click.Choice(["tangent", "object"]), default="tangent", show_default=True,
              help="tangent: MikkTSpace (x = T, y = B, z = N); object: the model's axes.")
@click.option("--bitangent", type=click.Choice(["per-pixel", "per-vertex"]), default="per-pixel", show_default=True,
              help="How the consumer builds B: w cross(N, T) per pixel (Blender, glTF) or interpolated per vertex.")
@click.option("--high-normals", type=click.Choice(["smooth", "face"]), default="smooth", show_default=True,
              help="HIGH's normal at a hit: interpolated vertex normals, or the flat face normal.")
@click.option("--backfaces", type=click.Choice(["skip", "accept"]), default="skip", show_default=True,
              help="A hit on the back of a HIGH face: pass through it, or take it.")
@click.option("--unwrap", "unwrap_mode", type=click.Choice(["auto", "always", "never"]), default="auto",
              show_default=True, help="Generate LOW's uvs with xatlas: when it has none, always, or never.")
@click.option("--padding", type=click.IntRange(min=0), default=16, show_default=True,
              help="Extend each uv island outward by this many texels.")
@click.option("--miss-mask", type=click.Path(dir_okay=False), default=None,
              help="Also write the fraction of each texel's rays that found no HIGH surface (1 = all missed).")
@click.option("--coverage-out", type=click.Path(dir_okay=False), default=None,
              help="Also write the fraction of each texel inside LOW's uv triangles, before padding (1 = covered; "
                   "'bakekit compare --mask' and '--coverage' read it as is).")
@click.option("--low-out", type=click.Path(dir_okay=False), default=None,
              help="Also write LOW with the uvs, normals and tangents the bake used "
                   "(.glb keeps tangents; .obj cannot).")
@click.option("--match-names", type=click.Choice(["strict", "loose"]), is_flag=False, flag_value="strict",
              default=None, help="Bake objects pair by pair by name (NAME_low onto NAME_high): strict refuses "
                                 "unmatched objects, loose bakes them against everything. Alone: strict.")
@click.option("--match-suffix", default="_low,_high", show_default=True, metavar="LOW,HIGH",
              help="The name suffixes --match-names pairs (case-insensitive).")
@click.option("--udim", is_flag=True, default=False,
              help="UDIM tiles: -o must hold the <UDIM> token (normal.<UDIM>.png), one image per tile used.")
@click.option("--allow-external-uris", is_flag=True, default=False,
              help="Read glTF buffers and images outside the asset's folder (refused by default).")
@encoding_options
@report_options
def command(high, low, output, size, samples, front, rear, cage, space, bitangent, high_normals, backfaces,
            unwrap_mode, padding, miss_mask, coverage_out, low_out, match_names, match_suffix, udim, allow_external_uris,
            depth, compression, y_down, signed, layout, report):
    """Bake HIGH's normals into LOW's uv layout, in LOW's MikkTSpace tangent frame."""
    check_output_size(size, report.max_pixels)
    if given("bitangent"):
        applies_only("--bitangent", space == "tangent", "to --space tangent")
    from bakekit.bakes.mesh import bake_mesh

    summary = bake_mesh(
        high, low, output, size=size, samples=int(samples), front=front, rear=rear, cage_path=cage, space=space,
        bitangent=bitangent, high_normals=high_normals, backfaces=backfaces, unwrap_mode=unwrap_mode,
        padding=padding, miss_mask=miss_mask, coverage_out=coverage_out, low_out=low_out, y_down=y_down, signed=signed, channels=layout,
        depth=depth, compression=compression, progress=report.progress, match_names=match_names,
        match_suffix=match_suffix, udim=udim, allow_external_uris=allow_external_uris,
    )
    report.finish(summary)
