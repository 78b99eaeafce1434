"""Event-driven molecular dynamics of Δ-model hard disks (Sec. 6).

N gas disks (σ = m = 1) and N0 tracers (σ0 = ω, m0 = μ) in a periodic square box of side L =
√(N/n) (n σ² the gas density; between walls, a box of any height H, L = N/(nH)), moving freely
between collisions. Units and energy scale as in the DSMC: Δ = Δ*(α) of Eq. (1.17), so the
predicted HSS temperature is T = 1/2 (v0 = 1), and Δ0 = λΔ. Gas pairs collide by Eqs.
(1.1)–(1.2), tracer–gas pairs by Eqs. (2.2.1bis)–(2.2.2bis) (the gas partner recoils: this is
the real dynamics), and two tracers by Eqs. (1.1)–(1.2) with α0, Δ0 (rare for N0 ≪ N; not in the
theory).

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

Two engines advance the same :class:`State` (:func:`advance`): ``"numba"``
(:mod:`.numba_engine`, the default on a CPU: each replica's events one after the other, the
replicas in parallel threads) and ``"jax"`` (:mod:`.jax_engine`: traceable, one ``vmap``-ped
event per replica per loop iteration, the default on an accelerator). Every
1/``samples_per_tau`` mean free time the tracer positions are sampled into the MSD
(the same lag grid and time origins as the DSMC), with the gas and tracer temperatures and
kurtosis (a2, b2), and the collisional virial W = Σ r_ij·Δp_i that gives the pressure; at each
time origin, the radial profiles of the gas around the tracers and around a few gas
particles (:class:`.state.Cloud`: is the tracer dressed by a hotter, thinner cloud?).

The engines' contract, "the same events": from the same state both process the same events in
the same order (the earliest predicted event, ties to the lowest particle; a collision is
stale if the partner's counter moved since the prediction), with the same floating-point
operations in each piece (prediction, collision, crossing), and sample at the same times with
the same :func:`.kernels.record`. So they reach the same particle states and observables to
round-off, which a test checks event for event; only their stored predictions may differ
(:mod:`.numba_engine` keeps earliest collisions across crossings). A physics change goes into
both pieces of the same name, or the test fails.

In gravity (``run(gravity=G)``, G = m g σ/T_HSS along −y) the box is closed in y by hard elastic
walls at y = 0 and y = H (x stays periodic; ``height`` H, default L), and only the numba engine
runs it: the relative motion of a pair stays straight, so pair prediction is unchanged; flights,
crossings in y and wall hits become parabolas and quadratics (:mod:`.geometry`). Energy is then
kinetic plus potential, and the profiles in y (:func:`column_profiles`) are the measurement.

Particle data (x, y, vx, vy, t_ref) live in the cell slots, so that a prediction reads 9
contiguous blocks; :func:`per_particle` and :func:`positions` give per-particle arrays. The
flight between events and the box are :mod:`.geometry`'s, the pieces both engines share
:mod:`.kernels`'.
Bad input: :func:`make_config` and :func:`run` check the parameters (``ValueError`` naming the
parameter and its range, a density whose lattice start does not fit, too small a box, N < 2);
``init``, ``step`` and ``advance`` are traceable and check nothing (build the config first).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import jax
import numpy as np

from ... import gas
from ...params import Params
from .. import driver
from ..driver import Simulator
from ..engines import engine_module, traced
from ..observables import common_observables, green_kubo, kurtosis, standard_error
from ..settings import RunSettings, setting, signature, split
from .jax_engine import step
from .state import (
    Config,
    Model,
    State,
    check_state,
    cloud_centres,
    fresh,
    from_positions,
    init,
    make_config,
    min_gap,
    model,
    per_particle,
    positions,
)

__all__ = ["SPEC", "Config", "Model", "Options", "State", "advance", "cloud_profiles",
           "column_profiles", "column_sums", "from_positions", "init", "make_config", "measure",
           "min_gap", "model", "per_particle", "positions", "run", "step"]  # fmt: skip

SQRT_2PI = math.sqrt(2.0 * math.pi)


def total_solid_fraction(phi, size_ratio, config: Config):
    """φ_tot = φ (N + N0 ω²)/N: the area fraction of all disks, gas and tracers (the box is
    sized by the gas alone, L = √(N/n)). The density the measurements see: every disk, of
    whatever α0, λ or μ, excludes area, so the contact values χ of Eq. 4.11 are those of φ_tot
    (exactly so for ω = 1; for ω ≠ 1 at first order in N0/N). ``docs/simulations.md``."""
    N, N0 = config.particles, config.tracers
    return phi * (N + N0 * size_ratio**2) / N


def advance(s: State, config: Config, n_samples, engine=None) -> State:
    """Run ``n_samples`` sampling intervals of states with any leading batch axes, then
    synchronise the clocks: ``engine="jax"`` traceable (:func:`.jax_engine.advance`),
    ``"numba"`` concrete states only (:func:`.numba_engine.advance`), the same events; None:
    the default of :func:`~jaxgran.sim.engines.default_engine` (jax for a traced state, numba
    between walls)."""
    module = engine_module("md", engine, _engines_for(config.walls), traced(s), _WALLS)
    return module.advance(s, config, n_samples)


def _engines_for(walls: bool):
    """The engines able to run a box with ``walls`` in y (None: every one); only numba runs
    them (:func:`.jax_engine.periodic_only`)."""
    return ("numba",) if walls else None


_WALLS = "a box between walls (the JAX engine runs the periodic box only)"


def _collisions(s: State) -> int:
    t = s.tally
    return int(np.sum(t.collisions_gg) + np.sum(t.collisions_tg) + np.sum(t.collisions_tt))


def simulator(config: Config, engine: str | None = None) -> Simulator:
    """The MD as the driver sees it, with ``engine`` ("numba", "jax"; None: the default for
    this machine's JAX backend)."""
    return driver.simulator(
        "md",
        config,
        engine,
        init=init,
        fresh=fresh,
        collisions=_collisions,
        check=check_state,
        ticks_per_tau=config.samples_per_collision,
        only=_engines_for(config.walls),
        why=_WALLS,
    )


def cloud_profiles(s: State, config: Config) -> dict:
    """The gas's radial profiles around the tracers and around the reference gas particles
    (:class:`.state.Cloud`): density n(r) = ⟨counts⟩/(samples · centres · π((k+1)² − k²)w²)
    and temperature T(r) = m⟨v²⟩/d (m = 1, d = 2, the lab frame) at the bin middles ``r``,
    each with its standard error over the leading (replica) axes; T is the ratio of the
    pooled sums, its error by the delta method. Bins inside contact (no gas particle in them)
    and beyond L/2 (not whole circles) are left out. Keys ``cloud_r``, ``cloud_n_tracer``,
    ``cloud_n_gas``, ``cloud_T_tracer``, ``cloud_T_gas`` and each with ``_err``."""
    c = jax.device_get(s.cloud)
    counts = np.asarray(c.counts, float).reshape(-1, 2, config.cloud_bins)
    v2 = np.asarray(c.v2, float).reshape(counts.shape)
    samples = np.asarray(c.samples, float).reshape(-1, 1, 1)
    w, k = config.cloud_width, np.arange(config.cloud_bins)
    area = math.pi * w**2 * (2 * k + 1)
    centres = np.array([len(ids) for ids in cloud_centres(config)], float)[:, None]
    n = counts / (np.maximum(samples, 1) * centres * area)
    total, energy = counts.sum(axis=0), v2.sum(axis=0)
    T = 0.5 * energy / np.maximum(total, 1)
    # the delta method for a ratio of sums, with the replicas as independent samples
    resid = 0.5 * v2 - T * counts
    R = counts.shape[0]
    T_err = np.sqrt(R / max(R - 1, 1) * np.sum(resid**2, axis=0)) / np.maximum(total, 1)
    T_err = T_err if R > 1 else np.nan * T_err
    box = float(np.min(np.minimum(s.model.box, s.model.height)))
    keep = np.all(total > 0, axis=0) & ((k + 1) * w <= box / 2)
    out = dict(cloud_r=(k[keep] + 0.5) * w)
    for i, kind in enumerate(("tracer", "gas")):
        out[f"cloud_n_{kind}"] = n.mean(axis=0)[i, keep]
        out[f"cloud_n_{kind}_err"] = standard_error(n)[i, keep]
        out[f"cloud_T_{kind}"] = T[i, keep]
        out[f"cloud_T_{kind}_err"] = T_err[i, keep]
    return out


def column_sums(s: State, config: Config):
    """The sums of the profiles in y (:class:`.state.Column`) as (R, column_blocks, 5, bins)
    (R: the leading axes flattened), with the samples per block, the samples in all, and how
    many blocks are full."""
    c = jax.device_get(s.column)
    sums = np.asarray(c.sums, float).reshape(-1, config.column_blocks, 5, config.column_bins)
    length, samples = int(np.ravel(c.length)[0]), int(np.ravel(c.samples)[0])
    return sums, length, samples, min(samples // length, config.column_blocks)


def column_profiles(s: State, config: Config) -> dict:
    """The profiles in y between walls (:class:`.state.Column`), time-averaged over the samples
    and the replicas, at the bin centres ``y`` (σ) of bins of height w = H/bins: the number
    densities of the gas ``n`` and of the tracers ``n0`` (particles per σ² in the bin, L w of
    area, L the box's width), the temperatures ``T`` = m⟨v²⟩/d and ``T0`` = m0⟨v0²⟩/d (d = 2,
    the lab frame), the gas kurtosis ``a2`` = ⟨v⁴⟩/(2⟨v²⟩²) − 1 and the local solid fraction of
    all disks ``phi`` = π(n + n0 ω²)/4. Each has its standard error (``_err``) over the full
    time blocks of every replica as independent samples (:func:`standard_error`): the time
    blocks are ``column_blocks`` consecutive ones, or half as many after a merge, so the error
    holds the correlations in time shorter than a block. T, T0 and a2 are ratios of the
    pooled sums, their errors the spread of the per-block ratios; NaN where a bin is empty in
    some block. Keys ``column_y``, ``column_n``, … and each with ``_err`` but ``y``."""
    sums, length, samples, full = column_sums(s, config)
    bins = config.column_bins
    L, H = float(np.ravel(s.model.box)[0]), float(np.ravel(s.model.height)[0])
    w, mu = H / bins, float(np.ravel(s.model.mass_ratio)[0])
    omega = float(np.ravel(s.model.contact[..., 2])[0])

    def fields(x, count):
        """n, n0, T, T0, a2, phi from sums ``x`` (…, 5, bins) over ``count`` samples."""
        with np.errstate(invalid="ignore", divide="ignore"):
            n, n0 = x[..., 0, :] / (count * L * w), x[..., 1, :] / (count * L * w)
            v2 = x[..., 2, :] / x[..., 0, :]
            return dict(n=n, n0=n0, T=0.5 * v2, T0=0.5 * mu * x[..., 3, :] / x[..., 1, :],
                        a2=kurtosis(v2, x[..., 4, :] / x[..., 0, :]),
                        phi=0.25 * np.pi * (n + n0 * omega**2))  # fmt: skip

    total = fields(sums.sum(axis=(0, 1)), samples * sums.shape[0])
    blocks = fields(sums[:, :full].reshape(-1, 5, bins), length)
    out = dict(column_y=(np.arange(bins) + 0.5) * w)
    for name, value in total.items():
        out[f"column_{name}"] = value
        out[f"column_{name}_err"] = standard_error(blocks[name]) if full else np.full(bins, np.nan)
    return out


def measure(s: State, config: Config, fit_from: float = 0.2) -> dict:
    """Observables of one replica (or of a state with leading batch axes, reduced over them):
    the MSD curve and D0* from its long-time slope (:func:`jaxgran.sim.observables.fit_D0`),
    the gas and tracer temperatures, a2 and b2, collision counts and frequency (with the
    Enskog value √(2π) χ n σ √(2T/m) at the measured T), and the reduced pressure
    p* = P/(n_tot T_mix) = 1 + W/(2 t P T_mix) from the virial W = Σ r_ij·Δp_i (d = 2,
    n_tot and T_mix of all P disks; for the pure gas this is Eq. 1.16's p*); and the tracer
    VACF ⟨v0(0)·v0(t)⟩ (``vacf`` on ``vacf_lags``) with its Green–Kubo D0*(t) = (1/2)∫₀^t VACF,
    reduced as D0* (``D0_green_kubo_t``; ``D0_green_kubo`` ± error at the longest lag); and
    the radial profiles of the gas around the tracers and around gas particles
    (:func:`cloud_profiles`)."""
    s = jax.device_get(s)
    common = common_observables(s, config, s.model.dt_sample, fit_from)
    T, n = common["T"], float(np.ravel(s.model.n_sigma2)[0])
    mu = float(np.ravel(s.model.mass_ratio)[0])
    w = float(np.ravel(s.model.contact[..., 2])[0])  # ω
    phi_total = total_solid_fraction(float(gas.solid_fraction(n)), w, config)
    lag_times = np.asarray(config.lags) * float(np.ravel(s.model.dt_sample)[0])
    gk, gk_err, vacf_lags, vacf, gk_t = green_kubo(
        lag_times, s.vacf, config, config.tracers, v2=2 * common["gamma0"] * T / mu, T=T,
        mass_ratio=mu, n_sigma2=n,
    )  # fmt: skip
    Tmix = float(np.sum(s.sums.Tmix) / np.sum(s.sums.samples))
    t_total = float(np.sum(s.time))
    ta = s.tally
    gg, tg, tt = (int(np.sum(x)) for x in (ta.collisions_gg, ta.collisions_tg, ta.collisions_tt))
    return dict(
        **common,
        collisions=gg + tg + tt,
        collisions_gg=gg,
        collisions_tg=tg,
        collisions_tt=tt,
        crossings=int(np.sum(ta.crossings)),
        stale_events=int(np.sum(ta.stale)),
        collision_frequency=2.0 * gg / (config.particles * t_total),
        # gas–gas collisions per gas particle: partners at the gas density n, their contact
        # value χ at the packing of all disks (Eq. 4.11 at φ_tot)
        enskog_frequency=SQRT_2PI * float(gas.chi(phi_total)) * n * math.sqrt(2 * T),
        n_sigma2=n,
        n_sigma2_total=n * config.total / config.particles,
        phi_total=phi_total,
        p_star=1.0 + float(np.sum(ta.virial)) / (2.0 * t_total * config.total * Tmix),
        D0_green_kubo=gk,
        D0_green_kubo_err=gk_err,
        vacf_lags=vacf_lags,
        vacf=vacf,
        D0_green_kubo_t=gk_t,
        overflow=int(np.sum(s.health.overflow)),
        stalls=int(np.sum(s.health.stalls)),
        **cloud_profiles(s, config),
        **(dict(gravity=config.gravity, wall_hits=int(np.sum(ta.walls)),
                **column_profiles(s, config)) if config.walls else {}),
    )  # fmt: skip


def _gravity_stored(gravity):
    return float(gravity or 0.0)


@dataclass(frozen=True)
class Options:
    """The MD's own run options (beside :class:`~jaxgran.sim.settings.RunSettings`): the sizes,
    the cells' occupancy, the samples per mean free time, and gravity between walls. Checked
    by :func:`make_config` (and the run: fewer tracers than gas particles)."""

    particles: int = setting(4000, "gas particles N")
    tracers: int = setting(4, "tracers N0")
    samples_per_tau: int = setting(10, "MSD and temperature samples per mean free time",
                                   old="samples_per_collision")  # fmt: skip
    occupancy: float = setting(1.0, "mean particles per cell slot (make_config)", cli=False)
    gravity: float | None = setting(None, "G = m g sigma / T_HSS: sigma/G is the gas's scale "
                                    "height at the predicted temperature", cli=False,
                                    stored=_gravity_stored)  # fmt: skip
    height: float | None = setting(None, "the walls' distance in sigma (default: a square "
                                   "box, H = sqrt(N / density))", cli=False, null=True)  # fmt: skip


def _configure(points, options: Options, **lags) -> Config:
    o = options
    config = make_config(points, particles=o.particles, tracers=o.tracers, occupancy=o.occupancy,
                         samples_per_collision=o.samples_per_tau, gravity=o.gravity,
                         height=o.height, **lags)  # fmt: skip
    if o.tracers >= o.particles:
        raise ValueError(
            f"tracers must be fewer than the gas particles (a tracer limit), got {o.tracers} "
            f"tracers and {o.particles} particles"
        )
    return config


def _engines(options: Options):
    return _engines_for(options.gravity is not None), "gravity"


def _check(state: State, config: Config) -> None:
    overflow, stalls = int(np.sum(state.health.overflow)), int(np.sum(state.health.stalls))
    if overflow or stalls:
        raise RuntimeError(
            f"invalid MD run: {overflow} cell overflow(s) (raise "
            f"capacity={config.capacity} via make_config), {stalls} "
            f"interval(s) past max_events={config.max_events}"
        )


def _theory(config: Config):
    from ...transport import D0

    def theory(pi):
        ds = gas.delta_star(pi.alpha)
        phi_total = total_solid_fraction(pi.phi, pi.size_ratio, config)
        return dict(
            # p* over all disks (measure) against Eq. 1.16 at their packing; and at the gas's
            theory_p_star=float(gas.pressure(pi.alpha, ds, phi_total)),
            theory_p_star_gas=float(gas.pressure(pi.alpha, ds, pi.phi)),
            theory_delta_star=float(ds),  # Eq. 1.17
            # theory_D0 (results) is the tracer limit at the gas density, as in the paper's
            # figures; a tracer that is mechanically a gas particle sees all disks
            theory_D0_total=float(D0(pi.replace(phi=phi_total))),  # Eq. 4.4
        )

    return theory


SPEC = driver.Spec(
    name="md",
    options=Options,
    ticks="samples_per_tau",
    lag_fraction=1 / 4,  # a quarter of the run: long lags have few independent origins
    configure=_configure,
    # looked up when called: a test (or a tool) may wrap the module's simulator
    simulator=lambda config, engine: simulator(config, engine),
    measure=lambda state, config: measure(state, config),
    engines=_engines,
    check=_check,
    theory=_theory,
)
"""The MD as the one driver runs it (:func:`jaxgran.sim.driver.run`)."""


def run(p: Params, **kwargs: Any) -> tuple[list[dict], State, Config]:
    """Run the MD at the parameter point(s) ``p`` (fields scalar or 1-D arrays of points,
    φ > 0) for ``equilibration`` then ``duration`` mean free times τ, ``replicas``
    independent replicas per point, in chunks of ``chunk`` τ, by ``engine``
    (:func:`advance`): "numba" (the default on a CPU; the replicas in parallel threads) or "jax"
    (one compiled lockstep loop, split over the local devices; the default on an
    accelerator); both process the same events. The keyword arguments are the fields of
    :class:`~jaxgran.sim.settings.RunSettings` and :class:`Options` (the old names
    ``collision_times``, ``chunk_collisions``, ``samples_per_collision`` still work, with a
    ``DeprecationWarning``).
    Returns ``(results, state, config)``: one dict per point of
    :func:`measure` outputs plus ``theory_D0`` (Eq. 4.4, the tracer limit at the gas
    density), ``theory_D0_total`` (the same at the area fraction φ_tot of all disks,
    :func:`total_solid_fraction`), ``theory_p_star`` (Eq. 1.16 at φ_tot, the packing the
    measured p* sees; ``theory_p_star_gas`` at the gas's φ), ``theory_delta_star``
    (Eq. 1.17) and the timing (:func:`jaxgran.sim.driver.results`).
    ``checkpoint``/``resume`` as in
    :func:`jaxgran.dsmc.run` (identical results); ``max_lag`` the longest MSD lag in mean free
    times (default a quarter of the run). Raises ``RuntimeError`` if a cell
    overflowed or an interval hit ``max_events`` (the run is then invalid).
    ``gravity`` G = m g σ/T_HSS > 0: a uniform acceleration along −y, with hard elastic walls
    at y = 0 and y = H, ``height`` H in σ (default: the square box's side; x stays
    periodic, :func:`make_config`); numba engine only (the default then), and a checkpoint
    of such a run resumes with the same ``gravity`` and ``height`` only.
    The results then hold ``gravity`` and ``wall_hits``; p* (from the virial of the pair
    collisions alone) is not a pressure there."""
    settings, options = split(kwargs, RunSettings, Options, where="md.run")
    return driver.run(SPEC, p, settings, options)


# help(run) and the campaigns' option lists read the fields as keyword arguments
run.__signature__ = signature(  # type: ignore[attr-defined]
    RunSettings, Options, returns="tuple[list[dict], State, Config]"
)
