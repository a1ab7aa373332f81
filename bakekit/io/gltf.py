"""glTF 2.0 / GLB reading and writing, bakekit's own (trimesh drops TEXCOORD_0 without a material and
ignores TANGENT; its exporter writes no TANGENT and no stable JSON order).

Reading parses the JSON and binary chunks (accessors with strides, normalised integers, the node
hierarchy with matrix or TRS transforms, data-URI and external buffers); sparse accessors and
Draco/meshopt compression are refused with a :class:`MeshError`. UVs: glTF stores v down; they are
converted with ``v = 1 - v_gltf`` on load and back on save, nowhere else (CONVENTIONS.md §1).
Writing emits one buffer (JSON chunk with sorted keys and no timestamp, then the BIN chunk, each 4-byte
aligned), so identical input gives identical bytes.
"""
from __future__ import annotations

import base64
import json
import os
import struct
from pathlib import Path

import numpy as np

from ..conventions import gl_uv_to_gltf, gltf_uv_to_gl
from ..errors import MeshError
from .meshdata import MeshData, _Part


_GLTF_COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32,
                    5126: np.float32}
_GLTF_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_GLB_MAGIC, _CHUNK_JSON, _CHUNK_BIN = 0x46546C67, 0x4E4F534A, 0x004E4942
_SINGULAR = {"accessors": "accessor", "bufferViews": "bufferView", "meshes": "mesh", "nodes": "node",
             "scenes": "scene"}


def read_parts(p: Path, allow_external_uris: bool = False, sources: list | None = None) -> list[_Part]:
    """The meshes of a glTF/GLB file's default scene, one part per primitive with its world transform.

    External buffers (``uri`` not a data URI) must lie in the asset's folder (after resolving ``..`` and
    symlinks), as must external image URIs, unless ``allow_external_uris``; each external buffer read is
    appended to ``sources`` (for depfiles). Every malformed reference raises a :class:`MeshError` naming the
    glTF object at fault."""
    try:
        return _read_parts(p, allow_external_uris, sources)
    except MeshError:
        raise
    except (KeyError, IndexError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        kind = {KeyError: "missing field", IndexError: "index out of range"}.get(type(exc), type(exc).__name__)
        detail = str(exc).splitlines()[0][:80] if str(exc) else ""
        raise MeshError(f"{p}: malformed glTF ({kind}{': ' + detail if detail else ''})") from None


def _item(p: Path, doc: dict, key: str, index, what: str) -> dict:
    """``doc[key][index]`` as a dict, or a MeshError naming the bad reference (``what`` says who made it)."""
    items = doc.get(key)
    if not isinstance(items, list):
        raise MeshError(f"{p}: glTF {what} refers to {key}[{index!r}] but the file has no {key} list")
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(items):
        raise MeshError(f"{p}: glTF {what} refers to {_SINGULAR[key]} {index!r}, which does not exist "
                        f"({len(items)} {key})")
    item = items[index]
    if not isinstance(item, dict):
        raise MeshError(f"{p}: glTF {_SINGULAR[key]} {index} is not an object")
    return item


def _inside(folder: Path, uri: str) -> tuple[Path | None, bool]:
    """The file a relative ``uri`` names, and whether it lies in ``folder`` (symlinks and ``..`` resolved)."""
    from urllib.parse import unquote, urlparse

    parsed = urlparse(uri)
    if parsed.scheme and len(parsed.scheme) > 1:  # http:, file:, ... (a one-letter scheme is a drive)
        if parsed.scheme != "file":
            return None, False
        target = Path(unquote(parsed.path))
    else:
        target = folder / unquote(uri)
    real_folder = os.path.realpath(folder)
    real = os.path.realpath(target)
    return target, os.path.commonpath([real, real_folder]) == real_folder


def _read_parts(p: Path, allow_external_uris: bool, sources: list | None) -> list[_Part]:
    data = p.read_bytes()
    glb_bin = None
    if data[:4] == b"glTF":
        magic, version, length = struct.unpack_from("<III", data, 0)
        if version != 2:
            raise MeshError(f"{p}: GLB version {version}, only glTF 2.0 is supported")
        offset, doc = 12, None
        while offset + 8 <= min(length, len(data)):
            chunk_len, chunk_type = struct.unpack_from("<II", data, offset)
            chunk = data[offset + 8: offset + 8 + chunk_len]
            if chunk_type == _CHUNK_JSON:
                doc = json.loads(chunk.decode("utf-8"))
            elif chunk_type == _CHUNK_BIN and glb_bin is None:
                glb_bin = chunk
            offset += 8 + chunk_len
        if doc is None:
            raise MeshError(f"{p}: GLB file has no JSON chunk")
    else:
        doc = json.loads(data.decode("utf-8"))
    if not isinstance(doc, dict):
        raise MeshError(f"{p}: glTF JSON is not an object")
    required = set(doc.get("extensionsRequired", []))
    if required:
        raise MeshError(f"{p}: glTF needs unsupported extensions {', '.join(sorted(required))}")

    buffers = []
    for i, buf in enumerate(doc.get("buffers", [])):
        uri = buf.get("uri")
        if uri is None:
            if glb_bin is None:
                raise MeshError(f"{p}: glTF buffer {i} has no data")
            buffers.append(glb_bin)
        elif uri.startswith("data:"):
            buffers.append(base64.b64decode(uri.split(",", 1)[1]))
        else:
            target, inside = _inside(p.parent, uri)
            if target is None:
                raise MeshError(f"{p}: glTF buffer {i} has uri {uri[:80]!r}: only files can be read")
            if not inside and not allow_external_uris:
                raise MeshError(f"{p}: glTF buffer {i} uri {uri[:80]!r} lies outside the asset's folder; "
                                "pass `allow_external_uris` to read it")
            try:
                buffers.append(target.read_bytes())
            except OSError as exc:
                raise MeshError(f"{p}: glTF buffer {i}: cannot read {uri[:80]!r}: {exc.strerror or exc}") from None
            if sources is not None:
                sources.append(target)
    for i, image in enumerate(doc.get("images", []) or []):
        uri = image.get("uri") if isinstance(image, dict) else None
        if isinstance(uri, str) and not uri.startswith("data:"):
            target, inside = _inside(p.parent, uri)
            if (target is None or not inside) and not allow_external_uris:
                raise MeshError(f"{p}: glTF image {i} uri {uri[:80]!r} lies outside the asset's folder; "
                                "pass `allow_external_uris` to accept it")

    cache: dict[int, np.ndarray] = {}

    def accessor(index: int) -> np.ndarray:
        if index in cache:
            return cache[index]
        acc = _item(p, doc, "accessors", index, "primitive")
        if "sparse" in acc:
            raise MeshError(f"{p}: sparse glTF accessors are not supported")
        if acc.get("componentType") not in _GLTF_COMPONENTS:
            raise MeshError(f"{p}: glTF accessor {index} has unknown componentType {acc.get('componentType')!r}")
        if acc.get("type") not in _GLTF_WIDTH:
            raise MeshError(f"{p}: glTF accessor {index} has unknown type {acc.get('type')!r}; "
                            f"valid: {', '.join(_GLTF_WIDTH)}")
        dtype = np.dtype(_GLTF_COMPONENTS[acc["componentType"]]).newbyteorder("<")
        width, count = _GLTF_WIDTH[acc["type"]], acc.get("count")
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            raise MeshError(f"{p}: glTF accessor {index} has count {count!r}, not a whole number >= 0")
        if "bufferView" not in acc:
            out = np.zeros((count, width), dtype=np.float64)
        else:
            view = _item(p, doc, "bufferViews", acc["bufferView"], f"accessor {index}")
            if not isinstance(view.get("buffer"), int) or not 0 <= view["buffer"] < len(buffers):
                raise MeshError(f"{p}: glTF bufferView {acc['bufferView']} refers to buffer {view.get('buffer')!r}, "
                                f"which does not exist ({len(buffers)} buffers)")
            raw = buffers[view["buffer"]]
            start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
            if not isinstance(start, int) or start < 0 or not isinstance(view.get("byteStride", 0), int) \
                    or view.get("byteStride", 1) <= 0:
                raise MeshError(f"{p}: glTF accessor {index} has a bad byteOffset or byteStride")
            item = dtype.itemsize * width
            stride = view.get("byteStride", item)
            if count and start + stride * (count - 1) + item > len(raw):
                raise MeshError(f"{p}: glTF accessor {index} runs past the end of its buffer")
            flat = np.frombuffer(raw, dtype=np.uint8, count=stride * (count - 1) + item if count else 0,
                                 offset=start)
            rows = np.lib.stride_tricks.as_strided(flat, shape=(count, item), strides=(stride, 1)) if count \
                else np.zeros((0, item), np.uint8)
            out = np.ascontiguousarray(rows).view(dtype).reshape(count, width)
            if acc.get("normalized") and np.issubdtype(dtype, np.integer):
                out = np.maximum(out.astype(np.float64) / np.iinfo(dtype).max, -1.0)
            else:
                out = out.astype(np.float64) if dtype.kind == "f" else out.astype(np.int64)
        cache[index] = out
        return out

    def primitive_mesh(prim) -> MeshData | None:
        if not isinstance(prim, dict) or not isinstance(prim.get("attributes"), dict):
            raise MeshError(f"{p}: a glTF primitive has no attributes object")
        mode = prim.get("mode", 4)
        attrs = prim["attributes"]
        if "POSITION" not in attrs or mode not in (4, 5, 6):
            return None
        positions = accessor(attrs["POSITION"]).astype(np.float64)
        n = len(positions)
        index = accessor(prim["indices"]).reshape(-1).astype(np.int64) if "indices" in prim \
            else np.arange(n, dtype=np.int64)
        if mode == 4:
            faces = index[: len(index) // 3 * 3].reshape(-1, 3)
        elif mode == 5:  # strip: alternate winding
            k = np.arange(max(len(index) - 2, 0))
            faces = np.column_stack([index[k], index[k + 1 + (k % 2)], index[k + 2 - (k % 2)]])
        else:  # fan
            k = np.arange(1, max(len(index) - 1, 1))
            faces = np.column_stack([np.full(len(k), index[0]), index[k], index[k + 1]])
        uvs = None
        if "TEXCOORD_0" in attrs:
            uvs = gltf_uv_to_gl(accessor(attrs["TEXCOORD_0"]))  # glTF v-down to OpenGL v-up (§1)
        colors = accessor(attrs["COLOR_0"]).astype(np.float64) if "COLOR_0" in attrs else None
        return MeshData(positions=positions, faces=faces,
                        normals=accessor(attrs["NORMAL"]).astype(np.float64) if "NORMAL" in attrs else None,
                        uvs=uvs,
                        tangents=accessor(attrs["TANGENT"]).astype(np.float64) if "TANGENT" in attrs else None,
                        colors=colors, path=p)

    nodes = doc.get("nodes", [])
    parts: list[_Part] = []

    def visit(node_index: int, parent: np.ndarray, depth: int):
        if depth > 256:
            raise MeshError(f"{p}: glTF node hierarchy is cyclic or too deep")
        node = _item(p, doc, "nodes", node_index, "scene or node")
        world = parent @ _node_matrix(p, node_index, node)
        if "mesh" in node:
            mesh = _item(p, doc, "meshes", node["mesh"], f"node {node_index}")
            name = node.get("name") or mesh.get("name")  # the object's name, for name-matched bakes
            for prim in mesh.get("primitives", []):
                m = primitive_mesh(prim)
                if m is not None:
                    parts.append(_Part(m, world, None if name is None else str(name)))
        for child in node.get("children", []):
            visit(child, world, depth + 1)

    scenes = doc.get("scenes")
    if scenes:
        roots = _item(p, doc, "scenes", doc.get("scene", 0), "file's default scene").get("nodes", [])
    else:
        children = {c for node in nodes for c in node.get("children", [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    for root in roots:
        visit(root, np.eye(4), 0)
    if not nodes and doc.get("meshes"):  # meshes without nodes: take them as they are
        for mesh in doc["meshes"]:
            for prim in mesh.get("primitives", []):
                m = primitive_mesh(prim)
                if m is not None:
                    parts.append(_Part(m, np.eye(4), None if mesh.get("name") is None else str(mesh["name"])))
    return parts


def _numbers(p: Path, index: int, node: dict, key: str, n: int, default) -> np.ndarray:
    value = node.get(key, default)
    try:
        out = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        out = np.zeros(0)
    if out.shape != (n,) or not np.isfinite(out).all():
        raise MeshError(f"{p}: glTF node {index} {key} must be {n} finite numbers, not {str(value)[:60]}")
    return out


def _node_matrix(p: Path, index: int, node: dict) -> np.ndarray:
    if "matrix" in node:
        return _numbers(p, index, node, "matrix", 16, None).reshape(4, 4).T  # column-major in glTF
    x, y, z, w = _numbers(p, index, node, "rotation", 4, (0.0, 0.0, 0.0, 1.0))
    rotation = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    m = np.eye(4)
    m[:3, :3] = rotation * _numbers(p, index, node, "scale", 3, (1.0, 1.0, 1.0))[None, :]
    m[:3, 3] = _numbers(p, index, node, "translation", 3, (0.0, 0.0, 0.0))
    return m


def mesh_bytes(mesh: MeshData, binary: bool) -> bytes:
    blobs: list[bytes] = []
    views: list[dict] = []
    accessors: list[dict] = []
    offset = 0

    def add(array: np.ndarray, kind: str, component: int, target: int, minmax: bool = False) -> int:
        nonlocal offset
        raw = np.ascontiguousarray(array).tobytes()
        views.append({"buffer": 0, "byteLength": len(raw), "byteOffset": offset, "target": target})
        pad = (-len(raw)) % 4
        blobs.append(raw + b"\x00" * pad)
        offset += len(raw) + pad
        acc = {"bufferView": len(views) - 1, "componentType": component, "count": int(len(array)), "type": kind}
        if minmax:
            acc["min"] = [float(x) for x in array.min(axis=0)]
            acc["max"] = [float(x) for x in array.max(axis=0)]
        accessors.append(acc)
        return len(accessors) - 1

    f32 = np.float32
    attributes = {"POSITION": add(mesh.positions.astype("<f4"), "VEC3", 5126, 34962, minmax=True)}
    if mesh.normals is not None:
        attributes["NORMAL"] = add(mesh.normals.astype("<f4"), "VEC3", 5126, 34962)
    if mesh.uvs is not None:
        uv = gl_uv_to_gltf(mesh.uvs)  # OpenGL v-up to glTF v-down (§1)
        attributes["TEXCOORD_0"] = add(uv.astype("<f4"), "VEC2", 5126, 34962)
    if mesh.tangents is not None:
        attributes["TANGENT"] = add(mesh.tangents.astype("<f4"), "VEC4", 5126, 34962)
    if mesh.colors is not None:
        colors = np.clip(mesh.colors, 0.0, 1.0).astype(f32)
        attributes["COLOR_0"] = add(colors.astype("<f4"), "VEC3" if colors.shape[1] == 3 else "VEC4", 5126, 34962)
    indices = add(mesh.faces.reshape(-1).astype("<u4"), "SCALAR", 5125, 34963)
    body = b"".join(blobs)
    buffer = {"byteLength": len(body)}
    if not binary:
        buffer["uri"] = "data:application/octet-stream;base64," + base64.b64encode(body).decode("ascii")
    doc = {
        "asset": {"generator": "bakekit", "version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": attributes, "indices": indices, "mode": 4, "material": 0}]}],
        # a plain material: glTF readers (trimesh among them) read TEXCOORD_0 only for a primitive with one
        "materials": [{"doubleSided": False, "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                                                                      "metallicFactor": 0.0,
                                                                      "roughnessFactor": 1.0}}],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [buffer],
    }
    text = json.dumps(doc, sort_keys=True, separators=(",", ":")).encode("utf-8")
    if not binary:
        return text + b"\n"
    text += b" " * ((-len(text)) % 4)
    total = 12 + 8 + len(text) + 8 + len(body)
    return b"".join([
        struct.pack("<III", _GLB_MAGIC, 2, total),
        struct.pack("<II", len(text), _CHUNK_JSON), text,
        struct.pack("<II", len(body), _CHUNK_BIN), body,
    ])
