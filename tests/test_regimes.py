"""The MSD regime tools (jaxgran.diffusion_regimes, formerly jaxgran.msd) on synthetic MSD
curves with known slopes."""

import numpy as np
import pytest

from jaxgran import diffusion_regimes as msd


def _curves(t, slopes, t_break, groups=32, noise=0.01, seed=0):
    """MSD = 4 D1 t up to t_break, then 4 D2 slope after, with multiplicative noise per group."""
    d1, d2 = slopes
    mean = np.where(t < t_break, 4 * d1 * t, 4 * d1 * t_break + 4 * d2 * (t - t_break))
    rng = np.random.default_rng(seed)
    return mean * (1 + noise * rng.normal(size=(groups, t.size)))


def test_local_slope_recovers_a_known_two_slope_msd():
    t = np.geomspace(0.1, 300.0, 60)
    curves = _curves(t, (0.6, 0.45), 10.0)
    mid, slope, err = msd.local_slope(t, curves)
    early, late = mid < 5.0, mid > 40.0
    assert np.allclose(slope[early], 0.6, atol=4 * err[early].max() + 1e-3)
    assert np.allclose(slope[late], 0.45, atol=4 * err[late].max() + 1e-3)
    assert np.all(err > 0) and mid.size == t.size - 4
    test = msd.two_regimes(t, curves, (2.0, 8.0), (60.0, 300.0))
    assert test["distinct"] and test["z"] > 3
    assert test["D_transient"] == pytest.approx(0.6, rel=0.02)
    assert test["D_final"] == pytest.approx(0.45, rel=0.02)


def test_one_slope_is_one_regime():
    t = np.geomspace(0.1, 300.0, 60)
    test = msd.two_regimes(t, _curves(t, (0.5, 0.5), 10.0, seed=3), (2.0, 8.0), (60.0, 300.0))
    assert not test["distinct"] and abs(test["z"]) < 3


def test_bad_windows():
    t = np.geomspace(0.1, 300.0, 20)
    with pytest.raises(ValueError, match="fewer than 3 lags"):
        msd.window_slope(t, _curves(t, (1, 1), 1.0), 5.0, 5.5)
    with pytest.raises(ValueError, match="width must be"):
        msd.local_slope(t, _curves(t, (1, 1), 1.0), width=1)


def test_the_figures_windows_and_the_old_name():
    """fig.MSD's test (2τ–10τ against the last 80% of the lags) and the tracer's D of a result;
    ``jaxgran.msd``, the old name of ``jaxgran.diffusion_regimes``, warns and gives its
    functions."""
    import sys

    import jaxgran
    from jaxgran import statistics

    sys.modules.pop("jaxgran.msd", None)
    vars(jaxgran).pop("msd", None)
    with pytest.warns(DeprecationWarning, match="jaxgran.diffusion_regimes"):
        old = jaxgran.msd
    assert old.two_regimes is msd.two_regimes and old.__all__ == msd.__all__
    t = np.geomspace(0.1, 300.0, 60)
    assert msd.regime_windows(t, 1.0) == ((2.0, 10.0), (0.2 * t[-1], t[-1]))
    curves = _curves(t, (0.6, 0.45), 10.0)
    assert msd.two_regimes_in_tau(t, curves, 1.0) == msd.two_regimes(
        t, curves, (2.0, 10.0), (0.2 * t[-1], t[-1])
    )
    assert msd.tracer_D(dict(D0=0.24, T=0.5), 0.4) == pytest.approx(0.3)  # D = D0* T/(n σ² √(2T))
    mean, err = statistics.window_mean(np.arange(5.0), np.ones(5), np.arange(5.0), 1.0, 3.0)
    assert (mean, err) == (1.5, pytest.approx(np.sqrt(2) / 2))
