"""BNE/RBNE phase diagrams in the (ω, μ) plane and their marginal curves Λ = 0 (Sec. 7)."""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, NamedTuple

import contourpy
import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import xarray as xr

from . import tracer_transport
from ._roots import bracketed_root
from ._typing import ArrayLike
from .checks import check_params, unchecked
from .explore import sweep
from .params import Params
from .segregation import thermal_diffusion_factor
from .sonine import SETTLED
from .steady_state import _order
from .transport import relaxation_gaps

if TYPE_CHECKING:
    from matplotlib.axes import Axes

MAX_ORDER = 6  # P = P0 = K = 6: the highest the quadrature rules hold (sonine.MAX_DEGREE)

__all__ = ["ARTEFACT_POINTS", "PhaseDiagram", "phase_diagram", "plot_phase_diagram"]


class PhaseDiagram(NamedTuple):
    """``grid``: Λ and the two relaxation gaps over (size_ratio, mass_ratio);
    ``marginal``: the refined Λ = 0 points, one per grid edge (columns ``branch,
    size_ratio, mass_ratio, Lambda, converged, along, breakdown, artefact``), ``converged``
    False where the refinement did not reach |Λ| < tol (a sign change through a pole of Λ,
    not a zero), ``breakdown`` where a (first-Sonine) relaxation gap is negative,
    ``artefact`` on a short branch wholly in that region (:data:`ARTEFACT_POINTS`), and with
    ``sonine = K`` ``settled``: Λ there moved by < 1% of its scale from order K − 1
    (:data:`jaxgran.tracer_transport.SETTLED`); ``log``: log coordinates; ``sonine``: the
    order K of the converged theory, None for first Sonine."""

    grid: xr.Dataset
    marginal: pd.DataFrame
    log: bool
    sonine: int | None = None


def _lambda_and_gaps(p):
    gap_momentum, gap_temperature = relaxation_gaps(p)
    return dict(
        Lambda=thermal_diffusion_factor(p),
        gap_momentum=gap_momentum,
        gap_temperature=gap_temperature,
    )


@functools.partial(jax.jit, static_argnames="log")
def _refine(base, a, b, t0, log):
    """Zero of Λ on the segments a + t(b − a), t ∈ (0, 1), in (log) (ω, μ) coordinates.

    ``a``, ``b``: (n, 2) end points with Λ(a) Λ(b) ≤ 0; ``t0``: start (contour estimate).
    """

    def one(a, b, t0):
        def lam(t):
            x = a + t * (b - a)
            x = jnp.exp(x) if log else x
            return thermal_diffusion_factor(base.replace(size_ratio=x[0], mass_ratio=x[1]))

        s = jnp.sign(lam(jnp.zeros_like(t0)))
        t = bracketed_root(lambda t: s * lam(t), t0, 0.0, 1.0)
        x = a + t * (b - a)
        x = jnp.exp(x) if log else x
        gaps = relaxation_gaps(base.replace(size_ratio=x[0], mass_ratio=x[1]))
        return x, lam(t), jnp.minimum(*gaps)

    return jax.vmap(one)(a, b, t0)


_CHUNK = 128  # points per call of the converged Λ: one compilation serves grid and refinement


@functools.partial(jax.jit, static_argnames="K")
def _converged(base, w, m, K):
    """Λ at Sonine order K (P = P0 = K, the gas's response in) and the size of its two
    terms at the points (w, m). Only ω and μ are mapped: the gas's HSS, manifold and
    response, which depend on α and φ alone, are computed once per call (4.5× faster)."""

    def one(w, m):
        p = base.replace(size_ratio=w, mass_ratio=m)
        values, _, (_, scale) = tracer_transport._coefficients(p, K, K, K, True, "paper")
        return values[3], scale

    return jax.vmap(one)(w, m)


def _converged_at(base, w, m, K):
    """:func:`_converged` at the 1-D arrays (w, m), in padded chunks of :data:`_CHUNK`."""
    n = w.size
    parts = []
    for start in range(0, n, _CHUNK):
        i = np.arange(start, start + _CHUNK) % n
        with unchecked():  # Λ between in-domain grid points
            parts.append(np.asarray(_converged(base, jnp.asarray(w[i]), jnp.asarray(m[i]), K)))
    lam, scale = np.concatenate(parts, axis=1)[:, :n]
    return lam, scale


def _refine_converged(base, a, b, fa, fb, log, K, tol, steps=40):
    """Zeros of the order-K Λ on the segments a + t(b − a) (as :func:`_refine`) by the
    Illinois variant of regula falsi from the grid's values fa, fb of opposite signs: each
    step one batched call of :func:`_converged` on the segments not yet at |Λ| < tol, so one
    program serves the grid and the refinement. A sign change through a pole never gets
    there; its bracket shrinks onto the pole. Returns the points, Λ there and Λ's scale
    (for ``settled``)."""
    lo, hi = np.zeros(len(a)), np.ones(len(a))
    flo, fhi = fa.astype(float), fb.astype(float)
    t = flo / (flo - fhi)
    ft, at, scale = np.full(len(a), np.inf), t.copy(), np.zeros(len(a))
    last = np.zeros(len(a), int)  # the end kept last time: +1 lo, −1 hi (Illinois halving)
    for _ in range(steps):
        todo = (np.abs(ft) >= tol) & (hi - lo > 1e-14)
        if not todo.any():
            break
        x = a[todo] + t[todo, None] * (b[todo] - a[todo])
        x = np.exp(x) if log else x
        ft[todo], scale[todo] = _converged_at(base, x[:, 0], x[:, 1], K)
        at[todo] = t[todo]
        left = todo & (np.sign(ft) == np.sign(flo))  # the zero lies in (t, hi)
        right = todo & ~left
        lo[left], flo[left] = t[left], ft[left]
        hi[right], fhi[right] = t[right], ft[right]
        fhi[left & (last == 1)] *= 0.5
        flo[right & (last == -1)] *= 0.5
        last[left], last[right] = 1, -1
        t[todo] = np.clip(lo - flo * (hi - lo) / (fhi - flo), lo, hi)[todo]
    x = a + at[:, None] * (b - a)
    return (np.exp(x) if log else x), ft, scale


ARTEFACT_POINTS = 16
"""A branch of fewer marginal points than this (one point per grid edge it crosses: a loop
around fewer than 4×4 grid cells) that lies wholly where a relaxation gap is negative (the
theory's breakdown region) is flagged ``artefact``: sign changes of Λ between its poles
there, not a segregation boundary."""


def phase_diagram(
    base: Params,
    size_ratio: ArrayLike,
    mass_ratio: ArrayLike,
    *,
    log: bool = True,
    tol: float | None = None,
    sonine: int | None = None,
) -> PhaseDiagram:
    """Sign of Λ (Eq. 6.3) over the (ω, μ) grid at the other parameters of ``base``, and
    every branch of the marginal curve Λ = 0.

    The branches come from marching squares on the grid (contourpy, in log coordinates
    when ``log``), so curves along which Λ changes sign several times at fixed ω are all
    found; each crossing is then refined on its grid edge by a bracketed, differentiable
    root find of Λ. Crossings where the refinement does not reach |Λ| < ``tol``
    (default 1e-8 in float64, 1e-4 in float32) are kept with ``converged=False``: they
    are sign changes through a pole of Λ (a zero of a relaxation gap), not zeros.

    ``sonine=K`` draws the diagram of the converged Λ instead (Sonine order K for 𝓐0, 𝓒0
    and both HSS, the gas's own response in: :func:`jaxgran.tracer_transport.diffusion`);
    the grid keeps the first-Sonine Λ as ``Lambda_1`` and the marginal table gains
    ``settled``. The relaxation gaps (``breakdown``, the hatching) stay first Sonine's.
    """
    size_ratio = np.asarray(size_ratio, dtype=float)
    mass_ratio = np.asarray(mass_ratio, dtype=float)
    for name, v in (("size_ratio", size_ratio), ("mass_ratio", mass_ratio)):
        if v.ndim != 1 or v.size < 2 or np.any(np.diff(v) <= 0):
            raise ValueError(f"{name} must be an increasing 1-D grid of at least 2 points")
    K = None if sonine is None else _order("sonine", sonine)
    if K is not None and K > MAX_ORDER:
        raise ValueError(f"sonine must be a Sonine order in 1..{MAX_ORDER}, got {K}")
    base = check_params(base)  # here, so that the programs below hold no run-time check
    with unchecked():  # (which JAX's persistent cache would refuse to keep)
        grid = sweep(_lambda_and_gaps, base, size_ratio=size_ratio, mass_ratio=mass_ratio)
    if K is not None:
        W, M = np.meshgrid(size_ratio, mass_ratio, indexing="ij")
        first = grid["Lambda"]
        grid["Lambda_1"] = first.copy().assign_attrs(long_name="Λ in first Sonine (Eq. 6.3)")
        lam = _converged_at(base, W.ravel(), M.ravel(), K)[0].reshape(W.shape)
        grid["Lambda"] = (first.dims, lam, {**first.attrs, "long_name": f"Λ at Sonine order {K}"})
    L = grid["Lambda"].values
    x = np.log(size_ratio) if log else size_ratio
    y = np.log(mass_ratio) if log else mass_ratio
    rows, ends = _crossings(L, x, y)
    columns = dict(branch=int, size_ratio=float, mass_ratio=float, Lambda=float, converged=bool,
                   along=str, breakdown=bool, artefact=bool)  # fmt: skip
    if K is not None:
        columns["settled"] = bool
    if not rows:  # no Λ = 0 crossing on the grid: an empty table with the same columns
        empty = pd.DataFrame({c: pd.Series(dtype=t) for c, t in columns.items()})
        return PhaseDiagram(grid, empty, log, K)
    ends = np.asarray(ends)
    a, b = ends[:, 0:2], ends[:, 2:4]
    if tol is None:
        tol = 1e-8 if L.dtype == np.float64 else 1e-4
    if K is None:
        n = len(ends)
        pad = np.arange(max(64, 1 << (n - 1).bit_length())) % n  # padded: few compilations
        with unchecked():  # Λ between in-domain grid points
            xs, lam, gap = _refine(base, *(jnp.asarray(e[pad]) for e in (a, b, ends[:, 4])), log)
        xs, lam, gap = np.asarray(xs)[:n], np.asarray(lam)[:n], np.asarray(gap)[:n]
    else:
        xs, lam, scale = _refine_converged(base, a, b, ends[:, 5], ends[:, 6], log, K, tol)
        with unchecked():
            gaps = jax.vmap(lambda w, m: relaxation_gaps(base.replace(size_ratio=w, mass_ratio=m)))
            gap = np.minimum(*map(np.asarray, gaps(jnp.asarray(xs[:, 0]), jnp.asarray(xs[:, 1]))))
    marginal = pd.DataFrame(
        dict(
            branch=[r[0] for r in rows],
            size_ratio=xs[:, 0],
            mass_ratio=xs[:, 1],
            Lambda=lam,
            converged=np.abs(lam) < tol,
            along=[r[1] for r in rows],
            breakdown=gap < 0,
        )
    )
    size = marginal.groupby("branch").branch.transform("size")
    inside = marginal.groupby("branch").breakdown.transform("all")
    marginal["artefact"] = (size < ARTEFACT_POINTS) & inside
    if K is not None:  # Λ one order lower at the same points, against Λ's scale at order K
        low = _converged_at(base, xs[:, 0], xs[:, 1], K - 1)[0] if K > 1 else lam
        marginal["settled"] = np.abs(lam - low) < SETTLED * scale  # scale ≥ |Λ| already
    return PhaseDiagram(grid, marginal, log, K)


def _crossings(L, x, y):
    """The grid edges the Λ = 0 contour of ``L`` (over x, y) crosses, once each:
    (branch, along) and (a, b, t0, Λ(a), Λ(b)) per edge, t0 the contour's estimate."""
    lines = contourpy.contour_generator(x=x, y=y, z=L.T).lines(0.0)
    rows, ends, seen = [], [], set()
    for branch, line in enumerate(lines):
        if len(line) > 1 and np.array_equal(line[0], line[-1]):
            line = line[:-1]  # a closed loop repeats its first vertex
        for vx, vy in line:
            if np.isclose(x, vx, rtol=0, atol=1e-12 * np.ptp(x)).any():  # on a vertical edge
                i = int(np.argmin(abs(x - vx)))
                j = int(np.clip(np.searchsorted(y, vy) - 1, 0, y.size - 2))
                ia, ib, along = (i, j), (i, j + 1), "mass_ratio"
                t0 = (vy - y[j]) / (y[j + 1] - y[j])
            else:  # on a horizontal edge
                j = int(np.argmin(abs(y - vy)))
                i = int(np.clip(np.searchsorted(x, vx) - 1, 0, x.size - 2))
                ia, ib, along = (i, j), (i + 1, j), "size_ratio"
                t0 = (vx - x[i]) / (x[i + 1] - x[i])
            if (ia, ib) in seen:  # two branches through one grid edge: one point
                continue
            seen.add((ia, ib))
            rows.append((branch, along))
            a, b = (x[ia[0]], y[ia[1]]), (x[ib[0]], y[ib[1]])
            ends.append((*a, *b, np.clip(t0, 0.0, 1.0), L[ia], L[ib]))
    return rows, ends


BNE_COLOR, RBNE_COLOR = "#f4d6a0", "#b9d3ee"


def plot_phase_diagram(
    diagram: PhaseDiagram,
    ax: Axes,
    *,
    color: str = "k",
    linestyle: str = "-",
    label: str | None = None,
    shade: bool = True,
    poles: bool = True,
) -> None:
    """Draw ``diagram`` on the matplotlib axes ``ax``: shaded BNE (Λ > 0) and RBNE (Λ < 0)
    regions, the converged marginal branches as lines, failed refinements as crosses, and
    hatched the region where a relaxation gap (:func:`jaxgran.relaxation_gaps`) is negative:
    there the tracer relaxes more slowly than the gas and the first-order theory breaks down.
    Branches flagged ``artefact`` (short, wholly in that region) are drawn faintly."""
    g = diagram.grid
    w, m = g["size_ratio"].values, g["mass_ratio"].values
    if shade:
        ax.contourf(
            w, m, np.sign(g["Lambda"].values.T), levels=[-2, 0, 2], colors=[RBNE_COLOR, BNE_COLOR]
        )
        ax.fill([], [], color=BNE_COLOR, label="BNE (Λ > 0)")
        ax.fill([], [], color=RBNE_COLOR, label="RBNE (Λ < 0)")
    if poles:  # where a relaxation gap is negative the first-order theory breaks down
        gap = np.minimum(g["gap_momentum"].values, g["gap_temperature"].values).T
        if gap.min() < 0:
            ax.contourf(w, m, gap, levels=[gap.min() - 1, 0], colors="none", hatches=["////"])
            ax.contour(w, m, gap, levels=[0.0], colors="0.35", linewidths=0.8)
    mg = diagram.marginal
    for k, (_, branch) in enumerate(mg[mg.converged & ~mg.artefact].groupby("branch")):
        ax.plot(
            branch.size_ratio,
            branch.mass_ratio,
            color=color,
            linestyle=linestyle,
            label=label if k == 0 else None,
        )
    for _, branch in mg[mg.converged & mg.artefact].groupby("branch"):  # faint: not a boundary
        ax.plot(branch.size_ratio, branch.mass_ratio, color=color, lw=0.5, alpha=0.3)
    failed = mg[~mg.converged]
    if len(failed):
        ax.plot(
            failed.size_ratio,
            failed.mass_ratio,
            "x",
            color="tab:red",
            ms=3,
            mew=0.6,
            label="sign change, no zero (pole of Λ)" if shade else None,
        )
    if diagram.log:
        ax.set_xscale("log")
        ax.set_yscale("log")
    ax.set_xlabel(r"$\omega=\sigma_0/\sigma$")
    ax.set_ylabel(r"$\mu=m_0/m$")
    ax.set_xlim(w[0], w[-1])
    ax.set_ylim(m[0], m[-1])
