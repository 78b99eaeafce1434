"""The MD's model, configuration and state, shared by its two engines."""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ... import gas, tracer
from ...checks import check_params, require
from ...params import Params
from ..observables import MSD, VACF, LagGrid, Sums, default_groups, log_lags, mean_free_time
from .disks import min_gap, per_particle, positions, radii, wall_gap
from .kernels import COLLISION, CROSS_X, CROSS_Y, WALL, predict
from .profiles import COLUMN_FIELDS, Cloud, Column

__all__ = [
    "COLUMN_FIELDS", "Cloud", "Column", "Config", "Events", "Health", "Model", "Particles", "State",
    "T_HSS", "Tally", "box_sides", "check_state", "cloud_centres", "fresh", "from_positions",
    "init", "make_config", "min_gap", "model", "per_particle", "positions", "radii", "wall_gap",
]  # fmt: skip

T_HSS = 0.5  # the predicted HSS temperature in the simulation's units (σ = m = 1, v0 = 1)


@dataclass(frozen=True)
class Config(LagGrid):
    """Static sizes (hashable: part of the compiled program); the lag grid is in samples."""

    particles: int = 4000  # gas disks N
    tracers: int = 4
    grid: int = 3  # cells along x
    grid_y: int = 3  # and along y (= grid in the periodic box, which is square)
    capacity: int = 8  # slots per cell
    block: int = 64
    samples_per_collision: int = 10
    max_events: int = 10**7  # per sampling interval: a guard against a stuck loop
    cloud_bins: int = 48  # radial bins of the profiles around tracers and gas particles
    cloud_width: float = 0.25  # their width, in σ
    cloud_centres: int = 4  # gas particles 0, 1, … whose surroundings are the reference
    walls: bool = False  # the box in y: periodic, or closed by hard walls at y = 0 and y = H
    gravity: float = 0.0  # G = m g σ/T_HSS along −y (walls only): σ/G is the scale height
    column_bins: int = 0  # bins in y of the profiles between walls (Column; 0: none)
    column_blocks: int = 16  # time blocks of the profiles (a power of 2)
    height: float | None = None  # H between walls (σ; None: the square box, H = L)
    lattice: tuple = ()  # sites of the starting lattice along x and y (init; () : square)

    @property
    def total(self):
        return self.particles + self.tracers

    @property
    def cells(self):
        return self.grid * self.grid_y

    @property
    def blocks(self):
        return -(-self.total // self.block)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Model:
    """Per-parameter-point constants (pytree leaves, so ``vmap`` maps over points)."""

    mass_ratio: jax.Array
    delta: jax.Array
    box: jax.Array  # L, the side along x (periodic)
    cell: jax.Array  # a = L/grid
    height: jax.Array  # H, the side along y (= L in the periodic box)
    cell_y: jax.Array  # a_y = H/grid_y (= a in the periodic box)
    n_sigma2: jax.Array
    tau: jax.Array  # mean free time at T = 1/2
    contact: jax.Array  # (3,) contact distances of gas-gas, tracer-gas, tracer-tracer pairs
    alpha_pair: jax.Array  # (3,)
    delta_pair: jax.Array  # (3,)
    dt_sample: jax.Array  # tau / samples_per_collision
    gravity: jax.Array  # g along −y, in the simulation's units: G T_HSS/(m σ) (0: none)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Particles:
    """Where the particles are: their rows in the cell slots (so that a prediction reads 9
    contiguous blocks), each particle's cell and slot, box crossings and collision counter."""

    slots: jax.Array  # (cells, capacity, 5): x, y, vx, vy, t_ref of the particle in each slot
    members: jax.Array  # (cells, capacity) particle ids, -1 empty
    cell: jax.Array  # (P,) the particle's cell
    slot: jax.Array  # (P,) and slot in it
    image: jax.Array  # (P, 2) box crossings: unwrapped position = r + (L, H) image
    count: jax.Array  # (P,) collisions suffered


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Events:
    """Each particle's one earliest predicted event, and the block minima over them."""

    time: jax.Array  # (blocks*block,) earliest predicted event (inf: none, padding)
    kind: jax.Array  # (P,) COLLISION, CROSS_X, CROSS_Y or WALL
    partner: jax.Array  # (P,)
    partner_count: jax.Array  # (P,) the partner's counter when predicted
    block_min: jax.Array  # (blocks,)
    block_arg: jax.Array  # (blocks,)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Tally:
    """Events since the observables restarted."""

    collisions_gg: jax.Array
    collisions_tg: jax.Array
    collisions_tt: jax.Array
    crossings: jax.Array
    stale: jax.Array  # predicted collisions whose partner had collided since
    walls: jax.Array  # hits of the hard walls (Config.walls)
    virial: jax.Array  # Σ r_ij·Δp_i over collisions


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Health:
    """What makes a run invalid (kept through equilibration): cell overflows, and sampling
    intervals that hit ``max_events``."""

    overflow: jax.Array
    stalls: jax.Array


def cloud_centres(config: Config):
    """The particle ids of the profiles' centres: (tracers, reference gas particles)."""
    N = config.particles
    return np.arange(N, config.total), np.arange(min(config.cloud_centres, N))


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class State:
    """The simulation state (a pytree) of one replica, or a batch with leading axes."""

    model: Model
    particles: Particles
    events: Events
    clock: jax.Array  # time since the last synchronisation
    time: jax.Array  # observed time (synchronised chunks since the observables restarted)
    tick: jax.Array  # samples taken
    tally: Tally
    health: Health
    msd: MSD
    vacf: VACF
    sums: Sums
    cloud: Cloud
    column: Column | None = None  # between walls only


def _contacts(size_ratio, tracers):
    """The largest and the smallest contact distance among the pair kinds present."""
    w = np.asarray(size_ratio, float)
    pairs = [np.ones_like(w), 0.5 * (1.0 + w)] + ([w] if tracers > 1 else [])
    return float(np.max(pairs)), float(np.min(pairs))


def box_sides(n_sigma2, particles, height=None):
    """The box's sides (L, H) at gas density ``n_sigma2``: the square L = H = √(N/n), or
    between walls of ``height`` H, L = N/(nH) (NumPy or JAX arrays alike)."""
    if height is None:
        L = (particles / n_sigma2) ** 0.5
        return L, L
    return particles / (n_sigma2 * height), height + 0 * n_sigma2


def _lattice(total, aspect):
    """Sites (along x, along y) of a lattice of about square cells on a box of sides in the
    ratio ``aspect`` = L/H, at least ``total`` of them: ⌈√(P L/H)⌉ × ⌈√(P H/L)⌉ (for the
    square, ⌈√P⌉ per side)."""
    x = math.ceil(math.sqrt(total * aspect) * (1 - 1e-12))
    return x, max(math.ceil(math.sqrt(total / aspect) * (1 - 1e-12)), -(-total // x))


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
    cloud_bins=48,
    cloud_width=0.25,
    cloud_centres=4,
    gravity=None,
    walls=None,
    column_width=1.0,
    column_blocks=16,
    height=None,
) -> Config:
    """A :class:`Config` able to run every parameter point of ``p`` (fields may be arrays of
    points). Cells: the most per side with side a ≥ max(largest contact distance,
    √(occupancy/n)); ``capacity`` slots per cell (default: the fewer of the hard-core bound
    ⌈√2 a/σ_min⌉² and mean + 8√mean + 4). ``gravity`` G = m g σ/T_HSS > 0 (along −y) closes
    the box in y with hard elastic walls at y = 0 and y = H (``walls``: walls without gravity
    with ``walls=True``; default: walls if there is gravity); x stays periodic. The box is a
    square of side L = √(N/n), or between walls of ``height`` H (σ) and width L = N/(nH).
    The profiles in y (:class:`Column`) then have bins of about ``column_width`` σ and
    ``column_blocks`` time blocks (a power of 2). The disks start on a lattice of about
    square cells (:func:`init`)."""
    p = check_params(p)
    require(p.phi, lambda x, xp: x > 0, "the MD needs a density n sigma^2 > 0 (phi > 0)")
    if particles < 2:
        raise ValueError(f"particles must be >= 2, got {particles}")
    if tracers < 1:
        raise ValueError(f"tracers must be >= 1, got {tracers}")
    if samples_per_collision < 1:
        raise ValueError(f"samples_per_collision must be >= 1, got {samples_per_collision}")
    if cloud_bins < 1 or not cloud_width > 0 or cloud_centres < 1:
        raise ValueError(
            f"cloud_bins and cloud_centres must be >= 1 and cloud_width > 0, got {cloud_bins}, "
            f"{cloud_centres} and {cloud_width}"
        )
    if gravity is not None and not (np.isfinite(gravity) and gravity > 0):
        raise ValueError(f"gravity must be a finite G = m g sigma / T > 0, got {gravity!r}")
    walls = gravity is not None if walls is None else bool(walls)
    if gravity is not None and not walls:
        raise ValueError("gravity needs the walls in y (walls=True): a periodic column falls")
    if not column_width > 0 or column_blocks < 2 or column_blocks & (column_blocks - 1):
        raise ValueError(
            f"column_width must be > 0 and column_blocks a power of 2 >= 2, got {column_width} "
            f"and {column_blocks}"
        )
    if height is not None and not (walls and np.isfinite(height) and height > 0):
        raise ValueError(
            f"height must be a finite H > 0 (sigma) of a box between walls (gravity or "
            f"walls=True), got {height!r}" + ("" if walls else " without walls")
        )
    groups = default_groups(tracers) if groups is None else groups
    if tracers % groups:
        raise ValueError(f"tracers must be a multiple of groups={groups}, got {tracers}")
    n = np.asarray(gas.reduced_density(p.phi), float)
    box, H = box_sides(n, particles, height)
    # between walls, a lone tracer needs its own diameter in the lattice start (init)
    smax, smin = _contacts(p.size_ratio, 2 if walls else tracers)
    total = particles + tracers
    if height is not None and height < smax:
        raise ValueError(
            f"height H = {height:g} is less than the largest disk's diameter {smax:g}: the walls "
            f"are closer than a disk"
        )
    lattice = _lattice(total, float(np.exp(np.mean(np.log(box / H)))))
    if gravity is not None:  # as fine as the disks allow: room to draw profiles (init)
        fine = (int(np.min(box) / (1.05 * smax)), int(np.min(H) / (1.05 * smax)))
        lattice = fine if fine[0] * fine[1] >= total else lattice
    if np.any(box / lattice[0] < smax) or np.any(H / lattice[1] < smax):
        n_max = particles / (total * smax**2)
        raise ValueError(
            f"density too high: {total} disks of contact distance up to {smax:g} do not fit "
            f"the starting lattice of the box ({lattice[0]} x {lattice[1]} sites); n sigma^2 "
            f"must be <= about {n_max:.4g} here, got {float(np.max(n)):.4g}"
        )
    side = np.maximum(smax, np.sqrt(occupancy / n))
    grid, grid_y = int(np.min(np.floor(box / side))), int(np.min(np.floor(H / side)))
    if min(grid, grid_y) < 3:
        raise ValueError(
            f"box too small for a cell list: its sides L = {float(np.min(box)):.4g} and "
            f"H = {float(np.min(H)):.4g} must each hold 3 cells of side >= {smax:g}; use more "
            f"particles" + ("" if height is None else " or another height")
        )
    a = max(float(np.max(box)) / grid, float(np.max(H)) / grid_y)
    mean = total / (grid * grid_y)
    if gravity is not None:  # the bottom row holds more: the ideal barometric bound
        GH = gravity * float(np.max(H))
        mean *= GH / -math.expm1(-GH)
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
        grid_y=grid_y,
        lattice=lattice,
        height=None if height is None else float(height),
        capacity=int(capacity),
        block=max(8, 2 ** round(math.log2(math.sqrt(total)))),
        samples_per_collision=int(samples_per_collision),
        cloud_bins=int(cloud_bins),
        cloud_width=float(cloud_width),
        cloud_centres=int(cloud_centres),
        walls=walls,
        gravity=float(gravity or 0.0),
        column_bins=int(math.ceil(float(np.max(H)) / column_width)) if walls else 0,
        column_blocks=int(column_blocks),
    )


def model(p: Params, config: Config) -> Model:
    """The constants of the simulation at parameter point ``p`` (traceable)."""
    p = p.resolved()
    n = jnp.asarray(gas.reduced_density(p.phi), float)  # n sigma^2, Eq. (1.14)
    box, height = box_sides(n, config.particles, config.height)
    tau = jnp.asarray(mean_free_time(p.phi), n.dtype)  # an array leaf, as the engines expect
    ds = gas.delta_star(p.alpha)
    w = jnp.asarray(p.size_ratio, float)
    return Model(
        mass_ratio=jnp.asarray(p.mass_ratio, float),
        delta=ds,
        box=box,
        cell=box / config.grid,
        height=height,
        cell_y=height / config.grid_y,
        n_sigma2=n,
        tau=tau,
        contact=jnp.stack([jnp.ones_like(w), 0.5 * (1.0 + w), w]),
        alpha_pair=jnp.stack([p.alpha, p.alpha0, p.alpha0]).astype(float),
        delta_pair=jnp.stack([ds, p.lam * ds, p.lam * ds]),
        dt_sample=tau / config.samples_per_collision,
        gravity=jnp.asarray(config.gravity * T_HSS, n.dtype),
    )


def _masses(m: Model, config: Config):
    return jnp.concatenate(
        [jnp.ones(config.particles), jnp.full(config.tracers, 1.0) * m.mass_ratio]
    )


def _settled_sites(p: Params, config: Config, gamma0, y, key):
    """In gravity, the lattice sites (at heights ``y``) of the gas and then the tracers, drawn
    without replacement (Gumbel top-k) with the weights of the predicted profiles: the gas's
    n ∝ exp(−G y/ξ), ξ = p* + φ∂p*/∂φ at the mean φ (Eq. 6.2.2 with ∇T = 0), the tracers'
    n0 ∝ n^s with s = −D*/D0* (first Sonine, Eq. 6.2.1 with j0 = 0). Where the gas's profile
    asks for more sites than a row has, the row fills: the gas settles in a few sound
    crossings, and the tracers, which start close to their profile, need not diffuse across
    the column."""
    from ... import transport

    h = config.gravity * y / gas.dp_dn(p.alpha, p.phi)
    s = -transport.D(p, gamma0) / transport.D0(p, gamma0)
    k_t, k_g = jax.random.split(key)
    tracers = jax.lax.top_k(jax.random.gumbel(k_t, y.shape) - s * h, config.tracers)[1]
    weight = (jax.random.gumbel(k_g, y.shape) - h).at[tracers].set(-jnp.inf)
    return jnp.concatenate([jax.lax.top_k(weight, config.particles)[1], tracers])


@functools.partial(jax.jit, static_argnums=1)
def init(p: Params, config: Config, key) -> State:
    """Disks on randomly chosen sites of a lattice of about square cells
    (``Config.lattice``), each shifted at random by less than half the room left between
    contact distance and spacing (so no overlap); in gravity the sites are drawn from the
    predicted profiles (:func:`_settled_sites`); gas velocities at the HSS temperature
    T = 1/2 of Eq. (1.17), tracers at γ0 T (Eq. 2.6.2), then the centre-of-mass velocity
    removed (zero total momentum). Traceable; compiled once per config (op by op, a new
    config compiled each of its operations: benchmarks/README.md)."""
    m = model(p, config)
    N, N0, P = config.particles, config.tracers, config.total
    side = math.ceil(math.sqrt(P))
    cols, rows = config.lattice or (side, side)
    k_site, k_shift, k_gas, k_tr = jax.random.split(key, 4)
    g0 = tracer.gamma0(p)
    if config.gravity:
        sites = _settled_sites(p, config, g0, (jnp.arange(cols * rows) // cols + 0.5)
                               * (m.height / rows), k_site)  # fmt: skip
    else:
        sites = jax.random.permutation(k_site, cols * rows)[:P]
    spacing = jnp.stack([m.box / cols, m.height / rows])
    smax = jnp.max(m.contact if N0 > 1 or config.walls else m.contact[:2])
    room = 0.499 * (spacing - smax)
    shift = jax.random.uniform(k_shift, (P, 2), minval=-1.0, maxval=1.0) * room
    r = (jnp.stack([sites % cols, sites // cols], axis=-1) + 0.5) * spacing + shift
    v_gas = jax.random.normal(k_gas, (N, 2)) * math.sqrt(0.5)
    v_tr = jax.random.normal(k_tr, (N0, 2)) * jnp.sqrt(0.5 * g0 / m.mass_ratio)
    v = jnp.concatenate([v_gas, v_tr])
    mass = _masses(m, config)
    v = v - jnp.sum(mass[:, None] * v, axis=0) / jnp.sum(mass)
    return _build(m, config, r, v)


def from_positions(p: Params, config: Config, r, v) -> State:
    """A state with the given positions (P, 2) and velocities (P, 2) (gas first, then the
    tracers); raises ``ValueError`` if two disks overlap, or one crosses a wall."""
    state = _build(model(check_params(p), config), config, jnp.asarray(r), jnp.asarray(v))
    gap = float(min_gap(state, config))
    if gap < -1e-9:
        raise ValueError(f"disks overlap: the closest pair is {-gap:.3g} inside contact")
    if config.walls and float(wall_gap(state, config)) < -1e-9:
        raise ValueError("a disk crosses a wall: every y must be in [r, H - r], r its radius")
    return state


@functools.partial(jax.jit, static_argnums=1)
def _build(m: Model, config: Config, r, v) -> State:
    G, C, P = config.grid, config.capacity, config.total
    r = jnp.mod(r, jnp.stack([m.box, m.height]))
    top = jnp.array([G - 1, config.grid_y - 1])
    cxy = jnp.clip(jnp.floor(r / jnp.stack([m.cell, m.cell_y])).astype(jnp.int32), 0, top)
    cell = cxy[:, 0] + G * cxy[:, 1]
    order = jnp.argsort(cell, stable=True)
    sorted_cell = cell[order]
    first = jnp.searchsorted(sorted_cell, sorted_cell).astype(jnp.int32)
    rank = jnp.zeros(P, jnp.int32).at[order].set(jnp.arange(P, dtype=jnp.int32) - first)
    slot = jnp.where(rank < C, rank, C)
    ids = jnp.arange(P, dtype=jnp.int32)
    rows = jnp.concatenate([r, v, jnp.zeros((P, 1), r.dtype)], axis=1)
    zero_i = jnp.zeros(P, jnp.int32)
    particles = Particles(
        slots=jnp.zeros((config.cells, C, 5), r.dtype).at[cell, slot].set(rows, mode="drop"),
        members=jnp.full((config.cells, C), -1, jnp.int32).at[cell, slot].set(ids, mode="drop"),
        cell=cell,
        slot=slot,
        image=jnp.zeros((P, 2), jnp.int32),
        count=zero_i,
    )
    t, kind, partner, pcount = jax.vmap(lambda k: predict(particles, m, config, k, 0.0))(ids)
    ev_time = jnp.full(config.blocks * config.block, jnp.inf, r.dtype).at[:P].set(t)
    blocks = ev_time.reshape(config.blocks, config.block)
    arg = jnp.argmin(blocks, axis=1) + config.block * jnp.arange(config.blocks)
    events = Events(time=ev_time, kind=kind, partner=partner, partner_count=pcount,
                    block_min=blocks.min(axis=1), block_arg=arg.astype(jnp.int32))  # fmt: skip
    z = jnp.zeros((), jnp.int32)
    health = Health(overflow=jnp.sum(rank >= C, dtype=jnp.int32), stalls=z)
    unset = dict.fromkeys((f.name for f in dataclasses.fields(State)), None)  # fresh sets them
    s = State(**{**unset, "model": m, "particles": particles, "events": events,
                 "clock": jnp.zeros((), r.dtype), "health": health})  # fmt: skip
    return fresh(s, config)


def fresh(s: State, config: Config) -> State:
    """The observables restarted (after equilibration): their clocks, tallies and sums; the
    :class:`Health` counters are kept (they flag an invalid run)."""
    dtype = s.particles.slots.dtype
    z, zero = jnp.zeros((), jnp.int32), jnp.zeros((), dtype)
    return dataclasses.replace(
        s,
        time=zero,
        tick=z,
        tally=Tally(**{**{f.name: z for f in dataclasses.fields(Tally)}, "virial": zero}),
        msd=MSD.empty(config, config.tracers, dtype),
        vacf=VACF.empty(config, config.tracers, dtype),
        sums=Sums.zero(dtype),
        cloud=Cloud.empty(config, dtype),
        column=Column.empty(config, dtype) if config.walls else None,
    )


def check_state(s: State, points: Params, config: Config, done, start):
    """Refuse (``ValueError``) a batch of host states (leading axes: points, replicas) that
    the engines cannot run safely: the numba engine indexes memory with the cells, slots,
    members, partners and block minima, so each is checked against its range and the others.
    A saved state is synchronised (every t_ref 0, the clock at or before 0), its model that of
    ``points``, each particle in its cell's slot and inside the cell, no event before the
    clock, ``done`` ticks into its run with the observables restarted at tick ``start``."""
    from ..driver import flatten_batch
    from ..observables import check_model, check_observed, expect

    G, C, P = config.grid, config.capacity, config.total
    check_model(s.model, points, config, model)
    s = flatten_batch(s, s.time.shape, np.asarray)
    p, ev, B = s.particles, s.events, s.time.shape[0]
    cells = config.cells
    expect((p.cell >= 0) & (p.cell < cells), f"a particle's cell is outside [0, {cells})")
    expect((p.slot >= 0) & (p.slot < C), f"a particle's slot is outside [0, {C})")
    expect((p.members >= -1) & (p.members < P), f"a cell member is outside [-1, {P})")
    expect(np.sum(p.members >= 0, axis=(1, 2)) == P, f"the cells do not hold {P} particles")
    rows, batch = np.arange(B)[:, None], np.arange(P)
    expect(p.members[rows, p.cell, p.slot] == batch, "a particle is not in its cell's slot")
    expect(np.isfinite(p.slots), "a position or velocity is not finite")
    r = p.slots[rows, p.cell, p.slot]
    expect(r[..., 4] == 0, "the state is not synchronised (a particle's t_ref is not 0)")
    for axis, index, a in ((0, p.cell % G, s.model.cell), (1, p.cell // G, s.model.cell_y)):
        x, a = r[..., axis], a[:, None]
        tol = 1e-9 * a
        expect(
            (x >= index * a - tol) & (x <= (index + 1) * a + tol), "a particle is outside its cell"
        )
    if config.walls:
        radius = 0.5 * np.where(batch >= config.particles, s.model.contact[:, 2:3],
                                s.model.contact[:, :1])  # fmt: skip
        y, H = r[..., 1], s.model.height[:, None]
        expect((y >= radius - tol) & (y <= H - radius + tol), "a disk is outside the walls")
        expect(p.image[..., 1] == 0, "a disk has crossed a wall")
    expect(p.count >= 0, "a collision counter is negative")
    expect(np.isfinite(s.clock) & (s.clock <= 0), "the clock is not at or before 0")
    expect(np.all(np.isinf(ev.time[:, P:]) & (ev.time[:, P:] > 0)), "a padding event is not +inf")
    expect(~np.isnan(ev.time) & (ev.time >= s.clock[:, None]), "an event comes before the clock")
    kinds = (COLLISION, CROSS_X, CROSS_Y) + ((WALL,) if config.walls else ())
    expect(np.isin(ev.kind, kinds), "an event's kind is unknown")
    collides = ev.kind == COLLISION
    partner = np.where(collides, ev.partner, 0)
    expect((ev.partner >= -1) & (ev.partner < P), f"an event's partner is outside [-1, {P})")
    expect(~collides | ((ev.partner >= 0) & (ev.partner != batch)), "a collision has no partner")
    expect(~collides | ((ev.partner_count >= 0) & (ev.partner_count <= p.count[rows, partner])),
           "a collision's partner counter is ahead of the partner's")  # fmt: skip
    blocks = ev.time.reshape(B, config.blocks, config.block)
    first = config.block * np.arange(config.blocks)
    expect((ev.block_arg >= first) & (ev.block_arg < first + config.block),
           "a block's earliest event is outside the block")  # fmt: skip
    expect(ev.block_min == blocks.min(axis=2), "a block minimum is not its block's")
    expect(
        ev.time[rows, ev.block_arg] == ev.block_min, "a block's earliest event is not its minimum"
    )
    ticks = done - start
    expect(s.tick == ticks, f"{ticks} samples are done since the restart, not {s.tick.ravel()[0]}")
    expect(np.isclose(s.time, ticks * s.model.dt_sample, rtol=1e-9), "the observed time is wrong")
    t = s.tally
    for f in (f.name for f in dataclasses.fields(Tally) if f.name != "virial"):
        expect(getattr(t, f) >= 0, f"the tally of {f} is negative")
    expect(np.isfinite(t.virial), "the virial is not finite")
    expect((s.health.overflow == 0) & (s.health.stalls == 0),
           "its run is invalid (a cell overflow or a stalled interval)")  # fmt: skip
    check_observed((s.msd, s.vacf), s.sums, config, 0, ticks - 1)
    c = s.cloud
    expect(
        c.samples == len(range(0, ticks, config.origin_every)), "the profiles' samples are wrong"
    )
    expect(np.isfinite(c.v2), "the profiles are not finite")
    expect(c.counts >= 0, "a profile count is negative")
    if config.walls:
        col, K = s.column, config.column_blocks
        expect(col.samples == ticks, "the profiles in y do not hold every sample")
        length = col.length
        expect((length >= 1) & (length & (length - 1) == 0), "a profile block is not 2^k long")
        expect((-(-col.samples // length) <= K) & ((col.samples > K * length // 2) | (length == 1)),
               "the profile blocks do not fit their samples")  # fmt: skip
        expect(np.isfinite(col.sums) & (col.sums >= 0), "a profile in y is not finite or >= 0")
        expect(np.sum(col.sums[:, :, :2], axis=(1, 2, 3)) == P * ticks,
               "the profiles in y do not count every particle at every sample")  # fmt: skip
