"""The MD's JAX engine: one ``vmap``-ped event per replica per iteration of a
``lax.while_loop`` whose condition is unbatched (replicas already past the sampling time do a
no-op event), so the loop never copies whole states. Traceable: for ``jit``/``vmap`` over
parameter points and for accelerators.

An event is four named pieces, each with its counterpart in :mod:`.numba_engine`:
:func:`next_event` (the earliest prediction), :func:`collision` (the pair's new velocities,
``_collide`` there), :func:`crossing` (a wall crossing's new cell and slot, ``_cross`` there)
and :func:`predict` (re-prediction of the particles involved, ``_predict``); :func:`_event`
only combines them into one write per array.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ...collisions import collide_tracer
from ..driver import COMPILER_OPTIONS, compiled_chunks, lockstep
from .state import (
    _DX,
    _DY,
    COLLISION,
    Config,
    Model,
    Particles,
    State,
    cloud_centres,
    per_particle,
)


def _safe(x):
    return jnp.where(x == 0, 1.0, x)


def _times(rows, t):
    """Positions of slot rows (..., 5) at time t."""
    return rows[..., :2] + rows[..., 2:4] * (t - rows[..., 4:5])


def predict(p: Particles, m: Model, config: Config, k, t):
    """Earliest event of particle ``k`` from time ``t``: (time, kind, partner, partner's
    counter). Pair k–j at contact distance σ_kj with d = r_j − r_k (nearest image) and
    u = v_j − v_k meet at t + δ, δ = (d² − σ²)/(−d·u + √((d·u)² − u²(d² − σ²))) if d·u < 0 and
    the root is real; an approaching pair already inside contact (round-off) meets at once.
    The 3 × 3 cells around k are read as 9 contiguous blocks of slots."""
    G, N, L = config.grid, config.particles, m.box
    c = p.cell[k]
    cx, cy = c % G, c // G
    nbr = (cx + _DX) % G + G * ((cy + _DY) % G)
    cand = p.members[nbr].reshape(-1)
    x, y, vx, vy, t_ref = p.slots[nbr].reshape(-1, 5).T
    xk, yk, vxk, vyk, t_k = p.slots[c, jnp.minimum(p.slot[k], config.capacity - 1)]
    xk, yk = xk + vxk * (t - t_k), yk + vyk * (t - t_k)
    # component by component: XLA's CPU reductions over an axis of length 2 are loops
    dx, dy = x + vx * (t - t_ref) - xk, y + vy * (t - t_ref) - yk
    dx, dy = dx - L * jnp.round(dx / L), dy - L * jnp.round(dy / L)
    ux, uy = vx - vxk, vy - vyk
    du, d2, u2 = dx * ux + dy * uy, dx * dx + dy * dy, ux * ux + uy * uy
    tk, tj = k >= N, cand >= N  # tracers?
    sig = jnp.where(tk & tj, m.contact[2], jnp.where(tk | tj, m.contact[1], m.contact[0]))
    c2 = d2 - sig * sig
    disc = du * du - u2 * c2
    hit = (cand >= 0) & (cand != k) & (du < 0) & (disc > 0)
    dt = c2 / jnp.where(hit, -du + jnp.sqrt(jnp.where(hit, disc, 0.0)), 1.0)
    dt = jnp.where(hit, jnp.maximum(dt, 0.0), jnp.inf)
    n = jnp.argmin(dt)
    # walls of the own cell (position in the cell in [0, a])
    wall = [
        jnp.where(v > 0, (m.cell - q) / _safe(v), jnp.where(v < 0, -q / _safe(v), jnp.inf))
        for q, v in ((xk - cx * m.cell, vxk), (yk - cy * m.cell, vyk))
    ]
    times = jnp.stack([dt[n], *jnp.maximum(jnp.stack(wall), 0.0)])
    kind = jnp.argmin(times).astype(jnp.int32)
    partner = jnp.where(kind == COLLISION, cand[n], -1)
    return t + times[kind], kind, partner, p.count[jnp.maximum(cand[n], 0)]


class Event(NamedTuple):
    """The earliest event and the one read of its particles' slot rows."""

    t: jax.Array
    i: jax.Array
    kind: jax.Array  # COLLISION, CROSS_X or CROSS_Y
    j: jax.Array  # the predicted partner (0 for a crossing)
    collide: jax.Array  # a collision whose partner has not collided since the prediction
    cross: jax.Array  # a crossing of a wall of i's cell
    stale: jax.Array  # a collision made stale by the partner
    cells: jax.Array  # (2,) cells of i and j
    slots: jax.Array  # (2,) their slots
    rows: jax.Array  # (2, 5) their slot rows


def next_event(s: State, config: Config, t_stop) -> Event:
    """The earliest predicted event, active if it comes before ``t_stop``."""
    p, ev = s.particles, s.events
    b = jnp.argmin(ev.block_min)
    t, i = ev.block_min[b], ev.block_arg[b]
    active = t < t_stop
    j = jnp.maximum(ev.partner[i], 0)
    is_pair = ev.kind[i] == COLLISION
    fresh_pair = p.count[j] == ev.partner_count[i]
    pair = jnp.stack([i, j])
    cells, slots = p.cell[pair], jnp.minimum(p.slot[pair], config.capacity - 1)
    rows = p.slots[cells, slots]  # the one read of the slot data (see _event's writes)
    return Event(t, i, ev.kind[i], j, active & is_pair & fresh_pair, active & ~is_pair,
                 active & is_pair & ~fresh_pair, cells, slots, rows)  # fmt: skip


def collision(e: Event, m: Model, config: Config):
    """The pair i–j at contact at time t: positions, new velocities (Eqs. 1.1–1.2,
    2.2.1bis–2.2.2bis), pair kind (gas–gas 0, tracer–gas 1, tracer–tracer 2) and the virial
    r_ij·Δp_i (r_ij = −d)."""
    N = config.particles
    ri, rj = _times(e.rows, e.t)
    vi, vj = e.rows[:, 2:4]
    d = rj - ri
    d = d - m.box * jnp.round(d / m.box)
    sigma = d / _safe(jnp.sqrt(jnp.sum(d * d)))
    kind = (e.i >= N).astype(jnp.int32) + (e.j >= N).astype(jnp.int32)
    mi = jnp.where(e.i >= N, m.mass_ratio, 1.0)
    mj = jnp.where(e.j >= N, m.mass_ratio, 1.0)
    wi, wj = collide_tracer(
        vi, vj, sigma, m.alpha_pair[kind], m.delta_pair[kind], mj / (mi + mj), mi / (mi + mj)
    )
    return ri, rj, wi, wj, kind, mi * jnp.sum(d * (vi - wi))


def crossing(e: Event, p: Particles, m: Model, config: Config):
    """Particle i crosses a wall of its cell (``axis`` 0: x, 1: y), wrapping around the box:
    its position on the wall, new cell, free slot there (``has_free``: else an overflow),
    the axis and the wrap (±1 on leaving the box)."""
    G = config.grid
    axis = jnp.clip(e.kind - 1, 0, 1)
    ri = _times(e.rows[0], e.t)
    vi = e.rows[0, 2:4]
    cxy = jnp.stack([e.cells[0] % G, e.cells[0] // G])
    move = jnp.where(vi[axis] > 0, 1, -1)
    raw = cxy[axis] + move
    wrap = (raw >= G).astype(jnp.int32) - (raw < 0).astype(jnp.int32)
    new = raw - G * wrap
    cxy = cxy.at[axis].set(new)
    c_new = cxy[0] + G * cxy[1]
    row = p.members[c_new]
    free = jnp.argmax(row < 0).astype(jnp.int32)
    r_wall = ri.at[axis].set((new + (move < 0)).astype(ri.dtype) * m.cell)
    return r_wall, c_new, free, row[free] < 0, axis, wrap


def _event(s: State, config: Config, t_stop) -> State:
    """Process the earliest event if it comes before ``t_stop`` (else nothing changes)."""
    m, p, ev = s.model, s.particles, s.events
    P, G, C = config.total, config.grid, config.capacity
    e = next_event(s, config, t_stop)
    active, collide, cross = e.t < t_stop, e.collide, e.cross
    ri, rj, wi, wj, kind_ij, virial = collision(e, m, config)
    r_wall, c_new, free, has_free, axis, wrap = crossing(e, p, m, config)
    # New slot rows: i (collided, or moved to its new cell) and j (collided). Each write
    # depends on a read of the array it updates (t ≥ t_ref, free ≥ 0 always), so XLA orders
    # the reads first and updates in place; otherwise it copies the array every event.
    vi = e.rows[0, 2:4]
    new_rows = jnp.stack(
        [
            jnp.concatenate([jnp.where(cross, r_wall, ri), jnp.where(collide, wi, vi),
                             jnp.maximum(e.t, e.rows[0, 4:])]),
            jnp.concatenate([rj, wj, jnp.maximum(e.t, e.rows[1, 4:])]),
        ]
    )  # fmt: skip
    moved = cross & has_free
    out_cell = jnp.stack(
        [
            jnp.where(collide, e.cells[0], jnp.where(moved, c_new, G * G)),
            jnp.where(collide, e.cells[1], G * G),
        ]
    )
    out_slot = jnp.stack([jnp.where(cross, free, e.slots[0]), e.slots[1]])
    ci = jnp.where(cross, e.i, P)  # an index P, or G*G, is out of bounds: the write is dropped
    pair = jnp.stack([e.i, e.j])
    p1 = Particles(
        slots=p.slots.at[out_cell, out_slot].set(new_rows, mode="drop"),
        members=p.members.at[jnp.where(cross & (free >= 0), e.cells[0], G * G), e.slots[0]]
        .set(-1, mode="drop")
        .at[jnp.where(moved, c_new, G * G), free]
        .set(e.i, mode="drop"),
        cell=p.cell.at[ci].set(c_new, mode="drop"),
        slot=p.slot.at[ci].set(jnp.where(has_free & (e.slots[0] >= 0), free, C), mode="drop"),
        image=p.image.at[ci, axis].add(wrap, mode="drop"),
        count=p.count.at[jnp.where(collide, pair, P)].add(1, mode="drop"),
    )
    events = _repredict(ev, p1, m, config, e, active)
    one = lambda c: c.astype(jnp.int32)  # noqa: E731
    ta = s.tally
    tally = dataclasses.replace(
        ta,
        collisions_gg=ta.collisions_gg + one(collide & (kind_ij == 0)),
        collisions_tg=ta.collisions_tg + one(collide & (kind_ij == 1)),
        collisions_tt=ta.collisions_tt + one(collide & (kind_ij == 2)),
        crossings=ta.crossings + one(cross),
        stale=ta.stale + one(e.stale),
        virial=ta.virial + jnp.where(collide, virial, 0.0),
    )
    health = dataclasses.replace(s.health, overflow=s.health.overflow + one(cross & ~has_free))
    return dataclasses.replace(s, particles=p1, events=events, tally=tally, health=health,
                               clock=jnp.where(active, e.t, s.clock))  # fmt: skip


def _repredict(ev, p1: Particles, m: Model, config: Config, e: Event, active):
    """The new predictions of i (and of j after a collision) and their blocks' minima."""
    k2 = jnp.where(e.collide, e.j, e.i)
    t_ev, kind_ev, partner, pcount = jax.vmap(lambda k: predict(p1, m, config, k, e.t))(
        jnp.stack([e.i, k2])
    )
    nb = config.blocks * config.block
    w = jnp.stack([jnp.where(active, e.i, nb), jnp.where(e.collide, e.j, nb)])
    ev_time = ev.time.at[w].set(t_ev, mode="drop")
    block_min, block_arg = ev.block_min, ev.block_arg
    for k in (e.i, k2):
        bk = k // config.block
        seg = jax.lax.dynamic_slice(ev_time, (bk * config.block,), (config.block,))
        a = jnp.argmin(seg)
        bw = jnp.where(active, bk, config.blocks)
        block_min = block_min.at[bw].set(seg[a], mode="drop")
        block_arg = block_arg.at[bw].set((bk * config.block + a).astype(jnp.int32), mode="drop")
    return type(ev)(
        time=ev_time,
        kind=ev.kind.at[w].set(kind_ev, mode="drop"),
        partner=ev.partner.at[w].set(partner, mode="drop"),
        partner_count=ev.partner_count.at[w].set(pcount, mode="drop"),
        block_min=block_min,
        block_arg=block_arg,
    )


def step(s: State, config: Config) -> State:
    """Process the next event of one (unbatched) replica."""
    return _event(s, config, jnp.inf)


def observe(s: State, config: Config, t) -> State:
    """Sample the observables at time ``t`` (the JAX engine's side of :func:`record`)."""
    N = config.particles
    r, v, t_ref = per_particle(s)
    r_now = r + v * (t - t_ref)[:, None]
    rt = r_now[N:] + s.model.box * s.particles.image[N:]
    v2 = v[:, 0] ** 2 + v[:, 1] ** 2
    means = jnp.stack([jnp.mean(v2[:N]), jnp.mean(v2[:N] ** 2), jnp.mean(v2[N:])])
    histogram = jnp.stack([profile(r_now, v2, ids, s.model.box, config)
                           for ids in cloud_centres(config)])  # fmt: skip
    return record(s, config, jnp.concatenate([rt, v[N:]], axis=1), means, histogram)


def profile(r, v2, centres, box, config: Config):
    """(2: counts, Σ v², cloud_bins): the gas particles (ids < N, not a centre itself) around
    the particles ``centres``, by distance bin ⌊|r_j − r_c|/w⌋ (minimum image) below
    cloud_bins, summed over the centres; ``r`` (P, 2) positions at one time, ``v2`` (P,)."""
    gas = jnp.arange(config.particles)
    d = r[: config.particles][None] - r[centres][:, None]
    d = d - box * jnp.round(d / box)
    k = jnp.floor(jnp.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2) / config.cloud_width).astype(int)
    keep = (k < config.cloud_bins) & (gas[None] != jnp.asarray(centres)[:, None])
    k = jnp.where(keep, k, config.cloud_bins)  # the bin past the last one is dropped
    weights = jnp.stack([jnp.ones_like(d[..., 0]), jnp.broadcast_to(v2[:config.particles],
                                                                     k.shape)])  # fmt: skip
    out = (
        jnp.zeros((2, config.cloud_bins + 1), r.dtype).at[:, k.ravel()].add(weights.reshape(2, -1))
    )
    return out[:, :-1]


def record(s: State, config: Config, tracers, means, histogram) -> State:
    """Add one sample to the MSD, the VACF, the running sums and the radial profiles (both
    engines): the tracers' unwrapped positions and velocities ``tracers`` (N0, 4), ``means`` =
    (⟨v²⟩, ⟨v⁴⟩ of the gas, ⟨v²⟩ of the tracers) and the :func:`profile` of each kind of
    centre ``histogram`` (2, 2, cloud_bins) (used at time origins only)."""
    return dataclasses.replace(
        s,
        msd=s.msd.record(s.tick, tracers[:, :2], config),
        vacf=s.vacf.record(s.tick, tracers[:, 2:], config),
        tick=s.tick + 1,
        sums=s.sums.record(means, s.model.mass_ratio, config.particles, config.tracers),
        cloud=s.cloud.record(s.tick, histogram, config),
    )


def sync(s: State, t) -> State:
    """Move every particle to time ``t`` and make ``t`` the new zero of the clock."""
    rows = s.particles.slots
    slots = jnp.concatenate([_times(rows, t), rows[..., 2:4], jnp.zeros_like(rows[..., 4:])], -1)
    ev = s.events
    return dataclasses.replace(
        s,
        particles=dataclasses.replace(s.particles, slots=slots),
        events=dataclasses.replace(ev, time=ev.time - t, block_min=ev.block_min - t),
        clock=s.clock - t,
        time=s.time + t,
    )


def _advance_flat(flat: State, config: Config, n_samples) -> State:
    """:func:`advance` on states with one batch axis, on one device."""
    event = jax.vmap(lambda x, ts: _event(x, config, ts))
    sample = jax.vmap(lambda x, ts: observe(x, config, ts))

    def interval(k, x):
        t_stop = (k + 1) * x.model.dt_sample

        def pending(c):
            due = jnp.min(c[0].events.block_min, axis=-1) < t_stop
            return jnp.any(due) & (c[1] < config.max_events)

        x, _ = jax.lax.while_loop(pending, lambda c: (event(c[0], t_stop), c[1] + 1), (x, 0))
        late = jnp.min(x.events.block_min, axis=-1) < t_stop
        health = dataclasses.replace(x.health, stalls=x.health.stalls + late.astype(jnp.int32))
        return sample(dataclasses.replace(x, health=health), t_stop)

    flat = jax.lax.fori_loop(0, n_samples, interval, flat)
    return jax.vmap(lambda x: sync(x, n_samples * x.model.dt_sample))(flat)


def advance(s: State, config: Config, n_samples) -> State:
    """Run ``n_samples`` sampling intervals (static or traced; states with any leading batch
    axes: replicas, parameter points), then synchronise the clocks. Each interval processes
    every event before its end, then samples the observables; the batch runs in lockstep
    (``vmap``), split over the local devices (:func:`jaxgran.sim.driver.lockstep`)."""
    run = functools.partial(_advance_flat, config=config, n_samples=n_samples)
    return lockstep(run, s, s.clock.shape)


_advance_jit = jax.jit(advance, static_argnums=1, compiler_options=COMPILER_OPTIONS)


def chunked(config: Config):
    """``advance(s, n)`` for the driver: one compiled program for every chunk length."""
    return compiled_chunks(_advance_jit, config)
