"""The computations the figures draw: the first-Sonine curves along α, the converged theory
(:func:`_converged`, one compiled program for every order) and the simulation runs
(:func:`_simulate`), cached in the process (:data:`_RUNS`) so that figures share them."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..checks import check_params, unchecked
from ..params import FIELDS, Params
from ..theory import coefficients
from . import protocols
from .protocols import ALPHAS

_coefficients = jax.jit(jax.vmap(coefficients))


def _alpha_curves(base: Params):
    """All coefficients along alpha = alpha0 = ALPHAS at the other parameters of ``base``."""
    a = jnp.asarray(ALPHAS)
    full = lambda v: jnp.full_like(a, v)
    p = Params(
        alpha=a,
        alpha0=a,
        size_ratio=full(base.size_ratio),
        mass_ratio=full(base.mass_ratio),
        phi=full(base.phi),
        lam=full(base.lam),
        gstar=full(base.gstar),
    )
    with unchecked():  # checked here: a program the disk cache keeps
        return p, {k: np.asarray(v) for k, v in _coefficients(check_params(p)).items()}


@functools.cache
def _solve(top):
    from .. import sonine

    # one program for every order (compiling each order took ~80% of the theory figures)
    return jax.jit(jax.vmap(lambda p, k: sonine.padded(p, (k, k, k), top)))


_CHUNK = 64  # every batch padded to chunks of this size: one compilation in all


def _converged(points, orders=None):
    """The converged theory (:func:`jaxgran.sonine.padded`) at a list of parameter dicts and
    their orders P = P0 = K (a list, default SONINE_ORDER), as one Solution of arrays."""
    points = [{**Params().__dict__, "alpha0": q["alpha"], **q} for q in points]
    n = len(points)
    orders = np.broadcast_to(np.asarray(protocols.SONINE_ORDER if orders is None else orders), (n,))
    inside = (orders >= 1) & (orders <= protocols.SONINE_ORDER)
    if not np.issubdtype(orders.dtype, np.integer) or not np.all(inside):
        raise ValueError(
            f"Sonine orders must be integers in 1..{protocols.SONINE_ORDER}, got {orders}"
        )
    points += [points[-1]] * (-n % _CHUNK)
    orders = np.concatenate([orders, np.full(-n % _CHUNK, orders[-1])])

    def batch(k):
        return Params(
            **{f: jnp.asarray([float(q[f]) for q in points[k : k + _CHUNK]]) for f in FIELDS}
        )

    with unchecked():  # the points are checked (below): a program the disk cache keeps
        chunks = [
            jax.device_get(
                _solve(protocols.SONINE_ORDER)(check_params(batch(k)), orders[k : k + _CHUNK])
            )
            for k in range(0, len(points), _CHUNK)
        ]
    return jax.tree_util.tree_map(lambda *x: np.concatenate(x)[:n], *chunks)


_RUNS = {}  # (method, points, density, settings): results, so that figures share their runs


def _simulate(method, points, n_sigma2, **run):
    """One vectorized run of ``method`` ("DSMC" or "MD") with the settings ``run`` over a list
    of parameter dicts at density ``n_sigma2``; returns the result dicts. A run asked for again
    in the same process (by another figure) is not redone: the same results."""
    from ..gas import solid_fraction
    from ..sim import dsmc, md

    key = (method, n_sigma2, tuple(tuple(sorted(q.items())) for q in points),
           tuple(sorted(run.items())))  # fmt: skip
    if key in _RUNS:
        return _RUNS[key]
    batch = Params(
        **{f: jnp.asarray([q[f] for q in points]) for f in points[0]},
        phi=jnp.full(len(points), solid_fraction(n_sigma2)),
    )
    results, _, _ = (dsmc if method == "DSMC" else md).run(batch, progress=True, **run)
    _RUNS[key] = results
    return results
