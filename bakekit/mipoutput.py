"""A bake's texture output with its mip chain: the ``--mips`` family of options, checked and written.

What gets written, by the output's extension:

* ``.ktx2`` / ``.dds``: one GPU texture file, ``--texture-format`` (default ``rg8`` for ``--layout rg``
  normal maps, else ``rgba8``; ``rgba16f`` for HDR data), all levels with ``--mips``, else level 0 only;
* ``.exr``: with ``--mips`` one tiled MIP-mapped OpenEXR file (:func:`bakekit.io.textures.write_mipmapped_exr`);
* ``.png`` / ``.tif``: with ``--mips`` one file per level, ``name.png``, ``name.mip1.png`` ...

Normal maps (and light-vector maps) are mipped as vectors (:func:`bakekit.mips.normal_mips`), colour and
radiance as linear values (:func:`bakekit.mips.color_mips`). ``--roughness-out FILE`` writes, per level, the
base roughness (``--roughness``, a number or a one-channel image) with the normals' lost spread folded in
(``--variance vmf|toksvig``): a PNG/TIFF per level or a MIP-mapped EXR, one channel.

Every file is checked before any work (:func:`planned_outputs`) and written atomically one by one.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import encode
from . import mips as mp
from .errors import OptionError
from .parallel import map_blocks


@dataclass(frozen=True)
class MipOptions:
    """The texture-output options of one bake, as the command line gives them.

    ``roughness``: a perceptual roughness in [0, 1] (number or numeric string) or the path of a roughness
    image the size of level 0 (its first channel is used).
    """

    mips: bool = False
    mip_filter: str = "box"
    texture_format: str | None = None
    roughness_out: str | os.PathLike | None = None
    roughness: float | str = 0.5
    variance: str = "vmf"

    def wanted(self, output) -> bool:
        """Whether this output goes through this module (else the bake's usual single-image path)."""
        from .io.textures import container_for

        return bool(self.mips or self.roughness_out is not None or self.texture_format is not None
                    or container_for(output))


def roughness_base(opts: MipOptions):
    """``opts.roughness`` as a float, or None if it names a file."""
    try:
        value = float(opts.roughness)
    except (TypeError, ValueError):
        return None
    if not (0.0 <= value <= 1.0):
        raise OptionError(f"{opts.roughness!r} is not a roughness in [0, 1] (or a roughness image)", "roughness")
    return value


def check_options(output, opts: MipOptions, data: str = "normal", signed: bool = False) -> str | None:
    """Refuse impossible combinations before any work; return the texture format for a container, else None.

    ``data``: ``"normal"`` (normal-map vectors, 0.5 n + 0.5), ``"vector"`` (other unit vectors, no roughness),
    ``"color"`` (linear colour in [0, 1]) or ``"hdr"`` (linear radiance).
    """
    from .io.textures import container_for
    from .texformats import texel_format

    mp.check_filter(opts.mip_filter)
    mp.check_variance(opts.variance)
    container = container_for(output)
    fmt = None
    if container is None:
        if opts.texture_format is not None:
            raise OptionError(f"applies only to .ktx2 and .dds outputs, not {Path(output).name}", "texture_format")
    else:
        name = opts.texture_format or ("rgba16f" if data == "hdr" or signed else "rgba8")
        fmt = texel_format(name)
        if signed and not fmt.name == "rgba16f":
            raise OptionError(f"signed vectors need rgba16f, not {fmt.name}", "signed")
        if fmt.name == "bc6h" and data in ("normal", "vector"):
            raise OptionError("bc6h holds unsigned HDR colour; a vector map goes to bc5, rg8 or rgba8",
                              "texture_format")
        if data == "hdr" and not fmt.hdr and fmt.name != "bc6h":
            raise OptionError(f"{fmt.name} cannot store HDR radiance; use rgba16f, b10g11r11 or rgb9e5",
                              "texture_format")
        if fmt.compressed:
            from .blockcompress import check_encoder

            check_encoder(fmt.name)
    if opts.roughness_out is not None:
        if data != "normal":
            raise OptionError("applies only to normal maps", "roughness_out")
        if not opts.mips:
            raise OptionError("needs `mips` (roughness is folded in per level)", "roughness_out")
        if Path(opts.roughness_out).suffix.lower() not in (".png", ".tif", ".tiff", ".exr"):
            raise OptionError(f"{opts.roughness_out}: write roughness to a .png, .tif or .exr", "roughness_out")
        if roughness_base(opts) is None:
            from .io.paths import check_readable_file

            check_readable_file(opts.roughness, "roughness image")
    return fmt.name if fmt is not None else None


def _for_channels(opts: MipOptions, output, channels: str) -> MipOptions:
    """``opts`` with the documented default for two-channel maps in a container: ``rg8``."""
    from dataclasses import replace

    from .io.textures import container_for

    if channels == "rg" and opts.texture_format is None and container_for(output):
        return replace(opts, texture_format="rg8")
    return opts


def resolve_output(output, texture: MipOptions | None, depth: str | None, compression: str | None,
                   signed: bool = False, data: str = "normal",
                   channels: str = "rgb") -> tuple[str, str | None, str | None, bool]:
    """What a bake that may write mips resolves before any work: ``(format, depth, compression, mipped)``.

    Without texture options (or with none that apply) this is :func:`bakekit.io.images.resolve_output_format`
    plus ``mipped=False``. For a ``.ktx2``/``.dds`` output, ``format`` is ``"ktx2"``/``"dds"`` and ``depth`` the
    texture format; ``--depth`` and ``--compression`` do not apply there.
    """
    from .io.images import resolve_output_format
    from .io.textures import container_for

    mipped = texture is not None and texture.wanted(output)
    if not mipped:
        return (*resolve_output_format(output, depth, compression), False)
    texture_format = check_options(output, _for_channels(texture, output, channels), data, signed)
    container = container_for(output)
    if container is None:
        return (*resolve_output_format(output, depth, compression), True)
    if depth is not None or compression is not None:
        raise OptionError("applies to PNG/EXR/TIFF outputs, not .ktx2/.dds (use `texture_format`)",
                          "depth" if depth is not None else "compression")
    if channels == "rg" and texture_format not in ("rg8", "bc5"):
        raise OptionError(f"two channels go to rg8 or bc5 textures, not {texture_format}", "channels")
    return container, texture_format, None, True


def planned_outputs(output, opts: MipOptions, width: int, height: int) -> list[Path]:
    """Every file the bake will write (for :func:`bakekit.io.paths.check_outputs`)."""
    from .io.images import format_of
    from .io.textures import container_for, mip_level_paths

    count = mp.mip_count(width, height) if opts.mips else 1
    files = [Path(output)]
    if container_for(output) is None and format_of(output) != "exr":
        files = mip_level_paths(output, count)
    if opts.roughness_out is not None:
        files += [Path(opts.roughness_out)] if format_of(opts.roughness_out) == "exr" else \
            mip_level_paths(opts.roughness_out, count)
    return files


def level_count_for(output, opts: MipOptions, width: int, height: int) -> int:
    return mp.mip_count(width, height) if opts.mips else 1


def _written_size(path) -> int:
    """The bytes written for ``path``: its staged temporary while the output set is open, else the file."""
    from .io.publish import current

    outputs = current()
    staged = outputs.staged(path) if outputs is not None else None
    return Path(staged if staged is not None else path).stat().st_size


def _write_chain(output, levels, depth, compression, texture_format, cube=False) -> list[dict]:
    """Write already-encoded ``levels`` (values as stored) to ``output`` by its extension."""
    from .io.images import resolve_output_format, write_image
    from .io.textures import container_for, mip_level_paths, write_mipmapped_exr, write_texture

    if container_for(output):
        write_texture(output, levels, texture_format, cube=cube)
        h, w = levels[0].shape[1:3] if cube else levels[0].shape[:2]
        return [{"path": str(output), "width": w, "height": h, "levels": len(levels), "format": texture_format,
                 "bytes": _written_size(output)}]
    fmt, depth, compression = resolve_output_format(output, depth, compression)
    if fmt == "exr" and len(levels) > 1:
        return [write_mipmapped_exr(output, levels, depth, compression)]
    return [write_image(path, level, depth=depth, compression=compression)
            for path, level in zip(mip_level_paths(output, len(levels)), levels)]


def _encoded(n: np.ndarray, nch: int, signed: bool, depth: str | None) -> np.ndarray:
    """Unit vectors ``(H, W, 3)`` to stored values ``(H, W, nch)``: ``0.5 n + 0.5`` (or as they are if
    ``signed``), quantised in place for an integer ``depth`` (the same arithmetic as the plain bake)."""
    h, w = n.shape[:2]
    integer = depth in encode.INTEGER_MAX and not signed
    out = np.empty((h, w, nch), dtype=encode.INTEGER_DTYPE[depth] if integer else np.float32)

    def block(r0: int, r1: int) -> None:
        x = np.array(n[r0:r1, :, :nch], dtype=np.float32)
        if not signed:
            encode.encode_into(x)
            if integer:
                encode.quantise_into(x, depth)
        out[r0:r1] = x

    map_blocks(block, h, 64)
    return out


def _normal_store(sizes: list[tuple[int, int]], nch: int, signed: bool, depth: str | None,
                  bottom_up: bool = False):
    """Per-level stored arrays ``[(H_k, W_k, nch)]`` and the :data:`bakekit.mips.EmitRows` that fills them:
    ``0.5 n + 0.5`` (or as they are if ``signed``), quantised for an integer ``depth``, the arithmetic of
    :func:`_encoded`. ``bottom_up``: each array is the row-reversed view of its memory, so the memory holds
    the rows bottom row first, as a KTX2 file stores a 2-D level (:func:`bakekit.io.textures.stores_bottom_up`):
    the writer's flip is then the memory itself, and no copy is made."""
    integer = depth in encode.INTEGER_MAX and not signed
    dtype = encode.INTEGER_DTYPE[depth] if integer else np.float32
    levels = [np.empty((hk, wk, nch), dtype=dtype) for wk, hk in sizes]
    if bottom_up:
        levels = [a[::-1] for a in levels]

    top = np.float32(encode.INTEGER_MAX[depth]) if integer else None

    def emit(k: int, r0: int, r1: int, *planes: np.ndarray) -> None:
        for c, comp in enumerate(planes[:nch]):
            if not signed:
                encode.encode_into(comp)
                if integer:  # encode.quantise_into's clamp(floor(max x + 1/2)) with the floor left to the
                    comp *= top  # cast to the integer type (they agree on values >= 0): the same bits
                    comp += np.float32(0.5)
                    np.maximum(comp, np.float32(0.0), out=comp)
                    np.minimum(comp, top, out=comp)
            levels[k][r0:r1, :, c] = comp

    return levels, emit


def _array_rows(normals: np.ndarray, assume_unit: bool) -> mp.UnitRows:
    """A :data:`bakekit.mips.UnitRows` over an ``(H, W, 3)`` array (normalised per block unless
    ``assume_unit``, as :func:`bakekit.mips.normal_mips` does on entry)."""
    def rows(r0: int, r1: int):
        block = np.asarray(normals[r0:r1], dtype=np.float32)
        unit = block.copy() if assume_unit else mp._normalise(block)
        return unit[..., 0], unit[..., 1], unit[..., 2]

    return rows


def write_normal_output(output, normals, opts: MipOptions, depth: str | None = None,
                        compression: str | None = None, channels: str = "rgb", signed: bool = False,
                        assume_unit: bool = True, data: str = "normal") -> tuple[list[dict], dict]:
    """Write a normal map with ``opts``: ``normals`` an ``(H, W, 3)`` array of unit vectors in the output's
    y convention, or a :class:`bakekit.mips.NormalRows` giving them row block by row block (a height map's
    normals as they are computed, never held whole).

    ``data="vector"`` for other unit-vector maps (light vectors): mipped the same way, no roughness.
    Power-of-two maps with the box filter stream (:func:`bakekit.mips.box_normal_mips`); others build the
    chain whole (:func:`bakekit.mips.normal_mips`); both give the same bits.

    Returns ``(outputs, stats)``: the files written and per-level figures (mean length ``r`` and roughness).
    """
    opts = _for_channels(opts, output, channels)
    texture_format = check_options(output, opts, data, signed)
    source = normals if isinstance(normals, mp.NormalRows) else None
    h, w = (source.height, source.width) if source is not None else np.shape(normals)[:2]
    count = level_count_for(output, opts, w, h)
    nch = 2 if channels == "rg" or texture_format in ("rg8", "bc5") else 3
    if texture_format in ("rgba8", "rg8", "bc5", "bc7"):
        stored_depth = "8"
    elif texture_format is None and not signed:
        from .io.images import resolve_output_format

        stored_depth = resolve_output_format(output, depth, compression)[1]
    else:
        stored_depth = None
    base = None
    if opts.roughness_out is not None:  # everything that can fail before the first file is written
        base = roughness_base(opts)
        if base is None:
            from .io.images import read_image

            base = read_image(opts.roughness).pixels[..., 0]  # the first channel (Y of a grey image, else R)
            if base.shape != (h, w):
                raise OptionError(f"{opts.roughness}: {base.shape[1]}x{base.shape[0]} roughness image for a "
                                  f"{w}x{h} map", "roughness")
            if not np.isfinite(base).all() or base.min() < 0 or base.max() > 1:
                raise OptionError(f"{opts.roughness}: roughness values must be finite and in [0, 1]", "roughness")
    if mp.streams(w, h, opts.mip_filter):
        unit_rows = source.rows if source is not None else _array_rows(normals, assume_unit)
        from .io.textures import stores_bottom_up

        levels, emit = _normal_store(mp.level_sizes(w, h, count), nch, signed, stored_depth,
                                     bottom_up=stores_bottom_up(output))
        mean_length = mp.box_normal_mips(unit_rows, w, h, count, emit, lengths=base is not None)
    else:
        if source is not None:
            normals, assume_unit = source.whole(), True
        chain = mp.normal_mips(normals, levels=count, filter=opts.mip_filter, assume_unit=assume_unit)
        levels = [_encoded(n, nch, signed, stored_depth) for n in chain.normals]
        mean_length = chain.mean_length
    rough = mp.roughness_mips(mean_length, base, opts.variance, opts.mip_filter) if base is not None else None
    outputs = _write_chain(output, levels, depth, compression, texture_format)
    stats = {"levels": len(levels)}
    if rough is not None:
        outputs += _write_chain(opts.roughness_out, [r[..., None] for r in rough], None, None, None)
        stats["roughness_mean"] = [round(float(r.mean()), 6) for r in rough]
    return outputs, stats


def write_color_output(output, image: np.ndarray, opts: MipOptions, depth: str | None = None,
                       compression: str | None = None, hdr: bool = True, cube: bool = False) -> tuple[list[dict], dict]:
    """Write linear colour or radiance with ``opts``: ``(H, W, C)``, or ``(6, N, N, C)`` for a cube map (faces
    +X -X +Y -Y +Z -Z; a ``.ktx2``/``.dds`` output only; each face is filtered on its own, no filtering
    across face edges).

    Levels are the linear footprint means (:func:`bakekit.mips.color_mips`). ``hdr``: the data may exceed 1
    (a KTX2/DDS output then needs a float format; default ``rgba16f``).
    """
    from .io.textures import container_for

    texture_format = check_options(output, opts, "hdr" if hdr else "color")
    if cube and container_for(output) is None:
        raise OptionError(f"{Path(output).name}: a cube map with `mips` goes to a .ktx2 or .dds file", "output")
    a = np.asarray(image, dtype=np.float32)
    size = a.shape[1:3] if cube else a.shape[:2]
    count = level_count_for(output, opts, size[1], size[0])
    if cube:
        per_face = [mp.color_mips(face, levels=count, filter=opts.mip_filter) for face in a]
        levels = [np.stack([chain[k] for chain in per_face]) for k in range(count)]
    else:
        levels = mp.color_mips(a, levels=count, filter=opts.mip_filter)
    outputs = _write_chain(output, levels, depth, compression, texture_format, cube=cube)
    return outputs, {"levels": count}
