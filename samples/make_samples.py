"""Make the small inputs the demo and the README use. Deterministic: the same bytes every run.

    python samples/make_samples.py        # writes samples/rivets-height.png and samples/sky-latlong.exr
    python samples/make_samples.py --spheres OUT   # writes the mesh bake's HIGH and LOW spheres into OUT

rivets-height.png: a plate of rounded rivets on a gently rolling surface, with a bevelled groove, all
smooth (so a 16-bit source makes sense) and with features that show the tangent-space convention at a
glance: each rivet lights green on its upper flank and red on its right flank (CONVENTIONS.md §2).
It tiles: every term is periodic over the image.

sky-latlong.exr: a 512 x 256 half-float HDR lat-long sky in OpenEXR's convention with a sun and four
coloured beacons on the horizon (red +X, blue +Z, yellow -X, green -Z), for the cube-map demos.
The brick textures of the DOT3 demo come from make_bricks.py.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from bakekit.io.images import write_image  # noqa: E402


def rivets_height(size: int = 256) -> np.ndarray:
    """``(size, size) float32`` heights in [0, 1], tileable."""
    x = (np.arange(size) + 0.5) / size
    u, v = np.meshgrid(x, x)
    cells = 4
    cu = (u * cells) % 1.0 - 0.5
    cv = (v * cells) % 1.0 - 0.5
    r2 = (cu**2 + cv**2) / 0.18**2
    rivet = np.where(r2 < 1.0, np.sqrt(np.clip(1.0 - r2, 0.0, 1.0)) ** 1.5, 0.0)
    groove = np.exp(-(np.minimum((v * 2) % 1.0, 1.0 - (v * 2) % 1.0) ** 2) / 0.0004)
    rolling = 0.5 + 0.25 * np.sin(2 * np.pi * u) * np.cos(2 * np.pi * 2 * v)
    h = 0.35 * rolling + 0.5 * rivet - 0.12 * groove
    h = (h - h.min()) / (h.max() - h.min())
    return h.astype(np.float32)


def sky_latlong(width: int = 512) -> np.ndarray:
    """``(width/2, width, 3) float32`` linear HDR lat-long sky in OpenEXR's convention (CONVENTIONS.md §6).

    A blue zenith fading to a pale horizon, brown ground, a sun (radiance 40) and four coloured beacons on
    the horizon so a cube map's orientation can be read off: red at +X, blue at +Z, yellow at -X, green at -Z.
    """
    from bakekit.conventions import latlong_to_direction

    height = width // 2
    x = (np.arange(width) + 0.5) / width
    y = (np.arange(height) + 0.5) / height
    d = latlong_to_direction(x[None, :], y[:, None])
    up = d[..., 1:2]
    sky = np.where(up > 0, (1 - up) * np.array([0.9, 0.95, 1.0]) + up * np.array([0.15, 0.35, 0.9]),
                   np.array([0.25, 0.18, 0.1]) * (1 + up))
    sun = np.array([0.4, 0.6, 0.7])
    sun /= np.linalg.norm(sun)
    sky = sky + 40.0 * (d @ sun > np.cos(np.radians(3)))[..., None] * np.array([1.0, 0.95, 0.8])
    for axis, colour in (((1, 0, 0), (1, 0.1, 0.1)), ((0, 0, 1), (0.1, 0.2, 1)), ((-1, 0, 0), (1, 0.9, 0.1)),
                         ((0, 0, -1), (0.1, 0.9, 0.2))):
        beacon = np.exp(-np.sum((d - np.array(axis)) ** 2, axis=-1) / 0.01)
        sky = sky + 3.0 * beacon[..., None] * np.array(colour)
    return sky.astype(np.float32)


def sphere_meshes(folder: Path) -> None:
    """The mesh bake's demo pair: a 360x180-segment displaced sphere (HIGH, binary PLY) and a 32x16 UV sphere
    (LOW, GLB), made by the same code the benchmark uses. Written where asked (the demo's out/), not committed."""
    from bakekit_cli.bench.mesh import write_case

    high, low = write_case(Path(folder), high_segments=(360, 180), low_segments=(32, 16))
    print(f"wrote {high} and {low}")


def main() -> None:
    if len(sys.argv) > 2 and sys.argv[1] == "--spheres":
        sphere_meshes(Path(sys.argv[2]))
        return
    write_image(HERE / "rivets-height.png", rivets_height(), depth="16")
    print(f"wrote {HERE / 'rivets-height.png'}")
    from bakekit.io.envmaps import write_exr_envmap

    write_exr_envmap(HERE / "sky-latlong.exr", sky_latlong(), envmap="latlong", depth="half")
    print(f"wrote {HERE / 'sky-latlong.exr'}")


if __name__ == "__main__":
    main()
