"""Checkpoints: a NumPy ``.npz`` archive, loaded with ``allow_pickle=False`` so that no file can
run code, holding the state's leaves as arrays and a JSON ``header`` with the format version, the
simulator, every physical and static option of the run (the parameters, sizes, seed, engine,
lag grid), the ticks done and the package versions. A resume takes its options from the
header; a run whose options differ is refused, except ``collision_times``, which may be
changed (extended, or shortened down to what is done) while the lag grid stays the saved one.
Both engines of a simulator share its state, so a checkpoint holds the same leaves whichever
wrote it; the header's ``engine`` still has to match (a resume must equal the uninterrupted run,
and the engines draw their random numbers differently)."""

from __future__ import annotations

import importlib.metadata
import json
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .._io import atomic
from ..params import FIELDS

FORMAT = 3  # 2: states of named sub-pytrees (jaxgran.sim); 3: the MD's radial profiles


def _versions():
    out = {}
    for package in ("jaxgran", "jax", "numba"):
        try:
            out[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            out[package] = None
    return out


def run_header(simulator, p, **options):
    """The JSON header of a run's checkpoints: simulator, parameters (lists, one entry per
    point) and options; what a resume compares."""
    params = {f: np.ravel(getattr(p, f)).astype(float).tolist() for f in FIELDS}
    options = {k: list(v) if isinstance(v, tuple) else v for k, v in options.items()}
    return dict(format=FORMAT, simulator=simulator, params=params, options=options)


def save(path, state, done, header):
    """Write ``state`` (``done`` ticks into the run of ``header``) to ``path``, atomically."""
    leaves = [np.asarray(x) for x in jax.tree_util.tree_leaves(jax.device_get(state))]
    meta = dict(header or {}, done=int(done), leaves=len(leaves), versions=_versions())
    arrays = {f"leaf{i}": x for i, x in enumerate(leaves)}
    with atomic(path, "wb") as fh:
        np.savez(fh, header=np.array(json.dumps(meta)), **arrays)


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint read back: its ``path``, JSON ``header``, ticks ``done`` and leaves."""

    path: str
    header: dict
    done: int
    leaves: tuple

    @property
    def options(self) -> dict:
        return self.header["options"]

    def state(self, template):
        """The saved state with the structure of ``template`` (a state or its shapes);
        ``ValueError`` if the leaves do not fit it."""
        want = jax.tree_util.tree_leaves(template)
        if len(want) != len(self.leaves):
            raise ValueError(f"{self.path}: the checkpoint does not hold this run's state")
        for i, (w, x) in enumerate(zip(want, self.leaves)):
            if tuple(w.shape) != x.shape or np.dtype(w.dtype) != x.dtype:
                raise ValueError(
                    f"{self.path}: array {i} of the checkpoint is {x.dtype}{list(x.shape)}, "
                    f"this run's state needs {np.dtype(w.dtype)}{list(w.shape)}"
                )
        treedef = jax.tree_util.tree_structure(template)
        return jax.tree_util.tree_unflatten(treedef, [jnp.asarray(x) for x in self.leaves])

    def check(self, header):
        """Refuse a run whose ``header`` differs from the saved one (other than in
        ``collision_times``), naming the option and both values."""
        for group in ("params", "options"):
            saved, asked = self.header[group], header[group]
            for name in sorted(set(saved) | set(asked)):
                if name == "collision_times":
                    continue
                a, b = saved.get(name), asked.get(name)
                if a != b:
                    raise ValueError(
                        f"{self.path} was made with {name}={_show(a)}, not {_show(b)}: resume "
                        "with the checkpoint's options (only collision_times may change)"
                    )


def _show(value):
    return value[0] if isinstance(value, list) and len(value) == 1 else value


def load(path, simulator) -> Checkpoint:
    """Read a checkpoint written by :func:`save` for ``simulator`` ("dsmc" or
    "md"). Never unpickles; anything that is not such a checkpoint raises ``ValueError``."""
    path = str(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            header = json.loads(str(archive["header"]))
            leaves = tuple(archive[f"leaf{i}"] for i in range(int(header["leaves"])))
    except FileNotFoundError:
        raise ValueError(f"checkpoint {path!r} does not exist") from None
    except IsADirectoryError:
        raise ValueError(f"checkpoint {path!r} is a directory") from None
    except Exception as err:  # a pickle, a truncated archive, a foreign .npz, bad JSON, …
        reason = f"{type(err).__name__}: {err}".splitlines()[0][:200]
        if "pickle" in reason:  # numpy's advice to load it unsafely is not for us to give
            reason = "it holds pickled data, which jaxgran never loads"
        raise ValueError(f"{path!r} is not a readable jaxgran checkpoint ({reason})") from None
    if not isinstance(header, dict) or "format" not in header:
        raise ValueError(f"{path!r} is not a jaxgran checkpoint")
    if header["format"] != FORMAT:
        raise ValueError(
            f"{path!r} is a checkpoint of format {header['format']}; this jaxgran reads format "
            f"{FORMAT} only (rerun the simulation)"
        )
    if header.get("simulator") != simulator:
        raise ValueError(
            f"{path!r} is a checkpoint of the {header.get('simulator')} simulation, "
            f"not of the {simulator}"
        )
    return Checkpoint(path, header, int(header["done"]), leaves)
