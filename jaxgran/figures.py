"""The paper's theory figures, each a function that returns a matplotlib Figure and writes
``<out>/<label>.png`` and the plotted numbers as ``<out>/<label>.csv``."""

from __future__ import annotations

import csv
import math
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib.figure import Figure

from .params import Params
from .phase import phase_diagram, plot_phase_diagram
from .theory import coefficients

__all__ = ["FIGURES", "make_figures"]

ALPHAS = np.linspace(0.1, 1.0, 91)  # common alpha = alpha0; the last point is elastic
PANELS = "abc"
_coefficients = jax.jit(jax.vmap(coefficients))
PARAM_COLUMNS = ["alpha", "alpha0", "size_ratio", "mass_ratio", "phi", "lam", "gstar"]


def _save(fig, rows, label, out):
    if out is None:
        return fig
    os.makedirs(out, exist_ok=True)
    fig.savefig(os.path.join(out, f"{label}.png"), dpi=120)
    with open(os.path.join(out, f"{label}.csv"), "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return fig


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
    return p, {k: np.asarray(v) for k, v in _coefficients(p).items()}


def _curve_rows(label, panel, series, p, quantity, raw, value):
    return [
        dict(
            label=label,
            panel=panel,
            series=series,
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
    fig, axes = _panels(3)
    rows = []
    for ax, panel, phi in zip(axes, PANELS, [0.0, 0.1, 0.2]):
        for (w, m), ls in zip(MIXTURES_FIG23, ["-", "--"]):
            p, c = _alpha_curves(Params(size_ratio=w, mass_ratio=m, phi=phi))
            value = c[key] / c[key][-1]
            ax.plot(ALPHAS, value, ls, color="k", label=f"$\\omega={w:g}$, $\\mu={m:g}$")
            rows += _curve_rows(label, panel, f"omega={w:g},mu={m:g}", p, key, c[key], value)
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


def _marginal_rows(label, panel, series, base, diagram):
    fixed = {
        f: float(getattr(base, f)) for f in PARAM_COLUMNS if f not in ("size_ratio", "mass_ratio")
    }
    return [
        dict(
            label=label,
            panel=panel,
            series=series,
            branch=int(r.branch),
            **fixed,
            size_ratio=r.size_ratio,
            mass_ratio=r.mass_ratio,
            Lambda=r.Lambda,
            converged=bool(r.converged),
        )
        for r in diagram.marginal.itertuples()
    ]


def _segregation_figure(label, panels):
    """``panels``: list of (title, [(series, base Params, linestyle, shade), ...])."""
    fig, axes = _panels(len(panels), width=4.4, height=3.9)
    rows = []
    for ax, panel, (title, curves) in zip(axes, PANELS, panels):
        for series, base, ls, shade in curves:
            d = phase_diagram(base, SIZE_RATIOS, MASS_RATIOS)
            plot_phase_diagram(d, ax, linestyle=ls, label=series, shade=shade, poles=shade)
            rows += _marginal_rows(label, panel, series, base, d)
        ax.set_title(f"({panel}) {title}" if len(panels) > 1 else title)
        ax.legend(loc="best", fontsize=7)
    return fig, rows


def fig_seg1(out="figures"):
    """Fig. seg1: marginal curve Λ = 0, dilute (φ = 0), α = α0 = 0.9, g* = 0, Δ0 = Δ/2."""
    base = Params(alpha=0.9, alpha0=0.9, phi=0.0, lam=0.5, gstar=0.0)
    fig, rows = _segregation_figure(
        "fig_seg1",
        [
            (
                r"$\phi=0$, $\alpha=\alpha_0=0.9$, $g^*=0$, $\lambda=1/2$",
                [(r"$\Lambda=0$", base, "-", True)],
            )
        ],
    )
    return _save(fig, rows, "fig_seg1", out)


def fig_seg1b(out="figures"):
    """Fig. seg1b: Λ = 0 at φ = 0.1, α0 = 0.9, g* = 0, Δ0 = Δ/2, α = 0.9 (a), 0.6 (b)."""
    panels = [
        (
            f"$\\alpha={a:g}$, $\\alpha_0=0.9$, $\\phi=0.1$",
            [(r"$\Lambda=0$", Params(alpha=a, alpha0=0.9, phi=0.1, lam=0.5), "-", True)],
        )
        for a in (0.9, 0.6)
    ]
    fig, rows = _segregation_figure("fig_seg1b", panels)
    return _save(fig, rows, "fig_seg1b", out)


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


def fig_seg2(out="figures"):
    """Fig. seg2: Λ = 0 for |g*| → ∞, α = α0 = 0.8 (solid) and 1 (dashed),
    φ = 0 (a), 0.1 (b), 0.2 (c), Δ = Δ0 (shading: α = 0.8)."""
    fig, rows = _segregation_figure("fig_seg2", _alpha_pair_panels(-math.inf, r"$|g^*|\to\infty$"))
    return _save(fig, rows, "fig_seg2", out)


def fig_seg3(out="figures"):
    """Fig. seg3: as Fig. seg2 with |g*| = 1 (g* = −1, the paper's sign convention)."""
    fig, rows = _segregation_figure("fig_seg3", _alpha_pair_panels(-1.0, r"$|g^*|=1$"))
    return _save(fig, rows, "fig_seg3", out)


FIGURES = {
    "fig1": fig1,
    "fig2": fig2,
    "fig3": fig3,
    "fig_seg1": fig_seg1,
    "fig_seg1b": fig_seg1b,
    "fig_seg2": fig_seg2,
    "fig_seg3": fig_seg3,
}


def make_figures(labels=None, out="figures", progress=True):
    """Regenerate the figures ``labels`` (default: all) into ``out``; returns the labels."""
    labels = list(FIGURES) if labels is None else list(labels)
    unknown = [lab for lab in labels if lab not in FIGURES]
    if unknown:
        raise ValueError(f"unknown figure label(s) {unknown}; choose from {list(FIGURES)}")
    t0 = time.perf_counter()
    for k, label in enumerate(labels):
        t = time.perf_counter()
        FIGURES[label](out)
        if progress:
            sys.stderr.write(
                f"[{k + 1}/{len(labels)}] {label}: {time.perf_counter() - t:.1f} s "
                f"-> {os.path.join(out, label)}.png/.csv\n"
            )
    if progress:
        sys.stderr.write(f"done in {time.perf_counter() - t0:.1f} s\n")
    return labels
