"""Thermal diffusion segregation (Sec. 7): the thermal diffusion factor Λ and the
Brazil-nut (BNE, Λ > 0) / reverse Brazil-nut (RBNE, Λ < 0) criterion."""

import jax.numpy as jnp

from . import gas, tracer, transport
from ._typing import Array, ArrayLike
from .checks import checked
from .params import Params

__all__ = ["segregation_sign", "thermal_diffusion_factor"]


@checked(compiled=True)
def thermal_diffusion_factor(
    p: Params, gamma0: ArrayLike | None = None, dgamma0: ArrayLike | None = None
) -> Array:
    """Eq. (6.3), the thermal diffusion factor for reduced gravity g* = ``p.gstar``:

        Λ = [ξ D_T* − (D0* + D*)(g* + p* − ½Δ*∂p*/∂Δ*)] / (ξ D0*),   ξ = p* + φ∂p*/∂φ,

    with ξ and p* − ½Δ*∂p*/∂Δ* from autodiff (:func:`gas.dp_dn`, :func:`gas.dp_dT`).

    For |g*| = inf (thermalized systems, Eq. 6.5b) Λ itself diverges; there the function
    returns the finite limit Λ/|g*| = −sign(g*)(D0* + D*)/(ξ D0*), which has the sign of Λ
    (so Λ = 0 reduces to D0* + D* = 0). The paper's convention is g* < 0 (Eq. 6.2).
    """
    g = tracer.given_or_root(p, gamma0)
    d0, d, dt = transport.D0(p, g), transport.D(p, g), transport.DT(p, g, dgamma0)
    xi = gas.dp_dn(p.alpha, p.phi)
    gstar = jnp.asarray(p.gstar, jnp.result_type(d0))
    finite = jnp.isfinite(gstar)
    g_safe = jnp.where(finite, gstar, 0.0)
    lam = (xi * dt - (d0 + d) * (g_safe + gas.dp_dT(p.alpha, p.phi))) / (xi * d0)
    return jnp.where(finite, lam, -jnp.sign(gstar) * (d0 + d) / (xi * d0))


@checked(compiled=True)
def segregation_sign(p: Params) -> Array:
    """sign(Λ): +1 Brazil-nut effect (tracers rise to the cold plate), −1 reverse
    Brazil-nut effect (they sink to the hot plate), 0 on the marginal curve."""
    return jnp.sign(thermal_diffusion_factor(p))
