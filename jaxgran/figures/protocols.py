"""The paper's figures as data: the theory figures' grids and panels, and the run settings
(:data:`PROTOCOLS`) and parameter points of the simulation figures."""

from __future__ import annotations

import math

import numpy as np

from ..params import FIELDS, Params

ALPHAS = np.linspace(0.1, 1.0, 91)  # common alpha = alpha0; the last point is elastic
PANELS = "abc"
PARAM_COLUMNS = list(FIELDS)


MIXTURES_FIG1 = [(2.0, 4.0), (2.0, 2.0), (0.2, 0.8)]
MIXTURES_FIG23 = [(2.0, 4.0), (2.0, 0.4)]


SIZE_RATIOS = np.geomspace(0.1, 10.0, 81)
MASS_RATIOS = np.geomspace(0.01, 100.0, 81)


def _seg1_panels():
    base = Params(alpha=0.9, alpha0=0.9, phi=0.0, lam=0.5, gstar=0.0)
    title = r"$\phi=0$, $\alpha=\alpha_0=0.9$, $g^*=0$, $\lambda=1/2$"
    return [(title, [(r"$\Lambda=0$", base, "-", True)])]


def _seg1b_panels():
    return [
        (
            f"$\\alpha={a:g}$, $\\alpha_0=0.9$, $\\phi=0.1$",
            [(r"$\Lambda=0$", Params(alpha=a, alpha0=0.9, phi=0.1, lam=0.5), "-", True)],
        )
        for a in (0.9, 0.6)
    ]


def _alpha_pair_panels(gstar, gtext):
    return [
        (
            f"$\\phi={phi:g}$, {gtext}",
            [
                (
                    f"$\\alpha=\\alpha_0={a:g}$",
                    Params(alpha=a, alpha0=a, phi=phi, lam=1.0, gstar=gstar),
                    ls,
                    a == 0.8,
                )
                for a, ls in ((0.8, "-"), (1.0, "--"))
            ],
        )
        for phi in (0.0, 0.1, 0.2)
    ]


SEGREGATION_PANELS = {
    "fig_seg1": _seg1_panels,
    "fig_seg1b": _seg1b_panels,
    "fig_seg2": lambda: _alpha_pair_panels(-math.inf, r"$|g^*|\to\infty$"),
    "fig_seg3": lambda: _alpha_pair_panels(-1.0, r"$|g^*|=1$"),
}
"""The panels of each segregation figure: (title, [(series, base, linestyle, shade), ...])."""


def segregation_diagrams():
    """(label, panel, series, base) of every Λ = 0 diagram of the segregation figures."""
    for label, panels in SEGREGATION_PANELS.items():
        for panel, (_, curves) in zip(PANELS, panels()):
            for series, base, _, _ in curves:
                yield label, panel, series, base


# ------------------------------------------------------------------ simulation figures (Sec. 6)
# DSMC: 16 replicas of N = 4000 with 400 tracers, for error bars of ~1-2% on D0*
_DSMC = dict(particles=4000, tracers=400, replicas=16, duration=200.0, equilibration=20.0)
# MD: few tracers, because they kick the gas, and at λ = 4 each of their collisions injects ~λ²
# times the energy of a gas one
_MD = dict(particles=2000, tracers=4, replicas=16, duration=150.0, equilibration=20.0)
# the paper's set-up: N = 4000 with one tracer per system; the D0* fit on 10-50 τ reaches an
# error of ~0.94·√(50 τ/(run × replicas)): 2.4% in 1500 τ × 64 replicas
_PAPER = dict(particles=4000, tracers=1, replicas=64, equilibration=20.0)
_COLUMN = dict(particles=1000, tracers=10, replicas=8, duration=600.0,
               equilibration=50.0, key=1, sonine=4)  # fmt: skip
PROTOCOLS = {
    ("fig.simcaseI", "DSMC"): _DSMC,
    # λ = 0.5 tracers take energy out of the gas rather than in: N/50 of them do not disturb it
    ("fig.simcaseI", "MD", "lam=0.5"): {**_MD, "tracers": 40},
    ("fig.simcaseI", "MD", "lam=4"): _MD,
    ("fig.simcaseII", "DSMC"): _DSMC,
    ("fig.simcaseII", "MD"): {**_MD, "replicas": 64},
    ("fig.simcaseIII", "MD", "inelastic"): {**_PAPER, "duration": 1500.0, "max_lag": 50.0},
    # the elastic reference: Δ = 0, its tracers are mechanically gas particles, which still add
    # to the density (N/10 of them lower D0* by ~8%): N/200 of them, ~1% error
    ("fig.simcaseIII", "MD", "elastic"): {**_PAPER, "tracers": 20, "replicas": 32,
                                          "duration": 800.0, "max_lag": 50.0},
    # lags up to 300 τ; fig.cloud comes from the same runs
    ("fig.MSD", "MD"): {**_PAPER, "duration": 1200.0},
    ("fig.MSD_size", "MD"): {**_PAPER, "duration": 500.0, "max_lag": 50.0},
    ("fig.MSD_dsmc", "DSMC"): _DSMC,
    ("fig.distributions", "DSMC"): {**_DSMC, "replicas": 32},
    # in gravity between walls (segregation.column_for sets G and H): 1% tracers, runs
    # of ~6 relaxation times of the tracers' profile, errors by blocking
    ("fig.segregation", "MD", "elastic"): _COLUMN,
    ("fig.segregation", "MD", "inelastic"): _COLUMN,
}  # fmt: skip
"""The run settings of every simulation figure, by (label, method[, series]): what
:func:`jaxgran.sim.dsmc.run` or :func:`jaxgran.sim.md.run` is called with (keyword arguments
given to a figure function override them)."""


def protocol(label, method, series=None, **override) -> dict:
    """The run settings of :data:`PROTOCOLS` for a figure's series, with ``override``: fields
    of :class:`~jaxgran.sim.settings.RunSettings` and of the simulator's ``Options`` (old
    names with a ``DeprecationWarning``), and for fig.segregation the keyword options of
    :func:`jaxgran.sim.column.run`; ``ValueError`` naming any other."""
    import inspect
    from dataclasses import fields

    from ..sim import column, dsmc, md
    from ..sim.settings import RunSettings, renamed

    classes = (RunSettings, (dsmc if method == "DSMC" else md).Options)
    names = {f.name for c in classes for f in fields(c)}
    if label == "fig.segregation":
        names |= {n for n, q in inspect.signature(column.run).parameters.items()
                  if q.kind is q.KEYWORD_ONLY}  # fmt: skip
    key = (label, method) if series is None else (label, method, series)
    out = {**PROTOCOLS[key], **renamed(override, *classes)}
    unknown = sorted(set(out) - names)
    if unknown:
        raise ValueError(f"{label} {method}: {unknown[0]!r} is not a run setting of the {method}")
    return out


SIMCASE_I_ALPHAS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
SIMCASE_II_OMEGAS = (0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0)
MD_DENSITIES_I = (0.05, 0.1, 0.2, 0.4)
MD_DENSITIES_III = (0.05, 0.1, 0.2, 0.3, 0.4)
CASE_III_ALPHA = 0.4
MD_MARKERS = {0.05: "x", 0.1: "o", 0.2: "^", 0.3: "D", 0.4: "s"}
SONINE_ORDER = 6
"""P = P0 = K of the converged theory drawn beside first Sonine (the highest the quadrature
takes, :data:`jaxgran.sonine.MAX_DEGREE`)."""


MSD_DENSITY, MSD_ALPHAS = 0.4, (0.2, 0.5, 0.8)


def _msd_points():
    """fig.MSD's points (the paper's Fig. MSD: λ = 4, ω = μ = 1, α = α0), shared by fig.cloud."""
    return [dict(alpha=a, alpha0=a, lam=4.0) for a in MSD_ALPHAS]


MSD_SIZES = ((1000, 1), (4000, 1), (16000, 1), (4000, 4))
"""fig.MSD_size's set-ups: (gas particles N, tracers N0 per box)."""
