"""Mip chains against analytic truth: GL's sizes, exact footprints, flat stays flat, vMF on a checkerboard."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bakekit import mips
from bakekit.encode import decode_vectors, encode_vectors, quantise
from bakekit.errors import OptionError


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def footprint_mask(n0, nk, i):
    """Level-0 texels along one axis whose centres fall in level-k texel i's interval [i n0/nk, (i+1) n0/nk)."""
    c = np.arange(n0) + 0.5
    return (c >= i * n0 / nk) & (c < (i + 1) * n0 / nk)


@pytest.mark.parametrize("w, h, expect", [
    (1, 1, [(1, 1)]),
    (8, 8, [(8, 8), (4, 4), (2, 2), (1, 1)]),
    (5, 3, [(5, 3), (2, 1), (1, 1)]),
    (7, 1, [(7, 1), (3, 1), (1, 1)]),
    (640, 360, [(640 >> k or 1, max(1, 360 >> k)) for k in range(10)]),
])
def test_level_sizes_follow_gl_floor_rule(w, h, expect):
    assert mips.level_sizes(w, h) == expect
    assert mips.mip_count(w, h) == len(expect) == int(np.floor(np.log2(max(w, h)))) + 1


def test_bad_sizes_and_names_are_refused():
    with pytest.raises(OptionError, match="levels"):
        mips.level_sizes(8, 8, 5)
    with pytest.raises(OptionError, match="mip_filter"):
        mips.filtered_means(np.zeros((4, 4, 3)), filter="lanczos")
    with pytest.raises(OptionError, match="variance"):
        mips.added_alpha_squared(np.ones(3), "beckmann")


@given(st.integers(1, 300), st.integers(0, 9))
@settings(max_examples=200, deadline=None)
def test_footprints_tile_level_zero_and_match_the_centre_rule(n0, k):
    nk = max(1, n0 >> k)
    starts = mips.footprint_starts(n0, nk)
    assert len(starts) == nk and starts[0] == 0
    ends = np.r_[starts[1:], n0]
    assert (ends > starts).all()
    for i in range(nk):
        mask = footprint_mask(n0, nk, i)
        assert mask[starts[i]:ends[i]].all() and mask.sum() == ends[i] - starts[i]
    if n0 % (1 << k) == 0:  # power-of-two footprint: exactly the 2^k texels
        assert (np.diff(ends - starts) == 0).all() and (ends - starts)[0] == 1 << k


@pytest.mark.parametrize("shape", [(16, 16), (13, 7), (1, 9), (64, 48)])
def test_box_level_is_the_mean_over_its_level_zero_footprint(shape, rng):
    img = rng.normal(size=shape + (3,)).astype(np.float32)
    levels = mips.filtered_means(img)
    h0, w0 = shape
    for hk_wk, level in zip(mips.level_sizes(w0, h0), levels):
        wk, hk = hk_wk
        assert level.shape == (hk, wk, 3)
        for j in range(hk):
            for i in range(wk):
                sel = img[footprint_mask(h0, hk, j)][:, footprint_mask(w0, wk, i)].astype(np.float64)
                np.testing.assert_allclose(level[j, i], sel.reshape(-1, 3).mean(0), rtol=0, atol=2e-6)


def test_level_mean_normal_is_the_renormalised_footprint_average(rng):
    n = unit(rng.normal(size=(32, 16, 3)) + [0, 0, 2.5])  # power of two: footprints are 2^k blocks
    chain = mips.normal_mips(n)
    for nk, rk in zip(chain.normals, chain.mean_length):
        hk, wk = nk.shape[:2]
        block = n.reshape(hk, 32 // hk, wk, 16 // wk, 3).mean(axis=(1, 3))
        length = np.linalg.norm(block, axis=-1)
        np.testing.assert_allclose(rk, length, atol=2e-6)
        np.testing.assert_allclose(nk, block / length[..., None], atol=2e-6)
        # and the stored 16-bit texels equal the rounding of that truth
        stored = quantise(encode_vectors(nk), "16")
        truth = quantise(encode_vectors(block / length[..., None]), "16")
        assert np.abs(stored.astype(int) - truth.astype(int)).max() <= 1


@pytest.mark.parametrize("shape", [(64, 64), (37, 20), (1, 33)])
@pytest.mark.parametrize("filter", mips.MIP_FILTERS)
def test_flat_map_is_exactly_flat_at_every_level(shape, filter):
    flat8 = np.zeros(shape + (3,), dtype=np.uint8) + np.array([128, 128, 255], dtype=np.uint8)
    decoded = decode_vectors(flat8 / 255.0)
    chain = mips.normal_mips(decoded, filter=filter)
    assert len(chain.normals) == mips.mip_count(shape[1], shape[0])
    for level in chain.normals:
        assert (quantise(encode_vectors(level), "8") == [128, 128, 255]).all()
    exact = mips.normal_mips(np.broadcast_to([0.0, 0.0, 1.0], shape + (3,)), filter=filter)
    for level, r in zip(exact.normals, exact.mean_length):
        assert (level == [0, 0, 1]).all() and (r == 1).all()
        assert (quantise(encode_vectors(level), "16") == [32768, 32768, 65535]).all()


def test_mip_from_mip_would_drift_but_level_zero_does_not():
    """The control: averaging encoded 8-bit values and truncating, level after level, walks 128 down."""
    flat = np.full((16, 16, 3), [128, 128, 255], dtype=np.float64)
    level = flat
    for _ in range(4):
        level = np.floor(level.reshape(level.shape[0] // 2, 2, level.shape[1] // 2, 2, 3).mean(axis=(1, 3)) * 0.999)
    assert level[0, 0, 0] < 128  # a truncating chain drifts; ours (above) stays at 128


def test_checkerboard_of_two_normals_gives_known_mean_length_and_kappa():
    theta = np.radians(20.0)
    a = [np.sin(theta), 0.0, np.cos(theta)]
    b = [-np.sin(theta), 0.0, np.cos(theta)]
    yy, xx = np.mgrid[0:32, 0:32]
    n = np.where(((xx + yy) % 2 == 0)[..., None], a, b)
    chain = mips.normal_mips(n)
    r_true = np.cos(theta)
    kappa_true = (3 * r_true - r_true ** 3) / (1 - r_true ** 2)
    for level, r in zip(chain.normals[1:], chain.mean_length[1:]):
        np.testing.assert_allclose(r, r_true, atol=1e-6)
        np.testing.assert_allclose(level, np.broadcast_to([0, 0, 1], level.shape), atol=1e-6)
        np.testing.assert_allclose(mips.vmf_kappa(r), kappa_true, rtol=1e-4)
    rough = mips.roughness_mips(chain.mean_length, 0.3, "vmf")
    alpha2 = 0.3 ** 4 + 2.0 / kappa_true
    np.testing.assert_allclose(rough[0], 0.3, atol=1e-7)
    np.testing.assert_allclose(rough[1], alpha2 ** 0.25, rtol=1e-4)
    tok = mips.roughness_mips(chain.mean_length, 0.3, "toksvig")
    np.testing.assert_allclose(tok[2], (0.3 ** 4 + (1 - r_true) / r_true) ** 0.25, rtol=1e-4)


def test_vmf_limits():
    assert mips.vmf_kappa(1.0) == np.inf and mips.added_alpha_squared(1.0) == 0.0
    assert mips.vmf_kappa(0.0) == 0.0 and mips.added_alpha_squared(0.0) == np.inf
    r = np.linspace(0.01, 0.99, 50)
    assert (np.diff(mips.added_alpha_squared(r)) < 0).all()  # more spread, more roughness
    rough = mips.roughness_mips([np.ones((2, 2)), np.zeros((1, 1))], 0.2)
    assert rough[1][0, 0] == 1.0  # clamped: a fully spread footprint is as rough as GGX goes


def test_roughness_map_is_filtered_in_alpha_squared():
    rmap = np.zeros((4, 4), dtype=np.float32)
    rmap[:, :2] = 1.0
    ones = [np.ones((4 >> k, 4 >> k), dtype=np.float32) for k in range(3)]
    rough = mips.roughness_mips(ones, rmap)
    np.testing.assert_allclose(rough[2], 0.5 ** 0.25, rtol=1e-6)  # mean alpha^2 = 0.5
    with pytest.raises(OptionError, match="roughness"):
        mips.roughness_mips(ones, rmap[:2])


def test_kaiser_preserves_constants_and_smooths_like_nvtt():
    const = np.full((40, 24, 2), 0.25, dtype=np.float32)
    for level in mips.color_mips(const, filter="kaiser"):
        np.testing.assert_allclose(level, 0.25, atol=1e-6)
    w = mips.kaiser_weights(64, 32).toarray()
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)
    # symmetric about each output centre away from the edges, and sinc-shaped: negative lobes exist
    row = w[16]
    centre = 2 * 16 + 1  # between source texels 32 and 33 (centre 33.0 in texel units)
    np.testing.assert_allclose(row[centre - 6:centre], row[centre:centre + 6][::-1], atol=1e-12)
    assert row.min() < 0
    # a linear ramp is reproduced exactly inside (a symmetric kernel of sum 1 keeps linear functions)
    ramp = np.tile(np.arange(64, dtype=np.float32)[None, :, None], (8, 1, 1))
    lvl = mips.color_mips(ramp, levels=2, filter="kaiser")[1]
    np.testing.assert_allclose(lvl[0, 4:-4, 0], (np.arange(32) * 2 + 0.5)[4:-4], atol=1e-4)


def test_colour_is_averaged_linearly():
    img = np.zeros((2, 2, 3), dtype=np.float32)
    img[0, 0] = 4.0  # an HDR sun texel
    assert mips.color_mips(img)[1][0, 0].tolist() == [1.0, 1.0, 1.0]


def test_zero_background_stays_zero_and_shortens_its_neighbours():
    n = np.zeros((8, 8, 3), dtype=np.float32)
    n[:4, :4] = (0.0, 0.0, 1.0)  # one covered quarter, the rest uncovered (a mesh bake's background)
    chain = mips.normal_mips(n, assume_unit=True)
    assert (chain.normals[0] == n).all()
    assert (chain.normals[1][2:, 2:] == 0).all() and (chain.mean_length[1][2:, 2:] == 0).all()
    assert (chain.normals[3] == [0, 0, 1]).all() and chain.mean_length[3][0, 0] == 0.25


def _streamed(n, levels=None, lengths=True):
    """``box_normal_mips`` over the array ``n`` (unit vectors), collected per level: (normals, lengths)."""
    h, w = n.shape[:2]
    sizes = mips.level_sizes(w, h, levels)
    out = [np.full((hk, wk, 3), np.nan, np.float32) for wk, hk in sizes]

    def rows(r0, r1):
        block = np.array(n[r0:r1], dtype=np.float32)
        return block[..., 0], block[..., 1], block[..., 2]

    def emit(k, r0, r1, x, y, z):
        assert np.isnan(out[k][r0:r1]).all()  # each row once
        out[k][r0:r1] = np.stack([x, y, z], -1)

    r = mips.box_normal_mips(rows, w, h, levels, emit, lengths=lengths)
    return out, r


@pytest.mark.parametrize("shape", [(64, 64), (32, 128), (256, 8), (1, 16), (4, 1), (128, 128)])
def test_streamed_chain_has_the_bits_of_the_whole_chain(shape, rng):
    """Built row block by row block from sums of sums, the chain is bit for bit the whole-array chain (the
    same footprint sums, added in the same order), lengths included; also with fewer levels, and with
    zero vectors (a mesh bake's background) in it."""
    n = unit(rng.normal(size=shape + (3,)) + [0, 0, 2]).astype(np.float32)
    n[: shape[0] // 3, : shape[1] // 2] = 0.0
    whole = mips.normal_mips(n, assume_unit=True)
    got, lengths = _streamed(n)
    assert len(got) == len(whole.normals)
    for k, (a, b) in enumerate(zip(got, whole.normals)):
        assert a.tobytes() == b.tobytes(), k
        assert lengths[k].tobytes() == whole.mean_length[k].tobytes(), k
    few, none = _streamed(n, levels=2, lengths=False)
    assert none is None and len(few) == 2 and few[1].tobytes() == whole.normals[1].tobytes()


def test_streamed_chain_does_not_depend_on_the_thread_count(rng, monkeypatch):
    from bakekit import parallel

    n = unit(rng.normal(size=(256, 64, 3)) + [0, 0, 1]).astype(np.float32)
    many, _ = _streamed(n)
    monkeypatch.setattr(parallel, "available_cpus", lambda: 1)
    one, _ = _streamed(n)
    assert all(a.tobytes() == b.tobytes() for a, b in zip(many, one))


def test_streamed_chain_needs_power_of_two_sides():
    assert mips.streams(64, 16) and not mips.streams(48, 16) and not mips.streams(64, 16, "kaiser")
    with pytest.raises(OptionError, match="power-of-two"):
        mips.box_normal_mips(lambda r0, r1: None, 48, 16, None, lambda *a: None)


def test_height_rows_are_the_height_normals(rng):
    """``normal_rows`` (the streamed source) gives height_to_normals' values, bit for bit, per method."""
    from bakekit.height import height_to_normals, normal_rows

    h = rng.random((40, 24)).astype(np.float32)
    for method, edges in (("central", "clamp"), ("central", "wrap"), ("sobel", "mirror"), ("spectral", "wrap")):
        whole = height_to_normals(h, method=method, strength=7.5, edges=edges, y_down=True)
        rows = normal_rows(h, method=method, strength=7.5, edges=edges, y_down=True)
        got = np.concatenate([np.stack(rows(r0, min(40, r0 + 16)), -1) for r0 in range(0, 40, 16)])
        assert got.tobytes() == whole.tobytes(), method
