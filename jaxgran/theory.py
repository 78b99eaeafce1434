"""All the reduced quantities of the theory at one parameter point, from one root solve."""

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from . import gas, tracer, transport
from ._record import Record
from ._record import entry as _entry
from .checks import checked
from .params import Params
from .segregation import thermal_diffusion_factor

__all__ = ["Coefficients", "DESCRIPTIONS", "KEYS", "coefficients"]


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Coefficients(Record):
    """Every reduced quantity of the theory at one parameter point (a pytree: batched under
    ``vmap``); also a read-only mapping, so ``c["D0"]``, ``c.items()`` and ``dict(c)`` work.
    The fields, each with its symbol and meaning in ``dataclasses.fields(Coefficients)``:
    """

    delta_star: jax.Array = _entry("Δ*", "energy injection of gas–gas collisions, Eq. (1.17)")
    delta0_star: jax.Array = _entry("Δ0*", "energy injection of tracer–gas collisions, λΔ*")
    gamma0: jax.Array = _entry("γ0", "temperature ratio T0/T, root of ζ0* = 0 (2.6.2)")
    theta: jax.Array = _entry("θ", "μ/γ0")
    chi: jax.Array = _entry("χ", "gas pair correlation at contact (4.11)")
    chi0: jax.Array = _entry("χ0", "tracer–gas pair correlation at contact (4.12)")
    pstar: jax.Array = _entry("p*", "reduced pressure (1.13.1b)")
    zeta0: jax.Array = _entry("ζ0*", "tracer cooling rate at γ0 (residual, ≈ 0)")
    nu_D: jax.Array = _entry("ν_D*", "momentum relaxation frequency (4.7)")
    dgamma0: jax.Array = _entry("Δ̃*∂γ0/∂Δ̃*", "slow-manifold slope (a16)")
    X0: jax.Array = _entry("X0*", "Eq. (4.8)")
    Y0: jax.Array = _entry("Y0*", "Eq. (4.9)")
    D0: jax.Array = _entry("D0*", "tracer diffusion coefficient (4.4)")
    DT: jax.Array = _entry("D_T*", "thermal diffusion coefficient (4.5)")
    D: jax.Array = _entry("D*", "mutual diffusion coefficient (4.6)")
    Dtilde: jax.Array = _entry("D̃*", "dilute limit (4.19)")
    Dptilde: jax.Array = _entry("D̃p*", "dilute limit (4.20)")
    DTtilde: jax.Array = _entry("D̃T*", "dilute limit (4.21)")
    Lambda: jax.Array = _entry("Λ", "thermal diffusion factor (6.3); Λ/|g*| if |g*| = inf")


KEYS = tuple(f.name for f in dataclasses.fields(Coefficients))
"""The names of the :class:`Coefficients` fields, in order."""

DESCRIPTIONS = Coefficients.descriptions()
"""(symbol, meaning) of every coefficient, for tables and the command line."""
Coefficients.__doc__ = (Coefficients.__doc__ or "") + "".join(
    f"\n    {k:<12}{symbol:<13}{doc}" for k, (symbol, doc) in DESCRIPTIONS.items()
)


@checked(compiled=True)
def coefficients(p: Params) -> Coefficients:
    """Every reduced quantity of the paper at ``p``, as :class:`Coefficients` (keys ``KEYS``).

    ``zeta0`` is ζ0* at the computed γ0 (≈ 0, a residual), ``dgamma0`` is Δ̃*∂γ0/∂Δ̃*
    (Eq. a16), ``Dtilde, Dptilde, DTtilde`` are the dilute-limit coefficients
    (Eqs. 4.19–4.21, at φ = 0), ``Lambda`` is Eq. (6.3) (Λ/|g*| when |g*| = inf).
    Pure and traceable: ``jax.jit(jax.vmap(coefficients))`` maps it over a batched Params.
    """
    ds = gas.delta_star(p.alpha)
    g = tracer.gamma0(p)
    dg = tracer.dgamma0(p, g)
    dilute = transport.dilute_limit(p, g)  # gamma0 does not depend on phi
    return Coefficients(
        delta_star=ds,
        delta0_star=tracer.delta0_star(p),
        gamma0=g,
        theta=jnp.asarray(p.mass_ratio / g),
        chi=jnp.asarray(gas.chi(p.phi)),
        chi0=jnp.asarray(tracer.chi0(p.phi, p.size_ratio)),
        pstar=jnp.asarray(gas.pressure(p.alpha, ds, p.phi)),
        zeta0=tracer.zeta0_star(p, g),
        nu_D=transport.nu_D(p, g),
        dgamma0=dg,
        X0=transport.X0(p, g, dg),
        Y0=transport.Y0(p, g),
        D0=transport.D0(p, g),
        DT=transport.DT(p, g, dg),
        D=transport.D(p, g),
        Dtilde=dilute[0],
        Dptilde=dilute[1],
        DTtilde=dilute[2],
        Lambda=thermal_diffusion_factor(p, g, dg),
    )
