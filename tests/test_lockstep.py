"""Replicas split over several XLA host devices give what one device gives (DSMC and MD)."""

import subprocess
import sys

import pytest

SETUP = {
    "md": (
        "c = md.make_config(p, particles=120, tracers=2, max_lag=10)\n"
        "s = jax.vmap(lambda k: md.init(p, c, k))(keys)\n"
        "one = jax.jit(md._advance_flat, static_argnums=(1, 2))\n"
    ),
    "dsmc": (
        "c = dsmc.make_config(p, particles=200, tracers=8, max_lag=10)\n"
        "s = jax.vmap(lambda k: dsmc.init(p, c, k))(keys)\n"
        "one = jax.jit(jax.vmap(lambda x, c, n: dsmc._advance(x, c, n, ('batch',)),\n"
        "    (0, None, None), axis_name='batch'), static_argnums=(1, 2))\n"
    ),
}


@pytest.mark.parametrize("module", ["md", "dsmc"])
def test_replicas_sharded_over_devices_equal_one_device(module):
    code = (
        "import os; os.environ['XLA_FLAGS'] = '--xla_force_host_platform_device_count=2'\n"
        "import jax, numpy as np; jax.config.update('jax_enable_x64', True)\n"
        "import jaxgran as jg; from jaxgran import dsmc, md\n"
        "assert len(jax.local_devices()) == 2\n"
        "p = jg.Params(alpha=0.7, lam=2.0, phi=jg.solid_fraction(0.2))\n"
        "keys = jax.random.split(jax.random.PRNGKey(0), 4)\n"
        + SETUP[module]
        + f"a = jax.jit({module}.advance, static_argnums=(1, 2))(s, c, 20)\n"
        "b = one(s, c, 20)\n"
        "assert len(a.collisions_gg.sharding.device_set) == 2\n"
        "assert int(a.collisions_gg.sum()) == int(b.collisions_gg.sum()) > 100\n"
        "for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):\n"
        "    np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-9, atol=1e-9)\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
