"""The simulation figures (Sec. 6): D0* of cases I–III against the theory (DSMC and MD), the
tracer's MSD and its regimes, the cloud around the tracer and the velocity distributions. The
runs' settings are :data:`jaxgran.figures.protocols.PROTOCOLS`."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..params import Params
from ..statistics import window_mean
from . import protocols
from .plotting import _panels
from .protocols import (
    ALPHAS,
    CASE_III_ALPHA,
    MD_MARKERS,
    MSD_ALPHAS,
    MSD_DENSITY,
    SIMCASE_I_ALPHAS,
    SIMCASE_II_OMEGAS,
    _msd_points,
    protocol,
)
from .runs import _alpha_curves, _converged, _simulate
from .tables import _complete, _kept_rows, _point_rows, _save, _save_points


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
        for n in protocols.MD_DENSITIES_I:
            res = _simulate("MD", low, n, **kw_low)
            elastic = lambda q, r=res[-1]: r  # noqa: E731  (α = 1 ends SIMCASE_I_ALPHAS)
            rows += _point_rows(label, "MD", n, low, res, kw_low, elastic)
            res = _simulate("MD", high, n, **kw_high)
            rows += _point_rows(label, "MD", n, high, res, kw_high, elastic)
            if n in protocols.MD_DENSITIES_III:
                rows += [{**r, "label": label} for r in _case_iii_rows(n, **run_kw)]
    fig, (ax,) = _panels(1, width=5.5, height=4.2)
    for lam, color in ((0.5, "tab:blue"), (4.0, "tab:red")):
        _, c = _alpha_curves(Params(lam=lam))
        ax.plot(
            ALPHAS, c["D0"] / c["D0"][-1], color=color, label=f"first Sonine, $\\lambda={lam:g}$"
        )
        s = _converged([dict(alpha=a, alpha0=a, lam=lam, phi=0.0) for a in ALPHAS]).D0
        ax.plot(
            ALPHAS, s / s[-1], "--", color=color, label=f"converged ($K={protocols.SONINE_ORDER}$)"
        )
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
    from ..gas import solid_fraction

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
    ax.plot(
        w_line, converged.D0, "k--", label=f"converged theory ($P=P_0=K={protocols.SONINE_ORDER}$)"
    )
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
    from ..gas import solid_fraction
    from ..transport import D0

    label = "fig.simcaseIII"
    rows = [r for n in protocols.MD_DENSITIES_III for r in _case_iii_rows(n, **run_kw)]
    n_line = np.linspace(0.0, max(protocols.MD_DENSITIES_III), 41)

    def ratio(n):
        phi = solid_fraction(n)
        inelastic = Params(alpha=CASE_III_ALPHA, lam=4.0, phi=phi)
        return D0(inelastic) / D0(Params(alpha=1.0, lam=4.0, phi=phi))

    fig, (ax,) = _panels(1, width=5.5, height=4.2)
    ax.plot(n_line, np.asarray(jax.vmap(ratio)(jnp.asarray(n_line))), "k-", label="theory")
    rows = _complete(rows)
    ax.plot([r["n_sigma2"] for r in rows], [r["theory_ratio_sonine"] for r in rows], "k--",
            label=f"converged ($K={protocols.SONINE_ORDER}$)")  # fmt: skip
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


MSD_COLORS = ("tab:red", "tab:green", "tab:blue")


def _msd_figure(out, label, method, title, transient, **run_kw):
    """Tracer MSD at nσ² = 0.4, λ = 4, ω = μ = 1, α = 0.2, 0.5, 0.8. Left (log–log): the MSD,
    the ballistic line ⟨v0²⟩t² (dotted) and the final diffusive line 4Dt (dashed, from the
    fitted D0*). Right: the local slope D(t) = (1/4) d⟨Δr²⟩/dt over the final D, with its
    standard-error band over tracer groups × replicas
    (:func:`jaxgran.diffusion_regimes.local_slope`), and for MD the Green–Kubo
    D(t) = ½∫₀^t ⟨v0(0)·v0(s)⟩ds over the final D (dotted). If ``transient``, the two-regime
    test of :func:`jaxgran.diffusion_regimes.two_regimes_in_tau` (D on 2τ–10τ against the final
    window of the D0* fit, distinct beyond 3σ) goes into the CSV and the legend."""
    from .. import diffusion_regimes as regimes
    from ..gas import solid_fraction
    from ..sim.observables import mean_free_time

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
    from .. import diffusion_regimes as regimes
    from ..gas import solid_fraction
    from ..sim.observables import mean_free_time

    label, n_sigma2, (point,) = "fig.MSD_size", MSD_DENSITY, _msd_points()[:1]
    tau = mean_free_time(solid_fraction(n_sigma2))
    runs = [protocol(label, "MD", **{**run_kw, "particles": N, "tracers": N0})
            for N, N0 in protocols.MSD_SIZES]  # fmt: skip
    res = [_simulate("MD", [point], n_sigma2, **run)[0] for run in runs]
    reference = (
        res[protocols.MSD_SIZES.index((4000, 1))] if (4000, 1) in protocols.MSD_SIZES else res[0]
    )
    base = regimes.tracer_D(reference, n_sigma2)
    fig, (ax,) = _panels(1, width=5.5, height=4.2)
    rows = []
    for (N, N0), r, color in zip(
        protocols.MSD_SIZES, res, ("tab:orange", "k", "tab:purple", "tab:cyan")
    ):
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
    from ..gas import solid_fraction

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
            text = f"Sonine $P={protocols.SONINE_ORDER}$, $\\omega={q['size_ratio']:g}$"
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
