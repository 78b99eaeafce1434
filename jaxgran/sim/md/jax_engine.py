"""The MD's JAX engine: one ``vmap``-ped event per replica per iteration of a
``lax.while_loop`` whose condition is unbatched (replicas already past the sampling time do a
no-op event), so the loop never copies whole states. Traceable: for ``jit``/``vmap`` over
parameter points and for accelerators.

An event is four named pieces, each with its counterpart in :mod:`.numba_engine`:
:func:`next_event` (the earliest prediction), :func:`collision` (the pair's new velocities,
``_collide`` there), :func:`crossing` (a wall crossing's new cell and slot, ``_cross`` there)
and :func:`.kernels.predict` (re-prediction of the particles involved, ``_predict``);
:func:`_event` only combines them into one write per array. The flight between events is
:mod:`.geometry`'s, the prediction and the recording of samples :mod:`.kernels`' (both shared
with the numba engine).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ...collisions import collide_tracer
from ..driver import COMPILER_OPTIONS, compiled_chunks, lockstep
from .geometry import cell_step, drift, image
from .kernels import COLLISION, predict, profile, record
from .state import Config, Model, Particles, State, cloud_centres, per_particle

__all__ = ["advance", "chunked", "collision", "crossing", "next_event", "observe",
           "periodic_only", "predict", "profile", "record", "step", "sync"]  # fmt: skip


def _times(rows, t):
    """Positions of slot rows (..., 5) at time t."""
    return drift(rows[..., :2], rows[..., 2:4], t - rows[..., 4:5])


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
    d = image(rj - ri, m.box)
    norm = jnp.sqrt(jnp.sum(d * d))
    sigma = d / jnp.where(norm == 0, 1.0, norm)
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
    new, wrap = cell_step(cxy[axis], move, G)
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
        image=p.image.at[ci, axis].add(wrap.astype(p.image.dtype), mode="drop"),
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


def periodic_only(config: Config):
    """Refuse (``ValueError``) a config with walls, at trace time: this engine runs the
    periodic box only. It is the reference of the "same events" contract there, and gravity
    with walls (a fourth kind of event, speeds that change in flight) lives in
    :mod:`.numba_engine` alone, so that this loop, and its compiled program, stay those that
    the periodic runs were checked with."""
    if config.walls:
        raise ValueError(
            "the JAX engine runs the periodic box only: gravity and walls need engine='numba'"
        )


def step(s: State, config: Config) -> State:
    """Process the next event of one (unbatched) replica."""
    periodic_only(config)
    return _event(s, config, jnp.inf)


def observe(s: State, config: Config, t) -> State:
    """Sample the observables at time ``t`` (the JAX engine's side of :func:`record`)."""
    N = config.particles
    r, v, t_ref = per_particle(s)
    r_now = drift(r, v, (t - t_ref)[:, None])
    rt = r_now[N:] + s.model.box * s.particles.image[N:]
    v2 = v[:, 0] ** 2 + v[:, 1] ** 2
    means = jnp.stack([jnp.mean(v2[:N]), jnp.mean(v2[:N] ** 2), jnp.mean(v2[N:])])
    histogram = jnp.stack([profile(r_now, v2, ids, s.model.box, config)
                           for ids in cloud_centres(config)])  # fmt: skip
    return record(s, config, jnp.concatenate([rt, v[N:]], axis=1), means, histogram)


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
    (``vmap``), split over the local devices (:func:`jaxgran.sim.driver.lockstep`). The
    periodic box only (:func:`periodic_only`)."""
    periodic_only(config)
    run = functools.partial(_advance_flat, config=config, n_samples=n_samples)
    return lockstep(run, s, s.clock.shape)


_advance_jit = jax.jit(advance, static_argnums=1, compiler_options=COMPILER_OPTIONS)


def chunked(config: Config):
    """``advance(s, n)`` for the driver: one compiled program for every chunk length."""
    periodic_only(config)
    return compiled_chunks(_advance_jit, config)
