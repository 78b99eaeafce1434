import contextlib
import dataclasses
import glob
import io
import os
import subprocess
import sys
import tempfile

import jax
import pytest

jax.config.update("jax_enable_x64", True)
# the commands the tests run share one compilation cache, not the user's (test_cache makes its own)
os.environ.setdefault("JAXGRAN_CACHE_DIR", os.path.join(tempfile.gettempdir(), "jaxgran-tests"))
# the numba engines' test build (jaxgran.sim.numba_views.INLINE: the same arithmetic, compiled in
# a quarter of the time; .ci/run's slow checks run the default build), in a numba cache of its own
INLINE = os.environ.setdefault("JAXGRAN_NUMBA_INLINE", "never")
os.environ["NUMBA_CACHE_DIR"] = os.path.join(tempfile.gettempdir(), f"jaxgran-tests-numba-{INLINE}")

import jaxgran as jg  # noqa: E402

# the two xdist workers and the CLI's subprocesses load what another has compiled
jg.enable_compilation_cache()

# One tiny run of each numba engine, so that numba's cache is written once before the workers
# start: on a fresh clone each worker, CLI subprocess and Dask worker compiled the MD engine
# again (~60 s each at load 2 in the default build, the DSMC's ~20 s).
WARM_NUMBA = """
import jax, jaxgran as jg
from jaxgran import {0}
jax.config.update("jax_enable_x64", True)  # the tests' dtypes: numba compiles per signature
p = jg.Params(alpha=0.8, phi=jg.solid_fraction(0.1))
c = {0}.make_config(p, particles=20, tracers=2, max_lag=4)
{0}.advance({0}.init(p, c, jax.random.PRNGKey(0)), c, 2, engine="numba")
"""


def pytest_configure(config):
    if hasattr(config, "workerinput"):  # an xdist worker: the controller has warmed the caches
        return
    from numba.core.caching import _CacheLocator

    sim = os.path.join(os.path.dirname(jg.__file__), "sim")

    def cached(m):  # numba's cache folder for the engine's source
        source = os.path.join(sim, m, "numba_engine.py")
        folder = _CacheLocator.get_suitable_cache_subpath(source)
        return glob.glob(os.path.join(os.environ["NUMBA_CACHE_DIR"], folder, "*.nbi"))

    warming = [
        subprocess.Popen(
            [sys.executable, "-c", WARM_NUMBA.format(m)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for m in ("md", "dsmc")
        if not cached(m)
    ]
    for process in warming:  # a failure here shows again in the tests that run the engine
        process.wait()


# A few parameter points spread over the domain (not mechanically equivalent).
MIXTURES = [
    jg.Params(alpha=0.8, alpha0=0.8, size_ratio=2.0, mass_ratio=4.0, phi=0.1),
    jg.Params(alpha=0.6, alpha0=0.7, size_ratio=2.0, mass_ratio=3.0, phi=0.15, lam=1.5, gstar=-1.0),
    jg.Params(alpha=0.9, alpha0=0.9, size_ratio=0.2, mass_ratio=0.8, phi=0.2, lam=0.5),
    jg.Params(alpha=0.3, alpha0=0.5, size_ratio=5.0, mass_ratio=0.1, phi=0.3, lam=4.0, gstar=-3.0),
]


@pytest.fixture(params=range(len(MIXTURES)), ids=lambda i: f"mixture{i}")
def mixture(request):
    return MIXTURES[request.param]


def run_cli(*args):
    """``jaxgran ARGS`` in this process (``cli.main``, its stdout and stderr captured, argparse's
    exits caught): a CompletedProcess like :func:`run_cli_process`'s, without an interpreter's
    start-up. The tests that need a real process (imports, float32 defaults, signals) use that."""
    from jaxgran import cli

    out, err, flags = io.StringIO(), io.StringIO(), os.environ.get("XLA_FLAGS")
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = cli.main([str(a) for a in args])
        except SystemExit as exit:  # argparse: --help, a bad option
            code = exit.code if isinstance(exit.code, int) else 2
        finally:  # main asks XLA for one device per core; children of this process keep theirs
            if flags is None:
                os.environ.pop("XLA_FLAGS", None)
            else:
                os.environ["XLA_FLAGS"] = flags
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def run_cli_process(*args):
    """``python -m jaxgran ARGS`` in a subprocess (as a user would run it)."""
    return subprocess.run([sys.executable, "-m", "jaxgran", *args], capture_output=True, text=True)


def run_python(script):
    """Run ``script`` in a fresh interpreter (float32 by default, no conftest); its stdout."""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done.stdout


def interrupted_and_resumed(module, p, kw, path, monkeypatch, interrupt_at):
    """``module.run(p, **kw)`` straight through, and again with a checkpoint at ``path``,
    interrupted (KeyboardInterrupt) in its ``interrupt_at``-th chunk, then resumed from it.
    Returns ((results, state) uninterrupted, (results, state) resumed)."""
    full, state_full, _ = module.run(p, **kw)
    monkeypatch.setattr(module, "simulator", interrupting(module.simulator, interrupt_at))
    with pytest.raises(KeyboardInterrupt):
        module.run(p, checkpoint=path, **kw)
    monkeypatch.undo()
    resumed, state_resumed, _ = module.run(p, resume=path, **kw)
    return (full, state_full), (resumed, state_resumed)


def interrupting(make_simulator, interrupt_at):
    """``make_simulator`` whose simulators raise KeyboardInterrupt in their
    ``interrupt_at``-th chunk (the driver's zero-tick warm-up call not counted)."""

    def make(*args, **kwargs):
        sim, calls = make_simulator(*args, **kwargs), []

        def advance(s, n):
            calls.extend([n] * (n > 0))
            if len(calls) == interrupt_at:
                raise KeyboardInterrupt
            return sim.advance(s, n)

        return dataclasses.replace(sim, advance=advance)

    return make
