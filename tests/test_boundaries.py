"""The cached converged segregation boundaries (jaxgran.boundaries) are those of the figures'
diagrams, and still zeros of today's converged Λ."""

import numpy as np
import pytest

import jaxgran as jg
from jaxgran import boundaries
from jaxgran.checks import check_params
from jaxgran.figures import segregation_diagrams


def test_the_cache_holds_every_diagram_of_the_figures():
    """Every (label, panel, series) the figures draw is cached once, at its own parameters,
    at the order ORDER, with converged zeros (|Λ| < 1e-8) on each diagram."""
    cached, shift = boundaries.load(), boundaries.shift()
    diagrams = list(segregation_diagrams())
    assert len(shift) == len(diagrams) and set(cached.K) == {boundaries.ORDER}
    for label, panel, series, base in diagrams:
        base = check_params(base)
        mine = cached[(cached.label == label) & (cached.panel == panel) & (cached.series == series)]
        row = shift[(shift.label == label) & (shift.panel == panel) & (shift.series == series)]
        assert len(row) == 1 and mine.converged.sum() > 10, (label, panel, series)
        for f in ("alpha", "alpha0", "phi", "lam", "gstar"):
            assert np.all(mine[f] == getattr(base, f)) and float(row[f].iloc[0]) == getattr(base, f)
        assert np.all(abs(mine[mine.converged].Lambda) < 1e-8)
        assert 0 <= float(row.flipped.iloc[0]) <= 1 and 0 <= float(row.settled.iloc[0]) <= 1
    # made on today's grid: every refined point lies on an edge of it
    on_w = np.isclose(cached.size_ratio.to_numpy()[:, None], boundaries.SIZE_RATIOS, rtol=1e-12)
    on_m = np.isclose(cached.mass_ratio.to_numpy()[:, None], boundaries.MASS_RATIOS, rtol=1e-12)
    along_m = (cached.along == "mass_ratio").to_numpy()
    assert np.all(np.where(along_m, on_w.any(axis=1), on_m.any(axis=1)))


def test_the_cached_curves_cover_fig2_and_fig3():
    """Each mixture and φ of fig2/fig3 along α up to the elastic value (the normalization)."""
    from jaxgran.figures import MIXTURES_FIG23

    curves = boundaries.load(boundaries.CURVES)
    for w, m in MIXTURES_FIG23:
        for phi in (0.0, 0.1, 0.2):
            mine = curves[(curves.size_ratio == w) & (curves.mass_ratio == m) & (curves.phi == phi)]
            assert len(mine) > 20 and mine.alpha.max() == 1.0 and np.all(np.isfinite(mine.DT))


@pytest.mark.slow
def test_cached_points_are_zeros_of_todays_converged_lambda():
    """Λ at order ORDER recomputed at cached points: the cache is not stale (regenerate it with
    ``python -m jaxgran.boundaries`` when the theory changes)."""
    cached = boundaries.load()
    ok = cached[cached.converged & ~cached.artefact].sample(4, random_state=1)
    for r in ok.itertuples():
        p = jg.Params(**{f: getattr(r, f) for f in jg.FIELDS})
        assert abs(float(jg.tracer_transport.diffusion(p, K=boundaries.ORDER).Lambda)) < 1e-7, r
    curves = boundaries.load(boundaries.CURVES).sample(2, random_state=1)
    for r in curves.itertuples():
        p = jg.Params(alpha=r.alpha, size_ratio=r.size_ratio, mass_ratio=r.mass_ratio, phi=r.phi)
        d = jg.tracer_transport.diffusion(p, K=boundaries.ORDER)
        np.testing.assert_allclose([float(d.DT), float(d.D)], [r.DT, r.D], rtol=1e-9)
