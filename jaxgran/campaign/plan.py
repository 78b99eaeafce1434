"""A campaign's plan (TOML or a dict) checked and expanded into tasks, one per grid point.

Why one task per point, not per block of replicas: a point's replicas run in one call, in
parallel threads of the numba engine, and its D0* error bar is the standard error over their
tracer groups, from one state. Blocks of replicas would need their observables merged across
tasks, and a task would no longer be the ``jg.dsmc.run`` / ``jg.md.run`` call a user can
repeat by hand with the task's seed.
"""

from __future__ import annotations

import hashlib
import inspect
import itertools
import json
import math
import os
import sys
import warnings
from dataclasses import dataclass

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10
    import tomli as tomllib

from ..params import FIELDS, Params

RESULTS_VERSION = 2  # 2: b2 ± b2_err from the tracers' moments over every sample (MD, DSMC)
"""Bump when a jaxgran change alters what a run returns at the same options and seed: every
task's content hash changes with it, so a store never serves results of an older version."""

METHODS = ("dsmc", "md")
KEYS = ("method", "seed", "checkpoint", "fixed", "grid")
REQUIRED = ("alpha", "density")
# set by the campaign itself: the seed (derived per task), checkpoints, progress
_CAMPAIGN_SET = ("key", "progress", "checkpoint", "resume", "lags")
# the run options whose default is None, and the type of the value a plan may give them
_NONE_DEFAULTS = {"alpha0": float, "max_lag": float, "engine": str}
_PARAMS = tuple(f for f in FIELDS if f not in ("phi", "gstar"))  # φ from density; no gravity


@dataclass(frozen=True)
class Plan:
    """A checked plan: ``method``, base ``seed``, ``fixed`` options and ``grid`` axes (option →
    tuple of values, in the plan's order), canonical option names (underscores); ``checkpoint``:
    whether tasks save their state as they go (default: for MD only)."""

    method: str
    seed: int
    fixed: dict
    grid: dict
    checkpoint: bool

    def to_dict(self) -> dict:
        grid = {k: list(v) for k, v in self.grid.items()}
        return dict(method=self.method, seed=self.seed, checkpoint=self.checkpoint,
                    fixed=dict(self.fixed), grid=grid)  # fmt: skip


@dataclass(frozen=True)
class Task:
    """One point of a plan: its ``index`` on the grid, the grid coordinates ``point``, every
    option of the run (``options``: defaults filled in), the derived ``seed`` and ``key``, the
    content hash that names its result file."""

    method: str
    index: tuple
    point: dict
    options: dict
    seed: int
    key: str
    checkpoint: bool
    results_version: int


def options(method) -> dict:
    """The options of ``method`` → their defaults (:data:`REQUIRED` ones: None): the Params
    fields but φ (given as ``density``, n σ², as on the command line) and g*, and the keyword
    arguments of ``jg.<method>.run`` but those the campaign sets."""
    from importlib import import_module

    run = import_module(f"jaxgran.sim.{method}").run
    defaults = {f: getattr(Params(), f) for f in _PARAMS}
    defaults.update(density=None, alpha=None)
    for name, parameter in inspect.signature(run).parameters.items():
        if parameter.kind is parameter.KEYWORD_ONLY and name not in _CAMPAIGN_SET:
            defaults[name] = parameter.default
    return defaults


def read(source) -> Plan:
    """The :class:`Plan` of ``source``: a Plan, a dict, a TOML text or the path of a TOML file.
    ``ValueError`` naming the field for anything that is not a valid plan."""
    if isinstance(source, Plan):
        return source
    if isinstance(source, (str, os.PathLike)) and os.path.exists(source):
        with open(source, "rb") as fh:
            try:
                source = tomllib.load(fh)
            except tomllib.TOMLDecodeError as err:
                raise ValueError(f"plan {os.fspath(source)!r}: {err}") from None
    elif isinstance(source, str):
        if source.endswith(".toml") and "\n" not in source:
            raise ValueError(f"plan {source!r}: no such file")
        source = tomllib.loads(source)
    if not isinstance(source, dict):
        raise ValueError(f"a plan is a dict or TOML, got {type(source).__name__}")
    return _checked(source)


def _checked(raw) -> Plan:
    unknown = sorted(set(raw) - set(KEYS))
    if unknown:
        raise ValueError(f"plan: unknown key {unknown[0]!r} (a plan has {', '.join(KEYS)})")
    method = raw.get("method")
    if method not in METHODS:
        raise ValueError(
            f"method: unknown method {method!r} (a campaign runs {' or '.join(METHODS)}; the "
            "theory over a grid is jg.sweep)"
        )
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
        raise ValueError(f"seed: the base seed must be an integer in [0, 2^32), got {seed!r}")
    checkpoint = raw.get("checkpoint", method == "md")
    if not isinstance(checkpoint, bool):
        raise ValueError(f"checkpoint: must be true or false, got {checkpoint!r}")
    allowed = options(method)
    fixed = {n: _value("fixed", n, v, allowed) for n, v in _names("fixed", raw, allowed).items()}
    grid = {n: _axis(n, v, allowed) for n, v in _names("grid", raw, allowed).items()}
    both = sorted(set(fixed) & set(grid))
    if both:
        raise ValueError(f"grid.{both[0]}: the option is also fixed")
    missing = [n for n in REQUIRED if n not in fixed and n not in grid]
    if missing:
        raise ValueError(f"fixed.{missing[0]}: required (in [fixed] or [grid])")
    plan = Plan(method, seed, fixed, grid, checkpoint)
    for task in _points(plan):
        _check_point(task)
    return plan


def _names(table, raw, allowed) -> dict:
    """The table ``raw[table]`` with canonical option names; unknown or repeated ones refused."""
    given = raw.get(table, {})
    if not isinstance(given, dict):
        raise ValueError(f"{table}: must be a table of options, got {given!r}")
    out = {}
    renamed = _aliases(raw["method"])
    for name, value in given.items():
        canonical = name.replace("-", "_")
        if canonical in renamed:
            new = renamed[canonical]  # named as the plan spells its keys (dashes or not)
            shown = new.replace("_", "-") if "-" in name else new
            warnings.warn(f"{table}.{name} is deprecated: use {table}.{shown}",
                          DeprecationWarning, stacklevel=2)  # fmt: skip
            canonical = new
        if canonical == "seed":
            raise ValueError(f"{table}.seed: the seed is the plan's (top-level seed = N); each "
                             "task's seed is derived from it and the point")  # fmt: skip
        if canonical not in allowed:
            raise ValueError(f"{table}.{name}: unknown option of {raw['method']} "
                             f"(options: {', '.join(sorted(allowed))})")  # fmt: skip
        if canonical in out:
            raise ValueError(f"{table}.{name}: given twice")
        out[canonical] = value
    return out


def _aliases(method) -> dict:
    """The deprecated option names of ``method``'s run → their names."""
    from importlib import import_module

    from ..sim.settings import RunSettings, aliases

    return aliases(RunSettings, import_module(f"jaxgran.sim.{method}").Options)


def _axis(name, values, allowed) -> tuple:
    """A grid axis: a list, or ``"LO:HI:N"`` (N evenly spaced values from LO to HI)."""
    if isinstance(values, str):
        try:
            lo, hi, n = values.split(":")
            values = np.linspace(float(lo), float(hi), int(n)).tolist()
        except ValueError:
            raise ValueError(f"grid.{name}: expected a list or 'LO:HI:N', got {values!r}") from None
    if not isinstance(values, list):
        raise ValueError(f"grid.{name}: expected a list or 'LO:HI:N', got {values!r}")
    if not values:
        raise ValueError(f"grid.{name}: the axis is empty")
    out = tuple(_value("grid", name, v, allowed) for v in values)
    if len(set(out)) != len(out):
        raise ValueError(f"grid.{name}: repeated values {list(values)}")
    return out


def _value(table, name, value, allowed):
    """``value`` as the type of the option (int, float, bool, or a string for the engine)."""
    default = allowed[name]
    kind = _NONE_DEFAULTS.get(name, float) if default is None else type(default)
    where = f"{table}.{name}"
    if kind is bool and isinstance(value, bool):
        return value
    if kind is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if kind is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        if not math.isfinite(value):
            raise ValueError(f"{where}: must be finite, got {value!r}")
        return float(value)
    if kind is str and name == "engine":
        from ..sim.driver import ENGINES

        if value in ENGINES:
            return value
        raise ValueError(f"{where}: must be one of {', '.join(ENGINES)}, got {value!r}")
    raise ValueError(f"{where}: expected {kind.__name__}, got {value!r}")


def _check_point(task):
    """The point's parameters against the theory's domain and its run's options as the
    simulator checks them (sizes, run length, lag grid, kick, …; not the memory, which is the
    workers'), before anything
    runs: ``jg.<method>.run`` under :func:`jaxgran.sim.driver.checking`, which stops it once
    its config is built."""
    from importlib import import_module

    import jax

    from ..checks import check, check_params
    from ..sim import driver

    module = import_module(f"jaxgran.sim.{task.method}")
    try:
        with jax.enable_x64(True):  # the tasks run in float64, as the command line does
            check("n_sigma2", task.options["density"])
            p = check_params(params(task.options))
            with driver.checking():
                module.run(p, key=task.seed, **run_options(task.options))
    except driver.Checked:
        return
    except ValueError as err:
        where = ", ".join(f"{k}={v!r}" for k, v in task.point.items()) or "the fixed options"
        raise ValueError(f"at {where}: {err}") from None


def params(opts) -> Params:
    """The Params of a task's options (φ from the density), as ``jaxgran dsmc`` builds them."""
    from ..gas import solid_fraction

    fields = {f: opts[f] for f in _PARAMS}
    return Params(**fields, phi=float(solid_fraction(opts["density"]))).resolved()


def run_options(opts) -> dict:
    """The keyword arguments of ``jg.<method>.run`` in a task's options."""
    return {k: v for k, v in opts.items() if k not in _PARAMS and k != "density"}


def tasks(plan, results_version=None) -> list[Task]:
    """The tasks of ``plan`` (a :class:`Plan` or what :func:`read` takes), in grid order
    (C order over the axes as the plan lists them)."""
    return list(_points(read(plan), results_version))


def _points(plan: Plan, results_version=None):
    version = RESULTS_VERSION if results_version is None else results_version
    defaults = options(plan.method)
    axes = list(plan.grid)
    for index in itertools.product(*(range(len(v)) for v in plan.grid.values())):
        point = {a: plan.grid[a][i] for a, i in zip(axes, index)}
        opts = {**defaults, **plan.fixed, **point}
        seed = derive_seed(plan.seed, plan.method, opts)
        key = content_hash(plan.method, opts, seed, version)
        yield Task(plan.method, index, point, opts, seed, key, plan.checkpoint, version)


def canonical(obj) -> str:
    """The JSON text that hashes name: sorted keys, no spaces, floats as their exact repr."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def derive_seed(base, method, opts) -> int:
    """A task's seed in [0, 2^32): NumPy's ``SeedSequence`` of the base seed and the SHA-256
    words of (method, every option of the point). It depends on nothing else (not on the
    grid it sits in, nor on workers or order), so the same point in two plans with the same
    base seed is the same run."""
    digest = hashlib.sha256(canonical(dict(method=method, options=opts)).encode()).digest()
    words = np.frombuffer(digest, dtype="<u4").tolist()
    return int(np.random.SeedSequence([base, *words]).generate_state(1, np.uint32)[0])


def content_hash(method, opts, seed, results_version) -> str:
    """The name of a task's result: 24 hex digits of SHA-256 over (method, options, seed,
    results version)."""
    text = canonical(dict(method=method, options=opts, seed=seed, results=results_version))
    return hashlib.sha256(text.encode()).hexdigest()[:24]
