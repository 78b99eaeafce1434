"""Checkpoints: a NumPy ``.npz`` archive, loaded with ``allow_pickle=False`` so that no file can
run code, holding the state's leaves as arrays and a JSON ``header`` with the format version, the
simulator, every physical and static option of the run (the parameters, sizes, seed, engine,
lag grid), the ticks done and the package versions. A resume takes its options from the
header; a run whose options differ is refused, except ``duration``, which may be changed
(extended, or shortened down to what is done) while the lag grid stays the saved one. The
header's options are the fields of :class:`~.settings.RunSettings` and of the simulator's
``Options`` (:func:`~.settings.header_options`); a header written before they were renamed
(``collision_times``, ``chunk_collisions``, ``steps_per_collision``,
``samples_per_collision``: the fields' ``old`` names) is read under the new names.
Both engines of a simulator share its state, so a checkpoint holds the same leaves whichever
wrote it; the header's ``engine`` still has to match (a resume must equal the uninterrupted run,
and the engines draw their random numbers differently)."""

from __future__ import annotations

import importlib.metadata
import json
import math
import os
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .._io import atomic
from ..params import FIELDS
from .settings import RunSettings, aliases, header_types

FORMAT = 5  # 2: states of named sub-pytrees (jaxgran.sim); 3: the MD's radial profiles; 4: the
# MD's gravity and walls (Model.gravity, Tally.walls, options.gravity); 5: the MD's box of any
# height (Model.height, Model.cell_y, options.height) and the tracers' ⟨v0⁴⟩ (Sums.v04); the
# options' names of RunSettings and Options since, the old names read too (the fields' ``old``)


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
        ``duration``), naming the option and both values."""
        for group in ("params", "options"):
            saved, asked = self.header[group], header[group]
            for name in sorted(set(saved) | set(asked)):
                if name == "duration":
                    continue
                a, b = saved.get(name), asked.get(name)
                if a != b:
                    raise ValueError(
                        f"{self.path} was made with {name}={_show(a)}, not {_show(b)}: resume "
                        "with the checkpoint's options (only duration may change)"
                    )


def _show(value):
    return value[0] if isinstance(value, list) and len(value) == 1 else value


_NUMBER, _INT, _LIST = (int, float), (int,), (list,)


def _renamed(header, renamed):
    """``header`` with its options under their current names (``renamed``: old → new); an old
    name beside its new one is left as it is (and a resume refuses it as an option of
    another run)."""
    options = header.get("options") if isinstance(header, dict) else None
    if not isinstance(options, dict) or not set(options) & set(renamed):
        return header
    options = dict(options)
    for old, new in renamed.items():
        if old in options and new not in options:
            options[new] = options.pop(old)
    return {**header, "options": options}


class _Refused(ValueError):
    """A checkpoint refused by jaxgran's own checks (its message is the one to show)."""


def _is(value, types):
    """Whether a JSON ``value`` has one of ``types`` (a bool is not a number here)."""
    return isinstance(value, types) and (bool in types or not isinstance(value, bool))


def _check_header(path, header, simulator, types):
    """Refuse a header that lacks a field the resume reads (``types``: the options → their
    JSON types), or holds it with the wrong type."""
    if not isinstance(header, dict) or "format" not in header:
        raise _Refused(f"{path!r} is not a jaxgran checkpoint")
    if not _is(header["format"], _INT):  # "3", 3.0: not a format this code wrote
        raise _Refused(
            f"{path!r}: the checkpoint's header has no whole number for 'format' (got "
            f"{header['format']!r} of type {type(header['format']).__name__})"[:200]
        )
    if header["format"] != FORMAT:
        raise _Refused(
            f"{path!r} is a checkpoint of format {header['format']}; this jaxgran reads "
            f"format {FORMAT} only (rerun the simulation)"
        )
    if header.get("simulator") != simulator:
        raise _Refused(
            f"{path!r} is a checkpoint of the {header.get('simulator')} simulation, "
            f"not of the {simulator}"
        )
    bad = lambda what: _Refused(f"{path!r}: the checkpoint's header has {what}")  # noqa: E731
    for name in ("done", "leaves"):
        if not _is(header.get(name), _INT) or header[name] < 0:
            raise bad(f"no whole number >= 0 for {name!r} (got {header.get(name)!r})")
    params, options = header.get("params"), header.get("options")
    if not isinstance(params, dict) or not isinstance(options, dict):
        raise bad("no 'params' or no 'options'")
    sizes = set()
    for name in FIELDS:
        value = params.get(name)
        if not _is(value, _LIST) or not value or not all(_is(x, _NUMBER) for x in value):
            raise bad(f"no list of numbers for params.{name} (got {value!r})"[:200])
        sizes.add(len(value))
    if len(sizes) > 1:
        raise bad("params of different lengths")
    for name, kinds in types.items():
        if not _is(options.get(name), kinds):
            kind = "/".join(t.__name__ for t in kinds)
            raise bad(f"no {kind} for options.{name} (got {options.get(name)!r})"[:200])


def _declared_sizes(archive, path, leaves):
    """Refuse an archive whose arrays declare more bytes than the file holds, before any array
    is read: numpy allocates the declared shape first (a crafted 100000 × 100000 header was a
    74.5 GiB allocation). jaxgran writes uncompressed archives, so no array exceeds its file."""
    size = os.path.getsize(path)
    for i in range(leaves):
        with archive.zip.open(f"leaf{i}.npy") as fh:
            version = np.lib.format.read_magic(fh)
            read = {(1, 0): np.lib.format.read_array_header_1_0,
                    (2, 0): np.lib.format.read_array_header_2_0}.get(version)  # fmt: skip
            if read is None:
                raise _Refused(f"{path!r}: array {i} is of an .npy version jaxgran does not write")
            shape, _, dtype = read(fh)
        if math.prod(shape) * dtype.itemsize > size:
            raise _Refused(
                f"{path!r}: array {i} of the checkpoint declares a shape {list(shape)} larger "
                "than the file"
            )


def load(path, simulator: str, options: type | None = None) -> Checkpoint:
    """Read a checkpoint written by :func:`save` for ``simulator`` ("dsmc" or "md"), whose
    header holds the fields of :class:`~.settings.RunSettings` and of ``options`` (the
    simulator's ``Options``; None: the settings' only) with their types
    (:func:`~.settings.header_types`), under their names or their old ones.
    Never unpickles; anything that is not such a checkpoint raises ``ValueError``."""
    classes = (RunSettings,) if options is None else (RunSettings, options)
    types, renamed = header_types(*classes), aliases(*classes)
    path = str(path)
    if os.path.exists(path) and not os.path.isdir(path) and not os.path.isfile(path):
        # a FIFO would block the read for ever, a device (/dev/zero) never end
        raise ValueError(f"checkpoint {path!r} is not a regular file")
    try:
        with np.load(path, allow_pickle=False) as archive:
            header = _renamed(json.loads(str(archive["header"])), renamed)
            _check_header(path, header, simulator, types)
            _declared_sizes(archive, path, header["leaves"])
            leaves = tuple(archive[f"leaf{i}"] for i in range(header["leaves"]))
    except FileNotFoundError:
        raise ValueError(f"checkpoint {path!r} does not exist") from None
    except IsADirectoryError:
        raise ValueError(f"checkpoint {path!r} is a directory") from None
    except _Refused as err:
        raise ValueError(str(err)) from None
    except Exception as err:  # a truncated archive, a foreign .npz, bad JSON, …
        raise ValueError(
            f"{path!r} is not a readable jaxgran checkpoint ({_reason(path, err)})"
        ) from None
    return Checkpoint(path, header, header["done"], leaves)


def _reason(path, err):
    """Why numpy could not read ``path``, in a line (its advice to unpickle not repeated)."""
    if "pickle" in str(err):
        with open(path, "rb") as fh:
            pickled = fh.read(1) == b"\x80"  # the first byte of a pickle of protocol 2 or later
        return "it holds pickled data, which jaxgran never loads" if pickled else (
            "it is not an .npz archive")  # fmt: skip
    return f"{type(err).__name__}: {err}".splitlines()[0][:200]
