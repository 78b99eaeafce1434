"""The simulations of Sec. 6: a homogeneous Enskog DSMC (:mod:`.dsmc`) and an event-driven MD of
the same hard disks (:mod:`.md`), also in gravity between walls, where :mod:`.column` measures
the tracers' segregation.

A simulator is a model (the constants taken from :class:`~jaxgran.Params`), a state (a pytree
of named sub-pytrees: particles, tallies, :class:`~.observables.MSD`,
:class:`~.observables.Sums`, …) and engines that advance that state: a compiled numba loop
(the default on a CPU) and a traceable JAX loop (``jit``/``vmap``, accelerators); what an
engine provides, and which one a call gets, is :mod:`.engines`'. One driver (:mod:`.driver`)
runs any of them: chunks, progress, checkpoints (:mod:`.checkpoint`), equilibration, sampling
and timing; a simulator is a :class:`~.driver.Spec` (``dsmc.SPEC``, ``md.SPEC``), and what every
run is asked is a :class:`~.settings.RunSettings`.
"""

from . import checkpoint, column, driver, dsmc, engines, md, observables, settings
from .settings import RunSettings

__all__ = ["RunSettings", "checkpoint", "column", "driver", "dsmc", "engines", "md",
           "observables", "settings"]  # fmt: skip
