"""The split-sum DFG lookup table: GGX, height-correlated Smith visibility (CONVENTIONS.md §8).

Single scattering (Karis 2013, with the height-correlated V of Heitz 2014), per (NoV, alpha):

    A = integral (1 - Fc) V 4 (v.h)(n.l)/(n.h),   B = integral Fc V 4 (v.h)(n.l)/(n.h),   Fc = (1 - v.h)^5
    V = 0.5 / (NoV sqrt(NoL^2 (1 - a^2) + a^2) + NoL sqrt(NoV^2 (1 - a^2) + a^2)),  a = alpha = r^2

over half vectors h distributed as D(h)(n.h); ``specular = (F0 A + B) * prefiltered radiance``.
``multiscatter`` is Filament's table (its ``DFV_Multiscatter``): R = B and G = A + B, so a consumer
computes ``mix(R, G, F0)`` (= F0 A + B) and the energy compensation ``1 + F0 (1/G - 1)``.

The integral is computed by deterministic quadrature, not random samples: a midpoint rule in
sqrt(1 - xi), xi the GGX importance variable (cos^2 theta_h = (1 - xi)/(1 + (a^2 - 1) xi), so samples follow D(h)(n.h)) and in
the azimuth phi over [0, pi) (the integrand is even in phi). Layout: column i <-> NoV = (i + 0.5)/N, row j
(row 0 first in the file) <-> perceptual roughness r = (j + 0.5)/N.
"""
from __future__ import annotations

import numpy as np

LUT_KINDS = ("single", "multiscatter")
DEFAULT_SAMPLES = (48, 6)  # (xi midpoint, phi Gauss-Legendre) nodes per entry


def dfg_terms(nov: np.ndarray, roughness: float, samples: tuple[int, int] = DEFAULT_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` ``(n,) float64`` for cosines ``nov`` ``(n,)`` in (0, 1] at perceptual ``roughness`` in [0, 1].

    ``samples = (n_xi, n_phi)``: midpoint nodes in xi, Gauss-Legendre nodes in phi. For each ring of half
    vectors (one xi) the lit arc n.l > 0 is found in closed form, |phi| < arccos(c) with
    ``c = NoV (1/(2 cos) - cos) / (sin_v sin)``, and only that arc is integrated: the integrand is smooth
    on it, so a few nodes are exact to float precision and no sample falls below the horizon.
    """
    n_xi, n_phi = samples
    if n_xi < 1 or n_phi < 1:
        raise ValueError(f"samples: need at least one node per axis, got {samples}")
    nov = np.clip(np.asarray(nov, dtype=np.float64).reshape(-1), 1e-6, 1.0)[:, None, None]
    a = float(roughness) ** 2
    a2 = a * a
    # xi = 1 - u^2 with u on a midpoint grid: the integrand grows as 1/(n.h) ~ 1/sqrt(1 - xi) towards the
    # horizon of h, which this substitution (d xi = 2u du) makes smooth
    u = (np.arange(n_xi) + 0.5) / n_xi
    xi = 1.0 - u * u
    cos2 = (1.0 - xi) / (1.0 + (a2 - 1.0) * xi)
    cos_t = np.sqrt(cos2)[None, :, None]  # (1, n_xi, 1)
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos2))[None, :, None]
    sin_v = np.sqrt(np.maximum(0.0, 1.0 - nov * nov))
    # the lit arc of each ring: cos(phi) > c
    with np.errstate(divide="ignore", invalid="ignore"):
        c = nov * (0.5 / cos_t - cos_t) / (sin_v * sin_t)
    c = np.where(np.isfinite(c), c, np.where(0.5 / cos_t - cos_t > 0, 2.0, -2.0))
    phi_max = np.arccos(np.clip(c, -1.0, 1.0))  # (n, n_xi, 1)
    nodes, weights = np.polynomial.legendre.leggauss(n_phi)
    phi = phi_max * (0.5 * (nodes + 1.0))[None, None, :]  # (n, n_xi, n_phi)
    voh = sin_v * sin_t * np.cos(phi) + nov * cos_t  # v = (sin_v, 0, NoV), h = (sin cos phi, sin sin phi, cos)
    nol = np.maximum(2.0 * voh * cos_t - nov, 0.0)
    voh = np.clip(voh, 0.0, 1.0)
    vis = 0.5 / (nov * np.sqrt(nol * nol * (1.0 - a2) + a2) + nol * np.sqrt(nov * nov * (1.0 - a2) + a2) + 1e-300)
    g = vis * 4.0 * voh * nol / cos_t
    fc = (1.0 - voh) ** 5
    # the ring's share: its arc length phi_max / pi of the half ring, weights summing to 2 on [-1, 1]
    w = (phi_max / np.pi) * (0.5 * weights)[None, None, :] * (2.0 * u / n_xi)[None, :, None]
    return (g * (1.0 - fc) * w).sum(axis=(1, 2)), (g * fc * w).sum(axis=(1, 2))


def dfg_lut(size: int = 128, kind: str = "single", samples: tuple[int, int] = DEFAULT_SAMPLES,
            threads: int | None = None) -> np.ndarray:
    """The LUT ``(size, size, 2) float32``: ``[j, i]`` at r = (j + 0.5)/size, NoV = (i + 0.5)/size.

    ``kind="single"``: channels (A, B) (scale and bias of F0). ``kind="multiscatter"``: (B, A + B), Filament's.
    """
    from .parallel import map_blocks

    if kind not in LUT_KINDS:
        raise ValueError(f"kind: unknown LUT kind {kind!r}; valid: {', '.join(LUT_KINDS)}")
    if size < 1:
        raise ValueError(f"size: must be at least 1, not {size}")
    nov = (np.arange(size) + 0.5) / size
    out = np.empty((size, size, 2), dtype=np.float32)

    def row(j):
        A, B = dfg_terms(nov, (j + 0.5) / size, samples)
        out[j, :, 0], out[j, :, 1] = (A, B) if kind == "single" else (B, A + B)

    map_blocks(row, [(j,) for j in range(size)], threads=threads)
    return out
