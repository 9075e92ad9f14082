"""Observation helpers: the depth noise model of the paper's Table II, and the batched rotations."""

import numpy as np
import pytest

from prior_common.env import observations as O


def test_depth_noise_has_the_configured_holes_sigma_and_bias():
    rng = np.random.default_rng(0)
    clean = np.full((64, 36, 64), 0.5, np.float32)
    bias = np.where(np.arange(64) < 32, 0.03, -0.03)  # metres
    noisy = O.depth_noise(clean, bias, std=0.02, hole_prob=0.03, near=0.0, far=3.0, rng=rng)
    holes = noisy == 1.0
    assert abs(holes.mean() - 0.03) < 0.002
    kept = np.where(holes, np.nan, noisy - clean)
    assert abs(np.nanmean(kept[:32]) - 0.01) < 5e-4 and abs(np.nanmean(kept[32:]) + 0.01) < 5e-4  # 0.03 m / 3 m
    assert abs(np.nanstd(kept[:32]) - 0.02 / 3.0) < 3e-4
    assert noisy.dtype == np.float32 and noisy.min() >= 0.0 and noisy.max() <= 1.0
    half = O.depth_noise(clean, bias, std=0.0, hole_prob=0.5, near=0.0, far=3.0, rng=rng)
    assert abs((half == 1.0).mean() - 0.5) < 0.01  # distinct pixels: no shortfall from repeats


def test_normalised_depth_reads_far_exactly_on_a_miss_and_at_far():
    raw = np.array([[-1.0, 5.0, 0.05, 2.525]])
    for near, far in ((0.05, 5.0), (0.2, 3.3), (0.0, 3.0)):
        d = O.normalise_depth(raw, near, far)
        assert d[0, 0] == 1.0 and d[0, 1] == 1.0 and d.dtype == np.float32
    np.testing.assert_allclose(O.normalise_depth(raw, 0.05, 5.0)[0, 2:], [0.0, 0.5], atol=1e-6)


def test_rotations_match_numpy_cross_and_invert_each_other():
    rng = np.random.default_rng(1)
    a, b = rng.standard_normal((7, 3)), rng.standard_normal((7, 3))
    np.testing.assert_allclose(O.cross(a, b), np.cross(a, b), atol=1e-15)
    q = rng.standard_normal((7, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    np.testing.assert_allclose(O.quat_rotate(q, O.quat_rotate_inverse(q, a)), a, atol=1e-12)
    np.testing.assert_allclose(O.quat_rotate_inverse(q, [0.0, 0.0, -1.0])[:, 2], -(1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2)),
                               atol=1e-12)  # projected gravity's z is −R₃₃


def test_table_gaussian_is_standard_normal_and_independent():
    rng = np.random.default_rng(1)
    x = O.standard_normal_f32((400, 2304), rng).astype(np.float64)
    assert abs(x.mean()) < 0.005 and abs(x.std() - 1.0) < 0.005
    for z, p in ((1.0, 0.8413), (2.0, 0.9772), (-1.5, 0.0668)):  # the CDF at a few points
        assert abs((x < z).mean() - p) < 0.002
    assert abs(np.corrcoef(x[:, :-1].ravel(), x[:, 1:].ravel())[0, 1]) < 0.005  # neighbouring pixels
    assert np.abs(x).max() == pytest.approx(float(O.gaussian_quantiles().max()), abs=1e-6)  # cut at the last quantile
    assert 4.2 < O.gaussian_quantiles().max() < 4.4
