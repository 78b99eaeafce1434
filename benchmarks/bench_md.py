"""Benchmark: event-driven MD, events and collisions per second, N = 4000 gas disks.

For nσ² = 0.1 and 0.4 (α = 0.8, λ = 1, ω = μ = 1, 4 tracers: mechanically equal to the gas),
one replica and an ensemble of replicas, with both engines of ``jaxgran.md``: "numba" (each
replica sequential, the replicas in parallel threads: the chunk loop of ``md.run``) and "jax"
(the replicas in lockstep in one compiled ``vmap`` loop; the largest ensemble also sharded
over one XLA host device per core, as the CLI does). The baseline is a minimal sequential
reference of the same algorithm for this one-species gas (the same cell slots, per-particle
earliest event with stale-event detection, two-level minimum) compiled with numba, started from
the same state. Each configuration runs in its own subprocess so that its peak memory (max RSS)
is its own; the numba engine also runs in gravity between walls (G = 2/L, the same N and
density: the rate against the periodic box's). Compilation is excluded from the rates (a warm-up
chunk runs first). The numba rows (engine and reference) are the median of ``--repeats`` timed
chunks (these machines are noisy), the JAX rows one chunk.

Usage: python benchmarks/bench_md.py [--samples 100] [--replicas 1 64] [--densities 0.1 0.4]
       [--repeats 3]
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np

N, N0, ALPHA, LAM = 4000, 4, 0.8, 1.0


def gravity_for(n_sigma2):
    """G = 2/L: about two ideal scale heights across the square box of side L = √(N/n)."""
    return 2.0 / np.sqrt(N / n_sigma2)


def start(replicas, n_sigma2, samples, engine="jax", gravity=None):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxgran as jg
    from jaxgran import md

    p = jg.Params(alpha=ALPHA, lam=LAM, phi=jg.solid_fraction(n_sigma2))
    occupancy = float(os.environ.get("BENCH_OCCUPANCY", 1.0))
    cfg = md.make_config(p, particles=N, tracers=N0, max_lag=samples, occupancy=occupancy,
                         gravity=gravity)  # fmt: skip
    keys = jax.random.split(jax.random.PRNGKey(0), replicas)
    state = jax.jit(jax.vmap(lambda k: md.init(p, cfg, k)))(keys)
    advance = md.simulator(cfg, engine).advance  # the chunk function md.run drives
    for _ in range(2 if engine == "numba" else 1):  # numba: until its two host buffers exist
        state = advance(state, samples)  # compile + warm up (and melt the lattice)
    jax.block_until_ready(state)
    return state, cfg, advance


def median_chunk(chunks):
    """The chunk of median rate among ``chunks`` (dicts of collisions, events, wall_s)."""
    return sorted(chunks, key=lambda c: c["collisions"] / c["wall_s"])[len(chunks) // 2]


def worker(engine, replicas, n_sigma2, samples, repeats):
    import jax

    gravity = gravity_for(n_sigma2) if engine == "gravity" else None
    engine = "numba" if engine == "gravity" else engine
    state, cfg, advance = start(replicas, n_sigma2, samples, engine, gravity)

    def counts(s):
        t = s.tally
        coll = sum(int(np.sum(x)) for x in (t.collisions_gg, t.collisions_tg, t.collisions_tt))
        return coll, coll + int(np.sum(t.crossings)) + int(np.sum(t.stale)) + int(np.sum(t.walls))

    chunks = []
    for _ in range(repeats if engine == "numba" else 1):
        c0, e0 = counts(state)
        t0 = time.perf_counter()
        state = advance(state, samples)
        jax.block_until_ready(state)
        wall = time.perf_counter() - t0
        c1, e1 = counts(state)
        chunks.append(dict(collisions=c1 - c0, events=e1 - e0, wall_s=wall))
    return dict(median_chunk(chunks), overflow=int(np.sum(state.health.overflow)))


def numba_worker(n_sigma2, samples, repeats):
    import numba

    state, cfg, _ = start(1, n_sigma2, samples)
    G, C, B = cfg.grid, cfg.capacity, cfg.block
    L, a = float(state.model.box[0]), float(state.model.cell[0])
    alpha, delta = ALPHA, float(state.model.delta[0])
    t_end = samples * float(state.model.dt_sample[0])
    dx9 = np.array([-1, 0, 1] * 3)
    dy9 = np.repeat([-1, 0, 1], 3)

    @numba.njit(cache=False)
    def predict(k, t, slots, members, cell, slot, count, ev_time, ev_kind, ev_part, ev_cnt,
                block_min, block_arg):  # fmt: skip
        c, sk = cell[k], slot[k]
        cx, cy = c % G, c // G
        xk = slots[c, sk, 0] + slots[c, sk, 2] * (t - slots[c, sk, 4])
        yk = slots[c, sk, 1] + slots[c, sk, 3] * (t - slots[c, sk, 4])
        vxk, vyk = slots[c, sk, 2], slots[c, sk, 3]
        best, kind, partner = np.inf, 0, -1
        for q in range(9):
            nc = (cx + dx9[q]) % G + G * ((cy + dy9[q]) % G)
            for m in range(C):
                j = members[nc, m]
                if j < 0 or j == k:
                    continue
                tr = t - slots[nc, m, 4]
                dx = slots[nc, m, 0] + slots[nc, m, 2] * tr - xk
                dy = slots[nc, m, 1] + slots[nc, m, 3] * tr - yk
                dx -= L * np.round(dx / L)
                dy -= L * np.round(dy / L)
                ux, uy = slots[nc, m, 2] - vxk, slots[nc, m, 3] - vyk
                du = dx * ux + dy * uy
                if du >= 0:
                    continue
                c2 = dx * dx + dy * dy - 1.0
                disc = du * du - (ux * ux + uy * uy) * c2
                if disc <= 0:
                    continue
                dt = max(c2 / (-du + np.sqrt(disc)), 0.0)
                if dt < best:
                    best, partner = dt, j
        for axis, (q, v) in enumerate(((xk - cx * a, vxk), (yk - cy * a, vyk))):
            w = (a - q) / v if v > 0 else (-q / v if v < 0 else np.inf)
            w = max(w, 0.0)
            if w < best:
                best, kind = w, axis + 1
        ev_time[k], ev_kind[k] = t + best, kind
        ev_part[k] = partner if kind == 0 else -1
        ev_cnt[k] = count[partner] if kind == 0 else 0
        b = k // B
        m, arg = np.inf, b * B
        for q in range(b * B, (b + 1) * B):
            if ev_time[q] < m:
                m, arg = ev_time[q], q
        block_min[b], block_arg[b] = m, arg

    @numba.njit(cache=False)
    def run(slots, members, cell, slot, count, ev_time, ev_kind, ev_part, ev_cnt, block_min,
            block_arg):  # fmt: skip
        n_coll, n_ev = 0, 0
        arrays = (slots, members, cell, slot, count, ev_time, ev_kind, ev_part, ev_cnt,
                  block_min, block_arg)  # fmt: skip
        while True:
            b = np.argmin(block_min)
            t, i = block_min[b], block_arg[b]
            if t >= t_end:
                return n_coll, n_ev
            n_ev += 1
            ci, si = cell[i], slot[i]
            if ev_kind[i] == 0:
                j = ev_part[i]
                if count[j] == ev_cnt[i]:
                    cj, sj = cell[j], slot[j]
                    for c, s_ in ((ci, si), (cj, sj)):
                        for d in range(2):
                            slots[c, s_, d] += slots[c, s_, 2 + d] * (t - slots[c, s_, 4])
                        slots[c, s_, 4] = t
                    dx = slots[cj, sj, 0] - slots[ci, si, 0]
                    dy = slots[cj, sj, 1] - slots[ci, si, 1]
                    dx -= L * np.round(dx / L)
                    dy -= L * np.round(dy / L)
                    norm = np.sqrt(dx * dx + dy * dy)
                    sx, sy = dx / norm, dy / norm
                    g = (slots[ci, si, 2] - slots[cj, sj, 2]) * sx
                    g += (slots[ci, si, 3] - slots[cj, sj, 3]) * sy
                    kk = 0.5 * (1 + alpha) * g + delta
                    slots[ci, si, 2] -= kk * sx
                    slots[ci, si, 3] -= kk * sy
                    slots[cj, sj, 2] += kk * sx
                    slots[cj, sj, 3] += kk * sy
                    count[i] += 1
                    count[j] += 1
                    n_coll += 1
                    predict(i, t, *arrays)
                    predict(j, t, *arrays)
                else:
                    predict(i, t, *arrays)
            else:
                axis = ev_kind[i] - 1
                cxy = [ci % G, ci // G]
                move = 1 if slots[ci, si, 2 + axis] > 0 else -1
                new = (cxy[axis] + move) % G
                cxy[axis] = new
                cn = cxy[0] + G * cxy[1]
                free = 0
                while members[cn, free] >= 0:
                    free += 1  # (the benchmark's capacity never overflows)
                for d in range(2):
                    slots[cn, free, d] = slots[ci, si, d] + slots[ci, si, 2 + d] * (
                        t - slots[ci, si, 4]
                    )
                slots[cn, free, axis] = (new + (move < 0)) * a
                slots[cn, free, 2:4] = slots[ci, si, 2:4]
                slots[cn, free, 4] = t
                members[ci, si] = -1
                members[cn, free] = i
                cell[i], slot[i] = cn, free
                predict(i, t, *arrays)

    p, ev = state.particles, state.events
    host = [np.array(x[0]) for x in (p.slots, p.members, p.cell, p.slot, p.count, ev.time,
            ev.kind, ev.partner, ev.partner_count, ev.block_min, ev.block_arg)]  # fmt: skip
    warm = [x.copy() for x in host]
    run(*warm)  # compile (and a first pass over the same interval)
    chunks = []
    for _ in range(repeats):  # the same interval from the same state
        arrays = [x.copy() for x in host]
        t0 = time.perf_counter()
        n_coll, n_ev = run(*arrays)
        wall = time.perf_counter() - t0
        chunks.append(dict(collisions=int(n_coll), events=int(n_ev), wall_s=wall))
    return dict(median_chunk(chunks), overflow=0)


def child(kind, replicas, n_sigma2, samples, repeats):
    out = (
        numba_worker(n_sigma2, samples, repeats)
        if kind == "reference"
        else worker(kind, replicas, n_sigma2, samples, repeats)
    )
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(out))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100, help="sampling intervals (τ/10 each)")
    ap.add_argument("--replicas", type=int, nargs="+", default=[1, 64])
    ap.add_argument("--densities", type=float, nargs="+", default=[0.1, 0.4])
    ap.add_argument("--repeats", type=int, default=3, help="timed chunks of the numba rows")
    ap.add_argument("--child", nargs=5, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        k, r, n, s, m = args.child
        return child(k, int(r), float(n), int(s), int(m))
    print(f"event-driven MD, N = {N} gas disks + {N0} tracers, alpha = {ALPHA}, lambda = {LAM}")

    cores = os.cpu_count() or 1

    def spawn(kind, r, n, devices=1):
        cmd = [sys.executable, __file__, "--child", kind, str(r), str(n), str(args.samples),
               str(args.repeats)]  # fmt: skip
        env = {**os.environ, "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}"}
        out = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
        return json.loads(out.stdout)

    for n in args.densities:
        base = None
        runs = [("reference", 1, 1)]
        runs += [(engine, r, 1) for engine in ("numba", "jax") for r in sorted(args.replicas)]
        runs += [("jax", max(args.replicas), cores)] if cores > 1 else []
        runs += [("gravity", r, 1) for r in sorted(args.replicas)]
        numba_rate = {}
        for kind, r, devices in runs:
            out = spawn(kind, r, n, devices)
            rate, ev = out["collisions"] / out["wall_s"], out["events"] / out["wall_s"]
            base = base or rate
            name = "numba reference" if kind == "reference" else f"{kind} engine, {r:>3} replica(s)"
            name = f"numba engine in gravity G = {gravity_for(n):.3g}, {r:>3} replica(s)" if (
                kind == "gravity") else name  # fmt: skip
            name += f" on {devices} host devices" if devices > 1 else ""
            numba_rate.update({r: rate} if kind == "numba" else {})
            versus = f", {rate / numba_rate[r]:.2f}x periodic" if kind == "gravity" else ""
            print(
                f"n sigma^2 = {n:g}, {name}: {rate:>10,.0f} collisions/s ({ev:,.0f} events/s; "
                f"{out['collisions']:,} collisions in {out['wall_s']:.2f} s), "
                f"{rate / base:.2f}x reference{versus}, peak RSS {out['peak_rss_mb']:.0f} MB, "
                f"cell overflows {out['overflow']}"
            )
    print("aim (issue 13): numba engine >= 1.5e6 collisions/s at n sigma^2 = 0.1, 64 replicas")
    print("aim (issue 27): in gravity >= 0.8x the periodic rate at the same N and density")


if __name__ == "__main__":
    main()
