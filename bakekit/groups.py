"""Name-matched bake groups (Substance's "match by name", Marmoset's bake groups), over arrays.

LOW and HIGH carry named parts (:attr:`bakekit.io.meshes.MeshData.part_names`: glTF nodes or meshes,
OBJ ``o``/``g`` groups). A part named ``<base><low suffix>`` in LOW and the parts named
``<base><high suffix>`` in HIGH form one group: rays from that LOW part hit only those HIGH parts (so
neighbouring or interpenetrating objects do not bleed into each other's maps); the cage follows the same
grouping, since a cage ray belongs to the LOW face it was cast for. A suffix compares case-insensitively
(``Bolt_LOW`` pairs with ``Bolt_high``); the base names must be equal as written. The default pair is
``_low``/``_high``.

Modes: ``"strict"``: every LOW part and every HIGH part must find its pair, or :class:`OptionError`
names the unmatched ones (a usage error). ``"loose"``: an unmatched LOW part bakes against all of HIGH
(as without grouping); unmatched HIGH parts are hit only by those.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import OptionError

MODES = ("strict", "loose")
DEFAULT_SUFFIXES = ("_low", "_high")
EVERYTHING = -1  # a LOW face whose rays may hit every HIGH face


@dataclass
class BakeGroups:
    """``names``: the base name of each group; ``low_face_group (F_low,) int64``: each LOW face's group
    (:data:`EVERYTHING` for all of HIGH); ``high_faces``: per group, the HIGH face indices ``(K,) int64``
    its rays may hit; ``unmatched_low``, ``unmatched_high``: part names without a partner."""

    names: tuple[str, ...]
    low_face_group: np.ndarray
    high_faces: list
    unmatched_low: tuple[str, ...] = ()
    unmatched_high: tuple[str, ...] = ()


def parse_suffixes(text: str) -> tuple[str, str]:
    """``"LOW,HIGH"`` -> ``("LOW", "HIGH")``; both non-empty and different."""
    parts = [s.strip() for s in str(text).split(",")]
    if len(parts) != 2 or not all(parts) or parts[0].lower() == parts[1].lower():
        raise OptionError(f"{text!r} must be two different suffixes LOW,HIGH (e.g. _low,_high)", "match_suffix")
    return parts[0], parts[1]


def _base(name: str, suffix: str) -> str | None:
    return name[: len(name) - len(suffix)] if name.lower().endswith(suffix.lower()) and len(name) > len(suffix) \
        else None


def match_parts(low_names, low_face_parts, high_names, high_face_parts, mode: str = "strict",
                suffixes: tuple[str, str] = DEFAULT_SUFFIXES) -> BakeGroups:
    """Pair LOW's and HIGH's parts by name (module docstring).

    ``low_names``, ``high_names``: part names (tuples of str, or None for a mesh without named parts);
    ``low_face_parts (F_low,)``, ``high_face_parts (F_high,)``: each face's part index (None with no names).
    """
    if mode not in MODES:
        raise OptionError(f"unknown value {mode!r}; valid: {', '.join(MODES)}", "match_names")
    low_suffix, high_suffix = suffixes
    if low_names is None or high_names is None:
        which = "LOW" if low_names is None else "HIGH"
        raise OptionError(f"{which} has no named objects (glTF nodes or OBJ o/g groups) to match", "match_names")
    low_face_parts = np.asarray(low_face_parts, dtype=np.int64)
    high_face_parts = np.asarray(high_face_parts, dtype=np.int64)
    low_base = [_base(n, low_suffix) for n in low_names]
    high_base = [_base(n, high_suffix) for n in high_names]
    low_used = set(np.unique(low_face_parts).tolist())
    high_used = set(np.unique(high_face_parts).tolist())
    names = sorted({b for i, b in enumerate(low_base) if b is not None and i in low_used}
                   & {b for i, b in enumerate(high_base) if b is not None and i in high_used})
    group_of = {b: g for g, b in enumerate(names)}
    unmatched_low = tuple(n for i, n in enumerate(low_names) if i in low_used and low_base[i] not in group_of)
    unmatched_high = tuple(n for i, n in enumerate(high_names) if i in high_used and high_base[i] not in group_of)
    if mode == "strict" and (unmatched_low or unmatched_high):
        said = []
        if unmatched_low:
            said.append(f"LOW {', '.join(map(repr, unmatched_low))} (no HIGH '<name>{high_suffix}')")
        if unmatched_high:
            said.append(f"HIGH {', '.join(map(repr, unmatched_high))} (no LOW '<name>{low_suffix}')")
        raise OptionError(f"unmatched objects: {'; '.join(said)}; rename them or use `match_names` loose",
                          "match_names")
    low_lookup = np.array([group_of.get(b, EVERYTHING) if b is not None else EVERYTHING for b in low_base],
                          dtype=np.int64)
    high_lookup = np.array([group_of.get(b, EVERYTHING) if b is not None else EVERYTHING for b in high_base],
                           dtype=np.int64)
    high_group = high_lookup[high_face_parts]
    high_faces = [np.flatnonzero(high_group == g) for g in range(len(names))]
    return BakeGroups(names=tuple(names), low_face_group=low_lookup[low_face_parts], high_faces=high_faces,
                      unmatched_low=unmatched_low, unmatched_high=unmatched_high)


def match_meshes(low, high, mode: str = "strict", suffixes: tuple[str, str] = DEFAULT_SUFFIXES) -> BakeGroups:
    """:func:`match_parts` on two :class:`bakekit.io.meshes.MeshData` (their ``part_names``/``face_parts``)."""
    return match_parts(low.part_names, low.face_parts, high.part_names, high.face_parts, mode, suffixes)
