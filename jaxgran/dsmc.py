"""Direct simulation Monte Carlo of the homogeneous Enskog equation of the Δ-model (Sec. 6).

Units: m = σ = 1, and Δ = Δ*(α) of Eq. (1.17), so that the predicted HSS temperature is
T = mΔ²/(2Δ*²) = 1/2 (thermal speed v0 = 1); an elastic gas (α = 1, Δ = 0) keeps T = 1/2.
The density enters only through the collision rates, n σ² = 4φ/π with the Enskog factors χ
and χ0 (Eqs. 4.11, 4.12); there is no spatial grid. The time step is 1/``steps_per_collision``
of the mean free time τ = 1/ν_c of the gas at that temperature, ν_c = √(2π) χ n σ v0.

Collisions (no-time-counter majorant sampling). The Enskog collision rate of a pair is
(σ̄χ/A) ∫dσ̂ Θ(σ̂·g)(σ̂·g) = (σ̄χ/A) 2|g| in 2-D. Each step takes floor(E + carry) candidates of
each kind (the fraction carried to the next step, as in Bird's NTC), where E is the expected
number at the majorant w ≥ |g|: E = (N−1) χ n w dt for gas pairs (i ≠ j uniform) and
E = 2 N0 σ̄ χ0 n w0 dt for tracer–gas pairs. A candidate is accepted if u w < |g| (u uniform)
and then takes its σ̂ from the exact distribution ∝ Θ(σ̂·g)(σ̂·g): σ̂ = √(1−x²) ĝ + x ĝ⊥ with
x = 2uw/|g| − 1, again uniform in (−1, 1). This is the scheme "uniform σ̂, accept with
Θ(σ̂·g)(σ̂·g)/w" with the σ̂ integral done exactly, so π times fewer candidates are needed for
the same collisions. The majorant is w = 2 v_max + 2Δ (w0 = v0_max + v_max + 2Δ0), where the
speed bounds v_max, v0_max grow with every new speed a collision makes and are recomputed
exactly once per mean free time, so w bounds |g|; a candidate with |g| > w (possible only
after several kicks in one step) is counted in ``violations`` (zero in every test run).
Gas pairs collide by Eqs. (1.1)–(1.2); a tracer and a gas particle by Eqs. (2.2.1bis)–(2.2.2bis),
the gas partner unchanged unless ``kick`` (the paper's single tracer that also kicks).

Candidates that share a particle in one step: the step's candidates are processed as if one
after the other, in slot order (chunks of ``width_gg`` gas then ``width_tg`` tracer slots),
each with the velocities left by the earlier ones. This is done in parallel rounds: a
candidate runs in a round once no earlier pending candidate changes either of its particles
(so every round changes disjoint particles); after the first round the few candidates left
are compacted and their rounds run on a short list. No collision is lost or applied twice,
and the result is exactly that of the sequential loop (tested). Under ``vmap`` the replicas
run these loops in lockstep, with batch-wide loop conditions (``psum`` over the named axis)
so that XLA updates the velocities in place.

Observables, stored without trajectories: tracer mean-square displacement on a log-spaced lag
grid, averaged over tracers and time origins (separately for ``groups`` groups of tracers, for
error bars), gas and tracer temperatures, the gas kurtosis a2, collision counts; and once per
mean free time (a snapshot) the tracer kurtosis and histograms of c² = v²/(2T/m) for the gas
and the tracers, the distributions that :mod:`jaxgran.sonine` predicts.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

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

__all__ = ["Config", "Model", "State", "advance", "init", "make_config", "measure", "run", "step"]

SQRT_2PI = math.sqrt(2.0 * math.pi)


@dataclass(frozen=True)
class Config(LagGrid):
    """Static sizes of a simulation (hashable: part of the compiled program); the lag grid is
    in time steps."""

    particles: int = 4000
    tracers: int = 400
    width_gg: int = 256  # candidate slots drawn at a time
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
class State:
    """The simulation state (a pytree): velocities, tracer positions, key, clocks, counters
    and the running sums of the observables."""

    model: Model
    vel: jax.Array  # (N + N0, 2) velocities: gas 0..N-1, then the tracers
    speed2_bound: jax.Array  # (2,) bounds on the largest |v|² of the gas and of the tracers
    moments: jax.Array  # (3,) Σ|v|², Σ|v|⁴ of the gas, Σ|v|² of the tracers (updated by collisions)
    carry: jax.Array  # (2,) fractional candidates carried to the next step (gas, tracer pairs)
    rt: jax.Array  # (N0, 2) unwrapped tracer positions
    key: jax.Array
    step: jax.Array
    time: jax.Array
    collisions_gg: jax.Array
    collisions_tg: jax.Array
    violations: jax.Array
    origin_r: jax.Array  # (K, N0, 2) positions at the time origins
    origin_step: jax.Array  # (K,) step of each origin (-1: unused)
    msd_sum: jax.Array  # (L, N0) sums of |r(t0+lag) - r(t0)|^2 over origins, per tracer
    msd_count: jax.Array  # (L,) number of origins summed per lag
    samples: jax.Array
    T_sum: jax.Array
    T0_sum: jax.Array
    a2_sum: jax.Array
    snapshots: jax.Array  # per-τ snapshots of the velocity distributions
    a2_tracer_sum: jax.Array  # Σ over snapshots of the tracer kurtosis
    histogram: jax.Array  # (2, BINS) counts of c² (gas) and c0² (tracers) over snapshots

    @property
    def v(self):
        """(N, 2) gas velocities."""
        return self.vel[..., : self.vel.shape[-2] - self.rt.shape[-2], :]

    @property
    def vt(self):
        """(N0, 2) tracer velocities."""
        return self.vel[..., self.vel.shape[-2] - self.rt.shape[-2] :, :]


def _typical_speeds(p, particles, tracers):
    """Speeds (units v0 = 1) that the largest of N gas (N0 tracer) speeds stays below in all
    but ~4% of steps: |v|² is exponential with mean 1 (γ0/μ for tracers), and the largest of N
    such has mean ln N + 0.58 and standard deviation 1.28 (Gumbel); the speeds are at its mean
    + 2 standard deviations, and the chunk widths are set there."""
    g0 = np.asarray(tracer.gamma0(p))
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
    tau = mean_free_time(p.phi)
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
    vel = jnp.concatenate([v, vt])
    return _fresh_observables(
        State(
            model=m,
            vel=vel,
            **_exact_sums(vel, config),
            carry=jnp.zeros(2),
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
            snapshots=None,
            a2_tracer_sum=None,
            histogram=None,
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
        snapshots=jnp.zeros(()),
        a2_tracer_sum=jnp.zeros(()),
        histogram=jnp.zeros((2, BINS)),
        collisions_gg=jnp.zeros((), jnp.int32),
        collisions_tg=jnp.zeros((), jnp.int32),
        violations=jnp.zeros((), jnp.int32),
        time=jnp.zeros(()),
    )


def _exact_sums(vel, config) -> dict:
    """The State fields that collisions keep up to date, computed afresh from ``vel``: the
    largest |v|² of the gas and of the tracers (``speed2_bound``), Σ|v|² and Σ|v|⁴ over the
    gas and Σ|v|² over the tracers (``moments``)."""
    v2 = vel[:, 0] ** 2 + vel[:, 1] ** 2
    gas, tracers = v2[: config.particles], v2[config.particles :]
    return dict(
        speed2_bound=jnp.stack([jnp.max(gas), jnp.max(tracers)]),
        moments=jnp.stack([jnp.sum(gas), jnp.sum(gas**2), jnp.sum(tracers)]),
    )


BINS, C2_MAX = 30, 6.0
"""The histograms of c² (units of 2T/m): BINS bins on [0, C2_MAX); the density of c² is
e^{−c²}[1 + Σ a_p S_p(c²)] in 2-D (Sonine expansion), so the bins read it directly."""


def _snapshot(s: State, config: Config) -> State:
    """Exact moments and speed bounds from the velocities (collisions update them only
    approximately), and a sample of the distributions: tracer kurtosis and c² histograms."""
    v2 = s.vel[:, 0] ** 2 + s.vel[:, 1] ** 2
    gas, tracers = v2[: config.particles], v2[config.particles :]
    c2 = jnp.concatenate([gas / jnp.mean(gas), tracers / jnp.mean(tracers)])
    species = (jnp.arange(c2.size) >= config.particles).astype(jnp.int32)
    bins = jnp.floor(c2 * (BINS / C2_MAX)).astype(jnp.int32)
    counted = jnp.where(bins < BINS, 1.0, 0.0)
    return dataclasses.replace(
        s,
        **_exact_sums(s.vel, config),
        snapshots=s.snapshots + 1,
        a2_tracer_sum=s.a2_tracer_sum + kurtosis(jnp.mean(tracers), jnp.mean(tracers**2)),
        histogram=s.histogram.at[species, jnp.minimum(bins, BINS - 1)].add(counted),
    )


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


class _Tally(NamedTuple):
    """What a step's collisions change besides the velocities."""

    gg: jax.Array  # gas-gas collisions
    tg: jax.Array  # tracer-gas collisions
    bad: jax.Array  # candidates whose |g| exceeded the majorant
    moments: jax.Array  # (3,) change of State.moments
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


def _tally(seen, cand, config: Config) -> _Tally:
    a, b, _, _, tracer = cand
    hits, bad, d2, d4, top = seen
    gas = jnp.concatenate([a, b]) < config.particles
    return _Tally(
        jnp.sum(hits & ~tracer, dtype=jnp.int32),
        jnp.sum(hits & tracer, dtype=jnp.int32),
        jnp.sum(bad, dtype=jnp.int32),
        jnp.stack(
            [
                jnp.sum(jnp.where(gas, d2, 0.0)),
                jnp.sum(jnp.where(gas, d4, 0.0)),
                jnp.sum(jnp.where(gas, 0.0, d2)),
            ]
        ),
        jnp.stack([jnp.max(jnp.where(gas, top, 0.0)), jnp.max(jnp.where(gas, 0.0, top))]),
    )


def _add(t: _Tally, o: _Tally) -> _Tally:
    return _Tally(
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
    vmax, vtmax = jnp.sqrt(s.speed2_bound[0]), jnp.sqrt(s.speed2_bound[1])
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

    i, f = jnp.zeros((), jnp.int32), jnp.zeros(3, s.vel.dtype)
    V, _, tally = jax.lax.while_loop(
        lambda x: _any(x[1] < chunks, axes), chunk, (s.vel, i, _Tally(i, i, i, f, f[:2]))
    )
    return V, tally, expected - n_cand


def step(s: State, config: Config, axes=()) -> State:
    """Advance one time step: collisions, then free flight of the tracers with their new
    velocities (a first-order splitting, like flight-then-collide; in this order the flight
    reads the velocities after the collision loop, so XLA updates them in place instead of
    copying them twice a step: measured 13% faster), then observables. The speed
    bounds grow with every collision's new speeds and are recomputed exactly, with the gas
    moments, once per mean free time (``axes``: the names of the ``vmap`` axes it runs
    under, for batch-wide loop conditions)."""
    m = s.model
    key, sub = jax.random.split(s.key)
    vel, tally, carry = _collide_all(s, config, sub, axes)
    k = s.step + 1
    s = dataclasses.replace(
        s,
        vel=vel,
        carry=carry,
        speed2_bound=jnp.maximum(s.speed2_bound, tally.speed2),
        moments=s.moments + tally.moments,
        key=key,
        step=k,
        time=s.time + m.dt,
        collisions_gg=s.collisions_gg + tally.gg,
        collisions_tg=s.collisions_tg + tally.tg,
        violations=s.violations + tally.bad,
    )
    s = dataclasses.replace(s, rt=s.rt + s.vt * m.dt)  # free flight with the new velocities
    s = jax.lax.cond(
        _any(k % config.steps_per_collision == 0, axes),
        lambda s: _snapshot(s, config),
        lambda s: s,
        s,
    )
    return _observe(s, config)


def _observe(s: State, config: Config) -> State:
    origin_r, origin_step, msd_sum, msd_count = msd_record(
        (s.origin_r, s.origin_step, s.msd_sum, s.msd_count), s.step, s.rt, config
    )
    v2, v4 = s.moments[0] / config.particles, s.moments[1] / config.particles
    T, a2 = temperature(v2), kurtosis(v2, v4)
    T0 = temperature(s.moments[2] / config.tracers, s.model.mass_ratio)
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


def _advance(s: State, config: Config, n_steps: int, axes=()) -> State:
    return jax.lax.fori_loop(0, n_steps, lambda _, x: step(x, config, axes), s)


def advance(s: State, config: Config, n_steps: int) -> State:
    """Run ``n_steps`` steps of states with any leading batch axes (replicas, parameter
    points), in lockstep over the batch (``vmap``, loop conditions batch-wide), split over the
    local devices (:func:`_simulation.lockstep`)."""
    run = jax.vmap(lambda x: _advance(x, config, n_steps, ("batch",)), axis_name="batch")
    return lockstep(run, s, s.step.shape)


_advance_jit = jax.jit(advance, static_argnums=(1, 2), compiler_options=COMPILER_OPTIONS)


def _fresh_batched(s: State, config: Config) -> State:
    return lockstep(jax.vmap(lambda x: _fresh_observables(x, config)), s, s.step.shape)


_fresh_jit = jax.jit(_fresh_batched, static_argnums=1)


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
        **_distributions(s),
    )


def _distributions(s: State) -> dict:
    """The snapshot observables of :func:`measure`: the tracer kurtosis a2_tracer and the
    densities of c² (``c2_bins`` edges; ``density_gas``, ``density_tracer``, normalized over
    [0, ∞) so that they compare with e^{−c²}[1 + Σ a_p S_p(c²)]), from ``snapshots``
    snapshots (summed over replicas)."""
    snapshots = float(np.sum(s.snapshots))
    counts = np.sum(np.reshape(s.histogram, (-1, 2, BINS)), axis=0)
    width = C2_MAX / BINS
    sizes = np.array([s.v.shape[-2], s.vt.shape[-2]]) * max(snapshots, 1.0)
    density = counts / (sizes[:, None] * width)
    return dict(
        a2_tracer=float(np.sum(s.a2_tracer_sum)) / snapshots if snapshots else float("nan"),
        snapshots=snapshots,
        c2_bins=np.linspace(0.0, C2_MAX, BINS + 1),
        density_gas=density[0],
        density_tracer=density[1],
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

    ``checkpoint``: file written after every chunk (and on KeyboardInterrupt, which is then
    raised again);
    ``resume``: continue from such a file, giving results identical to an uninterrupted run.
    The run's arguments must be those of the checkpoint (``ValueError`` naming the first that
    differs), except ``collision_times``, which may be extended; the lag grid stays the
    checkpoint's. See :mod:`jaxgran._simulation` for the format (no pickle).
    """
    points, n_points = batch_points(p, replicas, collision_times, equilibration)
    spc = steps_per_collision
    longest = longest_lag(collision_times, spc, "steps_per_collision", 1 / 2, check=lags is None)
    saved = None if resume is None else load_checkpoint(resume, "dsmc")
    if saved is not None and lags is None:
        lags = saved.options["lags"]
    config = make_config(
        points,
        particles=particles,
        tracers=tracers,
        kick=kick,
        steps_per_collision=steps_per_collision,
        max_lag=longest,
        lags=lags,
    )
    header = run_header(
        "dsmc", points, replicas=replicas, key=key, equilibration=equilibration,
        collision_times=collision_times, particles=particles, tracers=tracers, kick=kick,
        steps_per_collision=steps_per_collision, chunk_collisions=chunk_collisions,
        lags=config.lags, engine="jax",
    )  # fmt: skip
    if saved is not None:
        saved.check(header)
    check_memory(replicas * n_points * (particles + tracers) * 400, "the DSMC state")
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
        resume=saved,
        progress=progress,
        header=header,
    )
    out = results(state, points, n_points, lambda si: measure(si, config), wall, processed)
    return out, state, config
