"""The tracer's D_T*, D* and Λ beyond first Sonine (jaxgran.tracer_transport): first order is
the paper, the mechanically equivalent tracer against the gas's own response (gas_transport),
the elastic equilibrium profile in gravity at every order, convergence at the case I/II
points, gradients and vmap."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran import gas_transport, segregation, transport
from jaxgran import tracer_transport as tt

INF = math.inf
POINTS = [
    jg.Params(alpha=0.8, size_ratio=2.0, mass_ratio=4.0, phi=0.1),
    jg.Params(alpha=0.7, alpha0=0.6, size_ratio=1.5, mass_ratio=2.0, phi=0.1, lam=2.0, gstar=-1.0),
    jg.Params(alpha=0.3, alpha0=0.9, size_ratio=0.5, mass_ratio=0.25, phi=0.2, lam=0.5, gstar=INF),
    jg.Params(alpha=0.95, size_ratio=3.0, mass_ratio=9.0, lam=4.0, gstar=-INF),
    jg.Params(alpha=0.9, size_ratio=0.2, mass_ratio=0.8, phi=0.25, lam=0.5, gstar=-3.0),
]


@pytest.mark.parametrize("p", POINTS)
def test_first_order_is_the_papers_theory(p):
    """K = P = P0 = 1 (no gas response, Maxwellians): Eqs. (4.5), (4.6), (6.3) to 1e-12,
    |g*| = ∞ (Λ/|g*|) included."""
    d = tt.diffusion(p, K=1)
    assert float(d.DT) == pytest.approx(float(transport.DT(p)), rel=1e-12, abs=1e-13)
    assert float(d.D) == pytest.approx(float(transport.D(p)), rel=1e-12, abs=1e-13)
    assert float(d.D0) == pytest.approx(float(transport.D0(p)), rel=1e-12)
    lam = float(segregation.thermal_diffusion_factor(p))
    assert float(d.Lambda) == pytest.approx(lam, rel=1e-12, abs=1e-13)
    assert bool(d.settled) and d.flags == []


def _mechanically_equivalent(K, P, cases, pressure="paper"):
    for alpha, phi in cases:
        p = jg.Params(alpha=alpha, phi=phi, lam=1.0, gstar=-1.0)
        d = tt.diffusion(p, K=K, P=P, pressure=pressure)
        assert abs(float(d.DT)) < 1e-10
        assert abs(float(d.D + d.D0)) < 1e-10
        assert abs(float(d.Lambda)) < 1e-10
        # the tracer's 𝓐0, 𝓒0 + 𝓑0 are x0 times the gas's 𝓐, 𝓒: x_k = −α_k
        h = gas_transport.heat_flux(alpha, K=K - 1, P=P, phi=phi, pressure=pressure)
        assert np.max(np.abs(d.coefficients_T[1:] + h.coefficients_T)) < 1e-10
        assert np.max(np.abs(d.coefficients_n[1:] + d.beta[1:] + h.coefficients_n)) < 1e-10


def test_mechanically_equivalent_tracer():
    """ω = μ = λ = 1, α0 = α at K = 2 (gas response at order 1), Maxwellian f^(0) (P = 1):
    D_T* = 0, D* = −D0*, Λ = 0 to 1e-10, and the tracer's Sonine coefficients are the gas's."""
    _mechanically_equivalent(2, 1, [(0.8, 0.1), (0.5, 0.25), (0.3, 0.0)])


@pytest.mark.slow
@pytest.mark.parametrize("K", [2, 3, 4])
def test_mechanically_equivalent_tracer_high_orders(K):
    """As above with the order-K f^(0): at φ = 0 with the paper's p*, at φ > 0 with the
    Enskog pressure of that f^(0) (``pressure="enskog"``; the paper's p* leaves the residual
    of the next test there); and with the Maxwellian f^(0) at φ > 0."""
    if K > 2:
        _mechanically_equivalent(K, 1, [(0.8, 0.1), (0.5, 0.25)])
    _mechanically_equivalent(K, K, [(0.8, 0.0), (0.4, 0.0)])
    _mechanically_equivalent(K, K, [(0.8, 0.1), (0.4, 0.25)], pressure="enskog")


@pytest.mark.slow
def test_non_maxwellian_pressure_residual_is_small():
    """At P > 1 and φ > 0 the Maxwellian p* (Eq. 1.13.1b) in p_T, ξ is not the Enskog pressure
    of the order-P f^(0); the mechanically equivalent identity is then off by what the gas's
    own momentum balance leaves (measured: |D_T*| 8.5e-5, |D* + D0*| 8.9e-4 ≈ 0.3% of D0* at
    α = 0.5, φ = 0.25, K = P = 2)."""
    d = tt.diffusion(jg.Params(alpha=0.5, phi=0.25), K=2, P=2)
    assert 1e-6 < abs(float(d.DT)) < 2e-4 and abs(float(d.D + d.D0)) < 5e-3 * float(d.D0)


def _lorentz_galerkin(K):
    """D_T*/D0* of the elastic dilute Lorentz gas (μ → 0: scatterers at rest, the tracer's
    operator the momentum-transfer rate ν_m ∝ |v|, the source V f0M (c0² − 1) against V f0M)
    by an independent NumPy Galerkin in f0M V L_k^{(1)}(c0²), k < K; → 1/2 as K → ∞."""
    from scipy.special import eval_genlaguerre, roots_genlaguerre

    u, w = roots_genlaguerre(40, 1.5)  # u e^{−u} × √u (the |v| of ν_m)
    basis = np.array([eval_genlaguerre(k, 1, u) for k in range(K)])
    matrix = (basis * w) @ basis.T
    u1, w1 = roots_genlaguerre(40, 1.0)
    test = np.array([eval_genlaguerre(k, 1, u1) for k in range(K)])
    thermal, density = test @ (w1 * (u1 - 1)), test @ w1
    return np.linalg.solve(matrix, thermal)[0] / np.linalg.solve(matrix, density)[0]


@pytest.mark.parametrize("K", [1, 2, pytest.param(3, marks=pytest.mark.slow),
                               pytest.param(4, marks=pytest.mark.slow)])  # fmt: skip
def test_lorentz_gas_thermal_diffusion(K):
    """α = 1, φ = 0, μ = 1e-6: D_T*/D0* is the Lorentz gas's Galerkin value at order K
    (1, 0.63636, 0.57098, 0.54541 for K = 1..4, toward the exact 1/2) to 1e-5: the j ≥ 1
    rows of the thermal source and the operator, independently of the gas."""
    d = tt.diffusion(jg.Params(alpha=1.0, mass_ratio=1e-6), K=K, P=1)
    assert float(d.DT / d.D0) == pytest.approx(_lorentz_galerkin(K), abs=1e-5)


def _elastic(K, cases, P=None):
    for w, mu, phi in cases:
        p = jg.Params(alpha=1.0, size_ratio=w, mass_ratio=mu, phi=phi)
        d = tt.diffusion(p, K=K, P=P)
        xi = jg.gas.dp_dn(1.0, phi)
        ref = mu * xi - phi * jg.tracer.dmu0_dphi(phi, w)
        assert float(-d.D / d.D0) == pytest.approx(float(ref), rel=1e-10, abs=1e-10)


def test_elastic_thermodynamics():
    """α = α0 = 1: −D*/D0* = μξ − φ∂(μ0^ex/T)/∂φ (the equilibrium profile in gravity, μ0 of
    Eq. 4.13) at K = 2, to 1e-10 (f^(0), f0^(0) are Maxwellians here: P = 1 is exact)."""
    _elastic(2, [(0.5, 2.0, 0.0), (2.0, 0.5, 0.1), (4.0, 4.0, 0.25), (1.0, 0.5, 0.25)], P=1)


@pytest.mark.slow
@pytest.mark.parametrize("K", [1, 2, 3])
def test_elastic_thermodynamics_grid(K):
    values = (0.5, 1.0, 2.0, 4.0)
    _elastic(K, [(w, mu, phi) for w in values for mu in values for phi in (0.0, 0.1, 0.25)])


def _case_points():
    """Case I (ω = μ = 1, α = α0, λ = 0.5 and 4) and case II (μ = ω², α = α0 = 0.8, λ = 2)
    points at the DSMC density nσ² = 0.1, as one batch."""
    q = [dict(alpha=a, lam=lam, size_ratio=1.0) for lam in (0.5, 4.0) for a in (0.2, 0.5, 0.8)]
    q += [dict(alpha=0.8, lam=2.0, size_ratio=w) for w in (0.5, 1.0, 2.0, 3.0)]
    w = jnp.array([x["size_ratio"] for x in q])
    mu = jnp.where(jnp.array([x["lam"] for x in q]) == 2.0, w**2, 1.0)
    return jg.Params(
        alpha=jnp.array([x["alpha"] for x in q]),
        lam=jnp.array([x["lam"] for x in q]),
        size_ratio=w,
        mass_ratio=mu,
        phi=jg.solid_fraction(0.1),
    ).broadcast()


@pytest.mark.slow
def test_convergence_at_the_simulated_points():
    """The approach in K at the case I/II points (g* = 0; δ = ``moved``, the change from one
    order lower on each coefficient's scale, :data:`tracer_transport.SETTLED`). Measured at
    K = 4: D0* and D* move by ≤ 1.1%; D_T* and Λ do not settle but at case II ω = 2, 3 (δ 0.6%,
    0.3%): δ = 5.6, 4.1, 1.9% (case I λ = 0.5, α = 0.2, 0.5, 0.8), 3.9, 4.2, 3.0% (λ = 4),
    2.4, 2.4% (case II ω = 0.5, 1); at K = 5 δ ≤ 2.1%, settled at 7 of the 10 points. The
    slow part is the thermal diffusion D_T*, as for the Lorentz gas above."""
    d = jax.vmap(lambda p: tt.diffusion(p, K=4))(_case_points())
    settled = np.asarray(d.settled)
    assert settled.tolist() == [False] * 8 + [True, True]
    assert float(jnp.max(d.moved)) < 0.06 and d.flags
    assert float(jnp.max(jnp.abs(d.D0 / d.D0_lower - 1))) < 0.012
    assert float(jnp.max(jnp.abs(d.D - d.D_lower) / jnp.maximum(jnp.abs(d.D), d.D0))) < 0.012


@pytest.mark.slow  # compiling the gradient takes ~20 s at K = 1, ~1 min at K = 2
@pytest.mark.parametrize("K, P", [(1, 1), (2, 1), (2, 2)])
def test_gradients_match_central_differences(K, P):
    """jax.grad of Λ (g* = −1) with respect to μ, ω, α against central differences."""
    p = jg.Params(alpha=0.8, size_ratio=1.5, mass_ratio=2.0, phi=0.1, lam=2.0, gstar=-1.0)

    def lam(p):
        return tt.diffusion(p, K=K, P=P).Lambda

    grad = jax.grad(lam)(p)
    h = 1e-5
    for name in ("mass_ratio", "size_ratio", "alpha"):
        x = getattr(p, name)
        fd = (lam(p.replace(**{name: x + h})) - lam(p.replace(**{name: x - h}))) / (2 * h)
        assert float(getattr(grad, name)) == pytest.approx(float(fd), rel=1e-6, abs=1e-8)


@pytest.mark.parametrize("K", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_vmap_over_params_equals_the_loop(K):
    batch = jg.Params(
        alpha=jnp.array([0.8, 0.6, 1.0]),
        size_ratio=jnp.array([2.0, 0.5, 1.0]),
        mass_ratio=jnp.array([4.0, 0.3, 2.0]),
        phi=jnp.array([0.1, 0.0, 0.2]),
        lam=jnp.array([1.0, 2.0, 1.0]),
        gstar=jnp.array([-1.0, 0.0, -INF]),
    ).broadcast()
    out = jax.vmap(lambda p: tt.diffusion(p, K=K, P=1))(batch)
    for i in range(3):
        one = tt.diffusion(jax.tree_util.tree_map(lambda x, i=i: x[i], batch), K=K, P=1)
        for key in ("DT", "D", "Lambda", "DT_lower"):
            assert float(out[key][i]) == pytest.approx(float(one[key]), rel=1e-12, abs=1e-14)


def test_solve_carries_the_transport():
    """``sonine.solve`` returns D_T*, D*, Λ and their lower orders as ``diffusion`` does: at
    order 1 the paper's Eqs. (4.5), (4.6), (6.3); ``transport=False`` leaves them None."""
    p = POINTS[1]
    first = jg.sonine.solve(p, 1)
    assert float(first.DT) == pytest.approx(float(transport.DT(p)), rel=1e-12)
    assert float(first.Lambda) == pytest.approx(
        float(segregation.thermal_diffusion_factor(p)), rel=1e-12
    )
    s, d = jg.sonine.solve(p, 2), tt.diffusion(p, K=2)
    for name in ("DT", "D", "Lambda", "DT_lower", "D_lower", "Lambda_lower"):
        assert float(s[name]) == pytest.approx(float(d[name]), rel=1e-12), name
    assert float(s.DT_lower) == pytest.approx(float(first.DT), rel=1e-12)
    assert bool(s.transport_settled) == bool(d.settled)
    assert any("D_T*, D* or Lambda" in f for f in s.flags) == (not bool(d.settled))
    bare = jg.sonine.solve(p, 2, transport=False)
    assert bare.DT is None and bare.transport_settled is None and bare.D0 == s.D0
    assert "DT" in dict(s) and "DT" not in dict(bare) and None not in dict(bare).values()


def test_a_zero_of_lambda_at_infinite_gravity_can_settle():
    """Dilute, elastic, μ = 1: −D*/D0* = μξ = 1, so Λ/|g*| = −(D0* + D*)/(ξD0*) = 0 at every
    order. Its change is measured against the size of its terms, not against |Λ| = 0 (which
    made ``moved`` 0/0)."""
    p = jg.Params(alpha=1.0, size_ratio=2.0, mass_ratio=1.0, phi=0.0, gstar=-INF)
    d = tt.diffusion(p, K=2)
    assert abs(float(d.Lambda)) < 1e-12 and np.isfinite(float(d.moved))
