"""Domain checks for every public theory function.

Concrete values (Python floats, NumPy or JAX arrays outside ``jit``) that fall outside a
parameter's domain raise ``ValueError`` naming the parameter and its valid range. Under
``jit``/``vmap`` the values are abstract; there the same test runs inside the compiled
program through :func:`equinox.error_if`, which raises an ``equinox.EquinoxRuntimeError``
(a ``RuntimeError``) with the same message when the program runs. Either way no theory
function returns a silent NaN for out-of-domain input.

Batches: with the environment variable ``EQX_ON_ERROR=nan`` a traced out-of-domain value
becomes NaN element by element instead, so under ``vmap`` an invalid point gives NaN at that
point only and the valid points keep their values (e.g. to mask the invalid part of a grid).

Trusted range: the size and mass ratios lie in [1e-6, 1e6] and λ in [0, 1e6]. Over that
range every coefficient is finite and ζ0* at the computed γ0 vanishes to rounding (tested at
the corners); beyond it the γ0 root and the D_T*, Λ poles are no longer resolved in float64.

χ's range: Henderson's χ (Eq. 4.11) gives the elastic p* = 1 + 2φχ within 0.1% of the hard-disk
virial series (B2–B10 of Clisby and McCoy, J. Stat. Phys. 122, 15 (2006), Table 1) for
nσ² ≤ 0.45 (φ ≤ :data:`PHI_CHI` = 0.3534); beyond it the gap grows (+0.13% at nσ² = 0.5,
+0.33% at 0.6, series with a geometric tail). A concrete φ beyond it warns once
(:class:`TrustedRangeWarning`); φ up to close packing stays allowed.

Precision: the theory is meant for float64 (``jax.config.update("jax_enable_x64", True)``).
In float32 it runs without NaN to a relative accuracy of ~1e-4; the first checked call made
with x64 disabled warns once (``UserWarning``).

Only the outermost public call checks: nested calls between theory functions skip it.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import inspect
import math
import os
import warnings
from collections.abc import Callable
from typing import ParamSpec, TypeVar, overload

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .params import Params

__all__ = ["PHI_CHI", "PHI_MAX", "RATIO_MAX", "TrustedRangeWarning", "check", "check_params",
           "checked", "require", "unchecked"]  # fmt: skip

PHI_MAX = math.pi / (2.0 * math.sqrt(3.0))
"""Solid fraction of the hexagonal close packing of disks, the upper bound of φ in 2-D."""

N_SIGMA2_CHI = 0.45
PHI_CHI = math.pi * N_SIGMA2_CHI / 4.0  # Eq. (1.14)
"""Largest φ at which Henderson's χ (Eq. 4.11) is trusted: the elastic p* = 1 + 2φχ within
0.1% of the Clisby–McCoy virial series (see the module docstring; ``tests/test_hardening2.py``
holds the series). Beyond it a concrete φ warns once."""


class TrustedRangeWarning(UserWarning):
    """A parameter beyond the range where an approximation of the theory is trusted."""


# Each domain is (predicate(x, xp), text); xp is numpy for concrete values (so that a check
# made while tracing stays a compile-time check) and jax.numpy for traced ones.
_RESTITUTION = (lambda x, xp: (x > 0) & (x <= 1), "in (0, 1]")
_POSITIVE = (lambda x, xp: (x > 0) & xp.isfinite(x), "finite and > 0")
_NON_NEGATIVE = (lambda x, xp: (x >= 0) & xp.isfinite(x), "finite and >= 0")
RATIO_MAX = 1e6
"""Largest size or mass ratio (and its inverse the smallest), and largest λ, of the trusted
range (see the module docstring)."""
_RATIO = (
    lambda x, xp: (x >= 1 / RATIO_MAX) & (x <= RATIO_MAX),
    f"in [{1 / RATIO_MAX:g}, {RATIO_MAX:g}] (the range where the theory is trusted)",
)

DOMAINS = {
    "alpha": _RESTITUTION,
    "alpha0": _RESTITUTION,
    "size_ratio": _RATIO,
    "mass_ratio": _RATIO,
    "phi": (
        lambda x, xp: (x >= 0) & (x < PHI_MAX),
        f"in [0, {PHI_MAX:.4f}) (close packing pi/(2 sqrt 3))",
    ),
    "lam": (
        lambda x, xp: (x >= 0) & (x <= RATIO_MAX),
        f"in [0, {RATIO_MAX:g}] (the range where the theory is trusted)",
    ),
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
        if os.environ.get("EQX_ON_ERROR") == "nan":  # elementwise: one bad point stays one
            return jnp.where(ok(value, jnp), value, jnp.nan)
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
    """Return ``p`` with ``alpha0`` resolved (:meth:`Params.resolved`) and every field
    checked (see :func:`check`)."""
    values = {f: getattr(p, f) for f in DOMAINS if hasattr(p, f)}
    for f, v in values.items():  # a list is not an array: the theory's arithmetic would fail
        if isinstance(v, (list, tuple)):
            raise ValueError(
                f"{f} must be a number or an array, got a {type(v).__name__}: write "
                f"np.array({list(v)!r})"[:200]
            )
    # an unset alpha0 takes the checked alpha: a bad alpha is reported as alpha
    p = p.replace(**{f: check(f, v) for f, v in values.items() if v is not None}).resolved()
    _warn_chi(p.phi)
    return p


_inside = contextvars.ContextVar("jaxgran_checked", default=False)
_warned_float32: list[bool] = []
_warned_chi: list[bool] = []


def chi_range_message(phi):
    """The one line said when φ = ``phi`` lies beyond :data:`PHI_CHI`."""
    return (
        f"phi = {phi:.4g} (n sigma^2 = {4 * phi / math.pi:.4g}) is beyond chi's trusted range "
        f"n sigma^2 <= {N_SIGMA2_CHI:g}: Henderson's chi (Eq. 4.11) puts p* more than 0.1% "
        "above the Clisby-McCoy virial series there (+0.13% at 0.5, +0.33% at 0.6)"
    )


def _warn_chi(phi):
    """Warn once per process if a concrete ``phi`` exceeds :data:`PHI_CHI`."""
    if _warned_chi or _is_traced(phi):
        return
    arr = np.asarray(phi)
    if not np.issubdtype(arr.dtype, np.number) or arr.size == 0:
        return
    worst = float(np.max(arr))
    if worst > PHI_CHI:
        _warned_chi.append(True)
        warnings.warn(chi_range_message(worst), TrustedRangeWarning, stacklevel=4)


def _warn_float32():
    if not jax.config.jax_enable_x64 and not _warned_float32:
        _warned_float32.append(True)
        warnings.warn(
            "jaxgran runs in float32 (relative accuracy ~1e-4): enable float64 with "
            'jax.config.update("jax_enable_x64", True) before any computation',
            stacklevel=3,
        )


@contextlib.contextmanager
def unchecked():
    """Theory calls made or traced inside skip their checks: for a caller that has checked
    its concrete inputs (:func:`check_params`) and computes only in-domain values from them.
    A program traced here holds no run-time check, so JAX's persistent compilation cache
    can keep it (JAX stores no program with host callbacks, which ``error_if`` is)."""
    token = _inside.set(True)
    try:
        yield
    finally:
        _inside.reset(token)


_P = ParamSpec("_P")
_R = TypeVar("_R")


@overload
def checked(
    fn: Callable[_P, _R], *, compiled: bool = False, static_argnames: tuple[str, ...] = ()
) -> Callable[_P, _R]: ...
@overload
def checked(
    fn: None = None, *, compiled: bool = False, static_argnames: tuple[str, ...] = ()
) -> Callable[[Callable[_P, _R]], Callable[_P, _R]]: ...
def checked(fn=None, *, compiled: bool = False, static_argnames: tuple[str, ...] = ()):
    """Decorator: check the arguments of ``fn`` that are a :class:`Params` or have a name
    listed in ``DOMAINS`` (``None`` means "use the steady-state value" and is skipped).

    ``compiled=True`` runs ``fn`` through ``jax.jit`` (``static_argnames`` static) after the
    check: for the functions whose cost is tracing (root solves, the converged theory) a
    plain call, ``vmap`` or ``grad`` then compiles once per shape and is fast after that.
    Concrete values are still checked before the compiled call, so they raise ``ValueError``.
    """
    if fn is None:
        return functools.partial(checked, compiled=compiled, static_argnames=static_argnames)
    sig = inspect.signature(fn)
    body = jax.jit(fn, static_argnames=static_argnames) if compiled else fn

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if _inside.get():
            return fn(*args, **kwargs)
        _warn_float32()
        bound = sig.bind(*args, **kwargs)
        token = _inside.set(True)
        try:
            for name, value in bound.arguments.items():
                if isinstance(value, Params):
                    bound.arguments[name] = check_params(value)
                elif name in DOMAINS and value is not None:
                    bound.arguments[name] = check(name, value)
                    if name == "phi":
                        _warn_chi(value)
            return body(*bound.args, **bound.kwargs)
        finally:
            _inside.reset(token)

    wrapper.compiled = body if compiled else None  # type: ignore[attr-defined]
    return wrapper
