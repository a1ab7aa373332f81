"""Peers side by side: the same job through bakekit and through another tool, in the same run, and the ratio.

* **OpenCV** (``opencv-python-headless``): height -> normal with a 3 x 3 Sobel, ``cv2.Sobel`` for both
  gradients and the normal built from them, against ``bakekit.height.height_to_normals(method="sobel")``.
* **py360convert**: panorama -> six cube faces, bilinear, ``py360convert.e2c`` against
  ``bakekit.cubemap.environment_to_faces``.
* **Filament's cmgen** (Debian ``libfilament-tools``): found on PATH or not; its IBL job belongs to the
  ``ibl`` suite, which calls :func:`cmgen_path` and :func:`run_cmgen` (the hook) and adds its rows.

Each row holds both times (best of a few runs), ``ratio`` = peer time / bakekit time (above 1: bakekit
is faster), and both errors against the analytic truth. A peer that is not installed gives one row with
``skipped`` saying how to install it (``pip install 'bakekit[bench-peers]'``).
"""
from __future__ import annotations

import shutil
import subprocess
import time

import numpy as np

from .harness import best_time

INSTALL_PEERS = "pip install 'bakekit[bench-peers]'"
INSTALL_CMGEN = "apt-get install libfilament-tools"
COLUMNS = ("peer", "peer_s", "ratio", "peer_error")
CHART = False  # one job per peer, each in its own unit: the table says it all


def _skipped(method: str, text: str) -> dict:
    return {"suite": "peers", "method": method, "size": None, "compute_s": None, "encode_s": None, "mpix": None,
            "error": None, "error_unit": None, "skipped": text}


def _row(method, peer, size, mpix, ours, theirs, error, peer_error, unit, note):
    return {"suite": "peers", "method": method, "peer": peer, "size": size, "compute_s": ours, "encode_s": None,
            "mpix": mpix, "peer_s": theirs, "ratio": theirs / ours, "error": error,
            "peer_error": peer_error, "error_unit": unit, "note": note,
            "summary": f"bakekit {ours:.3g} s, {peer} {theirs:.3g} s (peer / bakekit {theirs / ours:.2f}); "
                       f"error {error:.3g} against {peer_error:.3g} ({unit})"}


def opencv_sobel_rows(quick: bool) -> list[dict]:
    try:
        import cv2
    except ImportError:
        return [_skipped("height -> normal, Sobel (OpenCV)", f"OpenCV not installed: {INSTALL_PEERS}")]
    from bakekit.height import height_to_normals

    from .normal import interior_error, sinusoid_field

    size = 256 if quick else 2048
    h, n_true = sinusoid_field(size, 1 / 32, kind="product")
    h32 = h.astype(np.float32)

    def peer():
        # Sobel's 3 x 3 kernel sums to 8 times the derivative; y = +v towards row 0 (CONVENTIONS.md §2)
        gx = cv2.Sobel(h32, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8, borderType=cv2.BORDER_REPLICATE)
        gy = cv2.Sobel(h32, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8, borderType=cv2.BORDER_REPLICATE)
        length = cv2.sqrt(cv2.add(cv2.add(cv2.multiply(gx, gx), cv2.multiply(gy, gy)), 1.0))
        return cv2.merge([cv2.divide(-gx, length), cv2.divide(gy, length), cv2.divide(1.0, length)])

    def ours():
        return height_to_normals(h32, method="sobel", edges="clamp")

    repeat = 2 if quick else 5
    t_ours, t_peer = best_time(ours, repeat), best_time(peer, repeat)
    e_ours = float(interior_error(ours(), n_true).mean())
    e_peer = float(interior_error(np.asarray(peer(), dtype=np.float64), n_true).mean())
    return [_row("height -> normal, Sobel (OpenCV)", f"opencv {cv2.__version__}", size, size * size / 1e6, t_ours,
                 t_peer, e_ours, e_peer, "mean angular error, deg",
                 "product sinusoid 1/32 cycles per texel, float32 in, float32 unit normals out")]


_DIHEDRAL = (lambda f: f, lambda f: f[::-1], lambda f: f[:, ::-1], lambda f: f[::-1, ::-1],
             lambda f: f.swapaxes(0, 1), lambda f: f.swapaxes(0, 1)[::-1], lambda f: f.swapaxes(0, 1)[:, ::-1],
             lambda f: f.swapaxes(0, 1)[::-1, ::-1])


def _best_match_error(faces: np.ndarray, truth: np.ndarray) -> float:
    """Max abs error of six faces in another tool's face order and orientation: each face against the truth
    face and flip or rotation that fits it best (the tools' face tables differ; the values should not)."""
    worst = 0.0
    for face in faces:
        worst = max(worst, min(float(np.abs(op(face) - t).max()) for t in truth for op in _DIHEDRAL))
    return worst


def py360_rows(quick: bool) -> list[dict]:
    try:
        import py360convert
    except ImportError:
        return [_skipped("panorama -> faces, bilinear (py360convert)", f"py360convert not installed: {INSTALL_PEERS}")]
    from importlib.metadata import version

    from bakekit.cubemap import Environment, environment_to_faces

    from .cubemap import analytic_panorama, analytic_faces

    h, w, n = (256, 512, 128) if quick else (1024, 2048, 512)
    pano = analytic_panorama(h, w)

    def ours():
        return environment_to_faces(Environment("latlong", pano), n, "bilinear")

    def peer():
        return np.stack(py360convert.e2c(pano, face_w=n, mode="bilinear", cube_format="list"))

    repeat = 1 if quick else 3
    t_ours, t_peer = best_time(ours, repeat), best_time(peer, repeat)
    truth = analytic_faces(n)
    e_ours = float(np.abs(ours() - truth).max())
    e_peer = _best_match_error(peer().astype(np.float32), truth)
    return [_row("panorama -> faces, bilinear (py360convert)", f"py360convert {version('py360convert')}", n,
                 6 * n * n / 1e6, t_ours, t_peer, e_ours, e_peer, "max abs error (radiance ~1)",
                 f"{w}x{h} float32 panorama of a smooth analytic environment, six {n}^2 faces")]


def cmgen_path() -> str | None:
    """Filament's ``cmgen`` on PATH, or None."""
    return shutil.which("cmgen")


def run_cmgen(args: list[str], cwd=None) -> float:
    """Run ``cmgen ARGS`` (the hook for the ibl suite); return its wall time in seconds."""
    from bakekit.errors import BakeError

    exe = cmgen_path()
    if exe is None:
        raise BakeError(f"cmgen not found on PATH: {INSTALL_CMGEN}")
    start = time.perf_counter()
    proc = subprocess.run([exe, *map(str, args)], cwd=cwd, capture_output=True, text=True)
    elapsed = time.perf_counter() - start
    if proc.returncode != 0:
        raise BakeError(f"cmgen {' '.join(map(str, args))} failed: {proc.stderr.strip()[-300:]}")
    return elapsed


def cmgen_rows() -> list[dict]:
    from . import SUITES

    if cmgen_path() is None:
        return [_skipped("IBL prefilter (Filament cmgen)", f"cmgen not found on PATH: {INSTALL_CMGEN}")]
    if "ibl" not in SUITES:
        return [_skipped("IBL prefilter (Filament cmgen)",
                         f"cmgen found at {cmgen_path()}; bakekit has no ibl suite yet to compare it with")]
    return []  # the ibl suite runs the cmgen job through run_cmgen and reports the ratio itself


def run(quick: bool = False) -> list[dict]:
    return opencv_sobel_rows(quick) + py360_rows(quick) + cmgen_rows()
