"""fig.segregation: the tracers' slope s = d ln n0/d ln n measured by MD in gravity
(:mod:`jaxgran.sim.column`) against the theory, and the MD's BNE/RBNE verdicts on the
phase diagram of fig_seg2 (|g*| → ∞, where Λ = 0 is s = 1, Eq. 6.5b).

Each point is its own run (gravity and height are sizes of the compiled program), with the
settings of :data:`jaxgran.figures.PROTOCOLS`; the gravity and height follow from the theory so
that every tracer's scale height is about :data:`TRACER_SCALE` σ (its profile relaxes in
~(h0)²/D0) and the column holds ~2.5 of the gas's scale heights.
"""

from __future__ import annotations

import math

import numpy as np

from .. import gas
from ..params import Params
from ..phase import phase_diagram, plot_phase_diagram
from .plotting import _panels, plt_color
from .protocols import protocol
from .tables import _save

TRACER_SCALE = 12.0  # σ
SONINE = 4  # the converged theory's order (jaxgran.tracer_transport)
ELASTIC = ((2.0, 4.0), (1.0, 2.0))  # (ω, μ) of the elastic tracers
ELASTIC_DENSITIES = (0.05, 0.15)  # n σ² (the box's mean)
INELASTIC = dict(alpha=0.8, size_ratio=2.0, n_sigma2=0.127)  # φ ≈ 0.1: fig_seg2 (b)
INELASTIC_MASSES = (1.0, 1.3, 1.7, 2.2)  # both sides of its first-Sonine boundary μ ≈ 1.50
COLUMNS = ["label", "series", "alpha", "alpha0", "size_ratio", "mass_ratio", "lam",
           "n_sigma2", "gravity", "height", "phi_bulk", "slope", "slope_err", "first_sonine",
           "first_sonine_with_T", "elastic_thermo", "dilute", "converged", "converged_with_T",
           "converged_settled", "gamma0",
           "T_flatness", "T_slope", "drifting", "effect", "collisions_per_s",
           "wall_s"]  # fmt: skip


def column_for(p: Params):
    """(gravity G, height H) for the point ``p`` (φ the box's mean): the gas's scale height
    h = ξ/G = max(s, 1)·h0 with s = −D*/D0* (first Sonine) and h0 = :data:`TRACER_SCALE`, and
    H = 2.5 h."""
    from ..sim.column import theory

    s = theory(p, p.phi)["first_sonine"]
    h = max(s, 1.0) * TRACER_SCALE
    return float(gas.dp_dn(p.alpha, p.phi)) / h, 2.5 * h


def converged_boundary(base: Params, omegas, K=SONINE):
    """μ on the converged Λ = 0 at |g*| → ∞ (−D*/D0* = 1, Eq. 6.5b) for each ω of
    ``omegas`` at the other fields of ``base``: bisection in ln μ on [0.05, 50] (where s grows
    with μ), :func:`jaxgran.tracer_transport.diffusion` at order K; NaN where s − 1 does not
    change sign there."""
    import jax
    import jax.numpy as jnp

    from ..checks import unchecked
    from ..tracer_transport import diffusion

    def excess(log_mu, w):
        c = diffusion(base.replace(size_ratio=w, mass_ratio=jnp.exp(log_mu)), K=K)
        return -c.D / c.D0 - 1.0

    w = np.asarray(omegas, float)
    lo, hi = np.full(w.shape, math.log(0.05)), np.full(w.shape, math.log(50.0))
    with unchecked():  # the bracket is in range; a program the disk cache keeps
        f = jax.jit(jax.vmap(excess))
        ok = (np.asarray(f(lo, w)) < 0) & (np.asarray(f(hi, w)) > 0)
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            below = np.asarray(f(mid, w)) < 0
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return np.where(ok, np.exp(0.5 * (lo + hi)), np.nan)


def _measured(series, p, run):
    from ..sim import column

    G, H = column_for(p)
    r = column.run(p, gravity=G, height=H, progress=True, **run)[0][0]
    fields = ("alpha", "alpha0", "size_ratio", "mass_ratio", "lam")
    measured = ("phi_bulk", "slope", "slope_err", "gamma0", "T_flatness", "T_slope", "drifting",
                "effect", "collisions_per_s", "wall_s")  # fmt: skip
    predicted = ("first_sonine", "first_sonine_with_T", "elastic_thermo", "dilute", "converged",
                 "converged_with_T", "converged_settled")  # fmt: skip
    row = dict(label="fig.segregation", series=series,
               **{f: float(getattr(p, f)) for f in fields},
               n_sigma2=float(gas.reduced_density(p.phi)), gravity=G, height=H)  # fmt: skip
    return {**row, **{k: r[k] for k in measured}, **{k: r["theory"][k] for k in predicted}}


def fig_segregation(out="figures", **override):
    """(a) s of elastic tracers against the local φ of the bulk, with equilibrium's
    μξ − φ∂(μ0^ex/T)/∂φ; (b) inelastic tracers (α = α0 = 0.8, ω = 2, φ ≈ 0.1) against μ,
    with first Sonine's −D*/D0* (line) and its value with the run's own T gradient (open);
    (c) the MD's verdicts (BNE: s < 1 beyond 2 errors, RBNE: s > 1, none) on fig_seg2's
    first-Sonine boundary at φ = 0.1, and the converged one (:func:`converged_boundary`)."""
    from ..sim.column import theory

    elastic = protocol("fig.segregation", "MD", "elastic", **override)
    inelastic = protocol("fig.segregation", "MD", "inelastic", **override)
    rows = []
    for we, mu in ELASTIC:
        for ne in ELASTIC_DENSITIES:
            p = Params(alpha=1.0, alpha0=1.0, size_ratio=we, mass_ratio=mu,
                       phi=gas.solid_fraction(ne))  # fmt: skip
            rows.append(_measured(f"elastic w={we:g} mu={mu:g}", p, elastic))
    a, w, n = INELASTIC["alpha"], INELASTIC["size_ratio"], INELASTIC["n_sigma2"]
    for mu in INELASTIC_MASSES:
        p = Params(alpha=a, alpha0=a, size_ratio=w, mass_ratio=mu, phi=gas.solid_fraction(n))
        rows.append(_measured(f"alpha={a:g} w={w:g}", p, inelastic))

    fig, (ax_a, ax_b, ax_c) = _panels(3, width=4.4, height=3.9)
    phis = np.linspace(0.0, 0.25, 51)
    for k, (we, mu) in enumerate(ELASTIC):
        c = plt_color(k / max(len(ELASTIC) - 1, 1))
        base = Params(alpha=1.0, alpha0=1.0, size_ratio=we, mass_ratio=mu)
        ax_a.plot(phis, [theory(base, f)["elastic_thermo"] for f in phis], color=c,
                  label=rf"$\omega={we:g}$, $\mu={mu:g}$")  # fmt: skip
        pts = [r for r in rows if r["series"] == f"elastic w={we:g} mu={mu:g}"]
        ax_a.errorbar([r["phi_bulk"] for r in pts], [r["slope"] for r in pts],
                      [r["slope_err"] for r in pts], fmt="o", color=c, capsize=2)  # fmt: skip
    ax_a.set(xlabel=r"$\phi$ (bulk)", ylabel=r"$s = d\ln n_0/d\ln n$",
             title=r"(a) elastic: $\mu\xi-\phi\,\partial_\phi(\mu_0^{ex}/T)$")  # fmt: skip
    ax_a.legend(fontsize=7)
    pts = [r for r in rows if r["alpha"] == a]
    mus = np.geomspace(0.8, 2.6, 30)
    phi_mean = float(np.mean([r["phi_bulk"] for r in pts]))
    line = [theory(Params(alpha=a, alpha0=a, size_ratio=w, mass_ratio=m), phi_mean)
            ["first_sonine"] for m in mus]  # fmt: skip
    ax_b.plot(mus, line, "k-", label=rf"first Sonine, $\phi={phi_mean:.3f}$")
    ax_b.errorbar([r["mass_ratio"] for r in pts], [r["slope"] for r in pts],
                  [r["slope_err"] for r in pts], fmt="o", color="C0", capsize=2,
                  label="MD")  # fmt: skip
    ax_b.plot([r["mass_ratio"] for r in pts], [r["first_sonine_with_T"] for r in pts], "s",
              mfc="none", color="C1", label=r"first Sonine with the run's $\nabla T$")  # fmt: skip
    if all(r["converged_with_T"] is not None for r in pts):
        ax_b.plot([r["mass_ratio"] for r in pts], [r["converged_with_T"] for r in pts], "D",
                  mfc="none", color="C2", label=f"converged (K = {SONINE}), the run's " +
                  r"$\nabla T$")  # fmt: skip
    ax_b.axhline(1.0, color="0.6", lw=0.8)
    ax_b.set(xscale="log", xlabel=r"$\mu$", ylabel=r"$s$",
             title=rf"(b) $\alpha=\alpha_0={a:g}$, $\omega={w:g}$: BNE below 1")  # fmt: skip
    ax_b.legend(fontsize=7)
    base = Params(alpha=a, alpha0=a, phi=gas.solid_fraction(n), lam=1.0, gstar=-math.inf)
    from .protocols import MASS_RATIOS, SIZE_RATIOS

    plot_phase_diagram(phase_diagram(base, SIZE_RATIOS, MASS_RATIOS), ax_c, label="first Sonine",
                       shade=True, poles=True)  # fmt: skip
    omegas = np.geomspace(0.1, 10.0, 25)
    ax_c.plot(omegas, converged_boundary(base, omegas), "--", color="C2",
              label=f"converged (K = {SONINE})")  # fmt: skip
    marks = {"BNE": ("^", "C2"), "RBNE": ("v", "C3"), "none": ("o", "0.4")}
    for r in pts:
        m, c = marks[r["effect"]]
        ax_c.plot(r["size_ratio"], r["mass_ratio"], m, color=c, ms=7)
    for effect, (m, c) in marks.items():
        ax_c.plot([], [], m, color=c, label=f"MD: {effect}")
    ax_c.set_title(r"(c) fig_seg2 at $\phi\approx0.1$, $|g^*|\to\infty$")
    ax_c.legend(fontsize=7, loc="best")
    table = [{c: "" if r.get(c) is None else r[c] for c in COLUMNS} for r in rows]
    return _save(fig, table, "fig.segregation", out)
