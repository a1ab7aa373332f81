"""``bakekit compare`` file to file: read two images or cube-map folders, measure them (:mod:`bakekit.compare`),
write the heat map and the verdict."""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ..compare import (
    COVERAGE_FULL, IMAGE_THRESHOLDS, KINDS, MASK_THRESHOLD, NORMAL_THRESHOLDS, Raster, THRESHOLDS,
    _heatmap_scale, _sides, angle_stats, check_thresholds, heatmap_colours, image_difference, image_stats,
    looks_like_normal_map, normal_angle_map,
)
from ..conventions import CUBE_FACE_NAMES
from ..errors import InputError, OptionError
from ..io.envmaps import cube_face_paths
from ..io.images import DEFAULT_MAX_PIXELS, read_image, write_image
from ..io.paths import check_outputs
from ..progress import report
from ..summary import BakeSummary
from ..io.publish import publishes
from ..parallel import map_blocks


def read_raster(path: str | os.PathLike, max_pixels: int = DEFAULT_MAX_PIXELS) -> Raster:
    """Read ``path`` keeping 8- and 16-bit samples as integers and half as float16 (everything else float32).

    :func:`bakekit.io.images.read_image` with ``native=True``: the same checks (missing, empty, truncated,
    unreadable, a header over ``max_pixels`` refused before allocating), in the type the file stores:
    comparing two 4096^2 PNGs this way reads each twice as fast and in a quarter of the memory.
    """
    image = read_image(path, max_pixels=max_pixels, native=True)
    return Raster(image.pixels, image.depth, image.channel_names, image.path)


def _read_pair(path_a, path_b, max_pixels) -> tuple[Raster, Raster]:
    # PNG and EXR decoding release the GIL: read both at once, on the one pool
    a, b = map_blocks(read_raster, [(path_a, max_pixels), (path_b, max_pixels)], threads=2)
    return a, b


def load_keep_mask(mask=None, coverage=None, shape=None, max_pixels=DEFAULT_MAX_PIXELS) -> tuple[np.ndarray | None, list[str]]:
    """The texels to count ``(H, W) bool`` (None: all) from a ``mask`` and/or a ``coverage`` image.

    ``mask``: first channel >= 0.5. ``coverage``: first channel = 1 (fully covered, not padding nor a
    partly covered edge texel). Both: their intersection. Each must be ``shape``'s size.
    """
    keep = None
    inputs = []
    for path, option, threshold in ((mask, "mask", MASK_THRESHOLD), (coverage, "coverage", COVERAGE_FULL)):
        if path is None:
            continue
        r = read_raster(path, max_pixels)
        h, w, _ = r.shape
        if (h, w) != tuple(shape[:2]):
            raise InputError(f"{r.path} ({option}) is {w}x{h}, the images are {shape[1]}x{shape[0]}: sizes differ")
        first = r.pixels[..., 0]
        limit = threshold if not r.is_integer else math.ceil(threshold * (1 / r.scale) - 1e-9)
        k = first >= limit
        keep = k if keep is None else keep & k
        inputs.append(str(path))
    if keep is not None and not keep.any():
        raise InputError(f"{', '.join(inputs)}: the mask keeps no texels")
    return keep, inputs


@publishes
def compare_paths(
    path_a: str | os.PathLike,
    path_b: str | os.PathLike,
    *,
    kind: str = "auto",
    signed=None,
    y_down=None,
    channels: str = "auto",
    mask: str | os.PathLike | None = None,
    coverage: str | os.PathLike | None = None,
    heatmap: str | os.PathLike | None = None,
    heatmap_scale: float | None = None,
    thresholds: dict | None = None,
    max_pixels: int = DEFAULT_MAX_PIXELS,
    progress=None,
) -> BakeSummary:
    """Compare ``path_a`` (the reference) with ``path_b``; return a summary with the figures in ``stats``.

    ``kind``: ``normal``, ``image``, ``cube`` (two folders) or ``auto``: folders are cube maps; files
    are normal maps when :func:`looks_like_normal_map` says so for both, else images. ``signed`` and
    ``y_down``: ``None``, ``"both"``, ``"a"`` or ``"b"``. ``thresholds``: keys of :data:`THRESHOLDS`.
    ``heatmap``: write where the files differ (angle or largest absolute difference on
    :data:`HEATMAP_RAMP`, 0 to ``heatmap_scale``, default the tightest threshold given or the maximum),
    as an 8-bit sRGB PNG; for cube maps a strip of the six faces +X -X +Y -Y +Z -Z.
    """
    if kind not in KINDS:
        raise OptionError(f"unknown kind {kind!r}; valid: {', '.join(KINDS)}", "kind")
    thresholds = {k: v for k, v in (thresholds or {}).items() if v is not None}
    for key in thresholds:
        if key not in THRESHOLDS:
            raise OptionError(f"unknown threshold {key!r}; valid: {', '.join(THRESHOLDS)}")
    signed_ab = _sides(signed, "signed")
    y_down_ab = _sides(y_down, "y_down")
    if heatmap_scale is not None and not heatmap_scale > 0:
        raise OptionError("must be greater than 0", "heatmap_scale")
    from ..udim import has_token

    if has_token(path_a) or has_token(path_b):
        return _compare_udim(path_a, path_b, kind=kind, signed=signed, y_down=y_down, channels=channels, mask=mask,
                             coverage=coverage, heatmap=heatmap, heatmap_scale=heatmap_scale, thresholds=thresholds,
                             max_pixels=max_pixels, progress=progress)
    summary = BakeSummary("compare")
    a_dir, b_dir = Path(path_a).is_dir(), Path(path_b).is_dir()
    if kind == "cube" or (a_dir and b_dir):
        if not (a_dir and b_dir):
            which = path_a if not a_dir else path_b
            raise InputError(f"{which}: not a folder; `kind` cube compares two folders of six faces")
        for option, given in (("mask", mask), ("coverage", coverage)):
            if given is not None:  # never silently ignored: faces have no one mask
                raise OptionError(f"{given}: a mask applies to two image files; cube folders are compared face by "
                                  f"face without one", option)
        face_kind = kind if kind in ("normal", "image") else None  # two folders: `kind` may name the faces' kind
        return _compare_cubes(path_a, path_b, summary, face_kind, signed_ab, y_down_ab, channels, heatmap,
                              heatmap_scale, thresholds, max_pixels, progress)
    if heatmap is not None:
        check_outputs([heatmap], [path_a, path_b, mask, coverage])
        _check_heatmap_format(heatmap)
    with summary.timer("read"):
        a, b = _read_pair(path_a, path_b, max_pixels)
    summary.add_input(path_a)
    summary.add_input(path_b)
    with summary.timer("read"):
        keep, mask_inputs = load_keep_mask(mask, coverage, a.shape, max_pixels)
    for p in mask_inputs:
        summary.add_input(p)
    guessed = kind == "auto"
    kind = _resolve_kind(kind, a, b, signed_ab, thresholds, summary)
    if guessed:
        _check_options_fit(kind, path_a, path_b, a, b, signed_ab, y_down_ab, channels, thresholds)
    with summary.timer("compute"):
        values, stats = _compare_rasters(kind, a, b, keep, signed_ab, y_down_ab, channels, progress,
                                         keep_map=heatmap is not None)
    summary.stats.update(stats)
    _describe(summary, kind, a, b, signed_ab, y_down_ab, mask, coverage)
    if heatmap is not None:
        _write_heatmap(summary, heatmap, [values], None if keep is None else [keep], kind, thresholds, heatmap_scale)
    _verdict(summary, kind, thresholds)
    return summary


def _check_heatmap_format(heatmap) -> None:
    """The heat map is an 8-bit sRGB image: a format that stores 8 bits (PNG, TIFF), said as --heatmap."""
    from ..io.images import resolve_output_format

    try:
        resolve_output_format(heatmap, "8")
    except OptionError:
        raise OptionError(f"{Path(heatmap).name}: the heat map is an 8-bit sRGB image; name a .png or .tif",
                          "heatmap") from None


def _check_options_fit(kind, path_a, path_b, a, b, signed_ab, y_down_ab, channels, thresholds) -> None:
    """Refuse options the guessed kind would ignore: normal-map options on files guessed to be images, and
    image thresholds on two files that decode to unit vectors (say --kind to choose)."""
    pair = f"{Path(path_a).name} and {Path(path_b).name}"
    if kind == "image":
        normal_only = [o for o, on in (("signed", any(signed_ab)), ("y_down", any(y_down_ab)),
                                       ("channels", channels not in ("auto", None))) if on]
        if normal_only and not any(k in IMAGE_THRESHOLDS for k in thresholds):
            raise OptionError(f"applies to normal maps, and {pair} were guessed to be images (not both decode "
                              f"to unit vectors); say `kind` normal to compare them as normal maps", normal_only[0])
        if any(k in IMAGE_THRESHOLDS for k in thresholds) and not any(k in NORMAL_THRESHOLDS for k in thresholds) \
                and looks_like_normal_map(a, signed_ab[0]) and looks_like_normal_map(b, signed_ab[1]):
            option = next(k for k in thresholds if k in IMAGE_THRESHOLDS)
            raise OptionError(f"applies to images, and {pair} are normal maps (both decode to unit vectors); use "
                              f"an angular threshold (`max_mean_deg` ...), or say `kind` image", option)


def _resolve_kind(kind, a, b, signed_ab, thresholds, summary) -> str:
    if kind != "auto":
        return kind
    if any(k in NORMAL_THRESHOLDS for k in thresholds) and not any(k in IMAGE_THRESHOLDS for k in thresholds):
        guess, why = "normal", "an angular threshold was given"
    elif any(k in IMAGE_THRESHOLDS for k in thresholds) and not any(k in NORMAL_THRESHOLDS for k in thresholds):
        guess, why = "image", "an image threshold was given"
    elif looks_like_normal_map(a, signed_ab[0]) and looks_like_normal_map(b, signed_ab[1]):
        guess, why = "normal", "both decode to unit vectors"
    else:
        guess, why = "image", "not both decode to unit vectors"
    summary.choices["kind_guess"] = f"{guess} ({why})"
    return guess


def _compare_rasters(kind, a, b, keep, signed_ab, y_down_ab, channels, progress,
                     keep_map: bool = True) -> tuple[np.ndarray | None, dict]:
    if kind == "normal":
        err, notes = normal_angle_map(a, b, signed=signed_ab, y_down=y_down_ab, channels=channels,
                                      progress=progress)
        stats = angle_stats(err, keep, notes.pop("_sums"), overwrite=not keep_map)
        if not keep_map:
            err = None
        stats.update(notes)
        return err, stats
    diff, sums = image_difference(a, b, progress)
    return diff, image_stats(a, b, diff, sums, keep)


def _describe(summary, kind, a, b, signed_ab, y_down_ab, mask, coverage) -> None:
    h, w, _ = a.shape
    summary.choices.update({
        "kind": kind,
        "size": f"{w}x{h}",
        "depth_a": a.depth,
        "depth_b": b.depth,
        "channels_a_count": a.shape[2],
        "channels_b_count": b.shape[2],
    })
    if kind == "normal":
        summary.choices["signed"] = _side_text(signed_ab)
        summary.choices["y_down"] = _side_text(y_down_ab)
    if mask is not None:
        summary.choices["mask"] = f"{mask} (first channel >= {MASK_THRESHOLD})"
    if coverage is not None:
        summary.choices["coverage"] = f"{coverage} (first channel = 1)"


def _side_text(ab) -> str:
    return {(False, False): "none", (True, True): "both", (True, False): "a", (False, True): "b"}[tuple(ab)]


def _write_heatmap(summary, path, value_maps, keeps, kind, thresholds, scale) -> None:
    measure = "deg" if kind == "normal" else "abs"
    scale = _heatmap_scale(summary.stats, measure, thresholds, scale)
    keeps = keeps or [None] * len(value_maps)
    with summary.timer("heatmap"):
        colours = np.concatenate([heatmap_colours(v, scale, k) for v, k in zip(value_maps, keeps)], axis=1)
        out = write_image(path, colours, depth="8", colorspace="srgb")
    summary.outputs.append(out)
    unit = "angular error, degrees" if measure == "deg" else "largest absolute channel difference"
    summary.stats["heatmap_scale"] = {"min": 0.0, "max": scale, "unit": unit,
                                      "ramp": "black-purple-red-orange-pale yellow; grey: not counted"}


def _compare_udim(path_a, path_b, *, heatmap, mask, coverage, thresholds, **options) -> BakeSummary:
    """UDIM tile sets (``normal.<UDIM>.png`` in both arguments): the same tiles on both sides, each pair
    compared as :func:`compare_paths` does; ``mask``, ``coverage`` and ``heatmap`` take the token too (or
    apply to every tile). Every figure in ``stats`` is the worst tile's (texel counts are summed);
    ``stats["tiles"]`` has each tile's; the verdict fails when any tile fails, its failures prefixed with the
    tile."""
    from ..udim import TOKEN, has_token, tile_path, tiles_in

    if not (has_token(path_a) and has_token(path_b)):
        raise OptionError(f"compare UDIM tile sets with the {TOKEN} token in both arguments ({path_a}, {path_b})")
    if heatmap is not None and not has_token(heatmap):
        raise OptionError(f"{heatmap}: comparing UDIM tiles writes one heatmap per tile: put {TOKEN} in its name",
                          "heatmap")

    def listed(pattern) -> dict[int, str]:
        folder = Path(pattern).parent
        names = [str(folder / n) for n in os.listdir(folder)] if folder.is_dir() else []
        return tiles_in(names, pattern)

    tiles_a, tiles_b = listed(path_a), listed(path_b)
    if not tiles_a:
        raise InputError(f"{path_a}: no UDIM tile matches")
    if set(tiles_a) != set(tiles_b):
        only_a = sorted(set(tiles_a) - set(tiles_b))
        only_b = sorted(set(tiles_b) - set(tiles_a))
        raise InputError(f"the tile sets differ: only in {path_a}: {only_a or 'none'}; only in {path_b}: "
                         f"{only_b or 'none'}")
    summary = BakeSummary("compare")
    per_tile, failures = {}, []
    for tile in tiles_a:
        def at(path):
            return None if path is None else tile_path(path, tile) if has_token(path) else path

        one = compare_paths(tiles_a[tile], tiles_b[tile], heatmap=at(heatmap), mask=at(mask), coverage=at(coverage),
                            thresholds=thresholds, **options)
        per_tile[tile] = one.stats
        failures += [f"tile {tile}: {f}" for f in one.stats.get("failures", [])]
        for k in one.inputs:
            summary.add_input(k)
        summary.outputs += one.outputs
        summary.choices.update(one.choices)
        summary.warnings += [w for w in one.warnings if w not in summary.warnings]
    for key in per_tile[next(iter(per_tile))]:  # counts add up; PSNR's worst is its least; the rest their most
        values = [s.get(key) for s in per_tile.values()]
        numbers = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
        if key == "psnr_db":
            summary.stats[key] = min(numbers) if numbers else None
        elif numbers and len(numbers) == len(values):
            summary.stats[key] = sum(numbers) if key in ("texels", "pixels") else max(numbers)
    summary.stats["tiles"] = {str(t): s for t, s in per_tile.items()}
    if thresholds:
        summary.stats["verdict"] = "fail" if failures else "pass"
        summary.stats["failures"] = failures
    summary.choices["udim_tiles"] = list(tiles_a)
    return summary


def _verdict(summary, kind, thresholds) -> None:
    if not thresholds:
        return
    failures = check_thresholds(summary.stats, thresholds, kind)
    summary.stats["verdict"] = "fail" if failures else "pass"
    summary.stats["failures"] = failures


def _compare_cubes(path_a, path_b, summary, face_kind, signed_ab, y_down_ab, channels, heatmap, heatmap_scale,
                   thresholds, max_pixels, progress) -> BakeSummary:
    """Two cube folders, face by face. ``face_kind``: ``normal`` or ``image``, or None to guess it from the +X
    faces (and then refuse options the guess would ignore, as for two files)."""
    files_a, _ = cube_face_paths(path_a)
    files_b, _ = cube_face_paths(path_b)
    if heatmap is not None:
        check_outputs([heatmap], files_a + files_b)
        _check_heatmap_format(heatmap)
    faces = {}
    value_maps = []
    stats_all: list[tuple[Raster, Raster, np.ndarray, dict]] = []
    for i, (fa, fb) in enumerate(zip(files_a, files_b)):
        with summary.timer("read"):
            a, b = _read_pair(fa, fb, max_pixels)
        summary.add_input(fa)
        summary.add_input(fb)
        if i == 0:
            if face_kind is None:
                face_kind = _resolve_kind("auto", a, b, signed_ab, thresholds, summary)
                _check_options_fit(face_kind, path_a, path_b, a, b, signed_ab, y_down_ab, channels, thresholds)
            summary.choices["face_kind"] = face_kind
        elif (a.shape[:2] != stats_all[0][0].shape[:2]) or (b.shape[:2] != stats_all[0][1].shape[:2]):
            raise InputError(f"{fa} or {fb}: face size differs from the +X face")
        sub = (lambda f: report(progress, (i + f) / 6)) if progress else None
        with summary.timer("compute"):
            try:
                values, stats = _compare_rasters(face_kind, a, b, None, signed_ab, y_down_ab, channels, sub)
            except InputError as exc:
                raise InputError(f"face {CUBE_FACE_NAMES[i]}: {exc}") from None
        faces[CUBE_FACE_NAMES[i]] = stats
        value_maps.append(values)
        stats_all.append((a, b, values, stats))
    # whole-cube figures from the per-face maps
    allv = np.concatenate([v.reshape(-1) for v in value_maps])
    if face_kind == "normal":
        whole = angle_stats(allv)
    else:
        n = sum(s["texels"] for *_, s in stats_all)
        c = stats_all[0][0].shape[2]
        sum_d2 = sum(s["rmse"] ** 2 * s["texels"] * c for *_, s in stats_all)
        rmse = math.sqrt(sum_d2 / (n * c))
        peak = max(s["peak"] for *_, s in stats_all)
        rels = [s["rel_error"] for *_, s in stats_all]
        sum_a2 = sum((s["rmse"] ** 2 * s["texels"] * c) / (s["rel_error"] ** 2)
                     for *_, s in stats_all if s["rel_error"])
        whole = {
            "texels": n,
            "max_abs": max(s["max_abs"] for *_, s in stats_all),
            "rmse": round(rmse, 9),
            "psnr_db": None if rmse == 0 else round(20 * math.log10(peak / rmse), 4),
            "rel_error": (0.0 if sum_d2 == 0 else (None if any(r is None for r in rels) or sum_a2 == 0
                                                    else round(math.sqrt(sum_d2 / sum_a2), 9))),
            "peak": peak,
            "nonfinite_samples": sum(s["nonfinite_samples"] for *_, s in stats_all),
        }
    summary.stats.update(whole)
    summary.stats["faces"] = faces
    a0, b0 = stats_all[0][0], stats_all[0][1]
    _describe(summary, face_kind, a0, b0, signed_ab, y_down_ab, None, None)
    summary.choices["kind"] = "cube"
    summary.choices["face_order"] = " ".join(CUBE_FACE_NAMES)
    if heatmap is not None:
        _write_heatmap(summary, heatmap, value_maps, None, face_kind, thresholds, heatmap_scale)
    _verdict(summary, face_kind, thresholds)
    return summary
