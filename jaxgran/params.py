"""The parameter container: one pytree that can be ``jit``-ted, ``vmap``-ped and ``grad``-ed."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._typing import ArrayLike

__all__ = ["DESCRIPTIONS", "FIELDS", "Params"]


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Params:
    """Parameters of a tracer (species 0) in a Δ-model granular gas.

    ============  ======  ==================================================  ===============
    field         symbol  meaning                                             domain
    ============  ======  ==================================================  ===============
    alpha         α       gas–gas coefficient of restitution                  (0, 1]
    alpha0        α0      tracer–gas coefficient of restitution; None: = α    (0, 1]
    size_ratio    ω       σ0/σ                                                (0, ∞)
    mass_ratio    μ       m0/m                                                (0, ∞)
    phi           φ       solid fraction, Eq. (1.14): φ = π n σ²/4 in 2-D     [0, π/(2√3))
    lam           λ       Δ0/Δ, so that Δ0* = λ Δ*                            [0, ∞)
    gstar         g*      reduced gravity of Eq. (6.2) (0: none; ±inf: only   any, ±inf
                          gravity, the thermalized limit of Eq. (6.5b))
    d             d       dimension (static); only d = 2 is implemented
    ============  ======  ==================================================  ===============

    Every field but ``d`` is a pytree leaf (a float or an array), so ``jax.grad`` of a
    theory function with respect to ``p`` returns a ``Params`` of partial derivatives and
    ``jax.vmap`` maps over a ``Params`` whose leaves are arrays. The values are checked
    when a theory function uses them (see :mod:`jaxgran.checks`), not here, so that a
    ``Params`` can also carry ``vmap`` axis specifications.

    >>> p = Params(alpha=0.8, alpha0=0.8, size_ratio=2.0, mass_ratio=4.0, phi=0.1)
    >>> p.replace(lam=0.5).lam
    0.5
    """

    alpha: ArrayLike = 1.0
    alpha0: ArrayLike | None = None
    size_ratio: ArrayLike = 1.0
    mass_ratio: ArrayLike = 1.0
    phi: ArrayLike = 0.0
    lam: ArrayLike = 1.0
    gstar: ArrayLike = 0.0
    d: int = field(default=2, metadata=dict(static=True))

    def __post_init__(self):
        if self.d != 2:
            raise ValueError(
                f"d = {self.d} is not supported: the pair correlations chi (Eq. 4.11), "
                "chi0 (Eq. 4.12) and the chemical potential (Eq. 4.13) exist only for d = 2"
            )

    def resolved(self) -> Params:
        """``alpha0 = None`` made explicit: a copy with α0 = α (the paper's common case).

        ``None`` is kept in the container itself, so that a ``Params`` used as a ``vmap``
        ``in_axes`` specification maps ``alpha0`` only when asked, and so that α0 follows a
        swept or differentiated α (``jax.grad`` then returns ``alpha0=None`` and the total
        derivative along α0 = α in ``alpha``); theory functions resolve it on entry.
        """
        return self if self.alpha0 is not None else self.replace(alpha0=self.alpha)

    def replace(self, **changes: Any) -> Params:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    def broadcast(self) -> Params:
        """A copy whose fields (all but an unset ``alpha0``) are arrays of one shape, the
        scalars repeated: the ``Params`` that ``jax.vmap`` maps over. Fields whose shapes do
        not broadcast raise ``ValueError`` naming them.

        >>> Params(alpha=jnp.array([0.7, 0.9]), lam=2.0).broadcast().lam.tolist()
        [2.0, 2.0]
        """
        values = {f: jnp.asarray(v) for f in FIELDS if (v := getattr(self, f)) is not None}
        shapes = {f: v.shape for f, v in values.items()}
        try:
            shape = np.broadcast_shapes(*shapes.values())
        except ValueError:
            fields = ", ".join(f"{f} {s}" for f, s in shapes.items() if s)
            raise ValueError(f"Params fields of shapes that do not broadcast: {fields}") from None
        return self.replace(**{f: jnp.broadcast_to(v, shape) for f, v in values.items()})

    @property
    def alpha0_or_alpha(self) -> ArrayLike:
        """α0, or α where ``alpha0`` is unset: the tracer's restitution that the theory uses."""
        return self.alpha if self.alpha0 is None else self.alpha0

    @property
    def M(self):
        """M = m/(m + m0) = 1/(1 + μ), Eq. (2.2.3)."""
        return 1.0 / (1.0 + self.mass_ratio)

    @property
    def M0(self):
        """M0 = m0/(m + m0) = μ/(1 + μ), Eq. (2.2.3)."""
        return self.mass_ratio / (1.0 + self.mass_ratio)

    @property
    def sigma_bar(self):
        """σ̄/σ = (1 + ω)/2."""
        return 0.5 * (1.0 + self.size_ratio)


FIELDS = tuple(f.name for f in dataclasses.fields(Params) if not f.metadata.get("static"))
"""The names of the fields of :class:`Params` that are pytree leaves (all but ``d``)."""

DESCRIPTIONS = {
    "alpha": ("α", "gas–gas coefficient of restitution"),
    "alpha0": ("α0", "tracer–gas coefficient of restitution"),
    "size_ratio": ("ω", "size ratio σ0/σ"),
    "mass_ratio": ("μ", "mass ratio m0/m"),
    "phi": ("φ", "solid fraction π n σ²/4"),
    "lam": ("λ", "Δ0/Δ"),
    "gstar": ("g*", "reduced gravity (6.2)"),
}
"""(symbol, meaning) of every field of :data:`FIELDS` (the table of :class:`Params`)."""
