"""How the numba engines see a state: one namedtuple of arrays per replica, whose fields are
generated from the state's dataclasses (:func:`leaves`), so that no engine keeps a list of
them in sync by hand, and a compiled :func:`row` that takes one replica's views of a batch.

numba compiles attribute names into indices and keeps them in its cache, which it checks
against the engine's source file only: a change of the state's fields recompiles once the
namedtuple's types change (a new field, another dtype or rank), and the engines' caches
should be cleared (``__pycache__/*.nb[ic]`` beside ``numba_engine.py``, and the MD's
``numba_events.py``) after any other change, e.g. two fields of the same kind swapped."""

from __future__ import annotations

import dataclasses
import os
import typing

import numba

INLINE = os.environ.get("JAXGRAN_NUMBA_INLINE", "always")
"""numba's ``inline`` option for the engines' small functions, from the environment variable
``JAXGRAN_NUMBA_INLINE``: ``"always"`` (the default: the pieces of an MD event make one loop,
which runs a little faster) or ``"never"`` (the same arithmetic, each piece a call that LLVM
may inline, compiled in a fraction of the time: the test suite's build, in a numba cache of its
own, as numba's cache does not tell the two apart; timings in benchmarks/README.md)."""
if INLINE not in ("always", "never"):
    raise ValueError(f"JAXGRAN_NUMBA_INLINE must be 'always' or 'never', got {INLINE!r}")


def leaves(cls, parts=None, prefix=None) -> dict[str, tuple[str, ...]]:
    """``{name: path}`` of the array leaves of the dataclass ``cls``, in field order, through
    its dataclass fields (the top-level ``parts`` only, if given): a leaf is named by its
    field, after ``prefix[part]`` if it is inside the part ``part``. ``ValueError`` if two
    leaves would share a name."""
    prefix = prefix or {}
    out: dict[str, tuple[str, ...]] = {}

    def walk(kind, path):
        hints = typing.get_type_hints(kind)
        for f in dataclasses.fields(kind):
            here = path + (f.name,)
            if not path and parts is not None and f.name not in parts:
                continue
            if dataclasses.is_dataclass(hints[f.name]):
                walk(hints[f.name], here)
                continue
            name = prefix.get(path[0], "") + f.name if path else f.name
            if name in out:
                raise ValueError(f"{'.'.join(here)} and {'.'.join(out[name])} are both {name}")
            out[name] = here

    walk(cls, ())
    return out


def field(s, path):
    """The leaf at ``path`` (a tuple of field names) of the pytree of dataclasses ``s``."""
    for part in path:
        s = getattr(s, part)
    return s


def row(cls):
    """A compiled, inlined ``row(batch, r)``: the ``cls`` (a namedtuple class, made in the
    engine's module, as numba's cache finds it by its module and name) whose fields
    are those of the ``cls`` ``batch`` at index ``r`` of their leading axis (views), for a
    ``prange`` over replicas. Generated from ``cls._fields``, as numba builds no tuple of
    arrays of several kinds in a loop."""
    args = ", ".join(f"batch.{f}[r]" for f in cls._fields)
    scope = {"cls": cls}
    exec(f"def row(batch, r):\n    return cls({args})\n", scope)
    return numba.njit(inline="always")(scope["row"])
