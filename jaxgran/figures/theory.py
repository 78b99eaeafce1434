"""The paper's theory figures (fig1–3, fig_seg1–3) and fig.sonine_convergence, each a function
that returns a matplotlib Figure and writes ``<out>/<label>.png`` and the plotted numbers as
``<out>/<label>.csv``."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..checks import check_params
from ..params import Params
from ..phase import phase_diagram, plot_phase_diagram
from . import protocols
from .plotting import CONVERGED_COLOR, _panels, plt_color
from .protocols import (
    ALPHAS,
    MASS_RATIOS,
    MIXTURES_FIG1,
    MIXTURES_FIG23,
    PANELS,
    SEGREGATION_PANELS,
    SIMCASE_II_OMEGAS,
    SIZE_RATIOS,
)
from .runs import _alpha_curves, _converged
from .tables import _curve_rows, _marginal_rows, _save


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
    from .. import boundaries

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


def _segregation_figure(label, panels):
    """``panels``: list of (title, [(series, base Params, linestyle, shade), ...]); each
    curve drawn in first Sonine and, from :mod:`jaxgran.boundaries`' cache, at Sonine order
    :data:`jaxgran.boundaries.ORDER` (red; open circles where it has not settled)."""
    from .. import boundaries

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
            noted = f"not settled at K = {K}" in ax.get_legend_handles_labels()[1]
            if len(loose):
                ax.plot(loose.size_ratio, loose.mass_ratio, "o", mfc="none", ms=3, mew=0.6,
                        color=CONVERGED_COLOR,
                        label=None if noted else f"not settled at K = {K}")  # fmt: skip
            rows += _marginal_rows(label, panel, series, check_params(base), mg, f"sonine{K}")
        ax.set_title(f"({panel}) {title}" if len(panels) > 1 else title)
        ax.legend(loc="best", fontsize=6)
    return fig, rows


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
    from ..gas import solid_fraction

    points = [
        dict(alpha=0.8, lam=2.0, size_ratio=w, mass_ratio=w**2, phi=solid_fraction(0.1))
        for w in SIMCASE_II_OMEGAS
    ]
    orders = list(orders or range(1, protocols.SONINE_ORDER + 1))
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
