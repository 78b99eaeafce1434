"""Running a plan's tasks on Dask: a LocalCluster in this process by default, or any cluster."""

from __future__ import annotations

import contextlib
import importlib
import logging
import os
import re
import sys
import time

from .._cache import enable_compilation_cache
from .._io import check_writable
from . import store as st
from .plan import RESULTS_VERSION, Task, params, run_options, tasks


def execute(task: Task, store, threads=None) -> dict:
    """Run one task on this process (a Dask worker) and save its result; a task whose valid
    result is already there (a duplicate, a retry after the file was written) is not run.
    A task with ``checkpoint`` saves its state in ``partial/`` after every chunk and resumes
    from it, so a killed worker's task continues where the last chunk ended."""
    if st.is_done(store, task):
        return dict(key=task.key, ran=False)
    st.remove_temporaries(store, task)  # of a worker killed while it wrote them
    if task.results_version != RESULTS_VERSION:
        raise RuntimeError(f"this worker's jaxgran has results version {RESULTS_VERSION}, the "
                           f"campaign's {task.results_version}: install one jaxgran")  # fmt: skip
    import jax

    jax.config.update("jax_enable_x64", True)  # as the command line runs
    enable_compilation_cache()  # each worker's own user cache: a later campaign compiles less
    if threads is not None:
        import numba

        most = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]  # set at run time
        numba.set_num_threads(min(threads, most))  # per thread
    t0 = time.perf_counter()
    checkpoint = st.partial_path(store, task) if task.checkpoint else None
    resume = _resumable(checkpoint, task.method)
    if checkpoint is not None:
        os.makedirs(os.path.dirname(checkpoint), exist_ok=True)
    module = importlib.import_module(f"jaxgran.sim.{task.method}")
    results, _, _ = module.run(params(task.options), key=task.seed, checkpoint=checkpoint,
                               resume=resume, **run_options(task.options))  # fmt: skip
    wall = time.perf_counter() - t0
    st.write(store, task, results[0], wall)
    if checkpoint is not None:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(checkpoint)
    return dict(key=task.key, ran=True, wall_s=wall)


def _resumable(path, method):
    """``path`` if it holds a checkpoint of ``method`` to resume from, else None (a file that
    does not read is removed: the task starts over)."""
    from ..sim.checkpoint import load

    if path is None or not os.path.exists(path):
        return None
    try:
        load(path, method)
    except ValueError:
        os.unlink(path)
        return None
    return path


def run(plan, store, client=None, *, workers=None, retries=1, progress=True) -> dict:
    """Run the tasks of ``plan`` (a :class:`~.plan.Plan`, dict, TOML text or file) that
    ``store`` (a folder, made if missing) does not hold yet.

    ``client``: None (a ``dask.distributed.LocalCluster`` here with ``workers`` processes,
    default one per core, and numba threads so that workers × threads = cores), a
    ``dask.distributed.Client`` or a scheduler address (``tcp://…``). A failing task is retried
    ``retries`` times, then reported; the others go on. Ctrl-C stops the campaign; the results
    written so far (and the MD checkpoints) stay, and a rerun goes on from them.
    Returns the summary: ``tasks``, ``ran``, ``skipped`` (done before), ``failed`` (a count),
    ``failures`` (point and error of each), ``wall_s``, ``store``."""
    t0 = time.perf_counter()
    todo = tasks(plan)  # a bad plan raises here, before any worker starts
    os.makedirs(store, exist_ok=True)
    check_writable(os.path.join(store, "probe.npz"), "--store")
    for path in st.stale_temporaries(store):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
    pending = [t for t in todo if not st.is_done(store, t)]
    summary = dict(tasks=len(todo), ran=0, skipped=len(todo) - len(pending), failed=0,
                   failures=[], store=os.fspath(store))  # fmt: skip
    if pending:
        where = os.path.abspath(store)  # the workers' working folder may be another
        with _connected(client, workers, len(pending)) as (dask_client, threads):
            _gather(dask_client, pending, where, threads, retries, summary, progress)
    summary["wall_s"] = time.perf_counter() - t0
    return summary


def _gather(client, pending, store, threads, retries, summary, progress):
    from dask.distributed import as_completed

    futures = {
        client.submit(execute, t, store, threads, key=f"jaxgran-campaign-{t.key}",
                      retries=retries, pure=False): t
        for t in pending
    }  # fmt: skip
    meter = _Progress(len(pending), summary["skipped"], sys.stderr if progress else None)
    for future in as_completed(futures):
        task = futures.pop(future)
        if future.status != "finished":  # erred (after the retry), or a worker lost too often
            error = _error(future)
            summary["failures"].append(dict(point=task.point, key=task.key, error=error))
            summary["failed"] += 1
        elif future.result()["ran"]:
            summary["ran"] += 1
        else:
            summary["skipped"] += 1
        future.release()
        meter.update(summary["failed"])
    meter.close()


def _error(future) -> str:
    """A failed task's error as one line: type and message."""
    try:
        err = future.exception()
    except BaseException as cancelled:  # cancelled: the scheduler gave it up
        err = cancelled
    text = " ".join(f"{type(err).__name__}: {err}".split())
    return text if len(text) <= 500 else text[:500] + " …"


class _Progress:
    """``campaign: 3/16 done, 0 failed, 12 s, ~40 s left`` on one line of ``stream``."""

    def __init__(self, total, skipped, stream):
        self.total, self.skipped, self.stream = total, skipped, stream
        self.done, self.t0 = 0, time.perf_counter()
        self.bar = None
        if stream is not None:
            try:
                from tqdm import tqdm
            except ImportError:
                pass
            else:
                before = f" ({skipped} done before)" if skipped else ""
                self.bar = tqdm(total=total, desc=f"campaign{before}", unit="task", file=stream,
                                dynamic_ncols=True, postfix=dict(failed=0))  # fmt: skip

    def update(self, failed):
        self.done += 1
        if self.bar is not None:
            self.bar.set_postfix(failed=failed, refresh=False)
            self.bar.update()
            return
        if self.stream is None:
            return
        elapsed = time.perf_counter() - self.t0
        left = elapsed / self.done * (self.total - self.done)
        skipped = f" ({self.skipped} done before)" if self.skipped else ""
        self.stream.write(f"\rcampaign: {self.done}/{self.total} done{skipped}, {failed} failed, "
                          f"{elapsed:.0f} s, ~{left:.0f} s left   ")  # fmt: skip
        self.stream.flush()

    def close(self):
        if self.bar is not None:
            self.bar.close()
        elif self.stream is not None and self.done:
            self.stream.write("\n")


@contextlib.contextmanager
def _connected(client, workers, n_tasks):
    """(a Client, numba threads per task or None): ``client`` itself, one to the scheduler at
    address ``client``, or to a LocalCluster of :func:`local_cluster` closed afterwards."""
    from dask.distributed import Client

    if client is not None and not isinstance(client, str):
        yield client, None
        return
    if isinstance(client, str):
        with Client(client) as connected:
            yield connected, None
        return
    cores = os.cpu_count() or 1
    n = min(workers or cores, n_tasks)
    with local_cluster(n, threads=max(1, cores // n)) as cluster, Client(cluster) as connected:
        yield connected, max(1, cores // n)


def local_cluster(workers, threads):
    """A ``LocalCluster`` of ``workers`` processes, one task at a time each, whose numba engines
    run ``threads`` threads and JAX ``threads`` CPU devices (workers × threads = the cores, so
    the replicas' threads do not fight over them)."""
    from dask.distributed import LocalCluster

    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                        dashboard_address=None, silence_logs=logging.ERROR,
                        env=worker_environment(threads))  # fmt: skip


def worker_environment(threads) -> dict:
    """The environment of a worker process with ``threads`` cores: numba's thread pool and
    XLA's host devices (which the MD's JAX engine splits replicas over) of that size."""
    flags = re.sub(r"--xla_force_host_platform_device_count=\S+", "",
                   os.environ.get("XLA_FLAGS", ""))  # fmt: skip
    count = f"--xla_force_host_platform_device_count={threads}"
    return dict(NUMBA_NUM_THREADS=str(threads), XLA_FLAGS=f"{flags} {count}".strip())
