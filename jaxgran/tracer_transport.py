"""The tracer's mass flux beyond first Sonine (d = 2): D_T*, D* (Eqs. 3.3, 3.5) and Λ (Eq. 6.3)
from 𝓐0 and 𝓒0 (Eqs. 3.6, 3.8) at Sonine order K, with the non-Maxwellian HSS f^(0), f0^(0)
of :mod:`jaxgran.sonine`, the collisional transfer 𝓚0, and the couplings J0[f0^(0), 𝓐] and
J0[f0^(0), 𝓒] to the gas's own first-order response (:mod:`jaxgran.gas_transport`).

**Equations.** Per ∇ln T and ∇ln n (f0^(1) = 𝓐0·∇ln T + 𝓒0·∇ln n + 𝓑0·∇ln n0 + …, the
paper's 𝓐0 times T and 𝓒0 times n; f^(1) = 𝓐·∇ln T + 𝓒·∇ln n, Eq. 2.22), in the HSS
(ζ^(0) = 0; of −ζ^(0)T∂_T𝓐0 − ½ζ^(0)(1 − Δ*∂ln ζ*/∂Δ*)𝓐0 only ½νΔ*dζ*/dΔ* 𝓐0 is left, the
slope along the slow manifold, :func:`jaxgran.sonine.manifold`'s ``delta_dzeta``; the
ζ^(0)(1 + φ∂_φ ln χ)𝓐0 of Eq. 3.8 vanishes):

    (𝓛0 + ½νΔ*dζ*/dΔ*) 𝓐0 = 𝐀0 + J0[f0^(0), 𝓐],       𝓛0 𝓒0 = 𝐂0 + J0[f0^(0), 𝓒],
    𝓛0 X = −J0[X, f^(0)],
    𝐀0 = −V T∂_T f0^(0) − (T/m)p_T ∂f0^(0)/∂V − 𝓚0[T∂_T f^(0)]                  (Eq. 3.9),
    𝐂0 = −V n∂_n f0^(0) − (T/m)ξ ∂f0^(0)/∂V − c_μ 𝓚0[f^(0)]                       (Eq. 3.11),

p_T = (1/n)∂p/∂T = p* − ½Δ*∂p*/∂Δ* and ξ = (1/T)∂p/∂n = p* + φ∂p*/∂φ (Eq. 1.13.1b by autodiff
at the order-P Δ*, :func:`jaxgran.gas.dp_dT`, :func:`jaxgran.gas.dp_dn`, as in
:mod:`jaxgran.gas_transport`; or the Enskog pressure of the order-P f^(0),
:data:`jaxgran.gas_transport.PRESSURES`), c_μ = (1+ω)^{-2} ∂(μ0/T)/∂φ / χ0 with the paper's
μ0 (Eq. 4.13, :func:`jaxgran.tracer.dmu0_dphi`), and n∂_n f0^(0) = 0 (the HSS does not
depend on φ, and f0^(0) ∝ n0). The gravity term cancels against ∂_t^(1)U = −∇p/ρ + g. With
f0^(0) = f0M(T0) F0(c0²), F0 = 1 + Σ_p b_p S_p, c0 = V/v_t, v_t = √(2T0/m0), T0 = γ0 T:

    T∂_T f0^(0) = f0M s0_T,  s0_T = τ[(c0² − 1)F0 − c0²F0′] − ½ Σ_p (Δ̃*∂b_p/∂Δ̃*) S_p,
    τ = 1 − ½ Δ̃*∂ln γ0/∂Δ̃*  (T∂_T ln T0 along the manifold),
    −(T/m)∂f0^(0)/∂V = θ V f0M (F0 − F0′),  θ = μ/γ0.

By parts (Eqs. b2 and 1.10), for a test function ψ of the tracer's velocity,

    ∫ψ·𝓚0[X] dv1 = −σ̄²χ0 ∫dv1 dv2 dσ̂ Θ(σ̂·g)(σ̂·g) f0^(0)(v1) X(v2) σ̂·[ψ(v1′) − ψ(v1)],
    ∫ψ·J0[f0^(0), 𝓨] dv1 = σ̄χ0 ∫dv1 dv2 dσ̂ Θ(σ̂·g)(σ̂·g) f0^(0)(v1) 𝓨(v2)·[ψ(v1′) − ψ(v1)].

**Galerkin.** 𝓐0 = −(1/ν) f0M V Σ_{k<K} x_k L_k^{(1)}(c0²), 𝓒0 likewise with y_k, tested with
ψ_j = V L_j^{(1)}(c0²), j < K; the gas's 𝓐 = f_M V Σ_{k=1..K−1} (α_k/ν) L_k^{(1)}(c²) and 𝓒
(α_k^𝓒) at gas order K − 1, so that with f0 = x0 f (mechanically equivalent) both span the
same functions and 𝓐0 = x0𝓐 solves the tracer's equations exactly (x_0 = 0, x_k = −α_k).
K = 1 is the paper: no gas response (𝓐 = 𝓒 = 0). With ∫ψ_j·f0M V L_k = n0 v_t² (k+1)δ_jk,
in units of n0 v_t²,

    Σ_k [Λ_jk + ½Δ*dζ*/dΔ* (k+1)δ_jk] x_k = S_j + T_j[f_M s_T] + Σ_k W_jk α_k,
    Σ_k  Λ_jk y_k                          = C_j + c_μ T_j[f_M F] + Σ_k W_jk α_k^𝓒,
    S_j = ∫ u e^{−u} L_j^{(1)}(u) [s0_T − θ p_T (F0 − F0′)] du,
    C_j = −θξ ∫ u e^{−u} L_j^{(1)}(u) (F0 − F0′) du,
    T_j[f_M h] = −(4φ/π)(σ̄/σ)² χ0 √θ (√π/t) E[F0(c1²) h(c2²) Δψ_j],
    W_jk       = −(σ̄/σ) χ0 √θ (√π/t) E[F0(c1²) c2₁ L_k^{(1)}(c2²) Δψ_j],

Λ_jk the tracer's diffusion matrix (:func:`jaxgran.sonine.diffusion_matrix`, Λ_00 = ν_D*),
Δψ_j = c1₁′L_j^{(1)}(c1′²) − c1₁L_j^{(1)}(c1²) (the σ̂ = ê1 component; the other one, odd in
c1₂ and in c2₂, averages out), E and t the rotated-pair mean of ``collision_moments._Pair``
(√θ = v_gas/v_t converts the reduced velocities), F and s_T the gas's F and T∂_T f^(0)/f_M
(:mod:`jaxgran.gas_transport`). Then (Eqs. 3.3, 3.5 per ∇ln T, ∇ln n: j0 = −ρD_T∇ln T − m0D∇ln n)

    D_T* = γ0 x_0,   D* = γ0 y_0,   D0* = γ0 β_0 (Λβ = R, :mod:`jaxgran.sonine`),

and Λ of Eq. (6.3) with the same p_T, ξ. At K = P = P0 = 1: S_0 = τ − θp_T, γ0 T_0[f_M s_T]
and γ0 c_μ T_0[f_M] are Eqs. (a11), (a14) times their factors, so D_T* = X0*/(ν_D* + ½Δ*∂ζ*/∂Δ*)
and D* = Y0*/ν_D* (Eqs. 4.5, 4.6). At α = α0 = 1 (Maxwellians at one temperature)
𝓚0[f_M] ∝ V f0M, so C_j + c_μT_j ∝ δ_j0 = R_j and −D*/D0* = μξ − φ∂(μ0/T)/∂φ at every K
(the equilibrium profile in gravity).

Polynomial degrees (reduced velocities), which size the rules (``MAX_DEGREE`` guards them):
T_j: 2P0 [F0] + (2K − 1) [Δψ_j] + (2P + 2) [s_T]; W: 2P0 + (2K − 1) + (2K − 1) [c2₁L_k];
S_j, C_j: K − 1 [L_j] + P0 + 1 [s0_T] in u.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from . import collision_moments, gas_transport, slow_manifold, sonine, tracer
from ._record import Record, entry, static
from .checks import checked
from .collision_moments import (
    _diffusion_source,
    _laguerre,
    _laguerre_rule,
    _series,
    _square_rule,
    _tracer_pair,
    diffusion_matrix,
)
from .params import Params
from .steady_state import _order

__all__ = ["Diffusion", "SETTLED", "diffusion", "moments"]

SETTLED = sonine.SETTLED
"""D_T*, D* and Λ are ``settled`` when each moved by less than this from one order lower
(K − 1, P − 1, P0 − 1, none below 1), relative to max(|X|, D0*) for X = D_T*, D* (the three
enter Λ on one footing, and D_T* passes through 0) and for Λ to the larger of |Λ| and the size
of its two terms, (|ξD_T*| + |(D0* + D*)(g* + p_T)|)/(ξD0*) ((|D0*| + |D*|)/(ξD0*), those of
Λ/|g*|, when |g*| = ∞: at a zero of Λ its own size is no scale)."""


def _slopes(c, dtype):
    """Sonine coefficients of −½ Σ_p (Δ*∂c_p/∂Δ*) S_p = Σ_p (T∂_T c_p) S_p (none for p < 2)."""
    return collision_moments._coefficients(-0.5 * jnp.asarray(c, dtype), dtype).at[0].set(0.0)


def _streaming(m, theta, dp_dT, dp_dn, K: int, dtype):
    """S_j and C_j, j < K (module docstring): the streaming parts of 𝐀0 and 𝐂0 tested with
    V L_j^{(1)}(c0²), in units of n0 v_t²."""
    f = collision_moments._coefficients(m.b, dtype)
    n = (K + f.shape[0] - 1) // 2 + 1  # degree (K − 1) + (P0 + 1) in u against u e^{−u}
    u, w = (jnp.asarray(v, dtype) for v in _laguerre_rule(n, 1.0))
    F0 = _series(f, u)
    dF0 = -_series(f[1:], u, 1.0) if f.shape[0] > 1 else jnp.zeros_like(u)
    tau = 1.0 - 0.5 * m.dgamma0 / m.gamma0
    s0T = tau * ((u - 1.0) * F0 - u * dF0) + _series(_slopes(m.db, dtype), u)
    test = _laguerre(u, K - 1, 1.0)
    pressure = test @ (w * (F0 - dF0))
    return test @ (w * s0T) - theta * dp_dT * pressure, -theta * dp_dn * pressure


@checked(compiled=True, static_argnames=("K",))
def moments(p: Params, m: slow_manifold.Manifold, K: int = 1):
    """The collisional moments of the module docstring on the manifold ``m`` (orders
    ``m.P``, ``m.P0``): (T_j[f_M s_T], T_j[f_M F]) as an array (K, 2) and W_jk (K × K − 1),
    j < K, k = 1..K − 1."""
    dtype = jnp.result_type(m.delta_star, m.gamma0, 1.0)
    f = collision_moments._coefficients(m.b, dtype)  # tracer F0
    g = collision_moments._coefficients(m.a, dtype)  # gas F
    nF0, nF = f.shape[0] - 1, g.shape[0] - 1  # degrees in c² (0 for a Maxwellian)
    half = max(nF0 + K + nF + 1, nF0 + 2 * K - 1)  # (module docstring: degrees) / 2
    pair = _tracer_pair(p, m.gamma0, p.lam * m.delta_star, half)
    z1, w1 = pair.rule(_square_rule, nF0 + K - 1)  # c1₂²: F0, L_j
    z2, w2 = pair.rule(_square_rule, max(nF + 1, K - 1))  # c2₂²: s_T, L_k
    a1, q, b1 = pair.a1, pair.q, pair.b1
    before, after = a1**2 + z1, (a1 - q) ** 2 + z1
    L_before, L_after = _laguerre(before, K - 1, 1.0), _laguerre(after, K - 1, 1.0)
    dpsi = (a1 - q) * L_after - a1 * L_before
    tracer_part = dpsi * _series(f, before)
    u2 = b1**2 + z2
    _, t = gas_transport._series_pair(m.a, m.da, dtype)
    F, _, s_T = gas_transport._shape(g, t, u2)
    gas_scalar = jnp.stack([s_T, F])
    gas_vector = b1 * _laguerre(u2, K - 1, 1.0)[1:]

    def mean(gas_part):
        e = jnp.einsum("jxyz,z,kxyw,w,xy->jk", tracer_part, w1, gas_part, w2, pair.weights)
        return pair.rate(e)

    theta = p.mass_ratio / m.gamma0
    chi0 = tracer.chi0(p.phi, p.size_ratio)
    common = -p.sigma_bar * chi0 * jnp.sqrt(theta)
    transfer = (4.0 / math.pi) * p.phi * p.sigma_bar * common * mean(gas_scalar)
    return transfer, common * mean(gas_vector)


def _coefficients(p: Params, K: int, P: int, P0: int, response: bool, pressure: str):
    """D0*, D_T*, D*, Λ and the Sonine coefficients (x, y, β) at orders (K, P, P0), with the
    largest HSS/manifold residual."""
    m = slow_manifold.manifold(p, P, P0)
    dtype = m.delta_star.dtype
    d0 = p.lam * m.delta_star
    theta = p.mass_ratio / m.gamma0
    dp_dT, xi = gas_transport.pressure_derivatives(p.alpha, p.phi, m, pressure)
    matrix = diffusion_matrix(p, m.gamma0, m.a, K, d0)
    beta = jnp.linalg.solve(matrix, _diffusion_source(m.b, K, dtype))
    S, C = _streaming(m, theta, dp_dT, xi, K, dtype)
    transfer, W = moments(p, m, K)
    c_mu = tracer.dmu0_dphi(p.phi, p.size_ratio) / (
        (1.0 + p.size_ratio) ** 2 * tracer.chi0(p.phi, p.size_ratio)
    )
    S = S + transfer[:, 0]
    C = C + c_mu * transfer[:, 1]
    if response and K > 1:
        coef_T, coef_n, _ = gas_transport._response(p.alpha, p.phi, m, K - 1, pressure)
        S, C = S + W @ coef_T, C + W @ coef_n
    rate = 0.5 * m.delta_dzeta * jnp.arange(1, K + 1, dtype=dtype)
    x = jnp.linalg.solve(matrix + jnp.diag(rate), S)
    y = jnp.linalg.solve(matrix, C)
    D0, DT, D = m.gamma0 * beta[0], m.gamma0 * x[0], m.gamma0 * y[0]
    gstar = jnp.asarray(p.gstar, dtype)
    finite = jnp.isfinite(gstar)
    drive = jnp.where(finite, gstar, 0.0) + dp_dT
    lam = (xi * DT - (D0 + D) * drive) / (xi * D0)
    lam = jnp.where(finite, lam, -jnp.sign(gstar) * (D0 + D) / (xi * D0))
    # the size of Λ's two terms: the scale its change is measured against
    terms = jnp.where(
        finite, jnp.abs(xi * DT) + jnp.abs((D0 + D) * drive), jnp.abs(D0) + jnp.abs(D)
    )
    scale = terms / (xi * D0)
    return (D0, DT, D, lam), (x, y, beta), (m.residual, jnp.maximum(jnp.abs(lam), scale))


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Diffusion(Record):
    """The tracer's diffusion coefficients at Sonine order K (f^(0), f0^(0) at orders P, P0),
    a pytree:"""

    D0: jax.Array = entry("D0*", "γ0 β_0: the tracer diffusion coefficient (as sonine.solve)")
    DT: jax.Array = entry("D_T*", "(ρν/n0T) D_T: the thermal diffusion coefficient (Eq. 3.3)")
    D: jax.Array = entry("D*", "(m0ν/n0T) D: the mutual diffusion coefficient (Eq. 3.5)")
    Lambda: jax.Array = entry("Λ", "the thermal diffusion factor (Eq. 6.3; Λ/|g*| at |g*| = ∞)")
    D0_lower: jax.Array = entry("D0*[−1]", "D0* one order lower in K, P, P0 (none below 1)")
    DT_lower: jax.Array = entry("D_T*[−1]", "D_T* one order lower")
    D_lower: jax.Array = entry("D*[−1]", "D* one order lower")
    Lambda_lower: jax.Array = entry("Λ[−1]", "Λ one order lower")
    coefficients_T: jax.Array = entry("x_k", "Sonine coefficients of 𝓐0 (D_T* = γ0 x_0)")
    coefficients_n: jax.Array = entry("y_k", "Sonine coefficients of 𝓒0 (D* = γ0 y_0)")
    beta: jax.Array = entry("β_k", "Sonine coefficients of 𝓑0 (D0* = γ0 β_0)")
    residual: jax.Array = entry("|r|", "the largest |equation| left in the HSS and manifold")
    moved: jax.Array = entry(
        "δ", "the largest change of D_T*, D*, Λ from one order lower (SETTLED)"
    )
    settled: jax.Array = entry("settled", f"δ < {SETTLED:.0%}")
    K: int = static()
    P: int = static()
    P0: int = static()

    @property
    def flags(self) -> list[str]:
        """Why the result is not to be trusted (empty when settled)."""
        settled = np.asarray(self.settled)
        if settled.all():
            return []
        moved = float(np.nanmax(np.where(settled, 0.0, np.asarray(self.moved))))
        return [
            f"D_T*, D* or Lambda not converged in the order (moved by up to {moved:.1%} of "
            "their scale from one order lower, see SETTLED); raise the order"
        ]


@checked(compiled=True, static_argnames=("K", "P", "P0", "gas_response", "pressure"))
def diffusion(
    p: Params,
    K: int = 4,
    P: int | None = None,
    P0: int | None = None,
    gas_response: bool = True,
    pressure: str = "paper",
) -> Diffusion:
    """D_T*, D*, Λ (and D0*) of the tracer at Sonine order K with the order-P gas and
    order-P0 tracer HSS (P, P0 default to K), the gas's own response at order K − 1 unless
    ``gas_response=False`` (module docstring).

    >>> from jaxgran import transport
    >>> p = Params(alpha=0.8, size_ratio=2.0, mass_ratio=4.0, phi=0.1)
    >>> bool(abs(diffusion(p, K=1).DT - transport.DT(p)) < 1e-12)  # first Sonine: Eq. (4.5)
    True

    K = P = P0 = 1 is the paper's first Sonine (Eqs. 4.5, 4.6, 6.3). Mechanically equivalent
    tracers give D_T* = 0 and D* = −D0* (so Λ = 0, not 0/0: D0* > 0) at every order with
    ``pressure="enskog"`` (p_T, ξ of the order-P f^(0)'s own Enskog pressure,
    :data:`jaxgran.gas_transport.PRESSURES`); with the paper's p* (Eq. 1.13.1b, the default)
    only where f^(0) is Maxwellian (P = 1) or φ = 0: elsewhere the gas's momentum balance
    leaves a residual (|D_T*| ~ 1e-4, |D* + D0*| ~ 0.3% of D0* at φ = 0.25, α = 0.5).
    ``jax.vmap`` maps it over a batched ``Params``; ``jax.grad`` differentiates it.
    """
    K = _order("K", K)
    P = _order("P", K if P is None else P)
    P0 = _order("P0", P if P0 is None else P0)
    if pressure not in gas_transport.PRESSURES:
        raise ValueError(f"pressure must be one of {gas_transport.PRESSURES}, got {pressure!r}")
    orders = (K, P, P0)
    values, (x, y, beta), (residual, scale) = _coefficients(p, *orders, gas_response, pressure)
    lower = (max(K - 1, 1), max(P - 1, 1), max(P0 - 1, 1))
    low = values if lower == orders else _coefficients(p, *lower, gas_response, pressure)[0]
    D0, DT, D, lam = values
    scales = (jnp.maximum(jnp.abs(DT), D0), jnp.maximum(jnp.abs(D), D0), scale)
    moved = [jnp.abs(v - w) / s for v, w, s in zip(values[1:], low[1:], scales)]
    return Diffusion(
        D0=D0,
        DT=DT,
        D=D,
        Lambda=lam,
        D0_lower=low[0],
        DT_lower=low[1],
        D_lower=low[2],
        Lambda_lower=low[3],
        coefficients_T=x,
        coefficients_n=y,
        beta=beta,
        residual=residual,
        moved=jnp.max(jnp.stack(moved), axis=0),
        settled=jnp.max(jnp.stack(moved), axis=0) < SETTLED,
        K=K,
        P=P,
        P0=P0,
    )


Diffusion.__doc__ = (Diffusion.__doc__ or "") + (
    "".join(
        f"\n    {k:<16}{symbol:<10}{doc}" for k, (symbol, doc) in Diffusion.descriptions().items()
    )
    + "\n    K, P, P0        the orders (static)\n"
)
