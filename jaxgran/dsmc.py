"""Direct simulation Monte Carlo of the homogeneous Enskog equation of the Δ-model (Sec. 6).

Units: m = σ = 1, and Δ = Δ*(α) of Eq. (1.17), so that the predicted HSS temperature is
T = mΔ²/(2Δ*²) = 1/2 (thermal speed v0 = 1); an elastic gas (α = 1, Δ = 0) keeps T = 1/2.
The density enters only through the collision rates, n σ² = 4φ/π with the Enskog factors χ
and χ0 (Eqs. 4.11, 4.12); there is no spatial grid. The time step is 1/``steps_per_collision``
of the mean free time τ = 1/ν_c of the gas at that temperature, ν_c = √(2π) χ n σ v0.

Collisions (NTC-style majorant sampling). The Enskog collision rate of a pair is
(σ̄χ/A) ∫dσ̂ Θ(σ̂·g)(σ̂·g) = (σ̄χ/A) 2|g| in 2-D. Each step draws ``capacity`` candidate slots per
kind, each active with probability q = E/capacity, where E is the expected number of candidates
at the majorant w ≥ |g|: E = (N−1) χ n w dt for gas pairs (i ≠ j uniform) and
E = 2 N0 σ̄ χ0 n w0 dt for tracer–gas pairs. A candidate is accepted with probability |g|/w and
then takes its σ̂ from the exact distribution ∝ Θ(σ̂·g)(σ̂·g): σ̂ = √(1−x²) ĝ + x ĝ⊥ with x uniform
in (−1, 1). This is the scheme "uniform σ̂, accept with Θ(σ̂·g)(σ̂·g)/w" with the σ̂ integral done
exactly, so π times fewer candidates are needed for the same collisions. The majorant is recomputed
every step from the current speeds, w = 2 max|v| + 2Δ (w0 = max|v0| + max|v| + 2Δ0), so it
bounds |g|; a candidate with |g| > w (possible only after several kicks in one step) and a step
whose q would exceed 1 are counted in ``violations`` (zero in every test run).
Gas pairs collide by Eqs. (1.1)–(1.2); a tracer and a gas particle by Eqs. (2.2.1bis)–(2.2.2bis),
the gas partner unchanged unless ``kick`` (the paper's single tracer that also kicks).

Candidates that share a particle in one step: the step's candidates are processed as if one
after the other, in slot order, each with the velocities left by the earlier ones. This is done
in parallel rounds: a candidate runs in a round once no earlier pending candidate touches
either of its particles (so every round updates disjoint particles), so no collision is lost or
applied twice, and the result is exactly that of the sequential loop (tested).

Observables, stored without trajectories: tracer mean-square displacement on a log-spaced lag
grid, averaged over tracers and time origins (separately for ``groups`` groups of tracers, for
error bars), gas and tracer temperatures, the gas kurtosis a2, collision counts.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from . import gas, tracer
from ._simulation import (
    LagGrid,
    batch_points,
    common_observables,
    default_groups,
    kinetic_moments,
    log_lags,
    msd_empty,
    msd_record,
    results,
    simulate,
)
from .checks import check_params, require
from .collisions import collide_gas, collide_tracer
from .params import Params

__all__ = ["Config", "Model", "State", "init", "make_config", "measure", "run", "step"]

SQRT_2PI = math.sqrt(2.0 * math.pi)


@dataclass(frozen=True)
class Config(LagGrid):
    """Static sizes of a simulation (hashable: part of the compiled program); the lag grid is
    in time steps."""

    particles: int = 4000
    tracers: int = 400
    capacity_gg: int = 1024
    capacity_tg: int = 128
    kick: bool = False
    steps_per_collision: int = 50


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Model:
    """Per-parameter-point constants (pytree leaves, so ``vmap`` maps over points)."""

    alpha: jax.Array
    alpha0: jax.Array
    M: jax.Array
    M0: jax.Array
    mass_ratio: jax.Array
    delta: jax.Array
    delta0: jax.Array
    dt: jax.Array
    rate_gg: jax.Array  # expected gas-pair candidates per step per unit majorant
    rate_tg: jax.Array  # expected tracer-gas candidates per step per unit majorant
    n_sigma2: jax.Array


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class State:
    """The simulation state (a pytree): velocities, tracer positions, key, clocks, counters
    and the running sums of the observables."""

    model: Model
    v: jax.Array  # (N, 2) gas velocities
    vt: jax.Array  # (N0, 2) tracer velocities
    rt: jax.Array  # (N0, 2) unwrapped tracer positions
    key: jax.Array
    step: jax.Array
    time: jax.Array
    collisions_gg: jax.Array
    collisions_tg: jax.Array
    violations: jax.Array
    origin_r: jax.Array  # (K, N0, 2) positions at the time origins
    origin_step: jax.Array  # (K,) step of each origin (-1: unused)
    msd_sum: jax.Array  # (groups, L) sums of |r(t0+lag) - r(t0)|^2 over tracers of a group
    msd_count: jax.Array  # (L,) number of origins summed per lag
    samples: jax.Array
    T_sum: jax.Array
    T0_sum: jax.Array
    a2_sum: jax.Array


def _speed_caps(p):
    """Static upper estimates of the speeds (units v0 = 1) used to size the candidate slots."""
    g0 = np.asarray(tracer.gamma0(p))
    v_gas = 5.0
    v_tr = 5.0 * np.sqrt(g0 / np.asarray(p.mass_ratio))
    return v_gas, v_tr


def make_config(
    p: Params,
    *,
    particles=4000,
    tracers=400,
    lags=None,
    max_lag=None,
    origin_every=None,
    groups=None,
    kick=False,
    steps_per_collision=50,
) -> Config:
    """A :class:`Config` able to run every parameter point of ``p`` (its fields may be arrays
    of points): the candidate capacities bound E at the largest likely majorant."""
    p = check_params(p)
    require(p.phi, lambda x, xp: x > 0, "the DSMC needs a density n sigma^2 > 0 (phi > 0)")
    if particles < 2:
        raise ValueError(f"particles must be >= 2, got {particles}")
    if tracers < 1:
        raise ValueError(f"tracers must be >= 1, got {tracers}")
    if groups is None:
        groups = default_groups(tracers)
    if tracers % groups:
        raise ValueError(f"tracers must be a multiple of groups={groups}, got {tracers}")
    if kick and tracers != 1:
        raise ValueError("kick=True (tracers that kick their partners) needs tracers = 1")
    if steps_per_collision < 1:
        raise ValueError(
            f"steps_per_collision must be >= 1 (a time step no longer than the mean collision "
            f"time), got {steps_per_collision}"
        )
    v_gas, v_tr = _speed_caps(p)
    ds = np.asarray(gas.delta_star(p.alpha))
    d0 = np.asarray(p.lam) * ds
    w = 2 * v_gas + 2 * ds
    w0 = v_tr + v_gas + 2 * d0
    chi_ratio = np.asarray(tracer.chi0(p.phi, p.size_ratio)) / np.asarray(gas.chi(p.phi))
    sigma_bar = 0.5 * (1 + np.asarray(p.size_ratio))
    e_gg = (particles - 1) * np.max(w) / (steps_per_collision * SQRT_2PI)
    e_tg = 2 * tracers * np.max(sigma_bar * chi_ratio * w0) / (steps_per_collision * SQRT_2PI)
    if max_lag is None:
        max_lag = 100 * steps_per_collision
    lags = log_lags(max_lag) if lags is None else tuple(int(x) for x in lags)
    if origin_every is None:
        origin_every = max(1, steps_per_collision)
    return Config(
        particles=particles,
        tracers=tracers,
        capacity_gg=int(math.ceil(1.2 * e_gg + 4 * math.sqrt(e_gg) + 8)),
        capacity_tg=int(math.ceil(1.2 * e_tg + 4 * math.sqrt(e_tg) + 8)),
        lags=lags,
        origin_every=int(origin_every),
        groups=groups,
        kick=kick,
        steps_per_collision=int(steps_per_collision),
    )


def model(p: Params, config: Config) -> Model:
    """The constants of the simulation at parameter point ``p`` (traceable)."""
    n = gas.reduced_density(p.phi)  # n sigma^2, Eq. (1.14)
    ds = gas.delta_star(p.alpha)
    chi = gas.chi(p.phi)
    tau = 1.0 / (SQRT_2PI * chi * n)  # v0 = 1
    dt = tau / config.steps_per_collision
    chi0 = tracer.chi0(p.phi, p.size_ratio)
    return Model(
        alpha=jnp.asarray(p.alpha, float),
        alpha0=jnp.asarray(p.alpha0, float),
        M=jnp.asarray(p.M, float),
        M0=jnp.asarray(p.M0, float),
        mass_ratio=jnp.asarray(p.mass_ratio, float),
        delta=ds,
        delta0=p.lam * ds,
        dt=dt,
        rate_gg=(config.particles - 1) * chi * n * dt,
        rate_tg=2.0 * config.tracers * p.sigma_bar * chi0 * n * dt,
        n_sigma2=n,
    )


def init(p: Params, config: Config, key) -> State:
    """Gas at the HSS temperature T = 1/2 of Eq. (1.17) with zero total momentum; tracers
    at γ0 T (Eq. 2.6.2) at the origin. Traceable in ``p`` and ``key``."""
    m = model(p, config)
    k_gas, k_tr, key = jax.random.split(key, 3)
    v = jax.random.normal(k_gas, (config.particles, 2)) * math.sqrt(0.5)
    v = v - v.mean(axis=0)
    g0 = tracer.gamma0(p)
    vt = jax.random.normal(k_tr, (config.tracers, 2)) * jnp.sqrt(0.5 * g0 / m.mass_ratio)
    return _fresh_observables(
        State(
            model=m,
            v=v,
            vt=vt,
            rt=jnp.zeros_like(vt),
            key=key,
            step=jnp.zeros((), jnp.int32),
            time=jnp.zeros(()),
            collisions_gg=jnp.zeros((), jnp.int32),
            collisions_tg=jnp.zeros((), jnp.int32),
            violations=jnp.zeros((), jnp.int32),
            origin_r=None,
            origin_step=None,
            msd_sum=None,
            msd_count=None,
            samples=None,
            T_sum=None,
            T0_sum=None,
            a2_sum=None,
        ),
        config,
    )


def _fresh_observables(s: State, config: Config) -> State:
    """Zero the running sums (used after equilibration): observables restart at this step."""
    origin_r, origin_step, msd_sum, msd_count = msd_empty(config, config.tracers)
    return dataclasses.replace(
        s,
        origin_r=origin_r,
        origin_step=origin_step,
        msd_sum=msd_sum,
        msd_count=msd_count,
        samples=jnp.zeros(()),
        T_sum=jnp.zeros(()),
        T0_sum=jnp.zeros(()),
        a2_sum=jnp.zeros(()),
        collisions_gg=jnp.zeros((), jnp.int32),
        collisions_tg=jnp.zeros((), jnp.int32),
        violations=jnp.zeros((), jnp.int32),
        time=jnp.zeros(()),
    )


def _candidates(key, n_slots, n_a, n_b, distinct):
    """Uniform candidate pairs (a, b) and one more uniform per slot, all from one block of
    uniforms (cheaper than integer draws on CPU)."""
    u = jax.random.uniform(key, (3, n_slots))
    a = jnp.minimum((u[0] * n_a).astype(jnp.int32), n_a - 1)
    if distinct:  # b uniform among the other n_b - 1 particles
        b = jnp.minimum((u[1] * (n_b - 1)).astype(jnp.int32), n_b - 2)
        b = b + (b >= a)
    else:
        b = jnp.minimum((u[1] * n_b).astype(jnp.int32), n_b - 1)
    return a, b, u[2]


def _unit_vector(g, speed, x):
    """σ̂ with density ∝ Θ(σ̂·g)(σ̂·g) on the circle, from x uniform in (−1, 1)."""
    gh = g / jnp.where(speed > 0, speed, 1.0)[..., None]
    perp = jnp.stack([-gh[..., 1], gh[..., 0]], axis=-1)
    x = jnp.clip(x, -1.0, 1.0)[..., None]
    return jnp.sqrt(1.0 - x**2) * gh + x * perp


def _collide_all(s: State, config: Config, key):
    """One step's collisions: draw the candidates and process them in dependency rounds."""
    m, N, N0 = s.model, config.particles, config.tracers
    Kg, Kt = config.capacity_gg, config.capacity_tg
    vmax = jnp.sqrt(jnp.max(jnp.sum(s.v**2, axis=-1)))
    vtmax = jnp.sqrt(jnp.max(jnp.sum(s.vt**2, axis=-1)))
    w = 2.0 * vmax + 2.0 * m.delta
    w0 = vtmax + vmax + 2.0 * m.delta0
    q_gg, q_tg = m.rate_gg * w / Kg, m.rate_tg * w0 / Kt
    k1, k2 = jax.random.split(key)
    ag, bg, ug = _candidates(k1, Kg, N, N, True)
    at, bt, ut = _candidates(k2, Kt, N0, N, False)
    # one list: particle ids 0..N-1 gas, N..N+N0-1 tracers; gas-gas slots first
    a = jnp.concatenate([ag, at + N])
    b = jnp.concatenate([bg, bt])
    # One uniform per slot does three jobs: the slot is active if u < q; then r = u/q is
    # uniform on (0, 1), the candidate is accepted if r w < |g|, and then r w/|g| is again
    # uniform on (0, 1) and independent of the rest: it sets σ̂.
    q = jnp.concatenate([jnp.full(Kg, q_gg), jnp.full(Kt, q_tg)])
    uniform = jnp.concatenate([ug, ut])
    majorant = jnp.concatenate([jnp.full(Kg, w), jnp.full(Kt, w0)])
    r = uniform / q * majorant  # accept if r < |g|
    is_tracer = jnp.arange(Kg + Kt) >= Kg
    pending = uniform < q
    overflow = jnp.maximum(q_gg, q_tg) > 1.0
    slot = jnp.arange(Kg + Kt)
    V = jnp.concatenate([s.v, s.vt])

    def round_(carry):
        V, pending, n_gg, n_tg, bad = carry
        first = jnp.full(N + N0, Kg + Kt).at[a].min(jnp.where(pending, slot, Kg + Kt))
        first = first.at[b].min(jnp.where(pending, slot, Kg + Kt))
        ready = pending & (first[a] == slot) & (first[b] == slot)
        va, vb = V[a], V[b]
        speed = jnp.sqrt(jnp.sum((va - vb) ** 2, axis=-1))
        hit = ready & (r < speed)
        sigma = _unit_vector(va - vb, speed, 2.0 * r / jnp.where(hit, speed, 1.0) - 1.0)
        ga, gb = collide_gas(va, vb, sigma, m.alpha, m.delta)
        ta, tb = collide_tracer(va, vb, sigma, m.alpha0, m.delta0, m.M, m.M0)
        new_a = jnp.where(is_tracer[:, None], ta, ga)
        new_b = jnp.where(is_tracer[:, None], tb if config.kick else vb, gb)
        V = V.at[a].add(jnp.where(hit[:, None], new_a - va, 0.0))
        V = V.at[b].add(jnp.where(hit[:, None], new_b - vb, 0.0))
        n_gg = n_gg + jnp.sum(hit & ~is_tracer, dtype=jnp.int32)
        n_tg = n_tg + jnp.sum(hit & is_tracer, dtype=jnp.int32)
        bad = bad + jnp.sum(ready & (speed > majorant), dtype=jnp.int32)
        return V, pending & ~ready, n_gg, n_tg, bad

    zero = jnp.zeros((), jnp.int32)
    V, _, n_gg, n_tg, bad = jax.lax.while_loop(
        lambda c: jnp.any(c[1]), round_, (V, pending, zero, zero, zero)
    )
    return V[:N], V[N:], n_gg, n_tg, bad + overflow.astype(jnp.int32)


def step(s: State, config: Config) -> State:
    """Advance one time step: free flight of the tracers, collisions, observables."""
    m = s.model
    key, sub = jax.random.split(s.key)
    rt = s.rt + s.vt * m.dt
    v, vt, n_gg, n_tg, bad = _collide_all(s, config, sub)
    k = s.step + 1
    s = dataclasses.replace(
        s,
        v=v,
        vt=vt,
        rt=rt,
        key=key,
        step=k,
        time=s.time + m.dt,
        collisions_gg=s.collisions_gg + n_gg,
        collisions_tg=s.collisions_tg + n_tg,
        violations=s.violations + bad,
    )
    return _observe(s, config)


def _observe(s: State, config: Config) -> State:
    origin_r, origin_step, msd_sum, msd_count = msd_record(
        (s.origin_r, s.origin_step, s.msd_sum, s.msd_count), s.step, s.rt, config
    )
    T, a2 = kinetic_moments(s.v)
    T0, _ = kinetic_moments(s.vt, s.model.mass_ratio)
    return dataclasses.replace(
        s,
        origin_r=origin_r,
        origin_step=origin_step,
        msd_sum=msd_sum,
        msd_count=msd_count,
        samples=s.samples + 1,
        T_sum=s.T_sum + T,
        T0_sum=s.T0_sum + T0,
        a2_sum=s.a2_sum + a2,
    )


def _advance(s: State, config: Config, n_steps: int) -> State:
    return jax.lax.fori_loop(0, n_steps, lambda _, x: step(x, config), s)


_advance_jit = jax.jit(
    jax.vmap(jax.vmap(_advance, (0, None, None)), (0, None, None)), static_argnums=(1, 2)
)
_fresh_jit = jax.jit(jax.vmap(jax.vmap(_fresh_observables, (0, None)), (0, None)), static_argnums=1)


def measure(s: State, config: Config, fit_from: float = 0.2) -> dict:
    """Observables of one replica (or of a state with leading batch axes, reduced over
    them): the MSD curve, and D0* from its long-time slope (see :func:`_simulation.fit_D0`:
    Eqs. 5.2, 5.2b, reduced like the theory); the error bar is the standard error over
    tracer groups (and replicas)."""
    s = jax.device_get(s)
    return dict(
        **common_observables(s, config, s.model.dt, fit_from),
        collisions=int(np.sum(s.collisions_gg) + np.sum(s.collisions_tg)),
        collisions_gg=int(np.sum(s.collisions_gg)),
        collisions_tg=int(np.sum(s.collisions_tg)),
        collision_frequency=2.0
        * float(np.sum(s.collisions_gg))
        / (config.particles * float(np.sum(s.time))),
        violations=int(np.sum(s.violations)),
    )


def run(
    p: Params,
    *,
    key=0,
    replicas=1,
    collision_times=200.0,
    equilibration=20.0,
    particles=4000,
    tracers=400,
    kick=False,
    steps_per_collision=50,
    chunk_collisions=10.0,
    progress=False,
    checkpoint=None,
    resume=None,
    lags=None,
):
    """Run the DSMC at the parameter point(s) ``p`` (fields scalar or 1-D arrays of points)
    for ``equilibration`` then ``collision_times`` mean free times, ``replicas`` independent
    replicas per point, in chunks of ``chunk_collisions`` mean free times. Returns
    ``(results, state, config)``; ``results`` is a list (one dict per point) of
    :func:`measure` outputs plus ``theory_D0`` (first Sonine, Eq. 4.4), ``wall_s`` and
    ``collisions_per_s`` (every collision of the run, equilibration included, over the wall
    time including compilation).

    ``checkpoint``: file written after every chunk (and on KeyboardInterrupt);
    ``resume``: continue from such a file (same arguments), giving results identical to an
    uninterrupted run.
    """
    points, n_points = batch_points(p, replicas, collision_times, equilibration)
    spc = steps_per_collision
    config = make_config(
        points,
        particles=particles,
        tracers=tracers,
        kick=kick,
        steps_per_collision=steps_per_collision,
        max_lag=int(collision_times * steps_per_collision / 2),
        lags=lags,
    )
    state, wall, processed = simulate(
        config,
        points,
        n_points,
        init=lambda q, k: init(q, config, k),
        advance=lambda s, n: _advance_jit(s, config, n),
        fresh=lambda s: _fresh_jit(s, config),
        collisions=lambda s: int(np.sum(s.collisions_gg) + np.sum(s.collisions_tg)),
        label="dsmc (steps)",
        ticks_per_tau=spc,
        replicas=replicas,
        key=key,
        equilibration=equilibration,
        collision_times=collision_times,
        chunk_collisions=chunk_collisions,
        checkpoint=checkpoint,
        resume=resume,
        progress=progress,
    )
    out = results(state, points, n_points, lambda si: measure(si, config), wall, processed)
    return out, state, config
