"""Measure the GPU-texture targets of issue 15, with more detail than the ``mips`` bench suite.

    .venv/bin/python tools/bench_textures.py [--size 4096] [--repeat 3] [--out bench-textures]

Prints, for a ``size``-square bench field (a product of sinusoids, 32 cycles across, steepest slope 30 deg,
stored as a 16-bit PNG height map):

1. whole-process wall time of ``bakekit normal H -o N.ktx2 --mips --texture-format bc5`` and ``... rg8``
   (the targets: <= 1.5 s and <= 1.0 s), each the best and worst of ``--repeat`` runs;
2. the angular error BC5 adds over the 8-bit (rg8) map, level 0 and the whole chain (mean, p99), decoded
   by texture2ddecoder, z rebuilt as the consumer does; and each against the float truth;
3. encoder speed (Mpx/s) for bakekit's BC5, etcpak BC5 and BC7 and quicktex BC5 (if installed) with its error;
4. per level: the mean length r of the footprint means (the shortening), the vMF term 2/kappa, Toksvig's
   (1 - r)/r, and the footprint's true spread E[theta^2] about its mean direction (which 2/kappa approximates
   for concentrated lobes), from the float normals;
5. a chart of BC5's added error against encoder speed (``bc5_error_vs_speed.png`` in ``--out``).

No timing here is asserted by a test; the figures go into the README and the issue's note.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bakekit_cli.bench.mips import ktx2_levels

ROOT = Path(__file__).resolve().parents[1]


def bench_field(size: int):
    from bakekit_cli.bench.normal import sinusoid_field

    h, _ = sinusoid_field(size, 32 / size, slope_deg=30.0, kind="product")
    lo, hi = h.min(), h.max()
    return ((h - lo) / (hi - lo)).astype(np.float32), float(hi - lo)


def decode_rg(rg8: np.ndarray) -> np.ndarray:
    from bakekit.encode import decode_vectors

    return decode_vectors(rg8.astype(np.float64) / 255.0)


def bc5_decode(raw: bytes, w: int, h: int) -> np.ndarray:
    import texture2ddecoder as t2d

    bw, bh = -(-w // 4) * 4, -(-h // 4) * 4
    return np.frombuffer(t2d.decode_bc5(raw, bw, bh), np.uint8).reshape(bh, bw, 4)[:h, :w, [2, 1]]


def stats(err: np.ndarray) -> str:
    return f"mean {err.mean():.3f} deg, p99 {np.percentile(err, 99):.3f} deg, max {err.max():.3f} deg"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    from bakekit.encode import angular_error_deg
    from bakekit.height import height_to_normals
    from bakekit.io.images import write_image
    from bakekit import mips

    out = Path(args.out or tempfile.mkdtemp(prefix="bench-textures-"))
    out.mkdir(parents=True, exist_ok=True)
    field, span = bench_field(args.size)
    height_png = out / "height.png"
    write_image(height_png, field, depth="16")
    strength = 1.0 * span  # heights were scaled to [0, 1]: undo it
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}; field {args.size}^2")

    bakekit = str(Path(sys.executable).with_name("bakekit"))
    for fmt in ("rg8", "bc5"):
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            subprocess.run([bakekit, "normal", str(height_png), "-o", str(out / f"n_{fmt}.ktx2"), "--strength",
                            repr(strength), "--mips", "--texture-format", fmt], check=True)
            times.append(time.perf_counter() - t0)
        print(f"whole process, {fmt} KTX2 with {mips.mip_count(args.size, args.size)} levels: "
              f"{min(times):.2f}-{max(times):.2f} s over {args.repeat} runs")

    # BC5 against the 8-bit map it compresses, and both against the float truth
    rg8 = ktx2_levels(out / "n_rg8.ktx2")
    bc5 = ktx2_levels(out / "n_bc5.ktx2")
    from bakekit.io.images import read_image

    h = read_image(height_png).pixels[..., 0]
    n_float = height_to_normals(h, strength=strength)
    chain = mips.normal_mips(n_float, assume_unit=True)
    added_all, added0 = [], None
    for k, ((w, hh, raw8), (_, _, raw5)) in enumerate(zip(rg8, bc5)):
        n8 = decode_rg(np.frombuffer(raw8, np.uint8).reshape(hh, w, 2))[::-1]  # KTX2 rows: bottom first
        n5 = decode_rg(bc5_decode(raw5, w, hh))[::-1]
        added = angular_error_deg(n5, n8)
        added_all.append(added.ravel())
        if k == 0:
            added0 = added
            truth = chain.normals[0].astype(np.float64)
            print(f"8-bit map vs float truth (level 0): {stats(angular_error_deg(n8, truth))}")
            print(f"BC5 vs float truth (level 0):       {stats(angular_error_deg(n5, truth))}")
    print(f"BC5 added over the 8-bit map, level 0: {stats(added0)}")
    print(f"BC5 added over the 8-bit map, all levels: {stats(np.concatenate(added_all))}")

    # encoder speeds
    import etcpak

    from bakekit.encode import encode_vectors, quantise

    rgba = np.zeros((args.size, args.size, 4), np.uint8)
    rgba[..., :2] = quantise(encode_vectors(n_float[..., :2]), "8")
    rgba[..., 3] = 255
    raw = rgba.tobytes()
    mpx = args.size * args.size / 1e6
    chart = []  # (encoder, Mpx/s, mean added error, p99)
    n8 = decode_rg(rgba[..., :2])
    for name, fn in (("etcpak bc5", etcpak.compress_bc5), ("etcpak bc7", etcpak.compress_bc7)):
        side = args.size if name.endswith("bc5") else min(args.size, 1024)
        sub = np.ascontiguousarray(rgba[:side, :side]).tobytes()
        t0 = time.perf_counter()
        blocks = fn(sub, side, side)
        dt = time.perf_counter() - t0
        print(f"{name}: {side * side / 1e6 / dt:.1f} Mpx/s ({side}^2 in {dt:.2f} s)")
        if name.endswith("bc5"):
            err = angular_error_deg(decode_rg(bc5_decode(bytes(blocks), side, side)), n8)
            chart.append(("etcpak", side * side / 1e6 / dt, err.mean(), np.percentile(err, 99)))
            print(f"  etcpak bc5 added over 8-bit: {stats(err)}")
    from bakekit.blockcompress import bc5_encode

    t0 = time.perf_counter()
    blocks = bc5_encode(rgba[..., :2])
    dt = time.perf_counter() - t0
    err = angular_error_deg(decode_rg(bc5_decode(bytes(blocks), args.size, args.size)), n8)
    print(f"bakekit bc5 (the default): {mpx / dt:.1f} Mpx/s on the pool; added over 8-bit: {stats(err)}")
    chart.append(("bakekit", mpx / dt, err.mean(), np.percentile(err, 99)))
    try:
        from quicktex.s3tc.bc5 import BC5Encoder
        from quicktex import RawTexture

        tex = RawTexture.frombytes(raw, args.size, args.size)
        t0 = time.perf_counter()
        blocks = BC5Encoder(0, 1).encode(tex)
        dt = time.perf_counter() - t0
        qt = bc5_decode(bytes(blocks), args.size, args.size)
        err = angular_error_deg(decode_rg(qt), n8)
        print(f"quicktex bc5: {mpx / dt:.1f} Mpx/s; added over 8-bit: {stats(err)}")
        chart.append(("quicktex", mpx / dt, err.mean(), np.percentile(err, 99)))
    except Exception as exc:  # noqa: BLE001 - optional
        print(f"quicktex bc5: not measured ({type(exc).__name__}: {exc})")

    if chart:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.5))
        for name, speed, mean, p99 in chart:
            ax.errorbar([speed], [mean], yerr=[[0], [p99 - mean]], fmt="o", capsize=4, label=name)
            ax.annotate(name, (speed, mean), textcoords="offset points", xytext=(6, 4))
        ax.axhline(0.5, ls="--", c="grey", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("BC5 encoder speed (Mpx/s, this machine)")
        ax.set_ylabel("angular error added over 8-bit (deg)\nmean, bar to p99")
        ax.set_title(f"BC5 on the {args.size}^2 bench field")
        fig.tight_layout()
        fig.savefig(out / "bc5_error_vs_speed.png", dpi=120)
        print(f"chart: {out / 'bc5_error_vs_speed.png'}")

    # shortening and roughness per level on the bench field, against the footprint's true spread
    print("level  mean r   mean 2/kappa  mean toksvig  true E[theta^2]   (footprint about its mean direction, rad^2)")
    n = chain.normals[0].astype(np.float64)
    for k in range(1, min(8, len(chain.normals))):
        f = 1 << k
        s = args.size // f
        blocks = n.reshape(s, f, s, f, 3)
        mean_dir = chain.normals[k].astype(np.float64)[:, None, :, None, :]
        cos = np.clip((blocks * mean_dir).sum(-1), -1, 1)
        true_spread = (np.arccos(cos) ** 2).mean()
        r = chain.mean_length[k]
        print(f"{k:5d}  {r.mean():.5f}  {mips.added_alpha_squared(r).mean():.6f}      "
              f"{mips.added_alpha_squared(r, 'toksvig').mean():.6f}      {true_spread:.6f}")


if __name__ == "__main__":
    main()
