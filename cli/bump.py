"""``bakekit bump --surface S --bump EXPR -o OUT``: a thin front on :func:`bakekit.bakes.bump.bake_bump`."""
from __future__ import annotations

import click

from .options import library_params, SIZE, applies_only, BakeCommand, encoding_options, FiniteFloat, given, old_spelling, output_option, report_options, recipe_roles

SURFACE_NAMES = ("plane", "sphere", "cylinder", "torus")


@library_params(tolerance="max_deg", channel="bump_channel", channels="layout", height="plane_height")
@recipe_roles(bump_map="input", mesh="output", height_out="output")
@click.command(
    cls=BakeCommand,
    epilog="""Examples:
  bakekit bump --surface torus --bump "0.01*sin(32*pi*u)*sin(8*pi*v)" --size 2048 -o torus_n.png --mesh torus.glb
  bakekit bump --surface sphere --radius 2 --bump-map craters.exr --bump-scale 0.05 --model auto -o moon_n.png""",
)
@output_option
@click.option("--surface", type=click.Choice(SURFACE_NAMES), default="plane", show_default=True,
              help="The parametric surface; its (u, v) texture space is [0, 1]^2 (README table).")
@click.option("--bump", "bump", metavar="EXPR", default=None,
              help="Bump d(u, v) as an expression: numbers, u, v, pi, tau, e, + - * / ^ **, and functions "
                   "such as sin, cos, exp, log, sqrt, abs, min, max, pow, clamp, mix, step, smoothstep, fract.")
@click.option("--bump-map", type=click.Path(), default=None, metavar="IMAGE",
              help="Bump as a height image over (u, v) instead of --bump: d = --bump-scale * h.")
@click.option("--bump-scale", type=FiniteFloat(), default=1.0, show_default=True,
              help="World units of displacement per unit of --bump-map height.")
@click.option("--bump-channel", type=click.Choice(["luma", "r", "g", "b", "a"]), default="luma",
              show_default=True, help="Which channel of --bump-map holds the heights.")
@click.option("--size", type=SIZE, default="512", show_default=True, help="Map size N or WxH.")
@click.option("--model", type=click.Choice(["exact", "blinn", "auto"]), default="exact", show_default=True,
              help="exact: every term of p'_u x p'_v; blinn: drops d n_u and d n_v; auto: blinn if its error "
                   "stays within --max-deg over the whole map, else exact.")
@click.option("--max-deg", type=FiniteFloat(lo=0.0), default=0.1, show_default=True,
              help="--model auto: the largest blinn-versus-exact angular error accepted, in degrees.")
@old_spelling("--tolerance", new="max_deg", type=FiniteFloat(lo=0.0))
@click.option("--space", type=click.Choice(["tangent", "object"]), default="tangent", show_default=True,
              help="tangent: T = p_u/|p_u|, B = n x T, N = n (OpenGL Y+); object: world xyz.")
@click.option("--on-fold", type=click.Choice(["clamp", "mirror", "keep", "error"]), default="clamp",
              show_default=True, help="Where the bump folds the surface (n'.n <= 0): clamp to the horizon, "
                                       "mirror into the upper hemisphere, keep as is, or fail.")
@click.option("--width", type=FiniteFloat(positive=True), default=None, help="plane: extent along u [1].")
@click.option("--height", "plane_height", type=FiniteFloat(positive=True), default=None,
              help="plane: extent along v [1].")
@click.option("--radius", type=FiniteFloat(positive=True), default=None, help="sphere, cylinder: radius [1].")
@click.option("--length", type=FiniteFloat(positive=True), default=None, help="cylinder: length along y [2].")
@click.option("--major-radius", type=FiniteFloat(positive=True), default=None,
              help="torus: distance from the axis to the tube's centre [1].")
@click.option("--minor-radius", type=FiniteFloat(positive=True), default=None,
              help="torus: radius of the tube, less than --major-radius [0.25].")
@click.option("--mesh", type=click.Path(dir_okay=False), default=None, metavar="OUT.glb|.obj",
              help="Also write the surface tessellated, with normals, UVs and tangents matching the baked frame "
                   "(.glb/.gltf/.ply carry tangents, .obj does not).")
@click.option("--tessellation", type=SIZE, default="64x32", show_default=True,
              help="Quads along u x v for --mesh.")
@click.option("--height-out", type=click.Path(dir_okay=False), default=None,
              help="Also write d sampled on the same grid (EXR/TIFF: d itself; PNG: 16-bit, rescaled to [0, 1]).")
@encoding_options
@report_options
def command(output, surface, bump, bump_map, bump_scale, bump_channel, size, model, max_deg, space, on_fold,
            width, plane_height, radius, length, major_radius, minor_radius, mesh, tessellation, height_out,
            depth, compression, y_down, signed, layout, report):
    """Bake the exact normals of a bump d(u, v) on a parametric surface into a normal map.

    The surface p(u, v) is displaced along its normal, p' = p + d n, and the map stores the normal of the
    displaced surface, p'_u x p'_v with p'_u = p_u + d_u n + d n_u (and likewise for v), computed
    exactly from the expression's symbolic derivatives.
    """
    from bakekit.bakes.bump import bake_bump

    if given("tessellation"):
        applies_only("--tessellation", mesh is not None, "with --mesh")
    params = {"width": width, "height": plane_height, "radius": radius, "length": length,
              "major_radius": major_radius, "minor_radius": minor_radius}
    summary = bake_bump(
        output, surface=surface, bump=bump, bump_map=bump_map, bump_scale=bump_scale, bump_channel=bump_channel,
        surface_params=params, size=size, model=model, tolerance=max_deg, space=space, on_fold=on_fold,
        y_down=y_down, signed=signed, channels=layout, depth=depth, compression=compression, mesh=mesh,
        tessellation=tessellation, height_out=height_out, max_pixels=report.max_pixels, progress=report.progress,
    )
    report.finish(summary)
