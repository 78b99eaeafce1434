"""The gas's own Navier–Stokes heat flux (d = 2) at the Enskog level: the thermal conductivity
κ* = κ_k* + κ_c* and the coefficient μ* = μ_k* + μ_c* of q = −κ∇T − μ∇n (kinetic and
collisional-transfer parts), beyond first Sonine, with the non-Maxwellian HSS f^(0) of
:mod:`jaxgran.sonine`, at any solid fraction φ (φ = 0: the dilute gas).

**Equations.** Write f^(1) = 𝓐·∇ln T + 𝓒·∇ln n + … (Eq. 2.22). Expanding the Enskog
operator (Eq. 1.9) to first order, f(r + σ, v2) → f + σσ̂·∇f and χ at the pair's midpoint
(its gradient gives the ½φ∂_φ ln χ below), gives the one-component analogues of Eqs. (3.6),
(3.8), (3.9), (3.11); in the HSS (ζ^(0) = 0)

    (𝓛 + ½νΔ*dζ*/dΔ*) 𝓐 = 𝐀 = −V T∂_T f^(0) − (p/ρ)(1 + T∂_T ln p*) ∂f^(0)/∂V − 𝓚[T∂_T f^(0)],
     𝓛 𝓒 = 𝐂 = −V n∂_n f^(0) − m⁻¹(∂p/∂n) ∂f^(0)/∂V − (1 + ½φ∂_φ ln χ) 𝓚[f^(0)],

with 𝓛X = −χ(J[f^(0), X] + J[X, f^(0)]) the linearized Enskog operator (Eq. 1.9 with χ
constant) and 𝓚 the gas's collisional-transfer operator, Eq. (2.21) with tracer → gas
(σ̄ → σ, χ0 → χ, α0 → α, Δ0 → Δ). By parts (Eq. 1.10 with a σ̂), for any test function ψ,

    ∫ψ 𝓚[X] dv1 = −σ²χ ∫dv1 dv2 dσ̂ Θ(σ̂·g)(σ̂·g) σ̂ f^(0)(v1) X(v2) [ψ(v1′) − ψ(v1)].

The ½νΔ*dζ*/dΔ* term is what is left of −ζ^(0)T∂_T𝓐 − ½ζ^(0)(1 − Δ*∂ln ζ*/∂Δ*)𝓐 as
ζ^(0) → 0 (the derivative is the total one along the slow manifold,
:func:`jaxgran.sonine.manifold`'s ``delta_dzeta``, which holds χ); the ζ^(0)(1 + φ∂_φ ln χ)𝓐
of Eq. (3.8) vanishes there. The streaming sources come from −(∂_t^(1) + V·∇)f^(0) with the
Euler equation ∂_t^(1)U = −∇p/ρ, p = nTp* (Eq. 1.13.1b, :func:`jaxgran.gas.pressure`):
(1/n)∂p/∂T = p*(1 + T∂_T ln p*) = p* − ½Δ*∂p*/∂Δ* (:func:`jaxgran.gas.dp_dT`) and
(1/T)∂p/∂n = ξ = p* + φ∂p*/∂φ (:func:`jaxgran.gas.dp_dn`), both by autodiff at the order-P Δ*;
n∂_n f^(0) = f^(0), as the HSS shape does not depend on φ (χ scales the homogeneous
operator). With f^(0) = f_M(T)F(c²), F = 1 + Σ_p a_p S_p(c²), c = V/v0, F′ = dF/dc²,

    T∂_T f^(0) = f_M s_T,   s_T = (c² − 1)F − c²F′ + Σ_p (T∂_T a_p) S_p,   T∂_T a_p = −½Δ*∂a_p/∂Δ*,
    𝐀_k = V f_M [p_T (F − F′) − s_T],    𝐂_k = V f_M [(ξ − 1)F − ξF′]

(at φ = 0, p_T = ξ = 1: (2 − c²)F + (c² − 1)F′ − Σ(T∂_T a_p)S_p and −F′; the F′ terms are the
−(p/ρ)∂f^(0)/∂V that GBS18 omitted, the footnote to Eq. 2.22; for a Maxwellian they vanish
against V L_j^{(1)}, j ≥ 1, so 𝐂 = 𝓚 part only, which vanishes at α = 1: μ = 0).

**Heat flux.** The energy balance's collision integral splits (exchange 1 ↔ 2, σ̂ → −σ̂)
into the source −ζ and a divergence −∇·q_c, with

    q_c = −(σ²/2) ∫dv1 dv2 dσ̂ Θ(σ̂·g)(σ̂·g) σ̂ [ψ(v1′) − ψ(v1)] ∫_0^1 dλ f_2(r − λσ, r − λσ + σ),

ψ = mv²/2, f_2 = χ f f. To first order: χ[f^(0)f^(1) + f^(1)f^(0)] (the 𝓐, 𝓒 terms) plus
½σσ̂·∇ln T χ[f^(0)(v1)T∂_T f^(0)(v2) − T∂_T f^(0)(v1)f^(0)(v2)] (the "bulk" term; the ∇n and ∇χ
parts cancel: f^(0) ∝ n, and χ's midpoint is symmetric in λ). In reduced units (E below is
the plain node mean of :func:`_rule`, ê1 = σ̂, Δu = c1′² − c1²),

    κ_k* = √(π/2) α_1,     κ_c* = φχ Σ_k α_k Q_k + (2/π)φ²χ E[Δu (F1 s_T2 − s_T1 F2)],
    Q_k = E[Δu (c2x L_k^{(1)}(c2²) F1 + c1x L_k^{(1)}(c1²) F2)],

and μ_k* = √(π/2) α_1^𝓒, μ_c* = φχ Σ_k α_k^𝓒 Q_k (κ* = κ/κ0, μ* = nμ/(Tκ0),
κ0 = (2/σ)√(T/πm) the elastic dilute first-Sonine conductivity of hard disks).

**Galerkin.** 𝓐 = f_M V Σ_{k=1..K} (α_k/ν) L_k^{(1)}(c²), ν = nσv0, tested with V L_j^{(1)}(c²),
j = 1..K (the k = 0 term, V f_M, carries mass flux, which the gas has none of; its test
equation is momentum conservation, ⟨V, 𝐀⟩ = ⟨V, 𝐂⟩ = 0: with a Maxwellian f^(0) it is
exactly the collisional pressure p* − 1 of Eq. 1.13.1b, a test of 𝓚; with the order-P f^(0)
the exact Enskog p* differs from that Maxwellian one, and the residual, 0.02–0.3% of
p* − 1 at P = 4, α = 0.8–0.3, φ = 0.2, is what the j ≥ 1 truncation leaves out). With
∫ V_i V_i f_M L_j^{(1)} L_k^{(1)} dv = ½ n v0² (k + 1) δ_jk, in units of n v0² ν,

    Σ_k [χΛ_jk + ½ (½Δ*dζ*/dΔ*) (k + 1) δ_jk] α_k = ½ ∫ u e^{−u} L_j^{(1)}(u) [p_T(F − F′) − s_T] du
                                                + (2/π)φχ √(2π) E[F1 s_T2 Δψ_j],

ψ_j = c_x L_j^{(1)}(c²), Δψ_j = ψ_j(c1′) − ψ_j(c1); 𝓒 likewise with [(ξ − 1)F − ξF′] and
(2/π)φχ(1 + ½φ∂_φ ln χ)√(2π) E[F1 F2 Δψ_j], without the rate term.

**First Sonine in closed form** (K = 1, Maxwellian f^(0); integrated by hand, tested):
with r = √(π/2), y = φχ,

    κ_c* = κ_k* (3/4) y [(1+α) + Δ*/r] + (2/π) φ y [(1+α) + rΔ*],
    E[(c2² − 1)Δψ_1] = r(3/16)(1+α)²(2α−1) + Δ*[(9/8)(1+α)² − (3/4)(1+α) − 3/16]
                       + (3/4)r(1+α)Δ*² + Δ*³/4,
    E[Δψ_1] = −(3/8)rα(1−α²) + Δ*[(3/2)(1+α)² − 3(1+α) + 3/4] + (3/2)rαΔ*² + Δ*³,

the 𝓐 and 𝓒 sources' 𝓚 parts being 2y/r times these (times 1 + ½φ∂_φ ln χ for 𝓒). At Δ* = 0
they are Garzó and Dufty's (1999) Enskog terms; at α = 1 κ* = (1/χ)(1 + 3y/2)² + (4/π)φy.

The matrix Λ_jk is the weak form of the Boltzmann operator (χ = 1) with both particles'
test functions,

    Λ_jk = −(1/nν n v0²) σ ∫dv1 dv2 X_k(v1) f^(0)(v2) ∫dσ̂ Θ(σ̂·g)(σ̂·g) [ψ_j(v1′) + ψ_j(v2′)
           − ψ_j(v1) − ψ_j(v2)],    X_k = f_M V_i L_k^{(1)},  ψ_j = V_i L_j^{(1)},

averaged over the component i. In c1 = (x + y)/√2, c2 = (y − x)/√2 (Jacobian 1, weight
e^{−x²−y²}, g = √2 v0 x) and with σ̂ fixed to ê1 (each integrand, its vectors contracted, is a
joint rotation invariant: a factor 2π), v1′ = v1 − qσ̂, v2′ = v2 + qσ̂, q = (1+α)x1/√2 + Δ*,
it is −√(2π) E[…] with x1 on the Gauss rule of 2x e^{−x²} (``collision_moments._half_line_rule``)
and y1, x2, y2 on Gauss–Hermite: exact, as every integrand is a polynomial. Degrees (in the
reduced velocities): Λ (2K + 1) [trial] + (2K + 1) [test] + 2P [F(c2²)]; the 𝓚 sources
(2K + 1) [Δψ_j] + 2P [F1] + (2P + 2) [s_T2]; Q_k 2 [Δu] + (2K + 1) + 2P; the bulk term
2 + 2P + (2P + 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from . import gas, slow_manifold
from ._autodiff import log_derivative
from ._record import Record, entry, static
from .checks import checked
from .collision_moments import (
    MAX_DEGREE,
    _coefficients,
    _gauss_rule,
    _half_line_rule,
    _laguerre,
    _laguerre_rule,
    _series,
)
from .params import Params

__all__ = [
    "PRESSURES",
    "HeatFlux",
    "cooling_rate",
    "heat_flux",
    "heat_matrix",
    "pressure_derivatives",
    "transfer_moments",
]


def _rule(degree: int, dtype):
    """Nodes (x1, y1, x2, y2) on a 4-D tensor grid and their weights (summing to 1), exact
    for polynomials of the given degree against 2x1 e^{−x1²} e^{−y1²−x2²−y2²}/π^{3/2}."""
    x, wx = (jnp.asarray(v, dtype) for v in _half_line_rule(degree))
    y, wy = (jnp.asarray(v, dtype) for v in _gauss_rule(degree))
    grids = jnp.meshgrid(x, y, y, y, indexing="ij")
    w = wx[:, None, None, None] * wy[:, None, None] * wy[:, None] * wy
    return [g.ravel() for g in grids], w.ravel()


class _GasPair:
    """A gas–gas collision on the nodes of :func:`_rule`: pre- and post-collision reduced
    velocities (c1, c2, c1′, c2′), each a pair of components, σ̂ = ê1."""

    def __init__(self, alpha, delta_star, degree: int):
        if degree > MAX_DEGREE:
            raise ValueError(
                f"Sonine orders too high for the quadrature: an integrand of degree {degree} > "
                f"MAX_DEGREE = {MAX_DEGREE} (keep 4K + 2 + 2P and 2K + 4P + 4 "
                f"≤ {MAX_DEGREE})"
            )
        dtype = jnp.result_type(alpha, delta_star, 1.0)
        (x1, y1, x2, y2), self.weights = _rule(degree, dtype)
        r = 1.0 / math.sqrt(2.0)
        self.c1 = (r * (x1 + y1), r * (x2 + y2))
        self.c2 = (r * (y1 - x1), r * (y2 - x2))
        q = (1.0 + alpha) * r * x1 + delta_star
        self.c1p = (self.c1[0] - q, self.c1[1])
        self.c2p = (self.c2[0] + q, self.c2[1])

    def mean(self, values):
        """√(2π) E[values] over the nodes (last axis): the weak-form integral in units of
        n ν n v0^k for a test function of degree k in the reduced velocities."""
        return math.sqrt(2.0 * math.pi) * (values @ self.weights)


def _sq(c):
    return c[0] ** 2 + c[1] ** 2


@checked
def cooling_rate(alpha, delta_star, a=()):
    """ζ* = −(1/nTν) ∫ (m/2)v² J[f, f] dv of the dilute gas with Sonine coefficients a, from
    this module's two-particle quadrature (the check of its normalization against
    Eq. 1.16 and :func:`jaxgran.sonine.cooling_rate`)."""
    dtype = jnp.result_type(alpha, delta_star, 1.0)
    g = _coefficients(a, dtype)
    pair = _GasPair(alpha, delta_star, 2 + 4 * (g.shape[0] - 1))
    F = _series(g, _sq(pair.c1)) * _series(g, _sq(pair.c2))
    change = _sq(pair.c1p) + _sq(pair.c2p) - _sq(pair.c1) - _sq(pair.c2)
    return -0.5 * pair.mean(F * change)


def _vector_sonine(c, K: int):
    """c_i L_k^{(1)}(c²) for k = 1..K: an array (K, 2, nodes)."""
    L = _laguerre(_sq(c), K, 1.0)[1:]
    return jnp.stack([L * c[0], L * c[1]], axis=1)


@checked(compiled=True, static_argnames=("K",))
def heat_matrix(alpha, delta_star, a=(), K: int = 1):
    """Λ_jk, j, k = 1..K: the Galerkin matrix of the linearized Boltzmann operator of the
    dilute gas (with f^(0) of Sonine coefficients a) on the vector Sonine polynomials
    V L_k^{(1)}(c²), in units of n v0² ν (module docstring). Symmetric for a Maxwellian."""
    dtype = jnp.result_type(alpha, delta_star, 1.0)
    g = _coefficients(a, dtype)
    P = g.shape[0] - 1
    pair = _GasPair(alpha, delta_star, 2 * (2 * K + 1) + 2 * P)
    trial = _vector_sonine(pair.c1, K) * _series(g, _sq(pair.c2))
    test = (
        _vector_sonine(pair.c1p, K)
        + _vector_sonine(pair.c2p, K)
        - _vector_sonine(pair.c1, K)
        - _vector_sonine(pair.c2, K)
    )
    # ½ Σ_i (component average) of test_j · trial_k, then the weights
    return -pair.mean(0.5 * jnp.einsum("jin,kin->jkn", test, trial))


def _series_pair(a, da, dtype):
    """Sonine coefficients of F = f^(0)/f_M, (1, 0, a2, …), and of Σ_p (T∂_T a_p) S_p."""
    g = _coefficients(a, dtype)
    t = _coefficients(-0.5 * jnp.asarray(da, dtype), dtype).at[0].set(0.0)
    return g, t


def _shape(g, t, u):
    """F, F′ = dF/du and s_T = T∂_T f^(0)/f_M = (u − 1)F − uF′ + Σ_p (T∂_T a_p) S_p at u = c²
    (T∂_T f_M = (c² − 1) f_M in d = 2, T∂_T c² = −c², S_p′ = −L_{p−1}^{(1)})."""
    F = _series(g, u)
    dF = -_series(g[1:], u, 1.0) if g.shape[0] > 1 else jnp.zeros_like(u)
    return F, dF, (u - 1) * F - u * dF + _series(t, u)


def _sources(a, da, K: int, dtype, dp_dT=1.0, dp_dn=1.0):
    """½ ∫ u e^{−u} L_j^{(1)}(u) s(u) du, j = 1..K, for the streaming parts of the ∇ln T
    source, s = p_T(F − F′) − s_T, and of the ∇ln n source, s = (ξ − 1)F − ξF′ (p_T, ξ:
    ``dp_dT``, ``dp_dn``; at φ = 0 both are 1)."""
    g, t = _series_pair(a, da, dtype)
    P = g.shape[0] - 1
    u, w = (jnp.asarray(v, dtype) for v in _laguerre_rule((K + P + 1) // 2 + 1, 1.0))
    F, dF, s_T = _shape(g, t, u)
    test = _laguerre(u, K, 1.0)[1:]
    temperature = dp_dT * (F - dF) - s_T
    density = (dp_dn - 1.0) * F - dp_dn * dF
    return 0.5 * test @ (w * temperature), 0.5 * test @ (w * density)


@checked(compiled=True, static_argnames=("K",))
def transfer_moments(alpha, delta_star, a=(), da=(), K: int = 1):
    """The collisional-transfer moments of the module docstring, on one two-particle rule:
    √(2π)E[F1 s_T2 Δψ_j] and √(2π)E[F1 F2 Δψ_j] for j = 0..K (j = 0: the momentum, ψ_0 = c_x,
    whose sum with the streaming part vanishes), Q_k (k = 1..K) and the bulk mean
    E[Δu (F1 s_T2 − s_T1 F2)], for f^(0) with Sonine coefficients a and slopes da = Δ*∂a/∂Δ*."""
    dtype = jnp.result_type(alpha, delta_star, 1.0)
    g, t = _series_pair(a, da, dtype)
    P = g.shape[0] - 1
    pair = _GasPair(alpha, delta_star, max(2 * K + 4 * P + 3, 4 * P + 4))
    (u1, u2, u1p) = (_sq(pair.c1), _sq(pair.c2), _sq(pair.c1p))
    F1, _, s1 = _shape(g, t, u1)
    F2, _, s2 = _shape(g, t, u2)
    dpsi = pair.c1p[0] * _laguerre(u1p, K, 1.0) - pair.c1[0] * _laguerre(u1, K, 1.0)
    du = u1p - u1
    L1, L2 = _laguerre(u1, K, 1.0)[1:], _laguerre(u2, K, 1.0)[1:]
    flux = pair.mean(du * (pair.c2[0] * L2 * F1 + pair.c1[0] * L1 * F2))
    bulk = pair.mean(du * (F1 * s2 - s1 * F2))
    root = math.sqrt(2.0 * math.pi)
    return pair.mean(dpsi * (F1 * s2)), pair.mean(dpsi * (F1 * F2)), flux / root, bulk / root


PRESSURES = ("paper", "enskog")
"""The pressure p* in the sources' p_T = (1/n)∂p/∂T and ξ = (1/T)∂p/∂n: ``"paper"``, Eq.
(1.13.1b) (the Maxwellian Enskog pressure) at the order-P Δ*; ``"enskog"``, the Enskog
pressure of the order-P f^(0) itself, read off the momentum test equations (j = 0):
p_T = 1 − (4/π)φχ √(2π)E[F1 s_T2 Δψ_0], ξ = 1 − (4/π)φχ(1 + ½φ∂_φ ln χ) √(2π)E[F1 F2 Δψ_0],
so that momentum is conserved exactly at every order (equal to "paper" when P = 1)."""


def pressure_derivatives(alpha, phi, m, pressure: str = "paper"):
    """(p_T, ξ) = ((1/n)∂p/∂T, (1/T)∂p/∂n) on the manifold ``m`` (:func:`sonine.manifold`)
    with the pressure of :data:`PRESSURES`."""
    if pressure not in PRESSURES:
        raise ValueError(f"pressure must be one of {PRESSURES}, got {pressure!r}")
    if pressure == "paper":
        return gas.dp_dT(alpha, phi, m.delta_star), gas.dp_dn(alpha, phi, m.delta_star)
    chi = gas.chi(phi)
    transfer_T, transfer_n, _, _ = transfer_moments(alpha, m.delta_star, m.a, m.da, 1)
    gradient_chi = 1.0 + 0.5 * log_derivative(gas.chi, phi) / chi
    y = (4.0 / math.pi) * phi * chi
    return 1.0 - y * transfer_T[0], 1.0 - y * gradient_chi * transfer_n[0]


def _response(alpha, phi, m, K: int, pressure: str = "paper"):
    """The Sonine coefficients (α_k, α_k^𝓒), k = 1..K, of the gas's 𝓐 and 𝓒 (units 1/ν:
    𝓐 = f_M V Σ_k (α_k/ν) L_k^{(1)}(c²)) on the manifold ``m`` of
    :func:`jaxgran.sonine.manifold` (its gas part), and (matrix, rate, source_T) of the
    ∇ln T system with the heat-flux moments (Q_k, bulk) of :func:`transfer_moments`."""
    dtype = m.delta_star.dtype
    chi = gas.chi(phi)
    y = phi * chi
    matrix = chi * heat_matrix(alpha, m.delta_star, m.a, K)
    rate = 0.25 * m.delta_dzeta  # ½ (½Δ*dζ*/dΔ*) times (k + 1), below; ζ* holds χ
    norm = jnp.arange(2, K + 2, dtype=dtype)
    dp_dT, dp_dn = pressure_derivatives(alpha, phi, m, pressure)
    source_T, source_n = _sources(m.a, m.da, K, dtype, dp_dT, dp_dn)
    transfer_T, transfer_n, flux, bulk = transfer_moments(alpha, m.delta_star, m.a, m.da, K)
    gradient_chi = 1.0 + 0.5 * log_derivative(gas.chi, phi) / chi
    source_T = source_T + (2.0 / math.pi) * y * transfer_T[1:]
    source_n = source_n + (2.0 / math.pi) * y * gradient_chi * transfer_n[1:]
    coef_T = jnp.linalg.solve(matrix + jnp.diag(rate * norm), source_T)
    coef_n = jnp.linalg.solve(matrix, source_n)
    return coef_T, coef_n, (matrix, rate, source_T, flux, bulk)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class HeatFlux(Record):
    """The gas's heat-flux coefficients at order K (f^(0) at order P), a pytree:"""

    kappa: jax.Array = entry("κ*", "κ/κ0, κ0 = (2/σ)√(T/πm): the thermal conductivity κ_k* + κ_c*")
    mu: jax.Array = entry("μ*", "nμ/(Tκ0): the coefficient of −∇n in q, μ_k* + μ_c*")
    kappa_k: jax.Array = entry("κ_k*", "the kinetic part of κ*")
    kappa_c: jax.Array = entry("κ_c*", "the collisional-transfer part of κ* (0 at φ = 0)")
    mu_k: jax.Array = entry("μ_k*", "the kinetic part of μ*")
    mu_c: jax.Array = entry("μ_c*", "the collisional-transfer part of μ* (0 at φ = 0)")
    coefficients_T: jax.Array = entry("α_k", "the K Sonine coefficients of 𝓐 (units 1/ν)")
    coefficients_n: jax.Array = entry("α_k^𝓒", "the K Sonine coefficients of 𝓒")
    kappa_1: jax.Array = entry("κ*[1]", "κ* at K = 1 with the same f^(0)")
    K: int = static()
    P: int = static()


@checked(compiled=True, static_argnames=("K", "P", "pressure"))
def heat_flux(alpha, K: int = 4, P: int = 4, phi=0.0, pressure: str = "paper") -> HeatFlux:
    """κ* and μ* of the Δ-model gas in its HSS at solid fraction φ (Enskog; φ = 0: dilute),
    𝓐 and 𝓒 at Sonine order K with the order-P HSS f^(0) and its slow-manifold slopes
    (module docstring), p_T and ξ from the ``pressure`` of :data:`PRESSURES`.

    >>> round(float(heat_flux(1.0, K=1, P=1).kappa), 6)  # the elastic first-Sonine value
    1.0
    >>> h = heat_flux(1.0, K=1, P=1, phi=0.2)  # Enskog: (1 + 3φχ/2)²/χ + (4/π)φ²χ
    >>> round(float(h.kappa), 6), round(float(h.kappa_c), 6)
    (1.502305, 0.500935)
    """
    p = Params(alpha=alpha, alpha0=alpha, phi=phi)
    m = slow_manifold.manifold(p, P, 1)
    chi = gas.chi(phi)
    y = phi * chi
    coef_T, coef_n, (matrix, rate, source_T, flux, bulk) = _response(alpha, phi, m, K, pressure)
    first = source_T[0] / (matrix[0, 0] + rate * 2.0)
    factor = math.sqrt(math.pi / 2.0)
    transfer = y * flux
    bulk = (2.0 / math.pi) * phi * y * bulk
    kappa_k, kappa_c = factor * coef_T[0], transfer @ coef_T + bulk
    mu_k, mu_c = factor * coef_n[0], transfer @ coef_n
    return HeatFlux(
        kappa=kappa_k + kappa_c,
        mu=mu_k + mu_c,
        kappa_k=kappa_k,
        kappa_c=kappa_c,
        mu_k=mu_k,
        mu_c=mu_c,
        coefficients_T=coef_T,
        coefficients_n=coef_n,
        kappa_1=(factor + transfer[0]) * first + bulk,
        K=K,
        P=P,
    )
