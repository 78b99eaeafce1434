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

The collision moments are exact quadratures (:mod:`jaxgran.collision_moments`), the HSS
roots are found by Newton's method and differentiated implicitly
(:mod:`jaxgran.steady_state`), and the same moments, with their prefactors, drive the
homogeneous relaxation of (Δ*, a_p, γ0, b_p) whose linearization about the HSS gives the
slopes of every unknown along the slow manifold (:mod:`jaxgran.slow_manifold`). This
module solves for the whole :class:`Solution` and re-exports those modules' public names.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from . import gas, tracer, transport
from ._record import Record, entry, static
from .checks import checked
from .collision_moments import MAX_DEGREE, _diffusion_source, cooling_rate, diffusion_matrix
from .params import Params
from .slow_manifold import Manifold, Moments, manifold, relaxation
from .steady_state import _order, _solve_hss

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

SETTLED = 0.01
"""A solution is ``settled`` when γ0 and D0* moved by less than this from one order lower."""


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
    P: int = static()
    P0: int = static()
    K: int = static()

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
