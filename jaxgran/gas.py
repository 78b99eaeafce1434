"""The excess gas: homogeneous steady state (HSS) of the Δ-model in the Enskog approximation.

Reduced quantities follow the paper: Δ* = Δ/v0 with v0 = √(2T/m), ν = n σ^{d-1} v0,
ζ* = ζ/ν, p* = p/(nT). Formulas are written for d = 2 (the only dimension the pair
correlation χ of Eq. 4.11 exists for); the general-d prefactors are quoted.
"""

import math

import jax.numpy as jnp

from ._autodiff import derivative, log_derivative
from ._typing import Array, ArrayLike
from .checks import checked, require

__all__ = [
    "chi",
    "delta_dpressure",
    "delta_dzeta",
    "delta_star",
    "dp_dT",
    "dp_dn",
    "dpressure_dphi",
    "pressure",
    "reduced_density",
    "solid_fraction",
    "stationary_temperature",
    "zeta_star",
]

SQRT_PI = math.sqrt(math.pi)
SQRT_2PI = math.sqrt(2.0 * math.pi)


@checked
def solid_fraction(n_sigma2: ArrayLike) -> ArrayLike:
    """Eq. (1.14): φ = π^{d/2}/(2^{d-1} d Γ(d/2)) n σ^d, i.e. φ = (π/4) n σ² for d = 2."""
    return 0.25 * math.pi * n_sigma2


@checked
def reduced_density(phi: ArrayLike) -> ArrayLike:
    """Inverse of Eq. (1.14): n σ² = 4 φ/π (d = 2)."""
    return 4.0 * phi / math.pi


@checked
def delta_star(alpha: ArrayLike) -> Array:
    """Eq. (1.17): the HSS value of Δ* = Δ/√(2T/m), the root of ζ* = 0 (Eq. 1.16),

        Δ* = ½ √(π/2) α [√(1 + 4(1 − α²)/(π α²)) − 1]
           = 2(1 − α²) / (√(2π) α + √(2π α² + 8(1 − α²))),

    evaluated in the second (rationalized) form, which is exact, smooth at α = 1 (Δ* = 0)
    and free of cancellation at small α (Δ* → 1/√2 as α → 0).
    """
    one_minus = 1.0 - alpha**2
    root = jnp.sqrt(2.0 * math.pi * alpha**2 + 8.0 * one_minus)
    return jnp.asarray(2.0 * one_minus / (SQRT_2PI * alpha + root))


@checked
def chi(phi: ArrayLike) -> ArrayLike:
    """Eq. (4.11): pair correlation at contact of the gas (d = 2),
    χ = (1 − 7φ/16)/(1 − φ)²."""
    return (1.0 - 7.0 * phi / 16.0) / (1.0 - phi) ** 2


@checked
def zeta_star(alpha: ArrayLike, delta_star: ArrayLike, phi: ArrayLike) -> ArrayLike:
    """Eq. (1.16), reduced cooling rate ζ* = ζ/ν of the gas (Maxwellian approximation),

        ζ* = √2 π^{(d-1)/2}/(d Γ(d/2)) χ (1 − α² − 2Δ*² − √(2π) α Δ*),

    with prefactor √(π/2) for d = 2. ``delta_star`` is free here (the HSS is ζ* = 0).
    """
    return (
        math.sqrt(math.pi / 2.0)
        * chi(phi)
        * (1.0 - alpha**2 - 2.0 * delta_star**2 - SQRT_2PI * alpha * delta_star)
    )


@checked
def pressure(alpha: ArrayLike, delta_star: ArrayLike, phi: ArrayLike) -> ArrayLike:
    """Eq. (1.13.1b), reduced hydrostatic pressure p* = p/(nT),

        p* = 1 + 2^{d-2} χ φ (1 + α) + 2^d/√(2π) χ φ Δ*,

    i.e. p* = 1 + χ φ (1 + α) + 4/√(2π) χ φ Δ* for d = 2.
    """
    return 1.0 + chi(phi) * phi * ((1.0 + alpha) + 4.0 / SQRT_2PI * delta_star)


@checked
def delta_dzeta(alpha: ArrayLike, phi: ArrayLike) -> Array:
    """Δ* ∂ζ*/∂Δ* at the HSS value Δ*(α), by autodiff of Eq. (1.16) (paper: Eq. a17)."""
    return log_derivative(lambda x: zeta_star(alpha, x, phi), delta_star(alpha))


@checked
def delta_dpressure(alpha: ArrayLike, phi: ArrayLike) -> Array:
    """Δ* ∂p*/∂Δ* at the HSS value Δ*(α), by autodiff of Eq. (1.13.1b) (paper: Eq. a9)."""
    return log_derivative(lambda x: pressure(alpha, x, phi), delta_star(alpha))


@checked
def dpressure_dphi(alpha: ArrayLike, phi: ArrayLike) -> Array:
    """∂p*/∂φ at fixed α and Δ*, by autodiff of Eq. (1.13.1b)."""
    return derivative(lambda x: pressure(alpha, delta_star(alpha), x), phi)


def _hss(alpha, ds):
    """Δ*: the given value, or Eq. (1.17)'s at α when None."""
    return delta_star(alpha) if ds is None else jnp.asarray(ds)


@checked
def dp_dn(alpha: ArrayLike, phi: ArrayLike, delta_star: ArrayLike | None = None) -> Array:
    """ξ = (1/T)(∂p/∂n) at fixed T and Δ = p* + φ ∂p*/∂φ (Sec. 7), by autodiff of
    p = nT p* along n → s n; at the HSS Δ* of Eq. (1.17) unless ``delta_star`` is given."""
    ds = _hss(alpha, delta_star)
    return derivative(lambda s: s * pressure(alpha, ds, s * phi), jnp.ones_like(ds))


@checked
def dp_dT(alpha: ArrayLike, phi: ArrayLike, delta_star: ArrayLike | None = None) -> Array:
    """(1/n)(∂p/∂T) at fixed n and Δ = p* − ½Δ*∂p*/∂Δ* (the combination in Eqs. 4.8 and
    6.3), by autodiff of p = nT p* along T → sT, under which Δ* → Δ*/√s; at the HSS Δ* of
    Eq. (1.17) unless ``delta_star`` is given."""
    ds = _hss(alpha, delta_star)
    return derivative(lambda s: s * pressure(alpha, ds / jnp.sqrt(s), phi), jnp.ones_like(ds))


@checked
def stationary_temperature(alpha: ArrayLike, delta: ArrayLike, mass: ArrayLike = 1.0) -> Array:
    """HSS temperature T = m Δ²/(2 Δ*²) from Δ* = Δ/√(2T/m) and Eq. (1.17).

    Defined for α < 1 only: an elastic gas (Δ* = 0) has no steady state at finite Δ.
    """
    alpha = require(
        alpha,
        lambda a, xp: a < 1.0,
        "alpha must be < 1 for a stationary temperature (at alpha = 1 Delta* = 0 and T diverges)",
    )
    return jnp.asarray(mass * delta**2 / (2.0 * delta_star(alpha) ** 2))
