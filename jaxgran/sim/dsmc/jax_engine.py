"""The DSMC's JAX engine: every replica's step in lockstep under ``vmap``, traceable, for
``jit``/``vmap`` over parameter points and for accelerators.

A step's candidates are processed as if one after the other, in slot order (chunks of
``width_gg`` gas then ``width_tg`` tracer slots), each with the velocities left by the earlier
ones. This is done in parallel rounds: a candidate runs in a round once no earlier pending
candidate changes either of its particles (so every round changes disjoint particles); after
the first round the few candidates left are compacted and their rounds run on a short list. No
collision is lost or applied twice, and the result is exactly that of the sequential loop
(tested). Under ``vmap`` the replicas run these loops in lockstep, with batch-wide loop
conditions (``psum`` over the named axis), so that XLA updates the velocities in place instead
of wrapping each loop body in a select that copies them.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ...collisions import collide_tracer
from ..driver import COMPILER_OPTIONS, compiled_chunks, lockstep
from .state import Config, Model, State, observe, snapshot


def _draw(key, config: Config):
    """One chunk of candidate slots: ``width_gg`` gas pairs (a ≠ b uniform) then
    ``width_tg`` tracer–gas pairs (ids N + tracer, gas), and a uniform u in (0, 1) each, from
    one block of 32-bit words (a, b by modulo: bias below N/2³²; u with 24 bits, exact in
    float32)."""
    N, N0, Kg, Kt = config.particles, config.tracers, config.width_gg, config.width_tg
    bits = jax.random.bits(key, (3, Kg + Kt), jnp.uint32)
    tracer = jnp.arange(Kg + Kt) >= Kg
    a = (bits[0] % jnp.where(tracer, N0, N).astype(jnp.uint32)).astype(jnp.int32)
    b = (bits[1] % jnp.where(tracer, N, N - 1).astype(jnp.uint32)).astype(jnp.int32)
    b = b + (~tracer & (b >= a))  # a gas pair's b is uniform among the other N - 1
    dtype = jnp.zeros(()).dtype
    u = (bits[2] >> 8).astype(dtype) * 2.0**-24 + 2.0**-25
    return jnp.where(tracer, a + N, a), b, u


def _unit_vector(g, speed, x):
    """σ̂ with density ∝ Θ(σ̂·g)(σ̂·g) on the circle, from x uniform in (−1, 1)."""
    gh = g / jnp.where(speed > 0, speed, 1.0)[..., None]
    perp = jnp.stack([-gh[..., 1], gh[..., 0]], axis=-1)
    x = jnp.clip(x, -1.0, 1.0)[..., None]
    return jnp.sqrt(1.0 - x**2) * gh + x * perp


class StepTally(NamedTuple):
    """What a step's collisions change besides the velocities."""

    gg: jax.Array  # gas-gas collisions
    tg: jax.Array  # tracer-gas collisions
    bad: jax.Array  # candidates whose |g| exceeded the majorant
    moments: jax.Array  # (4,) change of State.moments
    speed2: jax.Array  # (2,) largest new |v|² of the gas and of the tracers


def _round(V, cand, pending, seen, m: Model, config: Config):
    """Process every pending candidate that no earlier pending candidate (in slot order)
    conflicts with (:func:`_ready`): ready candidates change disjoint particles, so they run at
    once (:func:`_collide_ready`) and give what the sequential loop gives."""
    ready = _ready(cand, pending, config)
    V, seen = _collide_ready(V, cand, ready, seen, m, config)
    return V, pending & ~ready, seen


def _writes_b(tracer, config: Config):
    """Whether a candidate changes its particle b: a gas pair, or a tracer that kicks."""
    return ~tracer if not config.kick else jnp.ones_like(tracer)


def _ready(cand, pending, config: Config):
    """The pending candidates that no earlier pending candidate changes a particle of: each
    marks the particles it changes (a, and b if :func:`_writes_b`) in a table indexed by id
    (by id mod 2^k ≥ 16 n for a short list), and is ready when no earlier candidate marked the
    entry of a or of b; two ids that share an entry only delay the later candidate."""
    a, b, _, _, tracer = cand
    n = a.shape[0]
    slot = jnp.arange(n, dtype=jnp.int32)
    ids = config.particles + config.tracers
    size = 1 << (16 * n - 1).bit_length()
    ha, hb = (a, b) if size >= ids else (a & (size - 1), b & (size - 1))
    size = min(size, ids)

    first = jnp.full(size, n, jnp.int32).at[ha].min(jnp.where(pending, slot, n))
    first = first.at[hb].min(jnp.where(pending & _writes_b(tracer, config), slot, n))
    return pending & (first[ha] >= slot) & (first[hb] >= slot)


def _collide_ready(V, cand, ready, seen, m: Model, config: Config):
    """Accept and collide the ``ready`` candidates, all from the velocities ``V`` as they are
    (so they must change disjoint particles), and write the new velocities back. ``seen``
    collects, slot by slot, what the tally needs (reduced once per chunk: small reductions are
    slow on XLA's CPU backend)."""
    a, b, r, w, tracer = cand
    n = a.shape[0]
    writes_b = _writes_b(tracer, config)
    # one gather and one scatter whose update depends on it, so that XLA updates V in place
    ab = jnp.concatenate([a, b])
    vab = V[ab]
    va, vb = vab[:n], vab[n:]
    g = va - vb
    speed = jnp.sqrt(g[:, 0] ** 2 + g[:, 1] ** 2)
    hit = ready & (r < speed)
    sigma = _unit_vector(g, speed, 2.0 * r / jnp.where(hit, speed, 1.0) - 1.0)
    # a gas pair is a tracer pair with M = M0 = 1/2 (collisions.collide_tracer)
    new_a, new_b = collide_tracer(
        va,
        vb,
        sigma,
        jnp.where(tracer, m.alpha0, m.alpha)[:, None],
        jnp.where(tracer, m.delta0, m.delta)[:, None],
        jnp.where(tracer, m.M, 0.5)[:, None],
        jnp.where(writes_b, jnp.where(tracer, m.M0, 0.5), 0.0)[:, None],
    )
    hit2 = jnp.concatenate([hit, hit])
    new = jnp.where(hit2[:, None], jnp.concatenate([new_a, new_b]), vab)
    V = V.at[ab].add(new - vab)
    s_old = vab[:, 0] ** 2 + vab[:, 1] ** 2
    s_new = new[:, 0] ** 2 + new[:, 1] ** 2
    hits, bad, d2, d4, top = seen
    seen = (
        hits | hit,
        bad | (ready & (speed > w)),
        d2 + (s_new - s_old),
        d4 + (s_new**2 - s_old**2),
        jnp.maximum(top, jnp.where(hit2, s_new, 0.0)),
    )
    return V, seen


def _unseen(n, dtype):
    """``seen`` of :func:`_round` before any round: (hit, bad, Δ|v|², Δ|v|⁴, new |v|²)."""
    no, zero = jnp.zeros(n, bool), jnp.zeros(2 * n, dtype)
    return no, no, zero, zero, zero


def _tally(seen, cand, config: Config) -> StepTally:
    a, b, _, _, tracer = cand
    hits, bad, d2, d4, top = seen
    gas = jnp.concatenate([a, b]) < config.particles
    return StepTally(
        jnp.sum(hits & ~tracer, dtype=jnp.int32),
        jnp.sum(hits & tracer, dtype=jnp.int32),
        jnp.sum(bad, dtype=jnp.int32),
        jnp.stack(
            [
                jnp.sum(jnp.where(gas, d2, 0.0)),
                jnp.sum(jnp.where(gas, d4, 0.0)),
                jnp.sum(jnp.where(gas, 0.0, d2)),
                jnp.sum(jnp.where(gas, 0.0, d4)),
            ]
        ),
        jnp.stack([jnp.max(jnp.where(gas, top, 0.0)), jnp.max(jnp.where(gas, 0.0, top))]),
    )


def _add(t: StepTally, o: StepTally) -> StepTally:
    return StepTally(
        t.gg + o.gg,
        t.tg + o.tg,
        t.bad + o.bad,
        t.moments + o.moments,
        jnp.maximum(t.speed2, o.speed2),
    )


def _any(x, axes):
    """Whether any element of ``x`` is true, across the named ``vmap`` axes too: a loop
    condition that is the same for the whole batch, so ``vmap`` does not wrap the loop body in
    a select (which copied the velocities every round)."""
    x = jnp.any(x)
    return jax.lax.psum(x.astype(jnp.int32), axes) > 0 if axes else x


def _majorants(s: State):
    """w = 2 v_max + 2Δ ≥ |g| of a gas pair, w0 = v0_max + v_max + 2Δ0 of a tracer–gas pair,
    from the tracked speed bounds (module docstring)."""
    bound = s.particles.speed2_bound
    vmax, vtmax = jnp.sqrt(bound[0]), jnp.sqrt(bound[1])
    return 2.0 * vmax + 2.0 * s.model.delta, vtmax + vmax + 2.0 * s.model.delta0


def _collide_all(s: State, config: Config, key, axes=()):
    """One step's collisions (see the module docstring): floor(E + carry) candidates of each
    kind at the majorant rate (the fraction carried to the next step), drawn in chunks of
    ``width_gg`` gas and ``width_tg`` tracer slots from ``fold_in(key, chunk)`` and processed
    as if one after the other in slot order, in dependency rounds."""
    m = s.model
    Kg, Kt = config.width_gg, config.width_tg
    w, w0 = _majorants(s)
    expected = jnp.stack([m.rate_gg * w, m.rate_tg * w0]) + s.carry
    n_cand = jnp.floor(expected)
    tracer = jnp.arange(Kg + Kt) >= Kg
    index = jnp.concatenate([jnp.arange(Kg), jnp.arange(Kt)])
    limit = jnp.where(tracer, n_cand[1], n_cand[0])
    majorant = jnp.where(tracer, w0, w)
    chunks = jnp.maximum(jnp.ceil(n_cand[0] / Kg), jnp.ceil(n_cand[1] / Kt))

    def rounds(V, cand, pending):
        """Dependency rounds until every pending candidate of ``cand`` is done."""
        V, _, seen = jax.lax.while_loop(
            lambda x: _any(x[1], axes),
            lambda x: _round(x[0], cand, x[1], x[2], m, config),
            (V, pending, _unseen(pending.shape[0], V.dtype)),
        )
        return V, _tally(seen, cand, config)

    left = (Kg + Kt) // 8 + 8

    def leftover(carry):
        """The first ``left`` still pending candidates, compacted, to the end."""
        V, cand, pending, tally = carry
        idx = jnp.nonzero(pending, size=left, fill_value=Kg + Kt)[0]
        sub = tuple(jnp.take(x, idx, mode="clip") for x in cand)
        V, t = rounds(V, sub, jnp.take(pending, idx, mode="fill", fill_value=False))
        return V, cand, pending.at[idx].set(False, mode="drop"), _add(tally, t)

    def chunk(carry):
        V, c, tally = carry
        a, b, u = _draw(jax.random.fold_in(key, c), config)
        cand = (a, b, u * majorant, majorant, tracer)
        pending = c * jnp.where(tracer, Kt, Kg) + index < limit
        V, pending, seen = _round(V, cand, pending, _unseen(Kg + Kt, V.dtype), m, config)
        tally = _add(tally, _tally(seen, cand, config))
        V, _, _, tally = jax.lax.while_loop(
            lambda x: _any(x[2], axes), leftover, (V, cand, pending, tally)
        )
        return V, c + 1, tally

    i, f = jnp.zeros((), jnp.int32), jnp.zeros(4, s.particles.vel.dtype)
    V, _, tally = jax.lax.while_loop(
        lambda x: _any(x[1] < chunks, axes),
        chunk,
        (s.particles.vel, i, StepTally(i, i, i, f, f[:2])),
    )
    return V, tally, expected - n_cand


def step(s: State, config: Config, axes=()) -> State:
    """Advance one time step: collisions, then free flight of the tracers with their new
    velocities (a first-order splitting; in this order the flight reads the velocities after
    the collision loop, so XLA can update them in place), then the observables. The speed
    bounds grow with every collision's new speeds and are recomputed exactly, with the gas
    moments, once per mean free time (``axes``: the names of the ``vmap`` axes it runs
    under, for batch-wide loop conditions)."""
    m, p = s.model, s.particles
    key, sub = jax.random.split(s.key)
    vel, tally, carry = _collide_all(s, config, sub, axes)
    k = s.step + 1
    s = dataclasses.replace(
        s,
        particles=dataclasses.replace(
            p,
            vel=vel,
            rt=p.rt + vel[config.particles :] * m.dt,  # free flight with the new velocities
            speed2_bound=jnp.maximum(p.speed2_bound, tally.speed2),
            moments=p.moments + tally.moments,
        ),
        carry=carry,
        key=key,
        step=k,
        time=s.time + m.dt,
        tally=dataclasses.replace(
            s.tally,
            collisions_gg=s.tally.collisions_gg + tally.gg,
            collisions_tg=s.tally.collisions_tg + tally.tg,
            violations=s.tally.violations + tally.bad,
        ),
    )
    s = jax.lax.cond(
        _any(k % config.steps_per_collision == 0, axes),
        lambda s: snapshot(s, config),
        lambda s: s,
        s,
    )
    return observe(s, config)


def _advance(s: State, config: Config, n_steps, axes=()) -> State:
    return jax.lax.fori_loop(0, n_steps, lambda _, x: step(x, config, axes), s)


def advance(s: State, config: Config, n_steps) -> State:
    """Run ``n_steps`` steps (static or traced) of states with any leading batch axes
    (replicas, parameter points), in lockstep over the batch (``vmap``, loop conditions
    batch-wide), split over the local devices (:func:`jaxgran.sim.driver.lockstep`)."""
    run = jax.vmap(lambda x: _advance(x, config, n_steps, ("batch",)), axis_name="batch")
    return lockstep(run, s, s.step.shape)


_advance_jit = jax.jit(advance, static_argnums=1, compiler_options=COMPILER_OPTIONS)


def chunked(config: Config):
    """``advance(s, n)`` for the driver: one compiled program for every chunk length."""
    return compiled_chunks(_advance_jit, config)
