"""Event-driven MD in gravity between hard walls (``md`` with ``gravity``): the parabolic
flight's roots, one wall hit and one cell crossing against closed forms, kinetic + potential
energy conserved, bad input refused, checkpoints that keep their gravity."""

import dataclasses
import json
from decimal import Decimal, getcontext

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran import md
from jaxgran.sim.md import geometry, kernels
from jaxgran.sim.md.state import wall_gap

G = 1.0  # m g σ / T_HSS
g = 0.5 * G  # in the simulation's units (T_HSS = 1/2)


def at(n_sigma2, **kw):
    return jg.Params(**{"alpha": 0.8, **kw}, phi=jg.solid_fraction(n_sigma2))


def exact_roots(h, v, g):
    """The first times of rising by h and of sinking by h, to 40 digits."""
    getcontext().prec = 40
    h, v, g = Decimal(h), Decimal(v), Decimal(g)
    rise = (v - (v * v - 2 * g * h).sqrt()) / g if v > 0 and v * v >= 2 * g * h else None
    fall = (v + (v * v + 2 * g * h).sqrt()) / g
    return rise, fall


@pytest.mark.parametrize(
    "h,v,grav",
    [
        (2.194, 2.0, 0.5),  # the crossing below
        (1e-6, 1e3, 1.0),  # v − √(v² − 2gh) would lose 9 digits here
        (0.3, 1e-3, 2.0),  # turns back before rising by h
        (1.3, -0.7, 0.5),  # moving down
        (1e-6, -1e3, 1.0),
        (1e-9, 1e-4, 1.0),
    ],
)
def test_parabolic_roots_are_the_closed_forms_without_cancellation(h, v, grav):
    rise, fall = exact_roots(h, v, grav)
    t_rise, t_fall = geometry.rise_time_scalar(h, v, grav), geometry.fall_time_scalar(h, v, grav)
    if rise is None:
        assert t_rise == np.inf
    else:
        np.testing.assert_allclose(t_rise, float(rise), rtol=4e-16)
    np.testing.assert_allclose(t_fall, float(fall), rtol=4e-16)
    # the array forms (JAX) are the same arithmetic
    arrays = [jnp.asarray(x) for x in (h, v, grav)]
    assert float(geometry.rise_time(*arrays)) == t_rise
    assert float(geometry.fall_time(*arrays)) == t_fall


@np.errstate(divide="ignore")  # (numpy scalars: the roots never reached divide by 0)
def test_without_gravity_the_roots_are_the_straight_flight():
    for h, v in ((0.7, 1.3), (2.5, 1e-3)):
        assert geometry.rise_time_scalar(h, v, 0.0) == h / v == geometry.exit_time_scalar(0, v, h)
        assert geometry.fall_time_scalar(h, -v, 0.0) == h / v
        assert geometry.fall_time_scalar(h, v, 0.0) == np.inf
        assert geometry.rise_time_scalar(h, -v, 0.0) == np.inf


def test_a_wall_hit_and_a_parabolic_crossing_against_closed_forms():
    """Three disks far apart in a box of side 44.7 and 14 cells of side a = 3.19 per side, for
    4 time units: gas disk 0 dropped from rest at y = 2.5 hits the floor (at y = σ/2) at
    t_hit = √(2·2/g); gas disk 1 thrown up at 2 from y = 1 crosses into the second row of
    cells at t_c = 2h/(v + √(v² − 2gh)), h = a − 1, and is at its apex y = 5 at t = 4; the
    tracer, dropped from y = 21, crosses one row down."""
    p = at(0.001)
    config = md.make_config(p, particles=2, tracers=1, occupancy=0.01, gravity=G)
    a = float(md.model(p, config).cell)
    assert config.walls and config.grid == 14 and 3.1 < a < 3.2
    r = np.array([[5.0, 2.5], [20.0, 1.0], [35.0, 21.0]])
    v = np.array([[0.0, 0.0], [0.0, 2.0], [0.0, 0.0]])
    s = md.from_positions(p, config, r, v)
    t_hit = np.sqrt(2 * 2.0 / g)
    t_c = 2 * (a - 1.0) / (2.0 + np.sqrt(4.0 - 2 * g * (a - 1.0)))
    t_d = np.sqrt(2 * (21.0 - 6 * a) / g)
    # the first predictions (kernels.predict, for both engines)
    np.testing.assert_array_equal(s.events.kind, [kernels.WALL, kernels.CROSS_Y, kernels.CROSS_Y])
    np.testing.assert_allclose(s.events.time[:3], [t_hit, t_c, t_d], rtol=1e-14)
    s = dataclasses.replace(s, model=dataclasses.replace(s.model, dt_sample=jnp.asarray(4.0)))
    s = md.advance(s, config, 1, engine="numba")
    t = s.tally
    assert (int(t.walls), int(t.crossings), int(t.collisions_gg + t.collisions_tg)) == (1, 2, 0)
    np.testing.assert_array_equal(np.asarray(s.particles.cell) // config.grid, [0, 1, 5])
    # the rows are re-anchored on the wall and on the cell's edge at the predicted times, so
    # a wrong time would show in the positions at t = 4
    tau = 4.0 - t_hit
    y = [0.5 + g * t_hit * tau - 0.5 * g * tau**2, 5.0, 21.0 - 0.5 * g * 16.0]
    vy = [g * t_hit - g * tau, 0.0, -g * 4.0]
    r1, v1, _ = md.per_particle(s)
    np.testing.assert_allclose(r1, np.c_[r[:, 0], y], rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(v1, np.c_[v[:, 0], vy], rtol=1e-14, atol=1e-14)


def energy(s, config):
    """Kinetic + potential energy Σ m (v²/2 + g y) of a synchronised state."""
    r, v, _ = md.per_particle(s)
    mass = np.r_[np.ones(config.particles), np.full(config.tracers, float(s.model.mass_ratio))]
    r, v = np.asarray(r), np.asarray(v)
    return float(np.sum(mass * (0.5 * np.sum(v**2, -1) + float(s.model.gravity) * r[:, 1])))


def test_elastic_energy_kinetic_plus_potential_is_conserved_over_1e5_events():
    p = at(0.2, alpha=1.0, alpha0=1.0, size_ratio=1.4, mass_ratio=2.0, lam=3.0)
    config = md.make_config(p, particles=300, tracers=4, gravity=G)
    s0 = md.init(p, config, jax.random.PRNGKey(1))
    s = md.advance(s0, config, 800, engine="numba")
    t = s.tally
    counts = [int(getattr(t, f)) for f in ("collisions_gg", "collisions_tg", "crossings",
                                           "walls", "stale")]  # fmt: skip
    assert sum(counts) > 100_000 and min(counts) > 0 and int(s.health.overflow) == 0
    np.testing.assert_allclose(energy(s, config), energy(s0, config), rtol=1e-12)
    _, v, _ = md.per_particle(s)
    np.testing.assert_allclose(np.sum(np.asarray(v)[:, 0] * np.r_[np.ones(300), 2 * np.ones(4)]),
                               0.0, atol=1e-10)  # fmt: skip  # x momentum: x is periodic
    assert float(md.min_gap(s, config)) > -1e-9 and float(wall_gap(s, config)) > -1e-9
    assert not np.any(np.asarray(s.particles.image)[:, 1])  # nobody went through a wall
    batch = jax.tree_util.tree_map(lambda x: np.asarray(x)[None, None], s)
    points = jax.tree_util.tree_map(np.atleast_1d, p)
    md.check_state(batch, points, config, 800, 0)  # a state a checkpoint may hold


@pytest.mark.parametrize(
    "kw,text",
    [
        (dict(gravity=0.0), "gravity must be a finite G = m g sigma / T > 0, got 0.0"),
        (dict(gravity=-1.0), "gravity must be a finite G = m g sigma / T > 0, got -1.0"),
        (dict(gravity=float("nan")), "gravity must be a finite"),
        (dict(gravity=1.0, engine="jax"), "gravity needs engine='numba'"),
        (dict(gravity=1.0, particles=8), "box too small for a cell list"),
    ],
)
def test_bad_input(kw, text):
    with pytest.raises(ValueError, match=text):
        md.run(at(0.1), **{**dict(particles=100, tracers=2, duration=1), **kw})


@pytest.mark.slow  # compiles the settled column's init; .ci/run runs it
def test_bad_config_and_states_are_refused():
    p = at(0.1)
    with pytest.raises(ValueError, match="gravity needs the walls"):
        md.make_config(p, particles=100, gravity=1.0, walls=False)
    config = md.make_config(p, particles=100, tracers=2, gravity=1.0)
    s = md.init(p, config, jax.random.PRNGKey(0))
    for run in (lambda: md.step(s, config), lambda: md.advance(s, config, 1, engine="jax")):
        with pytest.raises(ValueError, match="the JAX engine runs the periodic box only"):
            run()
    tiny = md.make_config(at(0.001), particles=2, tracers=1, occupancy=0.01, gravity=1.0)
    with pytest.raises(ValueError, match="crosses a wall"):
        md.from_positions(at(0.001), tiny, np.array([[5.0, 0.3], [20.0, 5.0], [35.0, 9.0]]),
                          np.zeros((3, 2)))  # fmt: skip


RUN = dict(particles=120, tracers=2, replicas=2, duration=4, equilibration=1,
           chunk=1, key=3)  # fmt: skip


def test_checkpoint_and_resume_in_gravity(tmp_path, monkeypatch):
    from conftest import interrupted_and_resumed

    p = at(0.2, alpha=0.7, lam=2.0)
    path = tmp_path / "ck.npz"
    (full, state_full), (resumed, state_resumed) = interrupted_and_resumed(
        md, p, dict(RUN, gravity=G), path, monkeypatch, interrupt_at=3
    )
    for a, b in zip(*(jax.tree_util.tree_leaves(x) for x in (state_full, state_resumed))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert resumed[0]["wall_hits"] == full[0]["wall_hits"] > 0 and full[0]["gravity"] == G
    with pytest.raises(ValueError, match="made with gravity=1.0, not 0.0"):
        md.run(p, resume=path, **RUN)  # a gravity checkpoint without gravity
    # and a checkpoint without gravity (its header; a run of its own would only add compiling)
    with np.load(path) as archive:
        arrays = dict(archive)
    header = json.loads(str(arrays["header"]))
    header["options"]["gravity"] = 0.0
    arrays["header"] = np.array(json.dumps(header))
    np.savez(tmp_path / "flat.npz", **arrays)
    with pytest.raises(ValueError, match="made with gravity=0.0, not 1.0"):
        md.run(p, resume=tmp_path / "flat.npz", **dict(RUN, gravity=G))


def test_profile_blocks_merge_in_pairs_when_full():
    from jaxgran.sim.md.state import Column

    config = md.Config(walls=True, column_bins=3, column_blocks=4)
    c = Column.empty(config, jnp.float64)
    for k in range(11):
        c = c.record(jnp.full((5, 3), float(k)))
    # 4 blocks of 1, then 2 (at the 5th sample), then 4 (at the 9th): 0+…+7 | 8+9+10
    assert (int(c.length), int(c.samples)) == (4, 11)
    np.testing.assert_array_equal(c.sums[:, 0, 0], [0 + 1 + 2 + 3, 4 + 5 + 6 + 7, 8 + 9 + 10, 0])


def test_profiles_in_y_of_a_run_in_gravity():
    p = at(0.05, alpha=0.8, size_ratio=2.0, mass_ratio=4.0)
    res, state, config = md.run(p, particles=200, tracers=4, replicas=2, duration=4,
                                equilibration=1, gravity=0.5, key=2)  # fmt: skip
    r, w = res[0], float(state.model.box[0, 0]) / config.column_bins
    box = float(state.model.box[0, 0])
    # every particle in one bin at every sample: the profiles integrate to N and N0
    np.testing.assert_allclose(np.sum(r["column_n"]) * box * w, config.particles, rtol=1e-12)
    np.testing.assert_allclose(np.sum(r["column_n0"]) * box * w, config.tracers, rtol=1e-12)
    np.testing.assert_allclose(r["column_y"], (np.arange(config.column_bins) + 0.5) * w)
    assert r["column_n"][1] > r["column_n"][-2] and np.all(np.isfinite(r["column_n_err"]))
    np.testing.assert_allclose(
        r["column_phi"], np.pi / 4 * (r["column_n"] + 4 * r["column_n0"]), rtol=1e-12
    )
    bottom = r["column_n"] > 0.5 * np.max(r["column_n"])  # well filled bins
    assert np.all(np.isfinite(r["column_T"][bottom]) & np.isfinite(r["column_T_err"][bottom]))
    # the pooled T of the profile is the run's T (both are m⟨v²⟩/d over the same samples)
    T_pool = np.sum(r["column_T"] * r["column_n"], where=r["column_n"] > 0) / np.sum(r["column_n"])
    np.testing.assert_allclose(T_pool, r["T"], rtol=1e-9)
