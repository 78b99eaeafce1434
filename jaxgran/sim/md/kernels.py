"""The pieces both MD engines share: the kinds of event, the order of a cell's neighbours, the
prediction of a particle's earliest event (which :func:`.state.init` runs for both), and the
one :func:`record` of the samples into the observables (with the radial :func:`profile`).

JAX functions on the state's arrays; :mod:`.numba_engine` compiles its own prediction with the
same arithmetic (:mod:`.geometry`) and hands its samples to :func:`record`.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np

from .geometry import drift, exit_time, fall, fall_speed, fall_time, image, rise_time

if TYPE_CHECKING:
    from .state import Config, Model, Particles, State

COLLISION, CROSS_X, CROSS_Y, WALL = 0, 1, 2, 3  # the kinds of a predicted event (WALL: a hard
# wall of the box, Config.walls)
DX = np.array([-1, 0, 1] * 3)  # the 3 × 3 cells around a cell: x offsets
DY = np.repeat([-1, 0, 1], 3)  # and y offsets, x fastest


def neighbours(G, Gy=None):
    """(G Gy, 9) the 3 × 3 cells around each cell of a periodic grid of G cells along x and
    ``Gy`` (default G) along y, in the order (:data:`DX`, :data:`DY`) of :func:`predict`
    (between walls the rows beyond the floor and the ceiling are never entered)."""
    Gy = G if Gy is None else Gy
    c = np.arange(G * Gy)
    return ((c[:, None] % G + DX) % G + G * ((c[:, None] // G + DY) % Gy)).astype(np.int64)


def predict(p: Particles, m: Model, config: Config, k, t):
    """Earliest event of particle ``k`` from time ``t``: (time, kind, partner, partner's
    counter). Pair k–j at contact distance σ_kj with d = r_j − r_k (nearest image) and
    u = v_j − v_k meet at t + δ, δ = (d² − σ²)/(−d·u + √((d·u)² − u²(d² − σ²))) if d·u < 0 and
    the root is real; an approaching pair already inside contact (round-off) meets at once.
    The 3 × 3 cells around k are read as 9 contiguous blocks of slots. Between walls
    (``config.walls``) in gravity the pair is the same, at the velocities at t, and the wall
    of the box a fourth kind of event (:mod:`.geometry`); the box has sides L (x, periodic)
    and H (y), its cells a and a_y."""
    G, N, L = config.grid, config.particles, m.box
    c = p.cell[k]
    cx, cy = c % G, c // G
    nbr = (cx + DX) % G + G * ((cy + DY) % config.grid_y)
    cand = p.members[nbr].reshape(-1)
    x, y, vx, vy, t_ref = p.slots[nbr].reshape(-1, 5).T
    xk, yk, vxk, vyk, t_k = p.slots[c, jnp.minimum(p.slot[k], config.capacity - 1)]
    if config.walls:  # static: the periodic program below is the one of before
        g, dt_k = m.gravity, t - t_k
        xk, yk, vyk = drift(xk, vxk, dt_k), fall(yk, vyk, dt_k, g), fall_speed(vyk, dt_k, g)
        dx, dy = image(drift(x, vx, t - t_ref) - xk, L), fall(y, vy, t - t_ref, g) - yk
        ux, uy = vx - vxk, fall_speed(vy, t - t_ref, g) - vyk
    else:
        xk, yk = drift(xk, vxk, t - t_k), drift(yk, vyk, t - t_k)
        # component by component: XLA's CPU reductions over an axis of length 2 are loops
        dx, dy = image(drift(x, vx, t - t_ref) - xk, L), image(drift(y, vy, t - t_ref) - yk, L)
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
    if config.walls:
        g, qy = m.gravity, yk - cy * m.cell_y
        r, H = 0.5 * jnp.where(tk, m.contact[2], m.contact[0]), m.height
        times = jnp.stack([
            dt[n],
            jnp.maximum(exit_time(xk - cx * m.cell, vxk, m.cell), 0.0),
            jnp.minimum(rise_time(m.cell_y - qy, vyk, g), fall_time(qy, vyk, g)),
            jnp.minimum(rise_time(H - r - yk, vyk, g), fall_time(yk - r, vyk, g)),
        ])  # fmt: skip
    else:
        wall = [exit_time(xk - cx * m.cell, vxk, m.cell), exit_time(yk - cy * m.cell, vyk, m.cell)]
        times = jnp.stack([dt[n], *jnp.maximum(jnp.stack(wall), 0.0)])
    kind = jnp.argmin(times).astype(jnp.int32)
    partner = jnp.where(kind == COLLISION, cand[n], -1)
    return t + times[kind], kind, partner, p.count[jnp.maximum(cand[n], 0)]


def profile(r, v2, centres, box, config: Config):
    """(2: counts, Σ v², cloud_bins): the gas particles (ids < N, not a centre itself) around
    the particles ``centres``, by distance bin ⌊|r_j − r_c|/w⌋ (minimum image) below
    cloud_bins, summed over the centres; ``r`` (P, 2) positions at one time, ``v2`` (P,)."""
    gas = jnp.arange(config.particles)
    d = image(r[: config.particles][None] - r[centres][:, None], box)
    k = jnp.floor(jnp.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2) / config.cloud_width).astype(int)
    keep = (k < config.cloud_bins) & (gas[None] != jnp.asarray(centres)[:, None])
    k = jnp.where(keep, k, config.cloud_bins)  # the bin past the last one is dropped
    weights = jnp.stack([jnp.ones_like(d[..., 0]), jnp.broadcast_to(v2[:config.particles],
                                                                     k.shape)])  # fmt: skip
    out = (
        jnp.zeros((2, config.cloud_bins + 1), r.dtype).at[:, k.ravel()].add(weights.reshape(2, -1))
    )
    return out[:, :-1]


def record(s: State, config: Config, tracers, means, histogram, column=None) -> State:
    """Add one sample to the MSD, the VACF, the running sums and the radial profiles (both
    engines): the tracers' unwrapped positions and velocities ``tracers`` (N0, 4), ``means`` =
    (⟨v²⟩, ⟨v⁴⟩ of the gas, ⟨v²⟩ of the tracers; the tracers' ⟨v⁴⟩ is taken here, from
    ``tracers``) and the :func:`profile` of each kind of centre ``histogram`` (2, 2,
    cloud_bins) (used at time origins only); between walls, the histogram in y ``column``
    (5, column_bins) to the :class:`.state.Column`."""
    if s.column is not None:
        s = dataclasses.replace(s, column=s.column.record(column))
    v02 = tracers[:, 2] ** 2 + tracers[:, 3] ** 2
    means = (means[0], means[1], means[2], jnp.mean(v02**2))
    return dataclasses.replace(
        s,
        msd=s.msd.record(s.tick, tracers[:, :2], config),
        vacf=s.vacf.record(s.tick, tracers[:, 2:], config),
        tick=s.tick + 1,
        sums=s.sums.record(means, s.model.mass_ratio, config.particles, config.tracers),
        cloud=s.cloud.record(s.tick, histogram, config),
    )
