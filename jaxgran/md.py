"""Event-driven molecular dynamics of Δ-model hard disks (Sec. 6).

N gas disks (σ = m = 1) and N0 tracers (σ0 = ω, m0 = μ) in a periodic square box of side
L = √(N/n) (n σ² the gas density), moving freely between collisions. Units and energy scale as
in the DSMC: Δ = Δ*(α) of Eq. (1.17), so the predicted HSS temperature is T = 1/2 (v0 = 1),
and Δ0 = λΔ. Gas pairs collide by Eqs. (1.1)–(1.2), tracer–gas pairs by
Eqs. (2.2.1bis)–(2.2.2bis) (the gas partner recoils: this is the real dynamics), and two tracers
by Eqs. (1.1)–(1.2) with α0, Δ0 (rare for N0 ≪ N; not in the theory).

Exactly event-driven, on fixed-size arrays. Every particle keeps its position at its own
last event time (a "delayed state"), its velocity, a collision counter and its one earliest
predicted event: a collision with a partner (with the partner's counter at prediction time,
so an event made stale by a later collision of the partner is recognised when it comes up)
or the crossing of a wall of its cell. Cells have side a ≥ the largest contact distance, so
a particle can only meet the particles of the 3 × 3 cells around its own: a prediction looks
at 9 × ``capacity`` slots whatever N is. The earliest event is found with a two-level
minimum (blocks of ``block`` particles: O(√N) work, no sequential tree walk). Each event
advances the one or two particles involved to its time, applies the rule, and re-predicts
only them. An approaching pair found overlapping by round-off collides at once, so no
overlap can grow; a cell can overflow only beyond ``capacity`` (counted in ``overflow``,
then ``run`` raises).

Two engines process the same events on the same :class:`State` (:func:`advance`). The JAX
engine (traceable) runs replicas (and parameter points) in lockstep: one ``vmap``-ped event
per replica per iteration of a ``lax.while_loop`` whose condition is unbatched (replicas
already past the sampling time do a no-op event), so the loop never copies whole states. The
numba engine (:mod:`jaxgran._md_numba`, the default of :func:`run`) runs each replica's events
one after the other and the replicas in parallel threads, 12–16× faster on a CPU. Every
1/``samples_per_collision`` mean free time the tracer positions are sampled into the MSD
(the same lag grid and time origins as the DSMC), with the gas and tracer temperatures, the
kurtosis a2, and the collisional virial W = Σ r_ij·Δp_i that gives the pressure.

Particle data (x, y, vx, vy, t_ref) live in the cell slots, so that a prediction reads 9
contiguous blocks; :func:`per_particle` and :func:`positions` give per-particle arrays.
Bad input: :func:`make_config` and :func:`run` check the parameters (``ValueError`` naming the
parameter and its range, a density whose lattice start does not fit, too small a box, N < 2);
``init``, ``step`` and ``advance`` are traceable and check nothing (build the config first).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from . import gas, tracer
from ._simulation import (
    COMPILER_OPTIONS,
    LagGrid,
    batch_points,
    check_memory,
    common_observables,
    default_groups,
    kurtosis,
    load_checkpoint,
    lockstep,
    log_lags,
    longest_lag,
    mean_free_time,
    msd_empty,
    msd_record,
    results,
    run_header,
    simulate,
    temperature,
)
from .checks import check_params, require
from .collisions import collide_tracer
from .params import Params

__all__ = [
    "Config",
    "Model",
    "State",
    "advance",
    "from_positions",
    "init",
    "make_config",
    "measure",
    "min_gap",
    "model",
    "per_particle",
    "positions",
    "run",
    "step",
]

SQRT_2PI = math.sqrt(2.0 * math.pi)
COLLISION, CROSS_X, CROSS_Y = 0, 1, 2
_DX = np.array([-1, 0, 1] * 3)
_DY = np.repeat([-1, 0, 1], 3)


@dataclass(frozen=True)
class Config(LagGrid):
    """Static sizes (hashable: part of the compiled program); the lag grid is in samples."""

    particles: int = 4000  # gas disks N
    tracers: int = 4
    grid: int = 3  # cells per side
    capacity: int = 8  # slots per cell
    block: int = 64
    samples_per_collision: int = 10
    max_events: int = 10**7  # per sampling interval: a guard against a stuck loop

    @property
    def total(self):
        return self.particles + self.tracers

    @property
    def blocks(self):
        return -(-self.total // self.block)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Model:
    """Per-parameter-point constants (pytree leaves, so ``vmap`` maps over points)."""

    mass_ratio: jax.Array
    delta: jax.Array
    box: jax.Array  # L
    cell: jax.Array  # a = L/grid
    n_sigma2: jax.Array
    tau: jax.Array  # mean free time at T = 1/2
    contact: jax.Array  # (3,) contact distances of gas-gas, tracer-gas, tracer-tracer pairs
    alpha_pair: jax.Array  # (3,)
    delta_pair: jax.Array  # (3,)
    dt_sample: jax.Array  # tau / samples_per_collision


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class State:
    """The simulation state (a pytree) of one replica."""

    model: Model
    slots: jax.Array  # (grid², capacity, 5): x, y, vx, vy, t_ref of the particle in each slot
    members: jax.Array  # (grid², capacity) particle ids, -1 empty
    cell: jax.Array  # (P,) the particle's cell
    slot: jax.Array  # (P,) and slot in it
    image: jax.Array  # (P, 2) box crossings: unwrapped position = r + L image
    count: jax.Array  # (P,) collisions suffered
    ev_time: jax.Array  # (blocks*block,) earliest predicted event (inf: none, padding)
    ev_kind: jax.Array  # (P,) COLLISION, CROSS_X or CROSS_Y
    ev_partner: jax.Array  # (P,)
    ev_count: jax.Array  # (P,) partner's counter when predicted
    block_min: jax.Array  # (blocks,)
    block_arg: jax.Array  # (blocks,)
    clock: jax.Array  # time since the last synchronisation
    time: jax.Array  # observed time (synchronised chunks since the observables restarted)
    tick: jax.Array  # samples taken
    collisions_gg: jax.Array
    collisions_tg: jax.Array
    collisions_tt: jax.Array
    crossings: jax.Array
    stale: jax.Array
    overflow: jax.Array
    stalls: jax.Array
    virial: jax.Array  # Σ r_ij·Δp_i over collisions
    origin_r: jax.Array
    origin_step: jax.Array
    msd_sum: jax.Array
    msd_count: jax.Array
    samples: jax.Array
    T_sum: jax.Array
    T0_sum: jax.Array
    Tmix_sum: jax.Array
    a2_sum: jax.Array


def _contacts(size_ratio, tracers):
    """The largest and the smallest contact distance among the pair kinds present."""
    w = np.asarray(size_ratio, float)
    pairs = [np.ones_like(w), 0.5 * (1.0 + w)] + ([w] if tracers > 1 else [])
    return float(np.max(pairs)), float(np.min(pairs))


def make_config(
    p: Params,
    *,
    particles=4000,
    tracers=4,
    lags=None,
    max_lag=None,
    origin_every=None,
    groups=None,
    samples_per_collision=10,
    occupancy=1.0,
    capacity=None,
) -> Config:
    """A :class:`Config` able to run every parameter point of ``p`` (fields may be arrays of
    points). Cells: the most per side with side a ≥ max(largest contact distance,
    √(occupancy/n)); ``capacity`` slots per cell (default: the fewer of the hard-core bound
    ⌈√2 a/σ_min⌉² and mean + 8√mean + 4)."""
    p = check_params(p)
    require(p.phi, lambda x, xp: x > 0, "the MD needs a density n sigma^2 > 0 (phi > 0)")
    if particles < 2:
        raise ValueError(f"particles must be >= 2, got {particles}")
    if tracers < 1:
        raise ValueError(f"tracers must be >= 1, got {tracers}")
    if samples_per_collision < 1:
        raise ValueError(f"samples_per_collision must be >= 1, got {samples_per_collision}")
    groups = default_groups(tracers) if groups is None else groups
    if tracers % groups:
        raise ValueError(f"tracers must be a multiple of groups={groups}, got {tracers}")
    n = np.asarray(gas.reduced_density(p.phi), float)
    box = np.sqrt(particles / n)
    smax, smin = _contacts(p.size_ratio, tracers)
    total = particles + tracers
    side = math.ceil(math.sqrt(total))
    if np.any(box / side < smax):
        n_max = particles / (side * smax) ** 2
        raise ValueError(
            f"density too high: {total} disks of contact distance up to {smax:g} do not fit "
            f"the starting square lattice of the box; n sigma^2 must be <= {n_max:.4g} here, "
            f"got {float(np.max(n)):.4g}"
        )
    grid = int(np.min(np.floor(box / np.maximum(smax, np.sqrt(occupancy / n)))))
    if grid < 3:
        raise ValueError(
            f"box too small for a cell list: side L = {float(np.min(box)):.4g} must hold 3 "
            f"cells of side >= {smax:g}; use more particles"
        )
    a = float(np.max(box)) / grid
    mean = total / grid**2
    hard = math.ceil(math.sqrt(2.0) * a / smin * (1 + 1e-9)) ** 2
    if capacity is None:
        capacity = int(min(hard, math.ceil(mean + 8.0 * math.sqrt(mean) + 4.0)))
    if max_lag is None:
        max_lag = 100 * samples_per_collision
    return Config(
        lags=log_lags(max_lag) if lags is None else tuple(int(x) for x in lags),
        origin_every=int(origin_every or samples_per_collision),
        groups=groups,
        particles=particles,
        tracers=tracers,
        grid=grid,
        capacity=int(capacity),
        block=max(8, 2 ** round(math.log2(math.sqrt(total)))),
        samples_per_collision=int(samples_per_collision),
    )


def model(p: Params, config: Config) -> Model:
    """The constants of the simulation at parameter point ``p`` (traceable)."""
    p = p.resolved()
    n = jnp.asarray(gas.reduced_density(p.phi), float)  # n sigma^2, Eq. (1.14)
    box = jnp.sqrt(config.particles / n)
    tau = jnp.asarray(mean_free_time(p.phi), n.dtype)  # an array leaf, as the engines expect
    ds = gas.delta_star(p.alpha)
    w = jnp.asarray(p.size_ratio, float)
    return Model(
        mass_ratio=jnp.asarray(p.mass_ratio, float),
        delta=ds,
        box=box,
        cell=box / config.grid,
        n_sigma2=n,
        tau=tau,
        contact=jnp.stack([jnp.ones_like(w), 0.5 * (1.0 + w), w]),
        alpha_pair=jnp.stack([p.alpha, p.alpha0, p.alpha0]).astype(float),
        delta_pair=jnp.stack([ds, p.lam * ds, p.lam * ds]),
        dt_sample=tau / config.samples_per_collision,
    )


def _masses(m: Model, config: Config):
    return jnp.concatenate(
        [jnp.ones(config.particles), jnp.full(config.tracers, 1.0) * m.mass_ratio]
    )


def init(p: Params, config: Config, key) -> State:
    """Disks on randomly chosen sites of a square lattice, each shifted at random by less
    than half the room left between contact distance and spacing (so no overlap); gas
    velocities at the HSS temperature T = 1/2 of Eq. (1.17), tracers at γ0 T (Eq. 2.6.2),
    then the centre-of-mass velocity removed (zero total momentum). Traceable."""
    m = model(p, config)
    N, N0, P = config.particles, config.tracers, config.total
    side = math.ceil(math.sqrt(P))
    k_site, k_shift, k_gas, k_tr = jax.random.split(key, 4)
    sites = jax.random.permutation(k_site, side * side)[:P]
    spacing = m.box / side
    smax = jnp.max(m.contact if N0 > 1 else m.contact[:2])
    room = 0.499 * (spacing - smax)
    shift = jax.random.uniform(k_shift, (P, 2), minval=-1.0, maxval=1.0) * room
    r = (jnp.stack([sites % side, sites // side], axis=-1) + 0.5) * spacing + shift
    v_gas = jax.random.normal(k_gas, (N, 2)) * math.sqrt(0.5)
    g0 = tracer.gamma0(p)
    v_tr = jax.random.normal(k_tr, (N0, 2)) * jnp.sqrt(0.5 * g0 / m.mass_ratio)
    v = jnp.concatenate([v_gas, v_tr])
    mass = _masses(m, config)
    v = v - jnp.sum(mass[:, None] * v, axis=0) / jnp.sum(mass)
    return _build(m, config, r, v)


def from_positions(p: Params, config: Config, r, v) -> State:
    """A state with the given positions (P, 2) and velocities (P, 2) (gas first, then the
    tracers); raises ``ValueError`` if two disks overlap."""
    state = _build(model(check_params(p), config), config, jnp.asarray(r), jnp.asarray(v))
    gap = float(min_gap(state, config))
    if gap < -1e-9:
        raise ValueError(f"disks overlap: the closest pair is {-gap:.3g} inside contact")
    return state


def _build(m: Model, config: Config, r, v) -> State:
    G, C, P = config.grid, config.capacity, config.total
    r = jnp.mod(r, m.box)
    cxy = jnp.clip(jnp.floor(r / m.cell).astype(jnp.int32), 0, G - 1)
    cell = cxy[:, 0] + G * cxy[:, 1]
    order = jnp.argsort(cell, stable=True)
    sorted_cell = cell[order]
    first = jnp.searchsorted(sorted_cell, sorted_cell).astype(jnp.int32)
    rank = jnp.zeros(P, jnp.int32).at[order].set(jnp.arange(P, dtype=jnp.int32) - first)
    slot = jnp.where(rank < C, rank, C)
    ids = jnp.arange(P, dtype=jnp.int32)
    rows = jnp.concatenate([r, v, jnp.zeros((P, 1), r.dtype)], axis=1)
    zero_i = jnp.zeros(P, jnp.int32)
    s = State(
        model=m,
        slots=jnp.zeros((G * G, C, 5), r.dtype).at[cell, slot].set(rows, mode="drop"),
        members=jnp.full((G * G, C), -1, jnp.int32).at[cell, slot].set(ids, mode="drop"),
        cell=cell,
        slot=slot,
        image=jnp.zeros((P, 2), jnp.int32),
        count=zero_i,
        ev_time=jnp.full(config.blocks * config.block, jnp.inf, r.dtype),
        ev_kind=zero_i,
        ev_partner=zero_i,
        ev_count=zero_i,
        block_min=None,
        block_arg=None,
        clock=jnp.zeros((), r.dtype),
        **{f: None for f in _OBSERVABLES},
    )
    t, kind, partner, pcount = jax.vmap(lambda k: _predict(s, config, k, 0.0))(ids)
    ev_time = s.ev_time.at[:P].set(t)
    blocks = ev_time.reshape(config.blocks, config.block)
    s = dataclasses.replace(
        s,
        ev_time=ev_time,
        ev_kind=kind,
        ev_partner=partner,
        ev_count=pcount,
        block_min=blocks.min(axis=1),
        block_arg=(jnp.argmin(blocks, axis=1) + config.block * jnp.arange(config.blocks)).astype(
            jnp.int32
        ),
    )
    s = _fresh_observables(s, config)
    return dataclasses.replace(s, overflow=jnp.sum(rank >= C, dtype=jnp.int32))


def per_particle(s: State):
    """Per-particle arrays (r, v, t_ref): positions (P, 2) in the box frame at the particles'
    own times t_ref (P,), velocities (P, 2); gas first, then the tracers."""
    rows = s.slots[s.cell, jnp.minimum(s.slot, s.members.shape[-1] - 1)]
    return rows[:, :2], rows[:, 2:4], rows[:, 4]


_OBSERVABLES = (
    "time",
    "tick",
    "collisions_gg",
    "collisions_tg",
    "collisions_tt",
    "crossings",
    "stale",
    "overflow",
    "stalls",
    "virial",
    "origin_r",
    "origin_step",
    "msd_sum",
    "msd_count",
    "samples",
    "T_sum",
    "T0_sum",
    "Tmix_sum",
    "a2_sum",
)


def _fresh_observables(s: State, config: Config) -> State:
    """Zero the clocks of the observables and the running sums (used after equilibration);
    the overflow and stall counters are kept (they flag an invalid run)."""
    dtype = s.slots.dtype
    origin_r, origin_step, msd_sum, msd_count = msd_empty(config, config.tracers, dtype)
    zero_i = jnp.zeros((), jnp.int32)
    zero = jnp.zeros((), dtype)
    keep = lambda x: zero_i if x is None else x  # noqa: E731
    return dataclasses.replace(
        s,
        time=zero,
        tick=zero_i,
        collisions_gg=zero_i,
        collisions_tg=zero_i,
        collisions_tt=zero_i,
        crossings=zero_i,
        stale=zero_i,
        overflow=keep(s.overflow),
        stalls=keep(s.stalls),
        virial=zero,
        origin_r=origin_r,
        origin_step=origin_step,
        msd_sum=msd_sum,
        msd_count=msd_count,
        samples=zero,
        T_sum=zero,
        T0_sum=zero,
        Tmix_sum=zero,
        a2_sum=zero,
    )


def _safe(x):
    return jnp.where(x == 0, 1.0, x)


def _times(rows, t):
    """Positions of slot rows (..., 5) at time t."""
    return rows[..., :2] + rows[..., 2:4] * (t - rows[..., 4:5])


def _predict(s: State, config: Config, k, t):
    """Earliest event of particle ``k`` from time ``t``: (time, kind, partner, partner's
    counter). Pair k–j at contact distance σ_kj with d = r_j − r_k (nearest image) and
    u = v_j − v_k meet at t + δ, δ = (d² − σ²)/(−d·u + √((d·u)² − u²(d² − σ²))) if d·u < 0 and
    the root is real; an approaching pair already inside contact (round-off) meets at once.
    The 3 × 3 cells around k are read as 9 contiguous blocks of slots."""
    m, G, N, L = s.model, config.grid, config.particles, s.model.box
    c = s.cell[k]
    cx, cy = c % G, c // G
    nbr = (cx + _DX) % G + G * ((cy + _DY) % G)
    cand = s.members[nbr].reshape(-1)
    x, y, vx, vy, t_ref = s.slots[nbr].reshape(-1, 5).T
    xk, yk, vxk, vyk, t_k = s.slots[c, jnp.minimum(s.slot[k], config.capacity - 1)]
    xk, yk = xk + vxk * (t - t_k), yk + vyk * (t - t_k)
    # component by component: far faster on CPU than reductions over a length-2 axis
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
    return t + times[kind], kind, partner, s.count[jnp.maximum(cand[n], 0)]


def _event(s: State, config: Config, t_stop) -> State:
    """Process the earliest event if it comes before ``t_stop`` (else nothing changes)."""
    m, N, P, G, C = s.model, config.particles, config.total, config.grid, config.capacity
    b = jnp.argmin(s.block_min)
    t, i = s.block_min[b], s.block_arg[b]
    active = t < t_stop
    kind = s.ev_kind[i]
    j = jnp.maximum(s.ev_partner[i], 0)
    is_pair = kind == COLLISION
    collide = active & is_pair & (s.count[j] == s.ev_count[i])
    cross = active & ~is_pair
    # the pair at time t, and the collision rule (Eqs. 1.1-1.2, 2.2.1bis-2.2.2bis)
    pair = jnp.stack([i, j])
    cells, slots_ij = s.cell[pair], jnp.minimum(s.slot[pair], C - 1)
    rows = s.slots[cells, slots_ij]  # the one read of the slot data (see the writes)
    ri, rj = _times(rows, t)
    vi, vj = rows[:, 2:4]
    d = rj - ri
    d = d - m.box * jnp.round(d / m.box)
    sigma = d / _safe(jnp.sqrt(jnp.sum(d * d)))
    kind_ij = (i >= N).astype(jnp.int32) + (j >= N).astype(jnp.int32)
    mi = jnp.where(i >= N, m.mass_ratio, 1.0)
    mj = jnp.where(j >= N, m.mass_ratio, 1.0)
    wi, wj = collide_tracer(
        vi, vj, sigma, m.alpha_pair[kind_ij], m.delta_pair[kind_ij], mj / (mi + mj), mi / (mi + mj)
    )
    virial = jnp.where(collide, mi * jnp.sum(d * (vi - wi)), 0.0)  # r_ij·Δp_i, r_ij = −d
    # the crossing of a cell wall by i (axis 0 or 1), wrapping around the box
    axis = jnp.clip(kind - 1, 0, 1)
    c_old = cells[0]
    cxy = jnp.stack([c_old % G, c_old // G])
    move = jnp.where(vi[axis] > 0, 1, -1)
    raw = cxy[axis] + move
    wrap = (raw >= G).astype(jnp.int32) - (raw < 0).astype(jnp.int32)
    new = raw - G * wrap
    cxy = cxy.at[axis].set(new)
    c_new = cxy[0] + G * cxy[1]
    row = s.members[c_new]
    free = jnp.argmax(row < 0).astype(jnp.int32)
    has_free = row[free] < 0
    r_i = jnp.where(cross, ri.at[axis].set((new + (move < 0)).astype(ri.dtype) * m.cell), ri)
    # New slot rows: i (collided, or moved to its new cell) and j (collided). Each write
    # depends on a read of the array it updates (t ≥ t_ref, free ≥ 0 always), so XLA orders
    # the reads first and updates in place; otherwise it copies the array every event.
    new_rows = jnp.stack(
        [
            jnp.concatenate([r_i, jnp.where(collide, wi, vi), jnp.maximum(t, rows[0, 4:])]),
            jnp.concatenate([rj, wj, jnp.maximum(t, rows[1, 4:])]),
        ]
    )
    out_cell = jnp.stack(
        [
            jnp.where(collide, c_old, jnp.where(cross & has_free, c_new, G * G)),
            jnp.where(collide, cells[1], G * G),
        ]
    )
    out_slot = jnp.stack([jnp.where(cross, free, slots_ij[0]), slots_ij[1]])
    ci = jnp.where(cross, i, P)  # an index P, or G*G, is out of bounds: the write is dropped
    s1 = dataclasses.replace(
        s,
        slots=s.slots.at[out_cell, out_slot].set(new_rows, mode="drop"),
        members=s.members.at[jnp.where(cross & (free >= 0), c_old, G * G), slots_ij[0]]
        .set(-1, mode="drop")
        .at[jnp.where(cross & has_free, c_new, G * G), free]
        .set(i, mode="drop"),
        cell=s.cell.at[ci].set(c_new, mode="drop"),
        slot=s.slot.at[ci].set(jnp.where(has_free & (slots_ij[0] >= 0), free, C), mode="drop"),
        image=s.image.at[ci, axis].add(wrap, mode="drop"),
        count=s.count.at[jnp.where(collide, pair, P)].add(1, mode="drop"),
    )
    # re-predict i (and j after a collision)
    k2 = jnp.where(collide, j, i)
    t_ev, kind_ev, partner, pcount = jax.vmap(lambda k: _predict(s1, config, k, t))(
        jnp.stack([i, k2])
    )
    nb = config.blocks * config.block
    w = jnp.stack([jnp.where(active, i, nb), jnp.where(collide, j, nb)])
    ev_time = s.ev_time.at[w].set(t_ev, mode="drop")
    block_min, block_arg = s.block_min, s.block_arg
    for k in (i, k2):
        bk = k // config.block
        seg = jax.lax.dynamic_slice(ev_time, (bk * config.block,), (config.block,))
        a = jnp.argmin(seg)
        bw = jnp.where(active, bk, config.blocks)
        block_min = block_min.at[bw].set(seg[a], mode="drop")
        block_arg = block_arg.at[bw].set((bk * config.block + a).astype(jnp.int32), mode="drop")
    one = lambda c: c.astype(jnp.int32)  # noqa: E731
    return dataclasses.replace(
        s1,
        ev_time=ev_time,
        ev_kind=s.ev_kind.at[w].set(kind_ev, mode="drop"),
        ev_partner=s.ev_partner.at[w].set(partner, mode="drop"),
        ev_count=s.ev_count.at[w].set(pcount, mode="drop"),
        block_min=block_min,
        block_arg=block_arg,
        clock=jnp.where(active, t, s.clock),
        collisions_gg=s.collisions_gg + one(collide & (kind_ij == 0)),
        collisions_tg=s.collisions_tg + one(collide & (kind_ij == 1)),
        collisions_tt=s.collisions_tt + one(collide & (kind_ij == 2)),
        crossings=s.crossings + one(cross),
        stale=s.stale + one(active & is_pair & ~collide),
        overflow=s.overflow + one(cross & ~has_free),
        virial=s.virial + virial,
    )


def step(s: State, config: Config) -> State:
    """Process the next event of one (unbatched) replica."""
    return _event(s, config, jnp.inf)


def positions(s: State, t=None):
    """Positions (P, 2) at time ``t`` (default: the state's clock), box frame, not wrapped."""
    r, v, t_ref = per_particle(s)
    return r + v * ((s.clock if t is None else t) - t_ref)[:, None]


def _observe(s: State, config: Config, t) -> State:
    """Sample the observables at time ``t`` (the JAX engine's side of :func:`_record`)."""
    N = config.particles
    r, v, t_ref = per_particle(s)
    rt = r[N:] + v[N:] * (t - t_ref[N:])[:, None] + s.model.box * s.image[N:]
    v2 = v[:, 0] ** 2 + v[:, 1] ** 2
    means = jnp.stack([jnp.mean(v2[:N]), jnp.mean(v2[:N] ** 2), jnp.mean(v2[N:])])
    return _record(s, config, rt, means)


def _record(s: State, config: Config, rt, means) -> State:
    """Add one sample, the tracers' unwrapped positions ``rt`` (N0, 2) and ``means`` =
    (⟨v²⟩, ⟨v⁴⟩ of the gas, ⟨v²⟩ of the tracers), to the MSD and the running sums of T, T0,
    a2 and T_mix = (N T + N0 T0)/(N + N0) (both engines)."""
    msd = msd_record((s.origin_r, s.origin_step, s.msd_sum, s.msd_count), s.tick, rt, config)
    T, a2 = temperature(means[0]), kurtosis(means[0], means[1])
    T0 = temperature(means[2], s.model.mass_ratio)
    return dataclasses.replace(
        s,
        origin_r=msd[0],
        origin_step=msd[1],
        msd_sum=msd[2],
        msd_count=msd[3],
        tick=s.tick + 1,
        samples=s.samples + 1,
        T_sum=s.T_sum + T,
        T0_sum=s.T0_sum + T0,
        Tmix_sum=s.Tmix_sum + (config.particles * T + config.tracers * T0) / config.total,
        a2_sum=s.a2_sum + a2,
    )


def _sync(s: State, t) -> State:
    """Move every particle to time ``t`` and make ``t`` the new zero of the clock."""
    rows = s.slots
    slots = jnp.concatenate([_times(rows, t), rows[..., 2:4], jnp.zeros_like(rows[..., 4:])], -1)
    return dataclasses.replace(
        s,
        slots=slots,
        ev_time=s.ev_time - t,
        block_min=s.block_min - t,
        clock=s.clock - t,
        time=s.time + t,
    )


def _advance_flat(flat: State, config: Config, n_samples: int) -> State:
    """:func:`advance` on states with one batch axis, on one device."""
    event = jax.vmap(lambda x, ts: _event(x, config, ts))
    observe = jax.vmap(lambda x, ts: _observe(x, config, ts))

    def interval(k, x):
        t_stop = (k + 1) * x.model.dt_sample

        def pending(c):
            return jnp.any(jnp.min(c[0].block_min, axis=-1) < t_stop) & (c[1] < config.max_events)

        x, _ = jax.lax.while_loop(pending, lambda c: (event(c[0], t_stop), c[1] + 1), (x, 0))
        late = jnp.min(x.block_min, axis=-1) < t_stop
        x = dataclasses.replace(x, stalls=x.stalls + late.astype(jnp.int32))
        return observe(x, t_stop)

    flat = jax.lax.fori_loop(0, n_samples, interval, flat)
    return jax.vmap(lambda x: _sync(x, n_samples * x.model.dt_sample))(flat)


def advance(s: State, config: Config, n_samples: int, engine: str = "jax") -> State:
    """Run ``n_samples`` sampling intervals (states with any leading batch axes: replicas,
    parameter points), then synchronise the clocks. Each interval processes every event before
    its end, then samples the observables. ``engine="jax"``: traceable, the batch in lockstep
    (``vmap``) and split over the local devices (:func:`_simulation.lockstep`);
    ``engine="numba"``: the same events by :mod:`jaxgran._md_numba` (concrete states only,
    each replica sequential, the replicas in parallel threads), then the same :func:`_record`."""
    if engine == "numba":
        return _advance_numba(s, config, n_samples)
    if engine != "jax":
        raise ValueError(f"engine must be 'jax' or 'numba', got {engine!r}")
    run = functools.partial(_advance_flat, config=config, n_samples=n_samples)
    return lockstep(run, s, s.clock.shape)


_advance_jit = jax.jit(advance, static_argnums=(1, 2, 3), compiler_options=COMPILER_OPTIONS)


_PARTICLE_FIELDS = ("slots", "members", "cell", "slot", "image", "count", "ev_time", "ev_kind",
                   "ev_partner", "ev_count", "block_min", "block_arg")  # fmt: skip


def _advance_numba(s: State, config: Config, n_samples: int, out=None, host=False) -> State:
    """:func:`advance` with ``engine="numba"``; the input is never modified. The particle arrays
    are copied into ``out`` (a dict of flat host arrays of the same shapes, e.g. of a state no
    longer needed) if given, else into new arrays; ``host``: return them as those NumPy arrays
    (no copy back into JAX arrays)."""
    from . import _md_numba  # numba compiles it on first use (cached on disk)

    batch = s.clock.shape
    flat = jax.tree_util.tree_map(lambda x: np.asarray(x).reshape((-1,) + x.shape[len(batch) :]), s)
    out = out or {f: np.empty_like(getattr(flat, f)) for f in _PARTICLE_FIELDS}
    for f in _PARTICLE_FIELDS:
        np.copyto(out[f], getattr(flat, f))
    flat = dataclasses.replace(flat, **out)
    new, rt, means = _md_numba.advance(flat, config, n_samples)
    light = {f: getattr(flat, f) for f in _OBSERVABLES + ("model",)}
    light = _records(dict(light, **new), rt, means, config)
    keep = (lambda x: x) if host else jnp.asarray
    flat = dataclasses.replace(flat, **{f: keep(out[f]) for f in _PARTICLE_FIELDS}, **light)
    return jax.tree_util.tree_map(lambda x: x.reshape(batch + x.shape[1:]), flat)


def _jax_chunks(config: Config):
    return lambda s, n: _advance_jit(s, config, n)


def _numba_chunks(config: Config):
    """``advance(s, n)`` for :func:`run` with the numba engine: each chunk writes into the host
    arrays of the chunk before last (two sets in turn), so no chunk allocates (fresh pages cost
    more than the copy) and the state that a Ctrl-C leaves to the checkpoint stays whole."""
    spare = []

    def advance_chunk(s, n):
        new = _advance_numba(s, config, n, out=spare.pop() if spare else None, host=True)
        if isinstance(s.slots, np.ndarray):  # a state of the host arrays of the chunk before
            b = len(s.clock.shape)
            spare.append({f: getattr(s, f).reshape((-1,) + getattr(s, f).shape[b:])
                          for f in _PARTICLE_FIELDS})  # fmt: skip
        return new

    return advance_chunk


@functools.partial(jax.jit, static_argnums=3)
def _records(light: dict, rt, means, config: Config) -> dict:
    """:func:`_record` the numba engine's samples (R, n, …) in order into the observables
    ``light`` (State fields; the particles are already synchronised, only the observed time
    moves on here)."""

    def one(x, rt, means):
        x = State(**{f: x.get(f) for f in State.__dataclass_fields__})
        x = jax.lax.fori_loop(0, rt.shape[0], lambda k, y: _record(y, config, rt[k], means[k]), x)
        x = dataclasses.replace(x, time=x.time + rt.shape[0] * x.model.dt_sample)
        return {f: getattr(x, f) for f in light}

    return jax.vmap(one)(light, rt, means)


def _fresh_batched(s: State, config: Config) -> State:
    return lockstep(jax.vmap(lambda x: _fresh_observables(x, config)), s, s.clock.shape)


_fresh_jit = jax.jit(_fresh_batched, static_argnums=1)


def min_gap(s: State, config: Config):
    """min over pairs of (distance − contact distance) at the state's clock (O(P²): for tests
    and checks); negative means an overlap."""
    m, N = s.model, config.particles
    r = positions(s)
    d = r[:, None, :] - r[None, :, :]
    d = d - m.box * jnp.round(d / m.box)
    kind = (jnp.arange(config.total) >= N).astype(jnp.int32)
    gap = jnp.sqrt(jnp.sum(d * d, -1)) - m.contact[kind[:, None] + kind[None, :]]
    return jnp.min(jnp.where(jnp.eye(config.total, dtype=bool), jnp.inf, gap))


def measure(s: State, config: Config, fit_from: float = 0.2) -> dict:
    """Observables of one replica (or of a state with leading batch axes, reduced over them):
    the MSD curve and D0* from its long-time slope (:func:`_simulation.fit_D0`), the gas and
    tracer temperatures, a2, collision counts and frequency (with the Enskog value
    √(2π) χ n σ √(2T/m) at the measured T), and the reduced pressure
    p* = P/(n_tot T_mix) = 1 + W/(2 t P T_mix) from the virial W = Σ r_ij·Δp_i (d = 2,
    n_tot and T_mix of all P disks; for the pure gas this is Eq. 1.16's p*)."""
    s = jax.device_get(s)
    common = common_observables(s, config, s.model.dt_sample, fit_from)
    T, n = common["T"], float(np.ravel(s.model.n_sigma2)[0])
    Tmix = float(np.sum(s.Tmix_sum) / np.sum(s.samples))
    t_total = float(np.sum(s.time))
    gg, tg, tt = (int(np.sum(x)) for x in (s.collisions_gg, s.collisions_tg, s.collisions_tt))
    return dict(
        **common,
        collisions=gg + tg + tt,
        collisions_gg=gg,
        collisions_tg=tg,
        collisions_tt=tt,
        crossings=int(np.sum(s.crossings)),
        stale_events=int(np.sum(s.stale)),
        collision_frequency=2.0 * gg / (config.particles * t_total),
        enskog_frequency=SQRT_2PI * float(gas.chi(gas.solid_fraction(n))) * n * math.sqrt(2 * T),
        p_star=1.0 + float(np.sum(s.virial)) / (2.0 * t_total * config.total * Tmix),
        overflow=int(np.sum(s.overflow)),
        stalls=int(np.sum(s.stalls)),
    )


def run(
    p: Params,
    *,
    key=0,
    replicas=1,
    collision_times=200.0,
    equilibration=20.0,
    particles=4000,
    tracers=4,
    samples_per_collision=10,
    chunk_collisions=10.0,
    progress=False,
    checkpoint=None,
    resume=None,
    lags=None,
    occupancy=1.0,
    engine="numba",
):
    """Run the MD at the parameter point(s) ``p`` (fields scalar or 1-D arrays of points,
    φ > 0) for ``equilibration`` then ``collision_times`` mean free times τ, ``replicas``
    independent replicas per point, in chunks of ``chunk_collisions`` τ, by ``engine``
    (:func:`advance`): "numba" (default; the replicas in parallel threads) or "jax" (one
    compiled lockstep loop, split over the local devices); both process the same events.
    Returns ``(results, state, config)``: one dict per point of
    :func:`measure` outputs plus ``theory_D0`` (Eq. 4.4), ``theory_p_star`` (Eq. 1.16),
    ``theory_delta_star`` (Eq. 1.17), ``wall_s`` and ``collisions_per_s`` (all collisions of
    the run over its wall time, compilation included). ``checkpoint``/``resume`` as in
    :func:`jaxgran.dsmc.run` (identical results). Raises ``RuntimeError`` if a cell
    overflowed or an interval hit ``max_events`` (the run is then invalid)."""
    points, n_points = batch_points(p, replicas, collision_times, equilibration)
    if engine not in ("numba", "jax"):
        raise ValueError(f"engine must be 'numba' or 'jax', got {engine!r}")
    spc = samples_per_collision
    # a quarter of the run: long lags have few independent origins
    longest = longest_lag(collision_times, spc, "samples_per_collision", 1 / 4, check=lags is None)
    saved = None if resume is None else load_checkpoint(resume, "md")
    if saved is not None and lags is None:
        lags = saved.options["lags"]
    config = make_config(
        points,
        particles=particles,
        tracers=tracers,
        samples_per_collision=spc,
        max_lag=longest,
        lags=lags,
        occupancy=occupancy,
    )
    if tracers >= particles:
        raise ValueError(
            f"tracers must be fewer than the gas particles (a tracer limit), got {tracers} "
            f"tracers and {particles} particles"
        )
    header = run_header(
        "md", points, replicas=replicas, key=key, equilibration=equilibration,
        collision_times=collision_times, particles=particles, tracers=tracers,
        samples_per_collision=spc, chunk_collisions=chunk_collisions, lags=config.lags,
        occupancy=occupancy, engine=engine,
    )  # fmt: skip
    if saved is not None:
        saved.check(header)
    check_memory(replicas * n_points * (particles + tracers) * 400, "the MD state")
    state, wall, processed = simulate(
        config,
        points,
        n_points,
        init=lambda q, k: init(q, config, k),
        advance=_numba_chunks(config) if engine == "numba" else _jax_chunks(config),
        fresh=lambda s: _fresh_jit(s, config),
        collisions=lambda s: int(
            np.sum(s.collisions_gg) + np.sum(s.collisions_tg) + np.sum(s.collisions_tt)
        ),
        label="md (samples)",
        ticks_per_tau=spc,
        replicas=replicas,
        key=key,
        equilibration=equilibration,
        collision_times=collision_times,
        chunk_collisions=chunk_collisions,
        checkpoint=checkpoint,
        resume=saved,
        progress=progress,
        header=header,
    )
    if int(np.sum(state.overflow)) or int(np.sum(state.stalls)):
        raise RuntimeError(
            f"invalid MD run: {int(np.sum(state.overflow))} cell overflow(s) (raise "
            f"capacity={config.capacity} via make_config), {int(np.sum(state.stalls))} "
            f"interval(s) past max_events={config.max_events}"
        )

    def theory(pi):
        ds = gas.delta_star(pi.alpha)
        return dict(
            theory_p_star=float(gas.pressure(pi.alpha, ds, pi.phi)),  # Eq. 1.16
            theory_delta_star=float(ds),  # Eq. 1.17
        )

    out = results(state, points, n_points, lambda si: measure(si, config), wall, processed, theory)
    return out, state, config
