"""Hardening, round 2 (issue 30): crafted checkpoints, headers against the saved state,
abbreviated options, fit and report inputs, output names, one-line messages."""

import functools
import json

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxgran as jg
from jaxgran import cli, dsmc, md
from jaxgran.sim.checkpoint import load as load_checkpoint

P = jg.Params(alpha=0.8, phi=jg.solid_fraction(0.1))
RUNS = dict(  # the runs of test_hardening.py (one process compiles each once)
    dsmc=(dsmc, P, dict(particles=100, tracers=8, duration=4, equilibration=1)),
    md=(md, P.replace(alpha=0.9), dict(particles=100, tracers=2, duration=2,
                                       equilibration=1)),
)  # fmt: skip


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished small run's checkpoint of each simulator: {name: (path, leaf index by
    path in the state, results)}."""
    out = {}
    for name, (module, p, kw) in RUNS.items():
        path = tmp_path_factory.mktemp(name) / "base.npz"
        results, state, _ = module.run(p, checkpoint=path, **kw)
        paths = jax.tree_util.tree_flatten_with_path(state)[0]
        index = {jax.tree_util.keystr(k).lstrip("."): i for i, (k, _) in enumerate(paths)}
        out[name] = path, index, results
    return out


def crafted(src, dst, header=None, leaves=None, index=None):
    """A copy of the checkpoint ``src`` at ``dst``: ``header(h)`` returns the new header,
    ``leaves`` maps a leaf's path (``particles.cell``) to ``f(array)`` giving its new value."""
    with np.load(src) as archive:
        h = json.loads(str(archive["header"]))
        arrays = {k: archive[k].copy() for k in archive.files if k != "header"}
    for name, f in (leaves or {}).items():
        key = f"leaf{index[name]}"
        arrays[key] = f(arrays[key])
    h = header(h) if header else h
    np.savez(dst, header=np.array(json.dumps(h)), **arrays)
    return dst


def at(value, i=3):
    """``f(array)``: the array with the entry of particle (or block) ``i`` of the first
    replica set to ``value``."""

    def f(x):
        x = x.copy()
        x[0, 0, i] = value
        return x

    return f


def options(**kw):
    return lambda h: {**h, "options": {**h["options"], **kw}}


def params(**kw):
    return lambda h: {**h, "params": {**h["params"], **kw}}


def without(key):
    return lambda h: {k: v for k, v in h.items() if k != key}


def one_line(capsys, argv, text):
    """``jaxgran ARGV`` in this process: exit status 2 and one line on stderr with ``text``."""
    try:
        rc = cli.main(argv)
    except SystemExit as stop:  # argparse's errors
        rc = stop.code
    assert rc == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert "Traceback" not in err and len(lines) == 1, err
    assert text in lines[0], lines[0]


# 1.1, 1.6, 1.8: a crafted checkpoint is refused before any engine touches it

CRAFTED = [
    # the numba engine indexed memory with these (segmentation fault, a hang, wrapped indices)
    ("md", None, {"particles.cell": at(10**6)}, "a particle's cell is outside [0, 100)"),
    ("md", None, {"particles.cell": at(-5)}, "a particle's cell is outside"),
    ("md", None, {"events.partner": at(10**6)}, "an event's partner is outside [-1, 102)"),
    ("md", None, {"particles.slot": at(-(10**6))}, "a particle's slot is outside"),
    ("md", None, {"particles.members": lambda x: np.full_like(x, -1)}, "the cells do not hold"),
    ("md", options(engine="jax"), {"particles.cell": at(10**6)}, "cell is outside"),
    ("md", None, {"events.block_arg": at(10**6, 0)}, "a block's earliest event is outside"),
    ("md", None, {"events.kind": at(7)}, "an event's kind is unknown"),
    ("md", None, {"particles.slots": lambda x: x * np.nan}, "a position or velocity is not fin"),
    ("md", None, {"particles.members": lambda x: x[..., ::-1]}, "not in its cell's slot"),
    ("md", None, {"model.box": lambda x: 2 * x}, "its model's box is not that of its parameters"),
    # headers against the saved state (1.6)
    ("dsmc", lambda h: {**h, "done": -150}, None, "no whole number >= 0 for 'done'"),
    ("dsmc", lambda h: {**h, "done": h["done"] + 0.7}, None, "no whole number >= 0 for 'done'"),
    ("dsmc", lambda h: {**h, "done": h["done"] - 50}, None, "the state is not 200 steps into"),
    ("md", lambda h: {**h, "done": h["done"] - 10}, None, "samples are done since the restart"),
    (
        "dsmc",
        lambda h: options(lags=[x + 1 for x in h["options"]["lags"]])(h),
        None,
        "the MSD's counts per lag do not fit its lag grid",
    ),  # fmt: skip
    ("dsmc", options(lags=[0.5, "x"]), None, "the checkpoint's lags must be a sequence of int"),
    ("dsmc", options(lags=[3, 2]), None, "the checkpoint's lags must rise strictly"),
    ("dsmc", None, {"particles.speed2_bound": lambda x: -np.ones_like(x)}, "a speed bound is bel"),
    ("dsmc", None, {"carry": lambda x: x + 1}, "a carried candidate fraction is outside [0, 1)"),
    ("dsmc", None, {"particles.vel": lambda x: x * np.inf}, "a velocity is not finite"),
    # broken headers that were tracebacks (1.8) and misleading messages (1.13)
    ("dsmc", without("options"), None, "no 'params' or no 'options'"),
    ("dsmc", without("params"), None, "no 'params' or no 'options'"),
    ("dsmc", without("done"), None, "no whole number >= 0 for 'done' (got None)"),
    ("dsmc", lambda h: {**h, "done": None}, None, "no whole number >= 0 for 'done' (got None)"),
    ("dsmc", params(alpha=0.8), None, "no list of numbers for params.alpha (got 0.8)"),
    ("dsmc", params(alpha=[]), None, "no list of numbers for params.alpha (got [])"),
    ("dsmc", params(alpha=[0.8, 0.8]), None, "params of different lengths"),
    ("dsmc", options(particles="100"), None, "no int for options.particles (got '100')"),
    ("dsmc", options(kick=0), None, "no bool for options.kick (got 0)"),
    ("dsmc", lambda h: {**h, "format": "3"}, None, "no whole number for 'format' (got '3' of"),
    ("md", lambda h: {**h, "simulator": "dsmc"}, None, "of the dsmc simulation, not of the md"),
]


@pytest.mark.parametrize("name, header, leaves, text", CRAFTED)
def test_a_crafted_checkpoint_is_refused(finished, tmp_path, name, header, leaves, text):
    module, p, kw = RUNS[name]
    src, index, _ = finished[name]
    path = crafted(src, tmp_path / "evil.npz", header, leaves, index)
    engine = (header or (lambda h: h))(json.loads(str(np.load(src)["header"])))
    engine = engine.get("options", {}).get("engine", "numba")  # its engine, for the library
    longer = {**kw, "duration": kw["duration"] + 1, "engine": engine}
    with pytest.raises(ValueError) as err:
        module.run(p, resume=path, **longer)
    assert text in str(err.value) and len(str(err.value).splitlines()) == 1, str(err.value)
    assert str(path) in str(err.value)


@pytest.mark.parametrize(
    "name, header, leaves, text",
    [CRAFTED[0], CRAFTED[4], CRAFTED[21], CRAFTED[26]],
    ids=["cell", "members", "no-options", "alpha-scalar"],
)
def test_a_crafted_checkpoint_is_one_line_in_the_cli(finished, tmp_path, capsys, name, header,
                                                     leaves, text):  # fmt: skip
    src, index, _ = finished[name]
    path = crafted(src, tmp_path / "evil.npz", header, leaves, index)
    one_line(capsys, [name, "--resume", str(path), "--checkpoint", str(tmp_path / "o.npz")], text)
    assert not (tmp_path / "o.npz").exists()


def test_a_checkpoint_of_the_format_before_is_refused(finished, tmp_path):
    """A checkpoint of the format before (its running sums without the tracers' ⟨v0⁴⟩, one
    leaf fewer) is refused by its format, not read into this run's state."""
    from jaxgran.sim.checkpoint import FORMAT

    for name in RUNS:
        src, index, _ = finished[name]
        with np.load(src) as archive:
            h = json.loads(str(archive["header"]))
            leaves = [archive[f"leaf{i}"] for i in range(h["leaves"]) if i != index["sums.v04"]]
        old, h = tmp_path / f"{name}.npz", {**h, "format": FORMAT - 1, "leaves": len(leaves)}
        np.savez(old, header=np.array(json.dumps(h)),
                 **{f"leaf{i}": x for i, x in enumerate(leaves)})  # fmt: skip
        text = f"is a checkpoint of format {FORMAT - 1}; this jaxgran reads format {FORMAT} only"
        with pytest.raises(ValueError, match=text):
            load_checkpoint(old, name)


def test_the_clean_checkpoints_still_resume(finished, tmp_path):
    """The checks accept what the engines write: a finished run resumed to its own end."""
    for name, (module, p, kw) in RUNS.items():
        src, index, results = finished[name]
        copy = crafted(src, tmp_path / f"{name}.npz")
        again, _, _ = module.run(p, resume=copy, **kw)
        assert again[0]["D0"] == results[0]["D0"]


def test_a_special_file_is_not_read(tmp_path):
    """/dev/zero said 'holds pickled data'; a FIFO hung."""
    import os

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for path in ("/dev/zero", fifo):
        with pytest.raises(ValueError, match="is not a regular file"):
            load_checkpoint(path, "dsmc")


def test_a_declared_shape_larger_than_the_file_is_refused(finished, tmp_path):
    """A leaf whose .npy header declares (100000, 100000): refused before numpy allocates it."""
    src, _, _ = finished["dsmc"]
    path = crafted(src, tmp_path / "big.npz")
    with np.load(path) as archive:
        arrays = {k: archive[k] for k in archive.files}
    import zipfile

    huge = np.lib.format.header_data_from_array_1_0(np.zeros((1, 1)))
    huge["shape"] = (100000, 100000)
    with zipfile.ZipFile(path, "w") as z:
        for k, v in arrays.items():
            with z.open(f"{k}.npy", "w") as fh:
                if k == "leaf0":
                    np.lib.format.write_array_header_1_0(fh, huge)
                    fh.write(b"\0" * 8)
                else:
                    np.lib.format.write_array(fh, v)
    with pytest.raises(ValueError, match=r"declares a shape \[100000, 100000\] larger than"):
        load_checkpoint(path, "dsmc")


# 1.2: no abbreviated options (a resume took only the typed token as explicit)


@pytest.mark.parametrize(
    "argv",
    [
        ["dsmc", "--collision-t", "20"],
        ["md", "--part", "300", "--density", "0.1"],
        ["coefficients", "--alpha", "0.8", "--mass", "2"],
        ["fit", "x.csv", "--target", "D0", "--free", "lam", "--fix", "alpha=0.8"],
        [
            "phase-diagram",
            "--alpha",
            "0.9",
            "--size-ratio",
            "1:2:3",
            "--mass-ratio",
            "1:2:3",
            "--out",
            "x",
            "--lo",
        ],
    ],  # fmt: skip
)
def test_abbreviated_options_are_refused(argv, capsys):
    with pytest.raises(SystemExit) as stop:
        cli.build_parser().parse_args(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unrecognized arguments" in err[0], err


# 1.3-1.5, 1.7, 1.10, 1.14 and the debatable fit inputs: one clear line each

DATA = dict(alpha=[0.8, 0.7], phi=[0.1, 0.1], D0=[0.30, 0.35], D0_err=[0.01, 0.01])


@pytest.mark.parametrize(
    "change, kw, text",
    [
        (dict(D0=[0.3 + 1j, 0.35]), {}, "column 'D0' is complex"),  # was a ComplexWarning
        (dict(D0_err=[0.01]), {}, "columns differ in length: 'D0' has 2 rows, 'D0_err' has 1"),
        (dict(D0=[1e300, 1e300]), {}, "chi2 is not finite for these data: |D0|/D0_err"),
        (dict(D0_err=[1e-300, 1e-300]), {}, "chi2 is not finite"),  # was a CpuCallback trace
        (dict(ALPHA=[0.8, 0.7]), {}, "a column 'ALPHA', which is not the field 'alpha'"),
        ({" alpha": [0.8, 0.7]}, {}, "a column ' alpha', which is not the field 'alpha'"),
        ({}, dict(init=dict(lamb=2.0)), "init names ['lamb'], which are not free"),
        ({}, dict(starts=2.7), "starts must be a whole number >= 1, got 2.7"),
        ({}, dict(max_steps=0), "max_steps must be a whole number >= 1, got 0"),
    ],
)
def test_fit_refuses_bad_data_in_one_line(change, kw, text):
    data = {**DATA, **change}
    if "ALPHA" in change or " alpha" in change:
        del data["alpha"]
    with pytest.raises(ValueError) as err:
        jg.fit("D0", data, free="lam", **kw)
    assert text in str(err.value) and len(str(err.value).splitlines()) == 1, str(err.value)


def test_a_list_field_is_named():
    """Params(alpha=[0.8, 0.9]) passed the domain check, then failed on 'list' ** int."""
    with pytest.raises(ValueError, match=r"alpha must be a number or an array, got a list"):
        jg.D0(jg.Params(alpha=[0.8, 0.9]))


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    folder = tmp_path_factory.mktemp("data")
    (folder / "ok.csv").write_text("alpha,phi,D0,D0_err\n0.8,0.1,0.30,0.01\n0.7,0.1,0.35,0.01\n")
    (folder / "header.csv").write_text("alpha,phi,D0,D0_err\n")
    (folder / "nul.csv").write_bytes(b"\0" * 64)
    (folder / "huge.csv").write_text("alpha,phi,D0,D0_err\n0.8,0.1,1e300,0.01\n0.7,0.1,1e300,1\n")
    return folder


@pytest.mark.parametrize(
    "csv, extra, text",
    [
        ("ok.csv", ["--fixed", "lam=2"], "--fixed lam is also --free"),  # was a start value
        ("header.csv", [], "has no data rows"),  # said "left after --where"
        ("nul.csv", [], "it holds NUL bytes, so it is not a text CSV"),
        ("huge.csv", ["--json", "--starts", "1"], "chi2 is not finite"),  # "converged: yes"
        ("ok.csv", ["--seed", "1" * 23], "the seed must be in [0, 2^32)"),  # 'C long'
    ],
)
def test_cli_fit_refuses_in_one_line(tables, capsys, csv, extra, text):
    one_line(capsys, ["fit", str(tables / csv), "--target", "D0", "--free", "lam", *extra], text)


@pytest.mark.parametrize(
    "extra, text",
    [
        (["--sonine", "2", "--P", "0", "--P0", "0"], "P must be an integer >= 1"),  # ran P = 2
        (["--P", "3"], "--P and --P0 are the orders of --sonine K"),  # was ignored
    ],
)
def test_sonine_orders_are_taken_as_given(capsys, extra, text):
    one_line(capsys, ["coefficients", "--alpha", "0.8", *extra], text)


# 1.9, 1.13: report and figures read broken CSVs in one line naming the file


def _edit_csv(path, edit):
    import csv

    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    rows = edit(rows)
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def _drop(column):
    return lambda rows: [{k: v for k, v in r.items() if k != column} for r in rows]


def _set(column, value):
    return lambda rows: [{**r, column: value} for r in rows]


@pytest.mark.parametrize(
    "edit, text, kept",
    [
        (_drop("theory_ratio"), "a row has no 'theory_ratio' (a dropped column or an empty", 0),
        (_drop("method"), "a row has no 'method'", 0),
        (_set("ratio", ""), "a row has no 'ratio'", 0),
        (_set("theory_ratio", "0"), "a theory value (theory_ratio, theory_D0) is 0", 0),
        (_set("collisions", "1e400"), "cannot convert float infinity to integer", 1),
        (_set("alpha", "x" * 200000), "line 2: field larger than field limit", 1),
        (b"label,method\n\xff\xfe\x00binary", "is not a UTF-8 text CSV", 1),
    ],
)
def test_report_reads_broken_csvs_in_one_line(tmp_path, edit, text, kept):
    """KeyError, ZeroDivisionError, OverflowError and _csv.Error escaped; figures kept rows
    read the same CSV (its csv.Error escaped too)."""
    from jaxgran import figures
    from jaxgran.report import validation_markdown

    path = tmp_path / "fig.simcaseI.csv"
    path.write_bytes(open("figures/fig.simcaseI.csv", "rb").read())
    if isinstance(edit, bytes):
        path.write_bytes(edit)
    else:
        _edit_csv(path, edit)
    with pytest.raises(ValueError) as err:
        validation_markdown(str(tmp_path))
    assert text in str(err.value) and str(path) in str(err.value), str(err.value)
    if kept:
        with pytest.raises(ValueError) as err:
            figures._kept_rows(str(tmp_path), "fig.simcaseI", ("DSMC",))
        assert text in str(err.value) and str(path) in str(err.value), str(err.value)


def test_a_byte_order_mark_is_read(tmp_path):
    """A BOM gave "could not convert string to float: 'fig.simcaseI'"."""
    from jaxgran.report import validation_markdown

    text = open("figures/fig.simcaseI.csv", encoding="utf-8").read()
    (tmp_path / "fig.simcaseI.csv").write_text("\ufeff" + text, encoding="utf-8")
    plain = tmp_path / "plain"
    plain.mkdir()
    (plain / "fig.simcaseI.csv").write_text(text, encoding="utf-8")
    assert validation_markdown(str(tmp_path)) == validation_markdown(str(plain))


# 1.12, 1.13: output names


def test_a_long_legal_name_is_written(tmp_path):
    """The temporary name added ~14 characters: a 245-character name failed, after the run."""
    from jaxgran._io import atomic, check_writable

    path = tmp_path / ("x" * 250 + ".npz")
    check_writable(path, "--checkpoint")
    with atomic(path, "w") as fh:
        fh.write("ok")
    assert path.read_text() == "ok" and [p.name for p in tmp_path.iterdir()] == [path.name]


@pytest.mark.parametrize("command", [["dsmc", "--alpha", "0.8"], ["md", "--alpha", "0.8",
                                     "--density", "0.1"]])  # fmt: skip
def test_a_name_too_long_is_refused_before_the_run(tmp_path, capsys, command):
    path = str(tmp_path / ("x" * 256))
    one_line(capsys, [*command, "--checkpoint", path], "the file name is 256 bytes, more than")
    grid = ["--alpha", "0.9", "--size-ratio", "1:2:3", "--mass-ratio", "1:2:3"]
    one_line(capsys, ["phase-diagram", *grid, "--out", path[:-10]], "more than the 255")
    assert list(tmp_path.iterdir()) == []


def test_a_folder_in_the_way_is_named(tmp_path):
    """A directory where fig2.png should go: the error named the temporary file, after the
    computing; now the final name, before any figure."""
    from jaxgran import figures

    (tmp_path / "fig2.png").mkdir()
    with pytest.raises(ValueError, match=r"fig2\.png' is a directory"):
        figures.make_figures(["fig1", "fig2"], out=str(tmp_path), progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig2.png"]
    from jaxgran._io import atomic

    with pytest.raises(IsADirectoryError) as err, atomic(tmp_path / "fig2.png") as fh:
        fh.write("x")
    assert err.value.filename == str(tmp_path / "fig2.png")


# item 3: χ's trusted range against the hard-disk virial series

# B_k/B_2^(k-1) of hard disks, k = 2 … 10: N. Clisby and B. M. McCoy, J. Stat. Phys. 122, 15
# (2006), Table 1, d = 2 (B3, B4 exact: 4/3 - √3/π, 2 - 9√3/(2π) + 10/π²)
VIRIAL = [1.0, 4 / 3 - 3**0.5 / np.pi, 2 - 9 * 3**0.5 / (2 * np.pi) + 10 / np.pi**2,
          0.33355604, 0.1988425, 0.1148728, 0.0649930, 0.0362193, 0.0199537]  # fmt: skip


def virial_p_star(phi, tail=False):
    """Z = p/(nT) = 1 + Σ_k (B_k/B_2^(k-1)) (B_2 n)^(k-1), B_2 n = 2φ in 2-D; the truncated
    series is a lower bound (every known term is positive); ``tail``: plus the geometric tail
    of the last ratio B10/B9, the series' best estimate."""
    x = 2 * np.asarray(phi)
    z = 1 + sum(b * x ** (k + 1) for k, b in enumerate(VIRIAL))
    if tail:
        r = VIRIAL[-1] / VIRIAL[-2] * x
        z = z + VIRIAL[-1] * x**9 * r / (1 - r)
    return z


def test_chis_trusted_range_is_where_it_meets_the_virial_series(monkeypatch):
    """Henderson's χ (Eq. 4.11): p* = 1 + 2φχ within 0.1% of the series up to nσ² = 0.45
    (against the truncated series, whose sum only grows with more terms), beyond 0.1% at 0.5
    (+0.13%) and 0.6 (+0.33%) against its best estimate."""
    from jaxgran import checks
    from jaxgran.checks import N_SIGMA2_CHI, PHI_CHI

    monkeypatch.setattr(checks, "_warned_chi", [True])  # warned already: silent here

    inside = np.linspace(0.0, PHI_CHI, 40)
    henderson = 1 + 2 * inside * np.asarray(jg.chi(inside))
    assert np.all(henderson / virial_p_star(inside) - 1 < 1e-3)
    assert np.all(henderson / virial_p_star(inside, tail=True) - 1 > -1e-3)
    beyond = jg.solid_fraction(np.array([0.5, 0.6]))
    gap = (1 + 2 * beyond * np.asarray(jg.chi(beyond))) / virial_p_star(beyond, tail=True) - 1
    np.testing.assert_allclose(gap, [0.00127, 0.00325], atol=1e-5)
    assert N_SIGMA2_CHI == pytest.approx(4 * PHI_CHI / np.pi)


@pytest.mark.parametrize("n_sigma2, warns", [(0.3, False), (0.45, False), (0.4501, True),
                                             (0.6, True)])  # fmt: skip
def test_the_chi_warning_fires_beyond_the_range_only(monkeypatch, capsys, n_sigma2, warns):
    import warnings

    from jaxgran import checks

    phi = jg.solid_fraction(n_sigma2)
    monkeypatch.setattr(checks, "_warned_chi", [])
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        jg.D0(jg.Params(alpha=0.8, phi=phi))
        jg.gamma0(jg.Params(alpha=0.7, phi=phi))  # once, not per call
    chi_warnings = [w for w in seen if issubclass(w.category, checks.TrustedRangeWarning)]
    assert len(chi_warnings) == warns
    assert cli.main(["coefficients", "--alpha", "0.8", "--phi", repr(float(phi))]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == (["jaxgran: warning: " + checks.chi_range_message(float(phi))] if warns else [])


def test_a_symlinked_output_is_written_through(tmp_path):
    """--checkpoint through a symlink replaced the link by a file; now the target is written."""
    from jaxgran._io import atomic

    target = tmp_path / "store" / "run.npz"
    target.parent.mkdir()
    target.write_text("old")
    link = tmp_path / "run.npz"
    link.symlink_to(target)
    with atomic(link) as fh:
        fh.write("new")
    assert link.is_symlink() and target.read_text() == "new"


# the fuzz: any header a file can hold is read, or refused with a ValueError

_JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner,
                                                                  max_size=3),
    max_leaves=6,
)  # fmt: skip
_HEADER_KEYS = [
    "format",
    "simulator",
    "done",
    "leaves",
    "params",
    "options",
    "params.alpha",
    "params.phi",
    "options.lags",
    "options.particles",
    "options.duration",
    "options.collision_times",
    "options.kick",
    "options.engine",
    "options.key",
]  # fmt: skip (the old name too: read headers are renamed)


@functools.cache
def _parser():
    return cli.build_parser()


@settings(max_examples=30, derandomize=True, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip
@given(where=st.sampled_from(_HEADER_KEYS), value=_JSON)
def test_fuzz_checkpoint_headers(finished, tmp_path, where, value):
    """A header field replaced by any JSON value: loading it and filling a resume's options
    from it either work or raise ValueError (never KeyError, TypeError, …)."""
    group, _, name = where.partition(".")

    def edit(h):
        h = json.loads(json.dumps(h))
        if name:
            if isinstance(h.get(group), dict):
                h[group][name] = value
        else:
            h[group] = value
        return h

    path = crafted(finished["dsmc"][0], tmp_path / "fuzz.npz", edit)
    args = _parser().parse_args(["dsmc", "--resume", str(path)])
    args.explicit = {"resume"}
    try:
        load_checkpoint(path, "dsmc")
        cli._from_checkpoint(args, "dsmc")
    except ValueError:
        pass


def test_the_cli_leaves_the_warning_filters_as_they_were(capsys):
    """The CLI silences the χ warning (its note says it in one line) for its own run only."""
    import warnings

    phi = repr(float(jg.solid_fraction(0.5)))
    before = list(warnings.filters)
    assert cli.main(["coefficients", "--alpha", "0.8", "--phi", phi]) == 0
    assert warnings.filters == before and "warning" in capsys.readouterr().err


def test_a_given_lag_grid_still_needs_a_run_that_can_finish():
    with pytest.raises(ValueError, match="more than the 1e"):
        jg.dsmc.run(jg.Params(alpha=0.8, phi=0.05), particles=50, tracers=4,
                    duration=float("inf"), lags=(1, 2, 4))  # fmt: skip
