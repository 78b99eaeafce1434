"""Binary collision rules of the Δ-model (Sec. 2), shared by the DSMC and the MD.

σ̂ is the unit vector along the line of centres with σ̂·g12 > 0 (g12 = v1 − v2): for hard disks
at contact it points from particle 1 to particle 2 while they approach.
"""

import jax.numpy as jnp

__all__ = ["collide_gas", "collide_tracer", "impulse", "normal_velocity"]


def normal_velocity(v1, v2, sigma):
    """σ̂·g12, kept with a trailing axis of length 1."""
    return jnp.sum(sigma * (v1 - v2), axis=-1, keepdims=True)


def collide_gas(v1, v2, sigma, alpha, delta):
    """Eqs. (1.1)–(1.2): gas–gas collision, v1' = v1 − [½(1+α)(σ̂·g12) + Δ]σ̂, v2' = v2 + (same)σ̂,
    so that (σ̂·g12') = −α(σ̂·g12) − 2Δ (Eq. 1.4)."""
    dv = (0.5 * (1.0 + alpha) * normal_velocity(v1, v2, sigma) + delta) * sigma
    return v1 - dv, v2 + dv


def impulse(g_n, alpha, delta):
    """j = (1+α)(σ̂·g12) + 2Δ of Eqs. (2.2.1bis)–(2.2.2bis): the momentum exchanged along σ̂ is
    j m m0/(m + m0). Plain arithmetic, so the numba MD engine compiles this same function."""
    return (1.0 + alpha) * g_n + 2.0 * delta


def collide_tracer(v1, v2, sigma, alpha0, delta0, M, M0):
    """Eqs. (2.2.1bis)–(2.2.2bis): tracer (1) – gas (2) collision, with M = m/(m0+m) and
    M0 = m0/(m0+m): v1' = v1 − M j σ̂, v2' = v2 + M0 j σ̂, j = (1+α0)(σ̂·g12) + 2Δ0, so that
    (σ̂·g12') = −α0(σ̂·g12) − 2Δ0 (Eq. 2.2.4bis). With M = M0 = ½ it is Eqs. (1.1)–(1.2)."""
    j = impulse(normal_velocity(v1, v2, sigma), alpha0, delta0)
    return v1 - M * j * sigma, v2 + M0 * j * sigma
