"""A store's results for a plan as an ``xarray.Dataset`` over the grid, with the theory beside."""

from __future__ import annotations

import json
import os

import numpy as np

from .._io import atomic
from . import store as st
from .plan import RESULTS_VERSION, read, tasks

# theory the runs report at their points; load computes it at every point instead
_RUN_THEORY = ("theory_D0", "theory_p_star", "theory_delta_star")


def load(store, plan, *, theory=True):
    """The results in ``store`` of ``plan`` as a Dataset with one dimension per grid axis (in the
    plan's order; none for a plan without a grid): every scalar of the run's results (``D0``,
    ``D0_err``, ``gamma0``, ``delta_star``, ``a2``, ``T``, ``collisions_per_s``, …; NaN where a
    point is not done), ``done`` (its mask), ``seed`` (each point's derived seed) and, with
    ``theory``, the first-Sonine theory at every point (``D0_theory``, Eq. 4.4; ``gamma0_theory``,
    ``delta_star_theory``, ``p_star_theory``), so that ``ds.D0 / ds.D0_theory`` is one line.
    The plan, method, base seed and results version are in ``attrs``."""
    import xarray as xr

    plan = read(plan)
    todo = tasks(plan)
    dims = tuple(plan.grid)
    shape = tuple(len(v) for v in plan.grid.values())
    rows = {}
    for t in todo:
        try:
            rows[t.index] = st.read(store, t)[0]["scalars"]
        except ValueError:
            continue
    names = _numeric_names(rows.values())
    data = {n: np.full(shape, np.nan) for n in names}
    done = np.zeros(shape, bool)
    seeds = np.zeros(shape, np.int64)
    for t in todo:
        seeds[t.index] = t.seed
        if t.index in rows:
            done[t.index] = True
            for n in names:
                data[n][t.index] = _number(rows[t.index].get(n))
    variables = {n: (dims, v) for n, v in data.items()}
    variables.update(done=(dims, done), seed=(dims, seeds))
    if theory:
        variables.update({k: (dims, v) for k, v in _theory(todo, shape).items()})
    engines = sorted({str(r.get("engine")) for r in rows.values()})
    attrs = dict(method=plan.method, seed=plan.seed, results_version=RESULTS_VERSION,
                 plan=json.dumps(plan.to_dict()), engine=",".join(engines))  # fmt: skip
    coords = {a: list(v) for a, v in plan.grid.items()}
    return xr.Dataset(variables, coords=coords, attrs=attrs)


def _numeric_names(rows):
    """The names of the numeric scalars (not ``engine``, not the runs' own theory), in the
    order of the first result that has each."""
    names = {}
    for row in rows:
        for k, v in row.items():
            if k not in _RUN_THEORY and (v is None or isinstance(v, (int, float))):
                names.setdefault(k, None)
    return list(names)


def _number(v):
    return np.nan if v is None or isinstance(v, str) else float(v)


def _theory(todo, shape) -> dict:
    """First-Sonine theory at every task's point, in one compiled ``vmap``."""
    import jax
    import jax.numpy as jnp

    from .. import gas, tracer, transport
    from ..params import FIELDS, Params
    from .plan import params

    points = [params(t.options) for t in todo]
    batch = Params(**{f: jnp.asarray([getattr(p, f) for p in points]) for f in FIELDS})

    def one(p):
        ds = gas.delta_star(p.alpha)
        return dict(D0_theory=transport.D0(p), gamma0_theory=tracer.gamma0(p),
                    delta_star_theory=ds, p_star_theory=gas.pressure(p.alpha, ds, p.phi))  # fmt: skip

    values = jax.jit(jax.vmap(one))(batch)
    return {k: np.asarray(v, float).reshape(shape) for k, v in values.items()}


def write(ds, prefix) -> list[str]:
    """``PREFIX.nc`` (netCDF4 by h5netcdf) and ``PREFIX.csv`` (one row per point), atomically."""
    prefix = os.fspath(prefix)
    folder = os.path.dirname(prefix)
    if folder:
        os.makedirs(folder, exist_ok=True)
    nc, csv = f"{prefix}.nc", f"{prefix}.csv"
    with atomic(nc, "wb") as fh:
        fh.write(bytes(ds.to_netcdf(engine="h5netcdf")))
    frame = ds.to_dataframe() if ds.sizes else ds.expand_dims("point").to_dataframe()
    with atomic(csv, newline="") as fh:
        frame.to_csv(fh, float_format="%.17g")
    return [nc, csv]
