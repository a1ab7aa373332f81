"""``bakekit lightvec SOURCE --light X,Y,Z -o OUT``: a thin front on :func:`bakekit.bakes.lightvec.bake_lightvec`."""
from __future__ import annotations

import click

from .options import library_params, old_spelling, SIZE, VEC3, applies_only, BakeCommand, check_output_size, depth_options, FiniteFloat, given, output_option, report_options, recipe_roles


@library_params(segments="tessellation")
@recipe_roles(source="input", texture="output")
@click.command(
    cls=BakeCommand,
    epilog="""Examples:
  bakekit lightvec teapot --light 4,6,5 -o teapot_lv.glb
  bakekit lightvec quad.glb --light 0,0,1 -o q.ply --texture q.png --size 256""",
)
@click.argument("source")
@click.option("--light", type=VEC3, required=True,
              help="The light's position in the mesh's object space (with --directional: the direction towards it).")
@click.option("--directional", is_flag=True, help="A light at infinity: --light is the direction towards it.")
@output_option
@click.option("--texture", type=click.Path(dir_okay=False), default=None,
              help="Also bake the light vectors per texel, in UV space, to this image (PNG, EXR, TIFF).")
@click.option("--size", type=SIZE, default="256", show_default=True, help="Size N or WxH of the --texture image.")
@click.option("--uv-scale", type=FiniteFloat(positive=True), nargs=2, default=None, metavar="SU SV",
              help="Multiply the UVs by SU and SV (the textures repeat SU x SV times).")
@old_spelling("--segments", new="tessellation", type=SIZE)
@click.option("--tessellation", type=SIZE, default=None,
              help="Tessellation of a built-in surface: N or NUxNV (teapot: N per patch side, default 8).")
@depth_options
@report_options
def command(source, light, directional, output, texture, size, uv_scale, tessellation, depth, compression, report):
    """Bake tangent-space light vectors 0.5 L + 0.5 per vertex into the vertex colours of a GLB or PLY.

    SOURCE is a mesh file (GLB, glTF, PLY, OBJ, ...) or a built-in surface (teapot, and the surfaces of
    'bakekit bump'). The output carries the tangents the vectors were computed in (the file's own, else
    MikkTSpace). Per-vertex vectors interpolated across a large triangle near a point light shorten and
    turn; --texture bakes exact per-texel vectors for a per-pixel consumer.
    """
    check_output_size(size if texture else None, report.max_pixels)
    from bakekit.bakes.sources import builtin_names

    if given("size"):
        applies_only("--size", texture is not None, "with --texture")
    if given("tessellation"):
        applies_only("--tessellation", str(source) in builtin_names(), "to a built-in surface")
    from bakekit.bakes.lightvec import bake_lightvec

    summary = bake_lightvec(source, output, light=light, directional=directional, texture=texture, size=size,
                            depth=depth, compression=compression, segments=tessellation, uv_scale=uv_scale or None, progress=report.progress)
    report.finish(summary)
