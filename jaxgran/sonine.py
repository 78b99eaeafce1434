"""Beyond first Sonine: the homogeneous Enskog solution and D0* at any order (d = 2).

The paper takes Maxwellian steady states and one Sonine term for the diffusion response.
Here both are expanded in 2-D Sonine polynomials, S_p = L_p^{(0)} and L_k^{(1)}:

    gas      f  = f_M(T)  [1 + Σ_{p=2..P}  a_p S_p(c²)],     c  = v/√(2T/m),
    tracer   f0 = f0M(T0) [1 + Σ_{p=2..P0} b_p S_p(c0²)],    c0 = v/√(2T0/m0),
    D0       B0 ∝ f0M V Σ_{k<K} β_k L_k^{(1)}(c0²)           (Eqs. 3.4, 3.7, 4.2),

and the truncated equations are the Galerkin projections of the homogeneous Enskog
equation: ⟨S_p(c1'²) − S_p(c1²)⟩ = 0 for p = 1..P (unknowns Δ*, a_2..a_P; p = 1 is ζ* = 0),
the same for the tracer (unknowns γ0, b_2..b_P0), and for D0 the K×K system of Eq. (3.7)
tested with V L_j^{(1)}. P = P0 = K = 1 is the paper's theory (Eqs. 1.17, 2.6.2, 4.4, 4.7).

Collision moments come from the weak form with the direct rule only (Eqs. 1.2, 2.2.2bis),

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
and smooth in (α, α0, λ, μ, ω, γ0, a, b): ``jit``, ``vmap`` and ``grad`` apply. The roots
are found by Newton's method and differentiated implicitly (:func:`jax.lax.custom_root`).

The same moments, with their prefactors, drive the homogeneous relaxation of (Δ*, a_p, γ0,
b_p) (:func:`relaxation`); its linearization about the HSS gives the slopes of every
unknown along the slow (normal-solution) manifold (:func:`manifold`), Eq. (a16) at first
order, which the Chapman–Enskog sources need beyond Maxwellians.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import gas, tracer, transport
from ._record import Record, entry
from .checks import checked
from .params import Params

__all__ = [
    "MAX_DEGREE",
    "SETTLED",
    "Manifold",
    "Moments",
    "Solution",
    "cooling_rate",
    "diffusion_matrix",
    "manifold",
    "padded",
    "relaxation",
    "solve",
]

MAX_DEGREE = 40
"""Highest total polynomial degree of a collision integrand (in the velocities) that the
rules integrate to ~1e-14: 2(2·P0 + P) for the tracer's HSS, 6P for the gas's, 2(2K − 1 + P)
for D0 (so P = P0 = K ≤ 6). Beyond it the Gauss weights of the largest nodes lose accuracy
(1e-8 at degree 60), and :func:`solve` raises instead."""

_NEWTON_STEPS = 30
SETTLED = 0.01
"""A solution is ``settled`` when γ0 and D0* moved by less than this from one order lower."""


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


# ---------------------------------------------------------------- roots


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


# ---------------------------------------------------------------- the solution


def _order(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1 (a Sonine order), got {value!r}")
    return int(value)


def _static(**kw):
    return field(metadata=dict(static=True), **kw)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Solution(Record):
    """The converged theory at one parameter point (a pytree: batched under ``vmap``); a
    read-only mapping of its array fields as :class:`~jaxgran.Coefficients` is
    (``s["D0"]``, ``dict(s)``), each with its symbol and meaning:
    """

    delta_star: jax.Array = entry("Δ*", "from the order-P gas equations (not Eq. 1.17)")
    a: jax.Array = entry("a_p", "(a2, …, aP), the gas's Sonine coefficients; a2 the kurtosis")
    gamma0: jax.Array = entry("γ0", "T0/T, from the order-P0 tracer equations")
    b: jax.Array = entry("b_p", "(b2, …, bP0), the tracer's Sonine coefficients")
    D0: jax.Array = entry("D0*", "γ0 β_0 at order K (the paper's reduction, Eq. 4.4)")
    beta: jax.Array = entry("β_k", "the K Sonine coefficients of B0, β_0 = D0*/γ0")
    delta_star_1: jax.Array = entry("Δ*[1]", "Δ* of Eq. (1.17), first Sonine")
    gamma0_1: jax.Array = entry("γ0[1]", "γ0 of Eq. (2.6.2), first Sonine")
    D0_1: jax.Array = entry("D0*[1]", "D0* of Eq. (4.4), first Sonine")
    gamma0_lower: jax.Array = entry("γ0[−1]", "γ0 one order lower in every series (≥ 1)")
    D0_lower: jax.Array = entry("D0*[−1]", "D0* one order lower in every series (≥ 1)")
    residual: jax.Array = entry("|r|", "the largest |equation| left by Newton's method")
    converged: jax.Array = entry("ok", "residual at rounding level and every value finite")
    settled: jax.Array = entry("settled", f"γ0, D0* moved < {SETTLED:.0%} from the lower orders")
    DT: jax.Array | None = entry("D_T*", "thermal diffusion (Eq. 3.3) at order K, gas response in")
    D: jax.Array | None = entry("D*", "mutual diffusion (Eq. 3.5) at order K")
    Lambda: jax.Array | None = entry("Λ", "thermal diffusion factor (Eq. 6.3; Λ/|g*| at |g*| = ∞)")
    DT_lower: jax.Array | None = entry("D_T*[−1]", "D_T* one order lower in every series")
    D_lower: jax.Array | None = entry("D*[−1]", "D* one order lower in every series")
    Lambda_lower: jax.Array | None = entry("Λ[−1]", "Λ one order lower in every series")
    transport_settled: jax.Array | None = entry(
        "settled_T", "D_T*, D*, Λ moved < 1% of their scale (tracer_transport.SETTLED)"
    )
    P: int = _static()
    P0: int = _static()
    K: int = _static()

    @property
    def flags(self) -> list[str]:
        """Why a solution is not to be trusted, one sentence each; empty when it is. On a
        batch, a sentence covers every point it applies to (needs concrete values)."""
        out = []
        converged, settled = np.asarray(self.converged), np.asarray(self.settled)
        where = lambda bad: f" at {bad.sum()} of {bad.size} points" if bad.ndim else ""
        if not converged.all():
            bad = ~converged
            worst = float(np.nanmax(np.where(bad, np.asarray(self.residual), -np.inf)))
            out.append(f"Newton did not converge{where(bad)} (residual {worst:.2g})")
        if not settled.all():
            bad = ~settled
            moved = np.maximum(np.abs(np.asarray(self.D0 / self.D0_lower) - 1),
                               np.abs(np.asarray(self.gamma0 / self.gamma0_lower) - 1))  # fmt: skip
            out.append(
                f"not converged in the order{where(bad)}: D0* or gamma0 moved by "
                f"{'up to ' if bad.ndim else ''}{float(np.nanmax(np.where(bad, moved, 0))):.1%} "
                "from one order lower; raise the order"
            )
        if self.transport_settled is not None and not np.all(self.transport_settled):
            bad = ~np.asarray(self.transport_settled)
            out.append(f"D_T*, D* or Lambda not converged in the order{where(bad)}; raise it")
        return out


Solution.__doc__ += (
    "".join(
        f"\n    {k:<14}{symbol:<9}{doc}" for k, (symbol, doc) in Solution.descriptions().items()
    )
    + "\n    P, P0, K      the orders (static)\n"
)


@checked(compiled=True, static_argnames=("P", "P0", "K", "transport"))
def solve(
    p: Params, P: int = 4, P0: int | None = None, K: int | None = None, transport: bool = True
) -> Solution:
    """Δ*, a2..aP, γ0, b2..bP0 and D0* of the homogeneous Enskog equation at Sonine orders
    P (gas), P0 (tracer) and K (diffusion); P0 and K default to P. With ``transport`` (the
    default) also D_T*, D* and Λ at the same orders, with the gas's own first-order response
    (:func:`jaxgran.tracer_transport.diffusion`), and their values one order lower;
    ``transport=False`` leaves them None and compiles ~3× faster.

    >>> s = solve(Params(alpha=0.8, mass_ratio=2.0, lam=2.0), P=2)
    >>> s.a.shape, s.b.shape, s.beta.shape
    ((1,), (1,), (2,))

    ``P = P0 = K = 1`` is the paper's theory. Each set of equations is solved by Newton's
    method from the first-Sonine values; ``converged`` and ``settled`` flag a result not
    to be trusted (``Solution.flags`` says why); orders whose integrands exceed
    ``MAX_DEGREE`` raise ``ValueError``. One point: ``jax.vmap`` maps it over a batched
    ``Params`` (the orders are static). A lane needs ~1 MB of temporaries at order 4, so map
    grids of more than ~10³ points in chunks, ``jax.lax.map(f, batch, batch_size=1000)``:
    one ``vmap`` over 10⁴ points runs >20× slower on a 24 GB machine.
    """
    P = _order("P", P)
    P0 = _order("P0", P if P0 is None else P0)
    K = _order("K", P if K is None else K)
    s = _solution(p, (P, P0, K), (P, P0, K))
    if not transport:
        return s
    from .tracer_transport import diffusion  # it builds on this module

    d = diffusion(p, K, P, P0)
    return dataclasses.replace(
        s, DT=d.DT, D=d.D, Lambda=d.Lambda, DT_lower=d.DT_lower, D_lower=d.D_lower,
        Lambda_lower=d.Lambda_lower, transport_settled=d.settled,
    )  # fmt: skip


def padded(p: Params, orders, top: int) -> Solution:
    """:func:`solve` at the orders ``orders = (P, P0, K)`` (integers or integer arrays, each
    in 1..``top``; traced under ``vmap``) in one program sized for ``top``: a, b and beta are
    padded with zeros beyond their orders, ``Solution.P = P0 = K = top`` give the padded
    sizes, and D_T*, D*, Λ are None. One compilation then serves every order (``vmap`` it
    over points and orders); the values equal :func:`solve`'s to rounding (the rules of the
    top order integrate the lower orders' moments exactly too). Traced orders outside
    1..top are not checked."""
    top = _order("top", top)
    for name, k in zip(("P", "P0", "K"), orders):
        if not isinstance(k, jax.core.Tracer) and not np.all(
            (1 <= np.asarray(k)) & (np.asarray(k) <= top)
        ):
            raise ValueError(f"{name} must be a Sonine order in 1..top = {top}, got {k!r}")
    return _padded(p, tuple(jnp.asarray(k) for k in orders), top)


@checked(compiled=True, static_argnames=("top",))
def _padded(p: Params, orders, top: int) -> Solution:
    return _solution(p, orders, (top,) * 3)


def _solution(p: Params, orders, sizes) -> Solution:
    """The :class:`Solution` at ``orders`` (ints, or traced ints ≤ ``sizes``) in unknowns of
    ``sizes``; the lower orders for ``settled`` are one less in every series, none below 1."""
    ds1, g1 = gas.delta_star(p.alpha), tracer.gamma0(p)
    z_gas, z_tr, beta, residual = _solve_orders(p, ds1, g1, orders, sizes)
    if all(isinstance(k, int) for k in orders):
        lower = tuple(max(k - 1, 1) for k in orders)
        if lower == orders:
            z_low, beta_low = z_tr, beta
        else:
            _, z_low, beta_low, _ = _solve_orders(p, ds1, g1, lower, lower)
    else:
        _, z_low, beta_low, _ = _solve_orders(
            p, ds1, g1, tuple(jnp.maximum(k - 1, 1) for k in orders), sizes
        )
    gamma0, gamma0_lower = jnp.exp(z_tr[0]), jnp.exp(z_low[0])
    D0, D0_lower = gamma0 * beta[0], gamma0_lower * beta_low[0]
    finite = jnp.all(jnp.isfinite(jnp.concatenate([z_gas, z_tr, beta])))
    tol = jnp.finfo(residual.dtype).eps ** 0.6
    moved = jnp.maximum(jnp.abs(D0 / D0_lower - 1), jnp.abs(gamma0 / gamma0_lower - 1))
    return Solution(
        delta_star=z_gas[0],
        a=z_gas[1:],
        gamma0=gamma0,
        b=z_tr[1:],
        D0=D0,
        beta=beta,
        delta_star_1=ds1,
        gamma0_1=g1,
        D0_1=transport.D0(p, g1),
        gamma0_lower=gamma0_lower,
        D0_lower=D0_lower,
        residual=residual,
        converged=finite & (residual < tol),
        settled=moved < SETTLED,
        **dict.fromkeys(("DT", "D", "Lambda", "DT_lower", "D_lower", "Lambda_lower")),
        transport_settled=None,
        P=sizes[0],
        P0=sizes[1],
        K=sizes[2],
    )


def _pinned(residual, z, order):
    """The equations of the unknowns z[i], i ≥ ``order``, replaced by z[i] = 0: a system
    sized for a higher order solved at ``order`` (the identity when the order is the size)."""
    if isinstance(order, int) and order == z.shape[0]:
        return residual
    return jnp.where(jnp.arange(z.shape[0]) < order, residual, z)


def _solve_orders(p: Params, ds1, g1, orders, sizes):
    """Gas HSS (Δ*, a), tracer HSS (log γ0, b), the Sonine coefficients β of D0 and the
    largest residual, at ``orders`` (P, P0, K) in unknowns of ``sizes``, by Newton's method
    from the first-Sonine Δ*, γ0."""
    (_, _, K), (_, _, nK) = orders, sizes
    z_gas, z_tr, residual = _solve_hss(p, ds1, g1, orders[:2], sizes[:2])
    dtype = z_gas.dtype
    a, d0 = z_gas[1:], p.lam * z_gas[0]  # Δ0* = λΔ* with the order-P Δ*
    matrix = diffusion_matrix(p, jnp.exp(z_tr[0]), a, nK, d0)
    source = _diffusion_source(z_tr[1:], nK, dtype)
    if not (isinstance(K, int) and K == nK):  # the leading K×K block, β_k = 0 beyond it
        inside = jnp.arange(nK) < K
        matrix = jnp.where(inside[:, None] & inside, matrix, jnp.eye(nK, dtype=dtype))
        source = jnp.where(inside, source, 0.0)
    beta = jnp.linalg.solve(matrix, source)
    return z_gas, z_tr, beta, residual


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


# ---------------------------------------------------------------- the slow manifold


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Moments(Record):
    """The Galerkin moments of a homogeneous state (a pytree), or their rates d/dτ; the
    unknowns of the HSS equations, here as free variables of a relaxing state."""

    delta_star: jax.Array = entry("Δ*", "Δ/v0 ∝ T^{−1/2}: the gas temperature")
    a: jax.Array = entry("a_p", "(a2, …, aP), the gas's Sonine coefficients")
    gamma0: jax.Array = entry("γ0", "T0/T")
    b: jax.Array = entry("b_p", "(b2, …, bP0), the tracer's Sonine coefficients")


def _cooling_shift(c, orders: int):
    """p (c_p − c_{p−1}) for p = 2..orders, c = (1, 0, c2, …): the change of the Sonine
    coefficients when the thermal speed shrinks, u L_p'(u) = p (L_p − L_{p−1})."""
    k = np.arange(2, orders + 1)
    return k * (c[k] - c[k - 1])


def _collision_rates(p: Params, m: Moments):
    """(1/nν) ∫ S_p(c²) J[f, f] dv for p = 1..P and (1/n0ν) ∫ S_p(c0²) J0[f0, f] dv for
    p = 1..P0, ν = nσv0 at the state's temperature; the first of each is ζ*, ζ0*."""
    dtype = jnp.result_type(m.delta_star, m.gamma0, p.alpha, 1.0)
    g, f = _coefficients(m.a, dtype), _coefficients(m.b, dtype)
    P, P0 = g.shape[0] - 1 or 1, f.shape[0] - 1 or 1
    gas_pair = _gas_pair(p.alpha, m.delta_star, _hss_degree(g, g, P))
    gas_rates = gas.chi(p.phi) * _hss_moments(gas_pair, g, g, P)
    pair = _tracer_pair(p, m.gamma0, p.lam * m.delta_star, _hss_degree(f, g, P0))
    tracer_rates = p.sigma_bar * tracer.chi0(p.phi, p.size_ratio) * _hss_moments(pair, f, g, P0)
    return (g, gas_rates), (f, tracer_rates)


@checked
def relaxation(p: Params, m: Moments) -> Moments:
    """The homogeneous relaxation of the Galerkin moments: d/dτ of (Δ*, a_p, γ0, b_p), with
    dτ = ν dt the collision clock (ν = nσ√(2T/m) at the current T).

    With a_p = (1/n) ∫ S_p(c²) f dv (S_p ⊥ S_q in the weight e^{−u}, a_0 = 1, a_1 = 0) and
    c² = mv²/2T(t), the homogeneous Enskog equation ∂_t f = J[f, f] gives

        d ln T/dτ = −ζ*,                              ζ* = R_1 = (1/nν) ∫ S_1 J,
        d a_p/dτ  = R_p + p ζ* (a_p − a_{p−1}),       R_p = (1/nν) ∫ S_p(c²) J[f, f] dv,

    the second term from ∂_t S_p(c²) = S_p'(c²) c² ζ and u S_p'(u) = p (S_p − S_{p−1}) (its
    p = 1 case, R_1 − ζ* = 0, is why a_1 stays 0). The tracer likewise, with its own
    temperature T0 (ζ0* = R0_1, R0_p = (1/n0ν) ∫ S_p(c0²) J0[f0, f] dv):

        d ln γ0/dτ = ζ* − ζ0*,     d b_p/dτ = R0_p + p ζ0* (b_p − b_{p−1}),

    and Δ* = Δ/√(2T/m) ∝ T^{−1/2}, so d ln Δ*/dτ = ζ*/2 (Δ0* = λΔ* follows). The R_p are
    the weak-form moments of :func:`solve`'s HSS equations, now with their prefactors
    (χ for the gas, (σ̄/σ)χ0 for the tracer); the HSS, ζ* = ζ0* = 0 and R_p = R0_p = 0, is
    the fixed point. Orders P and P0 are ``len(a) + 1`` and ``len(b) + 1``.
    """
    zeta, da, dlog_gamma0, db = _log_rates(p, m)
    return Moments(0.5 * m.delta_star * zeta, da, m.gamma0 * dlog_gamma0, db)


def _log_rates(p: Params, m: Moments):
    """ζ* (= −d ln T/dτ = 2 d ln Δ*/dτ), da/dτ, d ln γ0/dτ and db/dτ of :func:`relaxation`."""
    (g, gas_rates), (f, tracer_rates) = _collision_rates(p, m)
    zeta, zeta0 = gas_rates[0], tracer_rates[0]
    da = gas_rates[1:] + zeta * _cooling_shift(g, g.shape[0] - 1)
    db = tracer_rates[1:] + zeta0 * _cooling_shift(f, f.shape[0] - 1)
    return zeta, da, zeta - zeta0, db


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Manifold(Record):
    """The slow (normal-solution) manifold through the HSS at orders P, P0 (a pytree):
    the steady state and the slopes of every unknown along it, which the Chapman–Enskog
    sources T∂f^(0)/∂T and T∂f0^(0)/∂T need (T∂/∂T = −½Δ*∂/∂Δ*):"""

    delta_star: jax.Array = entry("Δ*", "the order-P HSS")
    a: jax.Array = entry("a_p", "(a2, …, aP) in the HSS")
    gamma0: jax.Array = entry("γ0", "T0/T in the order-P0 HSS")
    b: jax.Array = entry("b_p", "(b2, …, bP0) in the HSS")
    da: jax.Array = entry("Δ*∂a_p/∂Δ*", "slopes of the gas's Sonine coefficients")
    dgamma0: jax.Array = entry("Δ̃*∂γ0/∂Δ̃*", "slope of γ0 (Eq. a16 at P = P0 = 1)")
    db: jax.Array = entry("Δ̃*∂b_p/∂Δ̃*", "slopes of the tracer's Sonine coefficients")
    delta_dzeta: jax.Array = entry(
        "Δ*dζ*/dΔ*", "along the manifold, a_p(Δ*) included (Eq. a17 at P = 1)"
    )
    residual: jax.Array = entry("|r|", "the largest |equation| left (HSS and manifold)")
    P: int = _static()
    P0: int = _static()


Manifold.__doc__ += (
    "".join(
        f"\n    {k:<14}{symbol:<13}{doc}" for k, (symbol, doc) in Manifold.descriptions().items()
    )
    + "\n    P, P0         the orders (static)\n"
)


@checked(compiled=True, static_argnames=("P", "P0"))
def manifold(p: Params, P: int = 4, P0: int | None = None) -> Manifold:
    """The HSS at orders P (gas) and P0 (tracer, default P) and the slopes of its unknowns
    along the slow manifold: Δ*∂a_p/∂Δ*, Δ̃*∂γ0/∂Δ̃*, Δ̃*∂b_p/∂Δ̃* and Δ*dζ*/dΔ*.

    >>> m = manifold(Params(alpha=0.8, mass_ratio=2.0, lam=2.0), P=2)
    >>> m.da.shape, m.db.shape
    ((1,), (1,))

    Linearize :func:`relaxation` about the HSS in z = (ln Δ*, a, ln γ0, b) (one
    ``jax.jacfwd``): J = [[G, 0], [C, H]], the gas block G (P × P) feeding the tracer block
    H (P0 × P0) through C. The normal solution is the eigenvector of J of the temperature
    mode, v = (1, u, w), eigenvalue λ = ½Δ*dζ*/dΔ*: its components are the slopes
    d(·)/d ln Δ* directly. Writing G = [[g, gᵀ_a], [h, G_aa]], the gas part u = Δ*∂a/∂Δ*
    is the root of the invariance (Riccati) equation

        h + G_aa u − u (g + gᵀ_a u) = 0,     λ = g + gᵀ_a u,

    found by Newton's method from u = −(G_aa − g)⁻¹h (the root that continues the
    decoupled temperature mode as the coupling is turned on), and the tracer part solves
    the linear (H − λ) w = −C (1, u). At P = P0 = 1 this is Eq. (a16),
    Δ̃*∂γ0/∂Δ̃* = −γ0 C/(H − G) (:func:`jaxgran.tracer.dgamma0`). It diverges where λ meets
    an eigenvalue of H (a tracer relaxing as slowly as the gas's temperature) or of G_aa.
    At α = 1, Δ* = 0 and every slope vanishes. Differentiable (implicit function theorem
    at each root), ``vmap`` over ``Params`` (the orders are static).
    """
    P = _order("P", P)
    P0 = _order("P0", P if P0 is None else P0)
    ds1, g1 = gas.delta_star(p.alpha), tracer.gamma0(p)
    z_gas, z_tr, residual = _solve_hss(p, ds1, g1, (P, P0), (P, P0))
    hss = Moments(z_gas[0], z_gas[1:], jnp.exp(z_tr[0]), z_tr[1:])

    def field(z):  # the relaxation in z = (ln Δ*/Δ*_hss, a, ln γ0/γ0_hss, b)
        m = Moments(hss.delta_star * jnp.exp(z[0]), z[1:P], hss.gamma0 * jnp.exp(z[P]), z[P + 1 :])
        zeta, da, dlog_gamma0, db = _log_rates(p, m)
        return jnp.concatenate([0.5 * zeta[None], da, dlog_gamma0[None], db])

    zeros = jnp.zeros((1,), z_gas.dtype)
    z = jnp.concatenate([zeros, hss.a, zeros, hss.b])
    J = jax.jacfwd(field)(z)
    G, C, H = J[:P, :P], J[P:, :P], J[P:, P:]
    if P > 1:
        g, g_a, h, G_aa = G[0, 0], G[0, 1:], G[1:, 0], G[1:, 1:]

        def invariance(u):
            return h + G_aa @ u - u * (g + g_a @ u)

        u = _newton(invariance, -jnp.linalg.solve(G_aa - g * jnp.eye(P - 1, dtype=G.dtype), h))
        lam = g + g_a @ u
        residual = jnp.maximum(residual, jnp.max(jnp.abs(invariance(u))))
    else:
        u, lam = jnp.zeros((0,), G.dtype), G[0, 0]
    v = jnp.concatenate([jnp.ones((1,), G.dtype), u])
    w = jnp.linalg.solve(H - lam * jnp.eye(P0, dtype=H.dtype), -C @ v)
    return Manifold(
        delta_star=hss.delta_star,
        a=hss.a,
        gamma0=hss.gamma0,
        b=hss.b,
        da=u,
        dgamma0=hss.gamma0 * w[0],
        db=w[1:],
        delta_dzeta=2.0 * lam,
        residual=residual,
        P=P,
        P0=P0,
    )
