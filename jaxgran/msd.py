"""Deprecated: the old name of :mod:`jaxgran.diffusion_regimes` (one the variable ``msd``
shadowed). Importing it warns and gives the same functions."""

import warnings

from .diffusion_regimes import *  # noqa: F403
from .diffusion_regimes import __all__  # noqa: F401

warnings.warn(
    "jaxgran.msd is deprecated: it is now jaxgran.diffusion_regimes",
    DeprecationWarning,
    stacklevel=2,
)
