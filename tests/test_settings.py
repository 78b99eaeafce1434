"""The run settings (jaxgran.sim.settings): their checks, the deprecated names of the library,
the command line and the campaigns, and a checkpoint written under the old names."""

import json
import warnings

import numpy as np
import pytest

import jaxgran as jg
from jaxgran import cli
from jaxgran.sim import driver, dsmc, md
from jaxgran.sim.checkpoint import load as load_checkpoint
from jaxgran.sim.settings import RunSettings, header_types

P = jg.Params(alpha=0.8, phi=jg.solid_fraction(0.1))
OLD = {"collision_times": "duration", "chunk_collisions": "chunk"}


@pytest.mark.parametrize(
    "kw, text",
    [
        (dict(replicas=0), "replicas must be an integer >= 1, got 0"),
        (dict(replicas=1.5), "replicas must be an integer >= 1, got 1.5"),
        (dict(key=-1), r"key must be an integer in \[0, 2\^32\), got -1"),
        (dict(key=2**32), r"key must be an integer in \[0, 2\^32\)"),
        (dict(equilibration=-1.0), "equilibration must be a number of mean free times >= 0"),
        (dict(equilibration="1"), "equilibration must be a number"),
        (dict(duration=0.0), "duration must be a number of mean free times > 0, got 0.0"),
        (dict(duration=float("nan")), "duration must be a number of mean free times > 0"),
        (dict(duration=True), "duration must be a number"),
        (dict(chunk=0), "chunk must be a number of mean free times > 0"),
        (dict(max_lag=0.0), r"max_lag must be in \(0, duration=200\] mean free times"),
        (dict(lags=3), "lags must be a sequence of integers, got 3"),
    ],
)
def test_run_settings_are_checked(kw, text):
    with pytest.raises(ValueError, match=text):
        RunSettings(**kw)


def test_run_settings_normalize_and_are_frozen():
    s = RunSettings(replicas=np.int64(2), duration=np.float32(5.0), lags=[1, 2, 4])
    assert s.replicas == 2 and type(s.replicas) is int and s.duration == 5.0
    assert s.lags == (1, 2, 4)
    with pytest.raises(AttributeError):
        s.replicas = 3


def _config(module, **kw):
    with driver.checking(), pytest.raises(driver.Checked) as checked:
        module.run(P, particles=100, tracers=2, **kw)
    return checked.value.config


@pytest.mark.parametrize(
    "module, ticks",
    [
        (dsmc, ("steps_per_collision", "steps_per_tau")),
        (md, ("samples_per_collision", "samples_per_tau")),
    ],  # fmt: skip
    ids=["dsmc", "md"],
)
def test_deprecated_names_warn_and_mean_the_same(module, ticks):
    old, new = ticks
    old_kw = {"collision_times": 6.0, "chunk_collisions": 2.0, old: 20}
    new_kw = {"duration": 6.0, "chunk": 2.0, new: 20}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        before = _config(module, **old_kw)
    messages = sorted(str(w.message) for w in caught if w.category is DeprecationWarning)
    assert messages == sorted(f"{o} is deprecated: use {n}" for o, n in {**OLD, old: new}.items())
    assert all(w.filename == __file__ for w in caught)  # the warning points at the caller
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new names warn of nothing
        after = _config(module, **new_kw)
    assert before == after and after.lags[-1] == int(6.0 * 20 * module.SPEC.lag_fraction)


def test_an_old_name_beside_its_new_one_or_an_unknown_one_is_a_type_error():
    with pytest.raises(TypeError, match="collision_times is the deprecated name of duration"):
        dsmc.run(P, duration=5.0, collision_times=5.0)
    with pytest.raises(TypeError, match="dsmc.run\\(\\) got an unexpected keyword argument 'occ"):
        dsmc.run(P, occupancy=1.0)


def test_the_signatures_are_the_fields():
    import inspect
    from dataclasses import fields

    for module in (dsmc, md):
        names = list(inspect.signature(module.run).parameters)
        assert names == ["p", *(f.name for c in (RunSettings, module.Options) for f in fields(c))]
    assert inspect.signature(md.run).parameters["tracers"].default == 4
    assert inspect.signature(dsmc.run).parameters["tracers"].default == 400


def test_the_header_is_the_fields():
    """The options a checkpoint holds are the fields of the settings and options (those a
    resume compares), with the JSON types of their annotations."""
    shared = {"replicas", "key", "equilibration", "duration", "chunk", "lags", "engine"}
    assert set(header_types(RunSettings)) == shared
    assert set(header_types(RunSettings, dsmc.Options)) == shared | {
        "particles", "tracers", "kick", "steps_per_tau"}  # fmt: skip
    types = header_types(RunSettings, md.Options)
    assert types["height"] == (int, float, type(None)) and types["gravity"] == (int, float)


def test_old_cli_flags_still_work_with_one_warning_line():
    parser = cli.build_parser()
    old = ["dsmc", "--alpha", "0.8", "--collision-times", "5", "--steps-per-collision", "7"]
    args = parser.parse_args(old)
    new = parser.parse_args(["dsmc", "--alpha", "0.8", "--duration", "5", "--steps-per-tau", "7"])
    assert (args.duration, args.steps_per_tau) == (new.duration, new.steps_per_tau) == (5.0, 7)
    assert args.deprecated == [
        "jaxgran: warning: --collision-times is deprecated: use --duration",
        "jaxgran: warning: --steps-per-collision is deprecated: use --steps-per-tau",
    ]
    assert cli.simulate.explicit(old) == {"alpha", "duration", "steps_per_tau"}
    assert cli.simulate.explicit(["--seed", "3"]) == {"key"}
    md_args = parser.parse_args(["md", "--samples-per-collision", "3"])
    assert md_args.samples_per_tau == 3 and len(md_args.deprecated) == 1


def test_old_campaign_names_warn_and_mean_the_same():
    from jaxgran.campaign import plan

    fixed = dict(alpha=0.8, density=0.1, particles=100, tracers=2, max_lag=1.0)
    with pytest.warns(DeprecationWarning) as caught:
        old = plan.read(dict(method="md", fixed={**fixed, "collision-times": 4.0,
                                                 "samples-per-collision": 5}))  # fmt: skip
    assert sorted(str(w.message) for w in caught) == [
        "fixed.collision-times is deprecated: use fixed.duration",
        "fixed.samples-per-collision is deprecated: use fixed.samples-per-tau",
    ]
    new = plan.read(dict(method="md", fixed={**fixed, "duration": 4.0, "samples_per_tau": 5}))
    assert old == new and plan.tasks(old)[0].key == plan.tasks(new)[0].key


def test_figure_protocols_are_run_settings():
    from jaxgran.figures.protocols import PROTOCOLS, protocol

    for label, method, *series in PROTOCOLS:
        protocol(label, method, *series)  # every name a field
    with pytest.warns(DeprecationWarning, match="collision_times is deprecated"):
        kw = protocol("fig.MSD", "MD", collision_times=3.0)
    assert kw["duration"] == 3.0 and "collision_times" not in kw
    with pytest.raises(ValueError, match="'kick' is not a run setting of the MD"):
        protocol("fig.MSD", "MD", kick=True)


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """A small DSMC run's checkpoint, and a copy whose header has the names before the
    settings were a dataclass (format 5 as written then)."""
    folder = tmp_path_factory.mktemp("old")
    new = folder / "new.npz"
    kw = dict(particles=60, tracers=4, duration=2.0, equilibration=0.5, steps_per_tau=10)
    dsmc.run(P, checkpoint=new, **kw)
    with np.load(new) as archive:
        header = json.loads(str(archive["header"]))
        arrays = {k: archive[k] for k in archive.files if k != "header"}
    renamed = {"duration": "collision_times", "chunk": "chunk_collisions",
               "steps_per_tau": "steps_per_collision"}  # fmt: skip
    header["options"] = {renamed.get(k, k): v for k, v in header["options"].items()}
    old = folder / "old.npz"
    np.savez(old, header=np.array(json.dumps(header)), **arrays)
    return new, old, kw


def test_a_checkpoint_with_the_old_names_loads_and_resumes_the_same(checkpoints, tmp_path):
    new, old, kw = checkpoints
    saved = load_checkpoint(old, "dsmc", dsmc.Options)
    assert saved.options["duration"] == 2.0 and saved.options["steps_per_tau"] == 10
    assert "collision_times" not in saved.options
    longer = {**kw, "duration": 3.0}
    a, sa, _ = dsmc.run(P, resume=old, checkpoint=tmp_path / "a.npz", **longer)
    b, sb, _ = dsmc.run(P, resume=new, checkpoint=tmp_path / "b.npz", **longer)
    assert a[0]["D0"] == b[0]["D0"] and a[0]["collisions"] == b[0]["collisions"]
    for x, y in zip(jax_leaves(sa), jax_leaves(sb)):
        np.testing.assert_array_equal(x, y)
    args = cli.build_parser().parse_args(["dsmc", "--resume", str(old)])
    args.explicit = {"resume"}
    cli._from_checkpoint(args, "dsmc")
    assert (args.duration, args.steps_per_tau, args.particles) == (2.0, 10, 60)


def test_a_checkpoint_with_a_broken_old_name_is_refused_in_one_line(checkpoints, tmp_path, capsys):
    _, old, _ = checkpoints
    with np.load(old) as archive:
        header = json.loads(str(archive["header"]))
        arrays = {k: archive[k] for k in archive.files if k != "header"}
    header["options"]["steps_per_collision"] = "ten"
    bad = tmp_path / "bad.npz"
    np.savez(bad, header=np.array(json.dumps(header)), **arrays)
    with pytest.raises(ValueError, match=r"no int for options.steps_per_tau \(got 'ten'\)"):
        load_checkpoint(bad, "dsmc", dsmc.Options)
    assert cli.main(["dsmc", "--resume", str(bad)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "no int for options.steps_per_tau" in lines[0]


def jax_leaves(state):
    import jax

    return [np.asarray(x) for x in jax.tree_util.tree_leaves(state)]


def test_the_cli_options_are_the_fields():
    """dsmc, md and segregation offer one option per field with ``cli`` (and its old name,
    hidden), with the field's default; nothing else of the run settings is typed there."""
    from dataclasses import fields

    from jaxgran.sim.settings import flag

    parser = cli.build_parser()
    commands = parser._subparsers._group_actions[0].choices
    for name, spec in (("dsmc", dsmc.SPEC), ("md", md.SPEC), ("segregation", md.SPEC)):
        actions = {o: a for a in commands[name]._actions for o in a.option_strings}
        for f in (*fields(RunSettings), *fields(spec.options)):
            if not f.metadata["cli"]:
                continue
            action = actions[flag(f)]
            assert action.dest == f.name
            if not (name == "segregation" and f.name == "tracers"):  # its own default, 40
                assert action.default == f.default, (name, f.name)
            if f.metadata["old"]:
                assert actions["--" + f.metadata["old"].replace("_", "-")].dest == f.name
    assert commands["segregation"].get_default("tracers") == 40
