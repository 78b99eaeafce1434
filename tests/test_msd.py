"""The MSD ring of time origins against a brute-force MSD of a stored trajectory."""

import jax
import numpy as np
import pytest

from jaxgran.sim import observables as sim


@pytest.mark.parametrize("max_lag,every", [(90, 7), (400, 50)])
def test_msd_ring_equals_brute_force(max_lag, every):
    grid = sim.LagGrid(lags=sim.log_lags(max_lag), origin_every=every, groups=2)
    ticks, tracers = 3 * max_lag, 4
    path = np.cumsum(np.random.default_rng(0).normal(size=(ticks, tracers, 2)), axis=0)
    record = jax.jit(lambda msd, k, r: msd.record(k, r, grid))
    msd = sim.MSD.empty(grid, tracers)
    for k in range(ticks):
        msd = record(msd, k, path[k])
    msd_sum, msd_count = np.asarray(msd.sum), np.asarray(msd.count)
    for i, lag in enumerate(grid.lags):
        starts = np.arange(0, ticks - lag, every)  # every origin whose age reached the lag
        d2 = np.sum((path[starts + lag] - path[starts]) ** 2, axis=-1)  # (origins, tracers)
        assert msd_count[i] == len(starts)
        np.testing.assert_allclose(msd_sum[i], d2.sum(0), rtol=1e-12)
    assert grid.max_matches == max(
        sum((r + m * every) in grid.lags for m in range(grid.origins)) for r in range(every)
    )
