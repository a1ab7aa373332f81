"""Options and parameter types shared by several commands, each defined once.

Use as decorators::

    @click.command(cls=BakeCommand)
    @output_option
    @encoding_options
    @report_options
    def command(output, depth, compression, signed, layout, y_down, report, ...): ...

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

# ---------------------------------------------------------------------------------------------------
# Old spellings: accepted for one release, with a warning on stderr (silenced by -q) naming the new one
# ---------------------------------------------------------------------------------------------------
_DEPRECATIONS = "bakekit.deprecations"  # ctx.meta key: the warnings to print once the Reporter exists


class OldSpelling(click.Option):
    """A former spelling of the option whose parameter is ``new``: parsed (and a recipe key), left out of
    ``--help``. :func:`report_options` moves its value to ``new`` and warns; both given is a usage error."""

    def __init__(self, *decls, new: str, **attrs):
        self.new = new
        super().__init__(*decls, **attrs)

    def get_help_record(self, ctx):
        return None


def old_spelling(flag: str, new: str, **attrs):
    """``@old_spelling("--tolerance", new="max_mean_deg", type=...)``: ``flag`` still works, as ``new``."""
    return click.option(flag, "old_" + flag.lstrip("-").replace("-", "_"), cls=OldSpelling, new=new,
                        default=None, **attrs)


class ChoiceWithOld(click.Choice):
    """A :class:`click.Choice` that still takes the former names in ``old`` (``{"linear": "bilinear"}``),
    converted to the new name with a warning; ``--help`` lists only the current names."""

    def __init__(self, choices, old: dict[str, str]):
        super().__init__(choices)
        self.old = dict(old)

    def convert(self, value, param, ctx):
        if isinstance(value, str) and value in self.old:
            new = self.old[value]
            if ctx is not None:
                flag = _flag(param) if param is not None else "the value"
                ctx.meta.setdefault(_DEPRECATIONS, []).append(
                    f"{flag} {value} is an old spelling (it goes in the next release): use {flag} {new}")
            return new
        return super().convert(value, param, ctx)


def _flag(param: click.Parameter) -> str:
    """An option's long flag (``--max-mean-deg``), an argument's metavar."""
    if isinstance(param, click.Option):
        return next((o for o in param.opts if o.startswith("--")), param.opts[0])
    return param.human_readable_name


# ---------------------------------------------------------------------------------------------------
# Library parameters, as this command line spells them
# ---------------------------------------------------------------------------------------------------
def library_params(**names):
    """Declare the command parameter that carries each library parameter whose name differs
    (``@library_params(tolerance="max_mean_deg")``: bake_normal's ``tolerance`` is ``--max-mean-deg``).
    Apply it above ``@click.command``; a library parameter named like a command parameter needs nothing."""

    def attach(cmd: click.Command) -> click.Command:
        own = {p.name for p in cmd.params}
        unknown = sorted(set(names.values()) - own)
        if unknown:
            raise ValueError(f"library_params names no parameter of {cmd.name}: {', '.join(unknown)}")
        cmd.library_params = {**getattr(cmd, "library_params", {}), **names}
        return cmd

    return attach


def flag_for(command: click.Command | None, name: str) -> str:
    """How the command line spells the library parameter ``name``: the flag of the command parameter
    carrying it (``--max-mean-deg`` for ``tolerance`` in ``normal``), else ``--name-with-dashes``. A flag
    (``--bump``) or a placeholder (``SUITES``) is returned as it is."""
    if not name or name.startswith("-") or not name[0].islower():
        return name
    if command is not None:
        target = getattr(command, "library_params", {}).get(name, name)
        for p in command.params:
            if p.name == target and isinstance(p, click.Option):
                return _flag(p)
            if p.name == target:
                return p.human_readable_name
    return "--" + name.replace("_", "-")


def option_message(exc, command: click.Command | None = None) -> str:
    """A :class:`~bakekit.errors.BakeError`'s message with the parameters it names (an OptionError's
    ``param``, ```name``` mentions) spelled as ``command``'s flags."""
    if hasattr(exc, "render"):
        return exc.render(lambda name: flag_for(command, name))
    return spell_mentions(str(exc), command)


def spell_mentions(message: str, command: click.Command | None = None) -> str:
    """A library warning or note with each ```param``` mention spelled as ``command``'s flag."""
    from bakekit.errors import OptionError

    return OptionError(message).render(lambda name: flag_for(command, name))


def _take_old_spellings(ctx: click.Context, kwargs: dict, report: "Reporter") -> None:
    """Move each :class:`OldSpelling` given to its new parameter (refusing both), and print every
    deprecation warning of this command line."""
    params = {p.name: p for p in ctx.command.params}
    for p in ctx.command.params:
        if not isinstance(p, OldSpelling):
            continue
        value = kwargs.pop(p.name)
        if not given(p.name):
            continue
        new = params[p.new]
        if given(p.new):
            from bakekit.errors import OptionError

            raise OptionError(f"give it or its old spelling {_flag(p)}, not both", _flag(new))
        ctx.meta.setdefault(_DEPRECATIONS, []).append(
            f"{_flag(p)} is an old spelling (it goes in the next release): use {_flag(new)}")
        kwargs[p.new] = value
        ctx.set_parameter_source(p.new, ctx.get_parameter_source(p.name))
    for message in ctx.meta.pop(_DEPRECATIONS, []):
        report.warn(message)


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


RECIPE_ROLES = ("input", "output", "value")


def _declare_roles(f, **roles):
    """Record on a command function (before ``click.command`` wraps it) the roles of the options a shared
    decorator adds, for :func:`recipe_roles` to collect."""
    f.recipe_roles = {**getattr(f, "recipe_roles", {}), **roles}
    return f


def recipe_roles(**roles):
    """Declare what each path parameter of a command is to ``bakekit run``: ``"input"`` (a file or folder
    it reads), ``"output"`` (one it writes) or ``"value"`` (neither). Apply it above ``@click.command``::

        @recipe_roles(height="input")
        @click.command(cls=BakeCommand)
        ...

    The shared options declare their own (``--output`` and ``--depfile`` are outputs). Every path or
    positional parameter needs a role; ``cli/run.py`` reads only these, never the help text.
    """
    for name, role in roles.items():
        if role not in RECIPE_ROLES:
            raise ValueError(f"recipe role of {name!r} is {role!r}; valid: {', '.join(RECIPE_ROLES)}")

    def attach(cmd: click.Command) -> click.Command:
        names = {p.name for p in cmd.params}
        unknown = sorted(set(roles) - names)
        if unknown:
            raise ValueError(f"recipe_roles names no parameter of {cmd.name}: {', '.join(unknown)}")
        cmd.recipe_roles = {**getattr(cmd.callback, "recipe_roles", {}), **roles}
        return cmd

    return attach


def output_option(f):
    f = click.option(
        "-o", "--output", required=True, type=click.Path(dir_okay=False), help="The file to write (format from its extension)."
    )(f)
    return _declare_roles(f, output="output")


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
    """``--depth``, ``--compression``, ``--y-down``, ``--signed``, ``--layout``: every normal-map encoding."""
    f = old_spelling("--channels", new="layout", type=click.Choice(["rgb", "rg"]))(f)
    f = click.option("--layout", type=click.Choice(["rgb", "rg"]), default="rgb", show_default=True,
                     help="Stored channels: rgb, or rg (two channels, z rebuilt by the consumer as "
                          "sqrt(1 - x^2 - y^2)).")(f)
    f = click.option("--signed", is_flag=True,
                     help="EXR only: store raw [-1, 1] vectors instead of the 0.5 n + 0.5 encoding.")(f)
    f = click.option("--y-down", is_flag=True, help="DirectX convention (green down): negate y.")(f)
    return depth_options(f)


def report_options(f):
    """``--json``, ``--quiet``, ``--verbose``, ``--depfile``, ``--max-pixels`` as one ``report`` argument."""

    @click.option("--cache", "cache", type=click.Path(file_okay=False), default=None, metavar="DIR",
                  help="Restore the outputs from this content-addressed cache when nothing the bake reads has "
                       "changed; store them after a bake.")
    @click.option("--max-pixels", type=click.IntRange(min=1), default=DEFAULT_MAX_PIXELS, show_default=True,
                  help="Refuse images (read or baked) with more pixels than this, before allocating them.")
    @click.option("--depfile", type=click.Path(dir_okay=False), default=None,
                  help="Write a Make rule 'outputs: inputs' naming every file read.")
    @click.option("-v", "--verbose", is_flag=True, help="Say what was chosen, written and how long it took.")
    @click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
    @click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary on stdout.")
    @functools.wraps(f)
    def wrapper(*args, as_json, quiet, verbose, depfile, max_pixels, cache, **kwargs):
        ctx = click.get_current_context()
        if depfile is not None:
            from bakekit.io.paths import check_outputs

            check_outputs([depfile], [])  # its folder exists and is writable, before any work is done
        report = Reporter(ctx.command_path, as_json=as_json, quiet=quiet, verbose=verbose, depfile=depfile,
                          max_pixels=max_pixels)
        report.spell = lambda message: spell_mentions(message, ctx.command)
        _take_old_spellings(ctx, kwargs, report)
        report.cache_dir = cache
        if cache is not None and ctx.info_name == "bench":
            from bakekit.errors import OptionError

            raise OptionError("applies only to bakes, not to bench", "cache")
        if cache is not None and ctx.info_name != "run":
            from .cache import run_cached

            return run_cached(cache, report, lambda: f(*args, report=report, **kwargs))
        return f(*args, report=report, **kwargs)

    return _declare_roles(wrapper, depfile="output", cache="value")  # the cache is a store, not an output


def texture_options(f):
    """``--mips``, ``--mip-filter``, ``--texture-format``, ``--roughness-out``, ``--roughness``, ``--variance``
    as one ``mip_options`` argument (a :class:`bakekit.mipoutput.MipOptions`), for commands that write a texture."""
    from bakekit.mips import MIP_FILTERS, VARIANCE_MODELS
    from bakekit.texformats import TEXTURE_FORMATS

    @click.option("--mips", is_flag=True,
                  help="Write the full mip chain (GL sizes): PNG one file per level (name.mip1.png ...), EXR one "
                       "tiled mipmapped file, KTX2/DDS every level; normal maps averaged as vectors.")
    @click.option("--mip-filter", type=click.Choice(MIP_FILTERS), default="box", show_default=True,
                  help="--mips: each level from level 0 over its footprint, box or kaiser (NVTT's windowed sinc).")
    @click.option("--texture-format", type=click.Choice(TEXTURE_FORMATS), default=None,
                  help=".ktx2/.dds outputs: texel format [default: rgba8, rg8 for --layout rg, rgba16f for HDR]; "
                       "bc7 needs pip install 'bakekit[textures]'.")
    @click.option("--roughness-out", type=click.Path(dir_okay=False), default=None,
                  help="Also write the roughness of each level with the normals' lost spread folded in (needs --mips).")
    @click.option("--roughness", default="0.5", show_default=True, metavar="BASE|FILE",
                  help="--roughness-out: the base perceptual roughness, a number in [0, 1] or a one-channel image.")
    @click.option("--variance", type=click.Choice(VARIANCE_MODELS), default="vmf", show_default=True,
                  help="--roughness-out: the normal spread folded into GGX roughness: vmf (alpha'^2 = alpha^2 + 2/kappa, "
                       "as Filament) or toksvig.")
    @functools.wraps(f)
    def wrapper(*args, mips, mip_filter, texture_format, roughness_out, roughness, variance, **kwargs):
        from bakekit.mipoutput import MipOptions

        if given("mip_filter"):
            applies_only("--mip-filter", mips, "with --mips")
        for name in ("roughness", "variance"):
            if given(name):
                applies_only(f"--{name}", roughness_out is not None, "with --roughness-out")
        mip_options = MipOptions(mips=mips, mip_filter=mip_filter, texture_format=texture_format,
                                 roughness_out=roughness_out, roughness=roughness, variance=variance)
        return f(*args, mip_options=mip_options, **kwargs)

    return _declare_roles(wrapper, roughness_out="output")
