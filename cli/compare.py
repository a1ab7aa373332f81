"""``bakekit compare A B``: the figures a CI regression check needs, and a verdict against thresholds."""
from __future__ import annotations

import click

from .options import library_params, BakeCommand, FiniteFloat, old_spelling, recipe_roles, report_options

EPILOG = """Examples:
  bakekit compare ref/normal.png out/normal.png --max-mean-deg 0.2
  bakekit compare ref/sky out/sky --min-psnr 40 --heatmap diff.png --json
"""

_NONNEG = FiniteFloat(lo=0.0)


@library_params(channels="layout")
@recipe_roles(a="input", b="input", mask="input", coverage="input", heatmap="output")
@click.command(cls=BakeCommand, epilog=EPILOG, short_help="Compare two normal maps, images or cube maps.")
@click.argument("a", metavar="A", type=click.Path())
@click.argument("b", metavar="B", type=click.Path())
@click.option("--kind", type=click.Choice(["auto", "normal", "image", "cube"]), default="auto", show_default=True,
              help="auto: two folders are cube maps; two files (or two +X faces) are normal maps when both decode to "
                   "unit vectors (>= 90% of texels within 0.1 of length 1) or an angular threshold is given, else "
                   "images. With two folders, normal or image names the faces' kind.")
@click.option("--signed", is_flag=True, help="Both files are float EXR holding raw [-1, 1] vectors, not 0.5 n + 0.5.")
@click.option("--signed-a", is_flag=True, help="Only A holds raw vectors.")
@click.option("--signed-b", is_flag=True, help="Only B holds raw vectors.")
@click.option("--y-down", is_flag=True, help="Both maps are DirectX (green down); the angles do not change.")
@click.option("--y-down-a", is_flag=True, help="Only A is DirectX: compare it with an OpenGL B.")
@click.option("--y-down-b", is_flag=True, help="Only B is DirectX: compare it with an OpenGL A.")
@click.option("--layout", type=click.Choice(["auto", "rgb", "rg"]), default="auto", show_default=True,
              help="Normal maps' stored channels: rg rebuilds z = sqrt(1 - x^2 - y^2); auto uses rg for "
                   "two-channel files.")
@old_spelling("--channels", new="layout", type=click.Choice(["auto", "rgb", "rg"]))
@click.option("--mask", type=click.Path(), default=None,
              help="Count only texels whose mask (first channel) is >= 0.5.")
@click.option("--coverage", type=click.Path(), default=None,
              help="A coverage mask: count only fully covered texels (first channel = 1), not padding.")
@click.option("--heatmap", type=click.Path(dir_okay=False), default=None,
              help="Write where they differ (8-bit PNG, 0 black to the scale pale yellow, grey = not counted).")
@click.option("--heatmap-scale", type=FiniteFloat(positive=True), default=None,
              help="Error mapped to the top of the ramp (default: the tightest threshold given, else the max).")
@click.option("--max-mean-deg", type=_NONNEG, default=None, help="Fail (exit 1) if the mean angular error exceeds this.")
@click.option("--max-p95-deg", type=_NONNEG, default=None, help="Fail if the 95th-percentile angular error exceeds this.")
@click.option("--max-deg", type=_NONNEG, default=None, help="Fail if any texel's angular error exceeds this.")
@click.option("--max-rmse", type=_NONNEG, default=None, help="Images: fail if the RMSE exceeds this.")
@click.option("--max-abs", type=_NONNEG, default=None, help="Images: fail if any sample differs by more than this.")
@click.option("--max-rel", type=_NONNEG, default=None, help="Images: fail if sqrt(sum (a-b)^2 / sum a^2) exceeds this.")
@click.option("--min-psnr", type=FiniteFloat(), default=None, help="Images: fail if the PSNR (dB) is below this.")
@report_options
def command(a, b, kind, signed, signed_a, signed_b, y_down, y_down_a, y_down_b, layout, mask, coverage, heatmap,
            heatmap_scale, report, **limits):
    """Compare A (the reference) with B: normal maps, images or cube-map folders.

    Normal maps give the mean, 95th-percentile and largest angle between the decoded vectors; images the
    largest absolute difference, RMSE, PSNR and relative error; cube maps (folders of posx..negz faces or
    a cubemap.json) the same per face and overall. A threshold exceeded prints a one-line verdict on
    stderr and exits 1; sizes, channels or encodings that cannot be compared are a one-line error (1).
    """
    from bakekit.bakes.compare import compare_paths
    from bakekit.errors import OptionError

    if report.depfile and not heatmap:
        raise OptionError("compare writes no file without --heatmap, and a Make rule needs one", "--depfile")
    summary = compare_paths(
        a, b, kind=kind, signed=_sides(signed, signed_a, signed_b), y_down=_sides(y_down, y_down_a, y_down_b), channels=layout, mask=mask, coverage=coverage,
        heatmap=heatmap, heatmap_scale=heatmap_scale, thresholds=limits, max_pixels=report.max_pixels,
        progress=report.progress,
    )
    report.finish(summary)
    if not report.quiet and not report.as_json:
        click.echo(describe(a, b, summary))
        if report.verbose and "faces" in summary.stats:
            for face, stats in summary.stats["faces"].items():
                click.echo(f"  {face}: {_figures(summary.choices.get('face_kind'), stats)}")
    if summary.stats.get("verdict") == "fail":
        click.echo(f"{report.command_path}: FAIL: {'; '.join(summary.stats['failures'])} ({a} vs {b})", err=True)
        click.get_current_context().exit(1)


def _sides(both: bool, only_a: bool, only_b: bool) -> str | None:
    if both or (only_a and only_b):
        return "both"
    return "a" if only_a else "b" if only_b else None


def _figures(kind: str, s: dict) -> str:
    if kind == "normal":
        text = f"mean {s['mean_deg']:.4g}°, p95 {s['p95_deg']:.4g}°, max {s['max_deg']:.4g}°"
        if s.get("degenerate_texels"):
            text += f", {s['degenerate_texels']} texels with no vector on one side (180°)"
        return text
    psnr = "inf (identical)" if s["psnr_db"] is None else f"{s['psnr_db']:.2f} dB"
    rel = "inf" if s["rel_error"] is None else f"{s['rel_error']:.4g}"
    text = f"max abs {s['max_abs']:.4g}, RMSE {s['rmse']:.4g}, PSNR {psnr}, relative {rel}"
    if s.get("nonfinite_samples"):
        text += f", {s['nonfinite_samples']} non-finite samples"
    return text


def describe(a, b, summary) -> str:
    """The one line printed on stdout: what was compared and the figures (and PASS/FAIL)."""
    c = summary.choices
    kind = c.get("face_kind", c["kind"]) if c["kind"] == "cube" else c["kind"]
    what = {"normal": "normal maps", "image": "images"}[kind]
    if c["kind"] == "cube":
        what = f"cube maps ({what}, 6 faces of {c['size']})"
    else:
        what = f"{what} {c['size']}"
    s = summary.stats
    line = f"{a} vs {b}: {what}, {s['texels']} texels: {_figures(kind, s)}"
    if "heatmap_scale" in s:
        line += f"; heat map 0 to {s['heatmap_scale']['max']:g}"
    if "verdict" in s:
        line += f"; {s['verdict'].upper()}"
    return line
