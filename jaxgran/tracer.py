"""The tracer (impurity) in the HSS: χ0, cooling rate ζ0*, temperature ratio γ0 = T0/T,
the slow-manifold slope Δ̃*∂γ0/∂Δ̃*, and the chemical potential μ0/T (all for d = 2)."""

import math

import jax
import jax.numpy as jnp

from . import gas
from ._autodiff import derivative, log_derivative
from ._roots import bracketed_root
from ._typing import Array, ArrayLike
from .checks import checked
from .params import Params

__all__ = [
    "chi0",
    "delta0_dzeta0",
    "delta0_star",
    "dgamma0",
    "dmu0_dphi",
    "dzeta0_dgamma0",
    "gamma0",
    "mu0_excess",
    "theta",
    "zeta0_star",
]

SQRT_PI = math.sqrt(math.pi)


@checked
def chi0(phi: ArrayLike, size_ratio: ArrayLike) -> ArrayLike:
    """Eq. (4.12): tracer–gas pair correlation at contact (d = 2),
    χ0 = 1/(1 − φ) + (9/8) ω/(1 + ω) φ/(1 − φ)²  (equal to χ of Eq. 4.11 at ω = 1)."""
    return 1.0 / (1.0 - phi) + 9.0 / 8.0 * size_ratio / (1.0 + size_ratio) * phi / (1.0 - phi) ** 2


@checked
def delta0_star(p: Params) -> Array:
    """Δ0* = Δ0/v0 = λ Δ*(α) (Sec. 5)."""
    return jnp.asarray(p.lam * gas.delta_star(p.alpha))


@checked
def zeta0_star(p: Params, gamma0: ArrayLike, delta0_star: ArrayLike | None = None) -> Array:
    """Eq. (2.6.2), reduced tracer cooling rate ζ0* = ζ0/ν (Maxwellian approximation),

        ζ0* = 4π^{(d-1)/2}/(dΓ(d/2)) (σ̄/σ)^{d-1} M χ0 (1+α0) θ^{-1/2}(1+θ)^{1/2}
                  × [1 − ½ M (1+α0)(1+θ)]
            − 4π^{d/2}/(dΓ(d/2)) (σ̄/σ)^{d-1} M χ0 Δ0*
                  × [2MΔ0*/√π θ^{1/2}(1+θ)^{1/2} − 1 + M(1+α0)(1+θ)],

    with θ = μ/γ0 and prefactors 2√π and 2π for d = 2. ``gamma0`` and ``delta0_star``
    are free arguments (the HSS is ζ0* = 0); ``delta0_star=None`` means λΔ*(α).
    """
    d0 = p.lam * gas.delta_star(p.alpha) if delta0_star is None else delta0_star
    th = p.mass_ratio / gamma0
    M, a = p.M, 1.0 + p.alpha0_or_alpha
    pref = p.sigma_bar * M * chi0(p.phi, p.size_ratio)
    cooling = 2.0 * SQRT_PI * a * jnp.sqrt(1.0 + 1.0 / th) * (1.0 - 0.5 * M * a * (1.0 + th))
    heating = (
        2.0
        * math.pi
        * d0
        * (2.0 * M * d0 / SQRT_PI * jnp.sqrt(th * (1.0 + th)) - 1.0 + M * a * (1.0 + th))
    )
    return pref * (cooling - heating)


@checked(compiled=True)
def theta(p: Params) -> Array:
    """θ = m0T/(mT0) = μ/γ0 in the HSS: the unique root of ζ0* = 0 (Eq. 2.6.2).

    Solved for θ on the bracket (0, θ_hi], θ_hi = 2/(M(1+α0)), as the root of
    G(θ) = ζ0*(θ) √(θ/(1+θ)), which has the sign of ζ0* and is nearly linear in θ.
    Uniqueness: with c = M(1+α0)/2 < 1 the first (cooling) part of ζ0*/prefactor is
    (1+α0)[√((1+θ)/θ) − c(1+θ)^{3/2}θ^{-1/2}], whose θ-derivative is
    −(1+α0)/2 θ^{-3/2}(1+θ)^{-1/2}[1 + 2c(1+θ)(θ − ½)] < 0 because
    2c(1+θ)(θ − ½) ≥ −c > −1; the second (heating) part, −√πΔ0*[...], has a bracket
    increasing in θ. So ζ0* strictly decreases in θ, with G(0+) = (1+α0)(1 − c) × prefactor
    > 0 and G(θ_hi) < 0 (both brackets of ζ0* change sign below θ_hi): exactly one root.
    The iteration (bracketed Newton, started at equipartition θ = μ) runs under ``jit``
    and ``vmap``; gradients come from the implicit function theorem
    (:func:`jax.lax.custom_root`), not from unrolling the iterations.
    """
    leaves = jax.tree_util.tree_leaves(p)
    shape = jnp.broadcast_shapes(*map(jnp.shape, leaves))
    mu = jnp.broadcast_to(jnp.asarray(p.mass_ratio, jnp.result_type(*leaves, 1.0)), shape)
    d0 = delta0_star(p)

    def G(th):
        return zeta0_star(p, mu / th, d0) * jnp.sqrt(th / (1.0 + th))

    return bracketed_root(G, mu, 0.0, 2.0 / (p.M * (1.0 + p.alpha0_or_alpha)))


@checked(compiled=True)
def gamma0(p: Params) -> Array:
    """γ0 = T0/T in the HSS, from ζ0* = 0 (Eq. 2.6.2); see :func:`theta` for the root."""
    return jnp.asarray(p.mass_ratio / theta(p))


def given_or_root(p: Params, value: ArrayLike | None = None) -> ArrayLike:
    """``value`` (a precomputed γ0) if given, else the HSS root :func:`gamma0`: the optional
    ``gamma0`` argument that lets one caller solve ζ0* = 0 once for several quantities."""
    return gamma0(p) if value is None else value


@checked(compiled=True)
def delta0_dzeta0(p: Params, gamma0: ArrayLike | None = None) -> Array:
    """Δ0* ∂ζ0*/∂Δ0* at fixed γ0 (= Δ̃*(∂ζ0*/∂Δ̃*)_γ0 of Eq. a17), by autodiff."""
    g = given_or_root(p, gamma0)
    return log_derivative(lambda d0: zeta0_star(p, g, d0), delta0_star(p))


@checked(compiled=True)
def dzeta0_dgamma0(p: Params, gamma0: ArrayLike | None = None) -> Array:
    """(∂ζ0*/∂γ0) at fixed Δ̃* in the HSS, by autodiff of Eq. (2.6.2)."""
    g = given_or_root(p, gamma0)
    return derivative(lambda x: zeta0_star(p, x), g)


@checked(compiled=True)
def dgamma0(p: Params, gamma0: ArrayLike | None = None) -> Array:
    """Δ̃* ∂γ0/∂Δ̃* of Eq. (a16): the slope of the normal-solution (slow) manifold.

    Not the derivative of the steady root γ0(Δ0*). Linearize the homogeneous relaxation

        d ln T/dτ = −ζ*(Δ*),   dγ0/dτ = γ0 [ζ*(Δ*) − ζ0*(γ0, λΔ*)],   Δ* ∝ T^{-1/2},

    about the HSS (its Jacobian J from forward-mode autodiff, one ``jax.jvp`` per column,
    which keeps batched inputs elementwise); along the eigenvector of the temperature mode,
    Δ̃*∂γ0/∂Δ̃* = −2 dγ0/d ln T = −2 J₁₀/(J₀₀ − J₁₁). This equals Eq. (a16),
    γ0 [Δ*∂ζ*/∂Δ* − Δ0*∂ζ0*/∂Δ0*] / [½Δ*∂ζ*/∂Δ* + γ0 ∂ζ0*/∂γ0]; its denominator is the
    gap between the two relaxation rates, so it diverges where they cross (a tracer whose
    temperature relaxes as slowly as the gas's; see :func:`jaxgran.transport.relaxation_gaps`).
    """
    g = given_or_root(p, gamma0)
    ds = gas.delta_star(p.alpha)

    def relaxation(log_t, g0):
        d = ds * jnp.exp(-0.5 * log_t)
        z = gas.zeta_star(p.alpha, d, p.phi)
        return -z, g0 * (z - zeta0_star(p, g0, p.lam * d))

    # the two columns of the Jacobian at the HSS (log T = 0, γ0): one jvp each, elementwise
    zero, one = jnp.zeros_like(g), jnp.ones_like(g)
    (j00, j10) = jax.jvp(relaxation, (zero, g), (one, zero))[1]
    j11 = jax.jvp(relaxation, (zero, g), (zero, one))[1][1]
    return -2.0 * j10 / (j00 - j11)


@checked
def mu0_excess(phi: ArrayLike, size_ratio: ArrayLike) -> Array:
    """Eq. (4.13), the φ-dependent part of the tracer chemical potential (d = 2):

        μ0/T − ln(λ0² n0) = −ln(1−φ) + (ω/4)[9φ/(1−φ) + ln(1−φ)]
                            − (ω²/8)[φ(1−10φ)/(1−φ)² − 8φ/(1−φ) + ln(1−φ)].

    (The paper's extra "+ ln n0" is a typo; only ∂/∂φ at fixed n0 is ever used.)
    """
    w, L = size_ratio, jnp.log1p(-phi)
    return (
        -L
        + 0.25 * w * (9.0 * phi / (1.0 - phi) + L)
        - 0.125 * w**2 * (phi * (1.0 - 10.0 * phi) / (1.0 - phi) ** 2 - 8.0 * phi / (1.0 - phi) + L)
    )


@checked
def dmu0_dphi(phi: ArrayLike, size_ratio: ArrayLike) -> Array:
    """(∂(μ0/T)/∂φ) at fixed T and n0, by autodiff of Eq. (4.13); → (1+ω)² as φ → 0."""
    return derivative(lambda x: mu0_excess(x, size_ratio), phi)
