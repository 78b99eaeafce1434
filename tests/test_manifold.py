"""The slow manifold beyond first Sonine (jaxgran.sonine.manifold): the relaxation equations
of the Galerkin moments against the chain rule through the raw velocity moments and against
the HSS, the slopes against Eq. (a16) at first order and against a direct integration of the
moment equations at higher orders, batching, jit and float32."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import MIXTURES

import jaxgran as jg
from jaxgran import slow_manifold, sonine
from jaxgran.sonine import Moments

SPREAD = [
    *MIXTURES,
    jg.Params(alpha=0.7, alpha0=0.6, size_ratio=1.5, mass_ratio=2.0, phi=0.1, lam=2.0),
    jg.Params(alpha=0.3, alpha0=0.9, size_ratio=0.5, mass_ratio=0.25, phi=0.2, lam=0.5),
    jg.Params(alpha=0.95, size_ratio=3.0, mass_ratio=9.0, phi=0.0, lam=4.0),
    jg.Params(alpha=0.5, alpha0=0.95, size_ratio=1.0, mass_ratio=20.0, phi=0.3, lam=0.0),
]


def test_first_order_is_eq_a16():
    """P = P0 = 1: Δ̃*∂γ0/∂Δ̃* is Eq. (a16) (tracer.dgamma0) and Δ*dζ*/dΔ* is Eq. (a17), to
    1e-12 over a spread of (α, α0, λ, μ, ω, φ); at α = α0 = 1 both vanish."""
    batch = jax.tree_util.tree_map(lambda *x: jnp.asarray(x), *[p.resolved() for p in SPREAD])
    m = jax.vmap(lambda q: sonine.manifold(q, 1, 1))(batch)
    a16, a17 = jg.dgamma0(batch), jg.delta_dzeta(batch.alpha, batch.phi)
    assert np.max(np.abs(m.dgamma0 - a16)) < 1e-12 * np.max(np.abs(a16))
    assert np.max(np.abs(m.delta_dzeta - a17)) < 1e-12 * np.max(np.abs(a17))
    assert m.da.shape == m.db.shape == (len(SPREAD), 0)
    elastic = sonine.manifold(jg.Params(size_ratio=2.0, mass_ratio=3.0), 1, 1)
    assert abs(elastic.dgamma0) < 1e-14 and abs(elastic.delta_dzeta) < 1e-14


def _raw_moments(m: Moments):
    """⟨v^{2k}⟩ of gas and tracer for k = 1..P, P0, in units of Δ²/m^k and Δ²/m0^k (fixed
    units, so that they change only by collisions): (T/Δ²)^k k! Σ_p (−1)^p C(k, p) a_p with
    T ∝ Δ*^{−2} and T0 = γ0 T."""

    def raw(temperature, c):
        c = jnp.concatenate([jnp.array([1.0, 0.0]), c])
        return jnp.stack(
            [
                temperature**k
                * math.factorial(k)
                * sum((-1) ** j * math.comb(k, j) * c[j] for j in range(min(k, len(c) - 1) + 1))
                for k in range(1, len(c))
            ]
        )

    t = 1.0 / m.delta_star**2
    return raw(t, m.a), raw(m.gamma0 * t, m.b)


def _collisional_rates(p, m: Moments):
    """d⟨v^{2k}⟩/dτ from the collision moments alone: u^k = k! Σ_j (−1)^j C(k, j) L_j(u), so
    (1/nν) ∫ c^{2k} J = k! Σ_j (−1)^j C(k, j) R_j, times T^k (the units of _raw_moments)."""
    (_, gas_rates), (_, tracer_rates) = slow_manifold._collision_rates(p, m)

    def raw(temperature, rates):
        return jnp.stack(
            [
                temperature**k
                * math.factorial(k)
                * sum((-1) ** j * math.comb(k, j) * rates[j - 1] for j in range(1, k + 1))
                for k in range(1, len(rates) + 1)
            ]
        )

    t = 1.0 / m.delta_star**2
    return raw(t, gas_rates), raw(m.gamma0 * t, tracer_rates)


@pytest.mark.parametrize("p", SPREAD[4:6], ids=["point0", "point1"])
def test_relaxation_is_the_chain_rule_of_the_raw_moments(p):
    """Away from the HSS (Δ*, a_p, γ0, b_p all off), the rates of relaxation() carried to the
    raw moments ⟨v^{2k}⟩ (which the rescaling of the thermal speed does not touch) equal the
    collision moments of v^{2k}: checks the cooling terms p ζ*(a_p − a_{p−1}), d ln Δ*/dτ = ζ*/2
    and d ln γ0/dτ = ζ* − ζ0* at k = 1..3."""
    p = p.resolved()
    a, b = jnp.array([-0.04, 0.015]), jnp.array([0.05, -0.02])
    m = Moments(jnp.array(0.31), a, jnp.array(1.7), b)
    rates = sonine.relaxation(p, m)
    _, chain = jax.jvp(_raw_moments, (m,), (rates,))
    direct = _collisional_rates(p, m)
    for x, y in zip(chain, direct):
        assert np.allclose(x, y, rtol=1e-12, atol=1e-12 * float(jnp.max(jnp.abs(y))))


def test_the_fixed_point_is_the_hss():
    """relaxation() vanishes (to 1e-13) at the HSS that manifold() linearizes about, the root
    of solve()'s Galerkin equations (the same Newton solve), P = 3, P0 = 2."""
    p = SPREAD[4].resolved()
    m = sonine.manifold(p, 3, 2)
    rates = sonine.relaxation(p, Moments(m.delta_star, m.a, m.gamma0, m.b))
    assert max(float(jnp.max(jnp.abs(x))) for x in rates.values()) < 1e-13
    assert float(m.residual) < 1e-13 and abs(m.a[0]) > 0.01


def _rk4(p, m, dt, steps):
    """``steps`` classical Runge–Kutta steps of relaxation() in τ."""

    def add(m, k, h):
        return jax.tree_util.tree_map(lambda x, y: x + h * y, m, k)

    def step(m, _):
        k1 = sonine.relaxation(p, m)
        k2 = sonine.relaxation(p, add(m, k1, dt / 2))
        k3 = sonine.relaxation(p, add(m, k2, dt / 2))
        k4 = sonine.relaxation(p, add(m, k3, dt))
        new = jax.tree_util.tree_map(
            lambda x, a, b, c, d: x + dt / 6 * (a + 2 * b + 2 * c + d), m, k1, k2, k3, k4
        )
        return new, None

    return jax.lax.scan(step, m, None, length=steps)[0]


@pytest.mark.parametrize(
    "p, orders, tau",
    [
        (SPREAD[4], (3, 2), 20.0),  # temperature mode −0.45, next −1.9
        pytest.param(
            jg.Params(alpha=0.85, alpha0=0.9, size_ratio=0.7, mass_ratio=0.5, phi=0.05, lam=0.8),
            (2, 3),
            40.0,
            marks=pytest.mark.slow,  # another order's compile; .ci/run runs it
        ),  # −0.21, next −1.50
    ],  # fmt: skip
    ids=["P3P0_2", "P2P0_3"],
)
def test_slopes_equal_a_direct_integration(p, orders, tau):
    """From the HSS with Δ* → (1 ± 5%)Δ* (T off by ∓10%), integrate the moment equations
    (RK4) until the fast modes have decayed (by e^{−gap τ} < 1e-9): both states then lie on
    the slow manifold, ε = ln(Δ*/Δ*_hss) ≈ ±1e-5 from the HSS. The parabola through them
    and the HSS gives the slope at the HSS with an error ~ε² (the manifold's cubic term),
    which the manifold's slopes match to 1e-9."""
    p = p.resolved()
    m = sonine.manifold(p, *orders)
    hss = Moments(m.delta_star, m.a, m.gamma0, m.b)
    two = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), hss)
    start = Moments(two.delta_star * jnp.array([1.05, 0.95]), two.a, two.gamma0, two.b)
    end = jax.jit(jax.vmap(lambda x: _rk4(p, x, 0.04, round(tau / 0.04))))(start)
    up, down = jnp.log(end.delta_star / hss.delta_star)
    assert 1e-6 < min(abs(up), abs(down)) and max(abs(up), abs(down)) < 5e-5

    def slope(name):  # of the parabola through (down, y−), (0, y_hss), (up, y+)
        y_up, y_down = end[name][0] - hss[name], end[name][1] - hss[name]
        return (y_up * down**2 - y_down * up**2) / (up * down * (down - up))

    assert abs(slope("gamma0") - m.dgamma0) < 1e-9
    np.testing.assert_allclose(slope("a"), m.da, rtol=0, atol=1e-9)
    np.testing.assert_allclose(slope("b"), m.db, rtol=0, atol=1e-9)
    assert np.all(np.abs(m.da) > 1e-3) and abs(m.dgamma0) > 1e-2  # a real test of the slopes


@pytest.mark.slow  # compiles new orders; .ci/run runs it
def test_vmap_and_jit_equal_the_loop():
    """jit(vmap) over Params equals the loop of single calls; at α = 1 (Δ* = 0) every slope
    vanishes."""
    pts = [p.resolved() for p in SPREAD[4:7]]
    batch = jax.tree_util.tree_map(lambda *x: jnp.asarray(x), *pts)
    out = jax.jit(jax.vmap(lambda q: sonine.manifold(q, 2)))(batch)
    for k, q in enumerate(pts):
        one = sonine.manifold(q, 2)
        for name in ("da", "dgamma0", "db", "delta_dzeta"):
            np.testing.assert_allclose(out[name][k], one[name], rtol=1e-12, atol=1e-15)
    elastic = sonine.manifold(jg.Params(alpha=1.0, alpha0=1.0, mass_ratio=2.0, phi=0.1), 2)
    assert np.all(np.abs(np.concatenate([elastic.da, elastic.db])) < 1e-14)
    assert abs(elastic.dgamma0) < 1e-14


@pytest.mark.slow  # compiles new orders; .ci/run runs it
def test_float32():
    """float32 runs without NaN, within 1e-3 of float64, and at α = 1 too."""
    p = SPREAD[4].resolved()
    hi, lo = sonine.manifold(p, 2), sonine.manifold(jax.tree_util.tree_map(np.float32, p), 2)
    assert lo.dgamma0.dtype == jnp.float32
    for name in ("da", "dgamma0", "db", "delta_dzeta"):
        np.testing.assert_allclose(lo[name], hi[name], rtol=1e-3, atol=1e-5)
    elastic = sonine.manifold(jax.tree_util.tree_map(np.float32, jg.Params(mass_ratio=3.0)), 2)
    assert all(np.all(np.abs(x) < 1e-6) for x in (elastic.da, elastic.db, elastic.dgamma0))


@pytest.mark.slow  # compiles new orders; .ci/run runs it
def test_gradient_is_that_of_eq_a16():
    """P = P0 = 1: jax.grad of the manifold's slope (through both Newton roots and the
    Jacobian) equals the gradient of Eq. (a16) in every parameter, to 1e-10."""
    p = SPREAD[4]
    ours = jax.grad(lambda q: sonine.manifold(q, 1, 1).dgamma0)(p)
    a16 = jax.grad(lambda q: jg.dgamma0(q))(p)
    for name in ("alpha", "alpha0", "size_ratio", "mass_ratio", "phi", "lam"):
        assert float(getattr(ours, name)) == pytest.approx(float(getattr(a16, name)), abs=1e-10)


def test_mechanically_equivalent_tracer_follows_the_gas():
    """μ = ω = 1, α0 = α, λ = 1: the tracer is a gas particle, so along the manifold
    Δ̃*∂b_p/∂Δ̃* = Δ*∂a_p/∂Δ* and Δ̃*∂γ0/∂Δ̃* = 0 (γ0 = 1 throughout), to 1e-12."""
    m = sonine.manifold(jg.Params(alpha=0.4, alpha0=0.4, phi=0.2), 2)
    assert abs(m.dgamma0) < 1e-12 and abs(m.da[0]) > 0.05
    np.testing.assert_allclose(m.db, m.da, rtol=0, atol=1e-12)
