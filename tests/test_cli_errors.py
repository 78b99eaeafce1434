"""Every expected failure of the command line is one line on stderr and exit status 2: one
table across the commands, run in this process through ``cli.main`` (no interpreter's start-up,
nothing compiled). The real processes, one a command: coefficients (test_checks.py), figures
(test_figures.py), report (test_docs.py, the console script), phase-diagram (test_hardening.py),
dsmc, md and fit (test_dsmc.py, test_md.py, test_inverse.py); segregation and campaign run end
to end in this process (test_column.py, test_campaign.py). The refusals of a checkpoint stay
beside their checkpoints (test_hardening.py, test_hardening2.py)."""

import pytest
from conftest import run_cli

DSMC = ["dsmc", "--alpha", "0.8", "--particles", "50", "--tracers", "8"]
MD = ["md", "--alpha", "0.8", "--density", "0.1", "--particles", "50", "--tracers", "2"]
SEG = ["segregation", "--alpha", "0.9", "--mass-ratio", "2", "--size-ratio", "1.5",
       "--density", "0.05", "--gravity", "0.1", "--height", "30", "--particles", "300",
       "--tracers", "6", "--replicas", "2", "--equilibration", "2", "--seed", "5",
       "--json", "--duration", "4"]  # fmt: skip
PHASE = ["phase-diagram", "--alpha", "0.8", "--log", "--out", "{tmp}/x"]
W, M = "--size-ratio", "--mass-ratio"
FIT = ["fit", "{rows}", "--target", "D0", "--free", "lam", "--where", "method=MD",
       "--fixed", "size_ratio=2", "--fixed", "mass_ratio=3", "--fixed", "phi=0.05"]  # fmt: skip
CAMPAIGN = ["campaign", "--store", "{tmp}"]

CASES = [
    # argparse, before any command runs
    (["nonsense"], "invalid choice"),
    (["coefficients"], "required"),
    (["coefficients", "--alpha", "x"], "invalid float value"),
    ([*DSMC, "--seed", "1e23"], "invalid _seed value"),
    (["dsmc", "--alpha", "0.8", "--density", "0.2", "--phi", "0.1"], "not allowed with argument"),
    ([*SEG, "--sonine", "9"], "invalid choice"),
    ([*CAMPAIGN, "--stor", "{tmp}"], "unrecognized arguments"),
    # coefficients
    (["coefficients", "--alpha", "1.5"], "alpha must be in (0, 1]"),
    (["coefficients", "--alpha", "0.5", "--phi", "0.99"], "phi must be in [0, 0.9069)"),
    (["coefficients", "--alpha", "0.5", "--mass-ratio", "0"], "mass_ratio must be in [1e-06, 1e+"),
    (["coefficients", "--alpha", "0.8", "--size-ratio", "1e300"], "size_ratio must be in"),
    (["coefficients", "--alpha", "0.8", "--mass-ratio", "1e300"], "mass_ratio must be in"),
    (["coefficients", "--alpha", "0.8", "--lam", "1e200"], "lam must be in"),
    (["coefficients", "--alpha", "0.8", "--sonine", "9"], "too high for the quadrature"),
    # figures, report
    (["figures", "--only", "fig9"], "unknown figure label"),
    (["report", "--figures", "{tmp}/none"], "is not a folder"),
    # phase-diagram
    ([*PHASE, W, "10:0.2:12", M, "0.05:20:10"], "inverted"),
    ([*PHASE, W, "0.2:5:1", M, "0.05:20:10"], "N >= 2"),
    ([*PHASE, W, "0.2:5", M, "0.05:20:10"], "LO:HI:N"),
    ([*PHASE, W, "0:5:4", M, "0.05:20:10"], "size_ratio must be in [1e-06, 1e+06]"),
    ([*PHASE, W, "-1:10:5", M, "0.1:1:3"], "size_ratio must be in"),
    ([*PHASE, W, "0.1:1:100000", M, "0.1:1:100000"], "more than this machine"),
    # dsmc
    ([*DSMC, "--particles", "1"], "particles must be >= 2"),
    ([*DSMC, "--steps-per-tau", "0"], "no longer than the mean collision time"),
    ([*DSMC, "--alpha", "1.5"], "alpha must be in (0, 1]"),
    ([*DSMC, "--density", "1.3"], "n_sigma2 must be in"),
    ([*DSMC, "--duration", "inf"], "more than the 1e+09"),
    ([*DSMC, "--duration", "1e30"], "more than the 1e+09"),
    ([*DSMC, "--duration", "0.01"], "too short for an MSD"),
    ([*DSMC, "--steps-per-tau", "100000000"], "[1, 10000]"),
    ([*DSMC, "--seed", str(2**40)], "the seed must be in [0, 2^32)"),
    ([*DSMC, "--particles", "1000000000"], "more than this machine"),
    # md
    (["md", "--alpha", "0.8"], "--density is required"),
    ([*MD, "--particles", "1"], "particles must be >= 2"),
    ([*MD, "--alpha", "1.5"], "alpha must be in (0, 1]"),
    ([*MD, "--density", "3"], "n_sigma2 must be in"),
    ([*MD, "--density", "1.0"], "density too high"),
    ([*MD, "--tracers", "40", "--particles", "10"], "tracers must be fewer than the gas particles"),
    # segregation
    (["segregation", "--alpha", "0.9", "--density", "0.05"], "--gravity is required"),
    ([*SEG, "--gravity", "0"], "--gravity must be a finite number > 0"),
    ([*SEG, "--gravity", "-1"], "--gravity must be a finite number > 0"),
    ([*SEG, "--gravity", "nan"], "--gravity must be a finite number > 0"),
    ([*SEG, "--height", "1.2"], "the walls are closer than a disk"),
    ([*SEG, "--height", "-3"], "--height must be a finite number > 0"),
    ([*SEG, "--density", "5"], "n_sigma2 must be in [0, 2/sqrt(3))"),
    ([*SEG, "--density", "0.8"], "density too high"),
    # fit
    ([*FIT, "--where", "method=DSMC"], "no rows"),
    ([*FIT, "--fixed", "alpha=0.5"], "also a column"),
    ([*FIT, "--free", "alpha0"], "varies across the rows"),
    (["fit", "{rows}", "--free", "lam", "--target", "DT", "--sonine", "2"], "first Sonine only"),
    (["fit", "{rows}", "--free", "lam", "--target", "a2"], "needs --sonine K"),
    # campaign
    ([*CAMPAIGN, "--workers", "0", "p.toml"], "--workers"),
    ([*CAMPAIGN, "--workers", "2", "--scheduler", "tcp://x:1"], "--scheduler"),
]  # fmt: skip


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    """A CSV like the simulation figures' (refused by ``fit`` before any fit)."""
    path = tmp_path_factory.mktemp("fit") / "rows.csv"
    path.write_text(
        "method,alpha,alpha0,lam,D0,D0_err,DT,DT_err,a2,a2_err\n"
        "MD,0.5,0.5,0.7,0.4,0.01,0.1,0.01,0.01,0.01\n"
        "MD,0.8,0.8,0.7,0.3,0.01,0.1,0.01,0.01,0.01\n"
    )
    return path


@pytest.mark.parametrize("argv,text", CASES, ids=[f"{argv[0]}: {text}" for argv, text in CASES])
def test_every_expected_failure_is_one_line_and_exit_2(argv, text, rows, tmp_path):
    done = run_cli(*(a.format(tmp=tmp_path, rows=rows) for a in argv))
    assert done.returncode == 2 and done.stdout == "", (done.returncode, done.stdout)
    lines = done.stderr.strip().splitlines()
    assert "Traceback" not in done.stderr and len(lines) == 1, done.stderr
    assert lines[0].startswith("jaxgran: error: ") and text in lines[0], lines[0]
