"""`jaxgran figures` writes every PNG and CSV, and the CSV numbers are the library's."""

import numpy as np
import pandas as pd
import pytest
from conftest import run_cli, run_cli_process, run_python

import jaxgran as jg
from jaxgran import figures
from jaxgran.figures import FIGURES

PARAMS = list(jg.FIELDS)
pytestmark = pytest.mark.xdist_group("figures")  # one worker runs the figures, once


# one theory figure of each kind in this process, at the cheapest Sonine order with a
# correction; the others (the same code at other parameters) and the order-6 compile of
# fig.sonine_convergence run with -m slow, in a real `jaxgran figures`
QUICK = ["fig2", "fig_seg2", "fig.sonine_convergence"]


@pytest.fixture(scope="module")
def quick_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("figures")
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(figures.protocols, "SONINE_ORDER", 2)
        run = run_cli("figures", "--only", *QUICK, "--out", str(out))
    assert run.returncode == 0, run.stderr
    assert f"[{len(QUICK)}/{len(QUICK)}]" in run.stderr  # the progress display
    return out


@pytest.fixture(scope="module")
def full_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("figures")
    run = run_cli_process("figures", "--out", str(out))
    assert run.returncode == 0, run.stderr
    assert f"[{len(FIGURES)}/{len(FIGURES)}]" in run.stderr  # the progress display
    return out


@pytest.fixture
def figures_dir(request, label):
    return request.getfixturevalue("quick_dir" if label in QUICK else "full_dir")


def labels(*names):
    """The labels, those outside QUICK marked slow."""
    return [n if n in QUICK else pytest.param(n, marks=pytest.mark.slow) for n in names]


@pytest.mark.parametrize("label", labels(*FIGURES))
def test_files_exist_and_are_not_empty(figures_dir, label):
    for ext in ("png", "csv"):
        path = figures_dir / f"{label}.{ext}"
        assert path.exists() and path.stat().st_size > 1000, path
    assert (figures_dir / f"{label}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow  # every figure, fig.sonine_convergence at its own order 6
def test_the_whole_command_at_the_figures_own_orders(full_dir):
    assert sorted(p.name for p in full_dir.iterdir()) == sorted(
        f"{label}.{ext}" for label in FIGURES for ext in ("csv", "png")
    )
    orders = pd.read_csv(full_dir / "fig.sonine_convergence.csv").order
    assert sorted(set(orders)) == list(range(1, figures.SONINE_ORDER + 1))


@pytest.mark.parametrize("label", labels("fig1", "fig2", "fig3"))
def test_curve_csv_values_are_the_library_values(figures_dir, label):
    df = pd.read_csv(figures_dir / f"{label}.csv")
    assert set(df.panel) == {"a", "b", "c"}
    first = df[df.method == "first_sonine"]  # the converged rows: tests/test_boundaries.py
    for r in first.sample(8, random_state=1).itertuples():
        p = jg.Params(**{f: getattr(r, f) for f in PARAMS})
        np.testing.assert_allclose(r.raw, jg.coefficients(p)[r.quantity], rtol=1e-10)
    for _, g in df.groupby(["panel", "series", "quantity", "method"]):
        g = g.sort_values("alpha")
        assert g.alpha.iloc[-1] == 1.0
        if g.quantity.iloc[0] != "DTtilde":  # normalized by the elastic value
            np.testing.assert_allclose(g.value, g.raw / g.raw.iloc[-1], rtol=1e-12)


@pytest.mark.parametrize("label", labels("fig_seg1", "fig_seg1b", "fig_seg2", "fig_seg3"))
def test_marginal_csv_points_are_zeros_of_lambda(figures_dir, label):
    df = pd.read_csv(figures_dir / f"{label}.csv")
    ok = df[df.converged]
    assert len(ok) > 20 and set(df.method) == {"first_sonine", "sonine4"}
    assert np.all(abs(ok.Lambda) < 1e-8)
    for r in ok[ok.method == "first_sonine"].sample(6, random_state=2).itertuples():
        p = jg.Params(**{f: getattr(r, f) for f in PARAMS})
        assert abs(jg.thermal_diffusion_factor(p)) < 1e-8


def test_only(tmp_path):
    """The command's one real process: ``python -m jaxgran figures --only fig2``."""
    run = run_cli_process("figures", "--only", "fig2", "--out", str(tmp_path))
    assert run.returncode == 0, run.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig2.csv", "fig2.png"]


def test_phase_diagram_cli(tmp_path):
    prefix = tmp_path / "pd" / "seg"
    run = run_cli(
        "phase-diagram",
        "--alpha",
        "0.8",
        "--phi",
        "0.1",
        "--gstar",
        "-inf",
        "--size-ratio",
        "0.2:5:12",
        "--mass-ratio",
        "0.05:20:10",
        "--log",
        "--out",
        str(prefix),
    )
    assert run.returncode == 0, run.stderr
    grid = pd.read_csv(f"{prefix}.csv")
    assert list(grid.columns) == ["size_ratio", "mass_ratio", "Lambda"] and len(grid) == 120
    r = grid.iloc[37]
    p = jg.Params(
        alpha=0.8, phi=0.1, gstar=-np.inf, size_ratio=r.size_ratio, mass_ratio=r.mass_ratio
    )
    np.testing.assert_allclose(r.Lambda, jg.thermal_diffusion_factor(p), rtol=1e-12)
    marginal = pd.read_csv(f"{prefix}_marginal.csv")
    assert {"branch", "size_ratio", "mass_ratio", "Lambda", "converged"} <= set(marginal.columns)
    assert np.all(abs(marginal[marginal.converged].Lambda) < 1e-8) and marginal.converged.any()
    assert (tmp_path / "pd" / "seg.png").stat().st_size > 1000


def test_the_labels_are_data_that_import_no_matplotlib():
    """The CLI's parser lists the labels of jaxgran.figures.labels, and the figures' data
    (protocols, runs) load, without matplotlib; the registries draw every label."""
    from jaxgran import figures
    from jaxgran.figures import labels

    script = (
        "import sys, jaxgran.cli, jaxgran.figures.protocols, jaxgran.figures.runs\n"
        "help = jaxgran.cli.build_parser().format_help()\n"
        "print('matplotlib' in sys.modules)\n"
    )
    assert run_python(script).strip() == "False"
    registries = (figures.FIGURES, figures.DSMC_FIGURES, figures.MD_FIGURES,
                  figures.MD_LONG_FIGURES, figures.SEGREGATION_FIGURES)  # fmt: skip
    assert [list(r) for r in registries] == [
        list(t) for t in (labels.THEORY, labels.DSMC, labels.MD, labels.MD_LONG, labels.SEGREGATION)
    ]
    assert list({k: f for r in registries for k, f in r.items()}) == labels.LABELS
    assert all(callable(f) for r in registries for f in r.values())
    assert figures.fig1 is figures.theory.fig1 and figures.PROTOCOLS is figures.protocols.PROTOCOLS
