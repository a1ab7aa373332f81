"""The errors bakekit raises.

Every failure the library anticipates is a :class:`BakeError`; the command line maps it to a one-line
message. :class:`OptionError` is a bad option value or an unknown name (exit 2, "usage"); every other
:class:`BakeError` is a bake that failed (exit 1). This module never imports click.
"""
from __future__ import annotations

import re


class BakeError(Exception):
    """A bake that could not be done: an unreadable input, a failed write, a degenerate mesh. Exit 1.

    A message (and a :class:`~bakekit.summary.BakeSummary` warning or note) that mentions a parameter
    writes its name between backquotes, ```signed```, for a front end to spell its own way (see
    :class:`OptionError`)."""

    exit_code = 1


class OptionError(BakeError, ValueError):
    """A bad option value, an unknown method name, an impossible combination. Exit 2 (usage).

    ``param`` names the library parameter at fault (``"front"``), and a parameter the message mentions is
    written between backquotes (``"`front` and `rear` are both 0"``). ``str()`` gives the message with
    the parameters' own names (``"front: front and rear are both 0"``); a front end spells them its way
    with :meth:`render` (the command line: ``"--front: --front and --rear are both 0"``). A ``param`` that
    is already a flag (``"--bump"``) or a placeholder (``"SUITES"``) is shown as it is.
    """

    exit_code = 2

    def __init__(self, message: str, param: str | None = None):
        self.param = param
        self.template = message
        super().__init__(self.render())

    @property
    def option(self) -> str | None:
        """The former name of ``param``."""
        return self.param

    def render(self, spell=None) -> str:
        """The message with every parameter written ``spell(name)`` (default: the name itself)."""
        if spell is None:
            spell = _own_name
        text = _MENTION.sub(lambda m: spell(m.group(1)), self.template)
        return f"{spell(self.param)}: {text}" if self.param else text


_MENTION = re.compile(r"`([A-Za-z_][A-Za-z0-9_]*)`")


def _own_name(name: str) -> str:
    return name


class InputError(BakeError):
    """An input file or value whose content cannot be baked (NaN heights, an empty mesh). Exit 1."""


class ImageIOError(BakeError):
    """OpenImageIO or OpenEXR could not read or write an image; the message carries its error text."""


class MeshError(BakeError):
    """A mesh that cannot be read or baked (empty, unreadable, no faces, NaN vertices)."""
