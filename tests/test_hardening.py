"""Hardening: checkpoints that cannot lie or run code, atomic outputs, one-line failures,
batch semantics and the trusted range (issue 16)."""

import json
import math
import os
import pickle

import jax
import numpy as np
import pytest
from conftest import run_cli, run_cli_process, run_python
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxgran as jg
from jaxgran import cli, dsmc, figures
from jaxgran._io import atomic
from jaxgran.sim.checkpoint import load as load_checkpoint

P = jg.Params(alpha=0.8, phi=jg.solid_fraction(0.1))
SMALL = dict(particles=100, tracers=8, duration=4, equilibration=1)
SMALL_ARGS = ["--alpha", "0.8", "--particles", "100", "--tracers", "8",
              "--duration", "4", "--equilibration", "1"]  # fmt: skip


@pytest.fixture(scope="module")
def dsmc_checkpoint(tmp_path_factory):
    """A finished small DSMC run's checkpoint, and the run's results."""
    path = tmp_path_factory.mktemp("ck") / "d.npz"
    results, _, _ = dsmc.run(P, checkpoint=path, **SMALL)
    return path, results


def one_line_error(done, text):
    assert done.returncode == 2, (done.returncode, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert "Traceback" not in done.stderr and len(lines) == 1, done.stderr
    assert text in lines[0], lines[0]


# 1. resume trusts the checkpoint, not the command line


@pytest.mark.parametrize(
    "extra, text",
    [
        (["--tracers", "16"], "--tracers 16 disagrees with the checkpoint"),
        (["--mass-ratio", "5"], "--mass-ratio 5.0 disagrees"),
        (["--alpha", "0.5"], "--alpha 0.5 disagrees"),
        (["--replicas", "2"], "--replicas 2 disagrees"),
        (["--seed", "3"], "--seed 3 disagrees"),
        (["--density", "0.2"], "--density 0.2 disagrees"),
        (["--duration", "2"], "past the duration=2"),
        (["--engine", "jax"], "--engine jax disagrees with the checkpoint"),
    ],
)
def test_resume_with_other_options_is_refused(dsmc_checkpoint, extra, text):
    path, _ = dsmc_checkpoint
    one_line_error(run_cli("dsmc", "--resume", str(path), *extra), text)


def test_library_resume_with_other_options_is_refused(dsmc_checkpoint):
    path, _ = dsmc_checkpoint
    with pytest.raises(ValueError, match="made with tracers=8, not 16"):
        dsmc.run(P, resume=path, **{**SMALL, "tracers": 16})
    with pytest.raises(ValueError, match="made with mass_ratio=1.0, not 5.0"):
        dsmc.run(P.replace(mass_ratio=5.0), resume=path, **SMALL)
    with pytest.raises(ValueError, match="made with engine=numba, not jax"):  # other numbers
        dsmc.run(P, resume=path, engine="jax", **SMALL)


def test_extended_resume_equals_the_longer_run(dsmc_checkpoint):
    """A finished run resumed with a longer duration equals the longer run made on the
    checkpoint's lag grid, bit for bit; the options come from the checkpoint."""
    path, _ = dsmc_checkpoint
    lags = tuple(load_checkpoint(path, "dsmc").options["lags"])
    longer = {**SMALL, "duration": 6}
    resumed, s1, _ = dsmc.run(P, resume=path, **longer)
    straight, s2, _ = dsmc.run(P, lags=lags, **longer)
    for a, b in zip(jax.tree.leaves(s1), jax.tree.leaves(s2)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert resumed[0]["D0"] == straight[0]["D0"]


def test_cli_resume_takes_the_checkpoints_options(dsmc_checkpoint, tmp_path):
    path, results = dsmc_checkpoint
    copy = tmp_path / "copy.npz"
    copy.write_bytes(path.read_bytes())
    done = run_cli("dsmc", "--resume", str(copy), "--json")  # no --alpha, no sizes
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["D0"] == results[0]["D0"]


# 2-3. a checkpoint never runs code; broken ones are one clear line


class _Payload:
    def __reduce__(self):
        return (os.mkdir, (os.environ["JAXGRAN_PAYLOAD"],))


def test_a_crafted_pickle_is_refused_and_runs_nothing(tmp_path, monkeypatch):
    marker = tmp_path / "pwned"
    monkeypatch.setenv("JAXGRAN_PAYLOAD", str(marker))
    crafted = tmp_path / "evil.npz"
    crafted.write_bytes(pickle.dumps({"state": _Payload(), "done": 0}))
    with pytest.raises(ValueError, match="pickled data, which jaxgran never loads"):
        load_checkpoint(crafted, "dsmc")
    one_line_error(run_cli("dsmc", "--resume", str(crafted)), "never loads")
    assert not marker.exists()


def test_broken_checkpoints_are_one_line(dsmc_checkpoint, tmp_path):
    path, _ = dsmc_checkpoint
    cut = tmp_path / "cut.npz"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, x=np.arange(3))
    cases = [
        (cut, "not a readable jaxgran checkpoint"),
        (empty, "not a readable jaxgran checkpoint"),
        (foreign, "not a readable jaxgran checkpoint"),
        (tmp_path, "is a directory"),
        (tmp_path / "missing.npz", "does not exist"),
    ]
    for bad, text in cases:
        with pytest.raises(ValueError, match=text):
            load_checkpoint(bad, "dsmc")
    one_line_error(run_cli("dsmc", "--resume", str(cut)), "not a readable jaxgran checkpoint")
    one_line_error(run_cli("md", "--resume", str(path)), "of the dsmc simulation, not of the md")


def test_md_checkpoint_with_other_particles_is_refused(tmp_path):
    """Was a segmentation fault in the numba engine: the state of 100 particles read as 200."""
    path = tmp_path / "m.npz"
    p = P.replace(alpha=0.9)
    jg.md.run(p, particles=100, tracers=2, duration=2, equilibration=1, checkpoint=path)
    one_line_error(
        run_cli("md", "--resume", str(path), "--particles", "200"), "--particles 200 disagrees"
    )


def test_checkpoint_paths_are_checked_before_the_run(tmp_path):
    for bad, text in [
        (tmp_path, "is a directory"),
        (tmp_path / "no" / "x.npz", "does not exist"),
        ("", "the path is empty"),
    ]:
        one_line_error(run_cli("dsmc", *SMALL_ARGS, "--checkpoint", str(bad)), text)
    assert os.listdir(tmp_path) == []  # no orphan DIR.tmp


# 4. atomic outputs


def test_a_failed_write_leaves_the_previous_file(tmp_path):
    target = tmp_path / "fig.csv"
    target.write_text("good\n")
    with pytest.raises(RuntimeError), atomic(target) as fh:
        fh.write("half a row,")
        raise RuntimeError("killed")
    assert target.read_text() == "good\n" and os.listdir(tmp_path) == ["fig.csv"]


def test_a_failed_figure_leaves_the_previous_png_and_csv(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    figures.fig1(str(tmp_path))
    before = {f: (tmp_path / f).read_bytes() for f in ("fig1.png", "fig1.csv")}

    def broken(self, fh, **kw):
        fh.write(b"\x89PNG half")
        raise OSError(27, "File too large")

    monkeypatch.setattr(Figure, "savefig", broken)
    with pytest.raises(OSError):
        figures.fig1(str(tmp_path))
    assert {f: (tmp_path / f).read_bytes() for f in before} == before
    assert sorted(os.listdir(tmp_path)) == ["fig1.csv", "fig1.png"]


def test_a_cut_csv_is_named(tmp_path):
    path = tmp_path / "fig.simcaseI.csv"
    path.write_text("label,method,alpha,D0\nfig.simcaseI,MD,0.5,0.3\nfig.simcaseI,MD,0.")
    with pytest.raises(ValueError, match=r"fig\.simcaseI\.csv, line 3"):
        figures._kept_rows(str(tmp_path), "fig.simcaseI", ("DSMC",))


# 5-6. valid input that crashed (the one-line failures: test_cli_errors.py)


def test_phase_diagram_outputs(tmp_path):
    """A grid without a Λ = 0 crossing draws (was KeyError: 'branch'); --out is a prefix."""
    common = ["phase-diagram", "--alpha", "0.9", "--size-ratio", "0.1:0.2:3",
              "--mass-ratio", "0.1:0.2:3"]  # fmt: skip
    done = run_cli_process(*common, "--out", str(tmp_path / "x"))
    assert done.returncode == 0, done.stderr
    assert "0 refined" in done.stdout
    assert sorted(os.listdir(tmp_path)) == ["x.csv", "x.png", "x_marginal.csv"]
    one_line_error(run_cli(*common, "--out", f"{tmp_path}/"), "must be a file prefix")
    (tmp_path / "file").write_text("")
    one_line_error(run_cli(*common, "--out", str(tmp_path / "file" / "x")), "is a file, not a")


def test_ctrl_c_saves_and_says_how_to_resume(tmp_path, monkeypatch, capsys):
    from conftest import interrupting

    path = tmp_path / "c.npz"
    monkeypatch.setattr(dsmc, "simulator", interrupting(dsmc.simulator, 2))
    assert cli.main(["dsmc", *SMALL_ARGS, "--checkpoint", str(path)]) == 130
    err = capsys.readouterr().err
    assert "Traceback" not in err and f"--resume {path}" in err.splitlines()[-1]
    assert load_checkpoint(path, "dsmc").done > 0


# 7. no silent non-answers


def test_non_finite_coefficients_are_refused():
    values = {k: 1.0 for k in jg.KEYS} | {"Lambda": math.inf}
    with pytest.raises(ValueError, match="Lambda = inf"):
        cli._trusted(values)
    with pytest.raises(ValueError, match="gamma0 root did not converge"):
        cli._trusted({k: 1.0 for k in jg.KEYS} | {"zeta0": 1e-3})


def test_the_theory_holds_at_the_edges_of_the_trusted_range():
    """Ratios 1e-6 and 1e6 and λ = 1e6: every coefficient finite, γ0 a root to rounding."""
    lim = jg.checks.RATIO_MAX
    edges = [dict(size_ratio=w, mass_ratio=m, lam=l) for w in (1 / lim, lim)
             for m in (1 / lim, lim) for l in (0.0, lim)]  # fmt: skip
    points = [jg.Params(alpha=a, phi=f, **e) for e in edges for a in (0.2, 1.0) for f in (0, 0.4)]
    batch = jax.tree.map(lambda *x: np.array(x, float), *points)
    c = jax.jit(jax.vmap(jg.coefficients))(batch)
    for key, value in c.items():
        assert np.all(np.isfinite(np.asarray(value))), key
    assert np.all(np.abs(np.asarray(c["zeta0"])) <= 1e-8 * np.asarray(c["nu_D"]))


# 8-9. batches and float32


def test_one_bad_point_stays_one_under_vmap(monkeypatch):
    alphas = np.array([1.0, 2.0, -1.0, 0.5])
    d0 = lambda a: jg.D0(jg.Params(alpha=a, mass_ratio=2.0))
    with pytest.raises(Exception, match="alpha must be in"):
        jax.block_until_ready(jax.vmap(d0)(alphas))
    monkeypatch.setenv("EQX_ON_ERROR", "nan")
    out = np.asarray(jax.vmap(d0)(alphas))
    assert np.isnan(out[1]) and np.isnan(out[2])
    np.testing.assert_allclose(out[[0, 3]], [d0(1.0), d0(0.5)], rtol=1e-12)


def test_float32_warns_once():
    script = (
        "import warnings, jaxgran as jg\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    jg.D0(jg.Params(alpha=0.5)); jg.gamma0(jg.Params(alpha=0.6))\n"
        "print(sum('float32' in str(x.message) for x in w))\n"
    )
    assert run_python(script).split() == ["1"]


# a property-based fuzz of the CLI parsers and the theory's domain (seeded, short)

_TOKENS = st.one_of(
    st.sampled_from(["--alpha", "--alpha0", "--size-ratio", "--mass-ratio", "--phi", "--lam",
                     "--gstar", "--json", "--seed", "--out", "--density", "--only", "fig1",
                     # issue 30: abbreviations, Sonine orders, fit's options, resumes
                     "--part", "--collision-t", "--alp", "--sonine", "--P", "--P0", "--fixed",
                     "--free", "--target", "lam", "D0", "lam=2", "--resume", "--checkpoint"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(alphabet="-0123456789.:einfa", max_size=8),
)  # fmt: skip


@settings(max_examples=150, derandomize=True, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip
@given(
    command=st.sampled_from(["coefficients", "phase-diagram", "dsmc", "md", "fit", "figures"]),
    tokens=st.lists(_TOKENS, max_size=6),
)
def test_fuzz_the_parsers(command, tokens, capsys):
    """Any argument list either parses or exits 2 with one line."""
    try:
        cli.build_parser().parse_args(cli._join_negative_values([command, *tokens]))
    except SystemExit as stop:
        assert stop.code == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


_VALUE = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-2.0, 2.0))


@settings(max_examples=25, derandomize=True, deadline=None)
@given(values=st.fixed_dictionaries({f: _VALUE for f in jg.FIELDS}))
def test_fuzz_the_theory_domain(values):
    """Any Params: finite coefficients, a ValueError, or a pole that the CLI refuses."""
    try:
        c = jg.coefficients(jg.Params(**values))
    except ValueError as err:
        assert "must be" in str(err)
        return
    values = {k: float(v) for k, v in c.items()}
    if all(math.isfinite(v) for v in values.values()):
        return
    with pytest.raises(ValueError, match="not finite"):
        cli._trusted(values)
