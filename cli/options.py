"""Options and parameter types shared by several commands, each defined once.

Use as decorators::

    @click.command(cls=BakeCommand)
    @output_option
    @encoding_options
    @report_options
    def command(output, depth, compression, signed, channels, y_down, report, ...): ...

``report_options`` gathers ``--json``, ``--quiet``, ``--verbose``, ``--depfile`` and ``--max-pixels`` into
one :class:`cli.report.Reporter` passed as ``report``.
"""
from __future__ import annotations

import functools
import re

import click

from bakekit.encode import DEPTHS
from bakekit.io.images import DEFAULT_MAX_PIXELS

from .report import Reporter


class BakeCommand(click.Command):
    """A command whose ``--help`` keeps the example lines of its docstring as written."""

    def format_epilog(self, ctx, formatter):
        if self.epilog:
            formatter.write_paragraph()
            for line in self.epilog.splitlines():
                # example command lines are written as they are: never re-wrapped mid-command
                formatter.write(" " * formatter.current_indent + line.rstrip() + "\n")


class Vec3(click.ParamType):
    """``X,Y,Z`` to a tuple of three finite floats."""

    name = "X,Y,Z"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        parts = str(value).replace(" ", "").split(",")
        try:
            numbers = tuple(float(p) for p in parts)
        except ValueError:
            self.fail(f"{value!r} is not three numbers X,Y,Z", param, ctx)
        if len(numbers) != 3 or not all(abs(x) < float("inf") for x in numbers):
            self.fail(f"{value!r} is not three finite numbers X,Y,Z", param, ctx)
        return numbers


class Size(click.ParamType):
    """``N`` or ``WxH`` to ``(width, height)``, each 1 to 65536."""

    name = "N|WxH"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        m = re.fullmatch(r"\s*(\d+)\s*(?:[xX]\s*(\d+)\s*)?", str(value))
        if not m:
            self.fail(f"{value!r} is not a size N or WxH", param, ctx)
        w = int(m.group(1))
        h = int(m.group(2)) if m.group(2) else w
        if not (1 <= w <= 65536 and 1 <= h <= 65536):
            self.fail(f"{value!r}: sizes run from 1 to 65536", param, ctx)
        return w, h


class FiniteFloat(click.ParamType):
    """A float that is finite, optionally within ``[lo, hi]`` or strictly positive."""

    name = "FLOAT"

    def __init__(self, lo=None, hi=None, positive=False):
        self.lo, self.hi, self.positive = lo, hi, positive

    def convert(self, value, param, ctx):
        try:
            x = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        if x != x or abs(x) == float("inf"):
            self.fail(f"{value!r} is not finite", param, ctx)
        if self.positive and not x > 0:
            self.fail(f"{value!r} must be greater than 0", param, ctx)
        if self.lo is not None and x < self.lo or self.hi is not None and x > self.hi:
            bound = (f"between {self.lo:g} and {self.hi:g}" if self.lo is not None and self.hi is not None
                     else f"at least {self.lo:g}" if self.lo is not None else f"at most {self.hi:g}")
            self.fail(f"{value} must be {bound}", param, ctx)
        return x


VEC3 = Vec3()
SIZE = Size()


def given(name: str) -> bool:
    """Whether the parameter ``name`` was given (on the command line or by a recipe), not left at its default."""
    source = click.get_current_context().get_parameter_source(name)
    return source is not None and source.name not in ("DEFAULT", "DEFAULT_MAP")


def applies_only(option: str, condition: bool, when: str) -> None:
    """Refuse an option given where it has no effect (exit 2), rather than silently ignore it."""
    if not condition:
        from bakekit.errors import OptionError

        raise OptionError(f"applies only {when}", option)


def check_output_size(size, max_pixels: int, option: str = "--size", count: int = 1) -> None:
    """Refuse an output of ``count`` images of ``size`` (``(W, H)``, or N for N x N) over ``--max-pixels``,
    before any memory is allocated (exit 2)."""
    if size is None:
        return
    w, h = (size, size) if isinstance(size, int) else size
    if w * h * count > max_pixels:
        from bakekit.errors import OptionError

        what = f"{count} x {w}x{h}" if count > 1 else f"{w}x{h}"
        raise OptionError(f"{what} = {w * h * count} pixels is over the limit of {max_pixels} (--max-pixels)",
                          option)


def output_option(f):
    return click.option(
        "-o", "--output", required=True, type=click.Path(dir_okay=False), help="The file to write (format from its extension)."
    )(f)


def depth_options(f):
    f = click.option(
        "--compression", default=None, metavar="NAME",
        help="EXR: none|rle|zips|zip|piz|pxr24|b44|b44a|dwaa|dwab (default zip); PNG: zlib level 0-9 (default 6).",
    )(f)
    f = click.option(
        "--depth", type=click.Choice(DEPTHS), default=None,
        help="Stored depth: PNG 8|16 (default 8), EXR half|float (default half), TIFF 8|16|float.",
    )(f)
    return f


def encoding_options(f):
    """``--depth``, ``--compression``, ``--y-down``, ``--signed``, ``--channels``: every normal-map encoding."""
    f = click.option("--channels", type=click.Choice(["rgb", "rg"]), default="rgb", show_default=True,
                     help="rg: two channels, z rebuilt by the consumer as sqrt(1 - x^2 - y^2).")(f)
    f = click.option("--signed", is_flag=True,
                     help="EXR only: store raw [-1, 1] vectors instead of the 0.5 n + 0.5 encoding.")(f)
    f = click.option("--y-down", is_flag=True, help="DirectX convention (green down): negate y.")(f)
    return depth_options(f)


def report_options(f):
    """``--json``, ``--quiet``, ``--verbose``, ``--depfile``, ``--max-pixels`` as one ``report`` argument."""

    @click.option("--max-pixels", type=click.IntRange(min=1), default=DEFAULT_MAX_PIXELS, show_default=True,
                  help="Refuse images (read or baked) with more pixels than this, before allocating them.")
    @click.option("--depfile", type=click.Path(dir_okay=False), default=None,
                  help="Write a Make rule 'outputs: inputs' naming every file read.")
    @click.option("-v", "--verbose", is_flag=True, help="Say what was chosen, written and how long it took.")
    @click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
    @click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary on stdout.")
    @functools.wraps(f)
    def wrapper(*args, as_json, quiet, verbose, depfile, max_pixels, **kwargs):
        ctx = click.get_current_context()
        if depfile is not None:
            from bakekit.io.paths import check_outputs

            check_outputs([depfile], [])  # its folder exists and is writable, before any work is done
        report = Reporter(ctx.command_path, as_json=as_json, quiet=quiet, verbose=verbose, depfile=depfile,
                          max_pixels=max_pixels)
        return f(*args, report=report, **kwargs)

    return wrapper
