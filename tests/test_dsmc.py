"""DSMC of the Δ-model: collision rules, conservation, steady state, diffusion, determinism."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran import dsmc
from jaxgran.collisions import collide_gas, collide_tracer
from jaxgran.sim.dsmc import jax_engine

ENGINES = ["numba", "jax"]
# statistics of the JAX engine with -m slow (its events are the numba engine's, tested here)
STATISTICS = ["numba", pytest.param("jax", marks=pytest.mark.slow)]
_jax_advance = jax.jit(dsmc.advance, static_argnums=(1, 2))  # engine="jax"


def dilute(n_sigma2=0.1, **kw):
    return jg.Params(phi=jg.solid_fraction(n_sigma2), **kw)


@pytest.mark.parametrize("alpha,delta", [(1.0, 0.0), (0.7, 0.3)])
def test_one_gas_collision_eq_1_4(alpha, delta):
    rng = np.random.default_rng(1)
    v1, v2 = rng.normal(size=(2, 50, 2))
    angle = rng.uniform(0, 2 * np.pi, 50)
    sigma = np.stack([np.cos(angle), np.sin(angle)], -1)
    w1, w2 = collide_gas(v1, v2, sigma, alpha, delta)
    s, s_after = np.sum(sigma * (v1 - v2), -1), np.sum(sigma * (w1 - w2), -1)
    np.testing.assert_allclose(s_after, -alpha * s - 2 * delta, atol=1e-14)
    np.testing.assert_allclose(w1 + w2, v1 + v2, atol=1e-14)  # momentum
    tangent = np.stack([-sigma[:, 1], sigma[:, 0]], -1)
    np.testing.assert_allclose(
        np.sum(tangent * (w1 - w2), -1), np.sum(tangent * (v1 - v2), -1), atol=1e-14
    )
    if alpha == 1 and delta == 0:
        np.testing.assert_allclose(np.sum(w1**2 + w2**2, -1), np.sum(v1**2 + v2**2, -1), rtol=1e-14)


def test_one_tracer_collision_eq_2_2_4bis():
    rng = np.random.default_rng(2)
    v1, v2 = rng.normal(size=(2, 50, 2))
    angle = rng.uniform(0, 2 * np.pi, 50)
    sigma = np.stack([np.cos(angle), np.sin(angle)], -1)
    mu, alpha0, delta0 = 3.0, 0.6, 0.4
    M, M0 = 1 / (1 + mu), mu / (1 + mu)
    w1, w2 = collide_tracer(v1, v2, sigma, alpha0, delta0, M, M0)
    s, s_after = np.sum(sigma * (v1 - v2), -1), np.sum(sigma * (w1 - w2), -1)
    np.testing.assert_allclose(s_after, -alpha0 * s - 2 * delta0, atol=1e-14)
    np.testing.assert_allclose(mu * w1 + w2, mu * v1 + v2, atol=1e-13)  # m0 v1 + m v2


def advance(s, cfg, steps, engine):
    """``steps`` steps of one replica by ``engine``."""
    return _jax_advance(s, cfg, steps) if engine == "jax" else dsmc.advance(s, cfg, steps, "numba")


def small_run(p, engine, n=300, tracers=40, steps=300, key=0):
    cfg = dsmc.make_config(p, particles=n, tracers=tracers, max_lag=100)
    s = dsmc.init(p, cfg, jax.random.PRNGKey(key))
    return cfg, s, advance(s, cfg, steps, engine)


@pytest.mark.parametrize("engine", ENGINES)
def test_gas_conserves_momentum_and_elastic_energy(engine):
    cfg, s0, s = small_run(dilute(alpha=1.0), engine)
    assert int(s.tally.collisions_gg) > 300
    np.testing.assert_allclose(s.v.sum(0), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(s.v**2), np.sum(s0.v**2), rtol=1e-12)
    cfg, s0, s = small_run(dilute(alpha=0.6, mass_ratio=2.0, lam=3.0), engine)
    np.testing.assert_allclose(s.v.sum(0), 0.0, atol=1e-12)  # tracers do not kick the gas
    assert int(s.tally.violations) == 0 and int(s.tally.collisions_tg) > 100


@pytest.mark.parametrize("engine", ENGINES)
def test_running_moments_and_speed_bounds_follow_the_velocities(engine):
    """Between the exact recomputations (once per mean free time) the gas moments are updated
    collision by collision and the speed bounds only grow."""
    cfg, s0, s = small_run(dilute(alpha=0.7, mass_ratio=2.0, lam=2.0), engine, steps=321)
    v2 = np.sum(np.asarray(s.vel) ** 2, 1)
    N, bound = cfg.particles, s.particles.speed2_bound
    exact = [v2[:N].sum(), np.sum(v2[:N] ** 2), v2[N:].sum(), np.sum(v2[N:] ** 2)]
    np.testing.assert_allclose(s.particles.moments, exact, rtol=1e-11)
    # (to the last bit: XLA may round |v|² = vx² + vy² with a fused multiply-add)
    assert bound[0] >= v2[:N].max() * (1 - 1e-15) and bound[1] >= v2[N:].max() * (1 - 1e-15)
    assert bound[0] <= 1.5 * v2[:N].max()  # (and not far above)


@pytest.mark.parametrize("engine", ENGINES)
def test_kick_mode_conserves_total_momentum(engine):
    p = dilute(alpha=0.8, mass_ratio=2.5, lam=2.0)
    cfg = dsmc.make_config(p, particles=300, tracers=1, kick=True, max_lag=100)
    s0 = dsmc.init(p, cfg, jax.random.PRNGKey(4))
    s = advance(s0, cfg, 2000, engine)
    assert int(s.tally.collisions_tg) > 10
    total = lambda st: np.asarray(st.v.sum(0) + 2.5 * st.vt.sum(0))
    np.testing.assert_allclose(total(s), total(s0), atol=1e-11)


def long_step(kick, carry, key):
    """One long step (dt = τ) of few particles, so that many candidates share a particle and
    need several chunks: the initial state, config, the JAX rounds' (velocities, tally, carry),
    the majorants, the candidate counts and the step's candidates (kind, a, b, u) in slot
    order."""
    p = dilute(alpha=0.7, mass_ratio=2.0, lam=1.5)
    cfg = dsmc.make_config(
        p, particles=40, tracers=1 if kick else 8, kick=kick, max_lag=10, steps_per_collision=1
    )
    cfg = dataclasses.replace(cfg, width_gg=16, width_tg=4)
    s = dsmc.init(p, cfg, jax.random.PRNGKey(5))
    s = dataclasses.replace(s, carry=jnp.array(carry))
    key = jax.random.PRNGKey(key)
    rounds = jax_engine._collide_all(s, cfg, key)
    m, Kg, Kt = s.model, cfg.width_gg, cfg.width_tg
    w, w0 = map(float, jax_engine._majorants(s))
    n = np.floor(np.array([float(m.rate_gg) * w, float(m.rate_tg) * w0]) + carry)
    candidates = []
    for c in range(int(max(np.ceil(n[0] / Kg), np.ceil(n[1] / Kt)))):
        a, b, u = map(np.asarray, jax_engine._draw(jax.random.fold_in(key, c), cfg))
        for k in range(Kg + Kt):
            kind, index = (0, c * Kg + k) if k < Kg else (1, c * Kt + k - Kg)
            if index < n[kind]:
                candidates.append((kind, a[k], b[k], u[k]))
    return s, cfg, rounds, (w, w0), n, candidates


@pytest.mark.parametrize("kick", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_same_candidates_as_a_sequential_loop(kick):
    """The parallel rounds give exactly the result of processing the slots one by one."""
    s, cfg, (vel, tally, carry), (w, w0), n, candidates = long_step(kick, (0.7, 0.2), 6)
    # the same draws, processed one by one in numpy
    m, N = s.model, cfg.particles
    bound = np.sqrt(np.asarray(s.particles.speed2_bound))
    majorants = 2 * bound[0] + 2 * float(m.delta), bound[1] + bound[0] + 2 * float(m.delta0)
    np.testing.assert_allclose((w, w0), majorants, rtol=1e-15)
    V = np.array(s.vel)
    hits = [0, 0]
    for kind, a, b, u in candidates:
        g = V[a] - V[b]
        speed = np.sqrt(g @ g)
        r = u * (w if kind == 0 else w0)
        if not r < speed:
            continue
        sig = np.asarray(jax_engine._unit_vector(g, speed, 2 * r / speed - 1))
        if kind == 0:
            new = collide_gas(V[a], V[b], sig, float(m.alpha), float(m.delta))
        else:
            new = collide_tracer(
                V[a], V[b], sig, float(m.alpha0), float(m.delta0), float(m.M), float(m.M0)
            )
            new = new if kick else (new[0], V[b])
        V[a], V[b] = map(np.asarray, new)
        hits[kind] += 1
    assert n[0] > cfg.width_gg  # several chunks
    assert hits[0] > 3 and hits[1] > (0 if kick else 3)
    assert (hits[0], hits[1]) == (int(tally.gg), int(tally.tg))
    np.testing.assert_allclose(vel, V, rtol=1e-13, atol=1e-14)
    expected = np.array([float(m.rate_gg) * w, float(m.rate_tg) * w0]) + [0.7, 0.2]
    np.testing.assert_allclose(carry, expected - n, rtol=1e-12)
    # the running moments (Σ|v|², Σ|v|⁴ of the gas and of the tracers) follow the velocities
    v2, v2_0 = np.sum(V**2, 1), np.sum(np.asarray(s.vel) ** 2, 1)
    change = [np.sum(v2[:N] - v2_0[:N]), np.sum(v2[:N] ** 2 - v2_0[:N] ** 2)]
    change += [np.sum(v2[N:] - v2_0[N:]), np.sum(v2[N:] ** 2 - v2_0[N:] ** 2)]
    np.testing.assert_allclose(tally.moments, change, rtol=1e-10)


@pytest.mark.parametrize("kick", [False, True])
def test_numba_candidate_kernel_equals_the_jax_rounds(kick):
    """The engines' equivalence where it can be exact: given the JAX engine's candidates of a
    step, in its slot order, the numba engine's candidate kernel (the one its step loop calls)
    makes exactly the JAX rounds' accept/reject decisions and counts, and their velocities to
    round-off (XLA fuses the arithmetic differently: ~1e-14). The engines draw different random
    numbers, so whole runs are compared statistically (below)."""
    from jaxgran.sim.dsmc import numba_engine

    s, cfg, (vel, tally, _), (w, w0), _, candidates = long_step(kick, (0.0, 0.0), 7)
    m, N = s.model, cfg.particles
    V, acc, hits, bad = np.array(s.vel), np.zeros(6), [0, 0], 0
    for kind, a, b, u in candidates:
        maj = w if kind == 0 else w0
        coefs = (
            (float(m.alpha), float(m.delta), 0.5, 0.5)
            if kind == 0
            else (float(m.alpha0), float(m.delta0), float(m.M), float(m.M0) * kick)
        )
        out = numba_engine._candidate(V, a, b, u * maj, maj, *coefs, N, acc)
        hits[kind] += out & 1
        bad += out >> 1
    assert hits[0] > 3 and hits[1] > 0
    assert (hits[0], hits[1], bad) == (int(tally.gg), int(tally.tg), int(tally.bad))
    np.testing.assert_allclose(V, np.asarray(vel), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(acc[:4], tally.moments, rtol=1e-11)
    np.testing.assert_allclose(acc[4:], tally.speed2, rtol=1e-12)


def test_numba_observables_are_the_shared_records_of_its_own_steps():
    """The numba engine folds its observables inside its step loop (handing its raw samples to
    the shared records instead ran 1.3-3.6x slower: benchmarks/README.md). What it folds is
    what the shared ``snapshot`` and ``observe`` (the JAX engine's) record from the same
    steps: its MSD, running sums, kurtosis and histograms, to round-off."""
    from jaxgran.sim.dsmc.state import observe, snapshot

    p = dilute(alpha=0.7, lam=2.0)
    cfg = dsmc.make_config(p, particles=60, tracers=8, max_lag=12, steps_per_collision=4)
    snap, obs = jax.jit(snapshot, static_argnums=1), jax.jit(observe, static_argnums=1)
    s = shadow = dsmc.init(p, cfg, jax.random.PRNGKey(3))
    for k in range(1, 41):
        s = dsmc.advance(s, cfg, 1, engine="numba")
        folded = dict(msd=shadow.msd, sums=shadow.sums, distributions=shadow.distributions)
        shadow = dataclasses.replace(s, **folded)  # the step's particles, the shared records'
        shadow = obs(snap(shadow, cfg) if k % 4 == 0 else shadow, cfg)
    assert int(s.tally.collisions_tg) > 20 and float(s.distributions.snapshots) == 10
    assert float(s.msd.count[-1]) > 0  # the largest lag was recorded
    records = lambda t: jax.tree_util.tree_leaves((t.msd, t.sums, t.distributions))
    for x, y in zip(records(s), records(shadow)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-13)


@pytest.mark.slow  # long statistics; .ci/run runs it
def test_numba_and_jax_engines_agree_in_distribution():
    """Whole runs of the two engines (12 replicas each, different random numbers): the
    per-replica γ0, Δ*, a2, D0* and collision frequency agree within 3 standard errors of
    their difference (five quantities at 2σ would fail one honest run in four)."""
    p = dilute(0.2, alpha=0.7, size_ratio=1.5, mass_ratio=2.0, lam=2.0)
    kw = dict(particles=400, tracers=64, replicas=12, duration=80, equilibration=10, key=1)
    names = ("gamma0", "delta_star", "a2", "D0", "collision_frequency")
    per = {}
    for engine in ENGINES:
        _, state, cfg = dsmc.run(p, engine=engine, **kw)
        rows = [dsmc.measure(jax.tree_util.tree_map(lambda x, r=r: x[0, r], state), cfg)
                for r in range(kw["replicas"])]  # fmt: skip
        per[engine] = {q: np.array([row[q] for row in rows]) for q in names}
    for q in names:
        a, b = per["numba"][q], per["jax"][q]
        se = math.hypot(a.std(ddof=1) / math.sqrt(a.size), b.std(ddof=1) / math.sqrt(b.size))
        assert abs(a.mean() - b.mean()) < 3 * se, (q, a.mean(), b.mean(), se)


@pytest.mark.parametrize("engine", STATISTICS)
def test_elastic_collision_frequency_is_enskog(engine):
    res, _, _ = dsmc.run(dilute(0.2, alpha=1.0), particles=500, tracers=8, replicas=4,
                         duration=100, equilibration=5, engine=engine)  # fmt: skip
    r = res[0]
    enskog = math.sqrt(2 * math.pi) * jg.chi(jg.solid_fraction(0.2)) * 0.2 * math.sqrt(2 * r["T"])
    assert abs(r["collision_frequency"] / enskog - 1) < 0.02
    assert r["violations"] == 0


@pytest.mark.parametrize("engine", STATISTICS)
def test_steady_state_delta_star_and_gamma0(engine):
    p = dilute(alpha=0.8, size_ratio=2.0, mass_ratio=4.0)
    res, _, _ = dsmc.run(p, particles=1000, tracers=200, replicas=2, duration=100,
                         equilibration=20, engine=engine)  # fmt: skip
    r = res[0]
    assert abs(r["delta_star"] / jg.delta_star(0.8) - 1) < 0.03
    assert abs(r["gamma0"] / jg.gamma0(p) - 1) < 0.04


# the JAX engine's 36 s run in slow; its steps are the numba engine's (the candidate kernel
# test above) and its whole runs agree in distribution (slow, above)
@pytest.mark.parametrize("engine", ["numba", pytest.param("jax", marks=pytest.mark.slow)])
def test_elastic_tracer_diffusion_matches_first_sonine(engine):
    """Elastic disks: the first Sonine D0* is ~3% below the exact (DSMC) value."""
    res, _, _ = dsmc.run(
        dilute(alpha=1.0),
        particles=500,
        tracers=4000,
        replicas=8,  # (four seeds: +1.8…+3.1% ± 0.6%; with 2 replicas of 400 τ, ± 1%)
        duration=200,
        equilibration=5,
        engine=engine,
    )
    r = res[0]
    assert r["D0_err"] < 0.008 * r["D0"]
    assert abs(r["D0"] / r["theory_D0"] - 1) < 0.05


@pytest.mark.slow  # JAX-engine compiles; by default the numba batch test and the candidate kernels
def test_same_seed_same_numbers_and_vmap_equals_separate_runs():
    p = dilute(alpha=0.7, lam=2.0)
    cfg = dsmc.make_config(p, particles=100, tracers=16, max_lag=50)
    keys = jax.random.split(jax.random.PRNGKey(9), 3)
    separate = [_jax_advance(dsmc.init(p, cfg, k), cfg, 150) for k in keys]
    batched = jax.jit(jax.vmap(lambda k: dsmc.advance(dsmc.init(p, cfg, k), cfg, 150)))(keys)
    for i, s in enumerate(separate):  # the same collisions; floats equal up to XLA's reordering
        for a, b in zip(jax.tree_util.tree_leaves(s), jax.tree_util.tree_leaves(batched)):
            a, b = np.asarray(a), np.asarray(b)[i]
            if np.issubdtype(a.dtype, np.integer):
                np.testing.assert_array_equal(a, b)
            else:
                np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)
    assert int(separate[0].tally.collisions_gg) > 50
    again = _jax_advance(dsmc.init(p, cfg, keys[0]), cfg, 150)
    np.testing.assert_array_equal(again.v, separate[0].v)


def test_numba_batch_equals_separate_runs_and_same_seed_same_numbers():
    """Each replica's random numbers depend only on its key and step: a batch equals its
    replicas run one by one, bit for bit, and a run split in two equals it in one piece."""
    p = dilute(alpha=0.7, lam=2.0)
    cfg = dsmc.make_config(p, particles=100, tracers=16, max_lag=50)
    keys = jax.random.split(jax.random.PRNGKey(9), 3)
    batch = jax.vmap(lambda k: dsmc.init(p, cfg, k))(keys)
    together = dsmc.advance(batch, cfg, 150, engine="numba")
    halves = dsmc.advance(dsmc.advance(batch, cfg, 70, "numba"), cfg, 80, "numba")
    for i, k in enumerate(keys):
        alone = dsmc.advance(dsmc.init(p, cfg, k), cfg, 150, engine="numba")
        for x, y, z in zip(*map(jax.tree_util.tree_leaves, (alone, together, halves))):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y)[i])
            np.testing.assert_array_equal(np.asarray(x), np.asarray(z)[i])
    assert int(together.tally.collisions_gg[0]) > 50


def test_vectorized_over_parameter_points():
    p = dilute(alpha=jnp.array([0.6, 1.0]), lam=jnp.array([4.0, 1.0]))
    res, _, _ = dsmc.run(p, particles=200, tracers=16, duration=10, equilibration=2)
    assert len(res) == 2 and res[1]["delta_star"] == 0.0 and res[0]["delta_star"] > 0.2


@pytest.mark.parametrize(
    "kw,text",
    [
        (dict(particles=1), "particles must be >= 2"),
        (dict(tracers=0), "tracers must be >= 1"),
        (dict(steps_per_tau=0), "no longer than the mean collision time"),
        (dict(kick=True, tracers=4), "needs tracers = 1"),
        (dict(duration=-1), "duration must be a number of mean free times > 0"),
        (dict(replicas=0), "replicas must be an integer >= 1"),
        (dict(p=jg.Params(alpha=0.8, phi=0.0)), r"density n sigma\^2 > 0"),
    ],
)
def test_bad_input(kw, text):
    kw = dict(kw)
    p = kw.pop("p", dilute(alpha=0.8))
    with pytest.raises(ValueError, match=text):
        dsmc.run(p, **{**dict(particles=50, tracers=8, duration=1), **kw})


def test_bad_params():
    with pytest.raises(ValueError, match="alpha must be in"):
        dsmc.run(dilute(alpha=1.3), particles=50, tracers=8, duration=1)


def test_dsmc_cli_json_and_seed():
    import json

    from conftest import run_cli, run_cli_process

    args = [
        "dsmc",
        "--alpha",
        "0.8",
        "--size-ratio",
        "1.5",
        "--mass-ratio",
        "2",
        "--lam",
        "2",
        "--density",
        "0.2",
        "--particles",
        "200",
        "--tracers",
        "16",
        "--replicas",
        "2",
        "--duration",
        "5",
        "--equilibration",
        "1",
        "--seed",
        "7",
        "--json",
    ]
    out = run_cli_process(*args)
    assert out.returncode == 0, out.stderr
    assert "\r" not in out.stderr and "ticks (100%)" in out.stderr  # progress lines, no \r
    r = json.loads(out.stdout)
    keys = {
        "D0",
        "D0_err",
        "delta_star",
        "gamma0",
        "a2",
        "collisions",
        "wall_s",
        "collisions_per_s",
        "startup_s",
        "equilibration_s",
        "gamma0_err",
        "a2_err",
        "b2",
        "b2_err",
    }
    assert keys <= set(r) and r["collisions"] > 1000 and r["engine"] == "numba"
    assert r["gamma0_err"] > 0 and r["a2_err"] > 0 and r["b2_err"] > 0  # over the 2 replicas
    # b2 ± b2_err from every step's running moments, as the MD's; a2_tracer: the snapshots
    assert abs(r["b2"] - r["converged"]["b2"]) < 5 * r["b2_err"] and math.isfinite(r["a2_tracer"])
    # the same run with --phi for --density: same seed, same numbers
    phi = float(jg.solid_fraction(0.2))
    same = [*args[: args.index("--density")], "--phi", repr(phi), *args[args.index("0.2") + 1 :]]
    again = json.loads(run_cli(*same).stdout)
    assert again["D0"] == r["D0"] and again["params"] == r["params"]
    p = jg.Params(alpha=0.8, size_ratio=1.5, mass_ratio=2.0, lam=2.0, phi=phi)
    np.testing.assert_allclose(r["theory_D0"], jg.D0(p), rtol=1e-12)
    assert r["params"] == {**{f: float(getattr(p.resolved(), f)) for f in jg.FIELDS},
                           "n_sigma2": pytest.approx(0.2, rel=1e-14)}  # fmt: skip
    s = jg.sonine.solve(p, 4, transport=False)  # the run's converged theory (one program)
    assert r["theory"] == {"D0": r["theory_D0"], "gamma0": pytest.approx(float(jg.gamma0(p))),
                           "delta_star": pytest.approx(float(jg.delta_star(0.8))),
                           "a2": 0.0, "b2": 0.0}  # fmt: skip
    assert r["converged"]["order"] == 4 and r["converged"]["b2"] == pytest.approx(float(s.b[0]))


def test_dsmc_figures_write_their_numbers(tmp_path, monkeypatch):
    import pandas as pd

    from jaxgran import figures

    monkeypatch.setattr(figures.protocols, "SONINE_ORDER", 2)  # the converged columns: cheap
    tiny = dict(particles=200, tracers=16, duration=10, equilibration=2)
    figures.fig_simcaseI(str(tmp_path), **tiny)
    assert (tmp_path / "fig.simcaseI.png").stat().st_size > 1000
    one = pd.read_csv(tmp_path / "fig.simcaseI.csv")
    assert len(one) == 18
    for r in one.itertuples():
        p = jg.Params(alpha=r.alpha, lam=r.lam, phi=jg.solid_fraction(r.n_sigma2))
        np.testing.assert_allclose(r.theory_D0, jg.D0(p), rtol=1e-12)
        ref = one[(one.lam == r.lam) & (one.alpha == 1.0)].iloc[0]
        np.testing.assert_allclose(r.ratio, r.D0 / ref.D0, rtol=1e-12)


@pytest.mark.slow  # two more figures' runs; fig.simcaseI's by default
def test_dsmc_figures_simcaseII_and_msd(tmp_path, monkeypatch):
    import pandas as pd

    from jaxgran import figures, sonine

    monkeypatch.setattr(figures.protocols, "SONINE_ORDER", 2)  # the converged columns: cheap
    tiny = dict(particles=200, tracers=16, duration=10, equilibration=2)
    figures.fig_simcaseII(str(tmp_path), **tiny)
    figures.fig_msd_dsmc(str(tmp_path), **tiny)
    for label in ("fig.simcaseII", "fig.MSD_dsmc"):
        assert (tmp_path / f"{label}.png").stat().st_size > 1000
    two = pd.read_csv(tmp_path / "fig.simcaseII.csv")
    np.testing.assert_allclose(two.mass_ratio, two.size_ratio**2)
    r = two.iloc[0]  # the converged columns are sonine.solve's
    s = sonine.solve(jg.Params(alpha=0.8, size_ratio=r.size_ratio, mass_ratio=r.mass_ratio,
                               phi=r.phi, lam=2.0), 2)  # fmt: skip
    np.testing.assert_allclose([r.theory_D0_sonine, r.theory_gamma0_sonine, r.theory_a2_sonine],
                               [s.D0, s.gamma0, s.a[0]], rtol=1e-10)  # fmt: skip
    msd = pd.read_csv(tmp_path / "fig.MSD_dsmc.csv")
    curve = msd[msd.msd.notna()]  # the other rows: the local slope
    assert set(msd.alpha) == {0.2, 0.5, 0.8} and (curve.msd > 0).all()
    assert (msd.D_local.notna() == msd.msd.isna()).all()


def test_default_engine_is_numba_on_a_cpu_and_jax_on_an_accelerator(monkeypatch):
    from jaxgran.sim import driver

    assert driver.check_engine(None) == "numba"  # this machine: JAX on the CPU
    monkeypatch.setattr(driver.jax, "default_backend", lambda: "gpu")
    assert driver.check_engine(None) == "jax" and driver.check_engine("numba") == "numba"
    with pytest.raises(ValueError, match="engine must be 'numba' or 'jax'"):
        driver.check_engine("cuda")


def test_one_engine_registry_and_one_default_rule(monkeypatch):
    """Every call without an engine gets the one rule's (a traced state: jax; a run between
    walls: numba, the one engine that runs them), and the CLI offers what the registry
    holds."""
    from jaxgran import cli
    from jaxgran.sim import engines

    for name in ("dsmc", "md"):  # every engine of every simulator provides the contract
        assert all(isinstance(e.load(name), engines.Engine) for e in engines.ENGINES.values())
    assert engines.default_engine(traced=True) == "jax"
    with pytest.raises(ValueError, match="a traced state needs engine='jax', got 'numba'"):
        engines.check_engine("numba", traced=True)
    with pytest.raises(ValueError, match="gravity needs engine='numba', got 'jax'"):
        engines.check_engine("jax", ("numba",), why="gravity")
    monkeypatch.setattr(engines.jax, "default_backend", lambda: "gpu")
    assert engines.default_engine() == "jax" and engines.default_engine(("numba",)) == "numba"
    other = dataclasses.replace(engines.ENGINES["jax"], name="other")
    monkeypatch.setitem(engines.ENGINES, "other", other)
    args = cli.build_parser().parse_args(["dsmc", "--alpha", "0.8", "--engine", "other"])
    assert args.engine == "other"
    with pytest.raises(ValueError, match="engine must be 'numba', 'jax' or 'other'"):
        engines.check_engine("cuda")


def test_the_numba_build_setting_is_checked(monkeypatch):
    import importlib

    from jaxgran.sim import numba_views

    monkeypatch.setenv("JAXGRAN_NUMBA_INLINE", "sometimes")
    with pytest.raises(ValueError, match="JAXGRAN_NUMBA_INLINE must be 'always' or 'never'"):
        importlib.reload(numba_views)
    monkeypatch.setenv("JAXGRAN_NUMBA_INLINE", "always")
    assert importlib.reload(numba_views).INLINE == "always"
    monkeypatch.undo()  # the session's build again, for engines imported after this test
    importlib.reload(numba_views)


def test_numba_views_are_the_state_fields():
    """The numba engines' replica views are generated from the states' dataclasses: every
    leaf of a DSMC state (the model's as Constants), an MD state's particles and events; two
    leaves of one name are refused."""
    from jaxgran.sim import numba_views
    from jaxgran.sim.dsmc import numba_engine
    from jaxgran.sim.md import numba_engine as md_engine
    from jaxgran.sim.md import state as md_state

    p = jg.Params(alpha=0.8, phi=jg.solid_fraction(0.1))
    cfg = dsmc.make_config(p, particles=50, tracers=2, max_lag=5)
    s = dsmc.init(p, cfg, jax.random.PRNGKey(0))
    viewed = {id(numba_views.field(s, path)) for path in numba_engine.VIEWS.values()}
    model = {id(getattr(s.model, f)) for f in numba_engine.Constants._fields}
    assert viewed | model == {id(x) for x in jax.tree_util.tree_leaves(s)}
    expected = [f.name for f in dataclasses.fields(md_state.Particles)]
    expected += ["ev_" + f.name for f in dataclasses.fields(md_state.Events)]
    assert list(md_engine.VIEWS) == expected
    with pytest.raises(ValueError, match="particles.cell and model.cell are both cell"):
        numba_views.leaves(md_state.State)
