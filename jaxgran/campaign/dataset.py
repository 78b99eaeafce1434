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


SONINE_ORDER = 6
"""P = P0 = K of the converged theory beside the runs (as in the figures)."""


# the trailing dimensions of a run's arrays (others: <name>_dim_<i>)
_ARRAY_DIMS = {"lags": ("lag",), "msd": ("lag",), "msd_groups": ("group", "lag"),
               "vacf_lags": ("vacf_lag",), "vacf": ("vacf_lag",),
               "D0_green_kubo_t": ("vacf_lag",), "c2_bins": ("c2_edge",),
               "density_gas": ("c2_bin",), "density_tracer": ("c2_bin",)}  # fmt: skip


def load(store, plan, *, theory=True, sonine=SONINE_ORDER, arrays=True):
    """The results in ``store`` of ``plan`` as a Dataset with one dimension per grid axis (in the
    plan's order; none for a plan without a grid): every scalar of the run's results (``D0``,
    ``D0_err``, ``gamma0``, ``delta_star``, ``a2``, ``T``, ``collisions_per_s``, …; NaN where a
    point is not done), ``done`` (its mask), ``seed`` (each point's derived seed) and, with
    ``theory``, the first-Sonine theory at every point (``D0_theory``, Eq. 4.4; ``gamma0_theory``,
    ``delta_star_theory``, ``p_star_theory``), so that ``ds.D0 / ds.D0_theory`` is one line,
    and the converged theory at Sonine order ``sonine`` (:func:`jaxgran.sonine.solve`;
    ``D0_sonine``, ``gamma0_sonine``, ``delta_star_sonine``, ``a2_sonine``, ``b2_sonine``,
    ``sonine_settled``; None: left out, which saves its compilation, ~40 s on a loaded
    2-core CPU). The theory is computed in float64 whatever JAX's default. With ``arrays``,
    the runs' arrays too, over the grid and their own dimensions (``lags`` and ``msd`` over
    ``lag``, ``msd_groups`` over ``group``, ``lag``, the c² histograms ``density_gas``,
    ``density_tracer`` over ``c2_bin``, the MD's ``vacf`` and ``cloud_*`` profiles), NaN-padded
    where points have different lengths. The plan, method, base seed, results version and
    Sonine order are in ``attrs``."""
    import xarray as xr

    plan = read(plan)
    todo = tasks(plan)
    dims = tuple(plan.grid)
    shape = tuple(len(v) for v in plan.grid.values())
    rows, stored = {}, {}
    for t in todo:
        try:
            header, stored[t.index] = st.read(store, t)
        except ValueError:
            continue
        rows[t.index] = header["scalars"]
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
    if arrays:
        variables.update(_arrays(stored, dims, shape))
    if theory:
        import jax

        with jax.enable_x64(True):
            variables.update({k: (dims, v) for k, v in _theory(todo, shape).items()})
            if sonine:
                variables.update({k: (dims, v) for k, v in _converged(todo, shape, sonine).items()})
    engines = sorted({str(r.get("engine")) for r in rows.values()})
    attrs = dict(method=plan.method, seed=plan.seed, results_version=RESULTS_VERSION,
                 plan=json.dumps(plan.to_dict()), engine=",".join(engines),
                 sonine_order=int(sonine) if theory and sonine else 0)  # fmt: skip
    coords = {a: list(v) for a, v in plan.grid.items()}
    return xr.Dataset(variables, coords=coords, attrs=attrs)


def _arrays(stored, dims, shape) -> dict:
    """The runs' arrays stacked over the grid (NaN where a point is not done or is shorter)."""
    out = {}
    for name in dict.fromkeys(k for a in stored.values() for k in a):
        present = [a[name] for a in stored.values() if name in a]
        if any(x.ndim != present[0].ndim for x in present):
            continue
        size = tuple(max(x.shape[i] for x in present) for i in range(present[0].ndim))
        own = _ARRAY_DIMS.get(name)
        if own is None:
            own = ("cloud_bin",) if name.startswith("cloud_") and len(size) == 1 else tuple(
                f"{name}_dim_{i}" for i in range(len(size)))  # fmt: skip
        data = np.full(shape + size, np.nan)
        for index, a in stored.items():
            if name in a:
                x = a[name]
                data[index + tuple(slice(0, n) for n in x.shape)] = x
        out[name] = (dims + own, data)
    return out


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
    batch = Params().replace(**{f: jnp.asarray([getattr(p, f) for p in points]) for f in FIELDS})

    def one(p):
        ds = gas.delta_star(p.alpha)
        p_star = gas.pressure(p.alpha, ds, p.phi)
        return dict(D0_theory=transport.D0(p), gamma0_theory=tracer.gamma0(p),
                    delta_star_theory=ds, p_star_theory=p_star)  # fmt: skip

    values = jax.jit(jax.vmap(one))(batch)
    return {k: np.asarray(v, float).reshape(shape) for k, v in values.items()}


def _converged(todo, shape, order) -> dict:
    """The converged theory at every task's point (the figures' chunked, compiled solve)."""
    from ..figures import _converged as converged
    from .plan import params

    s = converged([params(t.options).__dict__ for t in todo], order)
    out = dict(D0_sonine=s.D0, gamma0_sonine=s.gamma0, delta_star_sonine=s.delta_star,
               a2_sonine=s.a[..., 0], b2_sonine=s.b[..., 0], sonine_settled=s.settled)  # fmt: skip
    return {k: np.asarray(v).reshape(shape) for k, v in out.items()}


def write(ds, prefix) -> list[str]:
    """``PREFIX.nc`` (netCDF4 by h5netcdf, every variable) and ``PREFIX.csv`` (one row per
    point, the variables over the grid alone), atomically."""
    prefix = os.fspath(prefix)
    folder = os.path.dirname(prefix)
    if folder:
        os.makedirs(folder, exist_ok=True)
    nc, csv = f"{prefix}.nc", f"{prefix}.csv"
    import dask

    # the data are in memory: no Dask scheduler (a distributed Client, default once one is
    # made in this process, would give xarray a cluster-wide lock it cannot use on bytes)
    with dask.config.set(scheduler="synchronous"), atomic(nc, "wb") as fh:
        fh.write(bytes(ds.to_netcdf(engine="h5netcdf")))
    grid = ds["done"].dims  # the CSV: one row per point, the variables over the grid only
    ds = ds[[v for v in ds.data_vars if ds[v].dims == grid]]
    frame = ds.to_dataframe() if grid else ds.expand_dims("point").to_dataframe()
    with atomic(csv, newline="") as fh:
        frame.to_csv(fh, float_format="%.17g")
    return [nc, csv]
