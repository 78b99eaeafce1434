"""Phase diagrams: refined marginal points are zeros of Λ, and agree with the sign grid."""

import math

import numpy as np
import pytest

import jaxgran as jg
from jaxgran.phase import phase_diagram

W = np.geomspace(0.1, 10, 30)  # no node at omega = mu = 1 (Lambda = 0 there exactly)
M = np.geomspace(0.01, 100, 28)
CASES = [
    jg.Params(alpha=0.9, alpha0=0.9, phi=0.0, lam=0.5),  # fig_seg1: a zero branch and poles
    jg.Params(alpha=0.8, alpha0=0.8, phi=0.1, gstar=-1.0),  # fig_seg3(b): several branches
    jg.Params(alpha=0.8, alpha0=0.8, phi=0.2, gstar=-math.inf),  # fig_seg2(c)
]


@pytest.fixture(scope="module", params=range(len(CASES)))
def diagram(request):
    return CASES[request.param], phase_diagram(CASES[request.param], W, M)


def test_converged_points_are_zeros(diagram):
    base, d = diagram
    ok = d.marginal[d.marginal.converged]
    assert len(ok) > 10
    assert np.all(abs(ok.Lambda) < 1e-8)
    for r in ok.sample(5, random_state=0).itertuples():  # recomputed independently
        lam = jg.thermal_diffusion_factor(
            base.replace(size_ratio=r.size_ratio, mass_ratio=r.mass_ratio)
        )
        assert abs(lam) < 1e-8


def test_every_sign_change_of_the_grid_has_one_marginal_point(diagram):
    _, d = diagram
    s = np.sign(d.grid["Lambda"].values)
    mg = d.marginal
    for i in range(W.size):  # vertical edges: fixed omega, refined along mu
        col = mg[(mg.along == "mass_ratio") & np.isclose(mg.size_ratio, W[i], rtol=1e-12)]
        for j in np.flatnonzero(s[i, 1:] != s[i, :-1]):
            inside = (col.mass_ratio >= M[j]) & (col.mass_ratio <= M[j + 1])
            assert inside.sum() == 1, (W[i], M[j])
        assert len(col) == np.count_nonzero(s[i, 1:] != s[i, :-1])
    for j in range(M.size):  # horizontal edges: fixed mu, refined along omega
        row = mg[(mg.along == "size_ratio") & np.isclose(mg.mass_ratio, M[j], rtol=1e-12)]
        assert len(row) == np.count_nonzero(s[1:, j] != s[:-1, j])


def test_failed_refinements_are_poles(diagram):
    """Sign changes without a zero are where a relaxation gap vanishes (a pole of Λ)."""
    base, d = diagram
    for r in d.marginal[~d.marginal.converged].itertuples():
        gaps = jg.relaxation_gaps(base.replace(size_ratio=r.size_ratio, mass_ratio=r.mass_ratio))
        assert min(abs(float(g)) for g in gaps) < 1e-6


def test_several_branches_found():
    _, d = CASES[1], phase_diagram(CASES[1], W, M)
    zero_branches = d.marginal[d.marginal.converged].branch.unique()
    assert len(zero_branches) >= 2
    # at omega = 10, Lambda changes sign more than once along mu
    at_w = d.marginal[np.isclose(d.marginal.size_ratio, 10.0) & d.marginal.converged]
    assert len(at_w) >= 2


def test_marginal_points_are_unique_and_artefacts_flagged():
    """fig_seg3(b)'s case: several tiny loops around the poles inside the breakdown region."""
    _, d = CASES[1], phase_diagram(CASES[1], W, M)
    mg = d.marginal
    assert not mg.duplicated(["size_ratio", "mass_ratio"]).any()
    for r in mg.sample(8, random_state=1).itertuples():
        at = CASES[1].replace(size_ratio=r.size_ratio, mass_ratio=r.mass_ratio)
        gaps = jg.relaxation_gaps(at)
        assert r.breakdown == (min(float(g) for g in gaps) < 0)
    sizes = mg.groupby("branch").size()
    flagged = mg[mg.artefact].branch.unique()
    assert len(flagged) >= 1 and all(sizes[b] < jg.phase.ARTEFACT_POINTS for b in flagged)
    assert mg[mg.artefact].breakdown.all()
    kept = mg[~mg.artefact]
    assert kept.converged.sum() > 10 and kept.groupby("branch").size().max() >= 16


def test_marginal_curve_is_differentiable():
    """The refined mass ratio moves with alpha as implicit differentiation predicts."""
    import jax

    base = CASES[2]

    def critical_mu(alpha):
        p = base.replace(alpha=alpha, alpha0=alpha, size_ratio=3.0)
        f = lambda u: jg.thermal_diffusion_factor(p.replace(mass_ratio=jax.numpy.exp(u)))
        from jaxgran._roots import bracketed_root

        return jax.numpy.exp(bracketed_root(f, jax.numpy.log(2.0), -2.0, 3.0))  # BNE below

    h = 1e-5
    fd = (critical_mu(0.8 + h) - critical_mu(0.8 - h)) / (2 * h)
    np.testing.assert_allclose(jax.grad(critical_mu)(0.8), fd, rtol=1e-6)


def test_bad_grids():
    with pytest.raises(ValueError, match="increasing"):
        phase_diagram(CASES[0], W[::-1], M)
    with pytest.raises(ValueError, match="at least 2"):
        phase_diagram(CASES[0], W[:1], M)


SMALL_W, SMALL_M = np.geomspace(0.2, 5, 9), np.geomspace(0.05, 20, 8)


def test_converged_diagram_at_first_order_is_the_papers():
    """sonine=1 (tracer_transport at K = P = P0 = 1) refines by regula falsi on its own
    program, yet finds the zeros of the paper's Λ: the same edges, the same points."""
    base = CASES[1]
    first = phase_diagram(base, SMALL_W, SMALL_M)
    one = phase_diagram(base, SMALL_W, SMALL_M, sonine=1)
    np.testing.assert_allclose(one.grid["Lambda"], first.grid["Lambda"], rtol=1e-11, atol=1e-13)
    np.testing.assert_array_equal(one.grid["Lambda_1"], first.grid["Lambda"])
    a, b = first.marginal[first.marginal.converged], one.marginal[one.marginal.converged]
    assert len(a) > 3 and list(a.along) == list(b.along)
    np.testing.assert_allclose(b[["size_ratio", "mass_ratio"]], a[["size_ratio", "mass_ratio"]],
                               rtol=1e-7)  # fmt: skip
    assert one.sonine == 1 and "settled" in b and np.all(abs(b.Lambda) < 1e-8)


@pytest.mark.slow
def test_converged_diagram_points_are_zeros_of_the_converged_lambda():
    base = CASES[2]
    d = phase_diagram(base, SMALL_W, SMALL_M, sonine=2)
    ok = d.marginal[d.marginal.converged]
    assert len(ok) > 3 and "settled" in ok and d.sonine == 2
    for r in ok.sample(2, random_state=0).itertuples():  # recomputed by the public API
        p = base.replace(size_ratio=r.size_ratio, mass_ratio=r.mass_ratio)
        t = jg.tracer_transport.diffusion(p, K=2)
        assert abs(float(t.Lambda)) < 1e-8
        assert r.settled or not bool(t.settled)  # Λ's own move is one of the three
    with pytest.raises(ValueError, match="sonine must be an integer >= 1"):
        phase_diagram(base, SMALL_W, SMALL_M, sonine=0)
    with pytest.raises(ValueError, match=r"sonine must be a Sonine order in 1..6"):
        phase_diagram(base, SMALL_W, SMALL_M, sonine=7)


@pytest.mark.slow
def test_cli_draws_both_theories(tmp_path, capsys):
    """phase-diagram --sonine K: the grid CSV has both Λ, the marginal CSV a method column."""
    import pandas as pd

    from jaxgran import cli

    out = tmp_path / "pd"
    args = ["phase-diagram", "--alpha", "0.8", "--phi", "0.1", "--gstar", "-1", "--log",
            "--size-ratio", "0.2:5:9", "--mass-ratio", "0.05:20:8", "--out", str(out),
            "--sonine", "1"]  # fmt: skip
    assert cli.main(args) == 0
    grid = pd.read_csv(f"{out}.csv")
    assert list(grid.columns) == ["size_ratio", "mass_ratio", "Lambda", "Lambda_sonine1"]
    np.testing.assert_allclose(grid.Lambda_sonine1, grid.Lambda, rtol=1e-11, atol=1e-13)
    marginal = pd.read_csv(f"{out}_marginal.csv")
    assert set(marginal.method) == {"first_sonine", "sonine1"}
    assert marginal[marginal.method == "first_sonine"].settled.isna().all()
    assert "sonine1:" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_:  # argparse: K in 1..6, one line
        cli.main(args[:-1] + ["7"])
    assert exit_.value.code == 2 and "invalid choice: 7" in capsys.readouterr().err
