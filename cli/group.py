"""The ``bakekit`` click group: lazy subcommands, one-line errors, documented exit codes.

Every command's outputs form one :class:`bakekit.io.publish.OutputSet`, opened here around the command:
they are published together when it succeeds (with its depfile), and discarded on any error or signal.
SIGTERM and SIGHUP are handled as SIGINT is (:func:`bakekit_cli.main._signals_as_interrupts`).

Every error is one line on stderr, ``bakekit CMD: error: MESSAGE``; no traceback reaches the user
(``BAKEKIT_DEBUG=1`` shows one for an internal error). The exit codes and the command table live in
:mod:`bakekit_cli.main`, which imports this module only when a command is parsed (an all-hits cached
``bakekit run`` never does: :mod:`bakekit_cli.rerun`).
"""
from __future__ import annotations

import contextlib
import importlib
import importlib.util
import os
import signal
import sys

import click

from bakekit import __version__
from bakekit.errors import BakeError, OptionError

from . import main as _main  # EXIT_GRACE_S read when needed (a test shortens it)
from .main import (COMMANDS, EXIT_FAILED, EXIT_OK, EXIT_USAGE, MAX_MESSAGE, NOT_STAGED, _end_anyway_after,
                   _signals_as_interrupts)


def _available(name: str) -> bool:
    module = COMMANDS[name][0]
    return importlib.util.find_spec(f"{__package__}.{module}") is not None


class BakekitGroup(click.Group):
    """A group whose subcommands import on demand and whose errors are single lines."""

    def list_commands(self, ctx):
        return [name for name in COMMANDS if _available(name)]

    def get_command(self, ctx, name):
        if name not in COMMANDS or not _available(name):
            return None
        module = importlib.import_module(f"{__package__}.{COMMANDS[name][0]}")
        return module.command

    def format_commands(self, ctx, formatter):
        rows = [(name, COMMANDS[name][1]) for name in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)

    def resolve_command(self, ctx, args):
        name, cmd, rest = super().resolve_command(ctx, args)
        self._invoked = name
        return name, cmd, rest

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        self._invoked = None
        prefix = "bakekit"
        import warnings

        # numpy's RuntimeWarnings (overflow, invalid value) are for developers; a user gets one-line errors
        warnings.simplefilter("ignore", RuntimeWarning)
        from bakekit.io.publish import OutputSet

        try:
            with _signals_as_interrupts(), _staged(OutputSet, args):
                rv = super().main(args=args, prog_name=prog_name or "bakekit", complete_var=complete_var,
                                  standalone_mode=False, **extra)
        except click.exceptions.Exit as exc:
            sys.exit(exc.exit_code)
        except click.exceptions.NoArgsIsHelpError as exc:  # plain `bakekit`: the help, as it is
            click.echo(exc.format_message(), err=True)
            sys.exit(EXIT_USAGE)
        except click.UsageError as exc:
            where = exc.ctx.command_path if exc.ctx is not None and exc.ctx.parent is not None else self._where(prefix)
            _fail(where, exc.format_message() + f" (see '{where} --help')", EXIT_USAGE)
        except (click.Abort, KeyboardInterrupt) as exc:  # SIGINT; SIGTERM/SIGHUP (bakekit.io.publish.Interrupted)
            cause = exc.__cause__ if isinstance(exc, click.Abort) else exc  # click wraps KeyboardInterrupt
            signum = getattr(cause, "signum", signal.SIGINT)
            what = "interrupted" if signum == signal.SIGINT else f"interrupted by {signal.Signals(signum).name}"
            tail = ("; its outputs had been written, complete" if getattr(cause, "published", False)
                    else "; no output was written")
            _end_anyway_after(_main.EXIT_GRACE_S, 128 + signum)
            _fail(self._where(prefix), what + tail, 128 + signum)
        except click.ClickException as exc:
            _fail(self._where(prefix), exc.format_message(), exc.exit_code)
        except BakeError as exc:  # the library names parameters (OptionError.param, `name`): say the flags
            from .options import option_message

            command = self.get_command(None, self._invoked) if getattr(self, "_invoked", None) else None
            _fail(self._where(prefix), option_message(exc, command), EXIT_USAGE if isinstance(exc, OptionError)
                  else EXIT_FAILED)
        except MemoryError:
            _fail(self._where(prefix), "out of memory", EXIT_FAILED)
        except OSError as exc:
            where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
            _fail(self._where(prefix), f"{where}{exc.strerror or exc}", EXIT_FAILED)
        except Exception as exc:  # noqa: BLE001 - the last line of defence: one line, never a traceback
            if os.environ.get("BAKEKIT_DEBUG"):
                raise
            _fail(self._where(prefix), f"internal error: {type(exc).__name__}: {exc} (BAKEKIT_DEBUG=1 shows more)",
                  EXIT_FAILED)
        sys.exit(rv if isinstance(rv, int) else EXIT_OK)

    def _where(self, prefix: str) -> str:
        return f"{prefix} {self._invoked}" if getattr(self, "_invoked", None) else prefix


def _staged(output_set, args):
    """The command's :class:`OutputSet` (every command but those in :data:`NOT_STAGED`)."""
    words = list(sys.argv[1:] if args is None else args)
    name = next((w for w in words if not w.startswith("-")), None)
    return contextlib.nullcontext() if name in NOT_STAGED else output_set()


def _fail(where: str, message: str, code: int) -> None:
    message = " ".join(str(message).split())  # one line, whatever the message held
    if len(message) > MAX_MESSAGE:  # an input's own text quoted whole (a 200 kB line): its two ends
        keep = MAX_MESSAGE // 2
        message = f"{message[:keep]} [... {len(message) - 2 * keep} characters ...] {message[-keep:]}"
    click.echo(f"{where}: error: {message}", err=True)
    sys.exit(code)


@click.group(cls=BakekitGroup, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, "--version", prog_name="bakekit", message="%(prog)s %(version)s")
def cli():
    """bakekit: bake normal maps, DOT3 light vectors and cube maps for OpenGL.

    Exit codes: 0 success, 1 the bake failed, 2 usage error, 130/143/129 interrupted (SIGINT/TERM/HUP).

    \b
    Examples:
      bakekit normal height.png -o normal.png --strength 4
      bakekit normal --help
    """
