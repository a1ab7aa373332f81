"""Resource limits bakekit applies before allocating: one home, so every command counts the same way.

:data:`MAX_SURFACE_QUADS` caps every built-in tessellation (the parametric surfaces of ``bakekit.surfaces``
and the teapot), whichever command asks for it (``bump --mesh``, ``lightvec``, ``preview``); 4M quads is
about 2 GB of float64 positions, normals, UVs, tangents and faces. Images count against ``--max-pixels``
(``bakekit.io.images.DEFAULT_MAX_PIXELS``).
"""
from __future__ import annotations

from .errors import OptionError

MAX_SURFACE_QUADS = 4_000_000


def check_surface_quads(quads: int, described: str, param: str = "tessellation") -> None:
    """Refuse a built-in tessellation of more than :data:`MAX_SURFACE_QUADS` quads (:class:`OptionError`),
    before anything is allocated. ``described`` says what was asked (``"3000x3000"``)."""
    if quads > MAX_SURFACE_QUADS:
        raise OptionError(f"{described} is {quads} quads, over the limit of {MAX_SURFACE_QUADS} for a built-in "
                          f"surface", param)
