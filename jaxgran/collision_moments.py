"""Collision moments of Sonine-expanded distributions, by exact Gaussian quadrature (d = 2).

The moments come from the weak form with the direct rule only (Eqs. 1.2, 2.2.2bis),

    ∫ψ J0[f0, f] = σ̄χ0 ∫dv1 dv2 f0(v1) f(v2) ∫dσ̂ Θ(σ̂·g)(σ̂·g) [ψ(v1') − ψ(v1)],
    v1' = v1 − M[(1+α0)(σ̂·g) + 2Δ0]σ̂,

evaluated exactly by Gaussian quadrature. Each velocity is scaled by its own thermal speed
and the pair rotated, c1 = s x + t y, c2 = −t x + s y (s² = 1/(1+θ), t² = θ/(1+θ)), so that
the weight is e^{−x²−y²} with Jacobian 1 and g ∝ x. The integrand is a joint rotation
invariant, so σ̂ may be fixed to ê1 (a factor 2π): then Θ is the range x1 > 0, the collision
changes only the first component of c1, c1' = c1 − q ê1 with q = M(1+α0) x1/s + 2MΔ0*√θ,
and the second components (c1₂, c2₂) are independent Gaussians. What remains is a
polynomial in (x1, y1, c1₂², c2₂²) integrated

- in x1 ∈ (0, ∞) with weight 2x1 e^{−x1²} (the Θ(σ̂·g)(σ̂·g) of the kernel): the Gauss rule
  of that weight (:func:`_half_line_rule`). It integrates exactly what the split of the
  polynomial into even and odd parts in x1 does, with u = x1² on Gauss–Laguerre and
  generalized Gauss–Laguerre (u^{1/2} e^{−u}) nodes (:func:`_split_rule`, the tests'
  cross-check), with half the nodes;
- in y1 on Gauss–Hermite nodes, and in c1₂², c2₂² on Gauss–Laguerre (u^{−1/2} e^{−u}) nodes,

each rule sized from the degree of its integrand, so every moment is exact (to rounding)
and smooth in (α, α0, λ, μ, ω, γ0, a, b): ``jit``, ``vmap`` and ``grad`` apply.
"""

from __future__ import annotations

import functools
import math

import jax.numpy as jnp
import numpy as np

from . import tracer
from .checks import checked
from .params import Params

__all__ = ["MAX_DEGREE", "cooling_rate", "diffusion_matrix"]

MAX_DEGREE = 40
"""Highest total polynomial degree of a collision integrand (in the velocities) that the
rules integrate to ~1e-14: 2(2·P0 + P) for the tracer's HSS, 6P for the gas's, 2(2K − 1 + P)
for D0 (so P = P0 = K ≤ 6). Beyond it the Gauss weights of the largest nodes lose accuracy
(1e-8 at degree 60), and :func:`jaxgran.sonine.solve` raises instead."""


# ---------------------------------------------------------------- quadrature rules


@functools.cache
def _laguerre_rule(n: int, a: float):
    """n-point Gauss rule for the weight u^a e^{−u}/Γ(a+1) on (0, ∞) (Golub–Welsch on the
    Jacobi matrix of the generalized Laguerre recurrence); weights sum to 1."""
    if n == 0:
        return np.zeros(0), np.zeros(0)
    k = np.arange(n, dtype=float)
    off = np.sqrt(k[1:] * (k[1:] + a))
    nodes, vectors = np.linalg.eigh(np.diag(2 * k + a + 1) + np.diag(off, 1) + np.diag(off, -1))
    return nodes, vectors[0] ** 2


@functools.cache
def _split_rule(degree: int):
    """Signed nodes and weights with Σ w P(x) = ∫_0^∞ 2x e^{−x²} P(x) dx exactly for every
    polynomial P of the given degree: with u = x², the even part (P(√u) + P(−√u))/2 is a
    polynomial in u (Gauss–Laguerre), the odd part (P(√u) − P(−√u))/(2√u) another one
    against u^{1/2} e^{−u} (generalized Gauss–Laguerre, Γ(3/2) = √π/2)."""
    u0, w0 = _laguerre_rule(degree // 2 + 1, 0.0)
    u1, w1 = _laguerre_rule((degree + 1) // 2, 0.5)
    r0, r1 = np.sqrt(u0), np.sqrt(u1)
    odd = 0.5 * math.sqrt(math.pi) / 2 * w1 / r1
    return np.concatenate([r0, -r0, r1, -r1]), np.concatenate([w0 / 2, w0 / 2, odd, -odd])


@functools.cache
def _half_line_rule(degree: int):
    """The Gauss rule of the weight 2x e^{−x²} on (0, ∞): degree//2 + 1 nodes, exact to the
    given degree, half the nodes of :func:`_split_rule` (which it equals on polynomials).

    Its recurrence comes from the discretized Stieltjes procedure (Gautschi) on Gauss–Legendre
    panels over (0, 18), a positive discrete measure whose moments equal the weight's to
    rounding (e^{−18²} is far below it); accurate to ~1e-14 up to ``MAX_DEGREE``.
    """
    n = degree // 2 + 1
    g, gw = np.polynomial.legendre.leggauss(60)
    edges = np.linspace(0.0, 18.0, 37)
    half = 0.5 * np.diff(edges)[:, None]
    x = (edges[:-1, None] + half * (g + 1)).ravel()
    w = (half * gw).ravel() * 2 * x * np.exp(-(x**2))
    diag, off = np.zeros(n), np.zeros(n)
    previous, current, norm_prev = np.zeros_like(x), np.ones_like(x), 1.0
    for k in range(n):
        norm = np.sum(w * current**2)
        diag[k] = np.sum(w * x * current**2) / norm
        off[k] = norm / norm_prev
        previous, current = current, (x - diag[k]) * current - (off[k] if k else 0) * previous
        norm_prev = norm
    nodes, vectors = np.linalg.eigh(
        np.diag(diag) + np.diag(np.sqrt(off[1:]), 1) + np.diag(np.sqrt(off[1:]), -1)
    )
    return nodes, vectors[0] ** 2


@functools.cache
def _gauss_rule(degree: int):
    """Gauss–Hermite nodes and weights for e^{−y²}/√π, exact to the given degree."""
    y, w = np.polynomial.hermite.hermgauss(degree // 2 + 1)
    return y, w / math.sqrt(math.pi)


def _square_rule(degree: int):
    """Nodes z = y² and weights for a Gaussian y (e^{−y²}/√π): exact for polynomials in z
    of the given degree (Gauss–Laguerre with u^{−1/2} e^{−u})."""
    return _laguerre_rule(degree // 2 + 1, -0.5)


def _laguerre(x, n: int, a: float = 0.0):
    """L_0^{(a)}(x) … L_n^{(a)}(x), stacked on a new leading axis (three-term recurrence)."""
    values = [jnp.ones_like(x), 1.0 + a - x]
    for k in range(1, n):
        values.append(((2 * k + 1 + a - x) * values[k] - (k + a) * values[k - 1]) / (k + 1))
    return jnp.stack(values[: n + 1])


def _series(coefficients, x, a: float = 0.0):
    """Σ_k coefficients[k] L_k^{(a)}(x)."""
    return jnp.tensordot(coefficients, _laguerre(x, len(coefficients) - 1, a), axes=1)


# ---------------------------------------------------------------- the collision geometry


class _Pair:
    """One tracer–gas (or gas–gas) collision in the rotated coordinates of the module
    docstring, on the tensor-product nodes that integrate a polynomial of total degree
    ``2 * half_degree`` in (x1, y1) exactly. Axes: (x1, y1, c1₂² or c2₂²)."""

    def __init__(self, mass_ratio, gamma0, alpha0, delta0_star, half_degree: int):
        if 2 * half_degree > MAX_DEGREE:
            raise ValueError(
                f"Sonine orders too high for the quadrature: an integrand of degree "
                f"{2 * half_degree} > MAX_DEGREE = {MAX_DEGREE} (keep 2·P0 + P ≤ 20, 3P ≤ 20 "
                "and 2K − 1 + P ≤ 20, e.g. P = P0 = K ≤ 6)"
            )
        self.dtype = jnp.result_type(mass_ratio, gamma0, alpha0, delta0_star, 1.0)
        x, wx = self.rule(_half_line_rule, 2 * half_degree)
        y, wy = self.rule(_gauss_rule, 2 * half_degree)
        x, y = x[:, None, None], y[None, :, None]
        theta = mass_ratio / gamma0
        M = 1.0 / (1.0 + mass_ratio)
        self.s, self.t = 1.0 / jnp.sqrt(1.0 + theta), jnp.sqrt(theta / (1.0 + theta))
        self.a1 = self.s * x + self.t * y  # tracer velocity, component along σ̂
        self.b1 = -self.t * x + self.s * y  # gas velocity, component along σ̂
        self.q = M * (1.0 + alpha0) / self.s * x + 2.0 * M * delta0_star * jnp.sqrt(theta)
        self.weights = wx[:, None] * wy[None, :]

    def rule(self, rule, degree):
        """The nodes and weights of ``rule(degree)`` in the dtype of the collision (float32
        inputs stay float32)."""
        return tuple(jnp.asarray(x, self.dtype) for x in rule(degree))

    def gas_average(self, g):
        """⟨G(c2²)⟩ over c2₂ at each (x1, y1) node, G = Σ g_j S_j."""
        z, w = self.rule(_square_rule, len(g) - 1)
        return _series(g, self.b1**2 + z) @ w

    def expect(self, tracer_part, g):
        """E[tracer_part · G] with tracer_part(c1₂² nodes) of shape (..., x1, y1, nodes)
        averaged over its last axis with the weights it returns: a tuple (values, w)."""
        values, w = tracer_part
        return jnp.einsum("...xyz,z,xy,xy->...", values, w, self.gas_average(g), self.weights)

    def rate(self, expectation):
        """The weak-form collision integral in units of σ̄χ0 n0 n v0 from its expectation:
        the 2π of σ̂, the 1/2 √π √π of the weights and the relative speed v0/t."""
        return math.sqrt(math.pi) * expectation / self.t


def _hss_moments(pair: _Pair, f, g, orders: int):
    """⟨S_p(c1'²) − S_p(c1²)⟩ for p = 1..orders (rates as in :meth:`_Pair.rate`), tracer
    distribution coefficients ``f`` (Σ f_i S_i(c1²)), gas ``g``."""
    z, w = pair.rule(_square_rule, len(f) - 1 + orders)
    before, after = pair.a1**2 + z, (pair.a1 - pair.q) ** 2 + z
    change = _laguerre(after, orders)[1:] - _laguerre(before, orders)[1:]
    return pair.rate(pair.expect((_series(f, before) * change, w), g))


def _hss_degree(f, g, orders):
    return len(f) - 1 + len(g) - 1 + orders


# ---------------------------------------------------------------- public moments


def _coefficients(values, dtype):
    """(1, 0, values...) — b1 = 0 because T (or T0) is the exact temperature."""
    values = jnp.asarray(values, dtype).reshape(-1)
    head = jnp.array([1.0, 0.0], dtype)[: 1 + (values.size > 0)]
    return jnp.concatenate([head, values])


def _tracer_pair(p: Params, gamma0, delta0_star, half_degree):
    d0 = tracer.delta0_star(p) if delta0_star is None else delta0_star
    return _Pair(p.mass_ratio, gamma0, p.alpha0, d0, half_degree)


def _gas_pair(alpha, delta_star, half_degree):
    return _Pair(1.0, 1.0, alpha, delta_star, half_degree)


@checked
def cooling_rate(p: Params, gamma0, a=(), b=(), delta0_star=None):
    """Reduced tracer cooling rate ζ0* = −(σ̄/σ)χ0 ⟨c0'² − c0²⟩ (Eq. 2.6.2 when a = b = ()),
    for gas and tracer distributions with Sonine coefficients a = (a2, …) and b = (b2, …);
    ``delta0_star=None`` means λΔ* with Δ* of Eq. (1.17).

    ``p.mass_ratio = p.size_ratio = 1``, ``alpha0 = alpha``, ``lam = 1`` and γ0 = 1 give the
    gas cooling rate ζ* of Eq. (1.16) with χ0 = χ.
    """
    dtype = jnp.result_type(gamma0, p.alpha, 1.0)
    f, g = _coefficients(b, dtype), _coefficients(a, dtype)
    pair = _tracer_pair(p, gamma0, delta0_star, _hss_degree(f, g, 1))
    change = _hss_moments(pair, f, g, 1)[0]  # ⟨S_1' − S_1⟩ = −⟨c'² − c²⟩
    return p.sigma_bar * tracer.chi0(p.phi, p.size_ratio) * change


@checked(compiled=True, static_argnames=("K",))
def diffusion_matrix(p: Params, gamma0, a=(), K: int = 1, delta0_star=None):
    """The K×K Galerkin matrix of the tracer's diffusion equation (3.7) in the paper's
    reduction (units of ν): Λ_jk = −(σ̄/σ)χ0 ∫ V L_j^{(1)} · J0[f0M V L_k^{(1)}, f] / norm,
    with f the gas HSS of Sonine coefficients a. Λ_00 is ν_D* (Eq. 4.7). ``delta0_star``
    as in :func:`cooling_rate`."""
    dtype = jnp.result_type(gamma0, p.alpha, 1.0)
    g = _coefficients(a, dtype)
    pair = _tracer_pair(p, gamma0, delta0_star, 2 * K - 1 + len(g) - 1)
    z, w = pair.rule(_square_rule, 2 * K - 1)
    a1, q = pair.a1, pair.q
    before = a1**2 + z
    trial = _laguerre(before, K - 1, 1.0)
    test_after = _laguerre((a1 - q) ** 2 + z, K - 1, 1.0) * (a1 * (a1 - q) + z)
    change = test_after[:, None] - (before * trial)[:, None]
    values = (change * trial[None, :], w)
    return -p.sigma_bar * tracer.chi0(p.phi, p.size_ratio) * pair.rate(pair.expect(values, g))


def _diffusion_source(b, K: int, dtype):
    """R_j = ∫_0^∞ u L_j^{(1)}(u) e^{−u} [1 + Σ b_p S_p(u)] du, the right-hand side of the
    tested Eq. (3.7); R_0 = 1 whatever b (S_p ⊥ u for p ≥ 2)."""
    f = _coefficients(b, dtype)
    u, w = (jnp.asarray(x, dtype) for x in _laguerre_rule((K - 1 + len(f) - 1) // 2 + 1, 1.0))
    return _laguerre(u, K - 1, 1.0) @ (w * _series(f, u))
