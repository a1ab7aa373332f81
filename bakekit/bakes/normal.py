"""``bakekit normal`` file to file: read a height image, bake its normal map (:mod:`bakekit.height`), write it."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import OptionError
from ..height import (
    DEFAULT_TOLERANCE_DEG, NAN_POLICIES, NOISE_NEGLIGIBLE, check_finite_heights, choose_method,
    dequantise_heights, noise_error_deg, noise_sigma,
    encode_normal_map, get_method, heights_as_float, integer_height_scale, normal_rows, resolve_edges,
    slope_multiplier,
)
from ..mips import NormalRows
from ..progress import ProgressFn
from ..io.publish import publishes


@publishes
def bake_normal(
    height_path,
    output,
    method: str = "central",
    strength: float | None = None,
    height_range: float | None = None,
    map_size: float | None = None,
    edges: str | None = None,
    channel: str = "luma",
    y_down: bool = False,
    invert: bool = False,
    signed: bool = False,
    channels: str = "rgb",
    depth: str | None = None,
    compression: str | None = None,
    dequantize: bool = False,
    nan: str = "error",
    tolerance: float = DEFAULT_TOLERANCE_DEG,
    max_pixels: int | None = None,
    progress: ProgressFn | None = None,
    mip_options=None,
):
    """Read a height image, bake its normal map, write it: ``bakekit normal`` as a function.

    ``method="auto"`` picks the cheapest method within ``tolerance`` degrees of mean error on this map
    (:func:`choose_method`) and reports the choice and the estimate as a note.

    Returns a :class:`bakekit.summary.BakeSummary`. Options as in :func:`height_to_normals` and the
    README; ``signed`` needs a float (EXR) output; ``dequantize`` smooths 8-bit terraces
    (:func:`dequantise_heights`) and leaves 16-bit and float inputs alone. ``mip_options``: a
    :class:`bakekit.mipoutput.MipOptions` (``--mips``, ``.ktx2``/``.dds`` outputs, ``--roughness-out``).
    """
    from ..io.images import DEFAULT_MAX_PIXELS, read_image, select_channel, write_image
    from ..io.paths import check_outputs
    from ..mipoutput import planned_outputs, resolve_output, write_normal_output
    from ..summary import BakeSummary

    summary = BakeSummary("normal")
    if method != "auto":
        get_method(method)
    edges_used = resolve_edges(method, edges)
    fmt, depth, compression, mipped = resolve_output(output, mip_options, depth, compression, signed, "normal",
                                                        channels)
    if signed:
        from ..encode import check_signed_storage

        check_signed_storage(fmt, depth)
    if channels not in ("rgb", "rg"):
        raise OptionError(f"unknown channel layout {channels!r}; valid: rgb, rg", "channels")
    if nan not in NAN_POLICIES:
        raise OptionError(f"unknown policy {nan!r}; valid: {', '.join(NAN_POLICIES)}", "nan")
    check_outputs([output] + ([mip_options.roughness_out] if mipped and mip_options.roughness_out else []),
                  [height_path])

    with summary.timer("read"):
        # the stored samples, made float32 here exactly as the reader would (heights_as_float), so a
        # streamed bake converts them block by block on the pool and never holds a float copy
        image = read_image(height_path, max_pixels=max_pixels or DEFAULT_MAX_PIXELS, native=True)
        if image.pixels.dtype == np.float16 or (channel == "luma" and image.pixels.shape[2] >= 3):
            image = replace(image, pixels=heights_as_float(image.pixels))  # luma mixes channels as floats
        h = select_channel(image, channel)
    summary.add_input(height_path)
    if mipped:
        check_outputs(planned_outputs(output, mip_options, h.shape[1], h.shape[0]), [height_path])
    s = slope_multiplier(strength, height_range, map_size, width=h.shape[1])
    if invert:
        s = -s
    summary.choices.update(method=method, edges=edges_used, strength=s, depth=depth, channels=channels,
                           convention="y-down (DirectX)" if y_down else "y-up (OpenGL)",
                           encoding="signed" if signed else "0.5 n + 0.5")
    if method == "spectral" and edges is None:
        summary.choices["note"] = "spectral implies --edges wrap"

    with summary.timer("compute"):
        streamed = mipped and method not in ("auto", "spectral") and not (dequantize and image.depth == "8")
        if integer_height_scale(h.dtype) is None:
            h = check_finite_heights(h, nan, source=str(height_path))
        elif not streamed:
            h = heights_as_float(h)  # integer samples are finite
        if image.depth == "8" or (image.is_integer and image.depth.isdigit() and int(image.depth) < 8):
            if dequantize:
                h = dequantise_heights(h, levels=(1 << int(image.depth)) - 1, edges=edges_used)
                summary.choices["dequantize"] = True
            else:
                summary.warn(
                    f"{height_path}: {image.depth}-bit heights terrace (about 4 deg mean error on smooth fields); "
                    "use `dequantize` or a 16-bit source"
                )
        elif dequantize:
            summary.choices["dequantize"] = f"skipped: {image.depth}-bit input is not terraced"
        if method == "auto":
            method, estimate = choose_method(h, s, edges_used, tolerance)
            sigma = noise_sigma(h)
            noise_deg = noise_error_deg(sigma, s, "central")
            summary.choices.update(method=method, method_estimated_error_deg=round(estimate, 6))
            noisy = noise_deg > NOISE_NEGLIGIBLE * tolerance
            if noisy:
                summary.choices.update(height_noise_sigma=sigma, noise_error_central_deg=noise_deg)
            summary.note(f"`method` auto chose {method}: estimated mean error {estimate:.3g} deg "
                         f"(`tolerance` {tolerance:g})" + (f"; the heights are noisy (sigma {sigma:.3g}, "
                                                           f"{noise_deg:.3g} deg through central)" if noisy else ""))
        if mipped:  # computed row block by row block as the mip chain consumes them (in the "write" timer)
            normals = NormalRows(normal_rows(h, method=method, strength=s, edges=edges_used, y_down=y_down),
                                 h.shape[0], h.shape[1])
        else:
            stored = encode_normal_map(h, method=method, strength=s, edges=edges_used, y_down=y_down, depth=depth,
                                       signed=signed, channels=channels,
                                       progress=(lambda f: progress(0.4 * f)) if progress else None)
    if mipped:
        with summary.timer("write"):
            outputs, stats = write_normal_output(output, normals, mip_options, depth=None if fmt in ("ktx2", "dds")
                                                 else depth, compression=compression, channels=channels,
                                                 signed=signed)
        summary.outputs.extend(outputs)
        summary.choices.update(mips=mip_options.mips, mip_filter=mip_options.mip_filter)
        if fmt in ("ktx2", "dds"):
            summary.choices["texture_format"] = depth
        summary.stats.update(width=h.shape[1], height=h.shape[0], input_depth=image.depth, **stats)
        return summary
    with summary.timer("write"):  # encoding the file is most of a big bake: the bar covers it too
        info = write_image(output, stored, depth=depth, compression=compression,
                           progress=(lambda f: progress(0.4 + 0.6 * f)) if progress else None)
    summary.outputs.append(info)
    summary.stats.update(width=h.shape[1], height=h.shape[0], input_depth=image.depth)
    return summary
