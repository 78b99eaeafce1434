"""Benchmark: the full coefficient set plus Λ over a 10⁵-point grid.

Measured in one run, on the same machine:

1. jaxgran, ``jit(vmap(coefficients))`` over the whole grid (autodiff derivatives);
2. a plain scalar loop written the way a researcher would: NumPy formulas, γ0 from
   ``scipy.optimize.brentq``, derivatives by central finite differences (timed on a random
   subset of the grid, since a full pass takes minutes; the rate is points per second);
3. the same jitted grid with the paper's hand-derived derivatives (Eqs. a9, a17, a16 and
   the hand derivatives of Eqs. 1.13.1b, 2.6.2, 4.13), implemented here only, to price autodiff;
4. the converged theory, ``sonine.solve`` at P = P0 = K = 4 (``jit`` of ``lax.map`` over
   chunks of 10³ ``vmap``-ped points), on every
   (points/sonine-points)-th point of the grid (aim: 10⁴ points in <= 60 s), and its cost
   per point relative to the first-Sonine coefficients of row 1.

The reference formulas below are an independent transcription of the paper (for the loop
and the hand-derived variant), so the run also reports how far the three agree.

Usage: python benchmarks/bench_theory.py [--points 100000] [--loop-points 10000] [--repeat 7]
       [--sonine-points 10000]
"""

import argparse
import math
import time
from types import SimpleNamespace

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from scipy.optimize import brentq  # noqa: E402

import jaxgran as jg  # noqa: E402

SP, S2P = math.sqrt(math.pi), math.sqrt(2 * math.pi)
FIELDS = jg.FIELDS
KEYS = ("gamma0", "dgamma0", "D0", "DT", "D", "Dtilde", "Dptilde", "DTtilde", "Lambda")


def formulas(xp):
    """The paper's d = 2 formulas with the array namespace ``xp`` (numpy or jax.numpy)."""
    F = SimpleNamespace()
    F.delta_star = lambda a: (
        2 * (1 - a**2) / (S2P * a + xp.sqrt(2 * math.pi * a**2 + 8 * (1 - a**2)))
    )
    F.chi = lambda f: (1 - 7 * f / 16) / (1 - f) ** 2
    F.dchi = lambda f: -7 / 16 / (1 - f) ** 2 + 2 * (1 - 7 * f / 16) / (1 - f) ** 3
    F.chi0 = lambda f, w: 1 / (1 - f) + 9 / 8 * w / (1 + w) * f / (1 - f) ** 2
    F.zeta = lambda a, d, f: math.sqrt(math.pi / 2) * F.chi(f) * (1 - a**2 - 2 * d**2 - S2P * a * d)
    F.pstar = lambda a, d, f: 1 + F.chi(f) * f * (1 + a) + 4 / S2P * F.chi(f) * f * d

    def zeta0(g, d0, a0, w, mu, f):
        th, M, c = mu / g, 1 / (1 + mu), 1 + a0
        pref = (1 + w) / 2 * M * F.chi0(f, w)
        return pref * (
            2 * SP * c * xp.sqrt(1 + 1 / th) * (1 - M * c * (1 + th) / 2)
            - 2 * math.pi * d0 * (2 * M * d0 / SP * xp.sqrt(th * (1 + th)) - 1 + M * c * (1 + th))
        )

    def dzeta0(g, d0, a0, w, mu, f):
        """Hand derivatives (∂ζ0*/∂γ0, Δ0* ∂ζ0*/∂Δ0*) of Eq. (2.6.2)."""
        th, M, c = mu / g, 1 / (1 + mu), 1 + a0
        pref = (1 + w) / 2 * M * F.chi0(f, w)
        s, r = xp.sqrt(1 + 1 / th), xp.sqrt(th * (1 + th))
        dth = pref * (
            2 * SP * c * (-1 / (2 * th**2 * s) * (1 - M * c * (1 + th) / 2) - s * M * c / 2)
            - 2 * math.pi * d0 * (2 * M * d0 / SP * (1 + 2 * th) / (2 * r) + M * c)
        )
        dd0 = pref * (
            -2 * math.pi * (2 * M * d0 / SP * r - 1 + M * c * (1 + th))
            - 2 * math.pi * d0 * 2 * M / SP * r
        )
        return dth * (-th / g), d0 * dd0

    F.zeta0, F.dzeta0 = zeta0, dzeta0
    F.mu0 = lambda f, w: (
        -xp.log(1 - f)
        + w / 4 * (9 * f / (1 - f) + xp.log(1 - f))
        - w**2 / 8 * (f * (1 - 10 * f) / (1 - f) ** 2 - 8 * f / (1 - f) + xp.log(1 - f))
    )
    F.dmu0 = lambda f, w: (
        1 / (1 - f)
        + w / 4 * (9 / (1 - f) ** 2 - 1 / (1 - f))
        - w**2
        / 8
        * (
            (1 - 20 * f) / (1 - f) ** 2
            + 2 * (f - 10 * f**2) / (1 - f) ** 3
            - 8 / (1 - f) ** 2
            - 1 / (1 - f)
        )
    )
    return F


def assemble(F, xp, p, g, dz, dp, dpdphi, dmu, dgam, dgam_dilute):
    """Eqs. (4.4)–(4.9), (4.19)–(4.21), (6.3) from γ0 and the derivatives."""
    a, a0, w, mu, f, lam, gs = p
    ds = F.delta_star(a)
    d0, th, M, M0 = lam * ds, mu / g, 1 / (1 + mu), mu / (1 + mu)
    chi0, ps = F.chi0(f, w), F.pstar(a, ds, f)

    def nu_d(chi0):
        return SP * chi0 * (1 + w) / 2 * M * (xp.sqrt(1 + 1 / th) * (1 + a0) + SP * d0)

    nu = nu_d(chi0)
    X0 = (
        g
        - dgam / 2
        - mu * (ps - dp / 2)
        + (1 + w) ** 2 * f * chi0 * M0 * ((1 + a0) / 2 + d0 / SP * xp.sqrt(th / (1 + th)))
    )
    xi = ps + f * dpdphi
    Y0 = -mu * xi + f * M0 * dmu * (1 + 1 / th) * (
        (1 + a0) / 2 + 2 * d0 / SP * xp.sqrt(th / (1 + th))
    )
    D0, DT, D = g / nu, X0 / (nu + dz / 2), Y0 / nu
    nu1, dz1 = nu_d(1.0), dz / F.chi(f)
    Dt, Dpt = g / nu1, (g - mu) / nu1
    DTt = -(dgam_dilute + dz1 * Dpt) / (2 * nu1 + dz1)
    finite = xp.isfinite(gs)
    gsafe = xp.where(finite, gs, 0.0)
    lam_f = (xi * DT - (D0 + D) * (gsafe + ps - dp / 2)) / (xi * D0)
    Lam = xp.where(finite, lam_f, -xp.sign(gs) * (D0 + D) / (xi * D0))
    return dict(
        gamma0=g, dgamma0=dgam, D0=D0, DT=DT, D=D, Dtilde=Dt, Dptilde=Dpt, DTtilde=DTt, Lambda=Lam
    )


def a16(g, dz, dz0_gamma, dz0_delta):
    return g * (dz - dz0_delta) / (dz / 2 + g * dz0_gamma)


# ---------------------------------------------------------------- the researcher's loop
NPF = formulas(np)


def reference_point(p, h=1e-6):
    a, a0, w, mu, f, lam, gs = p
    ds = NPF.delta_star(a)
    d0 = lam * ds
    theta_hi = 2 * (1 + mu) / (1 + a0)
    theta = brentq(
        lambda t: NPF.zeta0(mu / t, d0, a0, w, mu, f), 1e-14, theta_hi, xtol=1e-15, rtol=1e-14
    )
    g = mu / theta

    def cd(fun, x):  # central difference
        return (fun(x + h) - fun(x - h)) / (2 * h)

    dz_of = lambda f_: ds * cd(lambda d: NPF.zeta(a, d, f_), ds)
    dz = dz_of(f)
    dp = ds * cd(lambda d: NPF.pstar(a, d, f), ds)
    dpdphi = (
        cd(lambda x: NPF.pstar(a, ds, x), f)
        if f > h
        else (NPF.pstar(a, ds, f + h) - NPF.pstar(a, ds, f)) / h
    )
    dmu = cd(lambda x: NPF.mu0(x, w), f) if f > h else (NPF.mu0(f + h, w) - NPF.mu0(f, w)) / h

    def dgam(f_):
        dz0_g = cd(lambda x: NPF.zeta0(x, d0, a0, w, mu, f_), g)
        dz0_d = d0 * cd(lambda x: NPF.zeta0(g, x, a0, w, mu, f_), d0) if d0 > 0 else 0.0
        return a16(g, dz_of(f_), dz0_g, dz0_d)

    return assemble(NPF, np, p, g, dz, dp, dpdphi, dmu, dgam(f), dgam(0.0))


# ---------------------------------------------------------- hand-derived derivatives in JAX
JF = formulas(jnp)


def hand_coefficients(q):
    p = tuple(getattr(q, k) for k in FIELDS)
    a, a0, w, mu, f, lam, gs = p
    ds = JF.delta_star(a)
    d0 = lam * ds
    g = jg.gamma0(q)  # the same root as the autodiff run: only the derivatives differ
    dz = -math.sqrt(2 * math.pi) / 2 * JF.chi(f) * ds * (4 * ds + S2P * a)  # Eq. (a17)
    dp = 4 / S2P * JF.chi(f) * f * ds  # Eq. (a9)
    dpdphi = (JF.dchi(f) * f + JF.chi(f)) * ((1 + a) + 4 / S2P * ds)
    dz0_g, dz0_d = JF.dzeta0(g, d0, a0, w, mu, f)
    dz0_g1, dz0_d1 = JF.dzeta0(g, d0, a0, w, mu, 0.0)
    dgam = a16(g, dz, dz0_g, dz0_d)  # Eq. (a16)
    dgam1 = a16(g, dz / JF.chi(f), dz0_g1, dz0_d1)
    return assemble(JF, jnp, p, g, dz, dp, dpdphi, JF.dmu0(f, w), dgam, dgam1)


def grid(n_points):
    """A Cartesian grid of about n_points over the whole domain (alpha = alpha0 tied)."""
    k = round(n_points ** (1 / 5))
    axes = [
        np.linspace(0.1, 1.0, k),
        np.geomspace(0.1, 10, k),
        np.geomspace(0.05, 20, k),
        np.linspace(0.0, 0.4, k),
        np.linspace(0.0, 4.0, k),
    ]
    a, w, m, f, lam = (x.ravel() for x in np.meshgrid(*axes, indexing="ij"))
    return jg.Params(
        alpha=a, alpha0=a, size_ratio=w, mass_ratio=m, phi=f, lam=lam, gstar=np.full(a.size, -1.0)
    )


def timed(fn, *args, repeat):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        runs.append(time.perf_counter() - t0)
    return first, float(np.median(runs))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--loop-points", type=int, default=10000)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--sonine-points", type=int, default=10_000)
    args = ap.parse_args()

    p = grid(args.points)
    n = p.alpha.size
    pj = jax.tree_util.tree_map(jnp.asarray, p)
    print(f"grid: {n} points, devices: {jax.devices()}")

    auto = jax.jit(jax.vmap(jg.coefficients))
    first, t_auto = timed(auto, pj, repeat=args.repeat)
    print(
        f"jaxgran jit+vmap (autodiff): compile+first run {first:.2f} s, "
        f"median {t_auto * 1e3:.1f} ms -> {n / t_auto:,.0f} points/s"
    )

    hand = jax.jit(jax.vmap(hand_coefficients))
    first_h, t_hand = timed(hand, pj, repeat=args.repeat)
    print(
        f"hand-derived derivatives (a9, a17, a16): compile+first run {first_h:.2f} s, "
        f"median {t_hand * 1e3:.1f} ms -> {n / t_hand:,.0f} points/s"
    )
    print(f"cost of autodiff: {t_auto / t_hand:.2f}x the hand-derived time (aim <= 1.5x)")

    m = min(args.sonine_points, n)
    sub = jax.tree_util.tree_map(lambda x: x[:: n // m][:m], pj)
    # chunks of 1000 lanes: one vmap over all 10⁴ needs ~17 GB of temporaries (Newton's
    # forward-mode Jacobians on ~850 nodes per point) and thrashes; lax.map keeps ~2 GB
    converged = jax.jit(lambda q: jax.lax.map(lambda r: jg.sonine.solve(r, 4), q, batch_size=1000))
    first_s, t_s = timed(converged, sub, repeat=3)
    s = jax.device_get(converged(sub))
    print(
        f"converged theory (sonine.solve, P = P0 = K = 4): {m} points, compile+first run "
        f"{first_s:.1f} s, median of 3 {t_s:.1f} s (aim <= 60 s) -> {m / t_s:,.0f} points/s, "
        f"{(t_s / m) / (t_auto / n):,.0f}x the first-Sonine cost per point; converged "
        f"{np.mean(s.converged):.1%}, settled {np.mean(s.settled):.1%}, "
        f"|D0/D0[1] - 1| median {np.median(np.abs(s.D0 / s.D0_1 - 1)):.3f}, "
        f"max {np.max(np.abs(s.D0 / s.D0_1 - 1)):.3f}"
    )

    rng = np.random.default_rng(0)
    idx = rng.choice(n, size=min(args.loop_points, n), replace=False)
    pts = [tuple(float(np.asarray(getattr(p, k))[i]) for k in FIELDS) for i in idx]
    t0 = time.perf_counter()
    ref = [reference_point(q) for q in pts]
    t_loop = time.perf_counter() - t0
    rate_loop = len(pts) / t_loop
    print(
        f"scalar loop (NumPy + brentq + finite differences): {len(pts)} points in {t_loop:.2f} s "
        f"-> {rate_loop:,.0f} points/s"
    )
    print(f"speed-up of jaxgran over the loop: {n / t_auto / rate_loop:,.0f}x (aim >= 300x)")

    ca, ch = jax.device_get(auto(pj)), jax.device_get(hand(pj))
    for key in KEYS:
        r = np.array([x[key] for x in ref])
        vs_loop = np.max(np.abs(ca[key][idx] - r) / np.maximum(np.abs(ca[key][idx]), 1.0))
        vs_hand = np.max(np.abs(ca[key] - ch[key]) / np.maximum(np.abs(ca[key]), 1.0))
        print(
            f"  {key:>8}: max |autodiff - loop| = {vs_loop:.1e}, |autodiff - hand| = {vs_hand:.1e}"
            " (relative to max(1, |value|))"
        )


if __name__ == "__main__":
    main()
