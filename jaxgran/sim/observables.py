"""What every simulator measures alike: the tracer MSD on a lag grid (a ring of time
origins), the running sums of the temperatures and the kurtosis, and the D0* fit.

Both are pytrees that a state holds as named sub-pytrees (``State.msd``, ``State.sums``); an
engine adds one sample with :meth:`MSD.record` and :meth:`Sums.record` (or, compiled, with the
same arithmetic in the same order: the numba engines are tested against these)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from .. import gas
from ..statistics import standard_error

if TYPE_CHECKING:
    from typing_extensions import Self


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

    def is_origin(self, tick):
        """Whether the tick(s) ``tick`` start a time origin (NumPy or JAX integers)."""
        return tick % self.origin_every == 0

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


def log_lags(max_lag, n=60):
    """About ``n`` distinct integer lags, log-spaced from 1 to ``max_lag``."""
    return tuple(int(x) for x in np.unique(np.round(np.geomspace(1, max(max_lag, 1), n))))


def default_groups(tracers):
    """Tracer groups for the error bar: the largest of 8, 4, 2, 1 dividing ``tracers``."""
    return next(g for g in (8, 4, 2, 1) if tracers % g == 0)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class MSD:
    """The tracer MSD on a :class:`LagGrid`: the unwrapped positions at the last ``origins``
    time origins (a ring buffer) and, per lag and tracer, the sum of |r(t0 + lag) − r(t0)|²
    over the origins that reached that age (grouped only in :func:`fit_D0`)."""

    origin_r: jax.Array  # (K, N0, 2) positions at the time origins
    origin_step: jax.Array  # (K,) tick of each origin (-1: unused)
    sum: jax.Array  # (L, N0) rows: lags (the scatter of record needs no transpose)
    count: jax.Array  # (L,) origins summed per lag

    @staticmethod
    def pair(x, x0):
        """|x − x0|², written out: XLA's CPU sum over an axis of length 2 is a loop."""
        d = x - x0
        return d[..., 0] ** 2 + d[..., 1] ** 2

    @classmethod
    def empty(cls, grid: LagGrid, tracers, dtype=None) -> Self:
        K, L = grid.origins, len(grid.lags)
        return cls(
            origin_r=jnp.zeros((K, tracers, 2), dtype),
            origin_step=jnp.full((K,), -1, jnp.int32),
            sum=jnp.zeros((L, tracers), dtype),
            count=jnp.zeros((L,), dtype),
        )

    def record(self, k, r, grid: LagGrid) -> Self:
        """Record the unwrapped tracer positions ``r`` (N0, 2) at tick ``k``: a new origin
        every ``origin_every`` ticks, and |r(k) − r(k − lag)|² for the (static number of)
        origins whose age is on the lag grid (:attr:`LagGrid.matches`)."""
        K, e = grid.origins, grid.origin_every
        slot = (k // e) % K
        new_origin = grid.is_origin(k)
        origin_r = self.origin_r.at[slot].set(jnp.where(new_origin, r, self.origin_r[slot]))
        origin_step = self.origin_step.at[slot].set(
            jnp.where(new_origin, k, self.origin_step[slot])
        )
        m, lag_index = jnp.asarray(grid.matches)[k % e].T  # (S,)
        sel = (slot - m) % K
        ok = (m >= 0) & (origin_step[sel] == k - (k % e + m * e)) & (origin_step[sel] >= 0)
        d2 = self.pair(r[None], origin_r[sel])  # (S, N0)
        row = jnp.where(ok, lag_index, len(grid.lags))  # out of bounds: dropped
        return type(self)(
            origin_r=origin_r,
            origin_step=origin_step,
            sum=self.sum.at[row].add(d2, mode="drop"),
            count=self.count.at[row].add(jnp.ones_like(row, self.count.dtype), mode="drop"),
        )


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class VACF(MSD):
    """The tracer velocity autocorrelation on the same lag grid: Σ v(t0 + lag)·v(t0) over the
    origins, per lag and tracer (:meth:`MSD.record` with the velocities)."""

    @staticmethod
    def pair(x, x0):
        return x[..., 0] * x0[..., 0] + x[..., 1] * x0[..., 1]


def per_group(lagged: MSD, grid: LagGrid, tracers):
    """(replicas·groups, L) means per tracer group of the lag sums of ``lagged`` (an MSD or
    VACF, leading replica axes flattened), and which lags every replica reached."""
    L = len(grid.lags)
    count = np.asarray(lagged.count).reshape(-1, L)
    # back to (replicas, N0, L), contiguous, so that the group sums add in tracer order
    per = np.ascontiguousarray(np.swapaxes(np.asarray(lagged.sum).reshape(-1, L, tracers), 1, 2))
    groups = per.reshape(-1, grid.groups, tracers // grid.groups, L).sum(2)
    groups = groups / np.maximum(count[:, None, :], 1) / (tracers / grid.groups)
    return groups.reshape(-1, L), count.min(axis=0) > 0


def temperature(v2, mass=1.0):
    """T = m⟨v²⟩/2 (d = 2) from the mean square speed ``v2`` = ⟨v²⟩."""
    return 0.5 * mass * v2


def kurtosis(v2, v4):
    """a2 = ⟨v⁴⟩/(2⟨v²⟩²) − 1 (d = 2) from the means ``v2`` = ⟨v²⟩ and ``v4`` = ⟨v⁴⟩ (of the
    tracers: b2)."""
    return v4 / (2.0 * v2**2) - 1.0


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Sums:
    """Running sums over the samples of T, T0 = γ0 T, T_mix = (N T + N0 T0)/(N + N0), the
    gas kurtosis a2 and the tracers' ⟨v0⁴⟩. The tracer kurtosis b2 is taken from the means
    over the samples (:meth:`b2`), not summed per sample as a2 is: the kurtosis of one
    sample of N0 speeds is biased by −1/(N0 + 1) (exponential v0², Dirichlet weights), −1/9
    with 8 tracers, where a2's −1/(N + 1) over the gas is small."""

    samples: jax.Array
    T: jax.Array
    T0: jax.Array
    Tmix: jax.Array
    a2: jax.Array
    v04: jax.Array

    @classmethod
    def zero(cls, dtype=None) -> Sums:
        return cls(*(jnp.zeros((), dtype) for _ in dataclasses.fields(cls)))

    def record(self, means, mass_ratio, particles, tracers) -> Sums:
        """Add one sample from ``means`` = (⟨v²⟩, ⟨v⁴⟩ of the gas, ⟨v0²⟩, ⟨v0⁴⟩ of the
        tracers)."""
        T, a2 = temperature(means[0]), kurtosis(means[0], means[1])
        T0 = temperature(means[2], mass_ratio)
        return Sums(
            samples=self.samples + 1,
            T=self.T + T,
            T0=self.T0 + T0,
            Tmix=self.Tmix + (particles * T + tracers * T0) / (particles + tracers),
            a2=self.a2 + a2,
            v04=self.v04 + means[3],
        )

    def b2(self, mass_ratio):
        """The tracer kurtosis b2 = ⟨v0⁴⟩/(2⟨v0²⟩²) − 1 of the means over the samples (with
        ⟨v0²⟩ = 2 T0/μ; the sums and ``mass_ratio`` host arrays of any, equal, batch axes)."""
        return kurtosis(2.0 * self.T0 / (mass_ratio * self.samples), self.v04 / self.samples)


def mean_free_time(phi):
    """τ = 1/ν_c, ν_c = √(2π) χ n σ v0 (the Enskog collision frequency of a gas disk), in the
    simulations' units σ = m = 1 and v0 = √(2T/m) = 1 (the predicted HSS temperature T = 1/2)."""
    return 1.0 / (math.sqrt(2.0 * math.pi) * gas.chi(phi) * gas.reduced_density(phi))


def green_kubo(lag_times, vacf: VACF, grid: LagGrid, tracers, *, v2, T, mass_ratio, n_sigma2):
    """The Green–Kubo D_tracer(t) = (1/d) ∫₀^t ⟨v0(0)·v0(s)⟩ ds (d = 2, trapezoids on the lag
    grid from C(0) = ⟨v0²⟩ = ``v2``), reduced like :func:`fit_D0`'s D0*, per tracer group.
    Returns (D0* at the longest lag, its standard error, lag times, mean VACF, mean D0*(t))."""
    curves, valid = per_group(vacf, grid, tracers)
    t = np.concatenate([[0.0], lag_times[valid]])
    c = np.concatenate([np.full((curves.shape[0], 1), v2), curves[:, valid]], axis=1)
    running = (
        np.concatenate(
            [
                np.zeros((c.shape[0], 1)),
                np.cumsum(0.5 * (c[:, 1:] + c[:, :-1]) * np.diff(t), axis=1),
            ],
            axis=1,
        )
        / 2.0
    )
    d0 = running[:, 1:] * (mass_ratio * n_sigma2 * math.sqrt(2 * T) / T)
    err = float(standard_error(d0[:, -1]))
    return float(np.mean(d0[:, -1])), err, t[1:], c[:, 1:].mean(axis=0), d0.mean(axis=0)


def fit_D0(lag_times, msd: MSD, grid: LagGrid, tracers, *, T, mass_ratio, n_sigma2, fit_from=0.2):
    """MSD curves per tracer group (summed over leading replica axes) and D0* from a straight-line
    fit of MSD(t) on t ∈ [fit_from·t_max, t_max] (Eq. 5.2b: D_tracer = slope/2d), reduced like
    the theory: D0* = (m0²ν/ρT) D0 with D0 = ρ D_tracer/m0 (Eq. 5.2), ν = nσ√(2T/m), i.e.
    D0* = μ n σ √(2T) D_tracer/T (m = σ = 1). Returns (D0*, its standard error over groups and
    replicas, lag times, mean MSD, MSD per group and replica)."""
    groups, valid = per_group(msd, grid, tracers)
    window = valid & (lag_times >= fit_from * lag_times[valid].max())
    slopes = np.polyfit(lag_times[window], groups[:, window].T, 1)[0]
    d0 = slopes * (mass_ratio * n_sigma2 * math.sqrt(2 * T) / T / 4.0)
    err = float(standard_error(d0))
    curves = groups[:, valid]
    return float(np.mean(d0)), err, lag_times[valid], curves.mean(axis=0), curves


def common_observables(s, config, tick, fit_from=0.2) -> dict:
    """What every simulator's ``measure`` reads alike from a state (one replica, or leading
    batch axes reduced over): D0* ± error from the MSD (:func:`fit_D0`; ``tick`` is the time
    between observations), T, γ0 = T0/T, Δ* = Δ/√(2T), the gas and tracer kurtosis a2, b2
    (means over the samples; errors over replicas), the observed time, the MSD curves."""
    samples = np.sum(s.sums.samples)
    T = float(np.sum(s.sums.T) / samples)
    D0, D0_err, lags, msd, msd_groups = fit_D0(
        np.asarray(config.lags) * float(np.ravel(tick)[0]),
        s.msd,
        config,
        config.tracers,
        T=T,
        mass_ratio=float(np.ravel(s.model.mass_ratio)[0]),
        n_sigma2=float(np.ravel(s.model.n_sigma2)[0]),
        fit_from=fit_from,
    )
    # per replica (the leading axes of the sums), for standard errors as D0_err's
    each = lambda x: np.ravel(np.asarray(x, float))  # noqa: E731
    n_r = each(s.sums.samples)
    per = jax.tree_util.tree_map(each, s.sums)
    mu = each(np.broadcast_to(s.model.mass_ratio, np.shape(s.sums.T0)))
    return dict(
        D0=D0,
        D0_err=D0_err,
        T=T,
        gamma0=float(np.sum(s.sums.T0) / samples) / T,
        gamma0_err=float(standard_error(each(s.sums.T0) / each(s.sums.T))),
        delta_star=float(np.ravel(s.model.delta)[0]) / math.sqrt(2 * T),
        a2=float(np.sum(s.sums.a2) / samples),
        a2_err=float(standard_error(each(s.sums.a2) / n_r)),
        b2=float(jax.tree_util.tree_map(np.sum, per).b2(mu[0])),
        b2_err=float(standard_error(per.b2(mu))),
        time=float(np.ravel(s.time)[0]),
        lags=lags,
        msd=msd,
        msd_groups=msd_groups,
    )


def expect(ok, text):
    """Raise ``ValueError(text)`` unless ``ok`` holds everywhere: one invariant of a state read
    from a file, checked before any engine indexes memory with it."""
    if not np.all(ok):
        raise ValueError(text)


def check_model(saved, points, config, model):
    """Refuse (``ValueError``) a saved batch of models (leading axes: points, replicas) that is
    not ``model(point, config)`` of every point, field by field, to 1e-12."""
    want = jax.device_get(jax.vmap(lambda q: model(q, config))(points))
    for f in dataclasses.fields(want):
        expect(np.isclose(getattr(saved, f.name), np.expand_dims(getattr(want, f.name), 1),
                          rtol=1e-12, atol=0),
               f"its model's {f.name} is not that of its parameters")  # fmt: skip


def check_observed(lagged, sums: Sums, grid: LagGrid, first, last):
    """Refuse observables (host arrays with any leading batch axes) that are not what recording
    the ticks ``first`` … ``last`` leaves: in each of ``lagged`` (an MSD, a VACF) the origins'
    ticks in the ring and the count of origins per lag (so a lag grid that is not the one the
    sums were made on is caught), sums that are finite; ``samples`` in :class:`Sums`."""
    e, K = grid.origin_every, grid.origins
    lags = np.asarray(grid.lags)
    first_origin, last_origin = -(-first // e), last // e
    count = np.maximum(np.where(last - lags >= first, (last - lags) // e - first_origin + 1, 0), 0)
    steps = np.full(K, -1)
    for m in range(max(first_origin, last_origin - K + 1), last_origin + 1):
        steps[m % K] = m * e
    for x in lagged:
        name = type(x).__name__
        expect(np.isfinite(x.sum), f"the {name} sums are not finite")
        expect(np.isfinite(x.origin_r), f"the {name}'s origins are not finite")
        expect(x.origin_step == steps, f"the {name}'s time origins are not those of its ticks")
        expect(x.count == count, f"the {name}'s counts per lag do not fit its lag grid")
    expect(sums.samples == max(last - first + 1, 0), "the running sums' sample count is wrong")
    for name in (f.name for f in dataclasses.fields(Sums) if f.name != "samples"):
        expect(np.isfinite(getattr(sums, name)), f"the running sum of {name} is not finite")
