"""Campaigns: sweeps of DSMC or MD runs over a grid of options, on Dask, resumable.

A plan (TOML or a dict) names the method, the base seed, fixed options and grid axes::

    method = "dsmc"
    seed = 1
    [fixed]
    alpha = 0.8
    density = 0.1
    particles = 500
    [grid]
    mass-ratio = [0.5, 2.0]
    size-ratio = "1.0:2.0:3"      # LO:HI:N, evenly spaced

:func:`run` runs every grid point not yet in the store, one task per point, each a call of
``jg.dsmc.run`` / ``jg.md.run`` with a seed derived from the base seed and the point
(:func:`~.plan.derive_seed`); :func:`load` gives the store's results as an
``xarray.Dataset`` over the grid with the theory beside. See ``docs/campaigns.md``.
"""

from .dataset import load, write
from .execute import execute, local_cluster, run
from .plan import RESULTS_VERSION, Plan, Task, derive_seed, read, tasks
from .store import status as _status


def status(store, plan) -> dict:
    """What ``store`` holds of ``plan``'s tasks (see :func:`jaxgran.campaign.store.status`)."""
    return _status(store, tasks(plan))


__all__ = ["RESULTS_VERSION", "Plan", "Task", "derive_seed", "execute", "load", "local_cluster",
           "read", "run", "status", "tasks", "write"]  # fmt: skip
