import numpy as np

from prior_common.gait.config import PreprocessConfig
from prior_common.gait.preprocess import (
    close_cycle, contact_from_mask, gaussian_filter1d, periodic_derivative, template_from_cycle,
)


def test_cycle_closes_after_preprocessing(shipped_library):
    rng = np.random.default_rng(1)
    m = 73
    phase = np.linspace(0, 1, m + 1)[:, None]
    raw = np.sin(2 * np.pi * phase + np.arange(12)) + 0.3 * phase + 0.01 * rng.standard_normal((m + 1, 12))
    t = template_from_cycle("noisy", raw, 0.9, 1.0, (0.3, 0.8), (0.3, 0.3), PreprocessConfig())
    assert t.theta.shape == (101, 12)
    np.testing.assert_allclose(t.theta[0], t.theta[-1], atol=1e-6, rtol=0)
    # no kink at the seam: the step across φ = 1 → 0 is like its neighbours
    seam = np.abs(t.theta[1] - t.theta[-2])
    assert np.all(seam < 2.5 * np.abs(np.diff(t.theta, axis=0)).max(axis=0) + 1e-12)
    for tpl in shipped_library.all:
        np.testing.assert_allclose(tpl.theta[0], tpl.theta[-1], atol=1e-6, rtol=0)
        np.testing.assert_allclose(tpl.dtheta[0], tpl.dtheta[-1], atol=1e-6, rtol=0)


def test_close_cycle_and_filter():
    x = np.linspace(0, 2, 11)[:, None] * np.ones((1, 3))
    closed = close_cycle(x)
    assert np.allclose(closed, 0.0)
    const = np.full((50, 2), 3.0)
    for mode in ("wrap", "nearest"):
        assert np.allclose(gaussian_filter1d(const, 2.0, mode=mode), 3.0)
    spike = np.zeros(40)
    spike[0] = 1.0
    out = gaussian_filter1d(spike, 1.5, mode="wrap")
    assert np.isclose(out.sum(), 1.0) and np.isclose(out[1], out[-1])  # wraps around symmetrically


def test_periodic_derivative_of_sine():
    p, period = 200, 0.8
    phase = np.linspace(0, 1, p + 1)[:, None]
    d = periodic_derivative(np.sin(2 * np.pi * phase), period)
    np.testing.assert_allclose(d, 2 * np.pi / period * np.cos(2 * np.pi * phase), atol=2e-3)


def test_contact_from_mask():
    mask = np.zeros(100, bool)
    mask[:60] = True
    mu, sigma = contact_from_mask(mask)
    assert np.isclose(sigma, 0.3) and np.isclose(mu, 0.295, atol=0.01)
    mu, sigma = contact_from_mask(np.roll(mask, 70))  # stance wrapping over φ = 1
    assert np.isclose(sigma, 0.3) and np.isclose(mu, 0.995, atol=0.01)
