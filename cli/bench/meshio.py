"""Benchmark of the mesh readers (issue 12: readers at I/O speed, trimesh not imported for OBJ/PLY/glTF).

The case: the mesh suite's HIGH, the 720 x 360-segment displaced sphere (516,960 triangles), written here
in the formats artists export: OBJ as Blender writes it (``v``/``vt`` with 6 decimals, ``vn`` with 4, each
table deduplicated on its own, ``f a/b/c`` with three different indices), OBJ as bakekit writes it (17
significant digits, ``f a/a/a``), binary PLY (float32, as bakekit and most tools write it), ASCII PLY
(``%.8g`` as trimesh writes it) and GLB. Each file is read by bakekit's reader and by trimesh's
(``trimesh.load(process=False)``), in this process, trimesh imported beforehand: the best of N runs, wall
(``compute_s``) and CPU (``cpu_s``, this process's time in all its threads). ``error``: the largest
difference between a read corner position and the mesh's own (float64), which is the format's rounding
(6 decimals, float32, 8 digits) when the faces come back in the file's order. Without ``--quick``, also
a fresh process that imports bakekit and reads each file (``whole_process_s`` wall, ``whole_process_cpu_s``,
best of 3; trimesh's once), and whether trimesh was imported. ``--quick``: a 180 x 90-segment sphere (32k triangles), one run each.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SUITE = "meshio"
COLUMNS = ("cpu_s", "vs_trimesh", "vs_trimesh_cpu", "bytes", "whole_process_s", "whole_process_cpu_s", "trimesh_imported",
           "target")


def blender_obj_bytes(mesh) -> bytes:
    """``mesh`` as Blender's OBJ exporter writes it: positions and uvs with 6 decimals, normals with 4,
    each table of distinct rows, faces ``f v/vt/vn`` of 1-based indices into the three tables."""
    positions, v_index = np.unique(np.round(mesh.positions, 6), axis=0, return_inverse=True)
    uvs, vt_index = np.unique(np.round(mesh.uvs, 6), axis=0, return_inverse=True)
    normals, vn_index = np.unique(np.round(mesh.normals, 4), axis=0, return_inverse=True)
    lines = ["# Blender 4.2.0", "# www.blender.org", "mtllib high.mtl", "o High"]
    lines += ["v %.6f %.6f %.6f" % row for row in map(tuple, positions.tolist())]
    lines += ["vn %.4f %.4f %.4f" % row for row in map(tuple, normals.tolist())]
    lines += ["vt %.6f %.6f" % row for row in map(tuple, uvs.tolist())]
    lines += ["s 1", "usemtl Material"]
    corners = np.stack([v_index.reshape(-1)[mesh.faces], vt_index.reshape(-1)[mesh.faces],
                        vn_index.reshape(-1)[mesh.faces]], axis=-1).reshape(-1, 9) + 1
    lines += ["f %d/%d/%d %d/%d/%d %d/%d/%d" % row for row in map(tuple, corners.tolist())]
    return ("\n".join(lines) + "\n").encode("ascii")


def ascii_ply_bytes(mesh) -> bytes:
    """``mesh`` as an ASCII PLY: float vertex properties x y z nx ny nz s t written ``%.8g``, faces ``3 a b c``."""
    names = ("x", "y", "z", "nx", "ny", "nz", "s", "t")
    header = ["ply", "format ascii 1.0", f"element vertex {mesh.n_vertices}"]
    header += [f"property float {n}" for n in names]
    header += [f"element face {mesh.n_faces}", "property list uchar int vertex_indices", "end_header"]
    values = np.hstack([mesh.positions, mesh.normals, mesh.uvs]).astype(np.float32).astype(np.float64)
    lines = header + [" ".join("%.8g" % x for x in row) for row in values.tolist()]
    lines += ["3 %d %d %d" % row for row in map(tuple, mesh.faces.tolist())]
    return ("\n".join(lines) + "\n").encode("ascii")


def write_cases(folder: Path, mesh) -> dict[str, Path]:
    """The case files: ``{label: path}``."""
    from bakekit.io.meshes import write_mesh

    paths = {"OBJ (Blender)": folder / "blender.obj", "OBJ (bakekit)": folder / "bakekit.obj",
             "PLY binary": folder / "binary.ply", "PLY ASCII": folder / "ascii.ply", "GLB": folder / "high.glb"}
    paths["OBJ (Blender)"].write_bytes(blender_obj_bytes(mesh))
    write_mesh(paths["OBJ (bakekit)"], mesh)
    write_mesh(paths["PLY binary"], mesh)
    paths["PLY ASCII"].write_bytes(ascii_ply_bytes(mesh))
    write_mesh(paths["GLB"], mesh)
    return paths


def _best(fn, repeat: int):
    """``(best wall s, best CPU s, the last result)`` of ``repeat`` calls."""
    wall = cpu = float("inf")
    result = None
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        result = fn()
        wall, cpu = min(wall, time.perf_counter() - w0), min(cpu, time.process_time() - c0)
    return wall, cpu, result


def _corner_error(source, positions, faces) -> float | None:
    """The largest |read corner position - source corner position| (faces in the file's order)."""
    faces = np.asarray(faces)
    if faces.shape != source.faces.shape:
        return None
    return float(np.abs(np.asarray(positions, dtype=np.float64)[faces] - source.positions[source.faces]).max())


_CHILD = ("import sys, time\nt = time.perf_counter()\nfrom bakekit.io.meshes import read_mesh\n"
          "read_mesh(sys.argv[1])\nprint(time.perf_counter() - t, time.process_time(), 'trimesh' in sys.modules)\n")
_PEER_CHILD = ("import sys, time\nt = time.perf_counter()\nimport trimesh\n"
               "trimesh.load(sys.argv[1], process=False, force='mesh')\n"
               "print(time.perf_counter() - t, time.process_time(), 'trimesh' in sys.modules)\n")


def _whole_process(path: Path, child: str = _CHILD) -> tuple[float, float, float, bool]:
    """A fresh interpreter that imports bakekit (or trimesh: ``_PEER_CHILD``) and reads ``path``: (process
    wall s, import + read wall s, the process's CPU s, whether trimesh was imported)."""
    start = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", child, str(path)], capture_output=True, text=True, check=True)
    elapsed = time.perf_counter() - start
    inner, cpu, imported = out.stdout.split()
    return elapsed, float(inner), float(cpu), imported == "True"


def run(quick: bool = False) -> list[dict]:
    """Rows: each format read by bakekit and by trimesh (see the module docstring)."""
    from bakekit.io.meshes import read_mesh

    from .mesh import displaced_sphere

    segments = (180, 90) if quick else (720, 360)
    repeat, peer_repeat = (1, 1) if quick else (5, 2)
    mesh = displaced_sphere(*segments)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bakekit-meshio-") as tmp:
        paths = write_cases(Path(tmp), mesh)
        process, peer_process = {}, {}
        if not quick:  # first, before this process has touched the files' readers
            for label, path in paths.items():
                process[label] = [_whole_process(path) for _ in range(3)]
                peer_process[label] = [_whole_process(path, _PEER_CHILD)]
        ours = {}
        for label, path in paths.items():
            wall, cpu, read = _best(lambda: read_mesh(path), repeat)
            ours[label] = (wall, cpu, _corner_error(mesh, read.positions, read.faces))
        import trimesh

        for label, path in paths.items():
            wall, cpu, result = _best(lambda: trimesh.load(str(path), process=False, force="mesh"), peer_repeat)
            theirs = (wall, cpu, _corner_error(mesh, result.vertices, result.faces))
            for reader, (w, c, error) in (("bakekit", ours[label]), ("trimesh", theirs)):
                row = {"suite": SUITE, "method": f"read {label}, {reader}", "size": mesh.n_faces,
                       "compute_s": round(w, 4), "encode_s": None, "mpix": mesh.n_faces / 1e6,
                       "error": error, "error_unit": "max |corner position - source|", "cpu_s": round(c, 4),
                       "bytes": path.stat().st_size, "repeats": repeat if reader == "bakekit" else peer_repeat,
                       "load_average": round(os.getloadavg()[0], 2)}
                if reader == "bakekit":
                    row["vs_trimesh"] = round(theirs[0] / w, 1) if w > 0 else None  # wall, and CPU:
                    row["vs_trimesh_cpu"] = round(theirs[1] / c, 1) if c > 0 else None
                    if label.startswith("OBJ") and not quick:
                        row["target"] = "<= 0.4 s"
                runs = (process if reader == "bakekit" else peer_process).get(label)
                if runs:
                    row["whole_process_s"] = round(min(r[0] for r in runs), 4)
                    row["import_and_read_s"] = round(min(r[1] for r in runs), 4)
                    row["whole_process_cpu_s"] = round(min(r[2] for r in runs), 4)
                    row["trimesh_imported"] = any(r[3] for r in runs)
                rows.append(row)
    return rows


if __name__ == "__main__":  # python -m bakekit_cli.bench.meshio [--quick]
    print(json.dumps(run(quick="--quick" in sys.argv), indent=1))
