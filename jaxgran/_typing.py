"""The array types of the public signatures, in one place.

``ArrayLike`` is what a theory function accepts: a real number, or a NumPy or JAX array of
them (:data:`jax.typing.ArrayLike` less its complex and bool scalars, which no parameter's
domain holds, so that ``float(p.phi)`` type-checks). ``Array`` is what a traced computation
returns (:class:`jax.Array`); a function that only does arithmetic on its inputs returns an
``ArrayLike`` instead: a float in, a float out.
"""

from typing import TypeAlias

import numpy as np
from jax import Array

ArrayLike: TypeAlias = Array | np.ndarray | np.floating | np.integer | float  # int: a float to mypy

__all__ = ["Array", "ArrayLike"]
