"""``bakekit ibl``: prefiltered image-based lighting (GGX chain, irradiance, SH, DFG LUT) for PBR OpenGL consumers."""
from __future__ import annotations

import click

from .options import BakeCommand, FiniteFloat, check_output_size, recipe_roles, report_options

SOURCE_KINDS = ("latlong", "hcross", "vcross", "hstrip", "vstrip", "faces", "exr-cube")
PANORAMA_CONVENTIONS = ("openexr", "mirrored", "x-centre", "z-up")
FACE = click.IntRange(1, 65536)

EPILOG = """Level k of the specular chain has perceptual roughness r_k (gltf: k/(levels-1); filament: lod = r(2 - r),
as cmgen), GGX with alpha = r^2, prefiltered with N = V = R by deterministic quadrature over the source's texels
(no random samples: no fireflies, nothing clamped). Faces follow Table 8.19, row 0 = t = 0; see DIR/ibl.json.

Examples:
  bakekit ibl sky.exr -o sky_ibl
  bakekit ibl sky.exr -o sky_ibl --roughness-map filament --lut-kind multiscatter --size 512"""


@recipe_roles(source="input", output="output")
@click.command(cls=BakeCommand, epilog=EPILOG,
               short_help="Prefilter an environment for PBR: GGX chain, irradiance, SH and DFG LUT.")
@click.argument("source", type=click.Path(exists=False))
@click.option("-o", "--output", required=True, type=click.Path(), help="The folder to write (replaced as a whole).")
@click.option("--from", "source_kind", type=click.Choice(SOURCE_KINDS), default=None,
              help="The source layout; guessed from the envmap attribute or aspect ratio when absent.")
@click.option("--size", type=FACE, default=256, show_default=True, help="Face size of level 0 (the environment).")
@click.option("--min-size", type=FACE, default=8, show_default=True, help="Face size of the last (roughest) level.")
@click.option("--irradiance-size", type=FACE, default=32, show_default=True, help="Face size of the irradiance cube.")
@click.option("--lut-size", type=FACE, default=128, show_default=True, help="Side of the DFG LUT.")
@click.option("--roughness-map", type=click.Choice(("gltf", "filament")), default="gltf", show_default=True,
              help="Level to roughness: gltf r = k/(levels-1); filament lod = r(2 - r) (cmgen's).")
@click.option("--method", type=click.Choice(("auto", "reference")), default="auto", show_default=True,
              help="auto: multi-resolution quadrature; reference: the brute-force sum over every source texel "
                   "(slow, for validation).")
@click.option("--lut-kind", type=click.Choice(("single", "multiscatter")), default="single", show_default=True,
              help="single: R = A, G = B (F0 A + B); multiscatter: Filament's R = B, G = A + B.")
@click.option("--format", "face_format", type=click.Choice(("exr", "hdr")), default="exr", show_default=True,
              help="Face files.")
@click.option("--depth", type=click.Choice(("half", "float")), default=None,
              help="EXR faces and LUT: half (default) or float (keeps values above 65504).")
@click.option("--compression", default=None, metavar="NAME",
              help="EXR: none|rle|zips|zip|piz|pxr24|b44|b44a|dwaa|dwab (default zip).")
@click.option("--lut-format", type=click.Choice(("exr", "png")), default="exr", show_default=True,
              help="The LUT file: EXR (half/float) or 16-bit PNG (R, G; B = 0). Never 8-bit.")
@click.option("--exr-cube", is_flag=True, help="Write each level and the irradiance as one OpenEXR cube "
                                                 "(envmap=cube), as cubemap --to exr-cube, instead of six faces.")
@click.option("--edge-fixup", type=click.Choice(("none", "warp")), default="none", show_default=True,
              help="none: for GL_TEXTURE_CUBE_MAP_SEAMLESS; warp: edge texels on the face edges, equal on "
                   "adjacent faces, for consumers without seamless filtering.")
@click.option("--pano-convention", type=click.Choice(PANORAMA_CONVENTIONS), default="openexr", show_default=True,
              help="Panorama axes, as bakekit cubemap.")
@click.option("--yaw", "yaw_deg", type=FiniteFloat(), default=0.0, show_default=True,
              help="Turn the environment about +Y by this many degrees (+Z towards +X).")
@click.option("--linear", is_flag=True, help="8/16-bit sources hold linear data: no sRGB decoding.")
@report_options
def command(source, output, source_kind, size, min_size, irradiance_size, lut_size, roughness_map, method, lut_kind,
            face_format, depth, compression, lut_format, exr_cube, edge_fixup, pano_convention, yaw_deg, linear,
            report):
    """Prefilter SOURCE (a panorama, cross, strip, OpenEXR cube or folder of faces) into DIR (-o): a GGX specular
    mip chain, an irradiance cube, 3-band SH and the split-sum DFG LUT, with ibl.json describing them."""
    check_output_size((size, size), report.max_pixels, count=6)
    from bakekit.bakes.ibl import bake_ibl

    summary = bake_ibl(
        source, output, source_kind=source_kind, size=size, min_size=min_size, irradiance_size=irradiance_size,
        lut_size=lut_size, roughness_map=roughness_map, method=method, lut_kind=lut_kind, face_format=face_format,
        depth=depth, compression=compression, lut_format=lut_format, exr_cube=exr_cube, edge_fixup=edge_fixup,
        pano_convention=pano_convention, yaw_deg=yaw_deg, linear=linear, max_pixels=report.max_pixels,
        progress=report.progress,
    )
    report.finish(summary)
