"""The engine contract: what an engine of a simulator provides (:class:`Engine`), the engines
there are (:data:`ENGINES`, from which the CLI's ``--engine`` choices, the error messages and
the defaults derive) and the one rule that picks an engine where a call names none
(:func:`default_engine`).

An engine of the simulator ``jaxgran.sim.<simulator>`` is its module ``<name>_engine``,
imported on first use (so that numba is imported only when asked for). Every engine of a
simulator advances the same state; what they promise each other (the same events, the same
step) is the simulator's, stated in its package docstring and tested there."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import jax


@runtime_checkable
class Engine(Protocol):
    """What an engine module provides (a module satisfies it structurally).

    ``advance(state, config, n)``: ``n`` ticks (steps, sampling intervals) of a state with
    any leading batch axes, a new state (the one given is never modified);
    ``chunked(config)``: ``advance(state, n)`` for the driver, which passes it the state that
    the call before returned (an engine may keep host arrays between chunks)."""

    def advance(self, s: Any, config: Any, n: int, /) -> Any: ...

    def chunked(self, config: Any, /) -> Callable[[Any, int], Any]: ...


@dataclass(frozen=True)
class EngineKind:
    """An entry of :data:`ENGINES`: ``name``, what it is (``summary``), the JAX backends it is
    the default on (``backends``; None: every backend, after the engines listed before it),
    said in words by ``default_on``, and whether it runs traced states (``jit``, ``vmap``)."""

    name: str
    summary: str
    backends: tuple[str, ...] | None
    default_on: str
    traceable: bool

    def load(self, simulator: str) -> Engine:
        """The module ``jaxgran.sim.<simulator>.<name>_engine``."""
        return importlib.import_module(f"{__package__}.{simulator}.{self.name}_engine")


ENGINES: dict[str, EngineKind] = {
    e.name: e
    for e in (
        EngineKind("numba", "compiled, replicas in parallel threads", ("cpu",), "a CPU", False),
        EngineKind("jax", "vmap lockstep", None, "an accelerator", True),
    )
}
"""Every engine, in the order :func:`default_engine` tries them."""


def either(names: Iterable[str]) -> str:
    """``'numba' or 'jax'``: the engines ``names`` as an error message lists them."""
    quoted = [repr(n) for n in names]
    return " or ".join(quoted) if len(quoted) < 3 else ", ".join(quoted[:-1]) + " or " + quoted[-1]


def traced(s) -> bool:
    """Whether any leaf of ``s`` is being traced (under ``jit``, ``vmap``, …)."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(s))


def able(only: Iterable[str] | None = None, traced: bool = False) -> tuple[str, ...]:
    """The engines of :data:`ENGINES` (in order) that can run a call: those in ``only`` (None:
    all), and of those the traceable ones if the state is ``traced``."""
    names = ENGINES if only is None else set(only)
    return tuple(n for n, e in ENGINES.items() if n in names and (e.traceable or not traced))


def default_engine(only: Iterable[str] | None = None, traced: bool = False) -> str:
    """The engine a call gets unless it names one, the one rule: of the engines :func:`able`
    to run it, the first whose ``backends`` hold this machine's JAX backend (the compiled loop
    on a CPU, JAX's lockstep loop on an accelerator, where the numba loops cannot use it),
    else the first of them (e.g. numba for gravity, which only it runs)."""
    names = able(only, traced)
    if not names:
        raise ValueError(f"no engine can run a traced state here (only {either(only or ())})")
    backend = jax.default_backend()
    on = [n for n in names if (b := ENGINES[n].backends) is None or backend in b]
    return (on or names)[0]


def check_engine(engine: str | None, only: Iterable[str] | None = None, traced: bool = False,
                 why: str = "this run") -> str:  # fmt: skip
    """``engine`` or, if None, :func:`default_engine`; ``ValueError`` if it is not one of
    :data:`ENGINES`, or not one able to run the call (``only``, ``traced``: :func:`able`), the
    message saying ``why``."""
    if engine is None:
        return default_engine(only, traced)
    if engine not in ENGINES:
        raise ValueError(f"engine must be {either(ENGINES)}, got {engine!r}")
    names = able(only, traced)
    if engine not in names:
        why = "a traced state" if only is None or engine in only else why
        raise ValueError(f"{why} needs engine={either(names)}, got {engine!r}")
    return engine


def engine_module(simulator: str, engine: str | None, only=None, traced=False,
                  why=None) -> Engine:  # fmt: skip
    """The engine ``engine`` (None: :func:`default_engine`; the rest as :func:`check_engine`)
    of ``jaxgran.sim.<simulator>``, imported on first use (numba only when asked for)."""
    return ENGINES[check_engine(engine, only, traced, why or "this run")].load(simulator)
