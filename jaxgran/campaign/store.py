"""The store: a folder with one result file per finished task, ``<method>-<key>.npz``, and the
checkpoints of unfinished ones in ``partial/<key>.npz``.

A result is a NumPy archive written atomically (:func:`jaxgran._io.atomic`) and read with
``allow_pickle=False``: a JSON ``header`` (format, key, method, options, seed, grid point,
results version, package versions, the worker's host and pid, the run's scalar results and a
SHA-256 ``digest`` of them and of the arrays) and the run's arrays (``lags``, ``msd``, the c²
histograms, …) by name. A file is served only if it reads, its header names the task asked
for and its digest matches: anything else (truncated, edited, another task's) counts as
missing and is recomputed.
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import json
import os
import socket
import time

import numpy as np

from .._io import atomic, temporary_prefix
from ..sim.checkpoint import _versions
from .plan import Task, canonical, content_hash

FORMAT = 1
STALE_S = 600.0  # a temporary file this old is a write killed half-way (writes take ms)


def result_path(store, task: Task) -> str:
    return os.path.join(os.fspath(store), f"{task.method}-{task.key}.npz")


def partial_path(store, task: Task) -> str:
    return os.path.join(os.fspath(store), "partial", f"{task.key}.npz")


def _digest(scalars, arrays) -> str:
    h = hashlib.sha256(canonical(scalars).encode())
    for name in sorted(arrays):
        x = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{x.dtype.str}:{x.shape}".encode())
        h.update(x.tobytes())
    return h.hexdigest()


def _plain(value):
    """A run's scalar as a JSON value (NumPy scalars to Python; NaN stays NaN)."""
    return value.item() if isinstance(value, np.generic) else value


def write(store, task: Task, results: dict, wall_s: float) -> str:
    """Save a finished task's ``results`` (one point's dict of ``jg.<method>.run``)."""
    arrays = {k: np.asarray(v) for k, v in results.items() if isinstance(v, np.ndarray)}
    scalars = {k: _plain(v) for k, v in results.items() if k not in arrays}
    header = dict(
        format=FORMAT, key=task.key, method=task.method, options=task.options,
        point=task.point, seed=task.seed, results_version=task.results_version,
        versions=_versions(), host=socket.gethostname(), pid=os.getpid(),
        task_wall_s=wall_s, written=time.time(), scalars=scalars,
        digest=_digest(scalars, arrays),
    )  # fmt: skip
    path = result_path(store, task)
    with atomic(path, "wb") as fh:
        np.savez(fh, header=np.array(json.dumps(header)), **arrays)  # type: ignore[arg-type]
    return path


def read(store, task: Task) -> tuple[dict, dict]:
    """(header, arrays) of ``task``'s result; ``ValueError`` if it is missing or invalid."""
    path = result_path(store, task)
    try:
        with np.load(path, allow_pickle=False) as archive:
            header = json.loads(str(archive["header"]))
            arrays = {k: archive[k] for k in archive.files if k != "header"}
    except FileNotFoundError:
        raise ValueError(f"{path}: missing") from None
    except Exception as err:  # truncated, not a zip, bad CRC, pickled, bad JSON, …
        raise ValueError(f"{path}: unreadable ({type(err).__name__}: {err})") from None
    want = dict(format=FORMAT, key=task.key, method=task.method, seed=task.seed,
                results_version=task.results_version)  # fmt: skip
    for name, value in want.items():
        if not isinstance(header, dict) or header.get(name) != value:
            raise ValueError(f"{path}: its header's {name} is not this task's")
    if header.get("options") != task.options:
        raise ValueError(f"{path}: its header's options are not this task's")
    if header.get("digest") != _digest(header.get("scalars"), arrays):
        raise ValueError(f"{path}: its digest does not match its contents")
    return header, arrays


def verify(path) -> dict:
    """The header of the result file ``path`` if it is whole and names itself: its name is
    ``<method>-<key>.npz``, the key is the content hash of its header's (method, options,
    seed, results version) and the digest matches. ``ValueError`` otherwise. What
    :func:`merge` and a store's status check, with no plan at hand."""
    try:
        with np.load(path, allow_pickle=False) as archive:
            header = json.loads(str(archive["header"]))
            arrays = {k: archive[k] for k in archive.files if k != "header"}
        key = content_hash(header["method"], header["options"], header["seed"],
                           header["results_version"])  # fmt: skip
    except Exception as err:  # truncated, not a zip, bad CRC, bad JSON, missing fields
        raise ValueError(f"{path}: unreadable ({type(err).__name__}: {err})") from None
    if header.get("format") != FORMAT or header.get("key") != key:
        raise ValueError(f"{path}: its header does not hash to its key")
    if os.path.basename(path) != f"{header['method']}-{key}.npz":
        raise ValueError(f"{path}: its name is not its key")
    if header.get("digest") != _digest(header.get("scalars"), arrays):
        raise ValueError(f"{path}: its digest does not match its contents")
    return header


def results(store) -> list[str]:
    """The paths of the result files in ``store`` (valid or not)."""
    return sorted(glob.glob(os.path.join(glob.escape(os.fspath(store)), "*-*.npz")))


def inventory(store) -> dict:
    """What ``store`` holds, with no plan: valid results by method and results version,
    invalid files (their paths), checkpoints of unfinished tasks, stale temporary files."""
    by: dict[str, int] = {}
    invalid = []
    for path in results(store):
        try:
            h = verify(path)
        except ValueError:
            invalid.append(path)
            continue
        name = f"{h['method']} (results version {h['results_version']})"
        by[name] = by.get(name, 0) + 1
    partial = glob.glob(os.path.join(glob.escape(os.fspath(store)), "partial", "*.npz"))
    return dict(store=os.fspath(store), results=sum(by.values()), by_method=by,
                invalid=invalid, partial=len(partial),
                stale_temporaries=len(stale_temporaries(store)))  # fmt: skip


def merge(source, store) -> dict:
    """Copy into ``store`` the valid results of ``source`` that it lacks (atomically, checked
    by :func:`verify`); a result both hold is the same task, so ``store``'s copy stays.
    Returns counts: ``copied``, ``present`` (already in ``store``), ``invalid`` (in
    ``source``, not copied)."""
    os.makedirs(store, exist_ok=True)
    counts = dict(copied=0, present=0, invalid=0)
    for path in results(source):
        target = os.path.join(os.fspath(store), os.path.basename(path))
        try:
            verify(path)
        except ValueError:
            counts["invalid"] += 1
            continue
        try:
            verify(target)
            counts["present"] += 1
            continue
        except ValueError:
            pass  # missing, or invalid there: replaced
        with open(path, "rb") as src, atomic(target, "wb") as fh:
            fh.write(src.read())
        counts["copied"] += 1
    return counts


def remove_temporaries(store, task: Task):
    """Delete the temporary files of this task's writes (its result, its checkpoint) that a
    worker killed half-way left; called by the one worker that runs the task."""
    for path in (result_path(store, task), partial_path(store, task)):
        folder = os.path.dirname(path)
        for tmp in glob.glob(os.path.join(glob.escape(folder), f"{temporary_prefix(path)}*.tmp")):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)


def is_done(store, task: Task) -> bool:
    try:
        read(store, task)
    except ValueError:
        return False
    return True


def stale_temporaries(store, older_than=STALE_S) -> list[str]:
    """The temporary files of writes killed half-way (the atomic writes' ``.NAME.*.tmp``)."""
    now = time.time()
    found = glob.glob(os.path.join(glob.escape(os.fspath(store)), "**", ".*.tmp"), recursive=True)
    return [p for p in found if now - os.path.getmtime(p) > older_than]


def status(store, tasks) -> dict:
    """What the store holds of ``tasks``: counts of done, missing, invalid (present but not
    served) and partial (a checkpoint to resume from); the other results in the store (other
    plans, other results versions) and stale temporary files."""
    ours = {os.path.basename(result_path(store, t)) for t in tasks}
    done = invalid = partial = 0
    for t in tasks:
        if is_done(store, t):
            done += 1
        elif os.path.exists(result_path(store, t)):
            invalid += 1
        partial += os.path.exists(partial_path(store, t))
    present = {os.path.basename(p) for p in glob.glob(os.path.join(glob.escape(os.fspath(store)),
                                                                   "*.npz"))}  # fmt: skip
    return dict(store=os.fspath(store), tasks=len(tasks), done=done,
                missing=len(tasks) - done, invalid=invalid, partial=partial,
                other_results=len(present - ours),
                stale_temporaries=len(stale_temporaries(store)))  # fmt: skip
