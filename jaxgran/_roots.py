"""A bracketed, differentiable scalar root finder (used for γ0 and the marginal curves)."""

from collections.abc import Callable

import jax
import jax.numpy as jnp
from jax import lax

from ._typing import Array, ArrayLike


def _bracketed_newton(f, x0, lo, hi):
    """Newton steps from ``x0``, replaced by bisection whenever they leave the bracket.

    Needs f(lo) > 0 > f(hi) (elementwise); the bracket is updated with every evaluation,
    so it always contains a sign change. The iteration stops when the step or the bracket is
    below 64 ulp of the root, when Newton starts cycling between two values (the rounding
    noise of f is reached), or after 100 steps.
    """
    eps = jnp.finfo(x0.dtype).eps

    def active(x, step):
        return step > 64 * eps * jnp.maximum(jnp.abs(x), eps)

    def body(state):
        x, previous, lo, hi, step, it = state
        fx, dfx = jax.jvp(f, (x,), (jnp.ones_like(x),))
        lo, hi = jnp.where(fx > 0, x, lo), jnp.where(fx > 0, hi, x)
        newton = x - fx / dfx
        inside = (newton >= lo) & (newton <= hi) & jnp.isfinite(newton)
        new = jnp.where(fx == 0, x, jnp.where(inside, newton, 0.5 * (lo + hi)))
        new_step = jnp.where(new == previous, 0.0, jnp.minimum(jnp.abs(new - x), hi - lo))
        go = active(x, step)  # converged elements stay put (batched calls = vmapped calls)
        return (
            jnp.where(go, new, x),
            jnp.where(go, x, previous),
            lo,
            hi,
            jnp.where(go, new_step, step),
            it + 1,
        )

    def cond(state):
        x, _, _, _, step, it = state
        return jnp.any(active(x, step)) & (it < 100)

    init = (x0, jnp.full_like(x0, jnp.nan), lo, hi, jnp.full_like(x0, jnp.inf), 0)
    return lax.while_loop(cond, body, init)[0]


def bracketed_root(f: Callable[[Array], Array], x0: Array, lo: ArrayLike, hi: ArrayLike) -> Array:
    """Root of ``f`` in (lo, hi), given f(lo) > 0 > f(hi), started at ``x0``.

    Differentiable with respect to anything ``f`` closes over, by the implicit function
    theorem (:func:`jax.lax.custom_root`), not by unrolling the iterations.
    """
    lo, hi = (jnp.broadcast_to(jnp.asarray(b, x0.dtype), x0.shape) for b in (lo, hi))
    return lax.custom_root(
        f, x0, lambda g, x: _bracketed_newton(g, x, lo, hi), lambda g, y: y / g(jnp.ones_like(y))
    )
