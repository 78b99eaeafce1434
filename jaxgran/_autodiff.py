"""Forward-mode derivative helpers (every derivative of the theory comes from these)."""

import jax
import jax.numpy as jnp


def derivative(f, x):
    """∂f/∂x at ``x`` for a scalar function of one scalar (one ``jax.jvp``)."""
    x = jnp.asarray(x, dtype=jnp.result_type(x, 1.0))
    return jax.jvp(f, (x,), (jnp.ones_like(x),))[1]


def log_derivative(f, x):
    """x ∂f/∂x at ``x``: the derivative along the scaling x → s x at s = 1."""
    x = jnp.asarray(x, dtype=jnp.result_type(x, 1.0))
    return jax.jvp(f, (x,), (x,))[1]
