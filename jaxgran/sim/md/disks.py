"""Where a state's disks are: per-particle arrays, positions at a time, the radii, and the
closest gaps between disks and to the walls (O(P²): for tests and checks)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax.numpy as jnp

from .geometry import drift, fall, image

if TYPE_CHECKING:
    from .state import Config, Model, State

__all__ = ["min_gap", "per_particle", "positions", "radii", "wall_gap"]


def per_particle(s: State):
    """Per-particle arrays (r, v, t_ref): positions (P, 2) in the box frame at the particles'
    own times t_ref (P,), velocities (P, 2); gas first, then the tracers."""
    p = s.particles
    rows = p.slots[p.cell, jnp.minimum(p.slot, p.members.shape[-1] - 1)]
    return rows[:, :2], rows[:, 2:4], rows[:, 4]


def positions(s: State, t=None):
    """Positions (P, 2) at time ``t`` (default: the state's clock), box frame, not wrapped."""
    r, v, t_ref = per_particle(s)
    dt = (s.clock if t is None else t) - t_ref
    return jnp.stack([drift(r[:, 0], v[:, 0], dt), fall(r[:, 1], v[:, 1], dt, s.model.gravity)], -1)


def min_gap(s: State, config: Config):
    """min over pairs of (distance − contact distance) at the state's clock (O(P²): for tests
    and checks); negative means an overlap."""
    m, N = s.model, config.particles
    r = positions(s)
    d = r[:, None, :] - r[None, :, :]
    d = jnp.stack([image(d[..., 0], m.box), d[..., 1]], -1) if config.walls else image(d, m.box)
    kind = (jnp.arange(config.total) >= N).astype(jnp.int32)
    gap = jnp.sqrt(jnp.sum(d * d, -1)) - m.contact[kind[:, None] + kind[None, :]]
    return jnp.min(jnp.where(jnp.eye(config.total, dtype=bool), jnp.inf, gap))


def radii(m: Model, config: Config):
    """(P,) the disks' radii: ½ for the gas, ω/2 for the tracers."""
    return 0.5 * jnp.concatenate([jnp.full(config.particles, m.contact[0]),
                                  jnp.full(config.tracers, m.contact[2])])  # fmt: skip


def wall_gap(s: State, config: Config):
    """min over disks of their distance to the walls, y − r and H − r − y, at the state's clock
    (between walls only); negative means a disk inside a wall."""
    y, r = positions(s)[:, 1], radii(s.model, config)
    return jnp.min(jnp.minimum(y - r, s.model.height - r - y))
