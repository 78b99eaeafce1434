"""What the DSMC and the MD share: the tracer MSD on a lag grid (a ring of time origins), the
D0* fit and reduction, and the chunked driver with progress, checkpoint and resume.

A checkpoint is a NumPy ``.npz`` archive, loaded with ``allow_pickle=False`` so that no file can
run code: the state's leaves as arrays and a JSON ``header`` with the format version, the
simulator, every physical and static option of the run (the parameters, sizes, seed, engine,
lag grid), the ticks done and the package versions. A resume takes its options from the
header; a run whose options differ is refused, except ``collision_times``, which may be
changed (extended, or shortened down to what is done) while the lag grid stays the saved one."""

from __future__ import annotations

import importlib.metadata
import json
import math
import os
import sys
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from . import gas
from ._io import atomic
from .params import FIELDS


@dataclass(frozen=True)
class LagGrid:
    """Observation ticks: a new time origin every ``origin_every`` ticks, the MSD kept at the
    ages ``lags`` (in ticks), for ``groups`` groups of tracers."""

    lags: tuple = (1,)
    origin_every: int = 50
    groups: int = 8

    @property
    def origins(self):
        return max(self.lags) // self.origin_every + 2

    @property
    def max_matches(self):
        """The most time origins whose age is on the lag grid at any one tick."""
        return self.matches.shape[1]

    @property
    def matches(self):
        """(origin_every, S, 2) int table: at a tick k with k mod origin_every = ρ, the origins
        made m = 0, 1, … periods ago have ages ρ + m·origin_every; row ρ lists (m, lag index)
        for the ages on the lag grid (m = −1: padding)."""
        e, index = self.origin_every, {lag: i for i, lag in enumerate(self.lags) if lag > 0}
        rows = [
            [(m, index[r + m * e]) for m in range(self.origins) if r + m * e in index]
            for r in range(e)
        ]
        S = max(1, max(len(row) for row in rows))
        table = np.full((e, S, 2), -1, np.int32)
        for r, row in enumerate(rows):
            table[r, : len(row)] = np.reshape(row, (-1, 2))
        return table


# XLA's CPU backend hands some reductions to YNNPACK, which is several times slower on the
# small reductions of a simulation step (measured: the DSMC step 10% faster without)
COMPILER_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}


def lockstep(run, s, batch):
    """``run`` (a function of states with one batch axis) applied to ``s``, whose leading axes
    ``batch`` (replicas, parameter points) are flattened into one. With several local devices
    (e.g. ``--xla_force_host_platform_device_count``, which the CLI sets to the CPU count) and a
    batch they divide, each device runs its share with its own loop (``shard_map``: no
    communication)."""
    flat = jax.tree_util.tree_map(lambda x: jnp.reshape(x, (-1,) + jnp.shape(x)[len(batch) :]), s)
    devices = jax.local_devices()
    size = math.prod(batch)
    if len(devices) > 1 and size % len(devices) == 0:
        mesh = jax.sharding.Mesh(np.array(devices), ("replica",))
        spec = jax.sharding.PartitionSpec("replica")
        # (check_vma off: the replicas' loop conditions reduce over a vmap axis, per device)
        run = jax.shard_map(run, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)
    return jax.tree_util.tree_map(lambda x: x.reshape(batch + x.shape[1:]), run(flat))


def log_lags(max_lag, n=60):
    """About ``n`` distinct integer lags, log-spaced from 1 to ``max_lag``."""
    return tuple(int(x) for x in np.unique(np.round(np.geomspace(1, max(max_lag, 1), n))))


def default_groups(tracers):
    """Tracer groups for the error bar: the largest of 8, 4, 2, 1 dividing ``tracers``."""
    return next(g for g in (8, 4, 2, 1) if tracers % g == 0)


def msd_empty(grid: LagGrid, tracers, dtype=None):
    """(origin_r, origin_step, msd_sum, msd_count) with no origin recorded yet."""
    K, L = grid.origins, len(grid.lags)
    return (
        jnp.zeros((K, tracers, 2), dtype),
        jnp.full((K,), -1, jnp.int32),
        jnp.zeros((L, tracers), dtype),
        jnp.zeros((L,), dtype),
    )


def msd_record(msd, k, r, grid: LagGrid):
    """Record the unwrapped tracer positions ``r`` (N0, 2) at tick ``k``: a new origin every
    ``origin_every`` ticks (ring buffer), and |r(k) − r(k − lag)|² summed per tracer (grouped
    only in :func:`fit_D0`) for the (static number of) origins whose age is on the lag grid."""
    origin_r, origin_step, msd_sum, msd_count = msd
    slot = (k // grid.origin_every) % grid.origins
    new_origin = k % grid.origin_every == 0
    origin_r = origin_r.at[slot].set(jnp.where(new_origin, r, origin_r[slot]))
    origin_step = origin_step.at[slot].set(jnp.where(new_origin, k, origin_step[slot]))
    K, e = grid.origins, grid.origin_every
    m, lag_index = jnp.asarray(grid.matches)[k % e].T  # (S,): see LagGrid.matches
    sel = (slot - m) % K
    ok = (m >= 0) & (origin_step[sel] == k - (k % e + m * e)) & (origin_step[sel] >= 0)
    d = r[None] - origin_r[sel]
    d2 = d[..., 0] ** 2 + d[..., 1] ** 2  # (S, N0); written out: summing an axis of 2 is slow
    row = jnp.where(ok, lag_index, len(grid.lags))  # out of bounds: dropped
    msd_sum = msd_sum.at[row].add(d2, mode="drop")  # rows: lags (no transpose)
    msd_count = msd_count.at[row].add(jnp.ones_like(row, msd_count.dtype), mode="drop")
    return origin_r, origin_step, msd_sum, msd_count


def mean_free_time(phi):
    """τ = 1/ν_c, ν_c = √(2π) χ n σ v0 (the Enskog collision frequency of a gas disk), in the
    simulations' units σ = m = 1 and v0 = √(2T/m) = 1 (the predicted HSS temperature T = 1/2)."""
    return 1.0 / (math.sqrt(2.0 * math.pi) * gas.chi(phi) * gas.reduced_density(phi))


def temperature(v2, mass=1.0):
    """T = m⟨v²⟩/2 (d = 2) from the mean square speed ``v2`` = ⟨v²⟩."""
    return 0.5 * mass * v2


def kurtosis(v2, v4):
    """a2 = ⟨v⁴⟩/(2⟨v²⟩²) − 1 (d = 2) from the means ``v2`` = ⟨v²⟩ and ``v4`` = ⟨v⁴⟩."""
    return v4 / (2.0 * v2**2) - 1.0


def fit_D0(
    lag_times, msd_sum, msd_count, grid: LagGrid, tracers, *, T, mass_ratio, n_sigma2, fit_from=0.2
):
    """MSD curves per tracer group (summed over leading replica axes) and D0* from a straight-line
    fit of MSD(t) on t ∈ [fit_from·t_max, t_max] (Eq. 5.2b: D_tracer = slope/2d), reduced like
    the theory: D0* = (m0²ν/ρT) D0 with D0 = ρ D_tracer/m0 (Eq. 5.2), ν = nσ√(2T/m), i.e.
    D0* = μ n σ √(2T) D_tracer/T (m = σ = 1). Returns (D0*, its standard error over groups and
    replicas, lag times, mean MSD, MSD per group and replica)."""
    L = len(grid.lags)
    count = np.asarray(msd_count).reshape(-1, L)
    # back to (replicas, N0, L), contiguous, so the group sums add in msd_record's old order
    msd = np.ascontiguousarray(np.swapaxes(np.asarray(msd_sum).reshape(-1, L, tracers), 1, 2))
    per_group = msd.reshape(-1, grid.groups, tracers // grid.groups, L).sum(2)
    per_group = per_group / np.maximum(count[:, None, :], 1) / (tracers / grid.groups)
    per_group = per_group.reshape(-1, L)  # (replicas*groups, L)
    valid = count.min(axis=0) > 0
    window = valid & (lag_times >= fit_from * lag_times[valid].max())
    slopes = np.polyfit(lag_times[window], per_group[:, window].T, 1)[0]
    d0 = slopes * (mass_ratio * n_sigma2 * math.sqrt(2 * T) / T / 4.0)
    err = float(np.std(d0, ddof=1) / math.sqrt(d0.size)) if d0.size > 1 else float("nan")
    curves = per_group[:, valid]
    return float(np.mean(d0)), err, lag_times[valid], curves.mean(axis=0), curves


def common_observables(s, config, tick, fit_from=0.2) -> dict:
    """What :func:`jaxgran.dsmc.measure` and :func:`jaxgran.md.measure` read alike from a state
    (one replica, or leading batch axes reduced over): D0* ± error from the MSD
    (:func:`fit_D0`; ``tick`` is the time between observations), T, γ0 = T0/T, Δ* = Δ/√(2T),
    a2, the observed time, the MSD curves."""
    samples = np.sum(s.samples)
    T = float(np.sum(s.T_sum) / samples)
    D0, D0_err, lags, msd, msd_groups = fit_D0(
        np.asarray(config.lags) * float(np.ravel(tick)[0]),
        s.msd_sum,
        s.msd_count,
        config,
        config.tracers,
        T=T,
        mass_ratio=float(np.ravel(s.model.mass_ratio)[0]),
        n_sigma2=float(np.ravel(s.model.n_sigma2)[0]),
        fit_from=fit_from,
    )
    return dict(
        D0=D0,
        D0_err=D0_err,
        T=T,
        gamma0=float(np.sum(s.T0_sum) / samples) / T,
        delta_star=float(np.ravel(s.model.delta)[0]) / math.sqrt(2 * T),
        a2=float(np.sum(s.a2_sum) / samples),
        time=float(np.ravel(s.time)[0]),
        lags=lags,
        msd=msd,
        msd_groups=msd_groups,
    )


def simulate(config, points, n_points, *, init, advance, fresh, collisions, label, ticks_per_tau,
             replicas, key, equilibration, collision_times, chunk_collisions, checkpoint, resume,
             progress, header):  # fmt: skip
    """The driver both ``run`` functions share: ``init(point, key)`` for every point and replica
    (or the state of the :class:`Checkpoint` ``resume``), then :func:`drive` with the lengths in
    mean free times τ (``ticks_per_tau`` observation ticks each); ``header`` describes the run
    in its checkpoints. Returns (state, wall seconds including compilation, collisions
    processed)."""
    t0 = time.perf_counter()
    n_equil = int(round(equilibration * ticks_per_tau))
    n_total = n_equil + int(round(collision_times * ticks_per_tau))
    start = lambda: initial_states(init, points, n_points, replicas, key)
    if resume is None:
        state, done = start(), 0
    else:
        state, done = resume.state(jax.eval_shape(start)), resume.done
        if done > n_total:
            raise ValueError(
                f"the checkpoint {resume.path} is {done} ticks into its run, past the "
                f"collision_times={collision_times:g} asked for ({n_total} ticks)"
            )
    return drive(
        state,
        advance,
        fresh,
        n_equil=n_equil,
        n_total=n_total,
        chunk=max(1, int(round(chunk_collisions * ticks_per_tau))),
        checkpoint=checkpoint,
        done=done,
        header=header,
        progress=progress,
        collisions=collisions,
        label=label,
        t0=t0,
    )


def results(state, points, n_points, measure, wall, processed, extra=None):
    """Per point: ``measure(state of the point)`` plus ``theory_D0`` (first Sonine, Eq. 4.4),
    ``extra(point)``, ``wall_s`` and ``collisions_per_s`` (every collision of the run, all points
    and replicas, equilibration included, over the wall time including compilation)."""
    from .transport import D0

    out = []
    for si, pi in per_point(state, points, n_points):
        r = measure(si)
        r.update(theory_D0=float(D0(pi)), **(extra(pi) if extra else {}))
        r.update(wall_s=wall, collisions_per_s=processed / wall)
        out.append(r)
    return out


def drive(
    state,
    advance,
    fresh,
    *,
    n_equil,
    n_total,
    chunk,
    checkpoint,
    progress,
    collisions,
    label,
    done=0,
    header=None,
    t0=None,
):
    """Advance ``state`` (``done`` ticks into its run) by ``advance(state, n)`` in chunks of
    ``chunk`` ticks up to ``n_total``, calling ``fresh`` once the first ``n_equil`` ticks are
    done; save ``checkpoint`` (with ``header``) after every chunk and on KeyboardInterrupt,
    which is raised again. Returns (state, wall seconds, collisions processed including the
    equilibration's)."""
    t0 = time.perf_counter() if t0 is None else t0
    processed = 0
    try:
        while done < n_total:
            n = min(chunk, (n_equil - done) if done < n_equil else n_total - done)
            state = advance(state, n)
            done += n
            if done == n_equil:
                processed += collisions(state)
                state = fresh(state)
            if checkpoint is not None:
                save_checkpoint(checkpoint, state, done, header)
            if progress:
                sys.stderr.write(
                    f"\r{label}: {done}/{n_total} ({100 * done / n_total:.0f}%), "
                    f"{time.perf_counter() - t0:.1f} s, {collisions(state):,.0f} collisions "
                    "since equilibration"
                )
    except KeyboardInterrupt:
        if checkpoint is not None:  # the last whole chunk's state: resuming repeats no tick
            save_checkpoint(checkpoint, state, done, header)
        raise
    jax.block_until_ready(state)
    wall = time.perf_counter() - t0
    if progress:
        sys.stderr.write("\n")
    return state, wall, processed + collisions(state)


FORMAT = 1


def _versions():
    out = {}
    for package in ("jaxgran", "jax", "numba"):
        try:
            out[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            out[package] = None
    return out


def run_header(simulator, p, **options):
    """The JSON header of a run's checkpoints: simulator, parameters (lists, one entry per
    point) and options; what a resume compares."""
    params = {f: np.ravel(getattr(p, f)).astype(float).tolist() for f in FIELDS}
    options = {k: list(v) if isinstance(v, tuple) else v for k, v in options.items()}
    return dict(format=FORMAT, simulator=simulator, params=params, options=options)


def save_checkpoint(path, state, done, header):
    """Write ``state`` (``done`` ticks into the run of ``header``) to ``path``, atomically."""
    leaves = [np.asarray(x) for x in jax.tree_util.tree_leaves(jax.device_get(state))]
    meta = dict(header or {}, done=int(done), leaves=len(leaves), versions=_versions())
    arrays = {f"leaf{i}": x for i, x in enumerate(leaves)}
    with atomic(path, "wb") as fh:
        np.savez(fh, header=np.array(json.dumps(meta)), **arrays)


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint read back: its ``path``, JSON ``header``, ticks ``done`` and leaves."""

    path: str
    header: dict
    done: int
    leaves: tuple

    @property
    def options(self) -> dict:
        return self.header["options"]

    def state(self, template):
        """The saved state with the structure of ``template`` (a state or its shapes);
        ``ValueError`` if the leaves do not fit it."""
        want = jax.tree_util.tree_leaves(template)
        if len(want) != len(self.leaves):
            raise ValueError(f"{self.path}: the checkpoint does not hold this run's state")
        for i, (w, x) in enumerate(zip(want, self.leaves)):
            if tuple(w.shape) != x.shape or np.dtype(w.dtype) != x.dtype:
                raise ValueError(
                    f"{self.path}: array {i} of the checkpoint is {x.dtype}{list(x.shape)}, "
                    f"this run's state needs {np.dtype(w.dtype)}{list(w.shape)}"
                )
        treedef = jax.tree_util.tree_structure(template)
        return jax.tree_util.tree_unflatten(treedef, [jnp.asarray(x) for x in self.leaves])

    def check(self, header):
        """Refuse a run whose ``header`` differs from the saved one (other than in
        ``collision_times``), naming the option and both values."""
        for group in ("params", "options"):
            saved, asked = self.header[group], header[group]
            for name in sorted(set(saved) | set(asked)):
                if name == "collision_times":
                    continue
                a, b = saved.get(name), asked.get(name)
                if a != b:
                    raise ValueError(
                        f"{self.path} was made with {name}={_show(a)}, not {_show(b)}: resume "
                        "with the checkpoint's options (only collision_times may change)"
                    )


def _show(value):
    return value[0] if isinstance(value, list) and len(value) == 1 else value


def load_checkpoint(path, simulator) -> Checkpoint:
    """Read a checkpoint written by :func:`save_checkpoint` for ``simulator`` ("dsmc" or
    "md"). Never unpickles; anything that is not such a checkpoint raises ``ValueError``."""
    path = str(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            header = json.loads(str(archive["header"]))
            leaves = tuple(archive[f"leaf{i}"] for i in range(int(header["leaves"])))
    except FileNotFoundError:
        raise ValueError(f"checkpoint {path!r} does not exist") from None
    except IsADirectoryError:
        raise ValueError(f"checkpoint {path!r} is a directory") from None
    except Exception as err:  # a pickle, a truncated archive, a foreign .npz, bad JSON, …
        reason = f"{type(err).__name__}: {err}".splitlines()[0][:200]
        if "pickle" in reason:  # numpy's advice to load it unsafely is not for us to give
            reason = "it holds pickled data, which jaxgran never loads"
        raise ValueError(f"{path!r} is not a readable jaxgran checkpoint ({reason})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ValueError(f"{path!r} is not a jaxgran checkpoint of format {FORMAT}")
    if header.get("simulator") != simulator:
        raise ValueError(
            f"{path!r} is a checkpoint of the {header.get('simulator')} simulation, "
            f"not of the {simulator}"
        )
    return Checkpoint(path, header, int(header["done"]), leaves)


def batch_points(p, replicas, collision_times, equilibration):
    """Check a run's arguments; the parameter point(s) of ``p`` as 1-D NumPy fields."""
    from .checks import check_params, require

    p = check_params(p)
    points = jax.tree_util.tree_map(lambda x: np.atleast_1d(np.asarray(x, dtype=float)), p)
    n_points = max(np.size(x) for x in jax.tree_util.tree_leaves(points))
    points = jax.tree_util.tree_map(lambda x: np.broadcast_to(x, (n_points,)).copy(), points)
    require(collision_times, lambda x, xp: x > 0, "collision_times must be > 0")
    require(equilibration, lambda x, xp: x >= 0, "equilibration must be >= 0")
    if replicas < 1:
        raise ValueError(f"replicas must be >= 1, got {replicas}")
    return points, n_points


MAX_TICKS = 10**9  # a run past this many steps or samples would take weeks on any machine


def longest_lag(collision_times, ticks_per_tau, name, lags_per_tick, check=True):
    """The longest MSD lag, ``lags_per_tick`` × the ticks of ``collision_times`` τ of
    ``ticks_per_tau`` ticks each; with ``check``, first refuse (before anything is compiled) a
    run too long to finish or too short for two lags."""
    if check:
        _check_run_length(collision_times, ticks_per_tau, name, lags_per_tick)
    ticks = float(collision_times) * ticks_per_tau
    return int(ticks * lags_per_tick) if math.isfinite(ticks) else 0


def _check_run_length(collision_times, ticks_per_tau, name, lags_per_tick):
    if not isinstance(ticks_per_tau, (int, np.integer)) or ticks_per_tau > 10**4:
        raise ValueError(f"{name} must be an integer in [1, 10000], got {ticks_per_tau!r}")
    if ticks_per_tau < 1:
        return  # make_config says why
    ticks = float(collision_times) * ticks_per_tau
    if not math.isfinite(ticks) or ticks > MAX_TICKS:
        raise ValueError(
            f"collision_times={collision_times:g} with {name}={ticks_per_tau} is {ticks:.3g} "
            f"ticks, more than the {MAX_TICKS:.0e} a run can finish"
        )
    if int(ticks * lags_per_tick) < 2:
        shortest = 2 / (lags_per_tick * ticks_per_tau)
        raise ValueError(
            f"collision_times={collision_times:g} is too short for an MSD of two lags "
            f"(at least {shortest:g} mean free times with {name}={ticks_per_tau})"
        )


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
    return jax.jit(jax.vmap(jax.vmap(init, (None, 0))))(pj, keys)


def per_point(state, points, n_points):
    """(state of point i, its Params with float fields) for each point."""
    for i in range(n_points):
        yield (
            jax.tree_util.tree_map(lambda x, i=i: x[i], state),
            jax.tree_util.tree_map(lambda x, i=i: float(x[i]), points),
        )
