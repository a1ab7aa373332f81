"""Suite ``mips``: GPU-ready normal maps and HDR cube maps (issue 15's targets).

* whole process, ``bakekit normal H -o N.ktx2 --mips --texture-format rg8|bc5`` on a 4096² (quick: 512²)
  16-bit height map of the bench field (a product of sinusoids, 32 cycles across, steepest slope 30 deg):
  targets 1.0 s (rg8) and 1.5 s (bc5). Each run is a fresh process; the rows give the wall time's best,
  median and worst of the runs (``compute_s`` is the best), the child's CPU time (user + system) the same
  way, and the load average, since other sessions share the two cores;
* the angular error BC5 adds over the 8-bit map (level 0 and all levels; mean and p99) for bakekit's own
  encoder (what ``--texture-format bc5`` writes), quicktex and etcpak, each decoded two ways: by the RGTC
  definition (exact interpolation, as hardware does) and by texture2ddecoder (which truncates to 8 bits,
  as Mesa does), with each encoder's speed on level 0: target 0.5 deg mean;
* BC6H for a cube map: the whole process ``bakekit cubemap`` of a panorama into a mipmapped BC6H KTX2
  (256² faces; quick: 64²), and the encoder's error against the half-float source (relative, mean and
  p99; and in half-float steps), with RGBA16F's file size and B10G11R11's error as the peers;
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


def _timed_runs(args: list, repeats: int) -> dict:
    """``repeats`` fresh ``bakekit`` processes: wall and child CPU seconds (user + system), best/median/worst."""
    import os

    from .harness import child_cpu_seconds

    walls, cpus = [], []
    for _ in range(repeats):
        before = child_cpu_seconds()
        wall, _ = whole_process(args)
        cpus.append(child_cpu_seconds() - before)
        walls.append(wall)
    walls.sort()
    cpus.sort()
    return {"compute_s": walls[0], "wall_median_s": walls[len(walls) // 2], "wall_max_s": walls[-1],
            "cpu_min_s": cpus[0], "cpu_median_s": cpus[len(cpus) // 2], "cpu_max_s": cpus[-1], "runs": repeats,
            "load_average": round(os.getloadavg()[0], 2)}


def rgtc2_exact(raw: bytes, w: int, h: int) -> np.ndarray:
    """BC5 blocks decoded by the RGTC definition in exact arithmetic (both palette modes), ``(h, w, 2)`` in
    8-bit units, not rounded."""
    bw, bh = -(-w // 4), -(-h // 4)
    b = np.frombuffer(bytes(raw), np.uint8).reshape(-1, 8).astype(np.int64)
    r0, r1 = b[:, 0].astype(np.float64), b[:, 1].astype(np.float64)
    bits = sum(b[:, 2 + i] << (8 * i) for i in range(6))
    idx = np.stack([(bits >> (3 * i)) & 7 for i in range(16)], 1)
    eight = np.stack([r0, r1] + [((8 - i) * r0 + (i - 1) * r1) / 7 for i in range(2, 8)], 1)
    six = np.stack([r0, r1] + [((6 - i) * r0 + (i - 1) * r1) / 5 for i in range(2, 6)] + [0 * r0, 0 * r0 + 255], 1)
    values = np.take_along_axis(np.where((r0 > r1)[:, None], eight, six), idx, 1)
    return values.reshape(bh, bw, 2, 4, 4).transpose(0, 3, 1, 4, 2).reshape(4 * bh, 4 * bw, 2)[:h, :w]


def bc6h_decode(raw: bytes, w: int, h: int) -> np.ndarray:
    """Mode-11 BC6H_UF16 blocks decoded from the BPTC definition (bit fields read here, vectorised), ``(h, w, 3)
    float32``; a block of another mode raises (bakekit writes mode 11 only)."""
    blocks = np.frombuffer(bytes(raw), "<u8").reshape(-1, 2)
    low, high = blocks[:, 0].astype(object), blocks[:, 1].astype(object)
    v = low | (high << 64)

    def field(start, n):
        return np.array([(x >> start) & ((1 << n) - 1) for x in v], dtype=np.int64)

    if (field(0, 5) != 3).any():
        raise ValueError("a BC6H block is not mode 11")

    def unquantise(x):
        return np.where(x == 0, 0, np.where(x == 1023, 0xFFFF, ((x << 16) + 0x8000) >> 10))

    e0 = np.stack([unquantise(field(5 + 10 * c, 10)) for c in range(3)], -1)
    e1 = np.stack([unquantise(field(35 + 10 * c, 10)) for c in range(3)], -1)
    index = np.stack([field(65, 3)] + [field(68 + 4 * (t - 1), 4) for t in range(1, 16)], -1)
    weight = np.array([0, 4, 9, 13, 17, 21, 26, 30, 34, 38, 43, 47, 51, 55, 60, 64])[index][..., None]
    half = ((((64 - weight) * e0[:, None] + weight * e1[:, None] + 32) >> 6) * 31) >> 6  # (N, 16, 3)
    bw, bh = -(-w // 4), -(-h // 4)
    image = half.reshape(bh, bw, 4, 4, 3).transpose(0, 2, 1, 3, 4).reshape(4 * bh, 4 * bw, 3)[:h, :w]
    return np.ascontiguousarray(image.astype(np.uint16)).view(np.float16).astype(np.float32)


def _bc5_rows(size: int, levels: int, field, strength, d: Path, repeats: int) -> list[dict]:
    """BC5's added error per encoder and decoder, and each encoder's speed on level 0."""
    import os

    from bakekit.blockcompress import bc5_encode
    from bakekit.encode import angular_error_deg, decode_vectors

    ref = ktx2_levels(d / "rg8.ktx2")  # the 8-bit levels bakekit wrote (rows bottom first)
    stored = [np.frombuffer(raw, np.uint8).reshape(h, w, 2) for w, h, raw in ref]
    n8 = [_decode_rg(s) for s in stored]
    encoders = {"bakekit": lambda rg: bc5_encode(rg)}
    try:
        import etcpak

        encoders["etcpak"] = lambda rg: etcpak.compress_bc5(_rgba(rg).tobytes(), *_padded_size(rg))
    except ImportError:
        pass
    try:
        from quicktex import RawTexture
        from quicktex.s3tc.bc5 import BC5Encoder

        encoders["quicktex"] = lambda rg: BC5Encoder(0, 1).encode(RawTexture.frombytes(_rgba(rg).tobytes(),
                                                                                         *_padded_size(rg)))
    except ImportError:
        pass
    rows = []
    for name, encode in encoders.items():
        added = {"exact": [], "texture2ddecoder": []}
        for (w, h, _), s, ref8 in zip(ref, stored, n8):
            raw = bytes(encode(s))
            exact = rgtc2_exact(raw, w, h) / 255.0
            added["exact"].append(angular_error_deg(decode_vectors(exact), ref8).ravel())
            added["texture2ddecoder"].append(angular_error_deg(_decode_rg(_bc5_decode(raw, w, h)), ref8).ravel())
        walls, cpus = [], []
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            encode(stored[0])
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        for decoder, errors in added.items():
            for label, err in (("level 0", errors[0]), ("all levels", np.concatenate(errors))):
                rows.append({"suite": "mips", "method": f"BC5 {name} encoder, added over 8-bit, {label}, "
                                                        f"{decoder} decode",
                             "size": size, "compute_s": min(walls) if label == "level 0" else None,
                             "encode_s": None, "mpix": size * size / 1e6, "error": float(err.mean()),
                             "error_unit": "deg mean", "mean_deg": float(err.mean()),
                             "p99_deg": float(np.percentile(err, 99)), "levels": levels,
                             "target": "<= 0.5 deg mean" if name == "bakekit" else "",
                             **({"encoder_mpx_per_s": size * size / 1e6 / min(walls), "cpu_min_s": min(cpus),
                                 "wall_max_s": max(walls), "threads": os.cpu_count()}
                                if label == "level 0" else {})})
    return rows


def _rgba(rg: np.ndarray) -> np.ndarray:
    from bakekit.blockcompress import pad_to_blocks

    p = pad_to_blocks(rg)
    out = np.zeros(p.shape[:2] + (4,), np.uint8)
    out[..., :2] = p
    out[..., 3] = 255
    return out


def _padded_size(rg: np.ndarray) -> tuple[int, int]:
    return -(-rg.shape[1] // 4) * 4, -(-rg.shape[0] // 4) * 4


def _bc6h_rows(quick: bool, d: Path, repeats: int) -> list[dict]:
    """A panorama to a mipmapped BC6H cube map, whole process; the encoder's error against the half source."""
    from bakekit.bakes.cubemap import read_cube
    from bakekit.blockcompress import bc6h_encode
    from bakekit.texformats import pack_b10g11r11, unpack_b10g11r11

    from .cubemap import analytic_panorama

    from bakekit.io.images import write_image

    n = 64 if quick else 256
    write_image(d / "env.exr", analytic_panorama(2 * n, 4 * n).astype(np.float32), depth="float")
    rows = []
    for fmt in ("bc6h", "rgba16f"):
        out = d / f"cube-{fmt}.ktx2"
        timing = _timed_runs(["cubemap", d / "env.exr", "-o", out, "--size", n, "--mips", "--texture-format", fmt],
                             repeats)
        rows.append({"suite": "mips", "method": f"cubemap --mips {fmt} KTX2 ({n}² faces), whole process",
                     "size": n, "encode_s": None, "mpix": 6 * n * n / 1e6, "error": None, "error_unit": "",
                     "bytes": out.stat().st_size, **timing})
    whole_process(["cubemap", d / "env.exr", "-o", d / "faces", "--size", n])
    faces = read_cube(d / "faces").astype(np.float32)  # (6, n, n, 3): the level-0 radiance
    source = faces.astype(np.float16).astype(np.float32)
    t0, c0 = time.perf_counter(), time.process_time()
    decoded = np.stack([bc6h_decode(bc6h_encode(f), n, n) for f in faces])
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    for name, got in (("BC6H (bakekit, mode 11)", decoded),
                      ("B10G11R11 (peer)", unpack_b10g11r11(pack_b10g11r11(faces)).astype(np.float32))):
        rel = np.abs(got - source) / np.maximum(source, 2.0 ** -14)
        steps = np.abs(got.astype(np.float16).view(np.uint16).astype(np.int64)
                       - source.astype(np.float16).view(np.uint16).astype(np.int64))
        rows.append({"suite": "mips", "method": f"{name} against the half-float source, level 0", "size": n,
                     "compute_s": wall if name.startswith("BC6H") else None, "encode_s": None,
                     "mpix": 6 * n * n / 1e6, "error": float(rel.mean()), "error_unit": "relative mean",
                     "p99_relative": float(np.percentile(rel, 99)), "max_relative": float(rel.max()),
                     "mean_half_steps": float(steps.mean()), "p99_half_steps": float(np.percentile(steps, 99)),
                     **({"cpu_s": cpu} if name.startswith("BC6H") else {})})
    return rows


def run(quick: bool = False) -> list[dict]:
    from bakekit import mips
    from bakekit.height import height_to_normals
    from bakekit.io.images import write_image

    size = 512 if quick else 4096
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        field, strength = bench_field(size)
        write_image(d / "h.png", field, depth="16")
        levels = mips.mip_count(size, size)
        repeats = 1 if quick else 5
        for fmt, target in (("rg8", "<= 1.0 s"), ("bc5", "<= 1.5 s")):
            timing = _timed_runs(["normal", d / "h.png", "-o", d / f"{fmt}.ktx2", "--strength", repr(strength),
                                  "--mips", "--texture-format", fmt], repeats)
            rows.append({"suite": "mips", "method": f"normal --mips {fmt} KTX2, whole process", "size": size,
                         "encode_s": None, "mpix": size * size / 1e6, "error": None,
                         "error_unit": "", "levels": levels, "target": target, **timing})
        rows += _bc5_rows(size, levels, field, strength, d, 1 if quick else 3)
        rows += _bc6h_rows(quick, d, repeats)
        n = height_to_normals(field, strength=strength)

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
