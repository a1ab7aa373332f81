"""``bakekit normal HEIGHT -o OUT``: a thin front on :func:`bakekit.bakes.normal.bake_normal`."""
from __future__ import annotations

import click

from .options import (BakeCommand, FiniteFloat, applies_only, encoding_options, given, old_spelling, output_option,
                      library_params, recipe_roles, report_options)

METHODS = ("central", "central4", "sobel", "scharr", "spectral", "auto")


@library_params(tolerance="max_mean_deg", channel="height_channel", channels="layout")
@recipe_roles(height="input")
@click.command(
    cls=BakeCommand,
    epilog="""Examples:
  bakekit normal height.png -o normal.png --strength 8
  bakekit normal tile.exr -o normal.exr --method spectral --height-range 0.02 --map-size 1.0""",
)
@click.argument("height", type=click.Path(dir_okay=True))
@output_option
@click.option("--method", type=click.Choice(METHODS), default="central", show_default=True,
              help="Derivative: central (2nd order), central4 (4th order), sobel, scharr, spectral (FFT), or auto "
                   "(the cheapest within --max-mean-deg on this map).")
@click.option("--max-mean-deg", type=FiniteFloat(lo=0), default=0.1, show_default=True,
              help="--method auto: the mean angular error allowed, in degrees.")
@old_spelling("--tolerance", new="max_mean_deg", type=FiniteFloat(lo=0))
@click.option("--strength", type=FiniteFloat(), default=None,
              help="Slope multiplier S in n = normalize(-S dh/dx, -S dh/dy, 1), per texel [default: 1].")
@click.option("--height-range", type=FiniteFloat(), default=None,
              help="World units spanned by h from 0 to 1 (with --map-size, instead of --strength).")
@click.option("--map-size", type=FiniteFloat(positive=True), default=None,
              help="World units spanned by the image width (with --height-range).")
@click.option("--edges", type=click.Choice(["clamp", "wrap", "mirror"]), default=None,
              help="Outside the image: clamp (default), wrap (tiles seamlessly), mirror. spectral implies wrap.")
@click.option("--height-channel", type=click.Choice(["luma", "r", "g", "b", "a"]), default="luma", show_default=True,
              help="Which channel of a multi-channel HEIGHT image holds the heights.")
@old_spelling("--channel", new="height_channel", type=click.Choice(["luma", "r", "g", "b", "a"]))
@click.option("--invert", is_flag=True, help="Heights are depths: negate the slope.")
@click.option("--dequantize", is_flag=True,
              help="Smooth 8-bit terracing away (within each height level) before differentiating.")
@click.option("--nan", type=click.Choice(["error", "fill"]), default="error", show_default=True,
              help="Non-finite heights: refuse, or fill from the nearest finite texel.")
@encoding_options
@report_options
def command(height, output, method, max_mean_deg, strength, height_range, map_size, edges, height_channel, invert,
            dequantize, nan, depth, compression, y_down, signed, layout, report):
    """Bake a tangent-space normal map (OpenGL Y+, 0.5 n + 0.5) from the height map HEIGHT."""
    from bakekit.bakes.normal import bake_normal

    if given("max_mean_deg"):
        applies_only("--max-mean-deg", method == "auto", "with --method auto")

    summary = bake_normal(
        height, output, method=method, strength=strength, height_range=height_range, map_size=map_size,
        edges=edges, channel=height_channel, y_down=y_down, invert=invert, signed=signed, channels=layout,
        depth=depth, compression=compression, dequantize=dequantize, nan=nan, tolerance=max_mean_deg,
        max_pixels=report.max_pixels,
        progress=report.progress,
    )
    report.finish(summary)
