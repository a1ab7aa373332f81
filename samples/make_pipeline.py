"""The README's artist pipeline case: an OBJ HIGH and LOW with two named objects, several uv islands, a cage.

``python make_pipeline.py FOLDER`` writes ``FOLDER/high.obj``, ``FOLDER/low.obj`` and ``FOLDER/cage.obj``:

- **Panel**: LOW a flat 2 x 1 plate in two quads, each its own uv island (``Panel_low``); HIGH a
  bumpy grid of 64 x 32 quads just below it (``Panel_high``).
- **Cap**: LOW a 0.5 x 0.5 plate hovering 0.04 above the panel's middle, one island in the bottom half
  of the map (``Cap_low``); HIGH a dome over it (``Cap_high``). Ungrouped, the panel's rays under the cap
  start above the dome and bake it into the panel's map; with ``--match-names`` each LOW object sees only
  its own HIGH.
- **cage.obj**: LOW with every vertex pushed 0.06 along +z (LOW's topology, the same objects).

Quads are written as quads (readers triangulate them as fans), vertices with uvs and normals.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def grid(x0, x1, y0, y1, nx, ny, height):
    """Positions ``((nx+1)(ny+1), 3)`` of a grid and its quads ``(nx ny, 4)`` (counter-clockwise from +z)."""
    x, y = np.meshgrid(np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1), indexing="ij")
    positions = np.column_stack([x.ravel(), y.ravel(), height(x, y).ravel()])
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    a = (i * (ny + 1) + j).ravel()
    return positions, np.column_stack([a, a + ny + 1, a + ny + 2, a + 1])


def obj_object(name, positions, quads, uvs=None, normals=None) -> list[str]:
    """An ``o`` block whose faces index its own v/vt/vn lines with negative (relative) indices."""
    lines = [f"o {name}"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in positions]
    if uvs is not None:
        lines += [f"vt {u:.6f} {v:.6f}" for u, v in uvs]
    if normals is not None:
        lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in normals]
    n = len(positions)
    for quad in quads:
        rel = [int(k) - n for k in quad]
        if uvs is not None and normals is not None:
            lines.append("f " + " ".join(f"{k}/{k}/{k}" for k in rel))
        elif normals is not None:
            lines.append("f " + " ".join(f"{k}//{k}" for k in rel))
        else:
            lines.append("f " + " ".join(str(k) for k in rel))
    return lines


def low_objects(lift: float = 0.0) -> list[list[str]]:
    up = np.array([[0.0, 0.0, 1.0]])
    # Panel: two quads side by side, each its own island in the top half of the map
    panel = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0], [1, 1, 0]], float)
    panel_uv = np.array([[0.02, 0.52], [0.48, 0.52], [0.48, 0.98], [0.02, 0.98],
                         [0.52, 0.52], [0.98, 0.52], [0.98, 0.98], [0.52, 0.98]])
    cap = np.array([[0.75, 0.25, 0.04], [1.25, 0.25, 0.04], [1.25, 0.75, 0.04], [0.75, 0.75, 0.04]])
    cap_uv = np.array([[0.27, 0.02], [0.73, 0.02], [0.73, 0.48], [0.27, 0.48]])
    lifted = np.array([0.0, 0.0, lift])
    return [obj_object("Panel_low", panel + lifted, [[0, 1, 2, 3], [4, 5, 6, 7]], panel_uv, np.repeat(up, 8, 0)),
            obj_object("Cap_low", cap + lifted, [[0, 1, 2, 3]], cap_uv, np.repeat(up, 4, 0))]


def high_objects() -> list[list[str]]:
    panel, panel_quads = grid(-0.05, 2.05, -0.05, 1.05, 64, 32,
                              lambda x, y: 0.01 * np.sin(6 * np.pi * x) * np.sin(4 * np.pi * y) - 0.005)
    cap, cap_quads = grid(0.7, 1.3, 0.2, 0.8, 24, 24,
                          lambda x, y: 0.02 + 0.06 * np.clip(1 - ((x - 1) ** 2 + (y - 0.5) ** 2) / 0.09, 0, None))
    return [obj_object("Panel_high", panel, panel_quads), obj_object("Cap_high", cap, cap_quads)]


def write(path: Path, objects) -> None:
    lines = ["# bakekit pipeline sample (samples/make_pipeline.py)"]
    for block in objects:
        lines += block
    path.write_text("\n".join(lines) + "\n")


def main(folder: str) -> None:
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    write(out / "high.obj", high_objects())
    write(out / "low.obj", low_objects())
    write(out / "cage.obj", low_objects(lift=0.06))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "out/pipeline")
