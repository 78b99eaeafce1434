"""The tracer HSS: γ0 as a differentiable root, its limits, and the slow-manifold slope."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

import jaxgran as jg


def test_gamma0_is_the_root_and_matches_brentq(mixture):
    g = jg.gamma0(mixture)
    assert abs(jg.zeta0_star(mixture, g)) < 1e-12
    ref = brentq(lambda x: float(jg.zeta0_star(mixture, x)), 1e-6, 1e6, xtol=1e-15, rtol=1e-14)
    np.testing.assert_allclose(g, ref, rtol=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_zeta0_changes_sign_once_on_the_bracket(seed):
    """The uniqueness argument of jaxgran.tracer.theta, checked on random parameters."""
    rng = np.random.default_rng(seed)
    p = jg.Params(
        alpha=rng.uniform(0.05, 1),
        alpha0=rng.uniform(0.05, 1),
        size_ratio=10 ** rng.uniform(-1.3, 1.3),
        mass_ratio=10 ** rng.uniform(-2, 2),
        phi=rng.uniform(0, 0.5),
        lam=rng.uniform(0, 10),
    )
    theta_hi = 2 * (1 + p.mass_ratio) / (1 + p.alpha0)
    thetas = np.geomspace(1e-9, theta_hi, 4000)
    z = np.asarray(jax.vmap(lambda th: jg.zeta0_star(p, p.mass_ratio / th))(jnp.asarray(thetas)))
    assert z[0] > 0 > z[-1]
    assert np.all(np.diff(z) < 0)  # strictly decreasing in theta = mu/gamma0


@pytest.mark.parametrize("mass_ratio", [0.01, 0.5, 3.0, 100.0])
@pytest.mark.parametrize("size_ratio", [0.1, 1.0, 7.0])
def test_elastic_limit_equipartition(mass_ratio, size_ratio):
    p = jg.Params(
        alpha=1.0, alpha0=1.0, size_ratio=size_ratio, mass_ratio=mass_ratio, phi=0.2, lam=3.0
    )
    np.testing.assert_allclose(jg.gamma0(p), 1.0, rtol=1e-13)


@pytest.mark.parametrize("alpha", [0.1, 0.5, 0.9])
def test_mechanically_equivalent_tracer_cools_like_the_gas(alpha):
    p = jg.Params(alpha=alpha, alpha0=alpha, phi=0.25)
    np.testing.assert_allclose(jg.gamma0(p), 1.0, rtol=1e-13)
    for ds in [0.0, 0.1, 0.4, 0.7]:  # Eq. (2.6.2) = Eq. (1.16) for any Delta*, not only the HSS one
        np.testing.assert_allclose(
            jg.zeta0_star(p, 1.0, ds), jg.zeta_star(alpha, ds, 0.25), rtol=1e-13, atol=1e-14
        )


def test_chi0_reduces_to_chi():
    for phi in [0.0, 0.2, 0.5]:
        np.testing.assert_allclose(jg.chi0(phi, 1.0), jg.chi(phi), rtol=1e-14)


def test_gamma0_does_not_depend_on_phi(mixture):
    """d gamma0/d phi = 0 in the HSS (Eqs. a15-a16b): zeta0* is proportional to chi0."""
    dg_dphi = jax.grad(lambda phi: jg.gamma0(mixture.replace(phi=phi)))(mixture.phi)
    assert abs(dg_dphi) < 1e-12
    values = [jg.gamma0(mixture.replace(phi=phi)) for phi in [0.0, 0.2, 0.45]]
    np.testing.assert_allclose(values, values[0], rtol=1e-13)


def _a16(p):
    g = jg.gamma0(p)
    ds = jg.delta_star(p.alpha)
    a17 = (
        -math.sqrt(2 * math.pi)
        / 2
        * jg.chi(p.phi)
        * ds
        * (4 * ds + math.sqrt(2 * math.pi) * p.alpha)
    )
    return g * (a17 - jg.delta0_dzeta0(p)) / (0.5 * a17 + g * jg.dzeta0_dgamma0(p))


def test_slow_manifold_slope_is_eq_a16(mixture):
    np.testing.assert_allclose(jg.dgamma0(mixture), _a16(mixture), rtol=1e-11)


def test_slow_manifold_slope_against_numpy_eigenvector(mixture):
    """Independent route: central-difference Jacobian of the relaxation field and numpy.eig."""
    p, g = mixture, float(jg.gamma0(mixture))
    ds = float(jg.delta_star(p.alpha))

    def field(log_t, g0):
        d = ds * math.exp(-0.5 * log_t)
        z = float(jg.zeta_star(p.alpha, d, p.phi))
        return np.array([-z, g0 * (z - float(jg.zeta0_star(p, g0, p.lam * d)))])

    h = 1e-6
    J = np.column_stack(
        [(field(h, g) - field(-h, g)) / (2 * h), (field(0, g + h) - field(0, g - h)) / (2 * h)]
    )
    w, v = np.linalg.eig(J)
    k = np.argmin(abs(w - J[0, 0]))  # the temperature mode
    np.testing.assert_allclose(jg.dgamma0(p), -2 * v[1, k] / v[0, k], rtol=1e-6)


def test_slow_manifold_slope_differs_from_the_steady_root_derivative():
    """NOTES.md: the derivative of the root gamma0(s Delta0*) is not Eq. (a16) when alpha < 1."""
    p = jg.Params(alpha=0.6, alpha0=0.6, size_ratio=2.0, mass_ratio=4.0)
    d0 = jg.delta0_star(p)

    def root(s):
        return brentq(lambda x: float(jg.zeta0_star(p, x, s * d0)), 1e-3, 1e3, xtol=1e-14)

    naive = (root(1 + 1e-5) - root(1 - 1e-5)) / 2e-5
    assert abs(naive - jg.dgamma0(p)) > 0.05 * abs(naive)
    # ...and at alpha = 1 (Delta* dzeta*/dDelta* = 0) both vanish: Delta* = 0.
    assert jg.dgamma0(p.replace(alpha=1.0, alpha0=1.0)) == 0.0


@pytest.mark.parametrize("size_ratio", [0.2, 1.0, 3.0])
def test_chemical_potential_derivative(size_ratio):
    np.testing.assert_allclose(jg.dmu0_dphi(0.0, size_ratio), (1 + size_ratio) ** 2, rtol=1e-14)
    np.testing.assert_allclose(jg.dmu0_dphi(1e-7, size_ratio), (1 + size_ratio) ** 2, rtol=1e-5)
    phi, h = 0.3, 1e-6
    fd = (jg.mu0_excess(phi + h, size_ratio) - jg.mu0_excess(phi - h, size_ratio)) / (2 * h)
    np.testing.assert_allclose(jg.dmu0_dphi(phi, size_ratio), fd, rtol=1e-8)
