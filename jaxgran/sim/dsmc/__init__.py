"""Direct simulation Monte Carlo of the homogeneous Enskog equation of the Δ-model (Sec. 6).

Units: m = σ = 1, and Δ = Δ*(α) of Eq. (1.17), so that the predicted HSS temperature is
T = mΔ²/(2Δ*²) = 1/2 (thermal speed v0 = 1); an elastic gas (α = 1, Δ = 0) keeps T = 1/2.
The density enters only through the collision rates, n σ² = 4φ/π with the Enskog factors χ
and χ0 (Eqs. 4.11, 4.12); there is no spatial grid. The time step is 1/``steps_per_tau``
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
the gas partner unchanged unless ``kick`` (the paper's single tracer that also kicks). A step's
candidates act as if one after the other, each on the velocities the earlier ones left.

Two engines advance the same :class:`State`: ``"numba"`` (:mod:`.numba_engine`, the default on
a CPU: each replica sequential, the replicas in parallel threads) and ``"jax"``
(:mod:`.jax_engine`: traceable, ``vmap``-ped lockstep replicas, the default on an accelerator).
They run the same step; they draw different random numbers, so they agree in distribution.

Observables, stored without trajectories: tracer mean-square displacement on a log-spaced lag
grid, averaged over tracers and time origins (separately for ``groups`` groups of tracers, for
error bars), gas and tracer temperatures, the gas and tracer kurtosis a2, b2, collision counts;
and once per mean free time (a snapshot) the tracer kurtosis again and histograms of
c² = v²/(2T/m) for the gas and the tracers, the distributions that :mod:`jaxgran.sonine`
predicts.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import jax
import numpy as np

from ...params import Params
from .. import driver
from ..driver import Simulator
from ..engines import engine_module, traced
from ..observables import common_observables
from ..settings import RunSettings, setting, signature, split
from .jax_engine import step
from .state import (
    BINS,
    C2_MAX,
    Config,
    Model,
    State,
    check_state,
    fresh,
    init,
    make_config,
    model,
)

__all__ = ["SPEC", "Config", "Model", "Options", "State", "advance", "init", "make_config",
           "measure", "model", "run", "step"]  # fmt: skip


def advance(s: State, config: Config, n_steps, engine=None) -> State:
    """``n_steps`` steps of states with any leading batch axes (replicas, parameter points).
    ``engine="jax"``: traceable (:func:`jaxgran.sim.dsmc.jax_engine.advance`); ``"numba"``:
    concrete states only, returns a new state (:mod:`.numba_engine`); None: the default of
    :func:`~jaxgran.sim.engines.default_engine` (jax for a traced state)."""
    module = engine_module("dsmc", engine, traced=traced(s))
    return module.advance(s, config, n_steps)


def measure(s: State, config: Config, fit_from: float = 0.2) -> dict:
    """Observables of one replica (or of a state with leading batch axes, reduced over
    them): the MSD curve, and D0* from its long-time slope (see
    :func:`jaxgran.sim.observables.fit_D0`: Eqs. 5.2, 5.2b, reduced like the theory); the error
    bar is the standard error over tracer groups (and replicas)."""
    s = jax.device_get(s)
    gg, tg = int(np.sum(s.tally.collisions_gg)), int(np.sum(s.tally.collisions_tg))
    return dict(
        **common_observables(s, config, s.model.dt, fit_from),
        collisions=gg + tg,
        collisions_gg=gg,
        collisions_tg=tg,
        collision_frequency=2.0 * gg / (config.particles * float(np.sum(s.time))),
        violations=int(np.sum(s.tally.violations)),
        # the DSMC's tracers take no room: gas pairs are drawn among the gas alone, with the
        # gas's χ, so the density every measurement sees is the gas's (unlike the MD's)
        n_sigma2=float(np.ravel(s.model.n_sigma2)[0]),
        n_sigma2_total=float(np.ravel(s.model.n_sigma2)[0]),
        **_distributions(s),
    )


def _distributions(s: State) -> dict:
    """The snapshot observables of :func:`measure`: the tracer kurtosis of the snapshots alone
    (``a2_tracer``; ``b2`` ± ``b2_err`` are every step's, as the MD's), and the densities of c²
    (``c2_bins`` edges; ``density_gas``, ``density_tracer``, normalized over [0, ∞) so that
    they compare with e^{−c²}[1 + Σ a_p S_p(c²)]), from ``snapshots`` snapshots (summed over
    replicas)."""
    d = s.distributions
    snapshots = float(np.sum(d.snapshots))
    counts = np.sum(np.reshape(d.histogram, (-1, 2, BINS)), axis=0)
    width = C2_MAX / BINS
    sizes = np.array([s.v.shape[-2], s.vt.shape[-2]]) * max(snapshots, 1.0)
    density = counts / (sizes[:, None] * width)
    return dict(
        a2_tracer=float(np.sum(d.a2_tracer)) / snapshots if snapshots else float("nan"),
        snapshots=snapshots,
        c2_bins=np.linspace(0.0, C2_MAX, BINS + 1),
        density_gas=density[0],
        density_tracer=density[1],
    )


def _collisions(s: State) -> int:
    return int(np.sum(s.tally.collisions_gg) + np.sum(s.tally.collisions_tg))


def simulator(config: Config, engine: str | None = None) -> Simulator:
    """The DSMC as the driver sees it, with ``engine`` ("numba", "jax"; None: the default for
    this machine's JAX backend)."""
    return driver.simulator(
        "dsmc",
        config,
        engine,
        init=init,
        fresh=fresh,
        collisions=_collisions,
        check=check_state,
        ticks_per_tau=config.steps_per_collision,
        # init and fresh do not read the chunk widths, which follow μ and ω: one compile
        # (~8 s on a CPU) serves every point of a mass- or size-ratio sweep
        init_config=dataclasses.replace(config, width_gg=0, width_tg=0),
    )


@dataclass(frozen=True)
class Options:
    """The DSMC's own run options (beside :class:`~jaxgran.sim.settings.RunSettings`): the
    sizes, the single tracer that kicks, and the time steps per mean free time. Checked by
    :func:`make_config`."""

    particles: int = setting(4000, "gas particles N")
    tracers: int = setting(400, "tracers N0")
    kick: bool = setting(False, "the tracer also kicks its partners (needs --tracers 1)")
    steps_per_tau: int = setting(50, "time steps per mean free time", old="steps_per_collision")


def _configure(points, options: Options, **lags) -> Config:
    o = options
    return make_config(points, particles=o.particles, tracers=o.tracers, kick=o.kick,
                       steps_per_collision=o.steps_per_tau, **lags)  # fmt: skip


SPEC = driver.Spec(
    name="dsmc",
    options=Options,
    ticks="steps_per_tau",
    lag_fraction=1 / 2,
    configure=_configure,
    # looked up when called: a test (or a tool) may wrap the module's simulator
    simulator=lambda config, engine: simulator(config, engine),
    measure=lambda state, config: measure(state, config),
)
"""The DSMC as the one driver runs it (:func:`jaxgran.sim.driver.run`)."""


def run(p: Params, **kwargs: Any) -> tuple[list[dict], State, Config]:
    """Run the DSMC at the parameter point(s) ``p`` (fields scalar or 1-D arrays of points)
    for ``equilibration`` then ``duration`` mean free times, ``replicas`` independent
    replicas per point, in chunks of ``chunk`` mean free times, by ``engine``
    ("numba", "jax"; default numba on a CPU, jax on an accelerator): the keyword arguments are
    the fields of :class:`~jaxgran.sim.settings.RunSettings` and :class:`Options` (the old
    names ``collision_times``, ``chunk_collisions``, ``steps_per_collision`` still work, with a
    ``DeprecationWarning``). Returns ``(results, state, config)``; ``results`` is a list (one
    dict per point) of :func:`measure` outputs plus ``theory_D0`` (first Sonine, Eq. 4.4) and
    the timing (:func:`jaxgran.sim.driver.results`: ``wall_s``, ``startup_s``,
    ``equilibration_s``, ``collisions_per_s`` over the sampling phase).

    ``checkpoint``: file written after every chunk (and on KeyboardInterrupt, which is then
    raised again);
    ``resume``: continue from such a file, giving results identical to an uninterrupted run.
    The run's arguments must be those of the checkpoint (``ValueError`` naming the first that
    differs), except ``duration``, which may be extended; the lag grid stays the
    checkpoint's. ``max_lag``: the longest MSD lag in mean free times (default half the run).
    See :mod:`jaxgran.sim.checkpoint` for the format (no pickle).
    """
    settings, options = split(kwargs, RunSettings, Options, where="dsmc.run")
    return driver.run(SPEC, p, settings, options)


# help(run) and the campaigns' option lists read the fields as keyword arguments
run.__signature__ = signature(  # type: ignore[attr-defined]
    RunSettings, Options, returns="tuple[list[dict], State, Config]"
)
