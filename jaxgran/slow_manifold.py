"""The homogeneous relaxation of the Galerkin moments (Δ*, a_p, γ0, b_p) and the slow
(normal-solution) manifold through the HSS: the slopes of every unknown along it, Eq. (a16)
at first order, which the Chapman–Enskog sources need beyond Maxwellians."""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from . import gas, tracer
from ._record import Record, entry, static
from .checks import checked
from .collision_moments import _coefficients, _gas_pair, _hss_degree, _hss_moments, _tracer_pair
from .params import Params
from .steady_state import _newton, _order, _solve_hss

__all__ = ["Manifold", "Moments", "manifold", "relaxation"]


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Moments(Record):
    """The Galerkin moments of a homogeneous state (a pytree), or their rates d/dτ; the
    unknowns of the HSS equations, here as free variables of a relaxing state."""

    delta_star: jax.Array = entry("Δ*", "Δ/v0 ∝ T^{−1/2}: the gas temperature")
    a: jax.Array = entry("a_p", "(a2, …, aP), the gas's Sonine coefficients")
    gamma0: jax.Array = entry("γ0", "T0/T")
    b: jax.Array = entry("b_p", "(b2, …, bP0), the tracer's Sonine coefficients")


def _cooling_shift(c, orders: int):
    """p (c_p − c_{p−1}) for p = 2..orders, c = (1, 0, c2, …): the change of the Sonine
    coefficients when the thermal speed shrinks, u L_p'(u) = p (L_p − L_{p−1})."""
    k = np.arange(2, orders + 1)
    return k * (c[k] - c[k - 1])


def _collision_rates(p: Params, m: Moments):
    """(1/nν) ∫ S_p(c²) J[f, f] dv for p = 1..P and (1/n0ν) ∫ S_p(c0²) J0[f0, f] dv for
    p = 1..P0, ν = nσv0 at the state's temperature; the first of each is ζ*, ζ0*."""
    dtype = jnp.result_type(m.delta_star, m.gamma0, p.alpha, 1.0)
    g, f = _coefficients(m.a, dtype), _coefficients(m.b, dtype)
    P, P0 = g.shape[0] - 1 or 1, f.shape[0] - 1 or 1
    gas_pair = _gas_pair(p.alpha, m.delta_star, _hss_degree(g, g, P))
    gas_rates = gas.chi(p.phi) * _hss_moments(gas_pair, g, g, P)
    pair = _tracer_pair(p, m.gamma0, p.lam * m.delta_star, _hss_degree(f, g, P0))
    tracer_rates = p.sigma_bar * tracer.chi0(p.phi, p.size_ratio) * _hss_moments(pair, f, g, P0)
    return (g, gas_rates), (f, tracer_rates)


@checked
def relaxation(p: Params, m: Moments) -> Moments:
    """The homogeneous relaxation of the Galerkin moments: d/dτ of (Δ*, a_p, γ0, b_p), with
    dτ = ν dt the collision clock (ν = nσ√(2T/m) at the current T).

    With a_p = (1/n) ∫ S_p(c²) f dv (S_p ⊥ S_q in the weight e^{−u}, a_0 = 1, a_1 = 0) and
    c² = mv²/2T(t), the homogeneous Enskog equation ∂_t f = J[f, f] gives

        d ln T/dτ = −ζ*,                              ζ* = R_1 = (1/nν) ∫ S_1 J,
        d a_p/dτ  = R_p + p ζ* (a_p − a_{p−1}),       R_p = (1/nν) ∫ S_p(c²) J[f, f] dv,

    the second term from ∂_t S_p(c²) = S_p'(c²) c² ζ and u S_p'(u) = p (S_p − S_{p−1}) (its
    p = 1 case, R_1 − ζ* = 0, is why a_1 stays 0). The tracer likewise, with its own
    temperature T0 (ζ0* = R0_1, R0_p = (1/n0ν) ∫ S_p(c0²) J0[f0, f] dv):

        d ln γ0/dτ = ζ* − ζ0*,     d b_p/dτ = R0_p + p ζ0* (b_p − b_{p−1}),

    and Δ* = Δ/√(2T/m) ∝ T^{−1/2}, so d ln Δ*/dτ = ζ*/2 (Δ0* = λΔ* follows). The R_p are
    the weak-form moments of :func:`solve`'s HSS equations, now with their prefactors
    (χ for the gas, (σ̄/σ)χ0 for the tracer); the HSS, ζ* = ζ0* = 0 and R_p = R0_p = 0, is
    the fixed point. Orders P and P0 are ``len(a) + 1`` and ``len(b) + 1``.
    """
    zeta, da, dlog_gamma0, db = _log_rates(p, m)
    return Moments(0.5 * m.delta_star * zeta, da, m.gamma0 * dlog_gamma0, db)


def _log_rates(p: Params, m: Moments):
    """ζ* (= −d ln T/dτ = 2 d ln Δ*/dτ), da/dτ, d ln γ0/dτ and db/dτ of :func:`relaxation`."""
    (g, gas_rates), (f, tracer_rates) = _collision_rates(p, m)
    zeta, zeta0 = gas_rates[0], tracer_rates[0]
    da = gas_rates[1:] + zeta * _cooling_shift(g, g.shape[0] - 1)
    db = tracer_rates[1:] + zeta0 * _cooling_shift(f, f.shape[0] - 1)
    return zeta, da, zeta - zeta0, db


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Manifold(Record):
    """The slow (normal-solution) manifold through the HSS at orders P, P0 (a pytree):
    the steady state and the slopes of every unknown along it, which the Chapman–Enskog
    sources T∂f^(0)/∂T and T∂f0^(0)/∂T need (T∂/∂T = −½Δ*∂/∂Δ*):"""

    delta_star: jax.Array = entry("Δ*", "the order-P HSS")
    a: jax.Array = entry("a_p", "(a2, …, aP) in the HSS")
    gamma0: jax.Array = entry("γ0", "T0/T in the order-P0 HSS")
    b: jax.Array = entry("b_p", "(b2, …, bP0) in the HSS")
    da: jax.Array = entry("Δ*∂a_p/∂Δ*", "slopes of the gas's Sonine coefficients")
    dgamma0: jax.Array = entry("Δ̃*∂γ0/∂Δ̃*", "slope of γ0 (Eq. a16 at P = P0 = 1)")
    db: jax.Array = entry("Δ̃*∂b_p/∂Δ̃*", "slopes of the tracer's Sonine coefficients")
    delta_dzeta: jax.Array = entry(
        "Δ*dζ*/dΔ*", "along the manifold, a_p(Δ*) included (Eq. a17 at P = 1)"
    )
    residual: jax.Array = entry("|r|", "the largest |equation| left (HSS and manifold)")
    P: int = static()
    P0: int = static()


Manifold.__doc__ += (
    "".join(
        f"\n    {k:<14}{symbol:<13}{doc}" for k, (symbol, doc) in Manifold.descriptions().items()
    )
    + "\n    P, P0         the orders (static)\n"
)


@checked(compiled=True, static_argnames=("P", "P0"))
def manifold(p: Params, P: int = 4, P0: int | None = None) -> Manifold:
    """The HSS at orders P (gas) and P0 (tracer, default P) and the slopes of its unknowns
    along the slow manifold: Δ*∂a_p/∂Δ*, Δ̃*∂γ0/∂Δ̃*, Δ̃*∂b_p/∂Δ̃* and Δ*dζ*/dΔ*.

    >>> m = manifold(Params(alpha=0.8, mass_ratio=2.0, lam=2.0), P=2)
    >>> m.da.shape, m.db.shape
    ((1,), (1,))

    Linearize :func:`relaxation` about the HSS in z = (ln Δ*, a, ln γ0, b) (one
    ``jax.jacfwd``): J = [[G, 0], [C, H]], the gas block G (P × P) feeding the tracer block
    H (P0 × P0) through C. The normal solution is the eigenvector of J of the temperature
    mode, v = (1, u, w), eigenvalue λ = ½Δ*dζ*/dΔ*: its components are the slopes
    d(·)/d ln Δ* directly. Writing G = [[g, gᵀ_a], [h, G_aa]], the gas part u = Δ*∂a/∂Δ*
    is the root of the invariance (Riccati) equation

        h + G_aa u − u (g + gᵀ_a u) = 0,     λ = g + gᵀ_a u,

    found by Newton's method from u = −(G_aa − g)⁻¹h (the root that continues the
    decoupled temperature mode as the coupling is turned on), and the tracer part solves
    the linear (H − λ) w = −C (1, u). At P = P0 = 1 this is Eq. (a16),
    Δ̃*∂γ0/∂Δ̃* = −γ0 C/(H − G) (:func:`jaxgran.tracer.dgamma0`). It diverges where λ meets
    an eigenvalue of H (a tracer relaxing as slowly as the gas's temperature) or of G_aa.
    At α = 1, Δ* = 0 and every slope vanishes. Differentiable (implicit function theorem
    at each root), ``vmap`` over ``Params`` (the orders are static).
    """
    P = _order("P", P)
    P0 = _order("P0", P if P0 is None else P0)
    ds1, g1 = gas.delta_star(p.alpha), tracer.gamma0(p)
    z_gas, z_tr, residual = _solve_hss(p, ds1, g1, (P, P0), (P, P0))
    hss = Moments(z_gas[0], z_gas[1:], jnp.exp(z_tr[0]), z_tr[1:])

    def field(z):  # the relaxation in z = (ln Δ*/Δ*_hss, a, ln γ0/γ0_hss, b)
        m = Moments(hss.delta_star * jnp.exp(z[0]), z[1:P], hss.gamma0 * jnp.exp(z[P]), z[P + 1 :])
        zeta, da, dlog_gamma0, db = _log_rates(p, m)
        return jnp.concatenate([0.5 * zeta[None], da, dlog_gamma0[None], db])

    zeros = jnp.zeros((1,), z_gas.dtype)
    z = jnp.concatenate([zeros, hss.a, zeros, hss.b])
    J = jax.jacfwd(field)(z)
    G, C, H = J[:P, :P], J[P:, :P], J[P:, P:]
    if P > 1:
        g, g_a, h, G_aa = G[0, 0], G[0, 1:], G[1:, 0], G[1:, 1:]

        def invariance(u):
            return h + G_aa @ u - u * (g + g_a @ u)

        u = _newton(invariance, -jnp.linalg.solve(G_aa - g * jnp.eye(P - 1, dtype=G.dtype), h))
        lam = g + g_a @ u
        residual = jnp.maximum(residual, jnp.max(jnp.abs(invariance(u))))
    else:
        u, lam = jnp.zeros((0,), G.dtype), G[0, 0]
    v = jnp.concatenate([jnp.ones((1,), G.dtype), u])
    w = jnp.linalg.solve(H - lam * jnp.eye(P0, dtype=H.dtype), -C @ v)
    return Manifold(
        delta_star=hss.delta_star,
        a=hss.a,
        gamma0=hss.gamma0,
        b=hss.b,
        da=u,
        dgamma0=hss.gamma0 * w[0],
        db=w[1:],
        delta_dzeta=2.0 * lam,
        residual=residual,
        P=P,
        P0=P0,
    )
