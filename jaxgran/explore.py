"""Vectorized exploration: any theory function over a Cartesian grid of parameters."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ._progress import Progress
from ._typing import ArrayLike
from .checks import check, check_params
from .params import DESCRIPTIONS as PARAMS
from .params import FIELDS, Params

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["FIELDS", "sweep"]

_compiled: dict = {}


def _mapped(fn, sharding):
    """``jit(vmap(fn))`` over the flattened grid, sharded along its one axis; cached."""
    key = (fn, sharding)
    if key not in _compiled:
        _compiled[key] = jax.jit(jax.vmap(fn), in_shardings=sharding, out_shardings=sharding)
    return _compiled[key]


def sweep(
    fn: Callable[[Params], Any],
    base: Params | None = None,
    *,
    along: Mapping[str, ArrayLike] | None = None,
    dim: str | None = None,
    chunk_size: int = 2**16,
    progress: bool = False,
    **axes: ArrayLike,
) -> xr.Dataset:
    """Evaluate ``fn(p)`` over the Cartesian grid of ``axes`` around ``base``, and along the
    path ``along``.

    ``fn`` maps a :class:`Params` to a scalar or to a mapping of scalars (e.g.
    :func:`jaxgran.coefficients`); ``axes`` maps field names of ``Params`` to 1-D
    coordinate arrays, e.g. ``sweep(jg.D0, base, alpha=np.linspace(0.1, 1, 50),
    mass_ratio=np.geomspace(0.1, 10, 40))``. ``along`` maps field names to 1-D arrays of
    one length, taken together as one dimension (a path, not a product), named ``dim``
    (default: its first field), e.g. ``along={"size_ratio": w, "mass_ratio": w**2}``; the
    other fields are coordinates on that dimension. The other fields come from ``base``
    (default ``Params()``; its fields must be scalars); an unset ``alpha0`` follows ``alpha``.

    The grid is flattened and processed in chunks of ``chunk_size`` points (memory stays
    bounded for 10⁷-point grids; every chunk is padded to the same size, so ``fn`` is
    compiled once), each chunk sharded over all local JAX devices along a 1-D mesh
    (``jax.sharding``), so several GPUs or host devices are used without code changes.

    Returns an :class:`xarray.Dataset` with one variable per output (``"value"`` for a
    scalar ``fn``), dimensions: the path first, then ``axes`` in order; the coordinates;
    the fixed parameters in ``attrs``. Variables and coordinates carry ``long_name``,
    ``symbol`` and ``units`` (``"1"``: every quantity is reduced) where jaxgran knows them
    (the fields of :class:`Params` and :class:`~jaxgran.Coefficients`, a theory function's own
    name). Every output must be a scalar per point.
    """
    base = Params() if base is None else base
    along = dict(along or {})
    unknown = (set(axes) | set(along)) - set(FIELDS)
    if unknown:
        raise ValueError(f"unknown sweep axes {sorted(unknown)}; choose from {FIELDS}")
    if set(axes) & set(along):
        raise ValueError(f"fields both in along and in axes: {sorted(set(axes) & set(along))}")
    values = {
        name: check(name, np.atleast_1d(np.asarray(v, dtype=float)))
        for name, v in {**along, **axes}.items()
    }
    for name, v in values.items():
        if v.ndim != 1 or v.size == 0:
            raise ValueError(f"sweep axis {name} must be a non-empty 1-D array")
    if len({values[f].size for f in along}) > 1:
        sizes = ", ".join(f"{f} {values[f].size}" for f in along)
        raise ValueError(f"the fields along the path need one length, got {sizes}")
    if dim is not None and not along:
        raise ValueError("dim names the dimension of a path: give along={field: values, ...}")
    path = dim or next(iter(along), None)
    if path is not None and (path in axes or (path in FIELDS and path not in along)):
        raise ValueError(f"dim {path!r} names another field; choose one of along's or a new name")
    # each dimension: its name and the fields it sets
    dims = ([(path, list(along))] if along else []) + [(name, [name]) for name in axes]
    check_params(base)
    shape = tuple(values[fields[0]].size for _, fields in dims)
    total = math.prod(shape)

    devices = jax.devices()
    sharding = NamedSharding(Mesh(np.array(devices), ("grid",)), PartitionSpec("grid"))
    size = min(chunk_size, total)
    size = -(-size // len(devices)) * len(devices)  # a multiple of the device count
    run = _mapped(fn, sharding)

    outputs: dict[str, np.ndarray] | None = None
    kind: type | None = None
    t0 = time.perf_counter()
    n_chunks = -(-total // size)
    shown = Progress() if progress else None
    for k, start in enumerate(range(0, total, size)):
        flat = np.arange(start, start + size) % total  # the last chunk wraps around (padding)
        index = np.unravel_index(flat, shape)
        # alpha0 = None stays None (α0 then follows a swept α; resolved in the theory)
        leaves = {f: np.full(size, v, float) for f in FIELDS if (v := getattr(base, f)) is not None}
        for i, (_, fields) in enumerate(dims):
            for name in fields:
                leaves[name] = values[name][index[i]]
        p = jax.device_put(base.replace(**{f: jnp.asarray(x) for f, x in leaves.items()}), sharding)
        out = run(p)
        kind = type(out)
        out = dict(out) if isinstance(out, Mapping) else {"value": out}
        if outputs is None:
            outputs = {key: np.empty(total, dtype=np.asarray(v).dtype) for key, v in out.items()}
        n = min(size, total - start)
        for key, v in out.items():
            outputs[key][start : start + n] = np.asarray(v)[:n]
        if shown:
            rate = (start + n) / (time.perf_counter() - t0)
            text = f"sweep: chunk {k + 1}/{n_chunks}, {rate:,.0f} points/s"
            shown.update((k + 1) / n_chunks, text)
    if shown:
        shown.close()
    import xarray as xr  # here, not at import: ``import jaxgran`` stays light

    names = [name for name, _ in dims]
    coords = {f: (name, values[f], _described(f, PARAMS)) for name, fields in dims for f in fields}
    if path is not None and path not in along:  # a path named apart from its fields
        coords[path] = (path, np.arange(shape[0]), {"long_name": "position along the path"})
    assert outputs is not None and kind is not None  # the loop ran: total >= 1
    known = kind.descriptions() if hasattr(kind, "descriptions") else _by_name(fn)
    attrs = {f: float(v) for f in FIELDS if f not in values and (v := getattr(base, f)) is not None}
    return xr.Dataset(
        {k: (names, v.reshape(shape), _described(k, known)) for k, v in outputs.items()},
        coords=coords,
        attrs=attrs,
    )


def _by_name(fn) -> dict:
    """The description of a scalar theory function (``jg.D0``, …) by its name."""
    from .theory import DESCRIPTIONS

    name = getattr(fn, "__name__", "")
    return {"value": DESCRIPTIONS[name]} if name in DESCRIPTIONS else {}


def _described(key, known) -> dict:
    """A variable's ``long_name``, ``symbol`` and ``units`` (reduced: "1") if known."""
    if key not in known:
        return {"long_name": key}
    symbol, doc = known[key]
    return {"long_name": doc, "symbol": symbol, "units": "1"}
