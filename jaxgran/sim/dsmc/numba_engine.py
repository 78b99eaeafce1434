"""The DSMC's compiled engine (``engine="numba"``, the default on a CPU): each replica's steps
one after the other, the replicas in parallel threads without the GIL (``prange``), on the
same :class:`~jaxgran.sim.dsmc.state.State` as the JAX engine.

The step is the JAX engine's, candidate by candidate in the same slot order (chunks of
``width_gg`` gas then ``width_tg`` tracer slots): the same majorants and candidate counts, the
same σ̂ sampling and collision arithmetic (:func:`_candidate` is tested against the JAX rounds
on the same candidates), the same flight, snapshot and observables. Only the random numbers
differ: the JAX engine splits ``key`` every step, this one hashes (``key``, step, slot) with
SplitMix64, so a replica's numbers depend on nothing but its key and its step counter (any
thread may run it, and a resumed run draws what the uninterrupted one drew).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections import namedtuple

import jax
import jax.numpy as jnp
import numba
import numpy as np

from ...collisions import impulse
from .. import numba_views
from ..driver import flatten_batch, unflatten_batch
from ..observables import kurtosis
from .state import BINS, C2_MAX, Config, Model, State

_jit = functools.partial(numba.njit, cache=True, error_model="numpy")
_impulse = _jit(inline=numba_views.INLINE)(impulse)  # the one collision rule, Eq. (2.2.1bis)
_kurtosis = _jit(inline=numba_views.INLINE)(kurtosis)  # the one kurtosis, of .observables
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S32 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(32)
_LOW, _S11 = np.uint64(0xFFFFFFFF), np.uint64(11)


@_jit(inline=numba_views.INLINE)
def _mix(z):
    """SplitMix64's output function: a bijection of 64-bit words with full avalanche."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@_jit(inline=numba_views.INLINE)
def _word(base, i):
    """The i-th word of the stream that starts at ``base`` (SplitMix64: a Weyl sequence, mixed)."""
    return _mix(base + np.uint64(i + 1) * _GOLDEN)


@_jit(inline=numba_views.INLINE)
def _below(x, n):
    """⌊x n / 2³²⌋ for a 32-bit x: uniform on 0..n−1 to within n/2³² (like the JAX engine's
    modulo)."""
    return np.int64((x * np.uint64(n)) >> _S32)


@_jit(inline=numba_views.INLINE)
def _candidate(vel, a, b, r, w, alpha, delta, M, Mb, N, acc):
    """Try candidate (a, b) with u·w = ``r``: accept if r < |g|, then σ̂ from
    Θ(σ̂·g)(σ̂·g) (x = 2r/|g| − 1) and the collision v_a −= M j σ̂, v_b += Mb j σ̂ (Mb = 0:
    b unchanged), written as v + (v' − v) like the JAX engine's scatter-add. ``acc``
    accumulates Δ Σ|v|², Δ Σ|v|⁴ (gas), Δ Σ|v|², Δ Σ|v|⁴ (tracers) and the largest new |v|²
    of each. Returns 1 if accepted, plus 2 if |g| exceeded the majorant."""
    g0, g1 = vel[a, 0] - vel[b, 0], vel[a, 1] - vel[b, 1]
    speed = math.sqrt(g0 * g0 + g1 * g1)
    bad = 2 if speed > w else 0
    if not r < speed:
        return bad
    h0, h1 = g0 / speed, g1 / speed
    x = min(max(2.0 * r / speed - 1.0, -1.0), 1.0)
    c = math.sqrt(1.0 - x * x)
    s0, s1 = c * h0 + x * -h1, c * h1 + x * h0
    j = _impulse(s0 * g0 + s1 * g1, alpha, delta)
    for p, f in ((a, -M), (b, Mb)):  # (−M j) s0 = −(M j s0) exactly: v_a − M j σ̂ as in JAX
        if f == 0.0:
            continue
        n0, n1 = vel[p, 0] + f * j * s0, vel[p, 1] + f * j * s1
        old = vel[p, 0] ** 2 + vel[p, 1] ** 2
        vel[p, 0] += n0 - vel[p, 0]
        vel[p, 1] += n1 - vel[p, 1]
        new = vel[p, 0] ** 2 + vel[p, 1] ** 2  # of what was written, for an exact speed bound
        if p < N:
            acc[0] += new - old
            acc[1] += new * new - old * old
            acc[4] = max(acc[4], new)
        else:
            acc[2] += new - old
            acc[3] += new * new - old * old
            acc[5] = max(acc[5], new)
    return 1 + bad


@_jit
def _record_msd(k, rt, origin_r, origin_step, msd_sum, msd_count, matches, e):
    """:meth:`jaxgran.sim.observables.MSD.record` of the positions ``rt`` at tick ``k``."""
    K = origin_step.shape[0]
    slot = (k // e) % K
    if k % e == 0:
        origin_r[slot] = rt
        origin_step[slot] = k
    rho = k % e
    for q in range(matches.shape[1]):
        m, lag = matches[rho, q, 0], matches[rho, q, 1]
        sel = (slot - m) % K
        if m < 0 or origin_step[sel] != k - (rho + m * e) or origin_step[sel] < 0:
            continue
        for i in range(rt.shape[0]):
            dx, dy = rt[i, 0] - origin_r[sel, i, 0], rt[i, 1] - origin_r[sel, i, 1]
            msd_sum[lag, i] += dx * dx + dy * dy
        msd_count[lag] += 1.0


@_jit
def _snapshot(s, N):
    """:func:`jaxgran.sim.dsmc.state.snapshot`: exact moments and speed bounds, tracer kurtosis
    and the c² histograms."""
    vel, P = s.vel, s.vel.shape[0]
    s2 = np.zeros(4)
    top = np.zeros(2)
    for p in range(P):
        v2 = vel[p, 0] ** 2 + vel[p, 1] ** 2
        if p < N:
            s2[0] += v2
            s2[1] += v2 * v2
            top[0] = max(top[0], v2)
        else:
            s2[2] += v2
            s2[3] += v2 * v2
            top[1] = max(top[1], v2)
    s.speed2_bound[:] = top
    s.moments[:] = s2
    N0 = P - N
    mean_g, mean_t = s2[0] / N, s2[2] / N0
    s.snapshots[0] += 1.0
    s.a2_tracer[0] += _kurtosis(mean_t, s2[3] / N0)
    for p in range(P):
        v2 = vel[p, 0] ** 2 + vel[p, 1] ** 2
        species = 1 if p >= N else 0
        k = int(math.floor(v2 / (mean_t if species else mean_g) * (BINS / C2_MAX)))
        if k < BINS:
            s.histogram[species, k] += 1.0


@_jit
def _replica(s, m, N, Kg, Kt, kick, spc, matches, e, n_steps):
    """``n_steps`` steps of one replica ``s`` (a :data:`Replica` of views into the batch) of
    the model ``m`` (a :data:`Constants` of scalars)."""
    alpha, alpha0, M, M0, delta, delta0 = m.alpha, m.alpha0, m.M, m.M0, m.delta, m.delta0
    dt, rate_gg, rate_tg, mass_ratio = m.dt, m.rate_gg, m.rate_tg, m.mass_ratio
    vel, N0 = s.vel, s.rt.shape[0]
    seed = _mix((np.uint64(s.key[0]) << _S32) | np.uint64(s.key[1]))
    acc = np.zeros(6)
    for _ in range(n_steps):
        base = _word(seed, s.step[0])  # this step's stream
        w = 2.0 * math.sqrt(s.speed2_bound[0]) + 2.0 * delta
        w0 = math.sqrt(s.speed2_bound[1]) + math.sqrt(s.speed2_bound[0]) + 2.0 * delta0
        e_gg, e_tg = rate_gg * w + s.carry[0], rate_tg * w0 + s.carry[1]
        n_gg, n_tg = math.floor(e_gg), math.floor(e_tg)
        s.carry[0], s.carry[1] = e_gg - n_gg, e_tg - n_tg
        acc[:] = 0.0
        hits_gg = hits_tg = bad = 0
        for c in range(int(max(math.ceil(n_gg / Kg), math.ceil(n_tg / Kt)))):
            for i in range(c * Kg, min((c + 1) * Kg, n_gg)):
                x, y = _word(base, 4 * i), _word(base, 4 * i + 1)
                a = _below(x >> _S32, N)
                b = _below(x & _LOW, N - 1)
                b += b >= a
                r = (np.float64(y >> _S11) + 0.5) * 2.0**-53 * w
                out = _candidate(vel, a, b, r, w, alpha, delta, 0.5, 0.5, N, acc)
                hits_gg += out & 1
                bad += out >> 1
            for i in range(c * Kt, min((c + 1) * Kt, n_tg)):
                x, y = _word(base, 4 * i + 2), _word(base, 4 * i + 3)
                a = N + _below(x >> _S32, N0)
                b = _below(x & _LOW, N)
                r = (np.float64(y >> _S11) + 0.5) * 2.0**-53 * w0
                out = _candidate(vel, a, b, r, w0, alpha0, delta0, M, M0 if kick else 0.0, N, acc)
                hits_tg += out & 1
                bad += out >> 1
        s.speed2_bound[0] = max(s.speed2_bound[0], acc[4])
        s.speed2_bound[1] = max(s.speed2_bound[1], acc[5])
        for q in range(4):
            s.moments[q] += acc[q]
        k = s.step[0] + 1
        s.step[0] = k
        s.time[0] += dt
        s.collisions_gg[0] += hits_gg
        s.collisions_tg[0] += hits_tg
        s.violations[0] += bad
        for i in range(N0):  # free flight with the new velocities
            s.rt[i, 0] += vel[N + i, 0] * dt
            s.rt[i, 1] += vel[N + i, 1] * dt
        if k % spc == 0:
            _snapshot(s, N)
        _record_msd(k, s.rt, s.msd_origin_r, s.msd_origin_step, s.msd_sum, s.msd_count, matches,
                    e)  # fmt: skip
        v2, v4, v2t = s.moments[0] / N, s.moments[1] / N, s.moments[2] / N0
        T, T0 = 0.5 * v2, 0.5 * mass_ratio * v2t
        s.samples[0] += 1.0
        s.T[0] += T
        s.T0[0] += T0
        s.Tmix[0] += (N * T + N0 * T0) / (N + N0)
        s.a2[0] += _kurtosis(v2, v4)
        s.v04[0] += s.moments[3] / N0


VIEWS = numba_views.leaves(State, [f.name for f in dataclasses.fields(State) if f.name != "model"],
                           {"msd": "msd_"})  # fmt: skip
"""{Replica field: the path of the State leaf it views}: every leaf but the model's (which
:data:`Constants` holds)."""
Replica = namedtuple("Replica", list(VIEWS))
Constants = namedtuple("Constants", [f.name for f in dataclasses.fields(Model)])
_row, _constants = numba_views.row(Replica), numba_views.row(Constants)


@numba.njit(cache=True, parallel=True, error_model="numpy")
def _replicas(batch, mdl, N, Kg, Kt, kick, spc, matches, e, n_steps):
    """:func:`_replica` for every replica of ``batch`` (leading axis), in parallel threads."""
    for r in numba.prange(batch.vel.shape[0]):
        _replica(_row(batch, r), _constants(mdl, r), N, Kg, Kt, kick, spc, matches, e, n_steps)


def run_in_place(s: State, config: Config, n_steps: int):
    """Advance the host state ``s`` (NumPy leaves, one leading replica axis, writable) by
    ``n_steps`` steps in place."""
    R = s.step.shape[0]
    views = {}
    for name, path in VIEWS.items():
        x = numba_views.field(s, path)
        views[name] = x.reshape(R, -1) if x.ndim == 1 else x  # scalars: (R, 1) views
    # writable float64 copies, whatever the state's arrays: one compiled signature
    mdl = {f: np.array(np.broadcast_to(getattr(s.model, f), (R,)), np.float64)
           for f in Constants._fields}  # fmt: skip
    _replicas(Replica(**views), Constants(**mdl), config.particles,
              config.width_gg, config.width_tg, config.kick, config.steps_per_collision,
              config.matches, config.origin_every, int(n_steps))  # fmt: skip


def advance(s: State, config: Config, n_steps: int) -> State:
    """``n_steps`` steps of a concrete state with any leading batch axes (not modified)."""
    batch = s.step.shape
    flat = flatten_batch(s, batch, np.array)  # a copy
    run_in_place(flat, config, n_steps)
    return unflatten_batch(flat, batch, jnp.asarray)


def chunked(config: Config):
    """``advance(s, n)`` for the driver, on host arrays: each chunk copies the state into the
    arrays of the chunk before last (two sets in turn) and runs there, so that no chunk
    allocates and the state a Ctrl-C leaves to the checkpoint is whole."""
    spare = []

    def advance_chunk(s, n):
        batch = s.step.shape
        flat = flatten_batch(s, batch, np.asarray)
        work = spare.pop() if spare else jax.tree_util.tree_map(np.empty_like, flat)
        jax.tree_util.tree_map(np.copyto, work, flat)
        run_in_place(work, config, n)
        if all(isinstance(x, np.ndarray) for x in jax.tree_util.tree_leaves(s)):
            spare.append(flat)  # the chunk before's arrays: free once this chunk is done
        return unflatten_batch(work, batch)

    return advance_chunk
