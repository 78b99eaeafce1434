"""Segregation in gravity (``jaxgran.sim.column``): the box of any height between walls, the
settled start, the slope estimator on known profiles, the theory's limits, and the
``jaxgran segregation`` command (same seed, resume, bad input)."""

import json

import jax
import numpy as np
import pytest
from conftest import run_cli

import jaxgran as jg
from jaxgran import md
from jaxgran.sim import column
from jaxgran.sim.md.state import check_state, wall_gap


def at(n_sigma2, **kw):
    return jg.Params(**{"alpha": 1.0, "mass_ratio": 2.0, **kw}, phi=jg.solid_fraction(n_sigma2))


def test_a_box_of_any_height_between_walls_starts_settled_and_runs():
    p = at(0.05)
    config = md.make_config(p, particles=400, tracers=8, gravity=0.1, height=30.0)
    m = md.model(p, config)
    np.testing.assert_allclose([float(m.height), float(m.box)], [30.0, 400 / (0.05 * 30.0)])
    assert config.grid > 3 * config.grid_y  # cells of about the same side in a wide box
    np.testing.assert_allclose(float(m.cell_y), 30.0 / config.grid_y)
    assert config.column_bins == 30 and config.lattice[0] * config.lattice[1] >= 408
    s = md.init(p, config, jax.random.PRNGKey(0))
    assert float(md.min_gap(s, config)) > 0 and float(wall_gap(s, config)) > 0
    y = np.asarray(md.positions(s))[:, 1]
    # drawn from exp(-G y/xi) (xi ~ 1.1: a mean ~ 8 sigma) and the tracers from n^s, s ~ 2
    assert np.mean(y[:400]) < 11.0 and np.mean(y[400:]) < np.mean(y[:400])
    s = md.advance(s, config, 20, engine="numba")
    assert int(s.tally.walls) > 0 and int(s.tally.crossings) > 0
    batch = jax.tree_util.tree_map(lambda x: np.asarray(x)[None, None], s)
    check_state(batch, jax.tree_util.tree_map(lambda x: np.atleast_1d(x), p.resolved()), config,
                20, 0)  # fmt: skip


@pytest.mark.parametrize(
    "kw,match",
    [
        (dict(height=20.0), "height must be a finite H > 0 .* without walls"),
        (dict(gravity=0.1, height=0.0), "height must be a finite H > 0"),
        (dict(gravity=0.1, height=float("nan")), "height must be a finite H > 0"),
        (dict(gravity=0.1, height=2.0), "box too small for a cell list"),
    ],
)
def test_bad_heights_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        md.make_config(at(0.05), particles=400, tracers=8, **kw)


def test_the_exponent_of_known_profiles():
    y = np.arange(40) + 0.5
    log_n = -y / 12.0 + 0.1 * np.sin(y)  # any gas profile
    for s in (0.4, 1.0, 2.7):
        exact = np.exp(s * log_n)
        got, _, _ = column.exponent(exact / exact.sum() * 1e4, log_n)
        np.testing.assert_allclose(got, s, rtol=1e-12)


def test_the_slope_of_sampled_profiles_is_within_its_error():
    """Blocks of tracer counts drawn from n0 ∝ n^s (multinomial): s back within 3 errors, the
    halves agree, the wall layers are left out."""
    rng = np.random.default_rng(3)
    y = np.arange(60) + 0.5
    n = 0.1 * np.exp(-y / 15.0)
    s = 1.7
    n0 = n**s / np.sum(n**s)
    blocks = np.stack([np.stack([rng.poisson(1e4 * n / n.sum()), rng.multinomial(400, n0)])
                       for _ in range(64)]).astype(float).reshape(4, 16, 2, 60)  # fmt: skip
    profiles = dict(column_y=y, column_n=n, column_T=np.full(60, 0.5), column_T0=np.full(60, 0.5),
                    column_T_err=np.full(60, 1e-3), column_phi=np.pi / 4 * n)  # fmt: skip
    out = column.slope(blocks, profiles, wall=3.0)
    assert abs(out["slope"] - s) < 3 * out["slope_err"] and out["slope_err"] < 0.05
    np.testing.assert_array_equal(out["bulk"], [3.0, 57.0])
    assert abs(out["T_slope"]) < 1e-9 and out["T_flatness"] < 1e-12
    assert np.all(np.abs(out["local_slope"] - s) < 4 * out["local_slope_err"])


@pytest.mark.parametrize("w,mu", [(1.0, 1.0), (2.0, 4.0), (0.5, 0.5)])
def test_theory_slopes_meet_their_limits(w, mu):
    # elastic: the first-Sonine -D*/D0* is equilibrium thermodynamics (Eqs. 4.6, 4.9, 4.13)
    p = at(0.1, size_ratio=w, mass_ratio=mu)
    t = column.theory(p, 0.15)
    np.testing.assert_allclose(t["first_sonine"], t["elastic_thermo"], rtol=1e-12)
    # dilute and inelastic: the barometric law at the tracers' own temperature
    q = at(0.1, alpha=0.8, size_ratio=w, mass_ratio=mu)
    d = column.theory(q, 1e-10)
    np.testing.assert_allclose(d["first_sonine"], d["dilute"], rtol=1e-8)
    np.testing.assert_allclose(d["dilute_with_T"], d["dilute"], rtol=1e-15)
    assert column.effect(1.0, 0.1) == "none" and column.effect(0.7, 0.1) == "BNE"
    assert column.effect(1.3, 0.1) == "RBNE"


def test_theory_converged_slopes():
    """K = 1 is first Sonine; at K = 2 elastic tracers keep equilibrium's slope (the gas's own
    response included: jaxgran.tracer_transport)."""
    q = at(0.1, alpha=0.8, size_ratio=2.0, mass_ratio=1.3)
    one = column.theory(q, 0.12, T_slope=0.1, sonine=1)
    np.testing.assert_allclose(one["converged"], one["first_sonine"], rtol=1e-12)
    np.testing.assert_allclose(one["converged_with_T"], one["first_sonine_with_T"], rtol=1e-12)
    two = column.theory(at(0.1, size_ratio=2.0, mass_ratio=4.0), 0.12, sonine=2)
    np.testing.assert_allclose(two["converged"], two["elastic_thermo"], rtol=1e-10)
    assert column.theory(q, 0.12)["converged"] is None


SEG = ["segregation", "--alpha", "0.9", "--mass-ratio", "2", "--size-ratio", "1.5",
       "--density", "0.05", "--gravity", "0.1", "--height", "30", "--particles", "300",
       "--tracers", "6", "--replicas", "2", "--equilibration", "2", "--seed", "5",
       "--json"]  # fmt: skip


def test_cli_segregation_json():
    """The JSON of ``jaxgran segregation``."""
    a = run_cli(*SEG, "--duration", "20")
    assert a.returncode == 0, a.stderr
    r = json.loads(a.stdout)
    bins = len(r["y"])
    assert bins == 30 and all(len(r[k]) == bins for k in ("n", "n0", "T", "T0", "phi", "n_err",
                                                          "n0_err"))  # fmt: skip
    assert r["effect"] in ("BNE", "RBNE", "none") and r["slope_err"] > 0
    assert set(r["theory"]) >= {"first_sonine", "converged", "elastic_thermo"}
    assert r["theory"]["converged"] is None
    for k in ("phi_bulk", "gamma0", "T_flatness", "collisions_per_s", "wall_s", "startup_s"):
        assert np.isfinite(r[k])
    np.testing.assert_allclose(np.sum(r["n"]) * 1.0 * 300 / (0.05 * 30), 300, rtol=1e-9)


@pytest.mark.slow  # three runs; the MD's resume in gravity is test_gravity's by default
def test_cli_segregation_resume(tmp_path):
    """A run extended from its checkpoint equals the same seed's straight run."""
    r = json.loads(run_cli(*SEG, "--duration", "20").stdout)
    saved = tmp_path / "seg.npz"
    # extended at a chunk's end (10 τ, the CLI's chunks): the same chunks as straight through
    half = run_cli(*SEG, "--duration", "10", "--checkpoint", str(saved))
    assert half.returncode == 0, half.stderr
    resumed = run_cli("segregation", "--resume", str(saved), "--duration", "20", "--json")
    assert resumed.returncode == 0, resumed.stderr
    resumed = json.loads(resumed.stdout)
    assert resumed["slope"] == r["slope"] and resumed["n0"] == r["n0"]


def barometric_profile(y, n_start, T, g):
    """The gas's density up the column from hydrostatics with jaxgran's hard-disk equation of
    state: d ln n/dy = −g/(T ξ(φ)), ξ = p* + φ∂p*/∂φ at Δ* = 0 (Eq. 1.13; RK4 between the bin
    centres ``y``, from ``n_start`` at y[0])."""
    xi = lambda n: float(jg.gas.dp_dn(1.0, jg.solid_fraction(n)))  # noqa: E731
    rate = lambda ln: -g / (T * xi(np.exp(ln)))  # noqa: E731
    out = [np.log(n_start)]
    for h in np.diff(y):
        k1 = rate(out[-1])
        k2 = rate(out[-1] + 0.5 * h * k1)
        k3 = rate(out[-1] + 0.5 * h * k2)
        out.append(out[-1] + h * (k1 + 2 * k2 + 2 * k3 + rate(out[-1] + h * k3)) / 6)
    return np.exp(out)


@pytest.mark.slow
@pytest.mark.parametrize(
    "case,kw,run",
    [
        # identical elastic disks: equilibrium, s = 1, T flat, the gas barometric by the EOS
        ("equal", dict(alpha=1.0), dict(n=0.15, gravity=0.15, height=30.0, tracers=20,
                                        duration=300.0)),  # fmt: skip
        # a heavy, large elastic tracer: s = mu xi - phi d(mu0/T)/dphi (Eq. 4.13)
        ("heavy", dict(alpha=1.0, mass_ratio=4.0, size_ratio=2.0),
         dict(n=0.1, gravity=0.019, height=100.0, tracers=10, duration=800.0)),
        # dilute and inelastic: the barometric law of the tracers' own temperature, with the
        # gas's own T gradient (Eq. 6.2.1 with D_T*)
        ("dilute", dict(alpha=0.8, mass_ratio=2.0),
         dict(n=0.02, gravity=0.02, height=150.0, tracers=20, duration=200.0)),
    ],
)  # fmt: skip
def test_the_md_slope_against_exact_limits(case, kw, run):
    n = run.pop("n")
    p = at(n, **{"mass_ratio": 1.0, **kw}, alpha0=kw["alpha"])
    res, _, _ = column.run(p, particles=1000, replicas=8, equilibration=50.0, key=1, **run)
    r = res[0]
    t, s, err = r["theory"], r["slope"], r["slope_err"]
    assert not r["drifting"] and err < 0.1 * s
    if case == "equal":
        assert abs(s - 1.0) < 3 * err and r["T_flatness"] < 0.03
        # the disks are one gas: its total density is barometric by the EOS
        y, total = np.asarray(r["y"]), np.asarray(r["n"]) + np.asarray(r["n0"])
        bulk = (y > 3) & (y < 27)
        T = float(np.mean(np.asarray(r["T"])[bulk]))
        want = barometric_profile(y[bulk], total[bulk][0], T, 0.5 * run["gravity"])
        np.testing.assert_allclose(total[bulk], want, rtol=0.05)
    elif case == "heavy":
        assert abs(s - t["elastic_thermo"]) < 3 * err + 0.03 * t["elastic_thermo"]
    else:
        assert abs(s - t["first_sonine_with_T"]) < 3 * err + 0.03 * s
