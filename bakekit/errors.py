"""The errors bakekit raises.

Every failure the library anticipates is a :class:`BakeError`; the command line maps it to a one-line
message. :class:`OptionError` is a bad option value or an unknown name (exit 2, "usage"); every other
:class:`BakeError` is a bake that failed (exit 1). This module never imports click.
"""
from __future__ import annotations


class BakeError(Exception):
    """A bake that could not be done: an unreadable input, a failed write, a degenerate mesh. Exit 1."""

    exit_code = 1


class OptionError(BakeError, ValueError):
    """A bad option value, an unknown method name, an impossible combination. Exit 2 (usage).

    ``option`` names the option (``"--depth"``) so the message can point at it.
    """

    exit_code = 2

    def __init__(self, message: str, option: str | None = None):
        self.option = option
        super().__init__(f"{option}: {message}" if option else message)


class InputError(BakeError):
    """An input file or value whose content cannot be baked (NaN heights, an empty mesh). Exit 1."""


class ImageIOError(BakeError):
    """OpenImageIO or OpenEXR could not read or write an image; the message carries its error text."""


class MeshError(BakeError):
    """A mesh that cannot be read or baked (empty, unreadable, no faces, NaN vertices)."""
