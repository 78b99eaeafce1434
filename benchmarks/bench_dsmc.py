"""Benchmark: DSMC collisions per second (gas–gas plus tracer–gas), N = 4000, 400 tracers.

jaxgran's vectorized DSMC (1, 8 and 64 replicas in one compiled call) against a sequential
reference of the same algorithm (no-time-counter candidate counts at the majorant, speed
bounds tracked and recomputed once per mean free time, exact σ̂ sampling, collisions applied
one by one) compiled with numba, in the same run. Each configuration runs in its own
subprocess so that its peak memory (max RSS) is its own. Compilation is excluded from the
rates (warm-up chunks run first). The largest ensemble also runs sharded over one XLA host
device per core (as the CLI does).

Usage: python benchmarks/bench_dsmc.py [--steps 500] [--replicas 1 8 64]
"""

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time

import numpy as np

N, N0, ALPHA, LAM, N_SIGMA2, SPC = 4000, 400, 0.8, 1.0, 0.1, 50


def jax_worker(replicas, steps):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import jaxgran as jg
    from jaxgran import dsmc

    p = jg.Params(alpha=ALPHA, lam=LAM, phi=jg.solid_fraction(N_SIGMA2))
    pts = jax.tree_util.tree_map(lambda x: jnp.atleast_1d(jnp.asarray(x, float)), p)
    cfg = dsmc.make_config(pts, particles=N, tracers=N0, max_lag=5000)
    keys = jax.random.split(jax.random.PRNGKey(0), replicas).reshape(1, replicas, -1)
    state = jax.jit(jax.vmap(jax.vmap(lambda q, k: dsmc.init(q, cfg, k), (None, 0))))(pts, keys)
    for _ in range(2):  # compile + warm up (the second call sees the sharded output)
        state = dsmc._advance_jit(state, cfg, steps)
    jax.block_until_ready(state.vel)
    c0 = int(np.sum(state.collisions_gg) + np.sum(state.collisions_tg))
    t0 = time.perf_counter()
    state = dsmc._advance_jit(state, cfg, steps)
    jax.block_until_ready(state.vel)
    wall = time.perf_counter() - t0
    c1 = int(np.sum(state.collisions_gg) + np.sum(state.collisions_tg))
    return dict(
        collisions=c1 - c0, wall_s=wall, steps=steps, violations=int(np.sum(state.violations))
    )


def numba_worker(steps):
    import numba

    import jaxgran as jg

    ds = float(jg.delta_star(ALPHA))
    d0 = LAM * ds
    phi = float(jg.solid_fraction(N_SIGMA2))
    chi, chi0 = float(jg.chi(phi)), float(jg.chi0(phi, 1.0))
    gamma0 = float(jg.gamma0(jg.Params(alpha=ALPHA, lam=LAM, phi=phi)))
    dt = 1.0 / (math.sqrt(2 * math.pi) * chi * N_SIGMA2) / SPC
    rate_gg = (N - 1) * chi * N_SIGMA2 * dt  # expected candidates per unit majorant
    rate_tg = 2.0 * N0 * 1.0 * chi0 * N_SIGMA2 * dt
    mu, M = 1.0, 0.5  # equal masses; the gas partner is not kicked (tracer limit)

    @numba.njit(cache=False)
    def run(v, vt, rt, n_steps, seed):
        np.random.seed(seed)
        n_gg = 0
        n_tg = 0
        carry = np.zeros(2)
        v2max, vt2max = 0.0, 0.0
        for step in range(n_steps):
            rt += vt * dt
            if step % SPC == 0:  # exact speed bounds once per mean free time
                v2max = (v**2).sum(axis=1).max()
                vt2max = (vt**2).sum(axis=1).max()
            vmax, vtmax = math.sqrt(v2max), math.sqrt(vt2max)
            w, w0 = 2 * vmax + 2 * ds, vtmax + vmax + 2 * d0
            for kind in range(2):
                expected = (rate_gg * w if kind == 0 else rate_tg * w0) + carry[kind]
                n_cand = int(math.floor(expected))  # no-time-counter count
                carry[kind] = expected - n_cand
                maj = w if kind == 0 else w0
                for _c in range(n_cand):
                    if kind == 0:
                        i = np.random.randint(N)
                        j = np.random.randint(N - 1)
                        j += j >= i
                        g0, g1 = v[i, 0] - v[j, 0], v[i, 1] - v[j, 1]
                    else:
                        i = np.random.randint(N0)
                        j = np.random.randint(N)
                        g0, g1 = vt[i, 0] - v[j, 0], vt[i, 1] - v[j, 1]
                    speed = math.sqrt(g0 * g0 + g1 * g1)
                    r = np.random.random() * maj
                    if r >= speed:
                        continue
                    x = 2.0 * r / speed - 1.0
                    c = math.sqrt(1.0 - x * x)
                    s0 = (c * g0 - x * g1) / speed
                    s1 = (c * g1 + x * g0) / speed
                    sg = s0 * g0 + s1 * g1
                    if kind == 0:
                        k = 0.5 * (1 + ALPHA) * sg + ds
                        v[i, 0] -= k * s0
                        v[i, 1] -= k * s1
                        v[j, 0] += k * s0
                        v[j, 1] += k * s1
                        v2max = max(v2max, v[i, 0] ** 2 + v[i, 1] ** 2, v[j, 0] ** 2 + v[j, 1] ** 2)
                        n_gg += 1
                    else:
                        k = M * ((1 + ALPHA) * sg + 2 * d0)
                        vt[i, 0] -= k * s0
                        vt[i, 1] -= k * s1
                        vt2max = max(vt2max, vt[i, 0] ** 2 + vt[i, 1] ** 2)
                        n_tg += 1
        return n_gg, n_tg

    rng = np.random.default_rng(0)
    v = rng.normal(size=(N, 2)) * math.sqrt(0.5)
    v -= v.mean(axis=0)
    vt = rng.normal(size=(N0, 2)) * math.sqrt(0.5 * gamma0 / mu)
    rt = np.zeros((N0, 2))
    run(v, vt, rt, 10, 1)  # compile
    t0 = time.perf_counter()
    n_gg, n_tg = run(v, vt, rt, steps, 2)
    wall = time.perf_counter() - t0
    return dict(collisions=int(n_gg + n_tg), wall_s=wall, steps=steps, violations=0)


def child(kind, replicas, steps):
    # the sequential reference is fast: time 20x more steps so that its clock is not noise
    out = jax_worker(replicas, steps) if kind == "jax" else numba_worker(20 * steps)
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(out))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--replicas", type=int, nargs="+", default=[1, 8, 64])
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(args.child[0], int(args.child[1]), int(args.child[2]))

    def spawn(kind, replicas, devices=1):
        env = {**os.environ, "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}"}
        out = subprocess.run(
            [sys.executable, __file__, "--child", kind, str(replicas), str(args.steps)],
            capture_output=True,
            text=True,
            check=True,
            env=env,
        )
        return json.loads(out.stdout.strip().splitlines()[-1])

    print(
        f"DSMC, N = {N}, N0 = {N0}, alpha = {ALPHA}, lambda = {LAM}, n sigma^2 = {N_SIGMA2}, "
        f"dt = tau/{SPC}, {args.steps} timed steps (numba: {20 * args.steps}) after a warm-up"
    )
    ref = spawn("numba", 1)
    ref_rate = ref["collisions"] / ref["wall_s"]
    print(
        f"numba sequential reference: {ref_rate:,.0f} collisions/s "
        f"({ref['collisions']} in {ref['wall_s']:.2f} s), peak RSS {ref['peak_rss_mb']:.0f} MB"
    )
    cores = os.cpu_count() or 1
    runs = [(r, 1) for r in args.replicas] + ([(max(args.replicas), cores)] if cores > 1 else [])
    for r, devices in runs:
        out = spawn("jax", r, devices)
        rate = out["collisions"] / out["wall_s"]
        on = f" on {devices} host devices" if devices > 1 else ""
        print(
            f"jaxgran, {r:>3} replica(s){on}: {rate:,.0f} collisions/s ({out['collisions']} in "
            f"{out['wall_s']:.2f} s), {rate / ref_rate:.2f}x numba, peak RSS "
            f"{out['peak_rss_mb']:.0f} MB, majorant violations {out['violations']}"
        )
    print("aim: >= 1e7 collisions/s for the ensemble on this CPU, and ahead of numba")


if __name__ == "__main__":
    main()
