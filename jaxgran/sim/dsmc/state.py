"""The DSMC's model, configuration and state, shared by its two engines."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ... import gas, tracer
from ...checks import check_params, require
from ...params import Params
from ..observables import MSD, LagGrid, Sums, default_groups, kurtosis, log_lags, mean_free_time

SQRT_2PI = math.sqrt(2.0 * math.pi)


@dataclass(frozen=True)
class Config(LagGrid):
    """Static sizes of a simulation (hashable: part of the compiled program); the lag grid is
    in time steps."""

    particles: int = 4000
    tracers: int = 400
    width_gg: int = 256  # candidate slots drawn at a time (JAX engine)
    width_tg: int = 64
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
class Particles:
    """Velocities and tracer positions, with what collisions keep up to date about them."""

    vel: jax.Array  # (N + N0, 2) velocities: gas 0..N-1, then the tracers
    rt: jax.Array  # (N0, 2) unwrapped tracer positions
    speed2_bound: jax.Array  # (2,) bounds on the largest |v|² of the gas and of the tracers
    moments: jax.Array  # (4,) Σ|v|², Σ|v|⁴ of the gas, Σ|v|², Σ|v|⁴ of the tracers


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Tally:
    collisions_gg: jax.Array
    collisions_tg: jax.Array
    violations: jax.Array  # accepted candidates whose |g| exceeded the majorant


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Distributions:
    """Once-per-τ samples of the velocity distributions."""

    snapshots: jax.Array
    a2_tracer: jax.Array  # Σ over snapshots of the tracer kurtosis
    histogram: jax.Array  # (2, BINS) counts of c² (gas) and c0² (tracers)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class State:
    """One replica (or a batch, with leading axes on every leaf)."""

    model: Model
    particles: Particles
    carry: jax.Array  # (2,) fractional candidates carried to the next step (gas, tracer pairs)
    key: jax.Array  # the JAX engine splits it every step; the numba engine hashes (key, step)
    step: jax.Array
    time: jax.Array  # observed time, since the observables restarted
    tally: Tally
    msd: MSD
    sums: Sums
    distributions: Distributions

    @property
    def vel(self):
        return self.particles.vel

    @property
    def v(self):
        """(N, 2) gas velocities."""
        vel, rt = self.particles.vel, self.particles.rt
        return vel[..., : vel.shape[-2] - rt.shape[-2], :]

    @property
    def vt(self):
        """(N0, 2) tracer velocities."""
        vel, rt = self.particles.vel, self.particles.rt
        return vel[..., vel.shape[-2] - rt.shape[-2] :, :]


BINS, C2_MAX = 30, 6.0
"""The histograms of c² (units of 2T/m): BINS bins on [0, C2_MAX); the density of c² is
e^{−c²}[1 + Σ a_p S_p(c²)] in 2-D (Sonine expansion), so the bins read it directly."""


_gamma0 = jax.jit(tracer.gamma0)  # compiled: eager, its root solve costs ~0.3 s per run


def _typical_speeds(p, particles, tracers):
    """Speeds (units v0 = 1) that the largest of N gas (N0 tracer) speeds stays below in all
    but ~4% of steps: |v|² is exponential with mean 1 (γ0/μ for tracers), and the largest of N
    such has mean ln N + 0.58 and standard deviation 1.28 (Gumbel); the speeds are at its mean
    + 2 standard deviations, and the chunk widths are set there."""
    g0 = np.asarray(_gamma0(p))
    v_gas = math.sqrt(math.log(particles) + 0.58 + 2 * 1.28)
    v_tr = np.sqrt(g0 / np.asarray(p.mass_ratio) * (math.log(tracers) + 0.58 + 2 * 1.28))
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
    of points): the chunk widths cover the expected number of candidates E at a typical
    majorant (a step with more candidates draws another chunk)."""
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
    v_gas, v_tr = _typical_speeds(p, particles, tracers)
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
        width_gg=int(math.ceil(e_gg + 2 * math.sqrt(e_gg) + 8)),
        width_tg=int(math.ceil(e_tg + 2 * math.sqrt(e_tg) + 8)),
        lags=lags,
        origin_every=int(origin_every),
        groups=groups,
        kick=kick,
        steps_per_collision=int(steps_per_collision),
    )


def model(p: Params, config: Config) -> Model:
    """The constants of the simulation at parameter point ``p`` (traceable)."""
    p = p.resolved()
    n = gas.reduced_density(p.phi)  # n sigma^2, Eq. (1.14)
    ds = gas.delta_star(p.alpha)
    chi = gas.chi(p.phi)
    dt = mean_free_time(p.phi) / config.steps_per_collision
    chi0 = tracer.chi0(p.phi, p.size_ratio)
    return Model(
        alpha=jnp.asarray(p.alpha, float),
        alpha0=jnp.asarray(p.alpha0, float),
        M=jnp.asarray(p.M, float),
        M0=jnp.asarray(p.M0, float),
        mass_ratio=jnp.asarray(p.mass_ratio, float),
        delta=ds,
        delta0=jnp.asarray(p.lam * ds),
        dt=dt,
        rate_gg=(config.particles - 1) * chi * n * dt,
        rate_tg=2.0 * config.tracers * p.sigma_bar * chi0 * n * dt,
        n_sigma2=n,  # type: ignore[arg-type]  # a float for a float phi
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
    vel = jnp.concatenate([v, vt])
    zero_i = jnp.zeros((), jnp.int32)
    return fresh(
        State(
            model=m,
            particles=Particles(vel=vel, rt=jnp.zeros_like(vt), **exact_sums(vel, config)),
            carry=jnp.zeros(2),
            key=key,
            step=zero_i,
            time=jnp.zeros(()),
            tally=Tally(**{f.name: zero_i for f in dataclasses.fields(Tally)}),
            msd=None,  # type: ignore[arg-type]  # fresh sets the observables
            sums=None,  # type: ignore[arg-type]
            distributions=None,  # type: ignore[arg-type]
        ),
        config,
    )


def fresh(s: State, config: Config) -> State:
    """The observables restarted at this step (after equilibration)."""
    zero = jnp.zeros(())
    return dataclasses.replace(
        s,
        time=zero,
        tally=jax.tree_util.tree_map(jnp.zeros_like, s.tally),
        msd=MSD.empty(config, config.tracers),
        sums=Sums.zero(),
        distributions=Distributions(snapshots=zero, a2_tracer=zero, histogram=jnp.zeros((2, BINS))),
    )


def exact_sums(vel, config) -> dict:
    """The :class:`Particles` fields that collisions keep up to date, computed afresh from
    ``vel``: the largest |v|² of the gas and of the tracers (``speed2_bound``), Σ|v|² and Σ|v|⁴
    over the gas and over the tracers (``moments``)."""
    v2 = vel[:, 0] ** 2 + vel[:, 1] ** 2
    gas_v2, tracer_v2 = v2[: config.particles], v2[config.particles :]
    return dict(
        speed2_bound=jnp.stack([jnp.max(gas_v2), jnp.max(tracer_v2)]),
        moments=jnp.stack(
            [jnp.sum(gas_v2), jnp.sum(gas_v2**2), jnp.sum(tracer_v2), jnp.sum(tracer_v2**2)]
        ),
    )


def snapshot(s: State, config: Config) -> State:
    """Once per τ: exact moments and speed bounds from the velocities (collisions update them
    only approximately), and a sample of the distributions: tracer kurtosis and c² histograms."""
    vel = s.particles.vel
    v2 = vel[:, 0] ** 2 + vel[:, 1] ** 2
    gas_v2, tracer_v2 = v2[: config.particles], v2[config.particles :]
    c2 = jnp.concatenate([gas_v2 / jnp.mean(gas_v2), tracer_v2 / jnp.mean(tracer_v2)])
    species = (jnp.arange(c2.size) >= config.particles).astype(jnp.int32)
    bins = jnp.floor(c2 * (BINS / C2_MAX)).astype(jnp.int32)
    counted = jnp.where(bins < BINS, 1.0, 0.0)
    d = s.distributions
    return dataclasses.replace(
        s,
        particles=dataclasses.replace(s.particles, **exact_sums(vel, config)),
        distributions=Distributions(
            snapshots=d.snapshots + 1,
            a2_tracer=d.a2_tracer + kurtosis(jnp.mean(tracer_v2), jnp.mean(tracer_v2**2)),
            histogram=d.histogram.at[species, jnp.minimum(bins, BINS - 1)].add(counted),
        ),
    )


def observe(s: State, config: Config) -> State:
    """Sample the observables after step ``s.step``: the MSD and the running sums."""
    N, N0, mom = config.particles, config.tracers, s.particles.moments
    means = (mom[0] / N, mom[1] / N, mom[2] / N0, mom[3] / N0)
    return dataclasses.replace(
        s,
        msd=s.msd.record(s.step, s.particles.rt, config),
        sums=s.sums.record(means, s.model.mass_ratio, N, N0),
    )


def check_state(s: State, points: Params, config: Config, done, start):
    """Refuse (``ValueError``) a batch of host states (leading axes: points, replicas) that
    would run wrong: its model not that of ``points``, velocities or positions not finite,
    speed bounds below the largest speed (they set the collision rate's majorant: a bound of
    −1 meant no collision), a carried fraction outside [0, 1), not ``done`` steps into its
    run, or observables that are not those of the steps after ``start``."""
    from ..driver import flatten_batch
    from ..observables import check_model, check_observed, expect

    check_model(s.model, points, config, model)
    s = flatten_batch(s, s.time.shape, np.asarray)
    p = s.particles
    expect(np.isfinite(p.vel), "a velocity is not finite")
    expect(np.isfinite(p.rt), "a tracer position is not finite")
    v2 = p.vel[..., 0] ** 2 + p.vel[..., 1] ** 2
    largest = np.stack([v2[:, : config.particles].max(1), v2[:, config.particles :].max(1)], 1)
    expect(np.isfinite(p.speed2_bound) & (p.speed2_bound >= largest * (1 - 1e-12))
           & (p.speed2_bound > 0), "a speed bound is below the largest speed")  # fmt: skip
    expect(np.isfinite(p.moments) & (p.moments > 0), "a velocity moment is not positive")
    expect((s.carry >= 0) & (s.carry < 1), "a carried candidate fraction is outside [0, 1)")
    expect(s.step == done, f"the state is not {done} steps into its run")
    expect(np.isclose(s.time, (done - start) * s.model.dt, rtol=1e-9), "the observed time is wrong")
    for f in ("collisions_gg", "collisions_tg", "violations"):
        expect(getattr(s.tally, f) >= 0, f"the tally of {f} is negative")
    check_observed((s.msd,), s.sums, config, start + 1, done)
    d, e = s.distributions, config.steps_per_collision
    expect(d.snapshots == done // e - start // e, "the snapshots' count is wrong")
    expect(np.isfinite(d.a2_tracer), "the tracer kurtosis is not finite")
    expect(d.histogram >= 0, "a histogram count is negative")
