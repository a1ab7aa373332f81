"""Suite ``mips``: GPU-ready normal maps (issue 15's targets).

* whole process, ``bakekit normal H -o N.ktx2 --mips --texture-format rg8|bc5`` on a 4096² (quick: 512²)
  16-bit height map of the bench field (a product of sinusoids, 32 cycles across, steepest slope 30 deg):
  targets 1.0 s (rg8) and 1.5 s (bc5);
* the angular error BC5 adds over the 8-bit map (level 0 and all levels; mean and p99), decoded by
  texture2ddecoder with z rebuilt as the consumer does, for quicktex (what bakekit uses) and etcpak, with
  each encoder's speed: target 0.5 deg mean;
* per level, the vMF term ``2 / kappa`` from the mean length against the footprint's true spread
  ``E[theta^2]`` about its mean direction (what the roughness folds in).

``tools/bench_textures.py`` prints the same figures and the chart of error against speed.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from .harness import whole_process
from .normal import sinusoid_field

COLUMNS = ("levels", "mean_deg", "p99_deg", "target")


def bench_field(size: int) -> tuple[np.ndarray, float]:
    """Heights in [0, 1] ``(size, size) float32`` and the strength that undoes the scaling."""
    h, _ = sinusoid_field(size, 32 / size, slope_deg=30.0, kind="product")
    lo, hi = h.min(), h.max()
    return ((h - lo) / (hi - lo)).astype(np.float32), float(hi - lo)


def ktx2_levels(path: Path):
    """``[(width, height, bytes)]`` of a KTX2 file's levels, read from its level index (largest first)."""
    import struct

    data = path.read_bytes()
    w, h = struct.unpack_from("<2I", data, 20)
    (count,) = struct.unpack_from("<I", data, 40)
    out = []
    for p in range(count):
        offset, length, _ = struct.unpack_from("<3Q", data, 80 + 24 * p)
        out.append((max(1, w >> p), max(1, h >> p), data[offset:offset + length]))
    return out


def _decode_rg(rg8: np.ndarray) -> np.ndarray:
    from bakekit.encode import decode_vectors

    return decode_vectors(rg8.astype(np.float64) / 255.0)


def _bc5_decode(raw: bytes, w: int, h: int) -> np.ndarray:
    import texture2ddecoder as t2d

    bw, bh = -(-w // 4) * 4, -(-h // 4) * 4
    return np.frombuffer(t2d.decode_bc5(raw, bw, bh), np.uint8).reshape(bh, bw, 4)[:h, :w, [2, 1]]


def run(quick: bool = False) -> list[dict]:
    from bakekit import mips
    from bakekit.encode import angular_error_deg, encode_vectors, quantise
    from bakekit.height import height_to_normals
    from bakekit.io.images import write_image

    size = 512 if quick else 4096
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        field, strength = bench_field(size)
        write_image(d / "h.png", field, depth="16")
        levels = mips.mip_count(size, size)
        for fmt, target in (("rg8", "<= 1.0 s"), ("bc5", "<= 1.5 s")):
            wall = min(whole_process(["normal", d / "h.png", "-o", d / f"{fmt}.ktx2", "--strength", repr(strength),
                                      "--mips", "--texture-format", fmt])[0] for _ in range(1 if quick else 3))
            rows.append({"suite": "mips", "method": f"normal --mips {fmt} KTX2, whole process", "size": size,
                         "compute_s": wall, "encode_s": None, "mpix": size * size / 1e6, "error": None,
                         "error_unit": "", "levels": levels, "target": target})
        ref = ktx2_levels(d / "rg8.ktx2")
        got = ktx2_levels(d / "bc5.ktx2")
        added = []
        for (w, h, raw8), (_, _, raw5) in zip(ref, got):
            n8 = _decode_rg(np.frombuffer(raw8, np.uint8).reshape(h, w, 2))
            added.append(angular_error_deg(_decode_rg(_bc5_decode(raw5, w, h)), n8).ravel())
        for label, err in (("level 0", added[0]), ("all levels", np.concatenate(added))):
            rows.append({"suite": "mips", "method": f"BC5 (quicktex) added over 8-bit, {label}", "size": size,
                         "compute_s": None, "encode_s": None, "mpix": size * size / 1e6, "error": float(err.mean()),
                         "error_unit": "deg mean", "mean_deg": float(err.mean()),
                         "p99_deg": float(np.percentile(err, 99)), "levels": levels, "target": "<= 0.5 deg mean"})

        # the encoders alone on level 0, with their added error
        n = height_to_normals(field, strength=strength)
        rgba = np.zeros((size, size, 4), np.uint8)
        rgba[..., :2] = quantise(encode_vectors(n[..., :2]), "8")
        rgba[..., 3] = 255
        n8 = _decode_rg(rgba[..., :2])
        import etcpak
        from quicktex import RawTexture
        from quicktex.s3tc.bc5 import BC5Encoder

        encoders = (("etcpak", lambda: bytes(etcpak.compress_bc5(rgba.tobytes(), size, size))),
                    ("quicktex", lambda: bytes(BC5Encoder(0, 1).encode(RawTexture.frombytes(rgba.tobytes(), size,
                                                                                           size)))))
        for name, encode in encoders:
            t0 = time.perf_counter()
            blocks = encode()
            dt = time.perf_counter() - t0
            err = angular_error_deg(_decode_rg(_bc5_decode(blocks, size, size)), n8)
            rows.append({"suite": "mips", "method": f"BC5 encoder {name}, level 0", "size": size, "compute_s": dt,
                         "encode_s": None, "mpix": size * size / 1e6, "error": float(err.mean()),
                         "error_unit": "deg mean added over 8-bit", "mean_deg": float(err.mean()),
                         "p99_deg": float(np.percentile(err, 99))})

        # what the roughness folds in, against the footprints' true spread
        chain = mips.normal_mips(n, levels=min(7, levels), assume_unit=True)
        n0 = chain.normals[0].astype(np.float64)
        for k in range(1, len(chain.normals)):
            f = 1 << k
            s = size // f
            blocks = n0.reshape(s, f, s, f, 3)
            mean_dir = chain.normals[k].astype(np.float64)[:, None, :, None, :]
            true_spread = float((np.arccos(np.clip((blocks * mean_dir).sum(-1), -1, 1)) ** 2).mean())
            vmf = float(mips.added_alpha_squared(chain.mean_length[k]).mean())
            rows.append({"suite": "mips", "method": f"vMF 2/kappa vs true E[theta^2], level {k}", "size": size,
                         "compute_s": None, "encode_s": None, "mpix": None,
                         "error": abs(vmf - true_spread) / true_spread if true_spread else 0.0,
                         "error_unit": "relative", "mean_r": float(chain.mean_length[k].mean()),
                         "vmf_2_over_kappa": vmf, "true_spread": true_spread})
    return rows
