"""``bakekit ibl``: a source environment to a folder of prefiltered image-based lighting (CONVENTIONS.md §8).

Reads SOURCE as ``bakekit cubemap`` does (:func:`bakekit.bakes.cubemap.load_source`: panoramas, crosses, strips,
OpenEXR cubes, folders of faces; HDR end to end), computes the specular chain, the irradiance cube, the SH
coefficients and the DFG LUT (:mod:`bakekit.ibl`, :mod:`bakekit.sh`, :mod:`bakekit.dfg`) and publishes the
folder DIR as a whole through the one publish step (:mod:`bakekit.io.publish`): everything is written into a
staged folder beside DIR, which then replaces DIR in one swap, so a reader never sees a half-written set and a
failed or interrupted bake leaves DIR as it was.

DIR holds::

    ibl.json                         the manifest (format "bakekit-ibl", version 1)
    specular/<k>/posx.exr ... negz   level k, GL order +X -X +Y -Y +Z -Z (or specular/<k>.exr, an OpenEXR cube)
    irradiance/posx.exr ... negz     E(n)/pi (or irradiance.exr)
    dfg.exr | dfg.png                the DFG LUT (half/float EXR or 16-bit PNG, never 8-bit)
"""
from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np

from .. import cubemap as cm
from .. import dfg, ibl, sh
from ..conventions import CUBE_FACE_NAMES, CUBE_FACES
from ..encode import HALF_MAX
from ..errors import OptionError
from ..io.envmaps import FACE_EXTENSIONS, READ_EXTENSIONS, write_exr_envmap
from ..io.paths import write_bytes_atomic
from ..io.publish import check_output_folder, current, publishes
from ..progress import report
from ..summary import BakeSummary
from .cubemap import load_source

MANIFEST = "ibl.json"
FACE_FORMATS = ("exr", "hdr")
LUT_FORMATS = ("exr", "png")


def _check_choice(value, valid, option):
    if value not in valid:
        raise OptionError(f"unknown value {value!r}; valid: {', '.join(valid)}", option)


@publishes
def bake_ibl(
    source: str | os.PathLike,
    output: str | os.PathLike,
    *,
    source_kind: str | None = None,
    size: int = 256,
    min_size: int = 8,
    irradiance_size: int = 32,
    lut_size: int = 128,
    roughness_map: str = "gltf",
    method: str = "auto",
    lut_kind: str = "single",
    face_format: str = "exr",
    depth: str | None = None,
    compression: str | None = None,
    lut_format: str = "exr",
    exr_cube: bool = False,
    edge_fixup: str = "none",
    pano_convention: str = "openexr",
    yaw_deg: float = 0.0,
    linear: bool = False,
    max_pixels: int | None = None,
    threads: int | None = None,
    progress=None,
) -> BakeSummary:
    """Read ``source``, prefilter it, publish the folder ``output``; return the :class:`BakeSummary`.

    Options are checked before anything is read: :class:`OptionError` names the option.
    """
    from ..io.images import resolve_output_format, write_image
    from ..parallel import available_cpus, map_blocks

    summary = BakeSummary("ibl")
    _check_choice(roughness_map, ibl.ROUGHNESS_MAPS, "roughness_map")
    _check_choice(method, ibl.METHODS, "method")
    _check_choice(lut_kind, dfg.LUT_KINDS, "lut_kind")
    _check_choice(face_format, FACE_FORMATS, "face_format")
    _check_choice(lut_format, LUT_FORMATS, "lut_format")
    _check_choice(edge_fixup, ibl.EDGE_FIXUPS, "edge_fixup")
    for value, option in ((size, "size"), (min_size, "min_size"), (irradiance_size, "irradiance_size"),
                          (lut_size, "lut_size")):
        if int(value) < 1:
            raise OptionError(f"must be at least 1, not {value}", option)
    if min_size > size:
        raise OptionError(f"{min_size} is larger than `size` {size}", "min_size")
    if edge_fixup == "warp" and min(min_size, irradiance_size) < 2:
        raise OptionError("the warp fixup needs faces of at least 2 texels", "edge_fixup")
    if exr_cube and face_format != "exr":
        raise OptionError("`exr_cube` writes OpenEXR cubes; it cannot go with `face_format` hdr", "exr_cube")
    if not math.isfinite(yaw_deg):
        raise OptionError(f"{yaw_deg!r} is not finite", "yaw_deg")
    face_ext = FACE_EXTENSIONS[face_format]
    _, face_depth, face_comp = resolve_output_format(f"face{face_ext}", depth or ("half" if face_format == "exr"
                                                                                  else "float"), compression)
    if lut_format == "png":
        _, lut_depth, lut_comp = resolve_output_format("dfg.png", "16", None)
    else:
        _, lut_depth, lut_comp = resolve_output_format("dfg.exr", face_depth if face_format == "exr" else "half",
                                                       compression)
    out = Path(output)
    if out.suffix.lower() in READ_EXTENSIONS:
        raise OptionError(f"{out}: bakekit ibl writes a folder; name a folder, not an image file", "output")

    with summary.timer("read"):
        src = load_source(source, kind=source_kind, linear=linear, convention=pano_convention, yaw_deg=yaw_deg,
                             max_pixels=max_pixels)
    for q in src.inputs:
        summary.add_input(q)
    if src.guessed and src.kind != "faces":
        summary.note(f"{source}: read as {src.kind}, guessed from its shape (say `source_kind` to choose)")
    for what, count in src.counts.items():
        if count:
            label = {"nan": "NaN values set to 0", "inf": "infinite values set to 65504 (+inf) or 0 (-inf)",
                     "over_half": "values above 65504 (the largest half) set to 65504",
                     "negative": "negative values set to 0"}[what]
            summary.warn(f"{source}: {count} {label}")
    check_output_folder(out, MANIFEST, summary.inputs)  # a new folder or an earlier ibl output, never a source's
    env = src.env
    if face_format == "hdr" and env.channels != 3:
        raise OptionError(f"Radiance HDR faces store 3 channels; the source has {env.channels}", "face_format")
    supported = env.default_face_size()
    if size > 2 * supported:
        summary.warn(f"level 0 of {size} upsamples a source that supports about {supported} (`size`)")

    sizes = ibl.chain_sizes(size, min_size)
    roughness = ibl.level_roughness(len(sizes), roughness_map)
    workers = threads or available_cpus()
    summary.choices.update({"from": src.kind, "method": method, "roughness_map": roughness_map,
                            "lut_kind": lut_kind, "edge_fixup": edge_fixup, "pano_convention": pano_convention,
                            "yaw_deg": yaw_deg, "depth": face_depth})
    level_seconds = []

    # --- compute ------------------------------------------------------------------------------------
    with summary.timer("compute"):
        start = time.perf_counter()
        exact_copy = env.kind == "cube" and env.yaw_deg == 0.0 and env.pixels.shape[1] == size
        base = env.pixels if exact_copy else cm.environment_to_faces(env, size, "area", threads=workers)
        if edge_fixup == "warp":
            level0 = env.sample(ibl.cube_directions(size, "warp"), "bilinear").astype(np.float32)
        else:
            level0 = base
        level_seconds.append(time.perf_counter() - start)
        source_texels = ibl.source_texels(env)
        pyramid = ibl.build_pyramid(base) if method == "auto" else None
        levels = [ibl.SpecularLevel(size, 0.0, 0.0, np.asarray(level0, dtype=np.float32), "environment")]
        for n, r in zip(sizes[1:], roughness[1:]):
            start = time.perf_counter()
            levels += ibl.prefilter_specular(base, [n], [float(r)], method=method, source=source_texels,
                                             edge_fixup=edge_fixup, pyramid=pyramid, threads=workers)
            level_seconds.append(time.perf_counter() - start)
            report(progress, 0.8 * len(levels) / len(sizes))
        start = time.perf_counter()
        irradiance = ibl.irradiance_cube(base, irradiance_size, method=method, source=source_texels,
                                         edge_fixup=edge_fixup, pyramid=pyramid, threads=workers)
        irradiance_seconds = time.perf_counter() - start
        start = time.perf_counter()
        colour = slice(0, 3) if env.channels >= 3 else slice(0, env.channels)
        d, omega, radiance = source_texels
        sh_radiance = sh.project(d, omega, radiance[:, colour])
        sh_irradiance = sh.irradiance_coefficients(sh_radiance)
        sh_seconds = time.perf_counter() - start
        start = time.perf_counter()
        lut = dfg.dfg_lut(lut_size, lut_kind, threads=workers)
        lut_seconds = time.perf_counter() - start
        report(progress, 0.9)
    summary.stats.update({
        "levels": [{"size": lv.size, "perceptual_roughness": lv.roughness, "method": lv.method,
                    "seconds": round(s, 4)} for lv, s in zip(levels, level_seconds)],
        "irradiance_seconds": round(irradiance_seconds, 4), "sh_seconds": round(sh_seconds, 4),
        "lut_seconds": round(lut_seconds, 4), "channels": env.channels,
        "source_texels": int(omega.shape[0]),
    })
    if face_depth == "half" and (any(float(lv.faces.max(initial=0.0)) > HALF_MAX for lv in levels)):
        summary.warn("values above 65504 clamped to the largest half (say `depth` float to keep them)")

    # --- write the set: the folder is staged by the publish step and swapped in whole --------------
    with summary.timer("write"):
        current().folder(out, marker=MANIFEST)
        jobs = []  # (relative path, writer)

        def face_jobs(folder: str, faces: np.ndarray):
            if exr_cube:
                rel = f"{folder}.exr"
                jobs.append((rel, lambda p, faces=faces: write_exr_envmap(
                    p, cm.faces_to_exr_cube(np.clip(faces, 0.0, HALF_MAX) if face_depth == "half" else faces),
                    "cube", face_depth, face_comp)))
                return {"cube": rel}
            files = []
            for k, stem in enumerate(CUBE_FACE_NAMES):
                rel = f"{folder}/{stem}{face_ext}"
                files.append(rel)
                face = faces[k]
                if face_depth == "half":
                    face = np.clip(face, 0.0, HALF_MAX)
                jobs.append((rel, lambda p, face=face: write_image(p, face, depth=face_depth,
                                                                     compression=face_comp, colorspace="linear")))
            return {"faces": files}

        level_entries = []
        for k, lv in enumerate(levels):
            entry = {"level": k, "size": lv.size, "perceptual_roughness": round(lv.roughness, 9),
                     "alpha": round(lv.alpha, 9), "method": lv.method}
            entry.update(face_jobs(f"specular/{k}", lv.faces))
            level_entries.append(entry)
        irradiance_entry = {"size": irradiance_size, "stores": "E(n)/pi, the radiance a white Lambert "
                                                               "surface reflects (a constant L reads L)"}
        irradiance_entry.update(face_jobs("irradiance", irradiance))
        lut_file = f"dfg{'.png' if lut_format == 'png' else '.exr'}"
        lut_pixels = lut if lut_format == "exr" else np.concatenate(
            [lut, np.zeros(lut.shape[:2] + (1,), np.float32)], axis=-1)  # PNG: R, G and an empty B
        jobs.append((lut_file, lambda p: write_image(p, lut_pixels, depth=lut_depth, compression=lut_comp,
                                                     colorspace="data")))

        def run(rel, writer):
            return rel, writer(out / rel)

        written = map_blocks(run, jobs, threads=workers)
        manifest = manifest_dict(level_entries, irradiance_entry, sh_radiance, sh_irradiance,
                                 {"file": lut_file, "size": lut_size, "kind": lut_kind, "depth": lut_depth},
                                 {"roughness_map": roughness_map, "method": method, "edge_fixup": edge_fixup,
                                  "source": src.kind, "pano_convention": pano_convention, "yaw_deg": yaw_deg,
                                  "depth": face_depth, "format": face_format + (" (OpenEXR cubes)" if exr_cube
                                                                                else "")})
        data = (json.dumps(manifest, indent=2) + "\n").encode()
        write_bytes_atomic(out / MANIFEST, data)
        report(progress, 1.0)
    for rel, info in written:
        info = dict(info)
        info["path"] = str(out / rel)
        summary.outputs.append(info)
    summary.outputs.append({"path": str(out / MANIFEST), "bytes": len(data)})
    return summary


def manifest_dict(levels: list[dict], irradiance: dict, sh_radiance: np.ndarray, sh_irradiance: np.ndarray,
                  lut: dict, choices: dict) -> dict:
    """``ibl.json``: what each file is and every convention a consumer needs (CONVENTIONS.md §4, §8)."""
    lut = dict(lut)
    lut.update({
        "channels": (["A (scale of F0)", "B (bias)"] if lut["kind"] == "single"
                     else ["B (Fc-weighted, Filament's DFG.x)", "A + B (Filament's DFG.y)"]),
        "use": ("specular = prefiltered * (F0 * R + G)" if lut["kind"] == "single"
                else "specular = prefiltered * mix(R, G, F0) * (1 + F0 * (1/G - 1))"),
        "columns": "column i <-> NoV = (i + 0.5)/N",
        "rows": "row j (row 0 first in the file) <-> perceptual roughness (j + 0.5)/N",
        "model": "GGX D, height-correlated Smith visibility, Schlick Fc = (1 - v.h)^5, single scattering",
    })
    return {
        "format": "bakekit-ibl",
        "version": 1,
        "specular": {
            "distribution": "ggx",
            "alpha": "perceptual_roughness^2",
            "roughness_map": choices["roughness_map"],
            "lod": ("lod = r * (levels - 1)" if choices["roughness_map"] == "gltf"
                    else "lod = r * (2 - r) * (levels - 1) (cmgen)"),
            "prefiltered": "P(R) = int L(l) D(h) (R.l)+ dl / int D(h) (R.l)+ dl, N = V = R",
            "levels": levels,
        },
        "irradiance": irradiance,
        "sh": {
            "bands": 3,
            "order": [list(lm) for lm in sh.SH_ORDER],
            "basis": "real orthonormal, GL world frame (y up): Y00 = 0.282095, Y1-1 = 0.488603 y, Y10 = 0.488603 z, "
                     "Y11 = 0.488603 x, Y2-2 = 1.092548 xy, Y2-1 = 1.092548 yz, Y20 = 0.315392 (3z^2 - 1), "
                     "Y21 = 1.092548 xz, Y22 = 0.546274 (x^2 - y^2)",
            "radiance": [[float(v) for v in row] for row in sh_radiance],
            "irradiance": [[float(v) for v in row] for row in sh_irradiance],
            "irradiance_constants": {"A0": math.pi, "A1": 2.0 * math.pi / 3.0, "A2": math.pi / 4.0},
            "irradiance_is": "E(n) = sum A_l L_lm Y_lm(n) (irradiance; divide by pi for what the irradiance "
                             "cube stores)",
        },
        "lut": lut,
        "conventions": {
            "table": "OpenGL 4.6 core, section 8.13, Table 8.19; face order +X -X +Y -Y +Z -Z",
            "targets": [f.target for f in CUBE_FACES],
            "texel_centres": ("s = i/(N - 1), t = j/(N - 1) (warp edge fixup: edge texels on the edges)"
                              if choices["edge_fixup"] == "warp" else "s = (i + 0.5)/N, t = (j + 0.5)/N"),
            "rows": "row 0 of each face file is t = 0: upload it first, no flip",
            "seamless": ("made for GL_TEXTURE_CUBE_MAP_SEAMLESS" if choices["edge_fixup"] == "none" else
                         "edge texels of adjacent faces are equal: continuous without GL_TEXTURE_CUBE_MAP_SEAMLESS"),
            "exr_cube": "OpenEXR envmap=cube: six faces stacked, +X first, OpenEXR's own face orientation",
            "world": "y up, right-handed",
            "transfer": "linear radiance",
            **choices,
        },
    }
