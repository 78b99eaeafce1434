"""Bad input: ValueError naming the parameter and its range (API and CLI), errors under jit."""

import json
import math

import jax
import numpy as np
import pytest
from conftest import run_cli, run_cli_process

import jaxgran as jg

BAD = [
    ("alpha", 0.0, r"\(0, 1\]"),
    ("alpha", 1.2, r"\(0, 1\]"),
    ("alpha0", -0.1, r"\(0, 1\]"),
    ("size_ratio", 0.0, r"\[1e-06, 1e\+06\]"),
    ("size_ratio", 2e6, r"\[1e-06, 1e\+06\]"),
    ("mass_ratio", -2.0, r"\[1e-06, 1e\+06\]"),
    ("mass_ratio", math.inf, r"\[1e-06, 1e\+06\]"),
    ("phi", -0.1, r"\[0, 0.9069\)"),
    ("phi", 0.95, r"\[0, 0.9069\)"),
    ("lam", -1.0, r"\[0, 1e\+06\]"),
    ("lam", math.nan, r"\[0, 1e\+06\]"),
    ("lam", 1e200, r"\[0, 1e\+06\]"),
    ("gstar", math.nan, "not NaN"),
    ("alpha", math.nan, r"\(0, 1\]"),
]


@pytest.mark.parametrize("field,value,text", BAD)
@pytest.mark.parametrize("fn", [jg.coefficients, jg.gamma0, jg.D0, jg.thermal_diffusion_factor])
def test_out_of_domain_raises_value_error(fn, field, value, text):
    with pytest.raises(ValueError, match=rf"{field} must be .*{text}"):
        fn(jg.Params(**{field: value}))


def test_arrays_broadcast_and_are_checked_elementwise():
    d0 = jg.D0(jg.Params(alpha=np.array([0.5, 0.9]), mass_ratio=2.0))
    np.testing.assert_allclose(
        d0, [jg.D0(jg.Params(alpha=a, mass_ratio=2.0)) for a in [0.5, 0.9]], rtol=1e-13
    )
    with pytest.raises(ValueError, match="alpha must be"):
        jg.D0(jg.Params(alpha=np.array([0.5, 1.5])))


def test_scalar_functions_are_checked():
    with pytest.raises(ValueError, match="phi must be"):
        jg.chi(1.0)
    with pytest.raises(ValueError, match="alpha must be"):
        jg.delta_star(-0.5)
    with pytest.raises(ValueError, match="gamma0 must be"):
        jg.zeta0_star(jg.Params(), -1.0)


def test_under_jit_the_check_raises_at_run_time():
    with pytest.raises(Exception, match="alpha must be in"):
        jax.jit(jg.D0)(jg.Params(alpha=1.5)).block_until_ready()
    assert np.isfinite(jax.jit(jg.D0)(jg.Params(alpha=0.5)))


def test_only_two_dimensions():
    with pytest.raises(ValueError, match="d = 3 is not supported"):
        jg.Params(d=3)


def test_cli_json_matches_library():
    out = run_cli(
        "coefficients",
        "--alpha",
        "0.8",
        "--size-ratio",
        "2",
        "--mass-ratio",
        "4",
        "--phi",
        "0.1",
        "--lam",
        "0.5",
        "--gstar",
        "-inf",
        "--json",
    )
    assert out.returncode == 0, out.stderr
    values = json.loads(out.stdout)
    assert set(jg.KEYS) <= set(values)
    ref = jg.coefficients(
        jg.Params(
            alpha=0.8, alpha0=0.8, size_ratio=2.0, mass_ratio=4.0, phi=0.1, lam=0.5, gstar=-math.inf
        )
    )
    for key in jg.KEYS:
        np.testing.assert_allclose(values[key], ref[key], rtol=1e-14, atol=1e-15)


def test_cli_table():
    out = run_cli_process("coefficients", "--alpha", "0.9", "--alpha0", "0.7", "--gstar", "-1.5")
    assert out.returncode == 0, out.stderr
    assert "Lambda" in out.stdout and "D0*" in out.stdout and "g*=-1.5" in out.stdout


def test_unchecked_programs_hold_no_run_time_check():
    """``checks.unchecked`` (for callers that checked their concrete inputs) traces no
    ``error_if``: the program has no host callback, so JAX's disk cache can keep it."""
    f = jax.jit(lambda a: jg.gamma0(jg.Params(alpha=a, mass_ratio=2.0)))
    assert "callback" in f.lower(0.8).as_text()
    with jg.checks.unchecked():
        text = jax.jit(lambda a: jg.gamma0(jg.Params(alpha=a, alpha0=a, mass_ratio=2.0)))
        assert "callback" not in text.lower(0.8).as_text()


def test_mixed_scalar_and_array_fields_broadcast_or_name_the_fields():
    import jax.numpy as jnp

    mixed = jg.Params(alpha=jnp.array([0.7, 0.9]), mass_ratio=2.0, lam=jnp.array([1.0, 2.0]))
    out = jax.vmap(jg.gamma0)(mixed.broadcast())
    for k in range(2):
        ref = jg.gamma0(jg.Params(alpha=[0.7, 0.9][k], mass_ratio=2.0, lam=[1.0, 2.0][k]))
        np.testing.assert_allclose(out[k], ref, rtol=1e-13)
    assert mixed.broadcast().alpha0 is None  # an unset alpha0 still follows alpha
    with pytest.raises(ValueError, match=r"do not broadcast: alpha \(2,\), phi \(3,\)"):
        jg.Params(alpha=jnp.array([0.7, 0.9]), phi=jnp.zeros(3)).broadcast()
