"""The excess gas: Eq. (1.17) as the root of Eq. (1.16), autodiff against Eqs. (a9), (a17)."""

import math

import numpy as np
import pytest

import jaxgran as jg

ALPHAS = [0.05, 0.2, 0.5, 0.8, 0.95, 1.0]


@pytest.mark.parametrize("alpha", ALPHAS)
def test_delta_star_is_the_steady_root(alpha):
    ds = jg.delta_star(alpha)
    assert ds >= 0
    assert abs(jg.zeta_star(alpha, ds, 0.3)) < 1e-14
    # the paper's (unrationalized) form of Eq. (1.17)
    paper = (
        0.5
        * math.sqrt(math.pi / 2)
        * alpha
        * (math.sqrt(1 + 4 * (1 - alpha**2) / (math.pi * alpha**2)) - 1)
    )
    np.testing.assert_allclose(ds, paper, rtol=1e-12, atol=1e-15)


def test_delta_star_limits():
    assert jg.delta_star(1.0) == 0.0
    np.testing.assert_allclose(jg.delta_star(1e-8), 1 / math.sqrt(2), rtol=1e-6)


@pytest.mark.parametrize("phi", [0.0, 0.1, 0.4])
@pytest.mark.parametrize("alpha", ALPHAS)
def test_autodiff_against_a17_and_a9(alpha, phi):
    ds, chi = jg.delta_star(alpha), jg.chi(phi)
    a17 = -math.sqrt(2 * math.pi) / 2 * chi * ds * (4 * ds + math.sqrt(2 * math.pi) * alpha)
    a9 = 4 / math.sqrt(2 * math.pi) * chi * phi * ds
    np.testing.assert_allclose(jg.delta_dzeta(alpha, phi), a17, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(jg.delta_dpressure(alpha, phi), a9, rtol=1e-12, atol=1e-15)
    # Eqs. (4.8), (6.3): p* - (1/2) Delta* dp*/dDelta* = sqrt(2/pi) chi phi Delta*
    pstar = jg.pressure(alpha, ds, phi)
    np.testing.assert_allclose(
        jg.dp_dT(alpha, phi), pstar - math.sqrt(2 / math.pi) * chi * phi * ds, rtol=1e-12
    )


@pytest.mark.parametrize("phi", [0.0, 0.05, 0.3, 0.6])
def test_pressure_density_derivatives_against_finite_differences(phi):
    alpha, h = 0.7, 1e-6
    ds = jg.delta_star(alpha)
    fd = (jg.pressure(alpha, ds, phi + h) - jg.pressure(alpha, ds, max(phi - h, 0.0))) / (
        phi + h - max(phi - h, 0.0)
    )
    rtol = 1e-7 if phi > 0 else 1e-5  # one-sided difference at phi = 0
    np.testing.assert_allclose(jg.dpressure_dphi(alpha, phi), fd, rtol=rtol)
    np.testing.assert_allclose(
        jg.dp_dn(alpha, phi), jg.pressure(alpha, ds, phi) + phi * fd, rtol=rtol
    )


def test_elastic_pressure_is_the_hard_disk_equation_of_state():
    # alpha = 1, Delta* = 0: p* = 1 + 2 phi chi (the 2-D Enskog hard-disk pressure)
    for phi in [0.0, 0.1, 0.3]:
        np.testing.assert_allclose(
            jg.pressure(1.0, 0.0, phi), 1 + 2 * phi * jg.chi(phi), rtol=1e-14
        )


def test_solid_fraction_round_trip_and_stationary_temperature():
    np.testing.assert_allclose(jg.solid_fraction(0.4), math.pi * 0.4 / 4)
    np.testing.assert_allclose(jg.reduced_density(jg.solid_fraction(0.3)), 0.3)
    alpha, delta, mass = 0.8, 0.3, 2.0
    T = jg.stationary_temperature(alpha, delta, mass)
    np.testing.assert_allclose(delta / math.sqrt(2 * T / mass), jg.delta_star(alpha), rtol=1e-14)
    with pytest.raises(ValueError, match="alpha must be < 1"):
        jg.stationary_temperature(1.0, delta, mass)
