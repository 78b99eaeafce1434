"""Inverse problems: the model's parameters from measured transport data, with error bars.

Weighted least squares, χ²(θ) = Σ_i Σ_t r_it², r_it = (model_t(p_i(θ)) − y_it)/σ_it, where
row i of the data fixes the fields of ``Params`` it has columns for and θ are the free
fields. Each free field is optimized through an unconstrained variable u that maps onto its
domain (α = sigmoid u, positive ratios = e^u, φ = φ_max sigmoid u, g* = u), with optax
(L-BFGS with a zoom line search, or Adam); the covariance is the Gauss–Newton one,
C = (JᵀJ)⁻¹ with J = ∂r/∂θ from autodiff at the minimum, in the physical parameters.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
import optax.tree_utils as otu

from . import tracer, transport
from .checks import PHI_MAX, RATIO_MAX, check, require, unchecked
from .params import FIELDS, Params
from .theory import KEYS, coefficients

__all__ = ["SONINE_KEYS", "FitResult", "fit", "sonine_model"]

_clip = float(np.log(RATIO_MAX))  # |u| bound of the exponential maps: the trusted range

# field → (u → value, value → u): smooth bijections of R onto (the interior of) each domain
_PHI_BELOW = float(np.nextafter(PHI_MAX, 0.0))
_TO_DOMAIN = {
    "alpha": (jax.nn.sigmoid, lambda x: jnp.log(x) - jnp.log1p(-x)),
    "size_ratio": (lambda u: jnp.exp(jnp.clip(u, -_clip, _clip)), jnp.log),
    # (the minimum: PHI_MAX·sigmoid(u) rounds to PHI_MAX itself, outside the domain, for u ≳ 37)
    "phi": (
        lambda u: jnp.minimum(PHI_MAX * jax.nn.sigmoid(u), _PHI_BELOW),
        lambda x: jnp.log(x / (PHI_MAX - x)),
    ),
    "gstar": (lambda u: u, lambda x: x),
}
_TO_DOMAIN.update(
    alpha0=_TO_DOMAIN["alpha"],
    mass_ratio=_TO_DOMAIN["size_ratio"],
    lam=_TO_DOMAIN["size_ratio"],
)
_INTERIOR = {  # starts on a domain's edge move inside, where the map u → value is not flat
    "alpha": (0.01, 0.99),
    "alpha0": (0.01, 0.99),
    "phi": (1e-3, PHI_MAX - 1e-3),
    "lam": (1e-3, np.inf),
}
_DIRECT = {"D0": transport.D0, "gamma0": tracer.gamma0}  # cheaper than all coefficients
_UNDETERMINED = 1e-8  # a free field whose data change χ² by < 1 over 1e8 × its value
_ILL_CONDITIONED = 1e12  # condition number of the scaled curvature
_CONVERGED = 1e-10  # Gauss–Newton decrease of χ² still available, relative to 1 + χ²


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class FitResult:
    """The best fit and its uncertainty (a pytree: ``jit``/``vmap`` return it batched).

    values       {name: θ̂}, the free fields at the minimum of χ²
    errors       {name: √C_ii}; inf for a field the data do not determine
    covariance   C = (JᵀJ)⁻¹ (Gauss–Newton), rows/columns in the order of ``names``;
                 inf in the row and column of an undetermined field
    chi2         χ² at the minimum;  dof = points − free fields;  chi2_dof = χ²/dof
                 (NaN when dof = 0: the data are matched exactly and tell nothing of χ²)
    residuals    (rows, targets) normalized residuals r = (model − y)/σ
    converged    the Gauss–Newton step from θ̂ would lower χ² by < 1e-10 (1 + χ²)
    determined   per field: its column of J is not ≈ 0 (see ``flags``)
    condition    condition number of the curvature scaled to unit diagonal
    """

    values: dict
    errors: dict
    covariance: jax.Array
    chi2: jax.Array
    chi2_dof: jax.Array
    residuals: jax.Array
    converged: jax.Array
    determined: jax.Array
    condition: jax.Array
    names: tuple = field(metadata=dict(static=True))
    dof: int = field(metadata=dict(static=True))

    @property
    def flags(self) -> list[str]:
        """What a reader of this fit must know: each a sentence (needs concrete values)."""
        out = []
        if not bool(np.all(self.converged)):
            out.append("not converged: the optimizer stopped before the minimum of chi2")
        for name, ok in zip(self.names, np.atleast_1d(np.asarray(self.determined).T)):
            if not np.all(ok):
                out.append(f"{name} is not determined by the data (error bar infinite)")
        if bool(np.any(np.asarray(self.condition) > _ILL_CONDITIONED)):
            out.append(
                "ill-conditioned curvature: a combination of the free parameters is "
                "nearly undetermined (large, correlated error bars)"
            )
        if self.dof == 0:
            out.append("no degrees of freedom: chi2/dof is undefined")
        return out


SONINE_KEYS = ("D0", "gamma0", "delta_star", "a2", "b2")
"""The quantities of the converged theory that :func:`sonine_model` offers as fit models."""


@functools.cache
def sonine_model(key: str, order: int = 4) -> Callable:
    """``p ↦`` the converged theory's ``key`` (:func:`jaxgran.sonine.solve` at P = P0 = K =
    ``order``): ``D0``, ``gamma0``, ``delta_star``, ``a2`` (the gas's kurtosis) or ``b2`` (the
    tracer's), a model for :func:`fit` (its name is ``key``, the default target column).
    One function per (key, order), so that a second fit compiles nothing. D_T*, D* and Λ
    are first Sonine only (beyond it they need the gas's first-order response)."""
    from . import sonine

    if key not in SONINE_KEYS:
        raise ValueError(f"the converged theory offers {SONINE_KEYS}, not {key!r}")
    if isinstance(order, bool) or not isinstance(order, int) or not 1 <= order <= 6:
        raise ValueError(f"order must be a Sonine order in 1..6, got {order!r}")
    if key in ("a2", "b2") and order < 2:
        raise ValueError(f"{key} needs order >= 2 (first Sonine has {key} = 0)")
    part = dict(D0=lambda s: s.D0, gamma0=lambda s: s.gamma0, delta_star=lambda s: s.delta_star,
                a2=lambda s: s.a[0], b2=lambda s: s.b[0])[key]  # fmt: skip

    def model(p):
        return part(sonine.solve(p, order, transport=False))

    model.__name__ = model.__qualname__ = key
    return model


@functools.cache
def _coefficient(key: str) -> Callable:
    """``p ↦ coefficients(p)[key]``, one function per key: it is a static argument of the
    compiled solve, so a fresh lambda per call would compile the fit again every time."""
    return lambda p: coefficients(p)[key]


def _model(spec) -> tuple[str | None, Callable]:
    """A model given as a ``coefficients`` key or a function of ``Params``, and its name."""
    if isinstance(spec, str):
        if spec in _DIRECT:
            return spec, _DIRECT[spec]
        if spec not in KEYS:
            raise ValueError(f"unknown model {spec!r}; choose a coefficients key: {KEYS}")
        return spec, _coefficient(spec)
    if not callable(spec):
        raise ValueError(f"model must be a coefficients key or a function of Params, got {spec!r}")
    name = getattr(spec, "__name__", None)
    return (name if name and name != "<lambda>" else None), spec


def read_table(path):
    """The CSV file ``path`` as a ``pandas.DataFrame``; ``ValueError`` naming the file if it
    cannot be read."""
    import pandas as pd

    try:
        with open(path, "rb") as fh:
            if b"\0" in fh.read(1 << 16):
                raise ValueError("it holds NUL bytes, so it is not a text CSV")
        return pd.read_csv(path)
    except (OSError, ValueError) as err:
        raise ValueError(f"cannot read the data file {os.fspath(path)!r}: {err}") from None


def _columns(data) -> dict:
    """The data as {column: 1-D array}: a CSV path, a DataFrame, a Dataset or a mapping."""
    if isinstance(data, (str, os.PathLike)):
        data = read_table(data)
    if hasattr(data, "to_dataframe"):  # xarray.Dataset: one row per grid point
        data = data.to_dataframe().reset_index()
    if hasattr(data, "columns") and hasattr(data, "to_numpy"):  # pandas.DataFrame
        data = {c: data[c].to_numpy() for c in data.columns}
    if not isinstance(data, Mapping):
        raise ValueError(f"data must be a CSV path, DataFrame, Dataset or mapping, got {data!r}")
    return dict(data)


def _float_column(columns, name, ndim=1):
    if name not in columns:
        raise ValueError(f"the data have no column {name!r}; columns: {sorted(columns)}")
    x = columns[name]
    if not isinstance(x, jax.core.Tracer):
        x = np.asarray(x)
        if not np.issubdtype(x.dtype, np.number) or np.iscomplexobj(x):
            kind = "complex" if np.iscomplexobj(x) else "not numeric"
            raise ValueError(f"column {name!r} is {kind}: the data must be real numbers")
    x = jnp.asarray(x, dtype=jnp.result_type(float))
    if x.ndim != ndim:
        raise ValueError(f"column {name!r} must be 1-D, got shape {x.shape}")
    return x


def fit(
    model: str | Callable[[Params], Any] | Sequence[str | Callable[[Params], Any]],
    data: Any,
    free: str | Sequence[str],
    base: Params | Mapping | None = None,
    *,
    target: str | Sequence[str] | None = None,
    init: Mapping | None = None,
    starts: int = 1,
    key=0,
    optimizer: str = "lbfgs",
    max_steps: int | None = None,
    learning_rate: float = 0.05,
) -> FitResult:
    """Fit the ``free`` fields of :class:`Params` so that ``model`` matches ``data``.

    model       a scalar function of ``Params`` (``jg.D0``, ``jg.gamma0``, …), a
                :data:`jaxgran.KEYS` name (``"D0"``, ``"Lambda"``, …), or a list of them,
                one per target (e.g. ``["gamma0", "D0"]`` fits both columns at once)
    data        a CSV path, ``pandas.DataFrame``, ``xarray.Dataset`` or mapping of columns:
                columns named like ``Params`` fields set that field per row; column
                ``<target>`` holds the measured values and ``<target>_err`` their standard
                errors; other columns are ignored
    free        names of the fitted fields, each one value for all rows (a data column of
                the same name must be constant and is the default starting value)
    base        the other fields: a ``Params`` or a mapping of field values (default
                ``Params()``); an ``alpha0`` given nowhere (None) follows ``alpha``
    target      the data column(s) (default: the model's name)
    init        starting values of the free fields (default: their column or ``base`` value)
    starts      number of starting points: the first is ``init``, the others are drawn
                around it (normal, unit scale in u) from ``key``; all run at once (``vmap``)
                and the lowest χ² wins
    optimizer   ``"lbfgs"`` (optax L-BFGS, zoom line search; default) or ``"adam"``
    max_steps   iteration limit (default 200 for L-BFGS, 3000 for Adam)

    Concrete bad input raises ``ValueError``: NaN, errors ≤ 0, fewer points than free
    fields, an unknown column or field, a ``base`` value outside its domain. Under ``jit``
    or ``vmap`` (e.g. ``jax.vmap(lambda y: fit(..., {**cols, "D0": y}, ...))``) the data
    checks run in the compiled program (:mod:`jaxgran.checks`).

    >>> result = fit("D0", "figures/fig.simcaseI.csv", free="lam")  # doctest: +SKIP
    >>> result.values["lam"], result.errors["lam"], result.flags  # doctest: +SKIP
    """
    models = [_model(m) for m in (model if isinstance(model, (list, tuple)) else [model])]
    targets = [target] if isinstance(target, str) else target
    if targets is None:
        if any(name is None for name, _ in models):
            raise ValueError("target is required when the model is an anonymous function")
        targets = [name for name, _ in models if name is not None]
    targets = list(targets)
    if len(targets) != len(models):
        raise ValueError(f"{len(models)} model(s) for {len(targets)} target(s)")
    names = (free,) if isinstance(free, str) else tuple(free)
    for name in names:
        if name not in _TO_DOMAIN:
            raise ValueError(f"unknown free parameter {name!r}; choose from {FIELDS}")
    if len(set(names)) != len(names) or not names:
        raise ValueError(f"free must name distinct Params fields, got {names}")
    if optimizer not in ("lbfgs", "adam"):
        raise ValueError(f"optimizer must be 'lbfgs' or 'adam', got {optimizer!r}")
    starts = _whole("starts", starts, 1)
    if max_steps is not None:
        max_steps = _whole("max_steps", max_steps, 1)
    unknown = sorted(set(init or {}) - set(names))
    if unknown:
        raise ValueError(f"init names {unknown}, which are not free parameters {names}")

    columns = _columns(data)
    _near_misses(columns)
    _same_lengths(columns, [*targets, *(f"{t}_err" for t in targets), *FIELDS])
    y = jnp.stack([_float_column(columns, t) for t in targets], axis=1)
    err = jnp.stack([_float_column(columns, f"{t}_err") for t in targets], axis=1)
    if y.shape[0] * y.shape[1] < len(names):
        raise ValueError(
            f"{y.size} data point(s) cannot determine {len(names)} free parameter(s) {names}"
        )
    y = require(y, lambda x, xp: xp.isfinite(x), "the target values must be finite")
    err = require(err, lambda x, xp: (x > 0) & xp.isfinite(x), "the errors must be finite and > 0")
    if not isinstance(y, jax.core.Tracer) and not isinstance(err, jax.core.Tracer):
        # a model right to rounding (eps |y|) still leaves residuals eps |y|/err: past
        # |y|/err = 1/(eps √max) no χ² is finite, so refuse before compiling anything
        ratio = np.max(np.abs(np.asarray(y)) / np.asarray(err))
        if ratio > np.sqrt(np.finfo(float).max) / np.finfo(float).eps:  # 6e169
            k = int(np.argmax(np.max(np.abs(np.asarray(y)) / np.asarray(err), axis=0)))
            raise ValueError(
                f"chi2 is not finite for these data: |{targets[k]}|/{targets[k]}_err reaches "
                f"{ratio:.3g}, beyond the 6e169 where even a model exact to rounding "
                "overflows float64; check the targets and their errors"
            )

    fixed = dataclasses.asdict(base) if isinstance(base, Params) else dict(base or {})
    fixed.pop("d", None)
    for name in fixed:
        if name not in FIELDS:
            raise ValueError(f"unknown Params field {name!r} in base; choose from {FIELDS}")
    follows = fixed.get("alpha0") is None and "alpha0" not in {*columns, *names}
    fixed = dataclasses.asdict(Params(**fixed).resolved())
    fixed.pop("d")
    rows = {}
    for name in FIELDS:
        if name in columns and name not in names:
            rows[name] = check(name, _float_column(columns, name))
        elif name not in names:
            fixed[name] = check(name, fixed[name])
    start = {n: fixed[n] for n in names}
    for name in set(names) & set(columns):
        column = columns[name]
        if not isinstance(column, jax.core.Tracer):
            column = np.asarray(column, dtype=float)
            if np.ptp(column) > 0:
                raise ValueError(
                    f"free parameter {name!r} varies across the rows of the data "
                    f"({np.min(column):g} to {np.max(column):g}): select rows with one value"
                )
            start[name] = column[0]
    start.update(init or {})
    for name in names:
        lo, hi = _INTERIOR.get(name, (-np.inf, np.inf))
        start[name] = jnp.clip(check(name, jnp.asarray(start[name], float)), lo, hi)
    u0 = jnp.stack([_TO_DOMAIN[n][1](start[n]) for n in names])
    if starts > 1:
        keys = jax.random.PRNGKey(key) if isinstance(key, int) else key
        jitter = jax.random.normal(keys, (int(starts) - 1, len(names)), u0.dtype)
        u0 = jnp.concatenate([u0[None], u0 + jitter])
    else:
        u0 = u0[None]
    steps = max_steps or (200 if optimizer == "lbfgs" else 3000)
    # the rows and fixed fields are checked above and the free ones mapped into their domains:
    # the models skip their checks, so the program holds no host callback (the disk cache)
    with unchecked():
        result = _solve(
            tuple(m for _, m in models),
            names,
            follows,
            optimizer,
            int(steps),
            float(learning_rate),
            {n: v for n, v in fixed.items() if n not in names and n not in rows},
            rows,
            y,
            err,
            u0,
        )
    chi2 = result.chi2
    if not isinstance(chi2, jax.core.Tracer) and not np.isfinite(float(chi2)):
        scale = float(jnp.max(jnp.maximum(jnp.abs(y), 1.0) / err))
        raise ValueError(
            f"chi2 is not finite at the best fit: the normalized residuals (model - value)/err "
            f"overflow float64 (|value|/err up to {scale:.3g}); check the targets and their errors"
        )
    return result


def _whole(name, value, lowest):
    """``value`` as an int >= ``lowest`` (2.7 is refused, not rounded)."""
    import operator

    try:
        value = operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be a whole number >= {lowest}, got {value!r}") from None
    if value < lowest:
        raise ValueError(f"{name} must be a whole number >= {lowest}, got {value}")
    return value


def _near_misses(columns):
    """Refuse a column that is a Params field but for case or spaces (``ALPHA``, `` alpha``):
    it would be ignored and the field would silently take its default."""
    for column in columns:
        if not isinstance(column, str) or column in FIELDS:
            continue
        near = column.strip().lower()
        if near in FIELDS:
            raise ValueError(
                f"the data have a column {column!r}, which is not the field {near!r} (case or "
                "spaces): rename it, or it would be ignored"
            )


def _same_lengths(columns, names):
    """Refuse data whose used columns differ in length (naming the two)."""
    shape = lambda x: x.shape if hasattr(x, "shape") else np.shape(x)  # noqa: E731 (tracers)
    lengths = {n: (shape(columns[n]) or (1,))[0] for n in names if n in columns}
    if len(set(lengths.values())) > 1:
        first = next(iter(lengths))
        other = next(n for n in lengths if lengths[n] != lengths[first])
        raise ValueError(
            f"the data's columns differ in length: {first!r} has {lengths[first]} rows, "
            f"{other!r} has {lengths[other]}"
        )


def _residual_fn(models, names, follows, fixed, rows, y, err):
    """θ (the free fields, physical values) → normalized residuals, shape (rows, targets)."""
    n = y.shape[0]

    def residuals(theta):
        # an optimizer step that overflowed (θ not finite) is a point of infinite χ², not a
        # domain error raised from inside the compiled loop: mask θ first, then the output
        finite = jnp.all(jnp.isfinite(theta))
        theta = jnp.where(finite, theta, jnp.stack([_safe(n) for n in names]))
        values = {**fixed, **rows, **dict(zip(names, theta))}
        if follows:
            values["alpha0"] = values["alpha"]
        leaves = {f: jnp.broadcast_to(jnp.asarray(values[f], y.dtype), (n,)) for f in FIELDS}
        p = Params(**leaves)
        predicted = jnp.stack([jax.vmap(m)(p) for m in models], axis=1)
        return jnp.where(finite, (predicted - y) / err, jnp.inf)

    return residuals


def _safe(name):
    """A value inside the domain of the free field ``name`` (where a masked θ is evaluated):
    its map at u = 0."""
    return {"alpha": 0.5, "alpha0": 0.5, "phi": 0.5 * PHI_MAX, "gstar": 0.0}.get(name, 1.0)


def _from_u(names, u):
    return jnp.stack([_TO_DOMAIN[n][0](u[i]) for i, n in enumerate(names)])


def _minimize(objective, u0, optimizer, steps, learning_rate):
    """Minimize ``objective`` from ``u0`` with optax until it stops decreasing or ``steps``."""
    if optimizer == "lbfgs":
        opt = optax.lbfgs()
        value_and_grad = optax.value_and_grad_from_state(objective)
    else:
        # a decaying rate: at a fixed one Adam circles the minimum at a radius ~ the rate
        opt = optax.adam(optax.cosine_decay_schedule(learning_rate, steps, alpha=1e-4))
        value_and_grad = lambda u, state: jax.value_and_grad(objective)(u)

    def step(carry):
        u, state, _, value, k = carry
        new_value, grad = value_and_grad(u, state=state)
        updates, state = opt.update(grad, state, u, value=new_value, grad=grad, value_fn=objective)
        return optax.apply_updates(u, updates), state, value, new_value, k + 1

    def going(carry):
        _, _, previous, value, k = carry
        # L-BFGS descends monotonically: a step that no longer lowers χ² is the rounding floor
        # (Adam's steps may go up; it runs its decaying schedule to the end)
        stalled = (optimizer == "lbfgs") & ~(previous - value > 1e-15 * jnp.abs(value))
        return (k < steps) & ((k < 2) | ~stalled)

    inf = jnp.array(jnp.inf, u0.dtype)
    u = jax.lax.while_loop(going, step, (u0, opt.init(u0), inf, inf, 0))[0]
    return u


@functools.partial(jax.jit, static_argnums=(0, 1, 2, 3, 4, 5))
def _solve(models, names, follows, optimizer, steps, learning_rate, fixed, rows, y, err, u0):
    residuals = _residual_fn(models, names, follows, fixed, rows, y, err)
    objective = lambda u: otu.tree_sum(residuals(_from_u(names, u)) ** 2)
    u = jax.vmap(lambda u: _minimize(objective, u, optimizer, steps, learning_rate))(u0)
    chi2_starts = jax.vmap(objective)(u)
    best = jnp.argmin(jnp.where(jnp.isfinite(chi2_starts), chi2_starts, jnp.inf))
    theta = _from_u(names, u[best])
    r = residuals(theta)
    J = jax.jacfwd(lambda t: residuals(t).ravel())(theta)
    chi2 = jnp.sum(r**2)
    return _uncertainty(names, theta, J, r.ravel(), r, chi2, y.size - len(names))


def _uncertainty(names, theta, J, r_flat, r, chi2, dof):
    """Gauss–Newton covariance (JᵀJ)⁻¹, computed on the curvature scaled to unit diagonal
    so that the condition number compares shapes, not units; undetermined fields (their
    conditional error exceeds 1e8 × max(|θ|, 1)) are left out of the inversion."""
    H = J.T @ J
    scale = jnp.sqrt(jnp.diag(H))
    determined = scale * jnp.maximum(jnp.abs(theta), 1.0) > _UNDETERMINED
    s = jnp.where(determined, scale, 1.0)
    both = determined[:, None] & determined[None, :]
    C = jnp.where(both, H / (s[:, None] * s[None, :]), jnp.eye(len(names)))
    w = jnp.linalg.eigvalsh(C)
    condition = w[-1] / jnp.maximum(w[0], jnp.finfo(w.dtype).tiny)
    cov = jnp.linalg.inv(C) / (s[:, None] * s[None, :])
    cov = jnp.where(both, cov, jnp.inf)
    g = J.T @ r_flat  # ½ ∂χ²/∂θ
    decrease = jnp.where(determined, g, 0.0) @ (jnp.where(both, cov, 0.0) @ g)
    return FitResult(
        values={n: theta[i] for i, n in enumerate(names)},
        errors={n: jnp.sqrt(cov[i, i]) for i, n in enumerate(names)},
        covariance=cov,
        chi2=chi2,
        chi2_dof=chi2 / dof if dof > 0 else jnp.full_like(chi2, jnp.nan),
        residuals=r,
        converged=jnp.isfinite(chi2) & (decrease <= _CONVERGED * (1.0 + chi2)),
        determined=determined,
        condition=condition,
        names=names,
        dof=dof,
    )
