"""The in-memory triangle mesh, :class:`MeshData`, shared by every format module of :mod:`bakekit.io`
(re-exported by :mod:`bakekit.io.meshes`, its usual home for callers)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MeshError


@dataclass
class MeshData:
    """A triangle mesh as arrays.

    ``positions``: ``(V, 3) float64``. ``faces``: ``(F, 3) int64``, counter-clockwise is the front.
    ``normals``: ``(V, 3) float64`` or None. ``uvs``: ``(V, 2) float64`` or None, OpenGL v-up (§1).
    ``tangents``: ``(V, 4) float64`` or None, xyz unit, w = +1 or -1 (§7). ``colors``: ``(V, 3|4) float64``
    in [0, 1] or None. ``path``: the file it came from, if any. ``face_parts``: ``(F,) int64`` or None,
    each face's index into ``part_names`` (a ``tuple[str, ...]``): the named objects of the file (glTF
    nodes, OBJ ``o``/``g`` groups) the faces came from, for name-matched bakes. ``sources``: the other
    files the mesh was read from (a glTF's external buffers), for depfiles.
    """

    positions: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None = None
    uvs: np.ndarray | None = None
    tangents: np.ndarray | None = None
    colors: np.ndarray | None = None
    path: Path | None = None
    face_parts: np.ndarray | None = None
    part_names: tuple[str, ...] | None = None
    sources: tuple[Path, ...] = ()

    def __post_init__(self):
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float64).reshape(-1, 3)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64).reshape(-1, 3)
        n = len(self.positions)
        for name, width in (("normals", (3,)), ("uvs", (2,)), ("tangents", (4,)), ("colors", (3, 4))):
            value = getattr(self, name)
            if value is None:
                continue
            value = np.ascontiguousarray(value, dtype=np.float64)
            if value.ndim != 2 or value.shape[0] != n or value.shape[1] not in width:
                raise MeshError(f"{self.path or 'mesh'}: {name} have shape {value.shape}, expected ({n}, "
                                f"{'|'.join(map(str, width))})")
            setattr(self, name, value)
        if self.face_parts is not None:
            self.face_parts = np.ascontiguousarray(self.face_parts, dtype=np.int64).reshape(-1)
            names = tuple(self.part_names or ())
            if len(self.face_parts) != len(self.faces) or (len(self.face_parts) and (
                    self.face_parts.min() < 0 or self.face_parts.max() >= len(names))):
                raise MeshError(f"{self.path or 'mesh'}: face_parts must give each of the {len(self.faces)} faces "
                                f"one of the {len(names)} part names")
            self.part_names = names

    @property
    def n_vertices(self) -> int:
        return len(self.positions)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    def corner(self, name: str) -> np.ndarray:
        """A per-vertex attribute gathered per corner: ``(F, 3, K)``."""
        return getattr(self, name)[self.faces]


@dataclass
class _Part:
    mesh: MeshData
    matrix: np.ndarray  # (4, 4) world transform
    name: str | None = None  # the object's name (glTF node or mesh); OBJ parts carry face_parts instead
