"""Make the small inputs the demo and the README use. Deterministic: the same bytes every run.

    python samples/make_samples.py        # writes samples/rivets-height.png (256 x 256, 16-bit)

rivets-height.png: a plate of rounded rivets on a gently rolling surface, with a bevelled groove, all
smooth (so a 16-bit source makes sense) and with features that show the tangent-space convention at a
glance: each rivet lights green on its upper flank and red on its right flank (CONVENTIONS.md §2).
It tiles: every term is periodic over the image.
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


def main() -> None:
    write_image(HERE / "rivets-height.png", rivets_height(), depth="16")
    print(f"wrote {HERE / 'rivets-height.png'}")


if __name__ == "__main__":
    main()
