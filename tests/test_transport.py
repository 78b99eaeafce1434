"""Diffusion coefficients: the paper's identities and limits (Secs. 5 and 7)."""

import math

import numpy as np
import pytest

import jaxgran as jg

EQUIVALENT = [
    jg.Params(alpha=a, alpha0=a, phi=phi) for a in [0.2, 0.7, 1.0] for phi in [0.0, 0.1, 0.3, 0.5]
]


@pytest.mark.parametrize("p", EQUIVALENT, ids=lambda p: f"alpha{p.alpha}-phi{p.phi}")
def test_mechanically_equivalent_tracer(p):
    c = jg.coefficients(p)
    np.testing.assert_allclose(c["X0"], 0.0, atol=1e-13)
    np.testing.assert_allclose(c["Y0"], -1.0, rtol=1e-13)
    np.testing.assert_allclose(c["DT"], 0.0, atol=1e-13)
    np.testing.assert_allclose(c["D"], -c["D0"], rtol=1e-13)
    np.testing.assert_allclose(c["D0"], jg.self_diffusion(p.alpha, p.phi), rtol=1e-13)


def test_mechanically_equivalent_dimensional_forms():
    """D = -(n0/n) D0 and Eq. (4.14.1) in physical units."""
    p = jg.Params(alpha=0.7, alpha0=0.7, phi=0.2)
    mass, sigma, delta, x0 = 2.0, 0.5, 0.3, 1e-3
    c = jg.dimensional(p, mass=mass, sigma=sigma, x0=x0, delta=delta)
    T = jg.stationary_temperature(p.alpha, delta, mass)
    np.testing.assert_allclose(c["T"], T)
    np.testing.assert_allclose(c["D"], -(c["n0"] / c["n"]) * c["D0"], rtol=1e-13)
    ds = jg.delta_star(p.alpha)
    eq4141 = (
        (2 / (2 * math.sqrt(math.pi)))
        / (sigma * jg.chi(p.phi))
        * math.sqrt(T / mass)
        / (1 + p.alpha + math.sqrt(math.pi / 2) * ds)
    )
    np.testing.assert_allclose(c["D0"], eq4141, rtol=1e-13)
    np.testing.assert_allclose(c["DT"], 0.0, atol=1e-15)


def test_dimensional_reduces_like_the_paper(mixture):
    mass, sigma, x0, T = 1.5, 2.0, 0.01, 3.0
    c = jg.dimensional(mixture, mass=mass, sigma=sigma, x0=x0, temperature=T)
    n = 4 * mixture.phi / (math.pi * sigma**2)
    nu, rho, m0, n0 = (
        n * sigma * math.sqrt(2 * T / mass),
        mass * n,
        mixture.mass_ratio * mass,
        x0 * n,
    )
    np.testing.assert_allclose(c["D0"] * m0**2 * nu / (rho * T), jg.D0(mixture), rtol=1e-13)
    np.testing.assert_allclose(c["DT"] * rho * nu / (n0 * T), jg.DT(mixture), rtol=1e-13)
    np.testing.assert_allclose(c["D"] * m0 * nu / (n0 * T), jg.D(mixture), rtol=1e-13)
    with pytest.raises(ValueError, match="exactly one"):
        jg.dimensional(mixture, mass=mass, sigma=sigma, x0=x0)
    with pytest.raises(ValueError, match="phi must be > 0"):
        jg.dimensional(mixture.replace(phi=0.0), mass=mass, sigma=sigma, x0=x0, temperature=T)


def test_dilute_limit_relations_eq_4_16(mixture):
    """At phi = 0: D0* = D~*, D* = D~p* - D~*, D_T* = D~p* + D~T* (Eqs. 4.16-4.21)."""
    p = mixture.replace(phi=0.0)
    c = jg.coefficients(p)
    np.testing.assert_allclose(c["D0"], c["Dtilde"], rtol=1e-13)
    np.testing.assert_allclose(c["D"], c["Dptilde"] - c["Dtilde"], rtol=1e-12)
    np.testing.assert_allclose(c["DT"], c["Dptilde"] + c["DTtilde"], rtol=1e-12)
    # Eq. (4.17): D* = -mu/nu_D*, and the dilute X0* = gamma0 - (1/2) dgamma0 - mu
    np.testing.assert_allclose(c["D"], -p.mass_ratio / c["nu_D"], rtol=1e-13)
    np.testing.assert_allclose(c["X0"], c["gamma0"] - 0.5 * c["dgamma0"] - p.mass_ratio, rtol=1e-13)


def test_dilute_limit_ignores_density(mixture):
    np.testing.assert_allclose(
        jg.dilute_limit(mixture), jg.dilute_limit(mixture.replace(phi=0.0)), rtol=1e-14
    )


@pytest.mark.parametrize("size_ratio,mass_ratio", [(2.0, 4.0), (2.0, 2.0), (0.2, 0.8)])
def test_elastic_dilute_thermal_diffusion_vanishes(size_ratio, mass_ratio):
    p = jg.Params(alpha=1.0, alpha0=1.0, size_ratio=size_ratio, mass_ratio=mass_ratio)
    assert jg.dilute_limit(p)[2] == 0.0
    assert abs(jg.DT(p.replace(phi=0.2))) > 1e-3  # ...but not at finite density (Sec. 5)


def test_d0_star_density_scaling(mixture):
    """D0*(phi) chi0(phi) does not depend on phi (gamma0 does not): Sec. 5."""
    values = [
        jg.D0(mixture.replace(phi=phi)) * jg.chi0(phi, mixture.size_ratio) for phi in [0, 0.2, 0.4]
    ]
    np.testing.assert_allclose(values, values[0], rtol=1e-13)


def test_relaxation_gaps_are_the_denominators(mixture):
    gap_momentum, gap_temperature = jg.relaxation_gaps(mixture)
    np.testing.assert_allclose(jg.DT(mixture), jg.X0(mixture) / gap_momentum, rtol=1e-13)
    g = jg.gamma0(mixture)
    num = g * (jg.delta_dzeta(mixture.alpha, mixture.phi) - jg.delta0_dzeta0(mixture))
    np.testing.assert_allclose(jg.dgamma0(mixture), num / gap_temperature, rtol=1e-12)
