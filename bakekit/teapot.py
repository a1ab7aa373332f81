"""The Utah teapot: Martin Newell's 32 bicubic Bezier patches (public domain), tessellated exactly.

The control net is the classic "teaset" data (306 points, 32 patches of 4 x 4 control points; rim, body,
handle, spout, lid and bottom). Every vertex is evaluated on its patch: position ``p(s, t)``, the analytic
partial derivatives ``p_s`` and ``p_t`` and the unit normal from their cross product, so normals and
tangents are those of the smooth surface, not of the triangles.

Orientation: the data is z-up; bakekit's teapot is y-up (x right, y up, spout towards +x), a rotation
``(x, y, z)_data -> (x, z, -y)``, and lifted so that its height is centred on y = 0 (the body spans
y in [-1.575, 1.575], x in [-3, 3.525]).

UVs (OpenGL convention, v up, CONVENTIONS.md §1): each group of four patches owns a horizontal band of the
unit square (:data:`UV_BANDS`); patch k of a group covers ``u in [1 - (k+1)/4, 1 - k/4]`` and the band's v
grows upwards on the body. The layout preserves orientation (seen from outside, u to the right and v up), so
every tangent has w = +1. Tangents are analytic: ``T = normalize(dp/du)`` projected off N, and
``w = sign((N x T) . dp/dv)`` so that ``B = w (N x T)`` points along increasing v (CONVENTIONS.md §7).

Degenerate places: the knob of the lid and the centre of the bottom are points where a whole row of control
points coincides, so ``p_s = 0`` there. Normals and tangents at those vertices are the limits, taken by
evaluating a tiny step (``1e-4`` in t) inside the patch; they are finite and unit.
"""
from __future__ import annotations

import numpy as np

# Patch table: 32 patches x 16 zero-based indices into _VERTICES, four rows of four control points.
_PATCHES = np.array(
    [int(x) for x in """
    0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15
    3 16 17 18 7 19 20 21 11 22 23 24 15 25 26 27
    18 28 29 30 21 31 32 33 24 34 35 36 27 37 38 39
    30 40 41 0 33 42 43 4 36 44 45 8 39 46 47 12
    12 13 14 15 48 49 50 51 52 53 54 55 56 57 58 59
    15 25 26 27 51 60 61 62 55 63 64 65 59 66 67 68
    27 37 38 39 62 69 70 71 65 72 73 74 68 75 76 77
    39 46 47 12 71 78 79 48 74 80 81 52 77 82 83 56
    56 57 58 59 84 85 86 87 88 89 90 91 92 93 94 95
    59 66 67 68 87 96 97 98 91 99 100 101 95 102 103 104
    68 75 76 77 98 105 106 107 101 108 109 110 104 111 112 113
    77 82 83 56 107 114 115 84 110 116 117 88 113 118 119 92
    120 121 122 123 124 125 126 127 128 129 130 131 132 133 134 135
    123 136 137 120 127 138 139 124 131 140 141 128 135 142 143 132
    132 133 134 135 144 145 146 147 148 149 150 151 68 152 153 154
    135 142 143 132 147 155 156 144 151 157 158 148 154 159 160 68
    161 162 163 164 165 166 167 168 169 170 171 172 173 174 175 176
    164 177 178 161 168 179 180 165 172 181 182 169 176 183 184 173
    173 174 175 176 185 186 187 188 189 190 191 192 193 194 195 196
    176 183 184 173 188 197 198 185 192 199 200 189 196 201 202 193
    203 203 203 203 206 207 208 209 210 210 210 210 211 212 213 214
    203 203 203 203 209 216 217 218 210 210 210 210 214 219 220 221
    203 203 203 203 218 223 224 225 210 210 210 210 221 226 227 228
    203 203 203 203 225 229 230 206 210 210 210 210 228 231 232 211
    211 212 213 214 233 234 235 236 237 238 239 240 241 242 243 244
    214 219 220 221 236 245 246 247 240 248 249 250 244 251 252 253
    221 226 227 228 247 254 255 256 250 257 258 259 253 260 261 262
    228 231 232 211 256 263 264 233 259 265 266 237 262 267 268 241
    269 269 269 269 278 279 280 281 274 275 276 277 270 271 272 273
    269 269 269 269 281 288 289 290 277 285 286 287 273 282 283 284
    269 269 269 269 290 297 298 299 287 294 295 296 284 291 292 293
    269 269 269 269 299 304 305 278 296 302 303 274 293 300 301 270
    """.split()],
    dtype=np.int64,
).reshape(32, 4, 4)

# 306 control points, z-up, as in the original data.
_VERTICES = np.array(
    [float(x) for x in """
    1.4 0 2.4  1.4 -0.784 2.4  0.784 -1.4 2.4  0 -1.4 2.4  1.3375 0 2.53125  1.3375 -0.749 2.53125
    0.749 -1.3375 2.53125  0 -1.3375 2.53125  1.4375 0 2.53125  1.4375 -0.805 2.53125
    0.805 -1.4375 2.53125  0 -1.4375 2.53125  1.5 0 2.4  1.5 -0.84 2.4  0.84 -1.5 2.4  0 -1.5 2.4
    -0.784 -1.4 2.4  -1.4 -0.784 2.4  -1.4 0 2.4  -0.749 -1.3375 2.53125  -1.3375 -0.749 2.53125
    -1.3375 0 2.53125  -0.805 -1.4375 2.53125  -1.4375 -0.805 2.53125  -1.4375 0 2.53125
    -0.84 -1.5 2.4  -1.5 -0.84 2.4  -1.5 0 2.4  -1.4 0.784 2.4  -0.784 1.4 2.4  0 1.4 2.4
    -1.3375 0.749 2.53125  -0.749 1.3375 2.53125  0 1.3375 2.53125  -1.4375 0.805 2.53125
    -0.805 1.4375 2.53125  0 1.4375 2.53125  -1.5 0.84 2.4  -0.84 1.5 2.4  0 1.5 2.4
    0.784 1.4 2.4  1.4 0.784 2.4  0.749 1.3375 2.53125  1.3375 0.749 2.53125  0.805 1.4375 2.53125
    1.4375 0.805 2.53125  0.84 1.5 2.4  1.5 0.84 2.4  1.75 0 1.875  1.75 -0.98 1.875
    0.98 -1.75 1.875  0 -1.75 1.875  2 0 1.35  2 -1.12 1.35  1.12 -2 1.35  0 -2 1.35  2 0 0.9
    2 -1.12 0.9  1.12 -2 0.9  0 -2 0.9  -0.98 -1.75 1.875  -1.75 -0.98 1.875  -1.75 0 1.875
    -1.12 -2 1.35  -2 -1.12 1.35  -2 0 1.35  -1.12 -2 0.9  -2 -1.12 0.9  -2 0 0.9  -1.75 0.98 1.875
    -0.98 1.75 1.875  0 1.75 1.875  -2 1.12 1.35  -1.12 2 1.35  0 2 1.35  -2 1.12 0.9  -1.12 2 0.9
    0 2 0.9  0.98 1.75 1.875  1.75 0.98 1.875  1.12 2 1.35  2 1.12 1.35  1.12 2 0.9  2 1.12 0.9
    2 0 0.45  2 -1.12 0.45  1.12 -2 0.45  0 -2 0.45  1.5 0 0.225  1.5 -0.84 0.225  0.84 -1.5 0.225
    0 -1.5 0.225  1.5 0 0.15  1.5 -0.84 0.15  0.84 -1.5 0.15  0 -1.5 0.15  -1.12 -2 0.45
    -2 -1.12 0.45  -2 0 0.45  -0.84 -1.5 0.225  -1.5 -0.84 0.225  -1.5 0 0.225  -0.84 -1.5 0.15
    -1.5 -0.84 0.15  -1.5 0 0.15  -2 1.12 0.45  -1.12 2 0.45  0 2 0.45  -1.5 0.84 0.225
    -0.84 1.5 0.225  0 1.5 0.225  -1.5 0.84 0.15  -0.84 1.5 0.15  0 1.5 0.15  1.12 2 0.45
    2 1.12 0.45  0.84 1.5 0.225  1.5 0.84 0.225  0.84 1.5 0.15  1.5 0.84 0.15  -1.6 0 2.025
    -1.6 -0.3 2.025  -1.5 -0.3 2.25  -1.5 0 2.25  -2.3 0 2.025  -2.3 -0.3 2.025  -2.5 -0.3 2.25
    -2.5 0 2.25  -2.7 0 2.025  -2.7 -0.3 2.025  -3 -0.3 2.25  -3 0 2.25  -2.7 0 1.8  -2.7 -0.3 1.8
    -3 -0.3 1.8  -3 0 1.8  -1.5 0.3 2.25  -1.6 0.3 2.025  -2.5 0.3 2.25  -2.3 0.3 2.025
    -3 0.3 2.25  -2.7 0.3 2.025  -3 0.3 1.8  -2.7 0.3 1.8  -2.7 0 1.575  -2.7 -0.3 1.575
    -3 -0.3 1.35  -3 0 1.35  -2.5 0 1.125  -2.5 -0.3 1.125  -2.65 -0.3 0.9375  -2.65 0 0.9375
    -2 -0.3 0.9  -1.9 -0.3 0.6  -1.9 0 0.6  -3 0.3 1.35  -2.7 0.3 1.575  -2.65 0.3 0.9375
    -2.5 0.3 1.125  -1.9 0.3 0.6  -2 0.3 0.9  1.7 0 1.425  1.7 -0.66 1.425  1.7 -0.66 0.6
    1.7 0 0.6  2.6 0 1.425  2.6 -0.66 1.425  3.1 -0.66 0.825  3.1 0 0.825  2.3 0 2.1
    2.3 -0.25 2.1  2.4 -0.25 2.025  2.4 0 2.025  2.7 0 2.4  2.7 -0.25 2.4  3.3 -0.25 2.4  3.3 0 2.4
    1.7 0.66 0.6  1.7 0.66 1.425  3.1 0.66 0.825  2.6 0.66 1.425  2.4 0.25 2.025  2.3 0.25 2.1
    3.3 0.25 2.4  2.7 0.25 2.4  2.8 0 2.475  2.8 -0.25 2.475  3.525 -0.25 2.49375  3.525 0 2.49375
    2.9 0 2.475  2.9 -0.15 2.475  3.45 -0.15 2.5125  3.45 0 2.5125  2.8 0 2.4  2.8 -0.15 2.4
    3.2 -0.15 2.4  3.2 0 2.4  3.525 0.25 2.49375  2.8 0.25 2.475  3.45 0.15 2.5125  2.9 0.15 2.475
    3.2 0.15 2.4  2.8 0.15 2.4  0 0 3.15  0 -0.002 3.15  0.002 0 3.15  0.8 0 3.15  0.8 -0.45 3.15
    0.45 -0.8 3.15  0 -0.8 3.15  0 0 2.85  0.2 0 2.7  0.2 -0.112 2.7  0.112 -0.2 2.7  0 -0.2 2.7
    -0.002 0 3.15  -0.45 -0.8 3.15  -0.8 -0.45 3.15  -0.8 0 3.15  -0.112 -0.2 2.7  -0.2 -0.112 2.7
    -0.2 0 2.7  0 0.002 3.15  -0.8 0.45 3.15  -0.45 0.8 3.15  0 0.8 3.15  -0.2 0.112 2.7
    -0.112 0.2 2.7  0 0.2 2.7  0.45 0.8 3.15  0.8 0.45 3.15  0.112 0.2 2.7  0.2 0.112 2.7
    0.4 0 2.55  0.4 -0.224 2.55  0.224 -0.4 2.55  0 -0.4 2.55  1.3 0 2.55  1.3 -0.728 2.55
    0.728 -1.3 2.55  0 -1.3 2.55  1.3 0 2.4  1.3 -0.728 2.4  0.728 -1.3 2.4  0 -1.3 2.4
    -0.224 -0.4 2.55  -0.4 -0.224 2.55  -0.4 0 2.55  -0.728 -1.3 2.55  -1.3 -0.728 2.55
    -1.3 0 2.55  -0.728 -1.3 2.4  -1.3 -0.728 2.4  -1.3 0 2.4  -0.4 0.224 2.55  -0.224 0.4 2.55
    0 0.4 2.55  -1.3 0.728 2.55  -0.728 1.3 2.55  0 1.3 2.55  -1.3 0.728 2.4  -0.728 1.3 2.4
    0 1.3 2.4  0.224 0.4 2.55  0.4 0.224 2.55  0.728 1.3 2.55  1.3 0.728 2.55  0.728 1.3 2.4
    1.3 0.728 2.4  0 0 0  1.5 0 0.15  1.5 0.84 0.15  0.84 1.5 0.15  0 1.5 0.15  1.5 0 0.075
    1.5 0.84 0.075  0.84 1.5 0.075  0 1.5 0.075  1.425 0 0  1.425 0.798 0  0.798 1.425 0
    0 1.425 0  -0.84 1.5 0.15  -1.5 0.84 0.15  -1.5 0 0.15  -0.84 1.5 0.075  -1.5 0.84 0.075
    -1.5 0 0.075  -0.798 1.425 0  -1.425 0.798 0  -1.425 0 0  -1.5 -0.84 0.15  -0.84 -1.5 0.15
    0 -1.5 0.15  -1.5 -0.84 0.075  -0.84 -1.5 0.075  0 -1.5 0.075  -1.425 -0.798 0
    -0.798 -1.425 0  0 -1.425 0  0.84 -1.5 0.15  1.5 -0.84 0.15  0.84 -1.5 0.075  1.5 -0.84 0.075
    0.798 -1.425 0  1.425 -0.798 0
    """.split()],
    dtype=np.float64,
).reshape(306, 3)

PATCH_GROUPS: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("rim", (0, 1, 2, 3)),
    ("body-upper", (4, 5, 6, 7)),
    ("body-lower", (8, 9, 10, 11)),
    ("handle", (12, 13, 14, 15)),
    ("spout", (16, 17, 18, 19)),
    ("lid-top", (20, 21, 22, 23)),
    ("lid-lower", (24, 25, 26, 27)),
    ("bottom", (28, 29, 30, 31)),
)
"""The eight groups of four patches, in data order."""

UV_BANDS: dict[str, tuple[float, float]] = {
    "bottom": (0.0, 0.0625),
    "body-lower": (0.0625, 0.3125),
    "body-upper": (0.3125, 0.5625),
    "rim": (0.5625, 0.625),
    "lid-lower": (0.625, 0.6875),
    "lid-top": (0.6875, 0.75),
    "handle": (0.75, 0.875),
    "spout": (0.875, 1.0),
}
"""v range ``(v0, v1)`` of each group's band; patch parameter t = 0 maps to v1 (rows run downwards on the body)."""

# rotation z-up -> y-up: (x, y, z) -> (x, z, -y), then centre the height on 0
_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
_HEIGHT_OFFSET = np.array([0.0, -1.575, 0.0])
_DEGENERATE_STEP = 1e-4


def control_points() -> np.ndarray:
    """The 32 patches' control points, ``(32, 4, 4, 3) float64``, y-up and centred (see the module doc)."""
    return _VERTICES[_PATCHES] @ _TO_Y_UP.T + _HEIGHT_OFFSET


def _bernstein(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cubic Bernstein basis and its derivative at ``t`` ``(K,)``: two ``(K, 4)`` arrays."""
    t = np.asarray(t, dtype=np.float64)
    s = 1.0 - t
    basis = np.stack([s**3, 3 * t * s**2, 3 * t**2 * s, t**3], axis=-1)
    derivative = np.stack([-3 * s**2, 3 * (s**2 - 2 * t * s), 3 * (2 * t * s - t**2), 3 * t**2], axis=-1)
    return basis, derivative


def evaluate_patches(control: np.ndarray, s: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bezier patches at parameters ``(s, t)``: ``p, p_s, p_t``, each ``(P, K, 3)``.

    ``control``: ``(P, 4, 4, 3)`` with ``control[p, i, j]`` row i (parameter t) and column j (parameter s).
    ``s``, ``t``: ``(K,)`` in [0, 1].
    """
    bs, dbs = _bernstein(s)
    bt, dbt = _bernstein(t)
    p = np.einsum("ki,kj,pijc->pkc", bt, bs, control)
    p_s = np.einsum("ki,kj,pijc->pkc", bt, dbs, control)
    p_t = np.einsum("ki,kj,pijc->pkc", dbt, bs, control)
    return p, p_s, p_t


def _derivatives_at(control: np.ndarray, s: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``p_s, p_t`` ``(K, 3)`` of patch ``control[k]`` ``(K, 4, 4, 3)`` at its own ``(s[k], t[k])``."""
    bs, dbs = _bernstein(s)
    bt, dbt = _bernstein(t)
    return np.einsum("ki,kj,kijc->kc", bt, dbs, control), np.einsum("ki,kj,kijc->kc", dbt, bs, control)


def _outward_normal(p_s: np.ndarray, p_t: np.ndarray) -> np.ndarray:
    # The data's rows run from the top down and its columns clockwise seen from above: p_s x p_t points out.
    return np.cross(p_s, p_t)


def teapot(segments: int = 8) -> dict:
    """Tessellate the teapot with ``segments x segments`` quads (two triangles each) per patch.

    Returns a dict of float64 / int64 arrays, vertices not shared between patches:
    ``positions (V, 3)``, ``faces (F, 3)`` counter-clockwise seen from outside, ``normals (V, 3)`` unit,
    ``uvs (V, 2)`` (v up, §1), ``tangents (V, 4)`` (unit T orthogonal to N, and w = +-1, §7).
    ``V = 32 (segments + 1)^2``, ``F = 64 segments^2``.
    """
    n = int(segments)
    if n < 1:
        from .errors import OptionError

        raise OptionError(f"teapot segments must be at least 1, not {segments}", "segments")
    from .limits import check_surface_quads

    check_surface_quads(32 * n * n, f"the teapot at {n} segments per patch side (32 patches)", "segments")
    control = control_points()
    grid = np.linspace(0.0, 1.0, n + 1)
    s = np.tile(grid, n + 1)  # column index fastest
    t = np.repeat(grid, n + 1)
    p, p_s, p_t = evaluate_patches(control, s, t)
    normal = _outward_normal(p_s, p_t)

    # Degenerate rows (the lid's knob, the bottom's centre): take the limit a tiny step inside the patch.
    length = np.linalg.norm(normal, axis=-1)
    degenerate = length < 1e-9 * max(1.0, float(np.abs(control).max()))
    if np.any(degenerate):
        pi, ki = np.nonzero(degenerate)
        t_in = np.clip(t[ki], _DEGENERATE_STEP, 1.0 - _DEGENERATE_STEP)
        ps_in, pt_in = _derivatives_at(control[pi], s[ki], t_in)
        normal[pi, ki] = _outward_normal(ps_in, pt_in)
        p_s[pi, ki] = ps_in
        p_t[pi, ki] = pt_in
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)

    # UVs: u = 1 - (k + s) / 4 within the group (the data's columns run clockwise seen from above, so u runs
    # anticlockwise), v = v1 - t (v1 - v0) within the group's band: orientation-preserving, w = +1.
    uv = np.empty(p.shape[:2] + (2,))
    du_ds = np.full(32, -0.25)
    dv_dt = np.empty(32)
    for name, patches in PATCH_GROUPS:
        v0, v1 = UV_BANDS[name]
        for k, patch in enumerate(patches):
            uv[patch, :, 0] = 1.0 - (k + s) / 4.0
            uv[patch, :, 1] = v1 - t * (v1 - v0)
            dv_dt[patch] = -(v1 - v0)
    p_u = p_s / du_ds[:, None, None]
    p_v = p_t / dv_dt[:, None, None]

    tangent = p_u - np.sum(p_u * normal, axis=-1, keepdims=True) * normal
    tangent /= np.linalg.norm(tangent, axis=-1, keepdims=True)
    w = np.where(np.sum(np.cross(normal, tangent) * p_v, axis=-1) >= 0.0, 1.0, -1.0)

    # faces: two triangles per grid quad, counter-clockwise about the outward normal
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")  # i: row (t), j: column (s)
    a = (i * (n + 1) + j).ravel()
    b = a + 1
    c = a + (n + 1)
    d = c + 1
    local = np.concatenate([np.stack([a, b, c], axis=1), np.stack([b, d, c], axis=1)], axis=0)
    offsets = (np.arange(32) * (n + 1) ** 2)[:, None, None]
    faces = (local[None] + offsets).reshape(-1, 3)

    return {
        "positions": p.reshape(-1, 3),
        "faces": faces.astype(np.int64),
        "normals": normal.reshape(-1, 3),
        "uvs": uv.reshape(-1, 2),
        "tangents": np.concatenate([tangent, w[..., None]], axis=-1).reshape(-1, 4),
    }
