"""Write a procedural brick height field and a matching colour texture (deterministic, tileable PNGs).

    python samples/make_bricks.py [OUT_DIR] [--size 256]

writes ``OUT_DIR/bricks_height.png`` (16-bit grey: 1 on the brick faces, 0 in the mortar, bevelled edges
and a little seeded roughness) and ``OUT_DIR/bricks_color.png`` (8-bit sRGB: one red-brown per brick, grey
mortar). Both tile: 4 courses of 2 bricks, alternate courses offset by half a brick. Make the normal map
with ``bakekit normal OUT_DIR/bricks_height.png -o OUT_DIR/bricks_normal.png --strength 6 --edges wrap``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

COURSES = 4          # rows of bricks per tile
BRICKS_PER_COURSE = 2
MORTAR = 0.06        # mortar half-width as a fraction of a course's height
BEVEL = 0.10         # width of the bevel from mortar to face, same unit
SEED = 20120354      # the course number of the seed's lecture, for determinism


def brick_fields(size: int = 256) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(height (S, S) float32 in [0, 1], colour (S, S, 3) float32, brick_id (S, S) int)`` of a tile.

    Row 0 is the top row. Coordinates are texel centres, so the tile repeats without a seam.
    """
    rng = np.random.default_rng(SEED)
    y, x = (np.mgrid[0:size, 0:size] + 0.5) / size
    course = np.floor(y * COURSES)
    fy = y * COURSES - course                                    # 0..1 within a course
    bx = x * BRICKS_PER_COURSE + 0.5 * (course % 2)              # offset every other course
    brick = np.floor(bx) % BRICKS_PER_COURSE
    fx = bx - np.floor(bx)                                       # 0..1 within a brick
    # distance to the nearest mortar line, in units of a course's height
    aspect = COURSES / BRICKS_PER_COURSE                         # brick width / course height
    dy = np.minimum(fy, 1.0 - fy)
    dx = np.minimum(fx, 1.0 - fx) * aspect
    d = np.minimum(dx, dy)
    t = np.clip((d - MORTAR) / BEVEL, 0.0, 1.0)
    bevel = t * t * (3.0 - 2.0 * t)                              # smoothstep up from the mortar
    brick_id = (course * BRICKS_PER_COURSE + brick).astype(np.int64)
    roughness = rng.normal(0.0, 1.0, (size, size))
    roughness = 0.25 * (roughness + np.roll(roughness, 1, 0) + np.roll(roughness, 1, 1) + np.roll(roughness, (1, 1), (0, 1)))
    height = np.clip(0.85 * bevel + 0.04 * roughness * bevel + 0.05, 0.0, 1.0)

    tint = rng.uniform(0.75, 1.0, (COURSES * BRICKS_PER_COURSE, 1))
    base = np.array([0.62, 0.24, 0.16]) * tint                    # one colour per brick
    mortar = np.array([0.55, 0.53, 0.50])
    speckle = 1.0 + 0.06 * roughness[..., None]
    colour = (bevel[..., None] * base[brick_id] + (1.0 - bevel[..., None]) * mortar) * speckle
    return height.astype(np.float32), np.clip(colour, 0.0, 1.0).astype(np.float32), brick_id


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Write bricks_height.png and bricks_color.png.")
    parser.add_argument("out_dir", nargs="?", default=str(Path(__file__).resolve().parent))
    parser.add_argument("--size", type=int, default=256)
    args = parser.parse_args(argv)
    if not 8 <= args.size <= 256:
        parser.error("--size runs from 8 to 256")
    from bakekit.io.images import write_image

    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    height, colour, _ = brick_fields(args.size)
    write_image(out / "bricks_height.png", height, depth="16", colorspace="data")
    write_image(out / "bricks_color.png", colour, depth="8", colorspace="srgb")
    print(f"wrote {out / 'bricks_height.png'} and {out / 'bricks_color.png'} ({args.size}x{args.size})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
