"""Spherical harmonics, 3 bands, of environments (CONVENTIONS.md §8): projection, irradiance, evaluation.

The basis is the real orthonormal one in the (x, y, z) of the GL world frame (y up), in the order
(l, m) = (0,0), (1,-1), (1,0), (1,1), (2,-2), (2,-1), (2,0), (2,1), (2,2)::

    Y00 = 0.282095          Y1-1 = 0.488603 y     Y10 = 0.488603 z      Y11 = 0.488603 x
    Y2-2 = 1.092548 xy      Y2-1 = 1.092548 yz    Y20 = 0.315392 (3z^2 - 1)
    Y21 = 1.092548 xz       Y22 = 0.546274 (x^2 - y^2)

Radiance coefficients are ``L_lm = integral of L(l) Y_lm(l) dl``; the irradiance ``E(n) = sum A_l L_lm Y_lm(n)``
with ``A_0 = pi``, ``A_1 = 2 pi / 3``, ``A_2 = pi / 4`` (Ramamoorthi & Hanrahan 2001). E is the irradiance;
a white Lambert surface reflects ``E / pi``, which is what bakekit's irradiance cube stores.
"""
from __future__ import annotations

import math

import numpy as np

SH_BANDS = 3
SH_ORDER: tuple[tuple[int, int], ...] = ((0, 0), (1, -1), (1, 0), (1, 1), (2, -2), (2, -1), (2, 0), (2, 1), (2, 2))
# exact values of the constants the table above rounds to six digits
_C0 = 0.5 * math.sqrt(1.0 / math.pi)
_C1 = math.sqrt(3.0 / (4.0 * math.pi))
_C2 = 0.5 * math.sqrt(15.0 / math.pi)
_C20 = 0.25 * math.sqrt(5.0 / math.pi)
_C22 = 0.25 * math.sqrt(15.0 / math.pi)
BAND_FACTORS = (math.pi, 2.0 * math.pi / 3.0, math.pi / 4.0)
"""A_l: the clamped-cosine kernel's band factors, E_lm = A_l L_lm."""


def sh_basis(directions: np.ndarray) -> np.ndarray:
    """The nine basis functions at unit ``directions`` ``(..., 3)``: ``(..., 9) float64``, in :data:`SH_ORDER`."""
    d = np.asarray(directions, dtype=np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([
        np.full(x.shape, _C0), _C1 * y, _C1 * z, _C1 * x,
        _C2 * x * y, _C2 * y * z, _C20 * (3.0 * z * z - 1.0), _C2 * x * z, _C22 * (x * x - y * y),
    ], axis=-1)


def project(directions: np.ndarray, solid_angles: np.ndarray, radiance: np.ndarray) -> np.ndarray:
    """Radiance coefficients ``(9, C) float64``: the quadrature ``sum L Y_lm dOmega`` over given texels.

    ``directions`` ``(n, 3)`` unit, ``solid_angles`` ``(n,)`` steradians (summing to 4 pi for a whole
    sphere), ``radiance`` ``(n, C)``. Exact for texel-constant radiance up to the variation of Y_lm
    inside a texel (second order in the texel size).
    """
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    w = np.asarray(solid_angles, dtype=np.float64).reshape(-1)
    L = np.asarray(radiance, dtype=np.float64).reshape(d.shape[0], -1)
    if w.shape[0] != d.shape[0]:
        raise ValueError(f"solid_angles: {w.shape[0]} values for {d.shape[0]} directions")
    out = np.zeros((9, L.shape[1]))
    block = 65536
    for start in range(0, d.shape[0], block):
        sl = slice(start, start + block)
        out += (sh_basis(d[sl]) * w[sl, None]).T @ L[sl]
    return out


def irradiance_coefficients(radiance_coefficients: np.ndarray) -> np.ndarray:
    """``E_lm = A_l L_lm`` ``(9, C)``: the coefficients of the irradiance E(n) (not divided by pi)."""
    L = np.asarray(radiance_coefficients, dtype=np.float64)
    if L.shape[0] != 9:
        raise ValueError(f"radiance_coefficients: expected 9 rows (3 bands), got {L.shape[0]}")
    factors = np.array([BAND_FACTORS[lm[0]] for lm in SH_ORDER])
    return L * factors[:, None]


def evaluate(coefficients: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """``sum c_lm Y_lm(d)`` at ``directions`` ``(..., 3)``: ``(..., C) float64``."""
    c = np.asarray(coefficients, dtype=np.float64)
    return sh_basis(directions) @ c
