"""All the reduced quantities of the theory at one parameter point, from one root solve."""

from . import gas, tracer, transport
from .checks import checked
from .params import Params
from .segregation import thermal_diffusion_factor

__all__ = ["KEYS", "coefficients"]

KEYS = (
    "delta_star",
    "delta0_star",
    "gamma0",
    "theta",
    "chi",
    "chi0",
    "pstar",
    "zeta0",
    "nu_D",
    "dgamma0",
    "X0",
    "Y0",
    "D0",
    "DT",
    "D",
    "Dtilde",
    "Dptilde",
    "DTtilde",
    "Lambda",
)


@checked
def coefficients(p: Params) -> dict:
    """Every reduced quantity of the paper at ``p``, as a dict of arrays keyed by ``KEYS``.

    ``zeta0`` is ζ0* at the computed γ0 (≈ 0, a residual), ``dgamma0`` is Δ̃*∂γ0/∂Δ̃*
    (Eq. a16), ``Dtilde, Dptilde, DTtilde`` are the dilute-limit coefficients
    (Eqs. 4.19–4.21, at φ = 0), ``Lambda`` is Eq. (6.3) (Λ/|g*| when |g*| = inf).
    Pure and traceable: ``jax.jit(jax.vmap(coefficients))`` maps it over a batched Params.
    """
    ds = gas.delta_star(p.alpha)
    g = tracer.gamma0(p)
    dg = tracer.dgamma0(p, g)
    dilute = transport.dilute_limit(p, g)  # gamma0 does not depend on phi
    return dict(
        delta_star=ds,
        delta0_star=tracer.delta0_star(p),
        gamma0=g,
        theta=p.mass_ratio / g,
        chi=gas.chi(p.phi),
        chi0=tracer.chi0(p.phi, p.size_ratio),
        pstar=gas.pressure(p.alpha, ds, p.phi),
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
