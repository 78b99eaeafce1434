"""Campaigns (jaxgran.campaign): Dask execution equal to sequential runs, a store that loses
nothing (killed workers, Ctrl-C, corrupted files, other plans and versions), bad plans.

One LocalCluster of 2 workers serves the module (its workers keep their compiled programs
from test to test); the test that SIGKILLs a worker runs last.
"""

import importlib
import json
import os
import shutil
import signal
import threading
import time

import numpy as np
import pytest

import jaxgran as jg
from jaxgran import cli
from jaxgran.campaign import store as st

pytestmark = pytest.mark.xdist_group("campaign")  # one worker runs them all, on one cluster

TIMING = ("wall_s", "startup_s", "equilibration_s", "collisions_per_s")  # differ run to run
# max-lag fixed: every plan here has one Config (lag grid), so the workers compile once
SMALL = dict(alpha=0.8, density=0.1, particles=200, tracers=20, replicas=2, max_lag=2.5)
PLAN = dict(method="dsmc", seed=1, fixed={**SMALL, "duration": 5.0},
            grid={"mass-ratio": [0.5, 2.0], "size_ratio": [1.0, 1.5]})  # fmt: skip


@pytest.fixture(scope="module")
def client():
    from dask.distributed import Client

    with jg.campaign.local_cluster(2, threads=1) as cluster, Client(cluster) as c:
        yield c


@pytest.fixture(scope="module")
def done(client, tmp_path_factory):
    """A store holding PLAN, run once on the 2 workers, and the run's summary."""
    store = tmp_path_factory.mktemp("done")
    summary = jg.campaign.run(PLAN, store, client, progress=False)
    return store, summary


def _sequential(client, tasks, workers=None):
    """The tasks' points run one after another with jg.dsmc.run and their derived seeds, on
    one worker (warm: no compile in this process)."""

    def runs(tasks):  # nested, so that Dask pickles it by value
        import jax

        jax.config.update("jax_enable_x64", True)
        from jaxgran.campaign.plan import params, run_options

        return [jg.dsmc.run(params(t.options), key=t.seed, **run_options(t.options))[0][0]
                for t in tasks]  # fmt: skip

    return client.submit(runs, tasks, pure=False, workers=workers).result()


def _stored(store, task):
    """A task's stored results: (scalars but the timing, arrays)."""
    header, arrays = st.read(store, task)
    return {k: v for k, v in header["scalars"].items() if k not in TIMING}, arrays


def _same(store, task, results):
    scalars, arrays = _stored(store, task)
    for name, value in results.items():
        if name in TIMING:
            continue
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(arrays[name], value, err_msg=name)
        else:
            assert scalars[name] == (value.item() if isinstance(value, np.generic) else value), name


def _dataset(store, plan=PLAN):
    return jg.campaign.load(store, plan, theory=False).drop_vars(list(TIMING))


def _result_files(store):
    return sorted(os.path.basename(p) for p in st.results(store))


def _temporaries(store):
    return [os.path.join(d, f) for d, _, fs in os.walk(store) for f in fs if f.endswith(".tmp")]


def test_four_points_on_two_workers_equal_sequential_runs(client, done):
    store, summary = done
    tasks = jg.campaign.tasks(PLAN)
    assert (summary["tasks"], summary["ran"], summary["skipped"], summary["failed"]) == (4, 4, 0, 0)
    assert len({t.seed for t in tasks}) == 4
    reference = _sequential(client, tasks)
    for task, results in zip(tasks, reference):
        _same(store, task, results)
    # a point's seed depends on the point and base seed only, not on the grid around it
    other = dict(PLAN, grid={"mass-ratio": [2.0, 3.0], "size-ratio": [1.5]})
    assert jg.campaign.tasks(other)[0].seed == tasks[3].seed
    ds = jg.campaign.load(store, PLAN, sonine=None)
    assert ds.done.all() and ds.D0.dims == ("mass_ratio", "size_ratio")
    ratio = ds.D0 / ds.D0_theory
    assert np.all(np.abs(ratio - 1) < 0.5)


def test_rerun_skips_and_corrupted_files_are_recomputed(client, done, tmp_path):
    store = tmp_path / "store"
    shutil.copytree(done[0], store)
    tasks = jg.campaign.tasks(PLAN)
    before = {t.key: _stored(store, t) for t in tasks}
    again = jg.campaign.run(PLAN, store, client, progress=False)
    assert (again["ran"], again["skipped"]) == (0, 4)

    truncated = st.result_path(store, tasks[0])
    with open(truncated, "r+b") as fh:
        fh.truncate(os.path.getsize(truncated) // 2)
    edited = st.result_path(store, tasks[1])  # a byte of the payload changed: a bad CRC
    data = bytearray(open(edited, "rb").read())
    data[len(data) // 3] ^= 0xFF
    open(edited, "wb").write(bytes(data))
    forged = st.result_path(store, tasks[2])  # a whole archive whose D0 was edited
    with np.load(forged) as archive:
        header = json.loads(str(archive["header"]))
        arrays = {k: archive[k] for k in archive.files if k != "header"}
    header["scalars"]["D0"] *= 1.01
    np.savez(forged, header=np.array(json.dumps(header)), **arrays)
    status = jg.campaign.status(store, PLAN)
    assert (status["done"], status["invalid"]) == (1, 3)
    with pytest.raises(ValueError, match="digest"):
        st.read(store, tasks[2])

    again = jg.campaign.run(PLAN, store, client, progress=False)
    assert (again["ran"], again["skipped"], again["failed"]) == (3, 1, 0)
    for t in tasks:
        scalars, arrays = _stored(store, t)
        assert scalars == before[t.key][0]
        for name, x in before[t.key][1].items():
            np.testing.assert_array_equal(arrays[name], x)


def test_interrupted_campaign_rerun_gives_the_same_dataset(client, done, tmp_path, monkeypatch):
    """A Ctrl-C as the first result comes in, then the same command again. The interrupt is
    raised where the campaign counts a result (a real SIGINT from a thread, sent when the first
    file appeared, at times never reached the campaign in an xdist worker)."""
    execute = importlib.import_module("jaxgran.campaign.execute")  # the module, not the function
    store = tmp_path / "store"
    seen = []

    def interrupt(meter, failed):
        seen.append(len(st.results(store)))
        raise KeyboardInterrupt

    with monkeypatch.context() as patch, pytest.raises(KeyboardInterrupt):
        patch.setattr(execute._Progress, "update", interrupt)
        jg.campaign.run(PLAN, store, client, progress=False)
    assert 1 <= seen[0] < 4
    rerun = jg.campaign.run(PLAN, store, client, progress=False)
    # the tasks already on the workers finish (their files are whole) and are then skipped
    assert rerun["failed"] == 0 and rerun["ran"] + rerun["skipped"] == 4
    assert rerun["skipped"] >= seen[0]
    assert _dataset(store).identical(_dataset(done[0]))
    assert _result_files(store) == _result_files(done[0]) and not _temporaries(store)


def test_failed_tasks_are_retried_then_reported_and_the_others_go_on(client, tmp_path):
    calls = tmp_path / "calls"
    calls.mkdir()

    def sabotage(folder):  # on every worker: jg.dsmc.run fails at mass ratio 2
        import uuid

        import jaxgran.sim.dsmc as dsmc

        original = getattr(dsmc.run, "original", dsmc.run)

        def run(p, **kw):
            (folder / f"{float(p.mass_ratio)}-{uuid.uuid4().hex}").touch()
            if float(p.mass_ratio) == 2.0:
                raise RuntimeError("sabotaged at mass ratio 2")
            return original(p, **kw)

        run.original = original
        dsmc.run = run

    def restore():
        import jaxgran.sim.dsmc as dsmc

        dsmc.run = getattr(dsmc.run, "original", dsmc.run)

    client.run(sabotage, calls)
    try:
        summary = jg.campaign.run(PLAN, tmp_path / "store", client, progress=False, retries=1)
    finally:
        client.run(restore)
    assert (summary["ran"], summary["failed"]) == (2, 2)
    assert all(f["point"]["mass_ratio"] == 2.0 for f in summary["failures"])
    assert all("RuntimeError: sabotaged at mass ratio 2" in f["error"] for f in summary["failures"])
    made = sorted(f.name.split("-")[0] for f in calls.iterdir())
    assert made == ["0.5", "0.5", "2.0", "2.0", "2.0", "2.0"]  # each failing task twice: a retry
    assert len(_result_files(tmp_path / "store")) == 2


def test_two_plans_share_a_store_and_a_new_results_version_reuses_nothing(
    client, done, tmp_path, monkeypatch
):
    store = tmp_path / "store"
    shutil.copytree(done[0], store)
    other = dict(PLAN, grid={"mass-ratio": [2.0, 3.0], "size-ratio": [1.5]})
    summary = jg.campaign.run(other, store, client, progress=False)
    assert (summary["ran"], summary["skipped"]) == (1, 1)  # (2.0, 1.5) is PLAN's point
    assert _dataset(store).identical(_dataset(done[0]))
    assert len(_result_files(store)) == 5
    assert jg.campaign.status(store, PLAN)["other_results"] == 1
    # another base seed: other tasks
    assert jg.campaign.status(store, dict(PLAN, seed=2))["done"] == 0

    from jaxgran.campaign import plan as plan_module

    monkeypatch.setattr(plan_module, "RESULTS_VERSION", plan_module.RESULTS_VERSION + 1)
    newer = jg.campaign.tasks(PLAN)
    assert not {t.key for t in newer} & {t.key for t in jg.campaign.tasks(PLAN, 1)}
    assert jg.campaign.status(store, PLAN)["done"] == 0
    # the workers' jaxgran is the older version: they refuse, and nothing stale is served
    summary = jg.campaign.run(PLAN, store, client, progress=False, retries=0)
    assert summary["failed"] == 4 and "results version" in summary["failures"][0]["error"]


def test_merge_and_status(done, tmp_path, capsys):
    tasks = jg.campaign.tasks(PLAN)
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    for i, t in enumerate(tasks):
        shutil.copy(st.result_path(done[0], t), a if i < 2 else b)
    with open(st.result_path(b, tasks[3]), "r+b") as fh:
        fh.truncate(100)
    assert cli.main(["campaign", "--store", str(a), "--merge", str(b), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["merged"][str(b)] == dict(copied=1, present=0, invalid=1)
    assert out["store"]["results"] == 3 and out["store"]["invalid"] == []
    plan = tmp_path / "plan.toml"
    plan.write_text(_toml(PLAN))
    assert cli.main(["campaign", "--status", "--store", str(a), str(plan)]) == 0
    text = capsys.readouterr().out
    assert "4 tasks, 3 done, 1 to run" in text


def test_cli_runs_a_plan_and_writes_netcdf_and_csv(client, done, tmp_path, capsys):
    import pandas as pd
    import xarray as xr

    store = tmp_path / "store"
    shutil.copytree(done[0], store)
    plan = tmp_path / "plan.toml"
    plan.write_text(_toml(PLAN))
    address = client.scheduler.address
    argv = ["campaign", str(plan), "--store", str(store), "--scheduler", address, "--json",
            "--out", str(tmp_path / "out" / "sweep"), "--sonine", "0"]  # fmt: skip
    assert cli.main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert {k: summary[k] for k in ("tasks", "ran", "skipped", "failed")} == dict(
        tasks=4, ran=0, skipped=4, failed=0
    )
    assert summary["wall_s"] > 0
    ds = xr.load_dataset(tmp_path / "out" / "sweep.nc", engine="h5netcdf")
    np.testing.assert_array_equal(ds.D0, jg.campaign.load(store, PLAN, theory=False).D0)
    frame = pd.read_csv(tmp_path / "out" / "sweep.csv")
    assert len(frame) == 4 and {"mass_ratio", "size_ratio", "D0", "D0_theory"} <= set(frame)


def _toml(plan):
    def value(v):
        return json.dumps(v) if not isinstance(v, bool) else str(v).lower()

    lines = [f"method = {value(plan['method'])}", f"seed = {plan['seed']}", "[fixed]"]
    lines += [f"{k} = {value(v)}" for k, v in plan["fixed"].items()]
    lines += ["[grid]"] + [f"{k} = {value(v)}" for k, v in plan["grid"].items()]
    return "\n".join(lines) + "\n"


BAD = {
    "unknown method": ('method = "dsmcx"', "unknown method 'dsmcx'"),
    "unknown option": ("particle = 500", "fixed.particle: unknown option of dsmc"),
    "empty axis": ("[grid]\nmass-ratio = []", "grid.mass_ratio: the axis is empty"),
    "bad seed": ("seed = -1", "seed: the base seed must be an integer"),
    "seed as text": ('seed = "one"', "seed: the base seed must be an integer"),
    "bad axis": ('[grid]\nmass-ratio = "1:2"', "expected a list or 'LO:HI:N'"),
    "out of domain": ("[grid]\nmass-ratio = [1.0, -2.0]", "at mass_ratio=-2.0"),
    "not TOML": ("alpha = = 1", "plan"),
    "a run option": ("kick = true", "kick=True (tracers that kick their partners) needs tracers"),
    "too short": ("duration = 0.001", "too short for an MSD of two lags"),
}


@pytest.mark.parametrize("case", BAD, ids=list(BAD))
def test_bad_plans_one_line_and_exit_2_before_any_worker(case, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))  # main() sets it
    change, message = BAD[case]
    fixed = dict(SMALL)
    lines = ['method = "dsmc"', "seed = 1", "[fixed]", *(f"{k} = {v}" for k, v in fixed.items())]
    key = change.split("=")[0].strip()
    if key in ("method", "seed"):
        lines = [change if line.startswith(key) else line for line in lines]
    else:
        lines.append(change)
    plan = tmp_path / "plan.toml"
    plan.write_text("\n".join(lines) + "\n")

    def no_cluster(*args, **kw):
        raise AssertionError("a worker started")

    execute = importlib.import_module("jaxgran.campaign.execute")
    monkeypatch.setattr(execute, "_connected", no_cluster)
    store = tmp_path / "store"
    assert cli.main(["campaign", str(plan), "--store", str(store), "--workers", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not store.exists()


def test_killed_worker_campaign_completes_with_the_same_results(client, tmp_path):
    """SIGKILL the worker that runs a task between two of its checkpoints: the task resumes on
    a worker from its checkpoint, the campaign completes, and every result is the sequential
    run's, in one whole file per task. Last: the killed worker restarts cold."""
    plan = dict(method="dsmc", seed=3, checkpoint=True,
                fixed={**SMALL, "duration": 30.0, "chunk": 2.0},
                grid={"mass-ratio": [0.5, 1.0, 2.0]})  # fmt: skip
    tasks = jg.campaign.tasks(plan)
    killed = []

    def kill_a_worker_mid_task():
        t0 = time.time()
        while time.time() - t0 < 120:
            partial = [f for f in os.listdir(tmp_path / "partial")] if (
                tmp_path / "partial").exists() else []  # fmt: skip
            keys = {f.split(".")[0] for f in partial if f.endswith(".npz")}
            for address, running in client.processing().items():
                if any(k.removeprefix("jaxgran-campaign-") in keys for k in running):
                    pid = client.run(os.getpid, workers=[address])[address]
                    os.kill(pid, signal.SIGKILL)
                    killed.append((address, running))
                    return
            time.sleep(0.01)

    watcher = threading.Thread(target=kill_a_worker_mid_task, daemon=True)
    watcher.start()
    summary = jg.campaign.run(plan, tmp_path, client, progress=False)
    watcher.join()
    assert killed, "no worker was killed"
    assert (summary["ran"], summary["failed"]) == (3, 0), summary
    assert _result_files(tmp_path) == sorted(f"dsmc-{t.key}.npz" for t in tasks)
    assert not _temporaries(tmp_path) and not os.listdir(tmp_path / "partial")
    pids = {st.read(tmp_path, t)[0]["pid"] for t in tasks}
    warm = [a for a, pid in client.run(os.getpid).items() if pid in pids]  # not the restarted
    reference = _sequential(client, tasks, workers=warm or None)
    for task, results in zip(tasks, reference):
        _same(tmp_path, task, results)
