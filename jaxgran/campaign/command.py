"""``jaxgran campaign``: run a plan on Dask, inspect or merge stores (see ``docs/campaigns.md``).

The options are added by :func:`add_arguments` to the ``campaign`` subparser of
:mod:`jaxgran.cli`; :func:`main` is its handler. Every expected failure raises ``ValueError``
or ``OSError`` (one line and exit status 2 from the command line) before any worker starts; a
campaign with failed tasks prints its summary and exits with status 1.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys


def _count(what, least, text):
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if n < least:
        raise argparse.ArgumentTypeError(f"{what} must be >= {least}, got {n}")
    return n


def _workers(text):
    return _count("a number of workers", 1, text)


def _order(text):
    return _count("a Sonine order", 0, text)


def add_arguments(parser):
    """The options of ``jaxgran campaign``."""
    from .dataset import SONINE_ORDER

    parser.add_argument("plan", nargs="?", metavar="PLAN.toml", help="the campaign's plan")
    parser.add_argument("--store", required=True, metavar="DIR",
                        help="the folder of result files (made if missing; shared by the "
                             "workers: on a cluster, a shared file system)")  # fmt: skip
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="a running Dask scheduler (tcp://host:8786); default: a "
                            "LocalCluster here")  # fmt: skip
    where.add_argument("--workers", type=_workers, metavar="N",
                       help="LocalCluster worker processes (default: one per core, numba "
                            "threads so that workers x threads = cores)")  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print one JSON summary at the end")
    parser.add_argument("--out", metavar="PREFIX",
                        help="also write the results as PREFIX.nc and PREFIX.csv")  # fmt: skip
    parser.add_argument("--sonine", type=_order, default=SONINE_ORDER, metavar="K",
                        help="order of the converged theory beside the results in --out "
                             f"(default {SONINE_ORDER}; 0: first Sonine only)")  # fmt: skip
    parser.add_argument("--status", action="store_true",
                        help="what the store holds (of PLAN, if given); run nothing")  # fmt: skip
    parser.add_argument("--merge", action="append", default=[], metavar="DIR",
                        help="copy the valid results of the store DIR into --store "
                             "(repeatable); run nothing")  # fmt: skip


def main(args):
    """The handler of ``jaxgran campaign``."""
    from . import read

    plan = None if args.plan is None else read(args.plan)  # a bad plan fails here, first
    if args.status or args.merge:
        if args.out or args.scheduler or args.workers:
            raise ValueError("--status and --merge run nothing: no --out, --scheduler, --workers")
        return _inspect(args, plan)
    if plan is None:
        raise ValueError("a plan is needed (jaxgran campaign PLAN.toml --store DIR)")
    if os.path.exists(args.store) and not os.path.isdir(args.store):
        raise ValueError(f"--store: {args.store!r} is a file, not a folder")
    prefix = _prefix(args.out)
    return _run(args, plan, prefix)


def _prefix(out):
    """``--out``'s prefix (a given .nc or .csv suffix dropped), checked writable."""
    if out is None:
        return None
    from .._io import check_writable

    prefix = os.path.splitext(out)[0] if out.endswith((".nc", ".csv")) else out
    folder = os.path.dirname(prefix)
    if folder:
        os.makedirs(folder, exist_ok=True)
    for suffix in (".nc", ".csv"):
        check_writable(prefix + suffix, "--out")
    return prefix


def _run(args, plan, prefix):
    from . import load, run, write

    client = args.scheduler
    try:
        summary = run(plan, args.store, client, workers=args.workers)
    except KeyboardInterrupt:
        sys.stderr.write(f"\ncampaign: interrupted; the results written stay in {args.store}: "
                         "the same command goes on from them\n")  # fmt: skip
        raise
    if prefix is not None:
        ds = load(args.store, plan, sonine=args.sonine or None)
        summary["out"] = write(ds, prefix)
    if args.json:
        print(json.dumps(_jsonable(summary), allow_nan=False))
    else:
        print(f"campaign: {summary['tasks']} tasks, {summary['ran']} ran, {summary['skipped']} "
              f"skipped (done before), {summary['failed']} failed, {summary['wall_s']:.1f} s; "
              f"store {summary['store']}")  # fmt: skip
        for f in summary["failures"]:
            where = ", ".join(f"{k}={v!r}" for k, v in f["point"].items()) or "the point"
            print(f"  failed at {where}: {f['error']}")
        for path in summary.get("out", []):
            print(f"  wrote {path}")
    if summary["failed"]:
        raise SystemExit(1)


def _inspect(args, plan):
    from . import status
    from .store import inventory, merge

    out = {}
    if args.merge:
        out["merged"] = {src: merge(src, args.store) for src in args.merge}
    out["store"] = inventory(args.store) if os.path.isdir(args.store) else None
    if out["store"] is None:
        raise ValueError(f"--store: no such folder {args.store!r}")
    if plan is not None:
        out["plan"] = status(args.store, plan)
    if args.json:
        print(json.dumps(out))
        return
    for src, c in out.get("merged", {}).items():
        print(f"merged {src}: {c['copied']} copied, {c['present']} already there, "
              f"{c['invalid']} invalid (not copied)")  # fmt: skip
    s = out["store"]
    methods = ", ".join(f"{k}: {v}" for k, v in s["by_method"].items()) or "none"
    print(f"store {s['store']}: {s['results']} results ({methods}), {len(s['invalid'])} invalid, "
          f"{s['partial']} checkpoints of unfinished tasks, {s['stale_temporaries']} stale "
          "temporary files")  # fmt: skip
    for path in s["invalid"]:
        print(f"  invalid (a rerun recomputes it): {path}")
    if plan is not None:
        p = out["plan"]
        print(f"plan {args.plan}: {p['tasks']} tasks, {p['done']} done, {p['missing']} to run "
              f"({p['invalid']} invalid, {p['partial']} with a checkpoint to resume)")  # fmt: skip


def _jsonable(obj):
    """NaN and infinities as null, tuples as lists (strict JSON)."""
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
