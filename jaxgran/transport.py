"""Diffusion coefficients of the tracer in first Sonine approximation (Secs. 4–5, App. A).

Reduced coefficients (Secs. 5 and 7):  D0* = (m0²ν/ρT) D0,  D_T* = (ρν/n0T) D_T,
D* = (m0ν/n0T) D,  with ν = n σ^{d-1} √(2T/m) and ρ = m n.  Every function takes an
optional precomputed ``gamma0`` (and ``dgamma0``) so that a caller evaluating several
coefficients solves ζ0* = 0 once (see :func:`jaxgran.coefficients`).
"""

import math

import jax.numpy as jnp

from . import gas, tracer
from ._typing import Array, ArrayLike
from .checks import check, checked, require
from .params import Params

__all__ = [
    "D",
    "D0",
    "DT",
    "X0",
    "Y0",
    "dilute_limit",
    "dimensional",
    "nu_D",
    "relaxation_gaps",
    "self_diffusion",
]

SQRT_PI = math.sqrt(math.pi)


@checked(compiled=True)
def nu_D(p: Params, gamma0: ArrayLike | None = None) -> Array:
    """Eq. (4.7): reduced tracer momentum-relaxation frequency (d = 2 prefactor √π),

    ν_D* = 2π^{(d-1)/2}/(dΓ(d/2)) χ0 (σ̄/σ)^{d-1} M [√((1+θ)/θ)(1+α0) + √π Δ0*].
    """
    th = p.mass_ratio / tracer.given_or_root(p, gamma0)
    return (
        SQRT_PI
        * tracer.chi0(p.phi, p.size_ratio)
        * p.sigma_bar
        * p.M
        * (jnp.sqrt(1.0 + 1.0 / th) * (1.0 + p.alpha0_or_alpha) + SQRT_PI * tracer.delta0_star(p))
    )


@checked(compiled=True)
def X0(p: Params, gamma0: ArrayLike | None = None, dgamma0: ArrayLike | None = None) -> Array:
    """Eq. (4.8) (d = 2), with p* − ½Δ*∂p*/∂Δ* = (1/n)∂p/∂T from autodiff (:func:`gas.dp_dT`):

    X0* = γ0 − ½Δ̃*∂γ0/∂Δ̃* − μ (p* − ½Δ*∂p*/∂Δ*)
          + 2^d (σ̄/σ)^d φ χ0 M0 [(1+α0)/2 + Δ0*/√π √(θ/(1+θ))].
    """
    g = tracer.given_or_root(p, gamma0)
    dg = tracer.dgamma0(p, g) if dgamma0 is None else dgamma0
    th = p.mass_ratio / g
    collisional = (
        4.0
        * p.sigma_bar**2
        * p.phi
        * tracer.chi0(p.phi, p.size_ratio)
        * p.M0
        * (
            0.5 * (1.0 + p.alpha0_or_alpha)
            + tracer.delta0_star(p) / SQRT_PI * jnp.sqrt(th / (1.0 + th))
        )
    )
    return g - 0.5 * dg - p.mass_ratio * gas.dp_dT(p.alpha, p.phi) + collisional


@checked(compiled=True)
def Y0(p: Params, gamma0: ArrayLike | None = None) -> Array:
    """Eq. (4.9) (d = 2), with p* + φ∂p*/∂φ (:func:`gas.dp_dn`) and ∂(μ0/T)/∂φ from autodiff:

    Y0* = −μ (p* + φ ∂p*/∂φ) + φ M0 (∂(μ0/T)/∂φ)_T (1+θ)/θ
          × [(1+α0)/2 + 2Δ0*/√π √(θ/(1+θ))].
    """
    th = p.mass_ratio / tracer.given_or_root(p, gamma0)
    chem = (
        p.phi
        * p.M0
        * tracer.dmu0_dphi(p.phi, p.size_ratio)
        * (1.0 + 1.0 / th)
        * (
            0.5 * (1.0 + p.alpha0_or_alpha)
            + 2.0 * tracer.delta0_star(p) / SQRT_PI * jnp.sqrt(th / (1.0 + th))
        )
    )
    return -p.mass_ratio * gas.dp_dn(p.alpha, p.phi) + chem


@checked(compiled=True)
def D0(p: Params, gamma0: ArrayLike | None = None) -> Array:
    """Eq. (4.4), reduced tracer diffusion coefficient D0* = γ0/ν_D*.

    (ν_D* of Eq. 4.7 already holds χ0: the "γ0/(χ0 ν_D*)" of Eq. 4.22 is a misprint.)
    """
    g = tracer.given_or_root(p, gamma0)
    return jnp.asarray(g / nu_D(p, g))


@checked(compiled=True)
def DT(p: Params, gamma0: ArrayLike | None = None, dgamma0: ArrayLike | None = None) -> Array:
    """Eq. (4.5), reduced thermal diffusion coefficient D_T* = X0*/(ν_D* + ½Δ*∂ζ*/∂Δ*)."""
    g = tracer.given_or_root(p, gamma0)
    return X0(p, g, dgamma0) / (nu_D(p, g) + 0.5 * gas.delta_dzeta(p.alpha, p.phi))


@checked(compiled=True)
def D(p: Params, gamma0: ArrayLike | None = None) -> Array:
    """Eq. (4.6), reduced mutual diffusion coefficient D* = Y0*/ν_D*."""
    g = tracer.given_or_root(p, gamma0)
    return Y0(p, g) / nu_D(p, g)


@checked(compiled=True)
def relaxation_gaps(p: Params, gamma0: ArrayLike | None = None) -> tuple[Array, Array]:
    """The two denominators of the first-order theory, as rate gaps (positive when the
    tracer relaxes faster than the gas temperature, as the normal solution assumes):

    - ``nu_D* + ½Δ*∂ζ*/∂Δ*`` (Eq. 4.5): tracer momentum vs gas temperature relaxation;
    - ``½Δ*∂ζ*/∂Δ* + γ0 ∂ζ0*/∂γ0`` (Eq. a16): tracer vs gas temperature relaxation.

    D_T*, Δ̃*∂γ0/∂Δ̃* and Λ have poles where one of them vanishes (heavy tracers at strong
    inelasticity). Returns the pair as a tuple.
    """
    g = tracer.given_or_root(p, gamma0)
    half_dz = 0.5 * gas.delta_dzeta(p.alpha, p.phi)
    return nu_D(p, g) + half_dz, half_dz + g * tracer.dzeta0_dgamma0(p, g)


@checked
def self_diffusion(alpha: ArrayLike, phi: ArrayLike) -> Array:
    """Eq. (4.14.1) in reduced form: the self-diffusion coefficient of mechanically
    equivalent particles, D0* = (m²ν/ρT) D0 = √2 dΓ(d/2)/(2π^{(d-1)/2}) / (χ (1+α+√(π/2)Δ*)),
    i.e. √2/(√π χ (1 + α + √(π/2) Δ*)) for d = 2."""
    ds = gas.delta_star(alpha)
    return jnp.asarray(
        math.sqrt(2.0) / (SQRT_PI * gas.chi(phi) * (1.0 + alpha + math.sqrt(math.pi / 2) * ds))
    )


@checked(compiled=True)
def dilute_limit(
    p: Params, gamma0: ArrayLike | None = None, dgamma0: ArrayLike | None = None
) -> tuple[Array, Array, Array]:
    """Eqs. (4.19)–(4.21): the dilute (φ → 0) coefficients of the (x0, p, T) representation
    (Eq. 4.15), reduced as D̃* = (m m0 ν/ρT) D̃, D̃p* = (ρν/x0 nT) D̃p, D̃T* = (ρν/x0 nT) D̃T:

        D̃* = γ0/ν_D*,   D̃p* = (γ0 − μ)/ν_D*,
        D̃T* = −(Δ̃*∂γ0/∂Δ̃* + Δ*∂ζ*/∂Δ* D̃p*)/(2ν_D* + Δ*∂ζ*/∂Δ*),

    all at φ = 0 whatever ``p.phi`` (γ0 does not depend on φ). Returns (D̃*, D̃p*, D̃T*).
    """
    p0 = p.replace(phi=0.0 * jnp.asarray(p.phi))
    g = tracer.given_or_root(p0, gamma0)
    dg = tracer.dgamma0(p0, g) if dgamma0 is None else dgamma0
    nu = nu_D(p0, g)
    dz = gas.delta_dzeta(p.alpha, p0.phi)
    dp = (g - p.mass_ratio) / nu
    return jnp.asarray(g / nu), jnp.asarray(dp), jnp.asarray(-(dg + dz * dp) / (2.0 * nu + dz))


@checked
def dimensional(
    p: Params,
    *,
    mass: ArrayLike,
    sigma: ArrayLike,
    x0: ArrayLike,
    temperature: ArrayLike | None = None,
    delta: ArrayLike | None = None,
) -> dict[str, ArrayLike]:
    """D0, D and D_T of Eqs. (4.4)–(4.6) in physical units (d = 2).

    The gas number density is n = 4φ/(πσ²) (Eq. 1.14, so φ > 0 is required: D_T ∝ 1/n);
    the tracer density is n0 = x0 n, m0 = μ m. Give either the temperature T or the
    energy injection Δ, in which case T = mΔ²/(2Δ*²) is the stationary temperature
    (α < 1). Returns a dict with ``n, n0, T, nu, D0, D, DT``, in the units of the inputs
    (e.g. SI: kg, m, J for T in energy units with k_B = 1).
    """
    if (temperature is None) == (delta is None):
        raise ValueError("give exactly one of temperature= or delta=")
    phi = require(p.phi, lambda x, xp: x > 0, "phi must be > 0 for dimensional coefficients")
    T = temperature if delta is None else gas.stationary_temperature(p.alpha, delta, mass)
    T = check("temperature", T)
    n = 4.0 * phi / (math.pi * sigma**2)
    nu = n * sigma * jnp.sqrt(2.0 * T / mass)
    rho, m0, n0 = mass * n, p.mass_ratio * mass, x0 * n
    g = tracer.gamma0(p)
    return dict(
        n=n,
        n0=n0,
        T=T,
        nu=nu,
        D0=rho * T / (m0**2 * nu) * D0(p, g),
        D=n0 * T / (m0 * nu) * D(p, g),
        DT=n0 * T / (rho * nu) * DT(p, g),
    )
