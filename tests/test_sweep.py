"""Sweeps equal point-by-point evaluation, on one and on four (forced host) devices."""

import json
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

import jaxgran as jg

AXES = dict(alpha=[0.3, 0.7, 1.0], mass_ratio=[0.2, 1.0, 5.0, 30.0], phi=[0.0, 0.25])
BASE = jg.Params(alpha0=0.8, size_ratio=2.0, lam=0.5, gstar=-1.0)


def test_sweep_equals_point_by_point():
    ds = jg.sweep(jg.coefficients, BASE, chunk_size=7, **AXES)  # several chunks, padded tail
    assert isinstance(ds, xr.Dataset)
    assert ds["D0"].dims == ("alpha", "mass_ratio", "phi") and ds["D0"].shape == (3, 4, 2)
    assert ds.attrs["size_ratio"] == 2.0 and ds.attrs["gstar"] == -1.0
    for i, a in enumerate(AXES["alpha"]):
        for j, m in enumerate(AXES["mass_ratio"]):
            for k, phi in enumerate(AXES["phi"]):
                ref = jg.coefficients(BASE.replace(alpha=a, mass_ratio=m, phi=phi))
                for key in jg.KEYS:
                    np.testing.assert_allclose(
                        ds[key].values[i, j, k], ref[key], rtol=1e-12, atol=1e-14, err_msg=key
                    )


def test_scalar_function_and_labels():
    ds = jg.sweep(jg.gamma0, jg.Params(alpha=0.5), mass_ratio=np.geomspace(0.1, 10, 5))
    np.testing.assert_allclose(ds["value"].sel(mass_ratio=1.0), 1.0, rtol=1e-13)
    np.testing.assert_array_equal(ds["mass_ratio"], np.geomspace(0.1, 10, 5))


def test_sweep_along_a_path_is_one_dimension_with_true_labels():
    w = np.array([0.5, 1.0, 2.0])
    ds = jg.sweep(jg.coefficients, BASE, along={"size_ratio": w, "mass_ratio": w**2},
                  alpha=[0.3, 0.7])  # fmt: skip
    assert ds["D0"].dims == ("size_ratio", "alpha")
    assert ds["mass_ratio"].dims == ("size_ratio",)
    np.testing.assert_array_equal(ds["mass_ratio"], w**2)
    assert "size_ratio" not in ds.attrs and "mass_ratio" not in ds.attrs
    assert ds.attrs == {"alpha0": 0.8, "phi": 0.0, "lam": 0.5, "gstar": -1.0}
    for i in range(w.size):
        for j, a in enumerate([0.3, 0.7]):
            ref = jg.coefficients(BASE.replace(size_ratio=w[i], mass_ratio=w[i] ** 2, alpha=a))
            np.testing.assert_allclose(ds["D0"].values[i, j], ref["D0"], rtol=1e-12)
    assert all(ds[k].attrs["long_name"] and ds[k].attrs["units"] == "1" for k in ds.data_vars)
    assert ds["Lambda"].attrs["symbol"] == "Λ" and ds["mass_ratio"].attrs["symbol"] == "μ"
    named = jg.sweep(jg.D0, BASE, along={"size_ratio": w, "mass_ratio": w**2}, dim="path")
    assert named["value"].dims == ("path",) and named["value"].attrs["symbol"] == "D0*"
    with pytest.raises(ValueError, match="one length, got size_ratio 3, mass_ratio 2"):
        jg.sweep(jg.D0, BASE, along={"size_ratio": w, "mass_ratio": [1.0, 2.0]})
    for kw in (dict(dim="s", alpha=[0.5, 0.6]), dict(along={"size_ratio": w}, dim="phi")):
        with pytest.raises(ValueError, match="dim"):
            jg.sweep(jg.D0, BASE, **kw)


def test_sweep_bad_input():
    with pytest.raises(ValueError, match="unknown sweep axes"):
        jg.sweep(jg.D0, jg.Params(), omega=[1.0])
    with pytest.raises(ValueError, match="alpha must be in"):
        jg.sweep(jg.D0, jg.Params(), alpha=[0.5, 1.5])
    with pytest.raises(ValueError, match="non-empty"):
        jg.sweep(jg.D0, jg.Params(), alpha=[])


FOUR_DEVICES = """
import json, sys
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
import jaxgran as jg
assert jax.device_count() == 4, jax.devices()
axes, base = json.loads(sys.argv[1]), jg.Params(**json.loads(sys.argv[2]))
ds = jg.sweep(jg.coefficients, base, chunk_size=10, **axes)
print(json.dumps({k: ds[k].values.ravel().tolist() for k in jg.KEYS}))
"""


def test_four_host_devices_agree_to_the_last_ulps():
    base = dict(alpha0=0.8, size_ratio=2.0, lam=0.5, gstar=-1.0)
    out = subprocess.run(
        [sys.executable, "-c", FOUR_DEVICES, json.dumps(AXES), json.dumps(base)],
        capture_output=True,
        text=True,
        check=True,
        env={
            "XLA_FLAGS": "--xla_force_host_platform_device_count=4",
            "JAX_PLATFORMS": "cpu",
            "PATH": "",
        },
    )
    four = json.loads(out.stdout)
    one = jg.sweep(jg.coefficients, jg.Params(**base), chunk_size=10, **AXES)
    for key in jg.KEYS:  # to the last ulps: XLA may fuse a multiply-add differently per shard
        np.testing.assert_allclose(
            np.asarray(four[key]), one[key].values.ravel(), rtol=1e-14, atol=0, err_msg=key
        )
