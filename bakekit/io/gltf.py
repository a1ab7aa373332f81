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
import struct
from pathlib import Path

import numpy as np

from ..conventions import gl_uv_to_gltf, gltf_uv_to_gl
from ..errors import MeshError
from .meshes import MeshData, _Part


_GLTF_COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32,
                    5126: np.float32}
_GLTF_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_GLB_MAGIC, _CHUNK_JSON, _CHUNK_BIN = 0x46546C67, 0x4E4F534A, 0x004E4942


def read_parts(p: Path) -> list[_Part]:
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
            from urllib.parse import unquote

            buffers.append((p.parent / unquote(uri)).read_bytes())

    cache: dict[int, np.ndarray] = {}

    def accessor(index: int) -> np.ndarray:
        if index in cache:
            return cache[index]
        acc = doc["accessors"][index]
        if "sparse" in acc:
            raise MeshError(f"{p}: sparse glTF accessors are not supported")
        dtype = np.dtype(_GLTF_COMPONENTS[acc["componentType"]]).newbyteorder("<")
        width, count = _GLTF_WIDTH[acc["type"]], acc["count"]
        if "bufferView" not in acc:
            out = np.zeros((count, width), dtype=np.float64)
        else:
            view = doc["bufferViews"][acc["bufferView"]]
            raw = buffers[view["buffer"]]
            start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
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
        node = nodes[node_index]
        world = parent @ _node_matrix(node)
        if "mesh" in node:
            mesh = doc["meshes"][node["mesh"]]
            name = node.get("name") or mesh.get("name")  # the object's name, for name-matched bakes
            for prim in mesh.get("primitives", []):
                m = primitive_mesh(prim)
                if m is not None:
                    parts.append(_Part(m, world, None if name is None else str(name)))
        for child in node.get("children", []):
            visit(child, world, depth + 1)

    scenes = doc.get("scenes")
    if scenes:
        roots = scenes[doc.get("scene", 0)].get("nodes", [])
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


def _node_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T  # column-major in glTF
    x, y, z, w = node.get("rotation", (0.0, 0.0, 0.0, 1.0))
    rotation = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    m = np.eye(4)
    m[:3, :3] = rotation * np.asarray(node.get("scale", (1.0, 1.0, 1.0)), dtype=np.float64)[None, :]
    m[:3, 3] = node.get("translation", (0.0, 0.0, 0.0))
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
