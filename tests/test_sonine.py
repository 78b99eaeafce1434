"""The converged Galerkin–Sonine theory (jaxgran.sonine): first order against the paper's
closed forms, the elastic and Lorentz limits, the mechanically equivalent tracer, exactness of
the quadrature, gradients, batching, bad input, and one seeded DSMC point."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import run_cli

import jaxgran as jg
from jaxgran import collision_moments, sonine
from jaxgran.collision_moments import _half_line_rule, _split_rule

POINTS = [
    jg.Params(alpha=0.7, alpha0=0.6, size_ratio=1.5, mass_ratio=2.0, phi=0.1, lam=2.0),
    jg.Params(alpha=0.3, alpha0=0.9, size_ratio=0.5, mass_ratio=0.25, phi=0.2, lam=0.5),
    jg.Params(alpha=0.95, size_ratio=3.0, mass_ratio=9.0, phi=0.0, lam=4.0),
]


@pytest.mark.parametrize("p", POINTS)
def test_first_order_is_the_papers_theory(p):
    """P = P0 = K = 1: ζ0* (Eq. 2.6.2) at any γ0, ζ* (Eq. 1.16) at any Δ*, ν_D* (Eq. 4.7),
    and the solution's Δ* (1.17), γ0 and D0* (4.4), to 1e-12."""
    for g in (0.4, 1.0, 2.5):
        assert abs(sonine.cooling_rate(p, g) - jg.zeta0_star(p, g)) < 1e-12
        assert abs(sonine.diffusion_matrix(p, g)[0, 0] / jg.nu_D(p, g) - 1) < 1e-12
    gas = jg.Params(alpha=p.alpha, phi=p.phi)
    for ds in (0.0, 0.2, 0.6):
        zeta = sonine.cooling_rate(gas, 1.0, delta0_star=ds)
        assert abs(zeta - jg.zeta_star(p.alpha, ds, p.phi)) < 1e-12
    s = sonine.solve(p, 1)
    assert abs(s.delta_star - jg.delta_star(p.alpha)) < 1e-12
    assert abs(s.gamma0 / jg.gamma0(p) - 1) < 1e-12
    assert abs(s.D0 / jg.D0(p) - 1) < 1e-12 and float(s.D0_1) == pytest.approx(
        float(jg.D0(p)), rel=1e-14
    )
    assert s.a.shape == s.b.shape == (0,) and bool(s.converged) and bool(s.settled)


def test_elastic_hard_disks():
    """α = α0 = 1, μ = ω = 1: symmetric positive definite Galerkin matrix, D0[2]/D0[1] = 43/42,
    and a series that converges (K = 2..8: 1.0238, 1.0264, 1.0269, 1.02704, 1.02708, ...)."""
    e = jg.Params()
    m = np.asarray(sonine.diffusion_matrix(e, 1.0, (), 8))
    assert np.allclose(m, m.T, atol=1e-13, rtol=0)
    assert np.all(np.linalg.eigvalsh(m) > 0)
    d0 = [float(jnp.linalg.solve(m[:k, :k], np.eye(k)[0])[0]) for k in range(1, 9)]
    assert d0[1] / d0[0] == pytest.approx(43 / 42, abs=1e-12)
    steps = np.diff(d0)
    assert np.all(steps > 0) and np.all(np.diff(steps) < 0) and steps[-1] < 1e-5 * d0[-1]
    s = sonine.solve(e, 1, 1, 2)  # the same through solve (R = (1, 0): Maxwellian tracer)
    assert float(s.D0 / s.D0_1) == pytest.approx(43 / 42, abs=1e-12)


def test_lorentz_gas_approaches_3pi_over_8():
    """μ → 0, α = 1: D0[K]/D0[1] rises slowly towards the exact 3π/8 (1.0, 1.100, 1.147,
    1.166 at K = 1, 2, 4, 8) and stays below it (nested bases: order k is the leading block)."""
    p = jg.Params(mass_ratio=1e-6)
    m = np.asarray(sonine.diffusion_matrix(p, jg.gamma0(p), (), 8))
    d0 = np.array([np.linalg.solve(m[:k, :k], np.eye(k)[0])[0] for k in (1, 2, 4, 8)])
    ratio = d0[1:] / d0[0]
    assert ratio[0] == pytest.approx(1.1, abs=1e-6)
    gaps = 3 * math.pi / 8 - ratio
    assert np.all(gaps > 0) and np.all(np.diff(gaps) < 0) and gaps[-1] < 0.015


def test_mechanically_equivalent_tracer():
    """μ = ω = 1, α0 = α, λ = 1: the tracer is a gas particle, γ0 = 1 and b_p = a_p."""
    s = sonine.solve(jg.Params(alpha=0.6, phi=0.2), 2)
    assert abs(s.gamma0 - 1) < 1e-12
    assert np.max(np.abs(s.b - s.a)) < 1e-12 and abs(s.a[0]) > 0.04


def test_rules_are_exact():
    """The half-line Gauss rule integrates what the even/odd Gauss–Laguerre split does, and a
    larger rule changes no moment."""
    poly = np.random.default_rng(0).normal(size=31)
    for rule in (_half_line_rule(30), _split_rule(30), _half_line_rule(40)):
        x, w = rule
        exact = sum(c * math.gamma(k / 2 + 1) for k, c in enumerate(poly))
        assert np.sum(w * np.polyval(poly[::-1], x)) == pytest.approx(exact, rel=1e-13)
    p, g, f = POINTS[0], (1.0, 0.0, -0.08, 0.02), (1.0, 0.0, 0.1)
    small = collision_moments._tracer_pair(p, 1.2, None, collision_moments._hss_degree(f, g, 3))
    large = collision_moments._tracer_pair(p, 1.2, None, collision_moments._hss_degree(f, g, 3) + 4)
    a, b = (
        collision_moments._hss_moments(x, jnp.array(f), jnp.array(g), 3) for x in (small, large)
    )
    assert np.allclose(a, b, rtol=1e-12, atol=1e-14)


def test_gradients_match_finite_differences():
    p = POINTS[0]
    f = lambda q: sonine.solve(q, 2, transport=False).D0  # solve is compiled: no jit around it
    grad = jax.grad(f)(p)
    for name in ("alpha", "mass_ratio", "lam"):
        h = 1e-5
        up, down = (f(p.replace(**{name: getattr(p, name) + d})) for d in (h, -h))
        assert float(getattr(grad, name)) == pytest.approx(float(up - down) / (2 * h), rel=1e-6)


def test_vmap_equals_loop_and_float32():
    pts = POINTS[:2]
    batch = jax.tree_util.tree_map(lambda *x: jnp.asarray(x), *pts)
    solve = lambda q: sonine.solve(q, 2, transport=False)  # solve is compiled
    out = jax.vmap(solve)(batch)
    for k, q in enumerate(pts):
        s = solve(q)
        assert np.allclose(out.D0[k], s.D0, rtol=1e-12) and np.allclose(out.b[k], s.b, atol=1e-12)
    lo = solve(jax.tree_util.tree_map(np.float32, pts[0]))
    assert lo.D0.dtype == jnp.float32 and np.isfinite(lo.D0)
    assert float(lo.D0) == pytest.approx(float(out.D0[0]), rel=1e-4)


def test_bad_input():
    p = POINTS[0]
    for order in (0, 2.5, True, "4"):
        with pytest.raises(ValueError, match="Sonine order"):
            sonine.solve(p, order)
    with pytest.raises(ValueError, match="too high for the quadrature"):
        sonine.solve(p, 7)
    with pytest.raises(ValueError, match="alpha must be in"):
        sonine.solve(p.replace(alpha=1.5), 2)


def test_solution_is_a_mapping_and_flags_batches():
    unsettled = sonine.solve(jg.Params(alpha=0.5, mass_ratio=0.01, lam=10.0), 2, transport=False)
    fine = sonine.solve(jg.Params(alpha=0.95, mass_ratio=4.0), 2, transport=False)
    assert unsettled["D0"] == unsettled.D0 and list(unsettled)[:3] == ["delta_star", "a", "gamma0"]
    transport = {"DT", "D", "Lambda", "DT_lower", "D_lower", "Lambda_lower", "transport_settled"}
    assert set(dict(fine)) == set(sonine.Solution.descriptions()) - transport and "P" not in fine
    with pytest.raises(KeyError, match="not computed"):
        fine["DT"]
    assert [1] not in fine and "D0" in fine
    batch = jax.tree_util.tree_map(lambda *x: np.stack(x), unsettled, fine, fine)
    (flag,) = batch.flags
    assert "at 1 of 3 points" in flag and f"{unsettled.flags[0].split('by ')[1][:5]}" in flag
    assert fine.flags == [] and jax.tree_util.tree_map(lambda x: x[1:], batch).flags == []


def test_unsettled_truncation_is_flagged():
    """A hot, light tracer (λ = 10, μ = 0.01): D0* still moves by several % per order."""
    s = sonine.solve(jg.Params(alpha=0.5, mass_ratio=0.01, lam=10.0), 2, transport=False)
    assert bool(s.converged) and not bool(s.settled)
    assert any("raise the order" in f for f in s.flags)


def test_converged_theory_matches_the_dsmc():
    """Case II, ω = 0.5 (first Sonine is 13% low there): one short seeded DSMC point against
    order 4, D0* within max(3%, 2σ), γ0 within 1%, the gas and tracer kurtosis within 0.02,
    the gas's c² density within 4 Poisson errors in every bin below c² = 2.4."""
    p = jg.Params(alpha=0.8, size_ratio=0.5, mass_ratio=0.25, phi=jg.solid_fraction(0.1), lam=2.0)
    (r,), _, _ = jg.dsmc.run(p, replicas=2, duration=100, particles=2000, tracers=200, key=1)
    s = sonine.solve(p, 4, transport=False)  # the run's own converged theory (one program)
    assert abs(r["D0"] / s.D0 - 1) <= max(0.03, 2 * r["D0_err"] / r["D0"])
    assert abs(r["D0"] / s.D0_1 - 1) > 0.1  # the first-Sonine miss this corrects
    assert abs(r["gamma0"] / s.gamma0 - 1) < 0.01
    assert abs(r["a2"] - s.a[0]) < 0.02 and abs(r["a2_tracer"] - s.b[0]) < 0.02
    u = 0.5 * (r["c2_bins"][1:] + r["c2_bins"][:-1])
    sonine_gas = np.exp(-u) * (1 + np.polynomial.laguerre.lagval(u, [0, 0, *s.a]))
    counts = r["density_gas"] * (u[1] - u[0]) * 2000 * r["snapshots"]  # c² < 2.4: > 4000 each
    z = (r["density_gas"] - sonine_gas) / (r["density_gas"] / np.sqrt(counts))
    assert np.max(np.abs(z[:12])) < 4  # Poisson errors (snapshots one τ apart: ~independent)


def test_cli_sonine():
    # P = P0 = 1, K = 2: the cheapest order with a Sonine correction (the subprocess compiles)
    run = run_cli("coefficients", "--alpha", "0.8", "--mass-ratio", "2", "--lam", "2", "--sonine",
                  "2", "--P", "1", "--P0", "1", "--json")  # fmt: skip
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)["sonine"]
    s = sonine.solve(jg.Params(alpha=0.8, mass_ratio=2.0, lam=2.0), 1, 1, 2)
    assert (out["order"], out["P"], out["P0"], out["K"]) == (2, 1, 1, 2) and out["flags"] == s.flags
    assert out["D0"] != pytest.approx(float(s.D0_1), rel=1e-3)  # K = 2 differs from the paper
    assert out["D0"] == pytest.approx(float(s.D0), rel=1e-12)
    assert out["gamma0"] == pytest.approx(float(s.gamma0), rel=1e-12)
    for key in ("DT", "D", "Lambda", "DT_lower", "Lambda_lower"):  # the first-Sonine names
        assert out[key] == pytest.approx(float(s[key]), rel=1e-12), key


def test_padded_orders_equal_the_static_ones():
    """One program for every order (the figures' ``sonine.padded``): pinning the unknowns
    beyond an order at zero and integrating with the top order's rules gives the static
    solve to rounding (those rules are exact for the lower orders' moments too), so the
    figures' converged values moved by ~1e-15 when they switched to it."""
    p = POINTS[0]
    top = 2
    for orders in ((1, 1, 1), (2, 2, 2), (2, 1, 2)):
        s, ref = sonine.padded(p, orders, top), sonine.solve(p, *orders, transport=False)
        for name in ("delta_star", "gamma0", "D0", "D0_lower", "gamma0_lower"):
            np.testing.assert_allclose(getattr(s, name), getattr(ref, name), rtol=1e-12)
        np.testing.assert_allclose(s.a[: orders[0] - 1], ref.a, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(s.beta[: orders[2]], ref.beta, rtol=1e-12, atol=1e-14)
        assert np.all(np.abs(s.a[orders[0] - 1 :]) < 1e-15) and bool(s.settled == ref.settled)
    with pytest.raises(ValueError, match="P0 must be a Sonine order in 1..top = 2"):
        sonine.padded(p, (1, 3, 1), top)
