"""The paper's theory figures, each a function that returns a matplotlib Figure and writes
``<out>/<label>.png`` and the plotted numbers as ``<out>/<label>.csv``."""

from __future__ import annotations

import csv
import functools
import math
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib.figure import Figure

from ._io import atomic, check_writable
from .checks import check_params, unchecked
from .params import FIELDS, Params
from .phase import phase_diagram, plot_phase_diagram
from .report import csv_rows, read_row
from .statistics import window_mean
from .theory import coefficients

__all__ = ["DSMC_FIGURES", "FIGURES", "MD_FIGURES", "MD_LONG_FIGURES", "make_figures"]

ALPHAS = np.linspace(0.1, 1.0, 91)  # common alpha = alpha0; the last point is elastic
PANELS = "abc"
_coefficients = jax.jit(jax.vmap(coefficients))
PARAM_COLUMNS = list(FIELDS)


def _save(fig, rows, label, out):
    if out is None:
        return fig
    os.makedirs(out, exist_ok=True)
    save_png(fig, os.path.join(out, f"{label}.png"))
    with atomic(os.path.join(out, f"{label}.csv"), newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return fig


def save_png(fig, path, dpi=120):
    """``fig`` as a PNG at ``path``, written atomically."""
    with atomic(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=dpi)


def _panels(n, width=4.2, height=3.4):
    fig = Figure(figsize=(width * n, height), layout="constrained")
    return fig, [fig.add_subplot(1, n, k + 1) for k in range(n)]


def _alpha_curves(base: Params):
    """All coefficients along alpha = alpha0 = ALPHAS at the other parameters of ``base``."""
    a = jnp.asarray(ALPHAS)
    full = lambda v: jnp.full_like(a, v)
    p = Params(
        alpha=a,
        alpha0=a,
        size_ratio=full(base.size_ratio),
        mass_ratio=full(base.mass_ratio),
        phi=full(base.phi),
        lam=full(base.lam),
        gstar=full(base.gstar),
    )
    with unchecked():  # checked here: a program the disk cache keeps
        return p, {k: np.asarray(v) for k, v in _coefficients(check_params(p)).items()}


def _curve_rows(label, panel, series, p, quantity, raw, value, method="first_sonine"):
    return [
        dict(
            label=label,
            panel=panel,
            series=series,
            method=method,
            **{f: float(np.asarray(getattr(p, f))[i]) for f in PARAM_COLUMNS},
            quantity=quantity,
            raw=raw[i],
            value=value[i],
        )
        for i in range(raw.size)
    ]


MIXTURES_FIG1 = [(2.0, 4.0), (2.0, 2.0), (0.2, 0.8)]
MIXTURES_FIG23 = [(2.0, 4.0), (2.0, 0.4)]


def fig1(out="figures"):
    """Fig. 1: D̃*(α)/D̃*(1), D̃p*(α)/D̃p*(1) and D̃T*(α) at φ = 0, Δ* = Δ0*, for
    (ω, μ) = (2, 4) (a), (2, 2) (b), (0.2, 0.8) (c)."""
    fig, axes = _panels(3)
    rows = []
    styles = [
        ("Dtilde", True, r"$\widetilde D^*(\alpha)/\widetilde D^*(1)$", "-"),
        ("Dptilde", True, r"$\widetilde D_p^*(\alpha)/\widetilde D_p^*(1)$", "--"),
        ("DTtilde", False, r"$\widetilde D_T^*(\alpha)$", ":"),
    ]
    for ax, panel, (w, m) in zip(axes, PANELS, MIXTURES_FIG1):
        p, c = _alpha_curves(Params(size_ratio=w, mass_ratio=m, phi=0.0))
        for key, normalize, text, ls in styles:
            value = c[key] / c[key][-1] if normalize else c[key]
            ax.plot(ALPHAS, value, ls, color="k", label=text)
            rows += _curve_rows("fig1", panel, f"omega={w:g},mu={m:g}", p, key, c[key], value)
        ax.set_title(f"({panel}) $\\omega={w:g}$, $\\mu={m:g}$")
        ax.set_xlabel(r"$\alpha=\alpha_0$")
    axes[0].legend()
    return _save(fig, rows, "fig1", out)


def _density_figure(label, key, text):
    """D_T* or D* (``key``) over its elastic value along α, first Sonine (black) and at Sonine
    order :data:`jaxgran.boundaries.ORDER` from the cache (red; open circles: not settled)."""
    from . import boundaries

    cached = boundaries.load(boundaries.CURVES)
    fig, axes = _panels(3)
    rows = []
    for ax, panel, phi in zip(axes, PANELS, [0.0, 0.1, 0.2]):
        for (w, m), ls in zip(MIXTURES_FIG23, ["-", "--"]):
            p, c = _alpha_curves(Params(size_ratio=w, mass_ratio=m, phi=phi))
            value = c[key] / c[key][-1]
            series = f"omega={w:g},mu={m:g}"
            ax.plot(ALPHAS, value, ls, color="k", label=f"$\\omega={w:g}$, $\\mu={m:g}$")
            rows += _curve_rows(label, panel, series, p, key, c[key], value)
            mine = cached[(cached.size_ratio == w) & (cached.mass_ratio == m) & (cached.phi == phi)]
            mine = mine.sort_values("alpha")
            raw = mine[key].to_numpy()
            K = boundaries.ORDER
            ax.plot(mine.alpha, raw / raw[-1], ls, color=CONVERGED_COLOR, lw=1.2,
                    label=f"Sonine {K}" if ls == "-" else None)  # fmt: skip
            loose = mine[~mine.settled]
            ax.plot(loose.alpha, loose[key] / raw[-1], "o", mfc="none", ms=3, mew=0.6,
                    color=CONVERGED_COLOR)  # fmt: skip
            q = Params(alpha=mine.alpha.to_numpy(), alpha0=mine.alpha.to_numpy(),
                       size_ratio=np.full(len(mine), w), mass_ratio=np.full(len(mine), m),
                       phi=np.full(len(mine), phi), lam=np.ones(len(mine)),
                       gstar=np.zeros(len(mine)))  # fmt: skip
            rows += _curve_rows(label, panel, series, q, key, raw, raw / raw[-1], f"sonine{K}")
        ax.set_title(f"({panel}) $\\phi={phi:g}$")
        ax.set_xlabel(r"$\alpha=\alpha_0$")
        ax.set_ylabel(text)
    axes[0].legend()
    return fig, rows


def fig2(out="figures"):
    """Fig. 2: D_T*(α)/D_T*(1) for (ω, μ) = (2, 4), (2, 0.4) at φ = 0 (a), 0.1 (b), 0.2 (c)."""
    fig, rows = _density_figure("fig2", "DT", r"$D_T^*(\alpha)/D_T^*(1)$")
    return _save(fig, rows, "fig2", out)


def fig3(out="figures"):
    """Fig. 3: D*(α)/D*(1) for (ω, μ) = (2, 4), (2, 0.4) at φ = 0 (a), 0.1 (b), 0.2 (c)."""
    fig, rows = _density_figure("fig3", "D", r"$D^*(\alpha)/D^*(1)$")
    return _save(fig, rows, "fig3", out)


SIZE_RATIOS = np.geomspace(0.1, 10.0, 81)
MASS_RATIOS = np.geomspace(0.01, 100.0, 81)


def _marginal_rows(label, panel, series, base, marginal, method):
    fixed = {
        f: float(getattr(base, f)) for f in PARAM_COLUMNS if f not in ("size_ratio", "mass_ratio")
    }
    return [
        dict(
            label=label,
            panel=panel,
            series=series,
            method=method,
            branch=int(r.branch),
            **fixed,
            size_ratio=r.size_ratio,
            mass_ratio=r.mass_ratio,
            Lambda=r.Lambda,
            converged=bool(r.converged),
            breakdown=bool(r.breakdown),
            artefact=bool(r.artefact),
            settled=bool(getattr(r, "settled", True)),
        )
        for r in marginal.itertuples()
    ]


CONVERGED_COLOR = "tab:red"


def _segregation_figure(label, panels):
    """``panels``: list of (title, [(series, base Params, linestyle, shade), ...]); each
    curve drawn in first Sonine and, from :mod:`jaxgran.boundaries`' cache, at Sonine order
    :data:`jaxgran.boundaries.ORDER` (red; open circles where it has not settled)."""
    from . import boundaries

    cached = boundaries.load()
    fig, axes = _panels(len(panels), width=4.4, height=3.9)
    rows = []
    for ax, panel, (title, curves) in zip(axes, PANELS, panels):
        for series, base, ls, shade in curves:
            d = phase_diagram(base, SIZE_RATIOS, MASS_RATIOS)
            plot_phase_diagram(d, ax, linestyle=ls, label=series, shade=shade, poles=shade)
            rows += _marginal_rows(
                label, panel, series, check_params(base), d.marginal, "first_sonine"
            )
            mine = (cached.label == label) & (cached.panel == panel) & (cached.series == series)
            mg = cached[mine]
            K = boundaries.ORDER
            for k, (_, branch) in enumerate(mg[mg.converged & ~mg.artefact].groupby("branch")):
                ax.plot(branch.size_ratio, branch.mass_ratio, color=CONVERGED_COLOR, linestyle=ls,
                        lw=1.2, label=f"{series}, Sonine {K}" if k == 0 else None)  # fmt: skip
            loose = mg[mg.converged & ~mg.artefact & ~mg.settled]
            if len(loose):
                ax.plot(loose.size_ratio, loose.mass_ratio, "o", mfc="none", ms=3, mew=0.6,
                        color=CONVERGED_COLOR, label=f"not settled at K = {K}")  # fmt: skip
            rows += _marginal_rows(label, panel, series, check_params(base), mg, f"sonine{K}")
        ax.set_title(f"({panel}) {title}" if len(panels) > 1 else title)
        ax.legend(loc="best", fontsize=6)
    return fig, rows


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


def _segregation(label, out):
    fig, rows = _segregation_figure(label, SEGREGATION_PANELS[label]())
    return _save(fig, rows, label, out)


def fig_seg1(out="figures"):
    """Fig. seg1: marginal curve Λ = 0, dilute (φ = 0), α = α0 = 0.9, g* = 0, Δ0 = Δ/2."""
    return _segregation("fig_seg1", out)


def fig_seg1b(out="figures"):
    """Fig. seg1b: Λ = 0 at φ = 0.1, α0 = 0.9, g* = 0, Δ0 = Δ/2, α = 0.9 (a), 0.6 (b)."""
    return _segregation("fig_seg1b", out)


def fig_seg2(out="figures"):
    """Fig. seg2: Λ = 0 for |g*| → ∞, α = α0 = 0.8 (solid) and 1 (dashed),
    φ = 0 (a), 0.1 (b), 0.2 (c), Δ = Δ0 (shading: α = 0.8)."""
    return _segregation("fig_seg2", out)


def fig_seg3(out="figures"):
    """Fig. seg3: as Fig. seg2 with |g*| = 1 (g* = −1, the paper's sign convention)."""
    return _segregation("fig_seg3", out)


def fig_sonine_convergence(out="figures", orders=None):
    """fig.sonine_convergence: the converged theory against the Sonine order P = P0 = K at the
    case II points (μ = ω², α = α0 = 0.8, λ = 2, nσ² = 0.1): D0*, γ0 relative to first
    Sonine (order 1, the paper), and the gas and tracer kurtosis a2, b2."""
    from .gas import solid_fraction

    points = [
        dict(alpha=0.8, lam=2.0, size_ratio=w, mass_ratio=w**2, phi=solid_fraction(0.1))
        for w in SIMCASE_II_OMEGAS
    ]
    orders = list(orders or range(1, SONINE_ORDER + 1))
    every = _converged(points * len(orders), [k for k in orders for _ in points])  # one batch
    solved = {
        k: jax.tree_util.tree_map(lambda x, j=j: x[j * len(points) : (j + 1) * len(points)], every)
        for j, k in enumerate(orders)
    }
    rows = [
        dict(label="fig.sonine_convergence", order=k, **q, D0=s.D0[i], gamma0=s.gamma0[i],
             D0_ratio=s.D0[i] / s.D0_1[i], gamma0_ratio=s.gamma0[i] / s.gamma0_1[i],
             a2=s.a[i, 0] if k > 1 else 0.0, b2=s.b[i, 0] if k > 1 else 0.0,
             settled=bool(s.settled[i]))
        for k, s in solved.items() for i, q in enumerate(points)
    ]  # fmt: skip
    fig, axes = _panels(3)
    colors = jnp.linspace(0.0, 1.0, len(points))
    for i, q in enumerate(points):
        mine = [r for r in rows if r["size_ratio"] == q["size_ratio"]]
        color = plt_color(float(colors[i]))
        kw = dict(color=color, marker="o", ms=3, label=f"$\\omega={q['size_ratio']:g}$")
        axes[0].plot([r["order"] for r in mine], [r["D0_ratio"] for r in mine], **kw)
        axes[1].plot([r["order"] for r in mine], [r["gamma0_ratio"] for r in mine], **kw)
        axes[2].plot([r["order"] for r in mine], [r["b2"] for r in mine], **kw)
    gas = [r for r in rows if r["size_ratio"] == points[0]["size_ratio"]]
    axes[2].plot([r["order"] for r in gas], [r["a2"] for r in gas], "k--", label="gas $a_2$")
    for ax, text in zip(axes, (r"$D_0^*/D_0^*[1]$", r"$\gamma_0/\gamma_0[1]$", r"$b_2$ (tracer)")):
        ax.set_xlabel(r"Sonine order $P=P_0=K$")
        ax.set_ylabel(text)
    axes[0].legend(fontsize=6)
    axes[2].legend(fontsize=6)
    fig.suptitle(r"case II: $\mu=\omega^2$, $\alpha=\alpha_0=0.8$, $\lambda=2$, $n\sigma^2=0.1$")
    return _save(fig, rows, "fig.sonine_convergence", out)


def plt_color(x):
    """A colour of the viridis map at x ∈ [0, 1]."""
    from matplotlib import colormaps

    return colormaps["viridis"](0.9 * x)


FIGURES = {
    "fig1": fig1,
    "fig2": fig2,
    "fig3": fig3,
    "fig_seg1": fig_seg1,
    "fig_seg1b": fig_seg1b,
    "fig_seg2": fig_seg2,
    "fig_seg3": fig_seg3,
    "fig.sonine_convergence": fig_sonine_convergence,
}


def make_figures(
    labels=None,
    out="figures",
    progress=True,
    dsmc=False,
    md=False,
    md_long=False,
    segregation=False,
):
    """Regenerate the figures ``labels`` into ``out`` and return the labels. Default: every
    theory figure, plus the simulation figures of :data:`DSMC_FIGURES` if ``dsmc``, of
    :data:`MD_FIGURES` if ``md``, of :data:`MD_LONG_FIGURES` if ``md_long`` and
    fig.segregation (:mod:`jaxgran.fig_segregation`) if ``segregation``.
    fig.simcaseI/II hold the points of every method asked for, and keep those of the other
    method from an earlier run (read back from their CSV), so ``--md`` adds MD points to the
    DSMC figure; a label named alone runs DSMC unless ``md``."""
    methods = tuple(m for m, on in (("DSMC", dsmc), ("MD", md)) if on) or ("DSMC",)
    from .fig_segregation import fig_segregation

    segregation_figures = {"fig.segregation": fig_segregation}
    registry = {**FIGURES, **DSMC_FIGURES, **MD_FIGURES, **MD_LONG_FIGURES, **segregation_figures}
    if labels is None:
        labels = list(FIGURES) + (list(DSMC_FIGURES) if dsmc else [])
        labels += [lab for lab in MD_FIGURES if md and lab not in labels]
        labels += list(MD_LONG_FIGURES) if md_long else []
        labels += list(segregation_figures) if segregation else []
    labels = list(labels)
    unknown = [lab for lab in labels if lab not in registry]
    if unknown:
        raise ValueError(f"unknown figure label(s) {unknown}; choose from {list(registry)}")
    if out is not None and os.path.isdir(out):  # before any figure is computed
        for label in labels:
            for suffix in (".png", ".csv"):
                check_writable(os.path.join(out, label + suffix), "--out")
    t0 = time.perf_counter()
    for k, label in enumerate(labels):
        t = time.perf_counter()
        if label in SIM_CASES:
            registry[label](out, methods=methods)
        else:
            registry[label](out)
        if progress:
            sys.stderr.write(
                f"[{k + 1}/{len(labels)}] {label}: {time.perf_counter() - t:.1f} s "
                f"-> {os.path.join(out, label)}.png/.csv\n"
            )
    if progress:
        sys.stderr.write(f"done in {time.perf_counter() - t0:.1f} s\n")
    return labels


# ------------------------------------------------------------------ simulation figures (Sec. 6)
# DSMC: 16 replicas of N = 4000 with 400 tracers, for error bars of ~1-2% on D0*
_DSMC = dict(particles=4000, tracers=400, replicas=16, collision_times=200.0, equilibration=20.0)
# MD: few tracers, because they kick the gas, and at λ = 4 each of their collisions injects ~λ²
# times the energy of a gas one
_MD = dict(particles=2000, tracers=4, replicas=16, collision_times=150.0, equilibration=20.0)
# the paper's set-up: N = 4000 with one tracer per system; the D0* fit on 10-50 τ reaches an
# error of ~0.94·√(50 τ/(run × replicas)): 2.4% in 1500 τ × 64 replicas
_PAPER = dict(particles=4000, tracers=1, replicas=64, equilibration=20.0)
_COLUMN = dict(particles=1000, tracers=10, replicas=8, collision_times=600.0,
               equilibration=50.0, key=1, sonine=4)  # fmt: skip
PROTOCOLS = {
    ("fig.simcaseI", "DSMC"): _DSMC,
    # λ = 0.5 tracers take energy out of the gas rather than in: N/50 of them do not disturb it
    ("fig.simcaseI", "MD", "lam=0.5"): {**_MD, "tracers": 40},
    ("fig.simcaseI", "MD", "lam=4"): _MD,
    ("fig.simcaseII", "DSMC"): _DSMC,
    ("fig.simcaseII", "MD"): {**_MD, "replicas": 64},
    ("fig.simcaseIII", "MD", "inelastic"): {**_PAPER, "collision_times": 1500.0, "max_lag": 50.0},
    # the elastic reference: Δ = 0, its tracers are mechanically gas particles, which still add
    # to the density (N/10 of them lower D0* by ~8%): N/200 of them, ~1% error
    ("fig.simcaseIII", "MD", "elastic"): {**_PAPER, "tracers": 20, "replicas": 32,
                                          "collision_times": 800.0, "max_lag": 50.0},
    # lags up to 300 τ; fig.cloud comes from the same runs
    ("fig.MSD", "MD"): {**_PAPER, "collision_times": 1200.0},
    ("fig.MSD_size", "MD"): {**_PAPER, "collision_times": 500.0, "max_lag": 50.0},
    ("fig.MSD_dsmc", "DSMC"): _DSMC,
    ("fig.distributions", "DSMC"): {**_DSMC, "replicas": 32},
    # in gravity between walls (fig_segregation.column_for sets G and H): 1% tracers, runs
    # of ~6 relaxation times of the tracers' profile, errors by blocking
    ("fig.segregation", "MD", "elastic"): _COLUMN,
    ("fig.segregation", "MD", "inelastic"): _COLUMN,
}  # fmt: skip
"""The run settings of every simulation figure, by (label, method[, series]): what
:func:`jaxgran.sim.dsmc.run` or :func:`jaxgran.sim.md.run` is called with (keyword arguments
given to a figure function override them)."""


def protocol(label, method, series=None, **override) -> dict:
    """The run settings of :data:`PROTOCOLS` for a figure's series, with ``override``."""
    key = (label, method) if series is None else (label, method, series)
    return {**PROTOCOLS[key], **override}


SIMCASE_I_ALPHAS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
SIMCASE_II_OMEGAS = (0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0)
MD_DENSITIES_I = (0.05, 0.1, 0.2, 0.4)
MD_DENSITIES_III = (0.05, 0.1, 0.2, 0.3, 0.4)
CASE_III_ALPHA = 0.4
MD_MARKERS = {0.05: "x", 0.1: "o", 0.2: "^", 0.3: "D", 0.4: "s"}
SIM_COLUMNS = ["label", "method", "particles", "tracers", "n_sigma2", *PARAM_COLUMNS[:-2],
               "lam", "D0", "D0_err", "theory_D0", "deviation", "ratio", "ratio_err",
               "theory_ratio", "T", "delta_star", "gamma0", "collisions", "theory_D0_sonine",
               "theory_ratio_sonine",
               "theory_gamma0", "theory_gamma0_sonine", "a2", "theory_a2_sonine", "a2_tracer",
               "theory_b2_sonine", "sonine_settled"]  # fmt: skip
SONINE_ORDER = 6
"""P = P0 = K of the converged theory drawn beside first Sonine (the highest the quadrature
takes, :data:`jaxgran.sonine.MAX_DEGREE`)."""


@functools.cache
def _solve(top):
    from . import sonine

    # one program for every order (compiling each order took ~80% of the theory figures)
    return jax.jit(jax.vmap(lambda p, k: sonine.padded(p, (k, k, k), top)))


_CHUNK = 64  # every batch padded to chunks of this size: one compilation in all


def _converged(points, orders=None):
    """The converged theory (:func:`jaxgran.sonine.padded`) at a list of parameter dicts and
    their orders P = P0 = K (a list, default SONINE_ORDER), as one Solution of arrays."""
    points = [{**Params().__dict__, "alpha0": q["alpha"], **q} for q in points]
    n = len(points)
    orders = np.broadcast_to(np.asarray(SONINE_ORDER if orders is None else orders), (n,))
    inside = (orders >= 1) & (orders <= SONINE_ORDER)
    if not np.issubdtype(orders.dtype, np.integer) or not np.all(inside):
        raise ValueError(f"Sonine orders must be integers in 1..{SONINE_ORDER}, got {orders}")
    points += [points[-1]] * (-n % _CHUNK)
    orders = np.concatenate([orders, np.full(-n % _CHUNK, orders[-1])])

    def batch(k):
        return Params(
            **{f: jnp.asarray([float(q[f]) for q in points[k : k + _CHUNK]]) for f in FIELDS}
        )

    with unchecked():  # the points are checked (below): a program the disk cache keeps
        chunks = [
            jax.device_get(_solve(SONINE_ORDER)(check_params(batch(k)), orders[k : k + _CHUNK]))
            for k in range(0, len(points), _CHUNK)
        ]
    return jax.tree_util.tree_map(lambda *x: np.concatenate(x)[:n], *chunks)


_RUNS = {}  # (method, points, density, settings): results, so that figures share their runs


def _simulate(method, points, n_sigma2, **run):
    """One vectorized run of ``method`` ("DSMC" or "MD") with the settings ``run`` over a list
    of parameter dicts at density ``n_sigma2``; returns the result dicts. A run asked for again
    in the same process (by another figure) is not redone: the same results."""
    from .gas import solid_fraction
    from .sim import dsmc, md

    key = (method, n_sigma2, tuple(tuple(sorted(q.items())) for q in points),
           tuple(sorted(run.items())))  # fmt: skip
    if key in _RUNS:
        return _RUNS[key]
    batch = Params(
        **{f: jnp.asarray([q[f] for q in points]) for f in points[0]},
        phi=jnp.full(len(points), solid_fraction(n_sigma2)),
    )
    results, _, _ = (dsmc if method == "DSMC" else md).run(batch, progress=True, **run)
    _RUNS[key] = results
    return results


def _point_rows(label, method, n_sigma2, points, results, run, ref=None):
    """CSV rows of simulation points run with the settings ``run``; with ``ref`` (a function of
    a point giving the results of its reference point) also D0*/D0*(ref) and its theory."""
    rows = []
    for q, r in zip(points, results):
        row = dict(
            label=label,
            method=method,
            particles=run["particles"],
            tracers=run["tracers"],
            n_sigma2=n_sigma2,
            phi=math.pi * n_sigma2 / 4,  # Eq. (1.14)
            alpha=q["alpha"],
            alpha0=q["alpha0"],
            size_ratio=q.get("size_ratio", 1.0),
            mass_ratio=q.get("mass_ratio", 1.0),
            lam=q["lam"],
            D0=r["D0"],
            D0_err=r["D0_err"],
            theory_D0=r["theory_D0"],
            deviation=r["D0"] / r["theory_D0"] - 1,
            T=r["T"],
            delta_star=r["delta_star"],
            gamma0=r["gamma0"],
            collisions=r["collisions"],
            a2=r["a2"],
            a2_tracer=r.get("a2_tracer", ""),
        )
        if ref is not None:
            r1 = ref(q)
            row["ratio"] = r["D0"] / r1["D0"]
            row["ratio_err"] = (
                row["ratio"] * math.hypot(r["D0_err"] / r["D0"], r1["D0_err"] / r1["D0"])
                if r is not r1
                else 0.0
            )
            row["theory_ratio"] = r["theory_D0"] / r1["theory_D0"]
            row["deviation"] = row["ratio"] / row["theory_ratio"] - 1
        rows.append(row)
    return rows


def _kept_rows(out, label, methods):
    """Rows of the methods not rerun, from the figure's previous CSV (if any)."""
    path = None if out is None else os.path.join(out, f"{label}.csv")
    if path is None or not os.path.exists(path):
        return []
    kept = []
    for line, r in csv_rows(path):
        r["method"] = r.get("method") or "DSMC"  # CSVs from before the MD had DSMC only
        if r["method"] not in methods:
            try:
                kept.append(read_row(path, line, r))
            except ValueError as err:
                raise ValueError(f"{err} (a kept {r['method']} row): delete the file or "
                                 "rerun both methods") from None  # fmt: skip
    return kept


def _save_points(fig, rows, label, out):
    """Save a simulation figure with its rows (:func:`_complete`-d) in :data:`SIM_COLUMNS`."""
    return _save(fig, [{c: r.get(c, "") for c in SIM_COLUMNS} for r in _complete(rows)], label,
                 out)  # fmt: skip


def _complete(rows):
    """The rows completed with the converged theory: D0* and, for rows with a ratio,
    D0*(α)/D0*(1) (the elastic point has Δ = 0, so any λ); rows kept from an earlier CSV that
    already have them keep theirs."""
    new = [r for r in rows if r.get("theory_D0_sonine", "") == ""]
    params = [{f: r[f] for f in FIELDS if f in r} for r in new]
    s = _converged(params + [{**q, "alpha": 1.0, "alpha0": 1.0} for q in params]) if new else None
    n = len(new)
    for k, r in enumerate(new):
        r["theory_D0_sonine"] = float(s.D0[k])
        r["theory_gamma0"] = float(s.gamma0_1[k])
        r["theory_gamma0_sonine"] = float(s.gamma0[k])
        r["theory_a2_sonine"] = float(s.a[k, 0])
        r["theory_b2_sonine"] = float(s.b[k, 0])
        r["sonine_settled"] = bool(s.settled[k])
        if r.get("ratio", "") != "":
            r["theory_ratio_sonine"] = float(s.D0[k] / s.D0[n + k])
    return rows


def _groups(rows, *keys):
    out = {}
    for r in rows:
        out.setdefault(tuple(r[k] for k in keys), []).append(r)
    return out


def _draw_points(ax, rows, x, y, yerr, color, label_fmt):
    """Points with error bars per method and density; DSMC filled circles, MD open markers by
    density, and MD points of case III's set-up (fig.simcaseIII's) filled stars."""
    case_iii = protocol("fig.simcaseIII", "MD", "inelastic")
    setup = case_iii["particles"], case_iii["tracers"]
    paper = [r for r in rows if (r.get("particles"), r.get("tracers")) == setup]
    if paper:
        ax.errorbar([r[x] for r in paper], [r[y] for r in paper], yerr=[r[yerr] for r in paper],
                    fmt="*", color=color, ms=8, capsize=2, lw=0.8,
                    label=f"MD $N={setup[0]}$, $N_0={setup[1]}$ (fig.simcaseIII)")  # fmt: skip
    rest = [r for r in rows if not any(r is q for q in paper)]
    for (method, n), grp in sorted(_groups(rest, "method", "n_sigma2").items()):
        grp = sorted(grp, key=lambda r: r[x])
        filled = method == "DSMC"
        marker = "o" if filled else MD_MARKERS.get(round(n, 3), "o")
        ax.errorbar(
            [r[x] for r in grp],
            [r[y] for r in grp],
            yerr=[r[yerr] for r in grp],
            fmt=marker,
            color=color,
            mfc=color if filled else "none",
            ms=5,
            capsize=2,
            lw=0.8,
            label=label_fmt(method, n),
        )


def fig_simcaseI(out="figures", methods=("DSMC",), **run_kw):
    """Fig. simcaseI: D0*(α)/D0*(1) for ω = μ = 1, α = α0, λ = 0.5 (blue) and 4 (red):
    theory lines, DSMC points (filled, nσ² = 0.1: the ratio does not depend on density in
    DSMC) and MD points (open: nσ² = 0.05 ×, 0.1 ○, 0.2 △, 0.4 □; the elastic reference is
    shared by both λ in MD)."""
    label = "fig.simcaseI"
    points = [dict(alpha=a, alpha0=a, lam=lam) for lam in (0.5, 4.0) for a in SIMCASE_I_ALPHAS]

    def ref(q, res):
        return next(r for x, r in zip(points, res) if x["lam"] == q["lam"] and x["alpha"] == 1)

    rows = _kept_rows(out, label, methods)
    if "DSMC" in methods:
        run = protocol(label, "DSMC", **run_kw)
        res = _simulate("DSMC", points, 0.1, **run)
        rows += _point_rows(label, "DSMC", 0.1, points, res, run, lambda q: ref(q, res))
    if "MD" in methods:
        # the λ = 0.5 series' α = 1 point (Δ = Δ0 = 0, the same system for both λ) is the
        # reference of both series; case III's point (λ = 4, α = 0.4) is fig.simcaseIII's row
        low = [q for q in points if q["lam"] == 0.5]
        high = [q for q in points if q["lam"] == 4.0 and q["alpha"] not in (1.0, CASE_III_ALPHA)]
        kw_low, kw_high = (protocol(label, "MD", f"lam={x}", **run_kw) for x in ("0.5", "4"))
        for n in MD_DENSITIES_I:
            res = _simulate("MD", low, n, **kw_low)
            elastic = lambda q, r=res[-1]: r  # noqa: E731  (α = 1 ends SIMCASE_I_ALPHAS)
            rows += _point_rows(label, "MD", n, low, res, kw_low, elastic)
            res = _simulate("MD", high, n, **kw_high)
            rows += _point_rows(label, "MD", n, high, res, kw_high, elastic)
            if n in MD_DENSITIES_III:
                rows += [{**r, "label": label} for r in _case_iii_rows(n, **run_kw)]
    fig, (ax,) = _panels(1, width=5.5, height=4.2)
    for lam, color in ((0.5, "tab:blue"), (4.0, "tab:red")):
        _, c = _alpha_curves(Params(lam=lam))
        ax.plot(
            ALPHAS, c["D0"] / c["D0"][-1], color=color, label=f"first Sonine, $\\lambda={lam:g}$"
        )
        s = _converged([dict(alpha=a, alpha0=a, lam=lam, phi=0.0) for a in ALPHAS]).D0
        ax.plot(ALPHAS, s / s[-1], "--", color=color, label=f"converged ($K={SONINE_ORDER}$)")
        _draw_points(
            ax,
            [r for r in rows if r["lam"] == lam],
            "alpha",
            "ratio",
            "ratio_err",
            color,
            lambda m, n, lam=lam: f"{m} $n\\sigma^2={n:g}$, $\\lambda={lam:g}$",
        )
    ax.set_xlabel(r"$\alpha=\alpha_0$")
    ax.set_ylabel(r"$D_0^*(\alpha)/D_0^*(1)$")
    ax.set_title(r"case I: $\omega=\mu=1$")
    ax.legend(fontsize=6, ncol=2)
    return _save_points(fig, rows, label, out)


def fig_simcaseII(out="figures", methods=("DSMC",), **run_kw):
    """Fig. simcaseII: D0*(ω) for μ = ω², α = α0 = 0.8, λ = 2, nσ² = 0.1: theory line, MD
    (open circles) and DSMC (filled circles)."""
    from .gas import solid_fraction

    label, n_sigma2, alpha, lam = "fig.simcaseII", 0.1, 0.8, 2.0
    points = [
        dict(alpha=alpha, alpha0=alpha, lam=lam, size_ratio=w, mass_ratio=w**2)
        for w in SIMCASE_II_OMEGAS
    ]
    rows = _kept_rows(out, label, methods)
    for method in methods:
        run = protocol(label, method, **run_kw)
        rows += _point_rows(label, method, n_sigma2, points,
                            _simulate(method, points, n_sigma2, **run), run)  # fmt: skip
    w_line = np.linspace(SIMCASE_II_OMEGAS[0], SIMCASE_II_OMEGAS[-1], 101)
    converged = _converged(
        [
            dict(
                alpha=alpha,
                alpha0=alpha,
                lam=lam,
                size_ratio=w,
                mass_ratio=w**2,
                phi=solid_fraction(n_sigma2),
            )
            for w in w_line
        ]
    )  # its D0_1 is the first-Sonine line (Eq. 4.4)
    fig, (ax,) = _panels(1, width=5.5, height=4.2)
    ax.plot(w_line, converged.D0_1, "k-", label="theory (first Sonine)")
    ax.plot(w_line, converged.D0, "k--", label=f"converged theory ($P=P_0=K={SONINE_ORDER}$)")
    _draw_points(ax, rows, "size_ratio", "D0", "D0_err", "k", lambda m, n: m)
    ax.set_xlabel(r"$\omega=\sigma_0/\sigma$ ($\mu=\omega^2$)")
    ax.set_ylabel(r"$D_0^*$")
    ax.set_title(r"case II: $\alpha=\alpha_0=0.8$, $\lambda=2$, $n\sigma^2=0.1$")
    ax.legend(fontsize=8)
    return _save_points(fig, rows, label, out)


def _case_iii_rows(n_sigma2, **run_kw):
    """Case III at density ``n_sigma2`` (ω = μ = 1, α = α0 = CASE_III_ALPHA, λ = 4), the paper's
    set-up: the row of D0*(α) and D0*(α)/D0*(1), the elastic reference (Δ = 0: its tracers are
    mechanically gas particles) from a run of its own with few of them (they add to the
    density). fig.simcaseI's point at the same parameters is this row."""
    label = "fig.simcaseIII"
    points = [dict(alpha=a, alpha0=a, lam=4.0) for a in (CASE_III_ALPHA, 1.0)]
    run = {x: protocol(label, "MD", x, **run_kw) for x in ("inelastic", "elastic")}
    (inelastic,) = _simulate("MD", points[:1], n_sigma2, **run["inelastic"])
    (elastic,) = _simulate("MD", points[1:], n_sigma2, **run["elastic"])
    return _point_rows(label, "MD", n_sigma2, points[:1], [inelastic], run["inelastic"],
                       lambda q: elastic)  # fmt: skip


def fig_simcaseIII(out="figures", methods=("MD",), **run_kw):
    """Fig. simcaseIII: D0*(α)/D0*(1) against nσ² for ω = μ = 1, α = α0 = 0.4, λ = 4: the
    theory line (density independent), the converged theory and MD points at the paper's
    set-up (:func:`_case_iii_rows`)."""
    from .gas import solid_fraction
    from .transport import D0

    label = "fig.simcaseIII"
    rows = [r for n in MD_DENSITIES_III for r in _case_iii_rows(n, **run_kw)]
    n_line = np.linspace(0.0, max(MD_DENSITIES_III), 41)

    def ratio(n):
        phi = solid_fraction(n)
        inelastic = Params(alpha=CASE_III_ALPHA, lam=4.0, phi=phi)
        return D0(inelastic) / D0(Params(alpha=1.0, lam=4.0, phi=phi))

    fig, (ax,) = _panels(1, width=5.5, height=4.2)
    ax.plot(n_line, np.asarray(jax.vmap(ratio)(jnp.asarray(n_line))), "k-", label="theory")
    rows = _complete(rows)
    ax.plot([r["n_sigma2"] for r in rows], [r["theory_ratio_sonine"] for r in rows], "k--",
            label=f"converged ($K={SONINE_ORDER}$)")  # fmt: skip
    ax.errorbar(
        [r["n_sigma2"] for r in rows],
        [r["ratio"] for r in rows],
        yerr=[r["ratio_err"] for r in rows],
        fmt="o",
        mfc="none",
        color="k",
        capsize=2,
        label="MD ($N=4000$, one tracer)",
    )
    ax.set_xlabel(r"$n\sigma^2$")
    ax.set_ylabel(r"$D_0^*(\alpha)/D_0^*(1)$")
    ax.set_title(r"case III: $\omega=\mu=1$, $\alpha=\alpha_0=0.4$, $\lambda=4$")
    ax.legend(fontsize=8)
    return _save_points(fig, rows, label, out)


MSD_DENSITY, MSD_ALPHAS, MSD_COLORS = 0.4, (0.2, 0.5, 0.8), ("tab:red", "tab:green", "tab:blue")


def _msd_points():
    """fig.MSD's points (the paper's Fig. MSD: λ = 4, ω = μ = 1, α = α0), shared by fig.cloud."""
    return [dict(alpha=a, alpha0=a, lam=4.0) for a in MSD_ALPHAS]


def _msd_figure(out, label, method, title, transient, **run_kw):
    """Tracer MSD at nσ² = 0.4, λ = 4, ω = μ = 1, α = 0.2, 0.5, 0.8. Left (log–log): the MSD,
    the ballistic line ⟨v0²⟩t² (dotted) and the final diffusive line 4Dt (dashed, from the
    fitted D0*). Right: the local slope D(t) = (1/4) d⟨Δr²⟩/dt over the final D, with its
    standard-error band over tracer groups × replicas
    (:func:`jaxgran.diffusion_regimes.local_slope`), and for MD the Green–Kubo
    D(t) = ½∫₀^t ⟨v0(0)·v0(s)⟩ds over the final D (dotted). If ``transient``, the two-regime
    test of :func:`jaxgran.diffusion_regimes.two_regimes_in_tau` (D on 2τ–10τ against the final
    window of the D0* fit, distinct beyond 3σ) goes into the CSV and the legend."""
    from . import diffusion_regimes as regimes
    from .gas import solid_fraction
    from .sim.observables import mean_free_time

    n_sigma2, alphas = MSD_DENSITY, MSD_ALPHAS
    res = _simulate(method, _msd_points(), n_sigma2, **protocol(label, method, **run_kw))
    tau = mean_free_time(solid_fraction(n_sigma2))
    fig, (ax, bx) = _panels(2, width=5.0, height=4.0)
    rows = []
    for a, r, color in zip(alphas, res, MSD_COLORS):
        t, msd, groups = r["lags"], r["msd"], r["msd_groups"]
        v2 = 2 * r["T"] * r["gamma0"]  # <v0^2> = 2 T0/m0 (d = 2, m0 = m = 1)
        D = regimes.tracer_D(r, n_sigma2)
        test = dict(D_transient=float("nan"), D_transient_err=float("nan"), z=float("nan"),
                    D_final_err=r["D0_err"] / r["D0"] * D, distinct=False)  # fmt: skip
        if transient and ((t >= 2 * tau) & (t <= 10 * tau)).sum() >= 3:
            test = regimes.two_regimes_in_tau(t, groups, tau)
        text = f"$\\alpha={a:g}$" + (f", $z={test['z']:+.1f}$" if transient else "")
        ax.loglog(t, msd, "-", color=color, label=text)
        ballistic, late = t < 2 * tau, t > 5 * tau
        ax.loglog(t[ballistic], v2 * t[ballistic] ** 2, ":", color=color, lw=1)
        ax.loglog(t[late], 4 * D * t[late], "--", color=color, lw=1)
        mid, slope, err = regimes.local_slope(t, groups)
        bx.semilogx(mid / tau, slope / D, "-", color=color, label=f"$\\alpha={a:g}$")
        bx.fill_between(mid / tau, (slope - err) / D, (slope + err) / D, color=color, alpha=0.25)
        rows += [
            dict(label=label, alpha=a, lam=4.0, n_sigma2=n_sigma2, t=ti, msd=mi,
                 ballistic=v2 * ti**2, diffusive=4 * D * ti, D_final=D,
                 D_final_err=test["D_final_err"], D_transient=test["D_transient"],
                 D_transient_err=test["D_transient_err"], z=test["z"],
                 two_regimes=test["distinct"])
            for ti, mi in zip(t, msd)
        ] + [
            dict(label=label, alpha=a, lam=4.0, n_sigma2=n_sigma2, t=ti, D_local=s, D_local_err=e)
            for ti, s, e in zip(mid, slope, err)
        ]  # fmt: skip
        if "D0_green_kubo_t" in r:  # MD: the VACF's integral, in the units of D
            gk = np.asarray(r["D0_green_kubo_t"]) * D / r["D0"]
            bx.semilogx(r["vacf_lags"] / tau, gk / D, ":", color=color, lw=1.2)
            rows += [dict(label=label, alpha=a, lam=4.0, n_sigma2=n_sigma2, t=ti, vacf=c,
                          D_green_kubo=g)
                     for ti, c, g in zip(r["vacf_lags"], r["vacf"], gk)]  # fmt: skip
    ax.set_xlabel(r"$t$ (units $\sigma\sqrt{m/2T}$)")
    ax.set_ylabel("MSD")
    ax.set_title(title, fontsize=10)
    ax.text(0.02, 0.02, "dotted: ballistic $t^2$; dashed: diffusive $4Dt$",
            transform=ax.transAxes, fontsize=8)  # fmt: skip
    ax.legend(fontsize=8)
    bx.axhline(1.0, color="k", lw=0.8, ls=":")
    if transient:
        bx.axvspan(2, 10, color="0.9", zorder=0, label="transient window")
    bx.set_xlabel(r"$t/\tau$")
    bx.set_ylabel(r"local slope $D(t)/D$ (final); dotted: Green–Kubo")
    bx.set_ylim(0.0, 1.6)
    bx.legend(fontsize=8)
    columns = list(dict.fromkeys(k for r in rows for k in r))
    return _save(fig, [{c: r.get(c, "") for c in columns} for r in rows], label, out)


def fig_msd(out="figures", **run_kw):
    """Fig. MSD (MD, the paper's set-up, :data:`PROTOCOLS`): ballistic, then at high density
    and low α (the paper) a transient diffusive regime, then the final one."""
    title = r"MD, $n\sigma^2=0.4$, $\lambda=4$, $\omega=\mu=1$"
    return _msd_figure(out, "fig.MSD", "MD", title, True, **run_kw)


def fig_msd_dsmc(out="figures", **run_kw):
    """The same MSD from DSMC: only the ballistic and the diffusive regimes."""
    title = r"DSMC, $n\sigma^2=0.4$, $\lambda=4$, $\omega=\mu=1$"
    return _msd_figure(out, "fig.MSD_dsmc", "DSMC", title, False, **run_kw)


def fig_msd_size(out="figures", **run_kw):
    """fig.MSD_size: fig.MSD's curve (a) (α = 0.2, nσ² = 0.4, λ = 4, ω = μ = 1) at the system
    sizes and tracer numbers of :data:`MSD_SIZES`: the local slope D(t) of each over the final D
    of N = 4000 with one tracer, with standard-error bands over tracer groups × replicas. The
    CSV has each set-up's D0*, and the two-regime test of
    :func:`jaxgran.diffusion_regimes.two_regimes_in_tau` (D on 2τ–10τ against the fit window of
    D0*, the last 80% of the lags)."""
    from . import diffusion_regimes as regimes
    from .gas import solid_fraction
    from .sim.observables import mean_free_time

    label, n_sigma2, (point,) = "fig.MSD_size", MSD_DENSITY, _msd_points()[:1]
    tau = mean_free_time(solid_fraction(n_sigma2))
    runs = [protocol(label, "MD", **{**run_kw, "particles": N, "tracers": N0})
            for N, N0 in MSD_SIZES]  # fmt: skip
    res = [_simulate("MD", [point], n_sigma2, **run)[0] for run in runs]
    reference = res[MSD_SIZES.index((4000, 1))] if (4000, 1) in MSD_SIZES else res[0]
    base = regimes.tracer_D(reference, n_sigma2)
    fig, (ax,) = _panels(1, width=5.5, height=4.2)
    rows = []
    for (N, N0), r, color in zip(MSD_SIZES, res, ("tab:orange", "k", "tab:purple", "tab:cyan")):
        t, groups = r["lags"], r["msd_groups"]
        test = regimes.two_regimes_in_tau(t, groups, tau)
        mid, slope, err = regimes.local_slope(t, groups)
        text = (f"$N={N}$, $N_0={N0}$: $D_0^*={r['D0']:.3f}\\pm{r['D0_err']:.3f}$, "
                f"$z={test['z']:+.1f}$")  # fmt: skip
        ax.semilogx(mid / tau, slope / base, "-", color=color, label=text)
        ax.fill_between(mid / tau, (slope - err) / base, (slope + err) / base, color=color,
                        alpha=0.2)  # fmt: skip
        rows.append(dict(label=label, particles=N, tracers=N0, alpha=point["alpha"], lam=4.0,
                         n_sigma2=n_sigma2, D0=r["D0"], D0_err=r["D0_err"],
                         theory_D0=r["theory_D0"], T=r["T"], gamma0=r["gamma0"],
                         collisions=r["collisions"], **test))  # fmt: skip
    ax.axhline(1.0, color="k", lw=0.8, ls=":")
    ax.axvspan(2, 10, color="0.9", zorder=0)
    ax.set_xlabel(r"$t/\tau$")
    ax.set_ylabel(r"local slope $D(t)/D$ ($N=4000$, one tracer)")
    ax.set_title(r"MD, $\alpha=0.2$, $n\sigma^2=0.4$, $\lambda=4$: system size, tracer number",
                 fontsize=10)  # fmt: skip
    ax.legend(fontsize=7)
    return _save(fig, rows, label, out)


def fig_cloud(out="figures", **run_kw):
    """fig.cloud: is a λ = 4 tracer dressed by a hotter, more dilute cloud? The gas density n(r)
    (left) and temperature T(r) = m⟨v²⟩/2 (right) at distance r from the tracer (solid) and from a
    gas particle (dashed), over the gas's n and T, for fig.MSD's runs (nσ² = 0.4, ω = μ = 1,
    α = 0.2, 0.5, 0.8; :func:`jaxgran.sim.md.cloud_profiles`), with standard-error bands over the
    replicas. The CSV has the profiles and, per α, the mean relative excess of the tracer's
    profiles over the gas particle's within 1σ–3σ (``dn_near``, ``dT_near``)."""
    label, n_sigma2 = "fig.cloud", MSD_DENSITY
    res = _simulate("MD", _msd_points(), n_sigma2, **protocol("fig.MSD", "MD", **run_kw))
    fig, (ax, bx) = _panels(2, width=5.0, height=4.0)
    rows = []
    for a, r, color in zip(MSD_ALPHAS, res, MSD_COLORS):
        x = r["cloud_r"]
        curves = {}
        for q, scale, axis in (("n", n_sigma2, ax), ("T", r["T"], bx)):
            for kind, style in (("tracer", "-"), ("gas", "--")):
                y, e = r[f"cloud_{q}_{kind}"] / scale, r[f"cloud_{q}_{kind}_err"] / scale
                curves[q, kind] = y, e
                axis.plot(x, y, style, color=color, lw=1,
                          label=f"$\\alpha={a:g}$, {kind}" if q == "n" or kind == "tracer"
                          else None)  # fmt: skip
                axis.fill_between(x, y - e, y + e, color=color, alpha=0.2)
        near = {}
        for q in ("n", "T"):
            (y0, e0), (y1, e1) = curves[q, "tracer"], curves[q, "gas"]
            rel, rel_err = y0 / y1 - 1, np.hypot(e0 / y1, y0 * e1 / y1**2)
            near[f"d{q}_near"], near[f"d{q}_near_err"] = window_mean(rel, rel_err, x, 1.0, 3.0)
        columns = {f"{q}_{kind}{tail}": curves[q, kind][i] for q, kind in curves
                   for i, tail in enumerate(("", "_err"))}  # fmt: skip
        rows += [dict(label=label, alpha=a, lam=4.0, n_sigma2=n_sigma2, r=ri,
                      **{c: y[k] for c, y in columns.items()}, **near)
                 for k, ri in enumerate(x)]  # fmt: skip
    for axis, what in ((ax, r"$n(r)/n$"), (bx, r"$T(r)/T$")):
        axis.axhline(1.0, color="k", lw=0.8, ls=":")
        axis.set_xlabel(r"$r/\sigma$ (distance from the centre)")
        axis.set_ylabel(what + " (solid: around the tracer; dashed: a gas particle)", fontsize=8)
        axis.legend(fontsize=6)
    ax.set_title(r"MD, $n\sigma^2=0.4$, $\lambda=4$, $N=4000$, one tracer", fontsize=9)
    return _save(fig, rows, label, out)


def fig_distributions(out="figures", **run_kw):
    """fig.distributions: the DSMC's velocity distributions against the Sonine expansions, at
    two case II points (ω = 0.5 and 2, μ = ω², α = α0 = 0.8, λ = 2, nσ² = 0.1): the density of
    c² over e^{−c²} minus one, for the gas and the tracer, with the converged theory
    Σ a_p S_p(c²) (P = P0 = SONINE_ORDER) and first Sonine (0, the Maxwellian)."""
    points = [dict(alpha=0.8, alpha0=0.8, lam=2.0, size_ratio=w, mass_ratio=w**2)
              for w in (0.5, 2.0)]  # fmt: skip
    run = protocol("fig.distributions", "DSMC", **run_kw)
    results = _simulate("DSMC", points, 0.1, **run)
    from .gas import solid_fraction

    theory = _converged([{**q, "phi": solid_fraction(0.1)} for q in points])
    fig, axes = _panels(2, width=4.6)
    rows = []
    for i, (q, r) in enumerate(zip(points, results)):
        edges = np.asarray(r["c2_bins"])
        u = 0.5 * (edges[1:] + edges[:-1])
        width = edges[1] - edges[0]
        maxwell = (np.exp(-edges[:-1]) - np.exp(-edges[1:])) / width  # bin averages
        uu = np.linspace(0.0, edges[-1], 121)
        for ax, species, coef, size in (
            (axes[0], "gas", theory.a[i], run["particles"]),
            (axes[1], "tracer", theory.b[i], run["tracers"]),
        ):
            density = np.asarray(r[f"density_{species}"])
            # Poisson error of the bin counts (snapshots one τ apart: roughly independent)
            err = density / np.sqrt(np.maximum(density * width * size * r["snapshots"], 1.0))
            color = "tab:blue" if i == 0 else "tab:red"
            ax.errorbar(u, density / maxwell - 1, yerr=err / maxwell, fmt="o", ms=3, color=color,
                        capsize=1.5, label=f"DSMC $\\omega={q['size_ratio']:g}$")  # fmt: skip
            text = f"Sonine $P={SONINE_ORDER}$, $\\omega={q['size_ratio']:g}$"
            curve = np.polynomial.laguerre.lagval(uu, np.r_[0.0, 0.0, coef])
            ax.plot(uu, curve, "-", color=color, lw=1, label=text)
            sonine = np.polynomial.laguerre.lagval(u, np.r_[0.0, 0.0, coef])
            rows += [dict(label="fig.distributions", species=species, size_ratio=q["size_ratio"],
                          mass_ratio=q["mass_ratio"], c2=x, density=d, density_err=e,
                          maxwellian=m, sonine=y)
                     for x, d, e, m, y in zip(u, density, err, maxwell, sonine)]  # fmt: skip
    for ax, title in zip(axes, ("gas", "tracer")):
        ax.axhline(0.0, color="k", lw=0.8, ls=":", label="Maxwellian (first Sonine)")
        ax.set_xlabel(r"$c^2 = v^2/(2T/m)$")
        ax.set_ylabel(r"$f(c^2)/e^{-c^2} - 1$")
        ax.set_title(title)
        ax.set_ylim(-0.6, 0.6)
        ax.legend(fontsize=6)
    return _save(fig, rows, "fig.distributions", out)


SIM_CASES = ("fig.simcaseI", "fig.simcaseII")
DSMC_FIGURES = {
    "fig.simcaseI": fig_simcaseI,
    "fig.simcaseII": fig_simcaseII,
    "fig.MSD_dsmc": fig_msd_dsmc,
    "fig.distributions": fig_distributions,
}
MD_FIGURES = {
    "fig.simcaseI": fig_simcaseI,
    "fig.simcaseII": fig_simcaseII,
    "fig.simcaseIII": fig_simcaseIII,
}
MD_LONG_FIGURES = {  # the paper's set-up: more than ~5 minutes each
    "fig.MSD": fig_msd,
    "fig.cloud": fig_cloud,  # fig.MSD's runs
    "fig.MSD_size": fig_msd_size,
}
MSD_SIZES = ((1000, 1), (4000, 1), (16000, 1), (4000, 4))
"""fig.MSD_size's set-ups: (gas particles N, tracers N0 per box)."""
