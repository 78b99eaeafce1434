"""The MD's event loop compiled with numba (``engine="numba"``, the default on a CPU).

The algorithm of :mod:`.jax_engine` on the same state arrays, piece by piece (the pieces of
an event are in :mod:`.numba_events`): ``_event`` is ``next_event``, ``_collide`` is
``collision`` with its writes, ``_cross`` is ``crossing`` with its writes, ``_predict`` and
``_climb`` are ``predict`` and ``_repredict``. The package
docstring states the contract the two keep (the same events), which a test checks. Same state
arrays: the cell slots, one earliest event per particle (a collision, made stale by the
partner's collision counter, or the crossing of a cell wall), the same floating-point
operations and tie-breaking (first minimum), so both engines process the same events in the
same order and reach the same particle states to round-off. Each replica runs its events one
after the other, the replicas in parallel threads (``prange``). What makes it faster than the
JAX loop, beyond running one event at a time without padding:

- a loop reads only the occupied slots of a cell (``used``: the slots up to its last member);
- the earliest event comes from a tournament tree over the particles, not block minima;
- each particle also keeps its earliest predicted collision (``col_*``), so after a crossing
  only the 3 cells that enter its 3 × 3 block are searched (the particles of the other 6 that
  have changed their motion since have predicted again themselves). The stored events may
  then differ from the JAX loop's (a kept prediction can have gone stale), never the events
  processed. A call starts from the state's events: a particle whose event is a collision
  keeps it as its earliest collision, the others search all 9 cells at their next crossing;
- after a collision of two particles in the same cell, one pass over the 9 cells predicts
  both (the slots are read once, in the order of each one's own search);
- the nearest image is a comparison (|dx| ≤ L always, so it equals dx − L·rint(dx/L));
- the pieces of an event are inlined into one loop without reference counting, and the choices
  that are random (which slot holds the earliest partner, which child of a tree node wins) are
  selects, not branches.

At the end of each sampling interval the loop records what the observables need: the tracers'
unwrapped positions and velocities, the means ⟨v²⟩, ⟨v⁴⟩ (gas) and ⟨v²⟩ (tracers) (sums that the
collisions keep up to date, summed afresh at the start of each call) and, at time origins, the
radial profiles (:func:`.kernels.profile`), which :func:`.kernels.record` adds to the MSD,
the VACF, the running sums and the profiles (in JAX, for both engines); after the last
interval it synchronises the clocks as :func:`.jax_engine.sync` does.

One difference, for invalid runs only: a cell overflow stops its replica (counted in
``overflow``; ``md.run`` then raises), where the JAX loop goes on with the particle lost.

Between walls in gravity (``Config.walls``, which only this engine runs: see
:func:`.jax_engine.periodic_only`) the same loop takes the other branch of each piece, the
same for every particle of a run (so always predicted): flights in y are parabolas, the
crossings in y and the hits of the walls quadratics (:mod:`.geometry`), a hit of a wall is a
fourth kind of event (``_bounce``), the y separation is not imaged. Speeds change in flight,
so the means are summed afresh at each sample, and each sample also adds its histogram in y
(``_column``) to the profiles (:class:`.state.Column`). Without a JAX loop to check it event
for event, ``tests/test_gravity.py`` checks it against closed forms and conserved energy.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numba
import numpy as np

from .. import numba_views
from ..driver import flatten_batch, unflatten_batch
from .kernels import neighbours, record
from .numba_events import (
    _HEALTH,
    _SCALARS,
    _TALLY,
    CLOCK,
    DONE,
    OVERFLOW,
    OVERFLOWS,
    STALLS,
    SUM_V2,
    SUM_V2_TRACERS,
    SUM_V4,
    UNKNOWN,
    VIEWS,
    VIRIAL,
    Geometry,
    Replica,
    _blocks,
    _build_tree,
    _drift,
    _event,
    _fall,
    _fall_speed,
    _image,
    _jit,
    _moments,
    _motion,
    _row,
)  # fmt: skip
from .state import Config, State, cloud_centres


@_jit
def _record(s, g, t, rt, means):
    """The tracers' unwrapped positions and velocities ``rt`` (N0, 4) and ⟨v²⟩ (gas), ⟨v⁴⟩ (gas),
    ⟨v²⟩ (tracers) at time t (from the running sums; between walls, in gravity, where speeds
    change between events, from those :func:`_column` has just summed afresh at t)."""
    C, N, N0, slots = s.members.shape[1], g.N, rt.shape[0], s.slots
    if g.walls:
        for p in range(N, N + N0):
            _, x, y, vx, vy = _motion(s, g, p, t)
            rt[p - N, 0], rt[p - N, 1] = x + g.L * s.image[p, 0], y
            rt[p - N, 2], rt[p - N, 3] = vx, vy
    else:
        for p in range(N, N + N0):
            c, sp = s.cell[p], min(s.slot[p], C - 1)
            for d in range(2):
                r = _drift(slots[c, sp, d], slots[c, sp, 2 + d], t - slots[c, sp, 4])
                rt[p - N, d] = r + g.L * s.image[p, d]
                rt[p - N, 2 + d] = slots[c, sp, 2 + d]
    sums = s.scalars
    means[0], means[1], means[2] = sums[SUM_V2] / N, sums[SUM_V4] / N, sums[SUM_V2_TRACERS] / N0


@_jit
def _sums(s, g, t):
    """The running sums of :func:`_moments`, summed afresh (at time t)."""
    C, slots = s.members.shape[1], s.slots
    s.scalars[SUM_V2] = s.scalars[SUM_V4] = s.scalars[SUM_V2_TRACERS] = 0.0
    for p in range(s.cell.shape[0]):
        c, sp = s.cell[p], min(s.slot[p], C - 1)
        vy = slots[c, sp, 3]
        if g.walls:
            vy = _fall_speed(vy, t - slots[c, sp, 4], g.grav)
        v2 = slots[c, sp, 2] ** 2 + vy**2
        _moments(s, g, p, v2, 0.0)


@_jit
def _profile(s, g, t, centres, width, out):
    """:func:`.kernels.profile` of the particles ``centres`` at time t into ``out``, from
    the cells within reach of the last bin only (all cells, each once, if they span the box)."""
    G, Gy, slots, bins = g.G, g.Gy, s.slots, out.shape[1]
    # a particle may stray a little out of its cell
    reach = int(np.ceil(bins * width / min(g.a, g.ay))) + 1
    span, span_y = min(2 * reach + 1, G), min(2 * reach + 1, Gy)
    for c in centres:
        cc, xc, yc, _, _ = _motion(s, g, c, t)
        x0 = cc % G - (reach if span < G else 0)
        y0 = cc // G - (reach if span_y < Gy else 0)
        for ey in range(span_y):
            for ex in range(span):
                nc = (x0 + ex) % G + G * ((y0 + ey) % Gy)
                for m in range(s.used[nc]):
                    j = s.members[nc, m]
                    if j < 0 or j >= g.N or j == c:
                        continue
                    tr, vy = t - slots[nc, m, 4], slots[nc, m, 3]
                    dx = _image(_drift(slots[nc, m, 0], slots[nc, m, 2], tr) - xc, g.L)
                    if g.walls:
                        dy = _fall(slots[nc, m, 1], vy, tr, g.grav) - yc
                        vy = _fall_speed(vy, tr, g.grav)
                    else:
                        dy = _image(_drift(slots[nc, m, 1], vy, tr) - yc, g.L)
                    k = int(np.floor(np.sqrt(dx * dx + dy * dy) / width))
                    if k < bins:
                        out[0, k] += 1.0
                        out[1, k] += slots[nc, m, 2] ** 2 + vy**2


@_jit
def _column(s, g, t, out):
    """Between walls, at time t: the histogram in y into ``out`` (5, bins: gas and tracer
    counts, their Σ v², the gas's Σ v⁴, :data:`.state.COLUMN_FIELDS`; bins of height H/bins)
    and the running sums of :func:`_moments` afresh (speeds change in flight), in one pass
    over the occupied slots in memory order."""
    slots, bins, grav = s.slots, out.shape[1], g.grav
    s.scalars[SUM_V2] = s.scalars[SUM_V4] = s.scalars[SUM_V2_TRACERS] = 0.0
    for c in range(slots.shape[0]):
        for m in range(s.used[c]):
            p = s.members[c, m]
            if p < 0:
                continue
            dt, vy = t - slots[c, m, 4], slots[c, m, 3]
            y = _fall(slots[c, m, 1], vy, dt, grav)
            vx, vy = slots[c, m, 2], _fall_speed(vy, dt, grav)
            b = min(max(int(y / g.H * bins), 0), bins - 1)
            v2 = vx * vx + vy * vy
            _moments(s, g, p, v2, 0.0)
            if p < g.N:
                out[0, b] += 1.0
                out[2, b] += v2
                out[4, b] += v2 * v2
            else:
                out[1, b] += 1.0
                out[3, b] += v2


@_jit
def _sync(s, g, t):
    """:func:`.jax_engine.sync`: every slot moved to time t, t the new zero of the clocks."""
    slots = s.slots
    for c in range(slots.shape[0]):
        for m in range(slots.shape[1]):
            dt = t - slots[c, m, 4]
            if g.walls:
                y, vy = slots[c, m, 1], slots[c, m, 3]
                slots[c, m, 0] = _drift(slots[c, m, 0], slots[c, m, 2], dt)
                slots[c, m, 1], slots[c, m, 3] = (
                    _fall(y, vy, dt, g.grav),
                    _fall_speed(vy, dt, g.grav),
                )
            else:
                for d in range(2):
                    slots[c, m, d] = _drift(slots[c, m, d], slots[c, m, 2 + d], dt)
            slots[c, m, 4] = 0.0
    for k in range(s.ev_time.shape[0]):
        s.ev_time[k] -= t
    for b in range(s.ev_block_min.shape[0]):
        s.ev_block_min[b] -= t
    s.scalars[CLOCK] -= t


@_jit
def _replica(s, g, dt_sample, max_events, rt, means, cloud, column, origins, centres, width):
    """Every sampling interval of one replica, the profiles at the samples that start a time
    origin (``origins``); ``tally`` also counts overflows and stalls."""
    for c in range(s.members.shape[0]):  # the slots of each cell up to its last member
        for m in range(s.members.shape[1]):
            if s.members[c, m] >= 0:
                s.used[c] = m + 1
    # the state's events are valid predictions (md.init and both engines keep them): a
    # particle's earliest collision is known where it is its event
    for k in range(s.cell.shape[0]):
        collides = s.ev_kind[k] == 0
        s.col_time[k] = s.ev_time[k] if collides else np.inf
        s.col_partner[k] = s.ev_partner[k] if collides else UNKNOWN
        s.col_count[k] = s.ev_partner_count[k]
    _build_tree(s)
    _sums(s, g, s.scalars[CLOCK])
    for k in range(rt.shape[0]):
        t_stop = (k + 1) * dt_sample
        for _ in range(max_events):
            status = DONE if s.tally[OVERFLOWS] else _event(s, g, t_stop)
            if status == DONE:
                break
            s.tally[OVERFLOWS] += status == OVERFLOW
        if s.tree_t[1] < t_stop and not s.tally[OVERFLOWS]:
            s.tally[STALLS] += 1  # stall: max_events reached
        if g.walls:
            _column(s, g, t_stop, column[k])
        _record(s, g, t_stop, rt[k], means[k])
        if origins[k]:
            _profile(s, g, t_stop, centres[0], width, cloud[k, 0])
            _profile(s, g, t_stop, centres[1], width, cloud[k, 1])
    _blocks(s)
    _sync(s, g, rt.shape[0] * dt_sample)


@numba.njit(cache=True, parallel=True, error_model="numpy")
def _replicas(a, N, G, box, cell, Gy, height, cell_y, nbr, contact, alphas, deltas, mass_ratio,
              walls, gravity, dt_sample, max_events, rt, means, cloud, column, origins, centres,
              width):  # fmt: skip
    """:func:`_replica` for each replica of the batch ``a`` (a :class:`Replica` of arrays with a
    leading replica axis), in parallel threads."""
    for r in numba.prange(a.slots.shape[0]):
        g = Geometry(N, G, box[r], cell[r], Gy, height[r], cell_y[r], nbr, contact[r], alphas[r],
                     deltas[r], mass_ratio[r], walls, gravity[r])  # fmt: skip
        _replica(_row(a, r), g, dt_sample[r], max_events, rt[r], means[r], cloud[r], column[r],
                 origins[r], centres, width)  # fmt: skip


def _run(s, config, n_samples):
    """Run ``n_samples`` sampling intervals of the flat batch of states ``s`` (NumPy arrays with
    one leading replica axis), updating its particle and event arrays in place and synchronising
    their clocks. Returns the new tallies (``tally``, ``health`` fields, ``clock``) and the
    records: rt (R, n_samples, N0, 4: positions, velocities), means (R, n_samples, 3), the
    profiles (R, n_samples, 2, 2, cloud_bins; zero between time origins), the histograms in y
    (R, n_samples, 5, column_bins; between walls, else None)."""
    R, m, P = s.clock.shape[0], s.model, s.particles.cell.shape[1]
    dtype = s.particles.slots.dtype
    tree = 2 ** int(np.ceil(np.log2(s.events.time.shape[1])))
    counts = [getattr(s.tally, f) for f in _TALLY] + [getattr(s.health, f) for f in _HEALTH]
    tally = np.stack(counts, axis=-1).astype(np.int64)
    state = {"virial": s.tally.virial, "clock": s.clock}
    scalars = np.stack([state.get(f, np.zeros_like(s.clock)) for f in _SCALARS], axis=-1)
    work = Replica(
        **{f: numba_views.field(s, path) for f, path in VIEWS.items()},
        used=np.zeros(s.particles.members.shape[:2], np.int64),
        tree_t=np.empty((R, 2 * tree), dtype),
        tree_b=np.zeros((R, 2 * tree), np.int64),
        col_time=np.empty((R, P), dtype),
        col_partner=np.empty((R, P), np.int64),
        col_count=np.zeros((R, P), s.particles.count.dtype),
        tally=tally,
        scalars=scalars,
    )
    rt = np.zeros((R, n_samples, config.tracers, 4), dtype)
    means = np.zeros((R, n_samples, 3), dtype)
    cloud = np.zeros((R, n_samples, 2, 2, config.cloud_bins), dtype)
    column = np.zeros((R, n_samples, 5, config.column_bins), dtype)
    origins = config.is_origin(s.tick.astype(np.int64)[:, None] + np.arange(n_samples))
    _replicas(work, config.particles, config.grid, m.box, m.cell, config.grid_y, m.height,
              m.cell_y, neighbours(config.grid, config.grid_y), m.contact, m.alpha_pair,
              m.delta_pair, m.mass_ratio, config.walls, m.gravity, m.dt_sample,
              config.max_events, rt, means, cloud, column, origins, cloud_centres(config),
              config.cloud_width)  # fmt: skip
    out = {f: tally[:, i].astype(np.int32) for i, f in enumerate(_TALLY + _HEALTH)}
    return out, scalars, rt, means, cloud, column if config.walls else None


def advance(s: State, config: Config, n_samples: int, out=None, host=False) -> State:
    """``n_samples`` sampling intervals of a concrete state with any leading batch axes (never
    modified), then the same :func:`.kernels.record` of the samples as the JAX engine. The
    particle and event arrays are copied into ``out`` (a state of flat host arrays, e.g. one no
    longer needed) if given, else into new arrays; ``host``: return them as those NumPy arrays
    (no copy back into JAX arrays)."""
    batch = s.clock.shape
    flat = flatten_batch(s, batch, np.asarray)
    heavy = (flat.particles, flat.events)
    work = out if out is not None else jax.tree_util.tree_map(np.empty_like, heavy)
    jax.tree_util.tree_map(np.copyto, work, heavy)
    flat = dataclasses.replace(flat, particles=work[0], events=work[1])
    counts, scalars, rt, means, cloud, column = _run(flat, config, n_samples)
    tally = dataclasses.replace(flat.tally, **{f: counts[f] for f in _TALLY},
                                virial=scalars[:, VIRIAL])  # fmt: skip
    health = dataclasses.replace(flat.health, **{f: counts[f] for f in _HEALTH})
    light = dataclasses.replace(flat, tally=tally, health=health, clock=scalars[:, CLOCK])
    light = _records(dataclasses.replace(light, particles=None, events=None), rt, means, cloud,
                     column, config)  # fmt: skip
    keep = (lambda x: x) if host else jnp.asarray
    flat = dataclasses.replace(light, particles=jax.tree_util.tree_map(keep, work[0]),
                               events=jax.tree_util.tree_map(keep, work[1]))  # fmt: skip
    return unflatten_batch(flat, batch)


def chunked(config: Config):
    """``advance(s, n)`` for the driver: each chunk writes into the host arrays of the chunk
    before last (two sets in turn), so no chunk allocates (fresh pages cost more than the copy)
    and the state that a Ctrl-C leaves to the checkpoint stays whole."""
    spare = []

    def advance_chunk(s, n):
        new = advance(s, config, n, out=spare.pop() if spare else None, host=True)
        if isinstance(s.particles.slots, np.ndarray):  # the host arrays of the chunk before
            spare.append(flatten_batch((s.particles, s.events), s.clock.shape, np.asarray))
        return new

    return advance_chunk


@functools.partial(jax.jit, static_argnums=5)
def _records(light: State, rt, means, cloud, column, config: Config) -> State:
    """:func:`.kernels.record` the samples (R, n, …) in order into ``light`` (a state
    without particles: they are already synchronised, only the observed time moves on)."""

    if rt.shape[1] == 0:
        return light

    def one(x, rt, means, cloud, column):
        def sample(k, y):
            col = None if column is None else column[k]
            return record(y, config, rt[k], means[k], cloud[k], col)

        x = jax.lax.fori_loop(0, rt.shape[0], sample, x)
        return dataclasses.replace(x, time=x.time + rt.shape[0] * x.model.dt_sample)

    return jax.vmap(one)(light, rt, means, cloud, column)
