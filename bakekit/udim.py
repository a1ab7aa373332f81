"""UDIM tiles: LOW's uv square [u0, u0 + 1] x [v0, v0 + 1] is tile ``1001 + u0 + 10 v0`` (Mari's numbering).

A bake into ``normal.<UDIM>.png`` writes one image per tile LOW's triangles use: each tile is baked as
its own map, with uvs shifted by ``(-u0, -v0)`` into [0, 1] and only the tile's triangles rasterised, so
padding stays inside the tile (a tile's islands never spread into its neighbour). u0 runs 0 to 9; uvs at
u >= 10 (or below 0 in u or v) are refused: tile numbers would wrap into the next row. A triangle must lie
in one tile (its corners may touch the tile's edges); one that straddles two is refused, naming it.
"""
from __future__ import annotations

import numpy as np

from .errors import MeshError, OptionError

TOKEN = "<UDIM>"
FIRST_TILE = 1001
TILES_PER_ROW = 10
MAX_ROWS = 100  # tiles 1001 .. 1999 (Mari's range)


def has_token(path) -> bool:
    return TOKEN in str(path)


def tile_path(pattern, tile: int) -> str:
    """``pattern`` with the ``<UDIM>`` token replaced by the tile number."""
    return str(pattern).replace(TOKEN, str(int(tile)))


def tile_of_faces(uvs: np.ndarray, faces: np.ndarray, where="LOW") -> np.ndarray:
    """The UDIM tile of every face ``(F,) int64``, from ``uvs (V, 2)`` (OpenGL v-up) and ``faces (F, 3)``.

    A face's tile is the one holding its uv centroid; every corner must lie in that tile's closed square
    (up to 1e-6). Raises :class:`MeshError` for uvs beyond u = 10, below 0, or a face straddling tiles.
    """
    uvs = np.asarray(uvs, dtype=np.float64)
    corner = uvs[np.asarray(faces, dtype=np.int64)]  # (F, 3, 2)
    if (corner[..., 0] >= TILES_PER_ROW + 1e-6).any() or (corner < -1e-6).any() \
            or (corner[..., 1] >= MAX_ROWS + 1e-6).any():
        bad = int(np.flatnonzero(((corner[..., 0] >= TILES_PER_ROW + 1e-6) | (corner < -1e-6).any(axis=-1)
                                  | (corner[..., 1] >= MAX_ROWS + 1e-6)).any(axis=1))[0])
        raise MeshError(f"{where}: face {bad} has uvs outside the UDIM range (0 <= u <= 10, 0 <= v <= {MAX_ROWS}): "
                        f"{np.round(corner[bad], 4).tolist()}")
    centroid = corner.mean(axis=1)
    cell = np.floor(centroid).astype(np.int64)
    cell[:, 0] = np.clip(cell[:, 0], 0, TILES_PER_ROW - 1)
    cell[:, 1] = np.clip(cell[:, 1], 0, MAX_ROWS - 1)
    local = corner - cell[:, None, :]
    straddle = ((local < -1e-6) | (local > 1 + 1e-6)).any(axis=(1, 2))
    if straddle.any():
        bad = int(np.flatnonzero(straddle)[0])
        raise MeshError(f"{where}: {int(straddle.sum())} faces straddle UDIM tiles (the first is face {bad}, uvs "
                        f"{np.round(corner[bad], 4).tolist()}); keep each uv island inside one tile")
    return FIRST_TILE + cell[:, 0] + TILES_PER_ROW * cell[:, 1]


def tile_offset(tile: int) -> np.ndarray:
    """The uv of a tile's lower-left corner ``(2,)``: ``(u0, v0)``."""
    index = int(tile) - FIRST_TILE
    return np.array([index % TILES_PER_ROW, index // TILES_PER_ROW], dtype=np.float64)


def check_pattern(output, udim: bool, option: str = "output") -> bool:
    """Whether ``output`` asks for UDIM tiles; ``udim=True`` without the token is a usage error."""
    if udim and not has_token(output):
        raise OptionError(f"{output}: `udim` needs the {TOKEN} token in the file name (e.g. normal.{TOKEN}.png)",
                          option)
    return has_token(output)


def tiles_in(names, pattern) -> dict[int, str]:
    """The UDIM tiles among file ``names`` (paths) that match ``pattern`` (with the token): ``{tile: name}``.

    Pure string matching (the caller lists the folder): ``normal.<UDIM>.png`` matches ``normal.1001.png``
    to ``normal.1999.png``."""
    import re

    text = str(pattern)
    head, _, tail = text.partition(TOKEN)
    rule = re.compile(re.escape(head) + r"(1\d{3})" + re.escape(tail) + r"\Z")
    out = {}
    for name in names:
        m = rule.match(str(name))
        if m and int(m.group(1)) >= FIRST_TILE:
            out[int(m.group(1))] = str(name)
    return dict(sorted(out.items()))
