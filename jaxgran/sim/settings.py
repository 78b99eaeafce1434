"""The settings of a simulator run: :class:`RunSettings`, shared by every simulator, and the
field helpers from which a simulator's own options (``jaxgran.sim.dsmc.Options``,
``jaxgran.sim.md.Options``), the command line, the checkpoint header and the figure protocols
are built.

Each field says in its metadata what the command line and the checkpoints need: ``help`` (the
option's help text, its default added), ``flag`` (default ``--name-with-dashes``), ``old`` (a
deprecated name, still accepted with a :class:`DeprecationWarning`), ``cli`` (False: no
command-line option), ``header`` (False: not in the checkpoint header, which a resume
compares), ``null`` (the header may hold null), ``stored`` (the value as the header keeps it).
Lengths of time are in mean free times τ.
"""

from __future__ import annotations

import inspect
import math
import operator
import warnings
from collections.abc import Mapping
from dataclasses import MISSING, Field, dataclass, field, fields
from typing import Any

import numpy as np


def setting(default: Any, help: str, *, flag: str | None = None, old: str | None = None,
            cli: bool = True, header: bool = True, null: bool = False,
            metavar: str | None = None, stored: Any = None) -> Any:  # fmt: skip
    """A dataclass field with the metadata of the module docstring (``stored``: the value as the
    header keeps it, a function of the field's value)."""
    meta = dict(help=help, flag=flag, old=old, cli=cli, header=header, null=null,
                metavar=metavar, stored=stored)  # fmt: skip
    return field(default=default, metadata=meta)


def flag(f: Field) -> str:
    """The command-line option of field ``f``: ``--name-with-dashes`` unless it says another."""
    return f.metadata.get("flag") or "--" + f.name.replace("_", "-")


def _number(name: str, value: Any, *, low: float, closed: bool, valid: str) -> float:
    """``value`` as a float, ``ValueError`` naming ``name`` and ``valid`` unless ``value`` is a
    number (not a bool) ≥ ``low`` (> ``low`` unless ``closed``), NaN refused."""
    ok = not isinstance(value, (bool, np.bool_, str))
    try:
        ok = ok and float(value) == value  # also NumPy and JAX scalars
    except (TypeError, ValueError):
        ok = False
    x = float(value) if ok else math.nan
    if not (x >= low if closed else x > low):
        raise ValueError(f"{name} must be {valid}, got {value!r}"[:200])
    return x


def _integer(name: str, value: Any, low: int, high: int | None, valid: str) -> int:
    try:
        x = operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be {valid}, got {value!r}"[:200]) from None
    if x < low or (high is not None and x >= high):
        raise ValueError(f"{name} must be {valid}, got {value!r}"[:200])
    return x


@dataclass(frozen=True)
class RunSettings:
    """What every simulator run is asked, whatever the simulator.

    | field | meaning | valid |
    |---|---|---|
    | ``replicas`` | independent replicas per parameter point | integer ≥ 1 |
    | ``key`` | the random seed (``--seed``) | integer in [0, 2^32) |
    | ``equilibration`` | τ run and discarded before the observables start | ≥ 0 |
    | ``duration`` | τ measured after the equilibration (was ``collision_times``) | > 0 |
    | ``chunk`` | τ per chunk, a checkpoint after each (was ``chunk_collisions``) | > 0 |
    | ``max_lag`` | the longest MSD lag in τ (None: a fraction of the run) | in (0, duration] |
    | ``lags`` | a lag grid in ticks (None: log-spaced to ``max_lag``) | rising from ≥ 1 |
    | ``engine`` | "numba" or "jax" (None: :func:`~jaxgran.sim.engines.default_engine`) | |
    | ``checkpoint`` | a file written after every chunk and on Ctrl-C | |
    | ``resume`` | a checkpoint to continue from (its options; ``duration`` may change) | |
    | ``progress`` | a progress line on stderr | |

    ``ValueError`` naming the field and its valid range for a value outside it (the engine,
    the lag grid and ``max_lag`` ≤ ``duration`` are checked by the run, which knows the
    simulator and its ticks, after the run's length).
    """

    replicas: int = setting(1, "independent replicas")
    key: int = setting(0, "random seed in [0, 2^32)", flag="--seed", metavar="SEED")
    equilibration: float = setting(20.0, "discarded mean free times")
    duration: float = setting(200.0, "measured run length in mean free times",
                              old="collision_times")  # fmt: skip
    chunk: float = setting(10.0, "mean free times per chunk (a checkpoint after each)",
                           old="chunk_collisions")  # fmt: skip
    max_lag: float | None = setting(None, "the longest MSD lag in mean free times (default: "
                                    "a fraction of the run)", header=False)  # fmt: skip
    lags: tuple | None = setting(None, "the lag grid in ticks", cli=False)
    engine: str | None = setting(None, "the engine", cli=False)  # the CLI's comes from the registry
    checkpoint: str | None = setting(None, "save the state after every chunk", metavar="FILE",
                                     header=False)  # fmt: skip
    resume: str | None = setting(
        None, "continue from a checkpoint, with its options (only --duration may change; it "
        "keeps saving to FILE unless --checkpoint says otherwise)", metavar="FILE", header=False,
    )  # fmt: skip
    progress: bool = setting(False, "a progress line on stderr", cli=False, header=False)

    def __post_init__(self):
        put = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        put("replicas", _integer("replicas", self.replicas, 1, None, "an integer >= 1"))
        put("key", _integer("key", self.key, 0, 2**32, "an integer in [0, 2^32)"))
        put("equilibration", _number("equilibration", self.equilibration, low=0.0, closed=True,
                                     valid="a number of mean free times >= 0"))  # fmt: skip
        put("duration", _number("duration", self.duration, low=0.0, closed=False,
                                valid="a number of mean free times > 0"))  # fmt: skip
        put("chunk", _number("chunk", self.chunk, low=0.0, closed=False,
                             valid="a number of mean free times > 0"))  # fmt: skip
        if self.max_lag is not None:  # ≤ duration: the run checks it, after the run's length
            valid = f"in (0, duration={self.duration:g}] mean free times"
            put("max_lag", _number("max_lag", self.max_lag, low=0.0, closed=False, valid=valid))
        if self.lags is not None and not isinstance(self.lags, tuple):
            try:
                put("lags", tuple(self.lags))
            except TypeError:
                text = f"lags must be a sequence of integers, got {self.lags!r}"
                raise ValueError(text[:200]) from None


def aliases(*classes: type) -> dict[str, str]:
    """Deprecated field names of the dataclasses ``classes`` → the fields' names."""
    return {f.metadata["old"]: f.name for c in classes for f in fields(c) if f.metadata.get("old")}


def renamed(kwargs: Mapping[str, Any], *classes: type, stacklevel: int = 3) -> dict[str, Any]:
    """``kwargs`` with the deprecated names of ``classes``' fields replaced by the new ones,
    each with a :class:`DeprecationWarning`; ``TypeError`` if both names are given."""
    old = aliases(*classes)
    out = dict(kwargs)
    for name in [k for k in kwargs if k in old]:
        new = old[name]
        if new in kwargs:
            raise TypeError(f"{name} is the deprecated name of {new}: give {new} only")
        warnings.warn(f"{name} is deprecated: use {new}", DeprecationWarning, stacklevel)
        out[new] = out.pop(name)
    return out


def split(kwargs: Mapping[str, Any], *classes: type, where: str = "run") -> list:
    """Instances of the dataclasses ``classes`` from ``kwargs`` (each key to the first class
    with that field, deprecated names as :func:`renamed`); ``TypeError`` for a key none has."""
    kwargs = renamed(kwargs, *classes, stacklevel=4)
    names = [{f.name for f in fields(c)} for c in classes]
    unknown = sorted(set(kwargs) - set().union(*names))
    if unknown:
        raise TypeError(f"{where}() got an unexpected keyword argument {unknown[0]!r}")
    taken: set = set()
    out = []
    for cls, own in zip(classes, names):
        mine = own - taken
        out.append(cls(**{k: v for k, v in kwargs.items() if k in mine}))
        taken |= own
    return out


def defaults(*classes: type) -> dict[str, Any]:
    """Every field of ``classes`` → its default."""
    return {f.name: f.default for c in classes for f in fields(c) if f.default is not MISSING}


_JSON = {"int": (int,), "float": (int, float), "bool": (bool,), "str": (str,), "tuple": (list,)}


def header_types(*classes: type) -> dict[str, tuple]:
    """The checkpoint header's options of ``classes`` (fields with ``header``) → the JSON types
    a header must hold them with (from the fields' annotations; null only with ``null``)."""
    out = {}
    for c in classes:
        for f in fields(c):
            if f.metadata.get("header", True):
                base = str(f.type).split(" | ")[0]
                out[f.name] = _JSON[base] + ((type(None),) if f.metadata.get("null") else ())
    return out


def header_options(*instances: Any) -> dict[str, Any]:
    """The header's options of dataclass ``instances`` (fields with ``header``), as JSON."""
    out = {}
    for x in instances:
        for f in fields(x):
            if f.metadata.get("header", True):
                value = getattr(x, f.name)
                value = f.metadata["stored"](value) if f.metadata.get("stored") else value
                out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


def signature(*classes: type, returns: Any = inspect.Signature.empty) -> inspect.Signature:
    """The signature ``(p, *, <every field of classes>)`` of a simulator's ``run``, its keyword
    arguments with the fields' defaults and annotations (what ``help`` and the campaigns'
    option lists read)."""
    kw = inspect.Parameter.KEYWORD_ONLY
    params = [inspect.Parameter("p", inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation="Params")]
    seen = {"p"}
    for c in classes:
        for f in fields(c):
            if f.name not in seen:
                seen.add(f.name)
                params.append(inspect.Parameter(f.name, kw, default=f.default, annotation=f.type))
    return inspect.Signature(params, return_annotation=returns)
