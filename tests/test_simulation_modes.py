"""What the DSMC and the MD share: replicas split over several XLA host devices give what one
device gives, and both run in float32 without NaN (each in a fresh interpreter)."""

import subprocess
import sys

import pytest

SHARDED = {
    "md": (
        "c = md.make_config(p, particles=120, tracers=2, max_lag=10)\n"
        "s = jax.vmap(lambda k: md.init(p, c, k))(keys)\n"
        "one = jax.jit(md.jax_engine._advance_flat, static_argnums=(1, 2))\n"
    ),
    "dsmc": (
        "c = dsmc.make_config(p, particles=200, tracers=8, max_lag=10)\n"
        "s = jax.vmap(lambda k: dsmc.init(p, c, k))(keys)\n"
        "one = jax.jit(jax.vmap(lambda x, c, n: dsmc.jax_engine._advance(x, c, n, ('batch',)),\n"
        "    (0, None, None), axis_name='batch'), static_argnums=(1, 2))\n"
    ),
}

DSMC_CHECKS = (
    "assert s.vel.dtype == np.float32 and int(s.tally.violations) == 0\n"
    "m = s.particles.moments; v2 = np.sum(np.asarray(s.vel, float) ** 2, 1)\n"
    "np.testing.assert_allclose(m, [v2[:300].sum(), (v2[:300] ** 2).sum(), v2[300:].sum(),"
    " (v2[300:] ** 2).sum()], rtol=1e-4)\n"
    "floats = jax.tree_util.tree_leaves(s)\n"
)
FLOAT32 = {
    "md": (
        "c = md.make_config(p, particles=120, tracers=2, max_lag=10)\n"
        "s = md.advance(md.init(p, c, jax.random.PRNGKey(0)), c, 50, engine='jax')\n"
        "assert s.particles.slots.dtype == np.float32, s.particles.slots.dtype\n"
        "assert float(md.min_gap(s, c)) > -1e-3\n"
        "floats = [x for x in jax.tree_util.tree_leaves(s) if x is not s.events.time]\n"
    ),
    "md-numba": (
        "c = md.make_config(p, particles=120, tracers=2, max_lag=10)\n"
        "s = md.advance(md.init(p, c, jax.random.PRNGKey(0)), c, 50, engine='numba')\n"
        "assert s.particles.slots.dtype == np.float32, s.particles.slots.dtype\n"
        "assert float(md.min_gap(s, c)) > -1e-3\n"
        "floats = [x for x in jax.tree_util.tree_leaves(s) if x is not s.events.time]\n"
    ),
    "dsmc": (
        "c = dsmc.make_config(p, particles=300, tracers=8, max_lag=20)\n"
        # 421 steps: 21 after the last exact recomputation of the moments
        "s = dsmc.advance(dsmc.init(p, c, jax.random.PRNGKey(0)), c, 421, engine='jax')\n"
        + DSMC_CHECKS
    ),
    "dsmc-numba": (
        "c = dsmc.make_config(p, particles=300, tracers=8, max_lag=20)\n"
        "s = dsmc.advance(dsmc.init(p, c, jax.random.PRNGKey(0)), c, 421, engine='numba')\n"
        + DSMC_CHECKS
    ),
}


def run(code):
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


@pytest.mark.slow  # compiles in fresh interpreters; .ci/run runs it
@pytest.mark.parametrize("module", ["md", "dsmc"])
def test_replicas_sharded_over_devices_equal_one_device(module):
    run(
        "import os; os.environ['XLA_FLAGS'] = '--xla_force_host_platform_device_count=2'\n"
        "import jax, numpy as np; jax.config.update('jax_enable_x64', True)\n"
        "import jaxgran as jg; from jaxgran import dsmc, md\n"
        "assert len(jax.local_devices()) == 2\n"
        "p = jg.Params(alpha=0.7, lam=2.0, phi=jg.solid_fraction(0.2))\n"
        "keys = jax.random.split(jax.random.PRNGKey(0), 4)\n"
        + SHARDED[module]
        + f"a = jax.jit({module}.advance, static_argnums=(1, 2))(s, c, 20)\n"
        "b = one(s, c, 20)\n"
        "assert len(a.tally.collisions_gg.sharding.device_set) == 2\n"
        "assert int(a.tally.collisions_gg.sum()) == int(b.tally.collisions_gg.sum()) > 100\n"
        "for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):\n"
        "    np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-9, atol=1e-9)\n"
        "print('ok')\n"
    )


@pytest.mark.parametrize(
    "module",
    # float32 compiles of their own, the suite's longest (each engine's float64 runs in the
    # default set); .ci/run runs them
    [*(pytest.param(m, marks=pytest.mark.slow) for m in ("md", "md-numba", "dsmc-numba")), "dsmc"],
)
def test_float32_runs_without_nan(module):
    run(
        "import jax, numpy as np, jaxgran as jg; from jaxgran import dsmc, md\n"
        "p = jg.Params(alpha=0.7, lam=2.0, phi=jg.solid_fraction(0.2))\n"
        + FLOAT32[module]
        + "assert all(np.isfinite(np.asarray(x)).all() for x in floats"
        " if np.asarray(x).dtype.kind == 'f')\n"
        "assert int(s.tally.collisions_gg) > 100\n"
        "print('ok')\n"
    )
