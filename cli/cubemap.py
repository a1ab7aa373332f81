"""``bakekit cubemap``: six-face cube maps for GL_TEXTURE_CUBE_MAP from panoramas, layouts, faces or a scene."""
from __future__ import annotations

import math

import click

from .options import library_params, SIZE, VEC3, applies_only, BakeCommand, check_output_size, depth_options, FiniteFloat, given, report_options, recipe_roles

SOURCE_KINDS = ("latlong", "hcross", "vcross", "hstrip", "vstrip", "faces", "exr-cube")
TARGET_KINDS = ("faces", "hcross", "vcross", "hstrip", "vstrip", "latlong", "sphere", "exr-cube")
FILTERS = ("nearest", "bilinear", "bicubic", "area")
PANORAMA_CONVENTIONS = ("openexr", "mirrored", "x-centre", "z-up")

EPILOG = """Faces follow OpenGL's Table 8.19: texel centres at (i + 0.5)/N, row 0 of each file is t = 0 (upload
it first, no flip). Panoramas are OpenEXR's lat-long unless --pano-convention says otherwise.

Examples:
  bakekit cubemap sky.exr -o sky_faces --size 512 --filter area
  bakekit cubemap --scene room.scene --at 0,1.5,0 -o room_faces --samples 4"""


@library_params(filter="filter_")
@recipe_roles(source="input", output="output", scene="input")
@click.command(cls=BakeCommand, epilog=EPILOG,
               short_help="Build six-face cube maps from panoramas, crosses, strips, faces or a scene.")
@click.argument("source", required=False, type=click.Path(exists=False))
@click.option("-o", "--output", required=True, type=click.Path(),
              help="The folder of faces (--to faces) or the image file to write.")
@click.option("--from", "source_kind", type=click.Choice(SOURCE_KINDS), default=None,
              help="The source layout; guessed from the envmap attribute or aspect ratio when absent (and said so).")
@click.option("--to", "to", type=click.Choice(TARGET_KINDS), default="faces", show_default=True,
              help="What to write: six faces + cubemap.json, a cross or strip, a panorama, a sphere map or an "
                   "OpenEXR cube.")
@click.option("--size", type=SIZE, default=None,
              help="Face size N (latlong: width, or WxH; sphere: side). Default: what the source supports "
                   "(a quarter of a panorama's width).")
@click.option("--filter", "filter_", type=click.Choice(FILTERS), default="bilinear", show_default=True,
              help="Resampling: area integrates each texel's solid angle (use it to downsample).")
@click.option("--format", "face_format", type=click.Choice(("exr", "png", "hdr")), default=None,
              help="Face files: EXR for HDR sources, PNG for 8/16-bit ones unless this says otherwise.")
@depth_options
@click.option("--names", type=click.Choice(("posx", "px", "right")), default="posx", show_default=True,
              help="Face file names: posx negx posy negy posz negz | px nx py ny pz nz | "
                   "right left top bottom front back.")
@click.option("--pano-convention", type=click.Choice(PANORAMA_CONVENTIONS), default="openexr", show_default=True,
              help="Panorama axes: openexr (+Z centre, +X left of it), mirrored (cmft, py360convert), "
                   "x-centre (three.js), z-up (Blender; the same map as x-centre).")
@click.option("--yaw", "yaw_deg", type=FiniteFloat(), default=0.0, show_default=True,
              help="Turn the environment about +Y by this many degrees (+Z towards +X).")
@click.option("--linear", is_flag=True,
              help="8/16-bit files hold linear data: no sRGB decoding on read or encoding on write.")
@click.option("--scene", type=click.Path(), default=None,
              help="Capture this scene file (see bakekit/scene.py) instead of reading SOURCE.")
@click.option("--at", type=VEC3, default="0,0,0", show_default=True, help="Where --scene is captured from.")
@click.option("--samples", type=click.IntRange(1, 256), default=1, show_default=True,
              help="--scene: N rays per texel, a square number (a sqrt(N) x sqrt(N) grid), for antialiasing.")
@report_options
def command(source, output, source_kind, to, size, filter_, face_format, depth, compression, names, pano_convention,
            yaw_deg, linear, scene, at, samples, report):
    """Build a cube map for GL_TEXTURE_CUBE_MAP from SOURCE (a panorama, cross, strip, OpenEXR cube or a folder
    of six faces) or from a --scene captured at a point."""
    check_output_size(size, report.max_pixels, count=1 if to in ("latlong", "sphere") else 6)
    for name, option in (("samples", "--samples"), ("at", "--at")):
        if given(name):
            applies_only(option, scene is not None, "with --scene")
    if given("names"):
        applies_only("--names", to == "faces", "to --to faces (face files)")
    grid = _grid_side(samples)
    if grid > 1 and samples <= 16:
        report.note(f"--samples {samples} is {grid} x {grid} rays per texel; it used to count the grid's side "
                    f"(the former meaning, {samples} x {samples}, is --samples {samples * samples})")
    from bakekit.bakes.cubemap import bake_cubemap

    if size is not None and size[0] == size[1]:
        size_arg = size[0]
    else:
        size_arg = size
    summary = bake_cubemap(
        source, output, source_kind=source_kind, to=to, size=size_arg, filter=filter_, face_format=face_format,
        depth=depth, compression=compression, names=names, pano_convention=pano_convention, yaw_deg=yaw_deg,
        linear=linear, scene=scene, at=at, samples=grid, max_pixels=report.max_pixels,
        progress=report.progress,
    )
    report.finish(summary)


def _grid_side(samples: int) -> int:
    """The side k of the k x k grid of ``samples`` rays per texel; a count that is not a square is refused."""
    side = math.isqrt(samples)
    if side * side != samples:
        from bakekit.errors import OptionError

        below, above = side * side, (side + 1) ** 2
        old = f"; it used to count the grid's side: the former --samples {samples} is --samples {samples ** 2}"
        raise OptionError(f"{samples} rays per texel is not a square number (a k x k grid): take {below} or "
                          f"{above}{old if samples <= 16 else ''}", "--samples")
    return side
