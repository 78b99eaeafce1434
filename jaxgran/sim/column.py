"""Segregation simulated: the tracers' profile in a column of the Δ-model gas in gravity.

With the tracer flux j0 = 0 and a uniform temperature (at the Enskog level the HSS T does not
depend on the density, so it stays uniform up to heat-flux corrections that the run
measures), Eq. (6.2.1) fixes the steady profiles: the slope

    s ≡ d ln n0 / d ln n = −D*/D0*,

so the tracers rise relative to the gas (BNE) when s < 1 and sink (RBNE) when s > 1. Two
limits are exact: elastic disks, s = μξ − φ∂(μ0^ex/T)/∂φ with ξ = p* + φ∂p*/∂φ (equilibrium
thermodynamics, Eqs. 1.13 and 4.13), and the dilute gas, s = μ/γ0 (the barometric law at the
tracers' own temperature).

:func:`run` runs the MD between walls in gravity (:func:`jaxgran.sim.md.run` with
``gravity`` and ``height``), :func:`slope` reads s off its profiles in y, and
:func:`theory` gives the values to compare with.
"""

from __future__ import annotations

import math

import numpy as np

from .. import gas, tracer, transport
from ..params import Params

__all__ = ["run", "slope", "theory"]

PROFILES = ("y", "n", "n0", "T", "T0", "phi")  # the profile arrays of the results


def _fit(x, y, err):
    """Weighted least squares y = c + s x: (s, its standard error), the error scaled up by
    √(χ²/dof) when the points scatter more than their errors say."""
    w = 1.0 / err**2
    A = np.stack([np.ones_like(x), x], axis=1)
    cov = np.linalg.inv(A.T @ (w[:, None] * A))
    c, s = cov @ (A.T @ (w * y))
    dof = len(x) - 2
    chi2 = float(np.sum(w * (y - c - s * x) ** 2)) / dof if dof > 0 else 1.0
    return float(s), float(math.sqrt(cov[1, 1] * max(chi2, 1.0)))


def exponent(counts, log_n):
    """The maximum-likelihood s of tracer counts ``counts`` (…, bins) in bins where the gas
    density is exp(``log_n``), for the profile n0 ∝ n^s: the s at which the mean of ln n
    over the profile, F(s) = Σ n^s ln n / Σ n^s, is that over the tracers, m = Σ c ln n /
    Σ c (F increases with s, F′ = the profile's variance of ln n; Newton). No logarithm
    of a count is taken, so bins with few tracers carry no bias. Returns (s, m, F′(s))."""
    x = np.asarray(log_n, float)
    c = np.asarray(counts, float)
    m = np.sum(c * x, axis=-1) / np.sum(c, axis=-1)
    s = np.ones_like(m)
    for _ in range(60):
        w = np.exp(s[..., None] * (x - x.max()))
        w /= w.sum(axis=-1, keepdims=True)
        F = np.sum(w * x, axis=-1)
        var = np.sum(w * x * x, axis=-1) - F * F
        s = s - np.clip((F - m) / var, -2.0, 2.0)
    return s, m, var


def blocking_error(counts, x):
    """The standard error of the tracers' mean of ``x`` from ``counts`` (R, K, bins) in K
    consecutive time blocks of R replicas: blocks merged in pairs while at least 8 samples
    are left, the largest of the standard errors over those levels (the blocking method of
    Flyvbjerg and Petersen: a block shorter than the profile's relaxation understates the
    error, a merge reveals it). NaN with fewer than two samples."""
    best = np.nan
    while counts.shape[0] * counts.shape[1] >= 2:
        c = counts.reshape(-1, counts.shape[-1])
        c = c[c.sum(axis=1) > 0]
        if len(c) >= 2:
            m = c @ x / c.sum(axis=1)
            se = float(np.std(m, ddof=1) / math.sqrt(len(m)))
            best = se if not se <= best else best
        if counts.shape[1] < 2 or counts.shape[0] * counts.shape[1] < 16:
            break
        K = counts.shape[1] // 2 * 2
        counts = counts[:, :K].reshape(counts.shape[0], K // 2, 2, -1).sum(axis=2)
    return best


def slope(blocks, profiles: dict, *, wall=3.0, window=8) -> dict:
    """s = d ln n0/d ln n over the bulk: the bins more than ``wall`` σ from either wall (the
    wall layers, where the density oscillates on the scale of σ) with gas in them.
    ``blocks`` (R, K, 2, bins) holds the gas and tracer counts of each of K time blocks of
    each of R replicas, ``profiles`` the pooled profiles
    (:func:`jaxgran.sim.md.column_profiles`). s is the :func:`exponent` of the pooled tracer
    counts against the pooled gas profile; its error that of the tracers' mean ln n
    (:func:`blocking_error`) divided by F′ (the delta method). Returns ``slope``, ``slope_err``;
    ``phi_bulk`` (the mean local φ over the bulk's tracers: where s is measured), ``gamma0``
    (T0/T there, the tracer- and gas-weighted means), ``T_slope`` ± ``T_slope_err`` =
    d ln T/d ln n (a weighted fit: the temperature's own gradient, which Eq. 6.2.1 turns
    into a shift of s), ``T_flatness`` (max |T(y)/T̄ − 1| over the bulk), the bulk's range
    ``bulk`` = [y_min, y_max]; and the local slopes ``local_slope`` ± ``local_slope_err`` in
    windows of ``window`` bins, overlapping by half, at their mean φ ``local_phi``."""
    y = np.asarray(profiles["column_y"], float)
    n, T, T0, phi = (np.asarray(profiles[f"column_{k}"], float) for k in ("n", "T", "T0", "phi"))
    w = float(y[1] - y[0]) if len(y) > 1 else float(2 * y[0])
    H = float(y[-1] + 0.5 * w)
    gas, tracers = blocks[:, :, 0], blocks[:, :, 1]
    ok = (y - 0.5 * w >= wall) & (y + 0.5 * w <= H - wall) & (gas.sum(axis=(0, 1)) > 0)
    if ok.sum() < 3 or tracers[..., ok].sum() == 0:
        raise ValueError(
            f"too few bins in the bulk to measure a slope ({int(ok.sum())} beyond {wall:g} "
            f"sigma of the walls, {int(tracers[..., ok].sum())} tracer samples): run longer, or "
            f"with more tracers or a taller box"
        )

    def measured(bins):
        x = np.log(gas[..., bins].sum(axis=(0, 1)))
        c = tracers[..., bins]
        s, _, var = exponent(c.sum(axis=(0, 1)), x)
        return float(s), blocking_error(c, x) / var

    index = np.flatnonzero(ok)
    s, s_err = measured(index)
    local, local_err, local_phi = [], [], []
    for k in range(0, max(len(index) - window, 0) + 1, max(window // 2, 1)):
        part = index[k : k + window]
        if len(part) >= 3 and tracers[..., part].sum() > 0:
            a, b = measured(part)
            local.append(a)
            local_err.append(b)
            local_phi.append(float(np.mean(phi[part])))
    c0 = tracers[..., ok].sum(axis=(0, 1))
    T_mean = float(np.sum(n[ok] * T[ok]) / np.sum(n[ok]))
    T_err = np.asarray(profiles["column_T_err"], float)[ok]
    good = np.isfinite(T_err) & (T_err > 0)
    t, t_err = _fit(np.log(n[ok][good]), np.log(T[ok][good]), T_err[good] / T[ok][good])
    return dict(
        slope=s,
        slope_err=s_err,
        phi_bulk=float(np.sum(c0 * phi[ok]) / c0.sum()),
        gamma0=float(np.nansum(c0 * T0[ok]) / np.sum(c0 * np.isfinite(T0[ok]))) / T_mean,
        T_slope=t,
        T_slope_err=t_err,
        T_flatness=float(np.max(np.abs(T[ok] / T_mean - 1.0))),
        bulk=np.array([y[ok][0] - 0.5 * w, y[ok][-1] + 0.5 * w]),
        local_slope=np.array(local),
        local_slope_err=np.array(local_err),
        local_phi=np.array(local_phi),
    )


def theory(p: Params, phi, T_slope=0.0, sonine=None) -> dict:
    """The slopes s the theory predicts at the local solid fraction ``phi`` (the other fields
    of ``p``), in a uniform temperature: ``first_sonine`` −D*/D0* (Eqs. 4.4 and 4.6),
    ``converged`` the same at Sonine order K = ``sonine``
    (:func:`jaxgran.tracer_transport.diffusion`, the gas's own response included; None
    without ``sonine``), with ``converged_with_T`` and ``converged_settled``, ``elastic_thermo``
    μξ − φ∂(μ0^ex/T)/∂φ (ξ of Eq. 1.13 at the gas's α, μ0 of Eq. 4.13: equilibrium's value,
    exact at α = α0 = 1) and ``dilute`` μ/γ0 (the barometric law at the tracers'
    temperature, exact as φ → 0); and with the temperature's own gradient ``T_slope`` =
    d ln T/d ln n, Eq. (6.2.1) in full, ``first_sonine_with_T`` −D*/D0* − (D_T*/D0*) T_slope
    (Eq. 4.5), and ``dilute_with_T`` (μ/γ0)(1 + T_slope) − T_slope (the partial pressures'
    barometric law, d ln(n0 T0) = (μ/γ0) d ln(n T))."""
    q = p.replace(phi=phi)
    g0 = tracer.gamma0(q)
    xi = gas.dp_dn(q.alpha, phi)
    d0, d, dt = transport.D0(q, g0), transport.D(q, g0), transport.DT(q, g0)
    conv: dict[str, float | bool | None]
    conv = dict(converged=None, converged_with_T=None, converged_settled=None)
    if sonine:
        from ..tracer_transport import diffusion

        c = diffusion(q, K=int(sonine))
        conv = dict(converged=float(-c.D / c.D0), converged_with_T=float(-(c.D + c.DT * T_slope)
                    / c.D0), converged_settled=bool(c.settled))  # fmt: skip
    return dict(
        first_sonine=float(-d / d0),
        **conv,
        elastic_thermo=float(q.mass_ratio * xi - phi * tracer.dmu0_dphi(phi, q.size_ratio)),
        dilute=float(q.mass_ratio / g0),
        first_sonine_with_T=float(-(d + dt * T_slope) / d0),
        dilute_with_T=float(q.mass_ratio / g0 * (1.0 + T_slope) - T_slope),
    )


def effect(s, s_err, sigmas=2.0) -> str:
    """The verdict: "BNE" when s < 1 (the tracers rise relative to the gas), "RBNE" when s > 1,
    "none" when s − 1 lies within ``sigmas`` errors of 0."""
    if abs(s - 1.0) <= sigmas * s_err:
        return "none"
    return "BNE" if s < 1.0 else "RBNE"


def measure(state, config, p: Params, *, wall=3.0, sonine=None) -> dict:
    """The segregation observables of one point's states (leading replica axis): the profiles
    (:func:`jaxgran.sim.md.column_profiles`, under their short names ``y``, ``n``, …, with
    ``n_err`` and ``n0_err``), :func:`slope` over the bulk, the slopes of the first and the
    second half of the sampling (``slope_halves``; ``drifting`` when they differ by more than
    2 combined errors: the profile was still relaxing), the :func:`theory` at ``phi_bulk``
    and the measured ``T_slope``, and the :func:`effect`."""
    import jax

    from .md import column_profiles, column_sums

    state = jax.device_get(state)
    profiles = column_profiles(state, config)
    sums, _, _, full = column_sums(state, config)
    blocks = sums[:, :full, :2]  # the gas and tracer counts of each full block of each replica
    out = slope(blocks, profiles, wall=wall)
    half = blocks.shape[1] // 2
    halves = [slope(b, profiles, wall=wall) for b in (blocks[:, :half], blocks[:, half:])]
    (a, ea), (b, eb) = ((h["slope"], h["slope_err"]) for h in halves)
    out.update(
        slope_halves=np.array([a, b]),
        slope_halves_err=np.array([ea, eb]),
        drifting=bool(abs(a - b) > 2.0 * math.hypot(ea, eb)),
        wall_layer=wall,
        theory=theory(p, out["phi_bulk"], out["T_slope"], sonine),
        effect=effect(out["slope"], out["slope_err"]),
        **{k: profiles[f"column_{k}"] for k in PROFILES},
        n_err=profiles["column_n_err"],
        n0_err=profiles["column_n0_err"],
    )
    return out


def run(p: Params, *, gravity, height=None, wall=3.0, sonine=None, **options):
    """Run the MD in gravity ``gravity`` = G = m g σ/T_HSS between walls ``height`` H apart
    (σ; default the square box's side) at the parameter point(s) ``p`` (φ the mean over the
    box) with :func:`jaxgran.sim.md.run`'s ``options`` (the numba engine), and measure the
    tracers' segregation (:func:`measure`, bulk beyond ``wall`` σ of each wall; the converged
    theory at Sonine order ``sonine``, if given). The disks
    start from the predicted profiles (:func:`jaxgran.sim.md.state.init`), so the
    equilibration need only let the gas settle and the tracers' small mismatch relax
    (about (h/s)²/D0, h = ξ/G the gas's scale height); ``drifting`` says whether it did.
    Returns ``(results, state, config)`` as :func:`jaxgran.sim.md.run`, each point's result
    with the segregation keys added (the MSD and its D0 fit are not a bulk diffusion there),
    its ``theory`` the slopes' (:func:`theory`; the MD's own is ``theory_box``)."""
    from . import md
    from .driver import batch_points, per_point

    if gravity is None:
        raise ValueError("gravity must be a finite G = m g sigma / T > 0, got None")
    results, state, config = md.run(p, gravity=gravity, height=height, **options)
    points, n_points = batch_points(p)
    for r, (si, pi) in zip(results, per_point(state, points, n_points)):
        r["theory_box"] = r.pop("theory")  # the MD's first-Sonine values at the box's mean φ
        for k in (*PROFILES, "n_err", "n0_err"):
            del r[f"column_{k}"]  # under their short names (measure)
        r.update(measure(si, config, pi, wall=wall, sonine=sonine))
    return results, state, config
