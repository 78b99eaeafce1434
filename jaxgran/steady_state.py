"""The homogeneous steady state (HSS) at Sonine orders P (gas) and P0 (tracer): the Galerkin
equations ⟨S_p(c1'²) − S_p(c1²)⟩ = 0 for p = 1..P (unknowns Δ*, a_2..a_P; p = 1 is ζ* = 0)
and the same for the tracer (unknowns γ0, b_2..b_P0), solved by Newton's method from the
first-Sonine values and differentiated implicitly (:func:`jax.lax.custom_root`)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .collision_moments import _coefficients, _gas_pair, _hss_degree, _hss_moments, _tracer_pair
from .params import Params

_NEWTON_STEPS = 30


def _order(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1 (a Sonine order), got {value!r}")
    return int(value)


def _newton(f, x0):
    """Root of f: R^n → R^n from x0 by Newton's method, until the step is below 64 ulp of
    the root or after ``_NEWTON_STEPS`` steps; converged lanes are frozen, so a batched call
    equals the vmapped one. Gradients by the implicit function theorem."""
    eps = jnp.finfo(x0.dtype).eps

    def newton(g, x):
        def active(x, step):
            return step > 64 * eps * jnp.maximum(jnp.max(jnp.abs(x)), 1.0)

        def body(state):
            x, step, it = state
            new = x - jnp.linalg.solve(jax.jacfwd(g)(x), g(x))
            go = active(x, step)
            return jnp.where(go, new, x), jnp.where(go, jnp.max(jnp.abs(new - x)), step), it + 1

        def cond(state):
            x, step, it = state
            return active(x, step) & (it < _NEWTON_STEPS)

        return lax.while_loop(cond, body, (x, jnp.asarray(jnp.inf, x.dtype), 0))[0]

    def tangent_solve(g, y):
        return jnp.linalg.solve(jax.jacfwd(g)(y), y)

    return lax.custom_root(f, x0, newton, tangent_solve)


def _gas_residual(z, alpha, P):
    a = _coefficients(z[1:], z.dtype)
    return _hss_moments(_gas_pair(alpha, z[0], _hss_degree(a, a, P)), a, a, P)


def _tracer_residual(z, p: Params, delta0_star, a, P0):
    gamma0 = jnp.exp(z[0])  # log γ0 keeps the temperature positive during the iteration
    b = _coefficients(z[1:], z.dtype)
    pair = _tracer_pair(p, gamma0, delta0_star, _hss_degree(b, a, P0))
    return _hss_moments(pair, b, a, P0)


def _pinned(residual, z, order):
    """The equations of the unknowns z[i], i ≥ ``order``, replaced by z[i] = 0: a system
    sized for a higher order solved at ``order`` (the identity when the order is the size)."""
    if isinstance(order, int) and order == z.shape[0]:
        return residual
    return jnp.where(jnp.arange(z.shape[0]) < order, residual, z)


def _solve_hss(p: Params, ds1, g1, orders, sizes):
    """Gas HSS (Δ*, a), tracer HSS (log γ0, b) and the largest residual at ``orders``
    (P, P0) in unknowns of ``sizes``, by Newton's method from the first-Sonine Δ*, γ0."""
    (P, P0), (nP, nP0) = orders, sizes
    dtype = jnp.result_type(ds1, g1)
    zeros = functools.partial(jnp.zeros, dtype=dtype)

    def gas_residual(z):
        return _pinned(_gas_residual(z, p.alpha, nP), z, P)

    z_gas = _newton(gas_residual, jnp.concatenate([ds1[None], zeros(nP - 1)]))
    a, d0 = z_gas[1:], p.lam * z_gas[0]  # Δ0* = λΔ* with the order-P Δ*
    g_coef = _coefficients(a, dtype)

    def tracer_residual(z):
        return _pinned(_tracer_residual(z, p, d0, g_coef, nP0), z, P0)

    z_tr = _newton(tracer_residual, jnp.concatenate([jnp.log(g1)[None], zeros(nP0 - 1)]))
    residual = jnp.maximum(
        jnp.max(jnp.abs(gas_residual(z_gas))), jnp.max(jnp.abs(tracer_residual(z_tr)))
    )
    return z_gas, z_tr, residual
