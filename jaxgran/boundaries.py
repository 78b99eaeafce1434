"""The BNE/RBNE boundaries Λ = 0 of the paper's segregation figures (fig_seg1–3) beyond first
Sonine: the converged Λ at Sonine order :data:`ORDER` (:func:`jaxgran.phase.phase_diagram`
with ``sonine``), with the gas's own first-order response; and the converged D_T*(α), D*(α)
of fig2 and fig3 (:data:`CURVES`).

They cost ~10³ times first Sonine's (a Galerkin solve of both HSS, the slow manifold and the
gas's and tracer's first-order responses at every point), too much for ``jaxgran figures`` to
redraw each time: ``python -m jaxgran.boundaries [--boundaries | --curves]`` computes them
once into the package's data (:data:`DATA`, :data:`SHIFT`, :data:`CURVES`), the figures draw
them from there, and a slow test recomputes cached points so that they cannot go stale.
:data:`SHIFT` summarizes, per diagram, how far the converged boundary moved from first
Sonine's (``docs/validation.md``).
"""

from __future__ import annotations

import csv
import os
import sys
import time
from importlib import resources

import numpy as np

from ._io import atomic
from .params import FIELDS

__all__ = ["CURVES", "DATA", "ORDER", "SHIFT", "compute", "curves", "load", "shift"]

ORDER = 4
"""The Sonine order K = P = P0 of the cached boundaries."""
# the figures' range; no node at ω = 1 or μ = 1, where Λ = 0 exactly for a mechanically
# equivalent tracer (and at φ = 0, α = 1 along all of μ = 1): a node there is a zero whose sign
# is rounding
SIZE_RATIOS = np.geomspace(0.1, 10.0, 40)
MASS_RATIOS = np.geomspace(0.01, 100.0, 40)
MOVED = 0.1
"""A boundary "moved" at a given ω where a zero's μ changed by more than this fraction from
the nearest first-Sonine zero, or where the two theories have different numbers of zeros."""

_DATA_DIR = resources.files("jaxgran") / "data"
DATA = _DATA_DIR / "boundaries.csv"
"""The converged marginal points: label, panel, series, the parameters, and the columns of
:class:`jaxgran.phase.PhaseDiagram`'s ``marginal`` (``settled`` included)."""
SHIFT = _DATA_DIR / "boundary_shift.csv"
"""Per diagram: the share of the (ω, μ) grid whose verdict (sign of Λ) flips (where first
Sonine's relaxation gaps are positive), the share of ω columns where the boundary moved
(:data:`MOVED`), the largest |μ_K/μ_1 − 1| of a converged zero against the nearest first-Sonine
one at the same ω, and the share of converged marginal points that are settled."""

CURVES = _DATA_DIR / "curves.csv"
"""fig2/fig3's D_T* and D* at order :data:`ORDER` along α = α0 (every third node of the
figures' α grid, and α = 1): mixture, φ, α, DT, D, and ``settled`` (:class:`Diffusion`)."""


def curves(mixtures, phis, alphas):
    """Rows of :data:`CURVES`: :func:`jaxgran.tracer_transport.diffusion` at order
    :data:`ORDER`, vmapped over α for each (ω, μ) in ``mixtures`` and φ in ``phis``."""
    import jax
    import jax.numpy as jnp

    from .checks import unchecked
    from .params import Params
    from .tracer_transport import diffusion

    @jax.jit
    def along(w, m, phi, a):
        one = lambda a: diffusion(Params(alpha=a, alpha0=a, size_ratio=w, mass_ratio=m, phi=phi),
                                  K=ORDER)  # fmt: skip
        d = jax.vmap(one)(a)
        return d.DT, d.D, d.settled

    rows = []
    for w, m in mixtures:
        for phi in phis:
            with unchecked():  # α ∈ (0, 1], φ and the ratios of the figures
                DT, D, settled = (np.asarray(v) for v in along(w, m, phi, jnp.asarray(alphas)))
            rows += [dict(size_ratio=w, mass_ratio=m, phi=phi, alpha=a, K=ORDER, DT=x, D=y,
                          settled=bool(z))
                     for a, x, y, z in zip(alphas, DT, D, settled)]  # fmt: skip
    return rows


def _zeros_at(marginal, w):
    """log μ of the refined zeros of Λ on the grid's vertical edges at ω = w (the poles and
    the artefacts left out)."""
    m = marginal[(marginal.along == "mass_ratio") & marginal.converged & ~marginal.artefact]
    return np.log(m.mass_ratio[np.isclose(m.size_ratio, w, rtol=1e-12)].to_numpy())


def _moved(first, converged):
    """(moved, largest shift) at one ω from the log μ of first Sonine's and order K's zeros:
    each converged zero against the nearest first-Sonine one, shift = |μ_K/μ_1 − 1|; moved
    where a shift exceeds MOVED or the zeros differ in number."""
    if first.size == 0 or converged.size == 0:
        return first.size != converged.size, 0.0
    nearest = first[np.abs(converged[:, None] - first[None, :]).argmin(axis=1)]
    shift = float(np.max(np.abs(np.expm1(converged - nearest))))
    return first.size != converged.size or shift > MOVED, shift


def compute(diagrams, progress=True):
    """Marginal rows and shift rows of the converged diagrams; ``diagrams`` yields
    (label, panel, series, base Params) as the figures draw them."""
    from .checks import check_params
    from .phase import phase_diagram

    rows, shifts = [], []
    for label, panel, series, base in diagrams:
        t = time.perf_counter()
        base = check_params(base)
        d = phase_diagram(base, SIZE_RATIOS, MASS_RATIOS, sonine=ORDER)
        first = phase_diagram(base, SIZE_RATIOS, MASS_RATIOS).marginal
        fixed = {
            f: float(getattr(base, f)) for f in FIELDS if f not in ("size_ratio", "mass_ratio")
        }
        head = dict(label=label, panel=panel, series=series, K=ORDER, **fixed)
        rows += [{**head, **r} for r in d.marginal.to_dict("records")]
        g = d.grid
        L, L1 = g["Lambda"].values, g["Lambda_1"].values
        # where the first-Sonine theory holds (no negative relaxation gap) and both are finite
        valid = (np.minimum(g["gap_momentum"].values, g["gap_temperature"].values) >= 0) & (
            np.isfinite(L) & np.isfinite(L1)
        )
        columns = [_moved(_zeros_at(first, w), _zeros_at(d.marginal, w)) for w in SIZE_RATIOS]
        mg = d.marginal[d.marginal.converged & ~d.marginal.artefact]
        shifts.append(dict(
            **head,
            flipped=float(np.mean((np.sign(L) != np.sign(L1))[valid])),
            omega_moved=float(np.mean([c[0] for c in columns])),
            max_shift=max(c[1] for c in columns),
            settled=float(mg.settled.mean()) if len(mg) else 1.0,
        ))  # fmt: skip
        if progress:
            sys.stderr.write(f"{label}({panel}) {series}: {time.perf_counter() - t:.0f} s\n")
    return rows, shifts


def _write(path, rows):
    with atomic(os.fspath(path), newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def load(path=DATA):
    """The cached converged marginal points (a pandas DataFrame)."""
    import pandas as pd

    with resources.as_file(path) as p:
        return pd.read_csv(p)


def shift(path=SHIFT):
    """The cached shift summary, one row per diagram (a pandas DataFrame)."""
    return load(path)


def main():
    """Recompute the cache into the source tree (``python -m jaxgran.boundaries``)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from .figures import ALPHAS, MIXTURES_FIG23, segregation_diagrams

    t = time.perf_counter()
    if "--curves" not in sys.argv:
        rows, shifts = compute(segregation_diagrams())
        _write(DATA, rows)
        _write(SHIFT, shifts)
    if "--boundaries" not in sys.argv:
        _write(CURVES, curves(MIXTURES_FIG23, (0.0, 0.1, 0.2), ALPHAS[::3]))
    sys.stderr.write(f"done in {time.perf_counter() - t:.0f} s\n")


if __name__ == "__main__":
    main()
