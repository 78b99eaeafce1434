"""Domain checks for every public theory function.

Concrete values (Python floats, NumPy or JAX arrays outside ``jit``) that fall outside a
parameter's domain raise ``ValueError`` naming the parameter and its valid range. Under
``jit``/``vmap`` the values are abstract; there the same test runs inside the compiled
program through :func:`equinox.error_if`, which raises an ``equinox.EquinoxRuntimeError``
(a ``RuntimeError``) with the same message when the program runs. Either way no theory
function returns a silent NaN for out-of-domain input (set ``EQX_ON_ERROR=nan`` to get NaN
instead, e.g. to mask invalid points of a grid).

Only the outermost public call checks: nested calls between theory functions skip it.
"""

from __future__ import annotations

import contextvars
import functools
import inspect
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .params import Params

__all__ = ["PHI_MAX", "check", "check_params", "checked", "require"]

PHI_MAX = math.pi / (2.0 * math.sqrt(3.0))
"""Solid fraction of the hexagonal close packing of disks, the upper bound of φ in 2-D."""


# Each domain is (predicate(x, xp), text); xp is numpy for concrete values (so that a check
# made while tracing stays a compile-time check) and jax.numpy for traced ones.
_RESTITUTION = (lambda x, xp: (x > 0) & (x <= 1), "in (0, 1]")
_POSITIVE = (lambda x, xp: (x > 0) & xp.isfinite(x), "finite and > 0")
_NON_NEGATIVE = (lambda x, xp: (x >= 0) & xp.isfinite(x), "finite and >= 0")

DOMAINS = {
    "alpha": _RESTITUTION,
    "alpha0": _RESTITUTION,
    "size_ratio": _POSITIVE,
    "mass_ratio": _POSITIVE,
    "phi": (
        lambda x, xp: (x >= 0) & (x < PHI_MAX),
        f"in [0, {PHI_MAX:.4f}) (close packing pi/(2 sqrt 3))",
    ),
    "lam": _NON_NEGATIVE,
    "gstar": (lambda x, xp: ~xp.isnan(x), "a real number or +-inf, not NaN"),
    "n_sigma2": (lambda x, xp: (x >= 0) & (x < 4 * PHI_MAX / math.pi), "in [0, 2/sqrt(3))"),
    "delta_star": _NON_NEGATIVE,
    "delta0_star": _NON_NEGATIVE,
    "gamma0": _POSITIVE,
    "delta": _POSITIVE,
    "mass": _POSITIVE,
    "sigma": _POSITIVE,
    "temperature": _POSITIVE,
    "x0": _NON_NEGATIVE,
}


def _is_traced(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def require(value, ok, message: str):
    """Return ``value`` if ``ok(value, xp)`` holds everywhere; otherwise raise ``ValueError``
    (concrete values) or fail at run time through :func:`equinox.error_if` (traced)."""
    if _is_traced(value):
        return eqx.error_if(value, ~ok(value, jnp), message)
    arr = np.asarray(value)
    if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
        raise ValueError(f"{message}, got {value!r}")
    good = np.asarray(ok(arr, np))
    if not good.all():
        bad = np.ravel(arr[~good] if arr.ndim else arr)[0].item()
        raise ValueError(f"{message}, got {bad!r}")
    return value


def check(name: str, value):
    """Return ``value`` after checking it against the domain of parameter ``name``."""
    ok, text = DOMAINS[name]
    return require(value, ok, f"{name} must be {text}")


def check_params(p: Params) -> Params:
    """Return ``p`` with every field checked (see :func:`check`)."""
    return p.replace(**{f: check(f, getattr(p, f)) for f in DOMAINS if hasattr(p, f)})


_inside = contextvars.ContextVar("jaxgran_checked", default=False)


def checked(fn):
    """Decorator: check the arguments of ``fn`` that are a :class:`Params` or have a name
    listed in ``DOMAINS`` (``None`` means "use the steady-state value" and is skipped)."""
    sig = inspect.signature(fn)

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if _inside.get():
            return fn(*args, **kwargs)
        bound = sig.bind(*args, **kwargs)
        token = _inside.set(True)
        try:
            for name, value in bound.arguments.items():
                if isinstance(value, Params):
                    bound.arguments[name] = check_params(value)
                elif name in DOMAINS and value is not None:
                    bound.arguments[name] = check(name, value)
            return fn(*bound.args, **bound.kwargs)
        finally:
            _inside.reset(token)

    return wrapper
