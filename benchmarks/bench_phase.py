"""Benchmark: ``jaxgran phase-diagram`` on an 80 × 80 grid, first Sonine against the converged
Λ (``--sonine 4``: the converged and the first-Sonine diagrams both, refined zeros and the
order-3 ``settled`` check included); aim: ``--sonine 4`` in <= 60 s on the 2 cores.

Each command runs in a fresh process with an empty compilation cache (what a first call on a
new machine costs), then again with the cache it left (a later call). Measured in one run.

Usage: python benchmarks/bench_phase.py [--n 80] [--sonine 4]
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time


def timed(args, cache):
    env = {**os.environ, "XDG_CACHE_HOME": cache}
    t = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "jaxgran", *args], env=env, capture_output=True,
                          text=True)  # fmt: skip
    if done.returncode:
        sys.exit(done.stderr)
    return time.perf_counter() - t, done.stdout.strip()


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", type=int, default=80)
    parser.add_argument("--sonine", type=int, default=4)
    a = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        grid = ["--alpha", "0.8", "--phi", "0.2", "--gstar", "-1", "--log",
                "--size-ratio", f"0.1:10:{a.n}", "--mass-ratio", f"0.01:100:{a.n}"]  # fmt: skip
        times = {}
        for name, extra in (
            ("first Sonine", []),
            (f"--sonine {a.sonine}", ["--sonine", str(a.sonine)]),
        ):
            cache = os.path.join(tmp, name.replace(" ", "_"))
            args = ["phase-diagram", *grid, *extra, "--out", os.path.join(tmp, "pd")]
            cold, out = timed(args, cache)
            warm, _ = timed(args, cache)
            times[name] = cold, warm
            print(f"{name}: {a.n}x{a.n} grid, cold {cold:.1f} s, warm {warm:.1f} s")
            print(f"  {out}")
        (c1, w1), (c2, w2) = times.values()
        print(f"converged/first Sonine: cold {c2 / c1:.1f}x, warm {w2 / w1:.1f}x "
              f"(aim: --sonine {a.sonine} <= 60 s)")  # fmt: skip


if __name__ == "__main__":
    main()
