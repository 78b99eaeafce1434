"""jaxgran: kinetic theory of granular gases in JAX.

Tracer diffusion in a moderately dense Δ-model granular gas (Gómez González, Garzó,
Brito, Soto, "Diffusion of impurities in a moderately dense confined granular gas"):
every expression of the paper as a pure, differentiable ``jax.numpy`` function of a
:class:`Params` pytree. Enable float64 for the theory:
``jax.config.update("jax_enable_x64", True)``.
"""

import importlib

from . import (
    checks,
    collisions,
    diffusion_regimes,
    gas,
    gas_transport,
    segregation,
    sim,
    sonine,
    statistics,
    tracer,
    tracer_transport,
    transport,
)
from ._cache import enable_compilation_cache
from ._roots import bracketed_root
from .checks import PHI_MAX, RATIO_MAX
from .gas import (
    chi,
    delta_dpressure,
    delta_dzeta,
    delta_star,
    dp_dn,
    dp_dT,
    dpressure_dphi,
    pressure,
    reduced_density,
    solid_fraction,
    stationary_temperature,
    zeta_star,
)
from .params import FIELDS, Params
from .segregation import segregation_sign, thermal_diffusion_factor
from .sim import RunSettings, column, dsmc, md
from .theory import DESCRIPTIONS, KEYS, Coefficients, coefficients
from .tracer import (
    chi0,
    delta0_dzeta0,
    delta0_star,
    dgamma0,
    dmu0_dphi,
    dzeta0_dgamma0,
    gamma0,
    mu0_excess,
    theta,
    zeta0_star,
)
from .transport import (
    D0,
    DT,
    X0,
    Y0,
    D,
    dilute_limit,
    dimensional,
    nu_D,
    relaxation_gaps,
    self_diffusion,
)

__version__ = "0.1.0"


# Loaded on first use, so that ``import jaxgran`` stays light: these pull in xarray, pandas,
# contourpy, optax, matplotlib or Dask (name -> module that defines it).
_LAZY = {
    "explore": "explore",
    "sweep": "explore",
    "phase": "phase",
    "PhaseDiagram": "phase",
    "phase_diagram": "phase",
    "plot_phase_diagram": "phase",
    "inverse": "inverse",
    "fit": "inverse",
    "FitResult": "inverse",
    "sonine_model": "inverse",
    "figures": "figures",
    "report": "report",
    "campaign": "campaign",
}


def __getattr__(name):
    if name == "msd":  # the old name of diffusion_regimes (jaxgran/msd.py warns)
        return importlib.import_module(".msd", __name__)
    if name not in _LAZY:
        raise AttributeError(f"module 'jaxgran' has no attribute {name!r}")
    module = importlib.import_module(f".{_LAZY[name]}", __name__)
    return module if name == _LAZY[name] else getattr(module, name)


def __dir__():
    return sorted([*globals(), *_LAZY])


__all__ = [
    "bracketed_root",
    "campaign",
    "checks",
    "chi",
    "chi0",
    "coefficients",
    "Coefficients",
    "DESCRIPTIONS",
    "D",
    "D0",
    "delta0_dzeta0",
    "delta0_star",
    "delta_dpressure",
    "delta_dzeta",
    "delta_star",
    "dgamma0",
    "dilute_limit",
    "diffusion_regimes",
    "dimensional",
    "dmu0_dphi",
    "dp_dn",
    "collisions",
    "column",
    "dsmc",
    "RunSettings",
    "dp_dT",
    "dpressure_dphi",
    "DT",
    "dzeta0_dgamma0",
    "enable_compilation_cache",
    "explore",
    "FIELDS",
    "fit",
    "FitResult",
    "sonine_model",
    "gamma0",
    "gas",
    "gas_transport",
    "inverse",
    "KEYS",
    "md",
    "sim",
    "mu0_excess",
    "nu_D",
    "Params",
    "phase",
    "phase_diagram",
    "PhaseDiagram",
    "PHI_MAX",
    "RATIO_MAX",
    "plot_phase_diagram",
    "pressure",
    "reduced_density",
    "relaxation_gaps",
    "segregation",
    "segregation_sign",
    "self_diffusion",
    "solid_fraction",
    "sonine",
    "stationary_temperature",
    "statistics",
    "sweep",
    "thermal_diffusion_factor",
    "theta",
    "tracer",
    "tracer_transport",
    "transport",
    "X0",
    "Y0",
    "zeta0_star",
    "zeta_star",
]
