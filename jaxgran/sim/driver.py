"""The one driver of every simulator: chunks, progress, checkpoint and resume, equilibration,
sampling, timing and results. It knows a simulator only through a :class:`Simulator`, the
``(init, advance)`` pair of an engine (as blackjax's ``SamplingAlgorithm`` or jax-md's
``(init, apply)``) with the few things a driver must ask of a state."""

from __future__ import annotations

import contextlib
import contextvars
import functools
import math
import operator
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._io import check_writable
from .._progress import Progress
from ..checks import unchecked
from . import checkpoint as ckpt
from .engines import ENGINES, Engine, check_engine, default_engine, engine_module  # noqa: F401
from .settings import RunSettings, header_options

# XLA's CPU backend hands some reductions to YNNPACK, whose per-call set-up outweighs the work of
# the small reductions in a simulation step
COMPILER_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}


def flatten_batch(s, batch, convert=jnp.asarray):
    """The leaves of ``s``, ``convert``ed (e.g. to host arrays), with their leading ``batch``
    axes flattened into one."""

    def flat(x):
        x = convert(x)
        return x.reshape((-1,) + x.shape[len(batch) :])

    return jax.tree_util.tree_map(flat, s)


def unflatten_batch(s, batch, convert=lambda x: x):
    """:func:`flatten_batch` undone: the leading axis of every leaf back to ``batch``."""
    return jax.tree_util.tree_map(lambda x: convert(x.reshape(batch + x.shape[1:])), s)


def lockstep(run, s, batch):
    """``run`` (a function of states with one batch axis) applied to ``s``, whose leading axes
    ``batch`` (replicas, parameter points) are flattened into one. With several local devices
    (e.g. ``--xla_force_host_platform_device_count``, which the CLI sets to the CPU count) and a
    batch they divide, each device runs its share with its own loop (``shard_map``: no
    communication)."""
    flat = flatten_batch(s, batch)
    devices = jax.local_devices()
    size = math.prod(batch)
    if len(devices) > 1 and size % len(devices) == 0:
        mesh = jax.sharding.Mesh(np.array(devices), ("replica",))
        spec = jax.sharding.PartitionSpec("replica")
        # (check_vma off: the replicas' loop conditions reduce over a vmap axis, per device)
        run = jax.shard_map(run, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)
    return unflatten_batch(run(flat), batch)


@dataclass(frozen=True)
class Simulator:
    """An engine of a simulator, as the driver sees it.

    ``name``: the checkpoints' simulator ("dsmc", "md"); ``init(point, key)``: the state of one
    replica (traceable: the driver ``vmap``s it over points and replicas); ``advance(state, n)``:
    n ticks of a state with leading (points, replicas) axes; ``fresh(state)``: the observables
    restarted (after equilibration); ``collisions(state)``: collisions since they restarted;
    ``ticks_per_tau``: ticks per mean free time; ``check(state, points, done, start)``: raise
    ``ValueError`` unless a state read from a file is one the engines can run ``done`` ticks
    into its run, the observables restarted at tick ``start``."""

    name: str
    init: Callable
    advance: Callable
    fresh: Callable
    collisions: Callable
    ticks_per_tau: int
    check: Callable


def simulator(name, config, engine, *, init, fresh, collisions, ticks_per_tau,
              check, init_config=None, only=None, why=None) -> Simulator:  # fmt: skip
    """The :class:`Simulator` of ``engine`` (None: :func:`default_engine`) for the simulator
    package ``jaxgran.sim.<name>``, whose engines are :class:`~.engines.Engine` modules
    (``only``: those able to run ``config``, None: all, ``why`` saying so); ``init(p,
    config, key)`` and ``fresh(s, config)`` of one replica, ``check(s, points, config, done,
    start)`` of a batch. ``init_config``: the config ``init`` and ``fresh`` are given (default
    ``config``), one that leaves out the fields they do not read, so that runs whose configs
    differ only there share their compiled programs."""
    module = engine_module(name, engine, only, why=why)
    shared = config if init_config is None else init_config
    return Simulator(
        name=name,
        init=_bound(init, shared),
        advance=module.chunked(config),
        fresh=lambda s: _fresh_batch(s, fresh, shared),
        collisions=collisions,
        ticks_per_tau=ticks_per_tau,
        check=lambda s, q, done, start: check(s, q, config, done, start),
    )


@functools.lru_cache(maxsize=32)
def _bound(init, config):
    """``init(·, config, ·)``, the same function for equal configs, so that the compiled initial
    states of :func:`initial_states` serve every run at that config."""
    return lambda q, k: init(q, config, k)


@functools.partial(jax.jit, static_argnums=(1, 2))
def _fresh_batch(s, fresh, config):
    """``fresh(s, config)`` of a state with leading batch axes (those of its scalar ``time``)."""
    return lockstep(jax.vmap(lambda x: fresh(x, config)), s, s.time.shape)


def compiled_chunks(advance_jit, config):
    """``advance(s, n)`` for the driver from ``advance_jit(s, config, n)`` (jitted, ``config``
    static): ``n`` passed as an array, so that one program serves every chunk length."""
    return lambda s, n: advance_jit(s, config, jnp.asarray(n, jnp.int32))


@dataclass(frozen=True)
class Timing:
    """Where a run's wall time went: ``startup_s`` (initial states or the checkpoint read,
    compilation or numba's cache load), ``equilibration_s``, then ``sampling_s`` with
    ``collisions`` processed; ``wall_s`` is their sum."""

    startup_s: float
    equilibration_s: float
    sampling_s: float
    collisions: int

    @property
    def wall_s(self):
        return self.startup_s + self.equilibration_s + self.sampling_s

    @property
    def collisions_per_s(self):
        return self.collisions / self.sampling_s if self.sampling_s > 0 else float("nan")


def simulate(sim: Simulator, points, n_points: int, settings: RunSettings, *,
             resume: ckpt.Checkpoint | None = None, header: dict | None = None):  # fmt: skip
    """Run ``sim`` at every point and replica: its initial states (or those of the
    :class:`~jaxgran.sim.checkpoint.Checkpoint` ``resume``), ``settings.equilibration`` mean
    free times, the observables restarted, then ``settings.duration`` τ, in chunks of
    ``settings.chunk`` τ. ``settings.checkpoint`` is saved (with ``header``) after every chunk
    and on KeyboardInterrupt, which is raised again. Returns (state, :class:`Timing`)."""
    t0 = time.perf_counter()
    checkpoint = settings.checkpoint
    shown = Progress() if settings.progress else None
    n_equil = int(round(settings.equilibration * sim.ticks_per_tau))
    n_total = n_equil + int(round(settings.duration * sim.ticks_per_tau))
    chunk = max(1, int(round(settings.chunk * sim.ticks_per_tau)))
    start = lambda: initial_states(sim.init, points, n_points, settings.replicas, settings.key)
    if resume is None:
        state, done = start(), 0
    else:
        state, done = resume.state(jax.eval_shape(start)), resume.done
        if done > n_total:
            raise ValueError(
                f"the checkpoint {resume.path} is {done} ticks into its run, past the "
                f"duration={settings.duration:g} asked for ({n_total} ticks)"
            )
        try:  # before any engine indexes memory with what the file says
            sim.check(jax.device_get(state), points, done, n_equil if done >= n_equil else 0)
        except ValueError as err:
            raise ValueError(f"{resume.path} is not a state this run can continue: {err}") from None
    state = jax.block_until_ready(sim.advance(state, 0))  # compiles (or loads numba's cache)
    t_ready = time.perf_counter()
    sampling = done >= n_equil
    t_sample, c_sample = (time.perf_counter(), sim.collisions(state)) if sampling else (None, 0)
    try:
        while done < n_total:
            n = min(chunk, (n_equil - done) if done < n_equil else n_total - done)
            state = sim.advance(state, n)
            done += n
            if done == n_equil:
                state = jax.block_until_ready(sim.fresh(state))
                t_sample, c_sample = time.perf_counter(), 0
            if checkpoint is not None:
                ckpt.save(checkpoint, state, done, header)
            if shown:
                shown.update(done / n_total, _progress(sim, state, done, n_total, t0, t_sample,
                                                       c_sample))  # fmt: skip
    except KeyboardInterrupt:
        if checkpoint is not None:  # the last whole chunk's state: resuming repeats no tick
            ckpt.save(checkpoint, state, done, header)
        raise
    jax.block_until_ready(state)
    t_end = time.perf_counter()
    if shown:
        shown.close()
    t_sample = t_end if t_sample is None else max(t_sample, t_ready)
    timing = Timing(t_ready - t0, t_sample - t_ready, t_end - t_sample,
                    sim.collisions(state) - c_sample)  # fmt: skip
    return state, timing


@dataclass(frozen=True)
class Spec:
    """A simulator, as :func:`run` applies the one driver to it.

    ``name``: the package ``jaxgran.sim.<name>`` of its engines, and the checkpoints'
    simulator; ``options``: the frozen dataclass of its own options (sizes, the model's knobs;
    fields made with :func:`~.settings.setting`); ``ticks``: the field of ``options`` that is
    ticks (steps, samples) per mean free time; ``lag_fraction``: the longest MSD lag by
    default, a fraction of the run; ``configure(points, options, max_lag=, lags=)``: the
    static config, its arguments checked; ``simulator(config, engine)``: the
    :class:`Simulator`; ``measure(state, config)``: the observables of a point's state;
    ``engines(options)``: (the engines able to run them, None: all; why not the others);
    ``check(state, config)``: raise after a run that is invalid; ``theory(config)``: a
    function of a point giving the theory the results carry beside the first Sonine."""

    name: str
    options: type
    ticks: str
    lag_fraction: float
    configure: Callable
    simulator: Callable
    measure: Callable
    engines: Callable = lambda options: (None, None)
    check: Callable | None = None
    theory: Callable | None = None


def run(spec: Spec, p, settings: RunSettings, options) -> tuple[list[dict], Any, Any]:
    """What every simulator's ``run`` does: check the arguments, take the lag grid (and refuse
    other options) from the checkpoint ``settings.resume``, build the config, :func:`simulate`
    the spec's simulator, :meth:`Spec.check` the final state. The longest MSD lag is
    ``settings.max_lag`` mean free times, or by default ``spec.lag_fraction`` of the run; the
    checkpoints' header holds the settings and ``options`` (:func:`~.settings.header_options`).
    Returns ``(results, state, config)``: :func:`results` per point (with ``spec.theory``)."""
    only, why = spec.engines(options)
    engine = check_engine(settings.engine, only, why=why)
    points, n_points = batch_points(p)
    ticks_name, ticks_per_tau = spec.ticks, getattr(options, spec.ticks)
    duration, lags = settings.duration, settings.lags
    # a given lag grid needs no two lags of the run's own grid, but still a run that can finish
    _check_run_length(duration, ticks_per_tau, ticks_name, spec.lag_fraction, lags is None)
    longest = longest_lag(duration, ticks_per_tau, spec.lag_fraction)
    if settings.max_lag is not None and lags is None:
        if settings.max_lag > duration:
            raise ValueError(
                f"max_lag must be in (0, duration={duration:g}] mean free times, "
                f"got {settings.max_lag!r}"
            )
        longest = max(int(round(settings.max_lag * ticks_per_tau)), 2)
    if settings.checkpoint is not None:  # before the run, not at its first chunk
        check_writable(settings.checkpoint, "checkpoint")
    saved = None
    if settings.resume is not None:
        saved = ckpt.load(settings.resume, spec.name, spec.options)
    if saved is not None and lags is None:  # the grid was made for the saved duration
        try:
            ticks_saved = float(saved.options["duration"]) * ticks_per_tau
            lags = check_lags(saved.options["lags"], ticks_saved)
        except ValueError as err:
            raise ValueError(f"{saved.path}: the checkpoint's {err}") from None
    elif lags is not None:
        lags = check_lags(lags, float(duration) * ticks_per_tau)
    config = spec.configure(points, options, max_lag=longest, lags=lags)
    settings = replace(settings, engine=engine, lags=tuple(config.lags))
    header = ckpt.run_header(spec.name, points, **header_options(settings, options))
    if saved is not None:
        saved.check(header)
    if _CHECKING.get():  # before the memory check: the run may be meant for a bigger machine
        raise Checked(config)
    state_size = settings.replicas * n_points * (config.particles + config.tracers) * 400
    check_memory(state_size, f"the {spec.name.upper()} state")
    with unchecked():  # the points are checked: programs with no run-time check, kept on disk
        sim = spec.simulator(config, engine)
        state, timing = simulate(sim, points, n_points, settings, resume=saved, header=header)
    if spec.check is not None:
        spec.check(state, config)
    theory = None if spec.theory is None else spec.theory(config)
    measure = lambda si: spec.measure(si, config)  # noqa: E731
    return results(state, points, n_points, measure, timing, engine, theory), state, config


_CHECKING = contextvars.ContextVar("jaxgran_sim_checking", default=False)


class Checked(Exception):
    """Raised by :func:`run` under :func:`checking` once the arguments have passed: ``config``."""

    def __init__(self, config):
        super().__init__("checked")
        self.config = config


@contextlib.contextmanager
def checking():
    """Inside, a simulator's ``run`` checks its arguments, builds its config and raises
    :class:`Checked` (with the config) instead of simulating: what a campaign does to each
    point before any worker starts, so that a plan's bad options fail there."""
    token = _CHECKING.set(True)
    try:
        yield
    finally:
        _CHECKING.reset(token)


def _progress(sim, state, done, n_total, t0, t_sample, c_sample):
    now = time.perf_counter()
    if t_sample is None:
        phase = "equilibrating"
    else:
        rate = (sim.collisions(state) - c_sample) / max(now - t_sample, 1e-9)
        phase = f"{rate:,.3g} collisions/s"
    return (f"{sim.name}: {done}/{n_total} ticks ({100 * done / n_total:.0f}%), "
            f"{now - t0:.1f} s, {phase}")  # fmt: skip


CONVERGED_ORDER = 4
"""P = P0 = K of the converged theory that every run reports beside its measurements."""


def theory_at(p) -> dict:
    """The run's point ``params`` (every field, φ and nσ² both) and the theory there:
    ``theory`` (first Sonine: D0* of Eq. 4.4, γ0 of Eq. 2.6.2, Δ* of Eq. 1.17, a2 = b2 = 0)
    and ``converged`` (:func:`jaxgran.sonine.solve` at order :data:`CONVERGED_ORDER`)."""
    from .. import gas, sonine, tracer
    from ..params import FIELDS
    from ..transport import D0

    s = sonine.solve(p, CONVERGED_ORDER, transport=False)
    params = {f: float(getattr(p, f)) for f in FIELDS}
    return dict(
        params={**params, "n_sigma2": float(gas.reduced_density(p.phi))},
        theory=dict(D0=float(D0(p)), gamma0=float(tracer.gamma0(p)),
                    delta_star=float(gas.delta_star(p.alpha)), a2=0.0, b2=0.0),
        converged=dict(order=CONVERGED_ORDER, D0=float(s.D0), gamma0=float(s.gamma0),
                       delta_star=float(s.delta_star), a2=float(s.a[0]), b2=float(s.b[0]),
                       settled=bool(s.settled), converged=bool(s.converged)),
    )  # fmt: skip


def results(state, points, n_points, measure, timing: Timing, engine, extra=None):
    """Per point: ``measure(state of the point)`` plus ``theory_D0`` (first Sonine, Eq. 4.4),
    :func:`theory_at` the point (``params``, ``theory``, ``converged``), ``extra(point)``, the
    ``engine`` and the run's timing: ``wall_s`` (the whole run), ``startup_s`` (initial
    states, compilation or cache load), ``equilibration_s`` and ``collisions_per_s`` (every
    point and replica's collisions over the sampling phase's wall time)."""
    from ..transport import D0

    out = []
    for si, pi in per_point(state, points, n_points):
        r = measure(si)
        r.update(theory_D0=float(D0(pi)), **theory_at(pi), **(extra(pi) if extra else {}))
        r.update(engine=engine, wall_s=timing.wall_s, startup_s=timing.startup_s,
                 equilibration_s=timing.equilibration_s,
                 collisions_per_s=timing.collisions_per_s)  # fmt: skip
        out.append(r)
    return out


def batch_points(p):
    """Check a run's parameters; the parameter point(s) of ``p`` as 1-D NumPy fields."""
    from ..checks import check_params

    p = check_params(p)
    points = jax.tree_util.tree_map(lambda x: np.atleast_1d(np.asarray(x, dtype=float)), p)
    n_points = max(np.size(x) for x in jax.tree_util.tree_leaves(points))
    points = jax.tree_util.tree_map(lambda x: np.broadcast_to(x, (n_points,)).copy(), points)
    return points, n_points


MAX_TICKS = 10**9  # a run past this many steps or samples would take weeks on any machine


def longest_lag(duration, ticks_per_tau, lag_fraction):
    """The longest MSD lag, ``lag_fraction`` × the ticks of ``duration`` τ of ``ticks_per_tau``
    ticks each (0 for a run without end, which :func:`_check_run_length` refuses)."""
    ticks = float(duration) * ticks_per_tau
    return int(ticks * lag_fraction) if math.isfinite(ticks) else 0


def _check_run_length(duration, ticks_per_tau, name, lag_fraction, two_lags=True):
    """Refuse, before anything is compiled, a run too long to finish or (``two_lags``) too
    short for an MSD of two lags."""
    if not isinstance(ticks_per_tau, (int, np.integer)) or ticks_per_tau > 10**4:
        raise ValueError(f"{name} must be an integer in [1, 10000], got {ticks_per_tau!r}")
    if ticks_per_tau < 1:
        return  # make_config says why
    ticks = float(duration) * ticks_per_tau
    if not math.isfinite(ticks) or ticks > MAX_TICKS:
        raise ValueError(
            f"duration={duration:g} with {name}={ticks_per_tau} is {ticks:.3g} "
            f"ticks, more than the {MAX_TICKS:.0e} a run can finish"
        )
    if two_lags and int(ticks * lag_fraction) < 2:
        shortest = 2 / (lag_fraction * ticks_per_tau)
        raise ValueError(
            f"duration={duration:g} is too short for an MSD of two lags "
            f"(at least {shortest:g} mean free times with {name}={ticks_per_tau})"
        )


def check_lags(lags, ticks):
    """``lags`` (a lag grid given, or read from a checkpoint) as a tuple of ints; ``ValueError``
    unless they rise strictly from at least 1 to at most ``ticks`` (the run's length), as the
    grid of a fresh run (:func:`jaxgran.sim.observables.log_lags`) does."""
    try:
        out = tuple(operator.index(x) for x in lags)
    except TypeError:
        raise ValueError(f"lags must be a sequence of integers, got {lags!r}"[:200]) from None
    if not out or out[0] < 1 or any(b <= a for a, b in zip(out, out[1:])) or out[-1] > ticks:
        raise ValueError(
            f"lags must rise strictly from 1 or more to at most the run's {ticks:g} ticks, got "
            f"{len(out)} lags from {out[:1]} to {out[-1:]}"
        )
    return out


def check_memory(estimate, what, advice="fewer particles, tracers or replicas"):
    """Refuse a computation that would need more than 80% of this machine's memory."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return
    if estimate > 0.8 * total:
        raise ValueError(
            f"{what} needs about {estimate / 2**30:.3g} GiB, more than this machine's "
            f"{total / 2**30:.3g} GiB allows: {advice}"
        )


def initial_states(init, points, n_points, replicas, key):
    """``init(point, key)`` for every point and replica: a state with axes (points, replicas)."""
    keys = jax.random.split(jax.random.PRNGKey(key), n_points * replicas)
    keys = keys.reshape(n_points, replicas, -1)
    pj = jax.tree_util.tree_map(jnp.asarray, points)
    return _batched(init)(pj, keys)


@functools.lru_cache(maxsize=32)
def _batched(init):
    """``init`` over (points, replicas), compiled once per ``init`` (~4 s on a CPU, most of a
    small run's start-up): a sweep or campaign of runs at one config pays it once."""
    return jax.jit(jax.vmap(jax.vmap(init, (None, 0))))


def per_point(state, points, n_points):
    """(state of point i, its Params with float fields) for each point."""
    for i in range(n_points):
        yield (
            jax.tree_util.tree_map(lambda x, i=i: x[i], state),
            jax.tree_util.tree_map(lambda x, i=i: float(x[i]), points),
        )
