"""Benchmark: a sweep of DSMC points three ways, a loop of ``jaxgran dsmc`` processes, a
campaign on a LocalCluster of 1 worker and of 2 workers (``jaxgran.campaign``).

The default is the issue's set-up: 16 points (μ × ω = 4 × 4 at α = 0.8, nσ² = 0.1), N = 4000
gas particles, 400 tracers, 16 replicas, 50 τ. Every way runs each point with the seed the
campaign derives for it, so the three give the same D0* (checked). Printed: each way's wall
time, the loop's over the campaign's, each worker's first task (imports, compilation) apart
from its later ones, and the campaign's per-task overhead: between two tasks on a worker, the
time beyond the run itself (scheduling, transfers, the store's checks and write).

Usage: python benchmarks/bench_campaign.py [--points 16] [--particles 4000] [--tracers 400]
       [--replicas 16] [--duration 50] [--json]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np


def plan(args):
    side = int(round(np.sqrt(args.points)))
    masses = np.geomspace(0.5, 4.0, side).round(6).tolist()
    sizes = np.linspace(0.5, 2.0, args.points // side).round(6).tolist()
    return dict(method="dsmc", seed=7,
                fixed={"alpha": 0.8, "density": 0.1, "particles": args.particles,
                       "tracers": args.tracers, "replicas": args.replicas,
                       "duration": args.duration},
                grid={"mass-ratio": masses, "size-ratio": sizes})  # fmt: skip


def process_loop(tasks):
    """One ``jaxgran dsmc`` process per point, one after another: (wall, D0 per point)."""
    t0 = time.perf_counter()
    d0 = []
    for t in tasks:
        o = t.options
        argv = [sys.executable, "-m", "jaxgran", "dsmc", "--json", "--seed", str(t.seed)]
        for name in ("alpha", "density", "mass_ratio", "size_ratio", "particles", "tracers",
                     "replicas", "duration"):  # fmt: skip
            argv += [f"--{name.replace('_', '-')}", repr(o[name])]
        out = subprocess.run(argv, capture_output=True, text=True, check=True).stdout
        d0.append(json.loads(out)["D0"])
    return time.perf_counter() - t0, d0


def campaign(p, tasks, workers):
    """The campaign on a LocalCluster of ``workers`` (its own start timed apart)."""
    from dask.distributed import Client

    import jaxgran as jg

    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as store:
        t0 = time.perf_counter()
        with jg.campaign.local_cluster(workers, max(1, cores // workers)) as cluster:
            with Client(cluster) as client:
                client.wait_for_workers(workers)
                start = time.perf_counter() - t0
                summary = jg.campaign.run(p, store, client, progress=False)
        wall = time.perf_counter() - t0
        headers = [jg.campaign.store.read(store, t)[0] for t in tasks]
    assert summary["ran"] == len(tasks) and not summary["failed"], summary
    return dict(wall_s=wall, cluster_start_s=start, **_per_task(headers),
                D0=[h["scalars"]["D0"] for h in headers])  # fmt: skip


def _per_task(headers):
    """From the result headers (worker pid, time written, time in ``jg.dsmc.run``): each
    worker's first task (its imports and compilation), its later ones, and the overhead per
    task, the median over later tasks of (time since the worker's previous task was written,
    less the time in the run): scheduling, transfers, the store's checks and write."""
    first, later, gaps = [], [], []
    for pid in {h["pid"] for h in headers}:
        mine = sorted((h for h in headers if h["pid"] == pid), key=lambda h: h["written"])
        first.append(mine[0]["task_wall_s"])
        for before, h in zip(mine, mine[1:]):
            later.append(h["task_wall_s"])
            gaps.append(h["written"] - before["written"] - h["task_wall_s"])
    return dict(first_task_s=float(np.mean(first)),
                later_task_s=float(np.mean(later)) if later else float("nan"),
                overhead_per_task_s=float(np.median(gaps)) if gaps else float("nan"))  # fmt: skip


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points", type=int, default=16)
    parser.add_argument("--particles", type=int, default=4000)
    parser.add_argument("--tracers", type=int, default=400)
    parser.add_argument("--replicas", type=int, default=16)
    parser.add_argument("--duration", type=float, default=50.0)
    parser.add_argument("--skip-loop", action="store_true", help="only the campaigns")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxgran as jg

    p = plan(args)
    tasks = jg.campaign.tasks(p)
    print(f"{len(tasks)} DSMC points: N={args.particles}, {args.tracers} tracers, "
          f"{args.replicas} replicas, {args.duration:g} tau; {os.cpu_count()} cores",
          flush=True)  # fmt: skip
    out = dict(points=len(tasks), cores=os.cpu_count(), plan=p)
    if not args.skip_loop:
        wall, d0 = process_loop(tasks)
        out["loop"] = dict(wall_s=wall, per_point_s=wall / len(tasks), D0=d0)
        print(f"loop of jaxgran dsmc processes: {wall:.1f} s ({wall / len(tasks):.2f} s a point)",
              flush=True)  # fmt: skip
    for workers in (1, 2):
        r = campaign(p, tasks, workers)
        out[f"campaign_{workers}"] = r
        print(f"campaign, {workers} worker(s): {r['wall_s']:.1f} s (cluster start "
              f"{r['cluster_start_s']:.1f} s; a worker's first task {r['first_task_s']:.1f} s, "
              f"its later ones {r['later_task_s']:.2f} s; overhead "
              f"{r['overhead_per_task_s']:.3f} s a task)", flush=True)  # fmt: skip
    if "loop" in out:
        for workers in (1, 2):
            ratio = out["loop"]["wall_s"] / out[f"campaign_{workers}"]["wall_s"]
            same = out["loop"]["D0"] == out[f"campaign_{workers}"]["D0"]
            out[f"loop_over_campaign_{workers}"] = ratio
            print(f"loop / campaign with {workers} worker(s): {ratio:.2f}x; same D0* at every "
                  f"point: {same}")  # fmt: skip
    c2 = out["campaign_2"]  # its workers have one core each, as a 100-core cluster's would
    per_task = c2["later_task_s"] + c2["overhead_per_task_s"]
    estimate = c2["first_task_s"] + (1000 / 100 - 1) * per_task
    out["estimate_1000_points_100_cores_s"] = estimate
    print(f"on paper, 1000 such points on 100 one-core workers: a first task "
          f"{c2['first_task_s']:.1f} s + 9 x {per_task:.2f} s = "
          f"{estimate / 60:.1f} min")  # fmt: skip
    if args.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
