"""``bakekit preview SOURCE -o OUT.png``: a thin front on :func:`bakekit.bakes.preview.bake_preview`."""
from __future__ import annotations

import click

from .options import library_params, old_spelling, SIZE, VEC3, applies_only, BakeCommand, ChoiceWithOld, check_output_size, FiniteFloat, given, output_option, report_options, recipe_roles

FILTERS = ("nearest", "bilinear")  # of the project's nearest|bilinear|bicubic|area, the ones GL textures use here
LIBRARY_FILTERS = {"nearest": "nearest", "bilinear": "linear"}  # bakekit.preview's names (GL_NEAREST, GL_LINEAR)


@library_params(filter="filter_", segments="tessellation")
@recipe_roles(source="input", normal_map="input", color="input", light_texture="input", envmap="input")
@click.command(
    cls=BakeCommand,
    epilog="""Examples:
  bakekit preview teapot_lv.glb --normal-map n.png --color c.png -o p.png
  bakekit preview torus --light 2,3,4 --normal-map n.png --program cg -o p.png
  bakekit preview teapot --envmap cube/ --eye 0,2,9 -o mirror.png""",
)
@click.argument("source")
@output_option
@click.option("--eye", type=VEC3, default=None, help="Camera position [default: framing the whole mesh].")
@click.option("--target", type=VEC3, default=None, help="The point looked at [default: the mesh's centre].")
@click.option("--up", type=VEC3, default=None, help="Up direction of the camera [default: 0,1,0].")
@click.option("--fov", type=FiniteFloat(positive=True), default=40.0, show_default=True,
              help="Vertical field of view in degrees (gluPerspective).")
@click.option("--size", type=SIZE, default="512", show_default=True, help="Image size N or WxH in pixels.")
@click.option("--shading", type=click.Choice(["dot3", "envmap", "normals"]), default=None,
              help="dot3 (the seed's bump mapping), envmap (a mirror), normals [default: envmap with --envmap, else dot3].")
@click.option("--normal-map", type=click.Path(), default=None,
              help="Tangent-space normal map (0.5 n + 0.5, OpenGL Y+) [default: flat].")
@click.option("--color", type=click.Path(), default=None, help="Colour texture [default: white].")
@click.option("--light", type=VEC3, default=None,
              help="Light position in object space [default: the mesh's vertex colours, as baked by 'bakekit lightvec'].")
@click.option("--directional", is_flag=True, help="--light is the direction towards a light at infinity.")
@click.option("--light-vectors", type=click.Choice(["vertex", "pixel"]), default="vertex", show_default=True,
              help="vertex: per-vertex colours interpolated, not renormalised (the seed); pixel: exact per pixel.")
@click.option("--light-texture", type=click.Path(), default=None,
              help="Per-texel light vectors (from 'bakekit lightvec --texture') instead of the vertex colours.")
@click.option("--texenv", type=click.Choice(["modulate", "decal"]), default="modulate", show_default=True,
              help="Stage 2: GL_MODULATE (N.L times texture) or GL_DECAL (the texture alone).")
@click.option("--program", type=click.Choice(["fixed", "cg"]), default="fixed", show_default=True,
              help="fixed: the seed's texture stages (clamped DOT3); cg: its Cg program (unclamped N.L + ambient).")
@click.option("--ambient", type=VEC3, default="0,0,0", show_default=True, help="Ambient colour added (R,G,B).")
@click.option("--filter", "filter_", type=ChoiceWithOld(FILTERS, old={"linear": "bilinear"}), default="bilinear",
              show_default=True,
              help="Texture filter, as the GL consumer sets it (GL_NEAREST, GL_LINEAR; no mipmaps, GL_REPEAT).")
@click.option("--background", type=VEC3, default="0,0,0", show_default=True, help="Background colour (R,G,B).")
@click.option("--envmap", type=click.Path(), default=None,
              help="A cube map (as 'bakekit cubemap' writes it) reflected by a mirror-like surface.")
@click.option("--envmap-space", type=click.Choice(["world", "eye"]), default="world", show_default=True,
              help="Reflection vector in world space, or eye space as GL_REFLECTION_MAP with an identity texture matrix.")
@click.option("--reflect", type=click.Choice(["pixel", "vertex"]), default="pixel", show_default=True,
              help="pixel: reflect about the renormalised normal per pixel; vertex: the seed's per-vertex texgen, interpolated.")
@click.option("--uv-scale", type=FiniteFloat(positive=True), nargs=2, default=None, metavar="SU SV",
              help="Multiply the UVs by SU and SV (the textures repeat SU x SV times).")
@old_spelling("--segments", new="tessellation", type=SIZE)
@click.option("--tessellation", type=SIZE, default=None,
              help="Tessellation of a built-in surface: N or NUxNV (teapot: N per patch side, default 8).")
@click.option("--alpha", is_flag=True, help="Write RGBA: alpha 1 where a surface covers the pixel, 0 elsewhere.")
@report_options
def command(source, output, eye, target, up, fov, size, shading, normal_map, color, light, directional, light_vectors,
            light_texture, texenv, program, ambient, filter_, background, envmap, envmap_space, reflect, uv_scale,
            tessellation, alpha, report):
    """Render on the CPU what an OpenGL consumer shows: the seed's DOT3 bump mapping or a mirror.

    SOURCE is a mesh file (a GLB or PLY from 'bakekit lightvec' carries its light vectors as vertex
    colours) or a built-in surface (teapot, and the surfaces of 'bakekit bump'). Visibility by ray
    casting (Embree), GL's rules for pixel centres, interpolation and texture filtering.
    """
    check_output_size(size, report.max_pixels)
    if given("directional"):
        applies_only("--directional", light is not None, "with --light")
    for name, option in (("envmap_space", "--envmap-space"), ("reflect", "--reflect")):
        if given(name):
            applies_only(option, envmap is not None, "with --envmap")
    from bakekit.bakes.preview import bake_preview

    summary = bake_preview(
        source, output, eye=eye, target=target, up=up, fov=fov, size=size, shading=shading, normal_map=normal_map,
        color=color, light=light, directional=directional, light_vectors=light_vectors, texenv=texenv,
        program=program, ambient=ambient, filter=LIBRARY_FILTERS[filter_], background=background, envmap=envmap,
        envmap_space=envmap_space, reflect=reflect, segments=tessellation, uv_scale=uv_scale or None, light_texture=light_texture, alpha=alpha, max_pixels=report.max_pixels, progress=report.progress,
    )
    summary.choices["filter"] = filter_  # the library still calls bilinear "linear" (GL_LINEAR)
    report.finish(summary)
