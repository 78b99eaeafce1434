"""Event-driven MD (jaxgran.md): collision rules, safe dynamics, measured equilibrium and HSS
properties against the theory, determinism, vmap, checkpoint/resume, bad input."""

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran import md


def at(n_sigma2, **kw):
    return jg.Params(**{"alpha": 0.8, **kw}, phi=jg.solid_fraction(n_sigma2))


def masses(s, config):
    return np.r_[np.ones(config.particles), np.full(config.tracers, float(s.model.mass_ratio))]


def momentum(s, config):
    _, v, _ = md.per_particle(s)
    return np.asarray(jnp.sum(masses(s, config)[:, None] * v, axis=0))


def energy(s, config):
    _, v, _ = md.per_particle(s)
    return float(0.5 * jnp.sum(masses(s, config) * jnp.sum(v**2, -1)))


advance = jax.jit(md.advance, static_argnums=(1, 2))  # the JAX engine


step = jax.jit(md.step, static_argnums=1)


def first_collision(p, r, v):
    """Two gas disks and one tracer in a big box, run to the first collision."""
    config = md.make_config(p, particles=2, tracers=1, occupancy=0.01)
    s = md.from_positions(p, config, np.asarray(r, float), np.asarray(v, float))
    while int(s.tally.collisions_gg + s.tally.collisions_tg) == 0:
        before = s
        s = step(s, config)
    return before, s, config


def contact_normal(s, i, j):
    r = md.positions(s)
    d = np.asarray(r[j] - r[i])
    return d / np.linalg.norm(d), np.linalg.norm(d)


@pytest.mark.parametrize("alpha", [0.3, 1.0])
def test_one_gas_collision_eq_1_4(alpha):
    p = at(0.001, alpha=alpha)
    delta = float(jg.delta_star(alpha))
    r = [[10.0, 10.0], [14.0, 10.4], [30.0, 30.0]]
    v = [[1.0, 0.1], [-1.0, 0.0], [0.0, 0.05]]
    before, after, config = first_collision(p, r, v)
    assert int(after.tally.collisions_gg) == 1
    sigma, dist = contact_normal(after, 0, 1)
    np.testing.assert_allclose(dist, 1.0, rtol=1e-12)  # at contact, σ = 1
    _, v0, _ = md.per_particle(before)
    _, v1, _ = md.per_particle(after)
    g, g1 = np.asarray(v0[0] - v0[1]), np.asarray(v1[0] - v1[1])
    assert sigma @ g > 0  # approaching
    np.testing.assert_allclose(sigma @ g1, -alpha * (sigma @ g) - 2 * delta, rtol=1e-12)
    np.testing.assert_allclose(momentum(after, config), momentum(before, config), atol=1e-14)
    if alpha == 1.0:
        np.testing.assert_allclose(energy(after, config), energy(before, config), rtol=1e-14)


def test_one_tracer_collision_eq_2_2_4bis():
    p = at(0.001, alpha=0.9, alpha0=0.6, size_ratio=2.0, mass_ratio=3.0, lam=2.0)
    delta0 = 2.0 * float(jg.delta_star(0.9))
    r = [[10.0, 10.0], [40.0, 40.0], [13.0, 10.7]]  # tracer last
    v = [[0.5, 0.0], [0.0, 0.1], [-1.0, 0.0]]
    before, after, config = first_collision(p, r, v)
    assert int(after.tally.collisions_tg) == 1
    sigma, dist = contact_normal(after, 2, 0)  # tracer (1) to gas (2)
    np.testing.assert_allclose(dist, 1.5, rtol=1e-12)  # σ̄ = (σ + σ0)/2
    _, v0, _ = md.per_particle(before)
    _, v1, _ = md.per_particle(after)
    g, g1 = np.asarray(v0[2] - v0[0]), np.asarray(v1[2] - v1[0])
    assert sigma @ g > 0
    np.testing.assert_allclose(sigma @ g1, -0.6 * (sigma @ g) - 2 * delta0, rtol=1e-12)
    np.testing.assert_allclose(momentum(after, config), momentum(before, config), atol=1e-14)


# (the inelastic case with -m slow: the collision rule is test_one_gas_collision's)
@pytest.mark.parametrize(
    "alpha,n_sigma2", [pytest.param(0.5, 0.4, marks=pytest.mark.slow), (1.0, 0.2)]
)
def test_no_overlap_and_conservation_over_1e5_events(alpha, n_sigma2):
    p = at(n_sigma2, alpha=alpha, alpha0=alpha, size_ratio=1.4, mass_ratio=2.0, lam=3.0)
    config = md.make_config(p, particles=300, tracers=4)
    s0 = md.init(p, config, jax.random.PRNGKey(1))
    np.testing.assert_allclose(momentum(s0, config), 0.0, atol=1e-12)
    # the numba engine, the CPU's default: 300 τ, ~1e5 collisions and crossings
    s = md.advance(s0, config, 300 * config.samples_per_collision, engine="numba")
    assert float(md.min_gap(s, config)) > -1e-9  # no overlap beyond round-off
    t = s.tally
    assert int(t.collisions_gg + t.collisions_tg + t.crossings) > 80_000 and t.collisions_tg > 500
    assert int(s.health.overflow) == 0
    np.testing.assert_allclose(momentum(s, config), 0.0, atol=1e-10)
    if alpha == 1.0:  # Δ = Δ0 = 0 at α = 1: elastic
        np.testing.assert_allclose(energy(s, config), energy(s0, config), rtol=1e-11)
    else:
        assert energy(s, config) != pytest.approx(energy(s0, config), rel=1e-3)


@pytest.mark.slow  # long statistics; .ci/run runs it
def test_elastic_pressure_and_collision_frequency_are_enskog():
    """Identical tracers: the pure elastic hard-disk fluid, of N + N0 = 2000 disks at a gas
    density nσ² = 0.4 (issue 30). p* is measured over all disks, so it is compared with
    Eq. 1.16 at their area fraction φ_tot = φ (N + N0)/N; at the gas's φ the gap was 0.9%.
    Measured: p* 2.17226 against 2.17277 (-0.02%; 2.15218 at the gas's φ, +0.93%)."""
    res, _, _ = md.run(at(0.4, alpha=1.0), particles=1980, tracers=20, replicas=16, duration=20,
                       equilibration=5, key=1)  # fmt: skip
    r = res[0]
    phi = jg.solid_fraction(0.4)
    phi_total = phi * 2000 / 1980
    assert r["n_sigma2"] == 0.4 and r["n_sigma2_total"] == pytest.approx(0.4 * 2000 / 1980)
    np.testing.assert_allclose(r["phi_total"], phi_total, rtol=1e-12)
    p_theory = 1 + 2 * phi_total * float(jg.chi(phi_total))  # Eq. 1.16 at α = 1, Δ* = 0
    np.testing.assert_allclose(r["theory_p_star"], p_theory, rtol=1e-12)
    np.testing.assert_allclose(r["theory_p_star_gas"], 1 + 2 * phi * float(jg.chi(phi)), rtol=1e-12)
    assert abs(r["p_star"] / p_theory - 1) < 0.002
    assert abs(r["collision_frequency"] / r["enskog_frequency"] - 1) < 0.01
    assert r["delta_star"] == 0.0
    # identical disks: a collision pairs two tracers, or a tracer and a gas disk, as often as
    # such pairs are among all pairs (Poisson counts, 5σ)
    pairs = 2000 * 1999 / 2
    for key, share in (
        ("collisions_tt", 20 * 19 / 2 / pairs),
        ("collisions_tg", 20 * 1980 / pairs),
    ):
        expected = r["collisions"] * share
        assert abs(r[key] - expected) < 5 * math.sqrt(expected), (key, r[key], expected)
    np.testing.assert_allclose(
        r["theory_D0_total"], jg.D0(jg.Params(alpha=1.0, phi=phi_total)), rtol=1e-12
    )


def test_low_density_delta_star_is_eq_1_17():
    res, _, _ = md.run(at(0.05, alpha=0.8), particles=400, tracers=4, replicas=4, duration=60,
                       equilibration=20, key=5)  # fmt: skip
    r = res[0]
    assert abs(r["delta_star"] / float(jg.delta_star(0.8)) - 1) < 0.03
    assert r["theory_delta_star"] == float(jg.delta_star(0.8))


@pytest.mark.slow  # three JAX-engine compiles; by default the same-events test runs the JAX batch
def test_same_seed_same_trajectory_and_vmap_equals_separate_runs():
    p = at(0.2, mass_ratio=2.0, lam=2.0)
    config = md.make_config(p, particles=120, tracers=2, max_lag=20)
    keys = jax.random.split(jax.random.PRNGKey(4), 3)
    batch = jax.vmap(lambda k: md.init(p, config, k))(keys)
    batch = advance(batch, config, 30)
    for k in range(3):
        alone = advance(md.init(p, config, keys[k]), config, 30)
        again = advance(md.init(p, config, keys[k]), config, 30)
        for a, b, c in zip(*(jax.tree_util.tree_leaves(x) for x in (alone, again, batch))):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))  # same seed
            np.testing.assert_allclose(np.asarray(c)[k], np.asarray(a), rtol=1e-9, atol=1e-9)
        assert int(alone.tally.collisions_gg) == int(batch.tally.collisions_gg[k]) > 100


def test_numba_engine_processes_the_same_events_as_the_jax_loop():
    # 3 replicas of 200 gas disks and 20 tracers of another size, mass, α0 and λ (enough to
    # collide among themselves)
    p = at(0.2, alpha=0.7, alpha0=0.6, size_ratio=1.5, mass_ratio=2.0, lam=2.0)
    config = md.make_config(p, particles=200, tracers=20, max_lag=20)
    s0 = jax.vmap(lambda k: md.init(p, config, k))(jax.random.split(jax.random.PRNGKey(4), 3))
    a = advance(s0, config, 30)
    copy = jax.tree_util.tree_map(np.array, s0)
    b = md.advance(s0, config, 30, engine="numba")
    # the stored predictions may differ (see jaxgran.sim.md.numba_engine), not the events
    # processed
    for f in set(md.State.__dataclass_fields__) - {"events", "clock"}:
        x_tree, y_tree = getattr(a, f), getattr(b, f)
        if f == "tally":  # (stale predictions are counted where they come up)
            x_tree, y_tree = (dataclasses.replace(t, stale=0) for t in (x_tree, y_tree))
        for x, y in zip(*map(jax.tree_util.tree_leaves, (x_tree, y_tree))):
            x, y = np.asarray(x), np.asarray(y)
            if x.dtype.kind == "f":  # (the same operations; chaos amplifies the summation order)
                np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-9, err_msg=f)
            else:
                np.testing.assert_array_equal(y, x, err_msg=f)
    for x, y in zip(*(jax.tree_util.tree_leaves(s) for s in (s0, copy))):
        np.testing.assert_array_equal(np.asarray(x), y)  # the input is left as it was
    # the tracer kurtosis of the same samples (Sums.b2, compared above leaf by leaf)
    ma, mb = md.measure(a, config), md.measure(b, config)
    assert np.isfinite(mb["b2"]) and mb["b2_err"] > 0  # over the 3 replicas
    np.testing.assert_allclose(mb["b2"], ma["b2"], rtol=1e-9)
    np.testing.assert_allclose(mb["b2_err"], ma["b2_err"], rtol=1e-7)
    alone = md.advance(jax.tree_util.tree_map(lambda x: x[1], s0), config, 30, engine="numba")
    for x, y in zip(*(jax.tree_util.tree_leaves(s) for s in (alone, b))):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y)[1])  # a replica runs alone
    assert min(int(np.sum(getattr(b.tally, f))) for f in ("collisions_gg", "collisions_tg",
               "collisions_tt", "crossings", "stale")) > 0  # fmt: skip
    assert float(md.min_gap(jax.tree_util.tree_map(lambda x: x[0], b), config)) > -1e-9
    b2 = md.advance(b, config, 30, engine="numba")  # its own stored events are valid ones
    a2 = advance(b, config, 30)
    assert np.array_equal(a2.tally.collisions_gg, b2.tally.collisions_gg) and np.array_equal(
        a2.particles.count, b2.particles.count
    )


@pytest.mark.slow  # a config of its own to compile; .ci/run runs it
def test_numba_engine_stops_a_replica_whose_cell_overflows():
    p = at(0.4)
    config = md.make_config(p, particles=200, tracers=2, occupancy=4, capacity=6)
    s0 = md.init(p, config, jax.random.PRNGKey(0))
    assert int(s0.health.overflow) == 0
    s = md.advance(s0, config, 100, engine="numba")
    assert (
        int(s.health.overflow) == 1 and int(s.health.stalls) == 0
    )  # counted once, then no more events
    s2 = md.advance(s, config, 100, engine="numba")
    assert (
        int(s2.tally.collisions_gg) == int(s.tally.collisions_gg) and int(s2.health.overflow) == 1
    )


@pytest.mark.parametrize("engine", ["numba", "jax"])
def test_checkpoint_and_resume_equal_an_uninterrupted_run(tmp_path, monkeypatch, engine):
    p = at(0.2, alpha=0.7, lam=2.0)
    kw = dict(
        particles=120,
        tracers=2,
        replicas=2,
        duration=8,
        equilibration=2,
        chunk=2,
        key=3,
        engine=engine,
    )
    from conftest import interrupted_and_resumed

    (full, state_full), (resumed, state_resumed) = interrupted_and_resumed(
        md, p, kw, tmp_path / "ck.npz", monkeypatch, interrupt_at=3
    )
    for a, b in zip(*(jax.tree_util.tree_leaves(x) for x in (state_full, state_resumed))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert resumed[0]["D0"] == full[0]["D0"] and np.isfinite(full[0]["D0"])


def test_vectorized_over_parameter_points():
    p = at(0.1, alpha=jnp.array([0.6, 1.0]), lam=jnp.array([4.0, 1.0]))
    res, _, _ = md.run(p, particles=120, tracers=2, duration=4, equilibration=1,
                       max_lag=2.5)  # fmt: skip
    assert len(res) == 2 and res[1]["delta_star"] == 0.0 and res[0]["delta_star"] > 0.2
    tau = jg.sim.observables.mean_free_time(jg.solid_fraction(0.1))
    np.testing.assert_allclose(res[0]["lags"].max(), 2.5 * tau, rtol=1e-12)  # max_lag, in τ


@pytest.mark.parametrize(
    "kw,text",
    [
        (dict(particles=1), "particles must be >= 2"),
        (dict(tracers=0), "tracers must be >= 1"),
        (dict(duration=0), "duration must be a number of mean free times > 0"),
        (dict(replicas=0), "replicas must be an integer >= 1"),
        (dict(p=at(1.0)), "density too high"),
        (dict(p=at(0.1, size_ratio=4.0)), "density too high"),
        (dict(p=jg.Params(alpha=0.8, phi=0.0)), r"density n sigma\^2 > 0"),
        (dict(p=at(0.1, alpha=1.3)), r"alpha must be in \(0, 1\]"),
        (dict(p=at(0.1, mass_ratio=-1.0)), "mass_ratio must be"),
        (dict(engine="cuda"), "engine must be 'numba' or 'jax'"),
        (dict(max_lag=0.0), r"max_lag must be in \(0, duration=1\]"),
        (dict(max_lag=2.0), r"max_lag must be in \(0, duration=1\]"),
    ],
)
def test_bad_input(kw, text):
    kw = dict(kw)
    p = kw.pop("p", at(0.1))
    with pytest.raises(ValueError, match=text):
        md.run(p, **{**dict(particles=100, tracers=2, duration=1), **kw})


def test_overlapping_positions_are_rejected():
    p = at(0.001)
    config = md.make_config(p, particles=2, tracers=1, occupancy=0.01)
    with pytest.raises(ValueError, match="overlap"):
        md.from_positions(
            p, config, np.array([[1.0, 1.0], [1.5, 1.0], [9.0, 9.0]]), np.zeros((3, 2))
        )


def test_md_cli_json_and_seed():
    from conftest import run_cli, run_cli_process

    args = ["md", "--alpha", "0.8", "--lam", "2", "--density", "0.2", "--particles", "120",
            "--tracers", "2", "--replicas", "2", "--duration", "3", "--equilibration",
            "1", "--seed", "7", "--json"]  # fmt: skip
    out = run_cli_process(*args)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    keys = {"D0", "D0_err", "delta_star", "gamma0", "a2", "collisions", "wall_s",
            "collisions_per_s", "p_star", "collision_frequency", "theory_D0", "gamma0_err",
            "a2_err", "b2", "b2_err", "params", "theory", "converged",
            "equilibration_s"}  # fmt: skip
    assert keys <= set(r) and r["collisions"] > 300
    assert math.isfinite(r["b2"]) and r["b2_err"] > 0  # over the 2 replicas
    assert set(r["theory"]) == set(r["converged"]) - {"order", "settled", "converged"}
    assert r["params"]["n_sigma2"] == pytest.approx(0.2) and r["params"]["lam"] == 2.0
    assert json.loads(run_cli(*args).stdout)["D0"] == r["D0"]  # same seed, same numbers


@pytest.mark.parametrize("flag,engine", [([], None), (["--engine", "jax"], "jax")])
def test_md_cli_engine_option(monkeypatch, capsys, flag, engine):
    from jaxgran import cli

    seen = {}

    def run(p, **kw):  # stands in for md.run: records what the CLI passes
        seen.update(kw)
        raise ValueError("recorded")

    monkeypatch.setattr(md, "run", run)
    assert cli.main(["md", "--alpha", "0.8", "--density", "0.1", *flag]) == 2
    assert seen["engine"] == engine and "recorded" in capsys.readouterr().err


@pytest.mark.slow  # long statistics; .ci/run runs it
def test_md_figures_write_their_numbers(tmp_path, monkeypatch):
    import pandas as pd

    from jaxgran import figures

    tiny = dict(particles=200, tracers=2, replicas=2, duration=6, equilibration=1,
                max_lag=None)  # fmt: skip
    monkeypatch.setattr(figures.protocols, "MD_DENSITIES_I", (0.1,))
    monkeypatch.setattr(figures.protocols, "MSD_SIZES", ((200, 1), (300, 2)))
    monkeypatch.setattr(figures.protocols, "SONINE_ORDER", 2)  # the converged columns: cheap
    monkeypatch.setattr(figures.protocols, "MD_DENSITIES_III", (0.1, 0.2))
    # an earlier DSMC run of fig.simcaseI: its rows are kept when only MD is rerun
    figures.fig_simcaseI(str(tmp_path), methods=("DSMC",), particles=100, tracers=8,
                         replicas=1, duration=2, equilibration=1)  # fmt: skip
    dsmc_rows = (tmp_path / "fig.simcaseI.csv").read_text().splitlines()
    figures.fig_simcaseI(str(tmp_path), methods=("MD",), **tiny)
    lines = (tmp_path / "fig.simcaseI.csv").read_text().splitlines()
    assert [x for x in lines if ",DSMC," in x] == dsmc_rows[1:]  # kept verbatim (ints stay ints)
    figures.fig_simcaseIII(str(tmp_path), **tiny)
    figures.fig_msd(str(tmp_path), **{**tiny, "duration": 12})
    figures.fig_cloud(str(tmp_path), **{**tiny, "duration": 12})  # fig.MSD's runs
    figures.fig_msd_size(str(tmp_path), **{**tiny, "duration": 12})
    for label in ("fig.simcaseI", "fig.simcaseIII", "fig.MSD", "fig.cloud", "fig.MSD_size"):
        assert (tmp_path / f"{label}.png").stat().st_size > 1000
    one = pd.read_csv(tmp_path / "fig.simcaseI.csv")
    three = pd.read_csv(tmp_path / "fig.simcaseIII.csv")
    assert list(three.n_sigma2) == [0.1, 0.2] and (three.alpha == 0.4).all()
    assert sorted(one.method.unique()) == ["DSMC", "MD"] and len(one) == 18 + 17
    for r in one.itertuples():
        p = jg.Params(alpha=r.alpha, lam=r.lam, phi=jg.solid_fraction(r.n_sigma2))
        np.testing.assert_allclose(r.theory_D0, jg.D0(p), rtol=1e-12)
        if (r.method, r.alpha, r.lam) == ("MD", 0.4, 4.0):  # case III's row, from its runs
            same = three[three.n_sigma2 == r.n_sigma2].iloc[0]
            assert (r.D0, r.ratio, r.particles) == (same.D0, same.ratio, same.particles)
            continue
        same = (one.method == r.method) & (one.alpha == 1.0)  # MD: one elastic reference
        ref = one[same & ((one.lam == r.lam) | (one.method == "MD"))].iloc[0]
        np.testing.assert_allclose(r.ratio, r.D0 / ref.D0, rtol=1e-12)
    cloud = pd.read_csv(tmp_path / "fig.cloud.csv")
    assert sorted(cloud.alpha.unique()) == [0.2, 0.5, 0.8] and (cloud.r >= 1).all()
    assert np.isfinite(cloud[["n_tracer", "T_gas", "dn_near", "dT_near"]].to_numpy()).all()
    size = pd.read_csv(tmp_path / "fig.MSD_size.csv")
    assert list(zip(size.particles, size.tracers)) == [(200, 1), (300, 2)]
    assert np.isfinite(size[["D0", "z"]].to_numpy()).all()
    msd = pd.read_csv(tmp_path / "fig.MSD.csv")
    curve, local = msd[msd.msd.notna()], msd[msd.D_local.notna()]
    assert sorted(msd.alpha.unique()) == [0.2, 0.5, 0.8] and (curve.msd > 0).all()
    assert len(local) == len(curve) - 3 * 4  # the local slope: 5-lag windows, per alpha
    gk = msd[msd.D_green_kubo.notna()]
    assert len(gk) == len(curve) and np.isfinite(gk.vacf).all()


@pytest.mark.slow  # long statistics; .ci/run runs it
def test_green_kubo_of_an_elastic_gas_equals_the_msd_diffusion():
    """Elastic hard disks (40 tracers identical to the gas): the Green–Kubo D0*(t), the VACF's
    running integral, averaged over the MSD fit's window (d MSD/dt = 4 D_GK(t): the fitted slope
    averages it there), equals the MSD's D0* within 3 standard errors of their difference over
    replicas (the two come from the same trajectories)."""
    p = at(0.2, alpha=1.0)
    kw = dict(particles=400, tracers=40, replicas=4, duration=60, equilibration=5, key=3)
    (r,), state, config = md.run(p, **kw)
    assert r["vacf_lags"][0] > 0 and r["vacf"][0] > 0.5 * 2 * r["T"]  # C(t) ≈ ⟨v²⟩ e^(−t/τ_v)
    assert abs(r["vacf"][-1]) < 0.05 * r["vacf"][0]  # decorrelated at the longest lag
    window = r["vacf_lags"] >= 0.2 * r["vacf_lags"].max()  # fit_D0's default window
    diff = []
    for k in range(kw["replicas"]):
        rk = md.measure(jax.tree_util.tree_map(lambda x, k=k: x[0, k], state), config)
        diff.append(np.mean(rk["D0_green_kubo_t"][window]) - rk["D0"])
    mean_gk = np.mean(r["D0_green_kubo_t"][window])
    assert abs(mean_gk - r["D0"]) < 3 * np.std(diff, ddof=1) / math.sqrt(len(diff))
    assert abs(mean_gk / r["theory_D0"] - 1) < 0.2


def test_green_kubo_integrates_a_known_vacf():
    """green_kubo on an exponential VACF v² e^(−t/τ) sampled on a log lag grid: D → v²τ/2
    (d = 2), reduced like D0*."""
    from jaxgran.sim import observables as obs

    grid = obs.LagGrid(lags=obs.log_lags(2000), origin_every=10, groups=2)
    lag_t = np.asarray(grid.lags) * 0.01
    v2, tau, tracers = 1.3, 0.7, 4
    curve = v2 * np.exp(-lag_t / tau)
    sums = np.repeat(curve[:, None], tracers, 1) * 3.0  # three origins at every lag
    vacf = obs.VACF(None, None, sums, np.full(len(lag_t), 3.0))
    d0, err, t, c, running = obs.green_kubo(lag_t, vacf, grid, tracers, v2=v2, T=0.5,
                                            mass_ratio=1.0, n_sigma2=1.0)  # fmt: skip
    np.testing.assert_allclose(c, curve, rtol=1e-12)
    # (trapezoids on the log grid: ~1e-3 off at spacings up to 0.1 τ around t ~ τ)
    np.testing.assert_allclose(d0, v2 * tau / 2 * math.sqrt(2 * 0.5) / 0.5, rtol=5e-3)
    assert err == 0.0 and np.all(np.diff(running) >= 0)


def test_profile_bins_gas_particles_by_minimum_image_distance():
    """Three gas disks and one tracer at known places in a box of side 20: the tracer's
    neighbours land in the bins of their (minimum-image) distances; a centre never counts
    itself, nor a gas centre the tracer."""
    from jaxgran.sim.md import jax_engine

    p = jg.Params(alpha=1.0, phi=jg.solid_fraction(3 / 400))
    config = md.make_config(p, particles=3, tracers=1, occupancy=0.01, cloud_bins=8,
                            cloud_width=0.5, cloud_centres=1)  # fmt: skip
    r = np.array([[2.0, 2.0], [2.0, 3.3], [19.0, 2.0], [3.6, 2.0]])  # gas 0, 1, 2; tracer
    v2 = np.array([1.0, 2.0, 3.0, 4.0])
    box = float(md.model(p, config).box)
    assert box == 20.0
    around = jax_engine.profile(jnp.asarray(r), jnp.asarray(v2), np.array([3]), box, config)
    # distances from the tracer: 1.6 (bin 3), √(1.6² + 1.3²) = 2.06 (bin 4), 4.6 (past bin 7)
    np.testing.assert_array_equal(around[0], [0, 0, 0, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(around[1], [0, 0, 0, 1, 2, 0, 0, 0])
    # from gas 0: gas 1 at 1.3 (bin 2), gas 2 at 3.0 through the wall (bin 6)
    around = jax_engine.profile(jnp.asarray(r), jnp.asarray(v2), np.array([0]), box, config)
    np.testing.assert_array_equal(around[0], [0, 0, 1, 0, 0, 0, 1, 0])


def test_radial_profiles_of_a_uniform_gas_are_flat():
    """Elastic disks with tracers that are mechanically gas particles (Δ = 0, ω = μ = 1): the
    gas temperature around tracers and around gas particles is T at every distance (velocities
    and positions are independent in equilibrium), the two density profiles agree, and beyond
    3σ the density is n: in every bin within 5 standard errors over the replicas, and the mean
    square of those z below 2 (1.15 expected: Student's t of 15 degrees of freedom). The
    tracers' kurtosis b2 is that of equilibrium, 0 (to O(1/N) in a closed box), within 5
    standard errors over the replicas (measured 0.004 ± 0.013; the mean of each sample's
    kurtosis of its 8 tracers gave −0.104 ± 0.010, its bias −1/9)."""
    p = at(0.05, alpha=1.0, lam=4.0)
    kw = dict(particles=400, tracers=8, replicas=16, duration=30, equilibration=2, key=5)
    (r,), _, _ = md.run(p, **kw)
    assert 0 < r["b2_err"] < 0.02 and abs(r["b2"]) < min(5 * r["b2_err"], 0.05), r["b2"]
    assert r["cloud_r"][0] == 1.125 and r["cloud_r"][-1] == 11.875  # contact to 12σ
    z = {
        "T tracer": (r["cloud_T_tracer"] - r["T"]) / r["cloud_T_tracer_err"],
        "T gas": (r["cloud_T_gas"] - r["T"]) / r["cloud_T_gas_err"],
        "n tracer - n gas": (r["cloud_n_tracer"] - r["cloud_n_gas"])
        / np.hypot(r["cloud_n_tracer_err"], r["cloud_n_gas_err"]),
    }
    far = r["cloud_r"] > 3
    z["n far"] = (r["cloud_n_gas"][far] - 0.05) / r["cloud_n_gas_err"][far]
    for name, x in z.items():
        assert np.all(np.abs(x) < 5.0) and np.mean(x**2) < 2.0, (name, x)


@pytest.mark.slow  # a JAX-engine compile; by default the profiles are checked against closed forms
def test_numba_profiles_from_the_cells_in_reach_equal_the_jax_profiles():
    """In a box of 31 × 31 cells the numba engine bins only the 9 × 9 cells around each centre
    (12σ of bins); the JAX engine bins every gas particle: the same profiles."""
    p = at(0.05, alpha=0.6, lam=4.0)
    config = md.make_config(p, particles=1000, tracers=3, max_lag=20)
    assert config.grid == 31
    s0 = md.init(p, config, jax.random.PRNGKey(2))
    a, b = advance(s0, config, 1), md.advance(s0, config, 1, engine="numba")
    assert float(a.cloud.samples) == 1 and float(np.sum(a.cloud.counts)) > 100  # ~7 π 12² n
    np.testing.assert_array_equal(np.asarray(b.cloud.counts), np.asarray(a.cloud.counts))
    np.testing.assert_allclose(np.asarray(b.cloud.v2), np.asarray(a.cloud.v2), rtol=1e-12)
