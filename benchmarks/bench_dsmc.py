"""Benchmark: DSMC collisions per second (gas–gas plus tracer–gas), N = 4000, 400 tracers.

jaxgran's two DSMC engines against a sequential reference of the same algorithm
(no-time-counter candidate counts at the majorant, speed bounds tracked and recomputed once per
mean free time, exact σ̂ sampling, collisions applied one by one, tracer flight; no MSD or other
observables) compiled with numba, in the same run: the numba engine (1 and 64 replicas, the
replicas in parallel threads, through the chunk function the driver uses, observables
included) and the JAX engine (1, 8 and 64 replicas in one compiled call). Each configuration
runs in its own subprocess so that its peak memory (max RSS) is its own. Compilation is
excluded from the rates (warm-up chunks run first); each rate is the median of ``--repeats``
timed calls. The JAX engine's largest ensemble also runs sharded over one XLA host device per
core (as the CLI does).

Two bounds, timed the same way for the largest ensemble on all cores, measure what the
per-step work of this algorithm costs when written with XLA's vectorized gathers and scatters
on the CPU. Both do strictly less than a step must (they are not correct DSMCs): every step
draws the full candidate widths (a few more candidates than a step's floor(E)) with
``dsmc._draw`` and runs the collision pass of a round, ``dsmc._collide_ready`` (gather the
velocity rows, accept, collide, scatter the new velocities back), once; no chunk loop, tally
reduction, speed bounds or observables. "floor" treats every candidate as ready, so candidates
that share a particle act on the same old velocities (their changes are summed); "floor +
ordering" adds the conflict table of a round, ``dsmc._ready``, and drops the candidates it
finds not ready instead of running more rounds (one ``dsmc._round`` per step).

Usage: python benchmarks/bench_dsmc.py [--steps 500] [--replicas 1 8 64] [--repeats 3]
"""

import argparse
import dataclasses
import json
import math
import os
import resource
import subprocess
import sys
import time

import numpy as np

N, N0, ALPHA, LAM, N_SIGMA2, SPC = 4000, 400, 0.8, 1.0, 0.1, 50


def _states(replicas):
    """The benchmark's initial states (1 point x ``replicas``) and config."""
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
    return state, cfg


def _timed(advance, state, collisions, repeats):
    """Median wall time of ``repeats`` calls of ``advance`` after two warm-up calls (compile,
    and a call that sees the sharded output), with the collisions of the median call."""
    import jax

    for _ in range(2):
        state = advance(state)
    jax.block_until_ready(state)
    runs = []
    for _ in range(repeats):
        c0 = collisions(state)
        t0 = time.perf_counter()
        state = jax.block_until_ready(advance(state))
        runs.append((time.perf_counter() - t0, collisions(state) - c0))
    return state, _median(runs)


def _median(runs):
    """The run of median wall time among ``runs`` of (wall, collisions), with every rate."""
    wall, n = sorted(runs)[len(runs) // 2]
    return dict(collisions=n, wall_s=wall, rates=[c / w for w, c in runs])


def _collisions(s):
    return int(np.sum(s.tally.collisions_gg) + np.sum(s.tally.collisions_tg))


def jax_worker(replicas, steps, repeats):
    from jaxgran.sim.dsmc import jax_engine

    state, cfg = _states(replicas)
    advance = jax_engine.chunked(cfg)
    state, out = _timed(lambda s: advance(s, steps), state, _collisions, repeats)
    return dict(out, steps=steps, violations=int(np.sum(state.tally.violations)))


def engine_worker(replicas, steps, repeats):
    """The numba engine as ``dsmc.run`` drives it: host arrays, two sets in turn."""
    from jaxgran.sim.dsmc import numba_engine

    state, cfg = _states(replicas)
    advance = numba_engine.chunked(cfg)
    state, out = _timed(lambda s: advance(s, steps), state, _collisions, repeats)
    return dict(out, steps=steps, violations=int(np.sum(state.tally.violations)))


def bound_worker(kind, replicas, steps, repeats):
    """The "floor" and "floor + ordering" bounds of the module docstring: one
    ``dsmc._collide_ready`` per step over the full widths, with every slot ready ("floor") or
    only the slots ``dsmc._ready`` finds ready ("ordered")."""
    import jax
    import jax.numpy as jnp

    from jaxgran.sim.driver import COMPILER_OPTIONS, lockstep
    from jaxgran.sim.dsmc import jax_engine as dsmc

    state, cfg = _states(replicas)
    Kg, Kt = cfg.width_gg, cfg.width_tg
    tracer = jnp.arange(Kg + Kt) >= Kg
    every = jnp.ones(Kg + Kt, bool)

    def replica(s):
        majorant = jnp.where(tracer, *dsmc._majorants(s)[::-1])

        def body(c, key):
            a, b, u = dsmc._draw(key, cfg)
            cand = (a, b, u * majorant, majorant, tracer)
            ready = dsmc._ready(cand, every, cfg) if kind == "ordered" else every
            unseen = dsmc._unseen(Kg + Kt, c[0].dtype)
            V, seen = dsmc._collide_ready(c[0], cand, ready, unseen, s.model, cfg)
            return (V, c[1] + jnp.sum(seen[0], dtype=jnp.int32)), None

        key, sub = jax.random.split(s.key)
        carry = (s.vel, s.tally.collisions_gg)
        (V, n), _ = jax.lax.scan(body, carry, jax.random.split(sub, steps))
        particles = dataclasses.replace(s.particles, vel=V)
        tally = dataclasses.replace(s.tally, collisions_gg=n)
        return dataclasses.replace(s, particles=particles, key=key, tally=tally)

    advance = jax.jit(
        lambda s: lockstep(jax.vmap(replica), s, s.step.shape), compiler_options=COMPILER_OPTIONS
    )
    _, out = _timed(advance, state, lambda s: int(np.sum(s.tally.collisions_gg)), repeats)
    return dict(out, steps=steps, violations=0)


def numba_worker(steps, repeats):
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
    runs = []
    for seed in range(repeats):
        t0 = time.perf_counter()
        n_gg, n_tg = run(v, vt, rt, steps, 2 + seed)
        runs.append((time.perf_counter() - t0, int(n_gg + n_tg)))
    return dict(_median(runs), steps=steps, violations=0)


def child(kind, replicas, steps, repeats):
    if kind == "numba":
        # the sequential reference is fast: 20x more steps, so that its clock is not noise
        out = numba_worker(20 * steps, repeats)
    elif kind == "jax":
        out = jax_worker(replicas, steps, repeats)
    elif kind == "engine":
        out = engine_worker(replicas, 20 * steps, repeats)  # fast too: 20x more steps
    else:
        out = bound_worker(kind, replicas, steps, repeats)
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(out))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--replicas", type=int, nargs="+", default=[1, 8, 64])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        kind, replicas, steps = args.child
        return child(kind, int(replicas), int(steps), args.repeats)

    def spawn(kind, replicas, devices=1):
        env = {**os.environ, "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}"}
        cmd = [sys.executable, __file__, "--child", kind, str(replicas), str(args.steps)]
        cmd += ["--repeats", str(args.repeats)]
        out = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
        out = json.loads(out.stdout.strip().splitlines()[-1])
        rate, lo, hi = out["collisions"] / out["wall_s"], min(out["rates"]), max(out["rates"])
        n, wall = out["collisions"], out["wall_s"]
        return out, rate, f"{rate:,.0f} collisions/s ({lo:,.0f}-{hi:,.0f}; {n} in {wall:.2f} s)"

    print(
        f"DSMC, N = {N}, N0 = {N0}, alpha = {ALPHA}, lambda = {LAM}, n sigma^2 = {N_SIGMA2}, "
        f"dt = tau/{SPC}, {args.steps} timed steps (numba: {20 * args.steps}) after a warm-up, "
        f"median of {args.repeats}"
    )
    ref, ref_rate, text = spawn("numba", 1)
    print(f"numba sequential reference: {text}, peak RSS {ref['peak_rss_mb']:.0f} MB")
    cores = os.cpu_count() or 1
    big = max(args.replicas)
    runs = [("engine", 1, 1), ("engine", big, 1)]
    runs += [("jax", r, 1) for r in args.replicas] + [("jax", big, cores)] * (cores > 1)
    runs += [("floor", big, cores), ("ordered", big, cores)]
    names = {"engine": "numba engine", "jax": "JAX engine", "floor": "JAX bound: floor",
             "ordered": "JAX bound: floor + ordering"}  # fmt: skip
    for kind, r, devices in runs:
        out, rate, text = spawn(kind, r, devices)
        on = f" on {devices} host devices" if devices > 1 else ""
        on = f" in {cores} threads" if kind == "engine" and r > 1 else on
        print(
            f"{names[kind]}, {r:>3} replica(s){on}: {text}, {rate / ref_rate:.2f}x numba, "
            f"peak RSS {out['peak_rss_mb']:.0f} MB, majorant violations {out['violations']}"
        )
    print(
        "aims: numba engine >= 1e7 collisions/s and >= 1.6x the reference with 64 replicas, "
        ">= 0.9x with one; JAX engine no slower than before"
    )


if __name__ == "__main__":
    main()
