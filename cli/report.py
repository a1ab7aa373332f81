"""How a command reports: quiet by default, warnings on stderr, ``--json`` on stdout, a depfile, a progress bar.

The progress bar appears only when stderr is a terminal, the output is not ``--quiet`` or ``--json``,
and the bake has run for more than half a second; logs never see it.
"""
from __future__ import annotations

import json
import sys
import time

import click

from bakekit.io.paths import check_depfile, write_depfile
from bakekit.io.publish import publish_current
from bakekit.summary import BakeSummary


class Reporter:
    def __init__(self, command_path: str, as_json=False, quiet=False, verbose=False, depfile=None,
                 max_pixels=None):
        self.command_path = command_path
        self.as_json = as_json
        self.quiet = quiet
        self.verbose = verbose and not quiet
        self.depfile = depfile
        self.max_pixels = max_pixels
        self._bar_start = None
        self._bar_drawn = False
        self.spell = lambda message: message  # library mentions of parameters, as flags (cli.options)

    # -- messages ----------------------------------------------------------------------------------
    def warn(self, message: str) -> None:
        if not self.quiet:
            click.echo(f"{self.command_path}: warning: {self.spell(message)}", err=True)

    def note(self, message: str) -> None:
        if not self.quiet:
            click.echo(f"{self.command_path}: note: {self.spell(message)}", err=True)

    def info(self, message: str) -> None:
        if self.verbose:
            click.echo(f"{self.command_path}: {message}", err=True)

    # -- progress ----------------------------------------------------------------------------------
    def progress(self, fraction: float, detail: str | None = None) -> None:
        """A ``progress`` callback for library functions; ``detail`` (``9/20 entries, 3 cached``) follows
        the percentage."""
        if self.quiet or self.as_json or not _stderr_is_tty():
            return
        now = time.monotonic()
        if self._bar_start is None:
            self._bar_start = now
        if now - self._bar_start < 0.5 and fraction < 1.0:
            return
        width = 30
        filled = int(round(width * fraction))
        tail = f" {detail}" if detail else ""
        sys.stderr.write(f"\r{self.command_path} [{'#' * filled}{'.' * (width - filled)}] {100 * fraction:5.1f}%{tail}\x1b[K")
        if fraction >= 1.0:
            sys.stderr.write("\r\x1b[K")
        sys.stderr.flush()
        self._bar_drawn = fraction < 1.0

    def end_progress(self) -> None:
        if self._bar_drawn:
            sys.stderr.write("\n")
            self._bar_drawn = False

    # -- the end of a command ----------------------------------------------------------------------
    def finish(self, summary: BakeSummary) -> None:
        """Show warnings, write the depfile, print the JSON summary or (``--verbose``) what was written."""
        self.end_progress()
        summary.warnings[:] = [self.spell(w) for w in summary.warnings]
        if hasattr(summary, "notes"):
            summary.notes[:] = [self.spell(n) for n in summary.notes]
        if self.depfile:
            # the depfile must not land on a file the bake read or wrote (it would replace it)
            check_depfile(self.depfile, [o["path"] for o in summary.outputs], summary.inputs)
        for w in summary.warnings:
            self.warn(w)
        for n in getattr(summary, "notes", ()):
            self.note(n)
        if self.depfile:
            write_depfile(self.depfile, [o["path"] for o in summary.outputs], summary.inputs)
        publish_current()  # every output of the command, the depfile with them, in one step (cli/main.py)
        if self.as_json:
            click.echo(json.dumps(summary.to_dict(), indent=2, sort_keys=False))
        elif self.verbose:
            for key, value in summary.choices.items():
                self.info(f"{key}: {value}")
            for key, value in summary.stats.items():
                self.info(f"{key}: {value}")
            for out in summary.outputs:
                dims = f" {out['width']}x{out['height']}" if "width" in out else ""
                depth = f" {out['depth']}" if "depth" in out else ""
                self.info(f"wrote {out['path']}{dims}{depth} ({out.get('bytes', '?')} bytes)")
            if summary.timings:
                self.info("time: " + ", ".join(f"{k} {v:.3f} s" for k, v in summary.timings.items()))


def _stderr_is_tty() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False
