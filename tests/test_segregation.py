"""Thermal diffusion factor, Eq. (6.3), and its limits (Sec. 7)."""

import math

import numpy as np
import pytest

import jaxgran as jg

GSTARS = [0.0, -0.5, -1.0, -30.0, 2.0, -math.inf, math.inf]


@pytest.mark.parametrize("gstar", GSTARS)
@pytest.mark.parametrize(
    "alpha,phi,lam", [(0.9, 0.0, 1.0), (0.5, 0.2, 1.0), (0.2, 0.45, 1.0), (1.0, 0.3, 1.0)]
)
def test_no_segregation_of_mechanically_equivalent_particles(gstar, alpha, phi, lam):
    p = jg.Params(alpha=alpha, alpha0=alpha, phi=phi, lam=lam, gstar=gstar)
    assert abs(jg.thermal_diffusion_factor(p)) < 1e-12


def test_dilute_no_gravity_criterion_eq_6_5(mixture):
    """At phi = 0, g* = 0: Lambda nu_D (2 nu_D + Delta* dzeta*/dDelta*) D0* = -(LHS of Eq. 6.5)."""
    p = mixture.replace(phi=0.0, gstar=0.0)
    c = jg.coefficients(p)
    dz = jg.delta_dzeta(p.alpha, 0.0)
    lhs_65 = c["dgamma0"] * c["nu_D"] + (c["gamma0"] - p.mass_ratio) * dz
    np.testing.assert_allclose(
        c["Lambda"] * c["nu_D"] * (2 * c["nu_D"] + dz) * c["D0"], -lhs_65, rtol=1e-12
    )
    np.testing.assert_allclose(c["Lambda"], c["DTtilde"] / c["D0"], rtol=1e-12)


def test_thermalized_limit_eq_6_5b_and_6_6(mixture):
    p = mixture.replace(gstar=-math.inf)
    c = jg.coefficients(p)
    xi = jg.dp_dn(p.alpha, p.phi)
    np.testing.assert_allclose(c["Lambda"], (c["D0"] + c["D"]) / (xi * c["D0"]), rtol=1e-13)
    # finite g* approaches it: Lambda/|g*| -> limit
    lam_big = jg.thermal_diffusion_factor(p.replace(gstar=-1e7))
    np.testing.assert_allclose(lam_big / 1e7, c["Lambda"], rtol=1e-5)
    # dilute: the criterion is gamma0 = mu (Eq. 6.6): Lambda/|g*| = (gamma0 - mu)/(nu_D D0*)
    d = jg.coefficients(p.replace(phi=0.0))
    np.testing.assert_allclose(
        d["Lambda"], (d["gamma0"] - p.mass_ratio) / (d["nu_D"] * d["D0"]), rtol=1e-12
    )
    assert jg.thermal_diffusion_factor(p.replace(gstar=math.inf)) == -c["Lambda"]


def test_segregation_sign():
    heavy = jg.Params(
        alpha=0.8, alpha0=0.8, size_ratio=1.0, mass_ratio=10.0, phi=0.1, gstar=-math.inf
    )
    big_light = heavy.replace(size_ratio=5.0, mass_ratio=0.5)
    assert jg.segregation_sign(heavy) == -1  # heavy intruder sinks (RBNE)
    assert jg.segregation_sign(big_light) == 1  # big light intruder rises (BNE)
