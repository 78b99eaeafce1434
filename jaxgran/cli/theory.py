"""The commands of the theory and the paper: ``coefficients``, ``figures``, ``report``,
``phase-diagram`` and ``fit``."""

from __future__ import annotations

import argparse
import json
import math
import os

import numpy as np

from .._io import check_writable
from ..figures.labels import LABELS as FIGURE_LABELS
from ._common import _add_params, _assignment, _is_number, _json_number, _noted, _params, _seed


def _coefficients(args):
    from ..theory import DESCRIPTIONS, coefficients

    if args.sonine is None and (args.P is not None or args.P0 is not None):
        raise ValueError("--P and --P0 are the orders of --sonine K: give --sonine too")
    p = _params(args)
    values = {k: float(v) for k, v in coefficients(p).items()}
    _trusted(values)
    converged = None if args.sonine is None else _sonine(p, args)
    if args.json:
        print(json.dumps({**values, **({} if converged is None else {"sonine": converged})},
                         allow_nan=False))  # fmt: skip
        return
    print(
        f"α={p.alpha:g} α0={p.alpha0:g} ω={p.size_ratio:g} μ={p.mass_ratio:g} "
        f"φ={p.phi:g} λ={p.lam:g} g*={p.gstar:g}"
    )
    for key, value in values.items():
        symbol, text = DESCRIPTIONS[key]
        print(f"  {key:<12}{symbol:<13}{value:>+22.15e}   {text}")
    if converged is not None:
        print(f"converged Sonine theory, P={converged['P']} P0={converged['P0']} "
              f"K={converged['K']} (jaxgran.sonine):")  # fmt: skip
        for key in ("delta_star", "gamma0", "D0", "DT", "D", "Lambda"):
            print(f"  {key:<12}{converged[key]:>+22.15e}")
        for key in ("a", "b"):
            print(f"  {key:<12}{' '.join(f'{x:+.6e}' for x in converged[key])}")
        for flag in converged["flags"]:
            print(f"  warning: {flag}")


def _sonine(p, args):
    """The ``"sonine"`` object of ``coefficients --sonine K``: the converged theory at orders
    P = P0 = K unless --P/--P0 say otherwise; its flags (a result not to be trusted) kept."""
    from ..sonine import solve

    K = args.sonine
    s = solve(p, K if args.P is None else args.P, K if args.P0 is None else args.P0, K)
    values = dict(
        order=K, P=s.P, P0=s.P0, K=s.K, delta_star=float(s.delta_star),
        a=[float(x) for x in s.a], gamma0=float(s.gamma0), b=[float(x) for x in s.b],
        D0=float(s.D0), D0_lower=float(s.D0_lower), gamma0_lower=float(s.gamma0_lower),
        **{k: float(s[k]) for k in ("DT", "D", "Lambda", "DT_lower", "D_lower", "Lambda_lower")},
        flags=s.flags,
    )  # fmt: skip
    if not bool(s.converged):
        raise ValueError(f"the converged Sonine theory failed here: {'; '.join(s.flags)}")
    bad = [k for k in ("DT", "D", "Lambda", "DT_lower", "D_lower", "Lambda_lower")
           if not math.isfinite(values[k])]  # fmt: skip
    if bad:  # a pole: the order-K diffusion matrix of 𝓐0 singular (a relaxation gap at 0)
        raise ValueError(f"the converged {', '.join(bad)} are not finite here (a pole)")
    return values


def _trusted(values):
    """Refuse a coefficient set with a non-finite value (a pole of D_T*, Λ: a relaxation gap
    at zero) or whose γ0 root did not converge (|ζ0*| at γ0 above 1e-8 ν_D*)."""
    bad = [k for k, v in values.items() if not math.isfinite(v)]
    if bad:
        raise ValueError(
            f"the theory is not finite here: {', '.join(f'{k} = {values[k]}' for k in bad)} "
            "(a pole: see jaxgran.relaxation_gaps)"
        )
    if abs(values["zeta0"]) > 1e-8 * abs(values["nu_D"]):
        raise ValueError(f"the gamma0 root did not converge (zeta0* = {values['zeta0']:.3g})")


def _range(text):
    """``LO:HI:N`` → (LO, HI, N) with LO < HI and N ≥ 2."""
    try:
        lo, hi, n = text.split(":")
        lo, hi, n = float(lo), float(hi), int(n)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO:HI:N, got {text!r}") from None
    if not lo < hi:
        raise argparse.ArgumentTypeError(f"range {text!r} is inverted or empty (need LO < HI)")
    if n < 2:
        raise argparse.ArgumentTypeError(f"range {text!r} needs N >= 2 points")
    return lo, hi, n


def _figures(args):
    from ..figures import make_figures

    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise ValueError(f"--out {args.out!r} is a file, not a folder")
    os.makedirs(args.out, exist_ok=True)
    check_writable(os.path.join(args.out, "fig1.png"), "--out")
    make_figures(args.only, out=args.out, dsmc=args.dsmc, md=args.md, md_long=args.md_long,
                 segregation=args.segregation)  # fmt: skip


def _report(args):
    from ..report import write_validation

    if not os.path.isdir(args.figures):
        raise ValueError(f"--figures {args.figures!r} is not a folder")
    check_writable(args.out, "--out")
    check_writable(args.results, "--results")
    print(write_validation(args.figures, args.out))
    _write_results(args)


def _write_results(args):
    from ..results import write_results

    print(write_results(args.figures, args.results))


def _phase_diagram(args):
    import csv

    import pandas
    from matplotlib.figure import Figure

    from .._io import atomic
    from ..checks import check
    from ..figures import save_png
    from ..phase import phase_diagram, plot_phase_diagram
    from ..sim.driver import check_memory

    for name in ("size_ratio", "mass_ratio"):
        check(name, np.asarray(getattr(args, name)[:2]))
    points = args.size_ratio[2] * args.mass_ratio[2]
    check_memory(points * 8 * 16, f"a grid of {points:,} points", "fewer grid points")
    out = args.out
    if not out or out.endswith(("/", os.sep)) or os.path.isdir(out):
        raise ValueError(f"--out {out!r} must be a file prefix (PREFIX.png, .csv), not a folder")
    out = out[: -len(".png")] if out.endswith(".png") else out
    folder = os.path.dirname(out)
    if folder and os.path.exists(folder) and not os.path.isdir(folder):
        raise ValueError(f"--out {out!r}: {folder!r} is a file, not a folder")
    if folder:
        os.makedirs(folder, exist_ok=True)
    for suffix in (".png", ".csv", "_marginal.csv"):
        check_writable(out + suffix, "--out")
    space = np.geomspace if args.log else np.linspace
    w, m = space(*args.size_ratio), space(*args.mass_ratio)
    p = _params(args, size_ratio=1.0, mass_ratio=1.0)  # both swept below
    K = args.sonine
    if K is None:
        diagrams = {"first_sonine": phase_diagram(p, w, m, log=args.log)}
    else:  # first Sonine beside it: its grid is cheap, and it has its own refinement
        diagrams = {
            "first_sonine": phase_diagram(p, w, m, log=args.log),
            f"sonine{K}": phase_diagram(p, w, m, log=args.log, sonine=K),
        }
    fig = Figure(figsize=(5.5, 4.5), layout="constrained")
    ax = fig.add_subplot()
    for (method, diagram), style in zip(diagrams.items(), ("--", "-")):
        shade = method != "first_sonine" or K is None  # the regions of the converged Λ
        label = r"$\Lambda=0$" if K is None else (
            "first Sonine" if method == "first_sonine" else f"Sonine order {K}")  # fmt: skip
        plot_phase_diagram(diagram, ax, linestyle=style if K else "-", label=label,
                           shade=shade, poles=shade)  # fmt: skip
        if method != "first_sonine":
            mg = diagram.marginal
            loose = mg[mg.converged & ~mg.settled]
            ax.plot(loose.size_ratio, loose.mass_ratio, "o", mfc="none", color="k", ms=3,
                    mew=0.6, label=f"not settled at order {K}" if len(loose) else None)  # fmt: skip
    ax.set_title(f"α={p.alpha:g}, α0={p.alpha0:g}, φ={p.phi:g}, λ={p.lam:g}, g*={p.gstar:g}")
    ax.legend(loc="best", fontsize=7)
    save_png(fig, f"{out}.png")
    grids = [d.grid["Lambda"].values for d in diagrams.values()]
    with atomic(f"{out}.csv", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(
            ["size_ratio", "mass_ratio", "Lambda"] + ([f"Lambda_sonine{K}"] if K else [])
        )
        for i, wi in enumerate(w):
            for j, mj in enumerate(m):
                writer.writerow(
                    [repr(float(wi)), repr(float(mj)), *(repr(float(L[i, j])) for L in grids)]
                )
    tables = [d.marginal.assign(method=method) for method, d in diagrams.items()]
    with atomic(f"{out}_marginal.csv", newline="") as fh:
        pandas.concat(tables, ignore_index=True).to_csv(fh, index=False, float_format="%.17g")
    counts = []
    for method, d in diagrams.items():
        mg = d.marginal
        counts.append(
            f"{method}: {int(mg.converged.sum())} refined Λ = 0 points on "
            f"{mg[~mg.artefact].branch.nunique()} branch(es), "
            f"{mg[mg.artefact].branch.nunique()} short one(s) inside the breakdown region, "
            f"{int((~mg.converged).sum())} sign changes without a zero"
            + (
                f", {int((mg.converged & ~mg.settled).sum())} not settled"
                if "settled" in mg
                else ""
            )
        )
    print(
        f"{out}.png, {out}.csv ({grids[0].size} points), {out}_marginal.csv ({'; '.join(counts)})"
    )


def _fit(args):
    from ..inverse import fit, read_table

    fixed = {}
    for name, value in args.fixed:
        try:
            fixed[name] = float(value)
        except ValueError:
            raise ValueError(f"--fixed {name}={value}: the value is not a number") from None
    data = read_table(args.data)
    if data.empty:
        raise ValueError(f"{args.data} has no data rows")
    both = set(fixed) & set(args.free)
    if both:
        raise ValueError(f"--fixed {sorted(both)[0]} is also --free: a field is fixed or fitted")
    for column, value in args.where:
        if column not in data.columns:
            raise ValueError(f"--where {column}: {args.data} has no column {column!r}")
        data = data[_matches(data[column], value)]
    if data.empty:
        raise ValueError(f"no rows of {args.data} are left after --where")
    clash = set(fixed) & set(data.columns)
    if clash:
        raise ValueError(f"--fixed {sorted(clash)[0]} is also a column of {args.data}")
    targets = list(args.target)
    if args.sonine:
        from ..inverse import SONINE_KEYS, sonine_model

        other = [t for t in targets if t not in SONINE_KEYS]
        if other:
            raise ValueError(f"--sonine fits {', '.join(SONINE_KEYS)}; --target {other[0]} is "
                             "first Sonine only (drop --sonine)")  # fmt: skip
        models = [sonine_model(t, args.sonine) for t in targets]
    elif set(targets) & {"a2", "b2"}:
        raise ValueError("--target a2 or b2 needs --sonine K (first Sonine has a2 = b2 = 0)")
    else:
        models = targets
    result = fit(
        models,
        data,
        target=targets,
        free=args.free,
        base=fixed,
        starts=args.starts,
        key=args.seed,
        optimizer=args.optimizer,
    )
    out = {
        "values": {n: float(result.values[n]) for n in result.names},
        "errors": {n: _json_number(result.errors[n]) for n in result.names},
        "covariance": [[_json_number(c) for c in row] for row in np.asarray(result.covariance)],
        "chi2": _json_number(result.chi2),
        "dof": result.dof,
        "chi2_dof": _json_number(result.chi2_dof),
        "converged": bool(result.converged),
        "flags": result.flags,
    }
    if args.json:
        print(json.dumps(out, allow_nan=False))
        return
    theory = f"converged theory, order {args.sonine}" if args.sonine else "first Sonine"
    print(f"fit of {', '.join(args.target)} ({theory}) to {len(data)} rows of {args.data}")
    for n in result.names:
        error = out["errors"][n]
        error = "undetermined" if error is None else f"{error:.3g}"
        print(f"  {n:<12}{out['values'][n]:>+20.10g}  ± {error}")
    chi2_dof = "undefined" if out["chi2_dof"] is None else f"{out['chi2_dof']:.4g}"
    print(
        f"  chi2 = {float(result.chi2):.6g}, dof = {out['dof']}, chi2/dof = {chi2_dof}, "
        f"converged: {'yes' if out['converged'] else 'NO'}"
    )
    for flag in out["flags"]:
        print(f"  warning: {flag}")


def _matches(column, value):
    """Rows whose ``column`` equals ``value``: as numbers when both are, else as text."""
    from pandas.api.types import is_numeric_dtype

    if is_numeric_dtype(column) and _is_number(value):
        return np.isclose(column.to_numpy(dtype=float), float(value), rtol=1e-12, atol=0)
    return column.astype(str) == value


def add_commands(sub):
    """The subcommands coefficients, figures, report and phase-diagram."""
    coef = sub.add_parser("coefficients", help="all reduced coefficients at one parameter point")
    _add_params(coef)
    coef.add_argument("--json", action="store_true", help="print one JSON object")
    coef.add_argument(
        "--sonine",
        type=int,
        metavar="K",
        help="also the converged (Galerkin-Sonine) Δ*, a, γ0, b, D0*, D_T*, D*, Λ at order K "
        "(jaxgran.sonine)",
    )
    coef.add_argument("--P", type=int, help="gas Sonine order with --sonine (default K)")
    coef.add_argument("--P0", type=int, help="tracer Sonine order with --sonine (default K)")
    coef.set_defaults(run=_noted(_coefficients))

    # the labels are plain data (jaxgran.figures.labels: no matplotlib); make_figures checks
    # them, in one line that names them all
    figs = sub.add_parser("figures", help="regenerate the paper's figures (PNG + CSV)")
    figs.add_argument(
        "--only",
        nargs="+",
        metavar="LABEL",
        help="only these labels (the figures' file names): " + ", ".join(FIGURE_LABELS),
    )
    figs.add_argument("--dsmc", action="store_true", help="also the DSMC figures (several minutes)")
    figs.add_argument("--md", action="store_true", help="also the MD figures (~16 minutes)")
    figs.add_argument(
        "--md-long",
        action="store_true",
        help="also the MD figures at the paper's set-up (N = 4000, one tracer, 64 replicas): "
        "fig.MSD (lags to 300 τ) and fig.cloud from the same runs, fig.MSD_size (N = 1000 to "
        "16000, 1 or 4 tracers); ~7 minutes",
    )
    figs.add_argument(
        "--segregation",
        action="store_true",
        help="also fig.segregation: MD in gravity, the tracers' slope s against the theory and "
        "the BNE/RBNE verdicts on fig_seg2 (8 runs; ~10 minutes)",
    )
    figs.add_argument("--out", default="figures", help="output folder (default: figures)")
    figs.set_defaults(run=_figures)

    rep = sub.add_parser(
        "report", help="docs/validation.md and docs/results.md from the figures' CSVs"
    )
    rep.add_argument("--figures", default="figures", help="the CSVs' folder (default figures)")
    rep.add_argument("--out", default=os.path.join("docs", "validation.md"), help="output file")
    rep.add_argument(
        "--results",
        default=os.path.join("docs", "results.md"),
        help="what the runs show, from the same CSVs (default docs/results.md)",
    )
    rep.set_defaults(run=_report)

    pd = sub.add_parser("phase-diagram", help="sign of Λ over an (ω, μ) grid and its Λ = 0 curves")
    _add_params(pd, ratios=False)
    pd.add_argument("--size-ratio", type=_range, required=True, metavar="LO:HI:N", help="ω grid")
    pd.add_argument("--mass-ratio", type=_range, required=True, metavar="LO:HI:N", help="μ grid")
    pd.add_argument("--log", action="store_true", help="log-spaced grid and log axes")
    pd.add_argument("--sonine", type=int, choices=range(1, 7), metavar="K", default=None,
                    help="also the converged Λ = 0 curves at Sonine order K (1-6; "
                    "jaxgran.tracer_transport)")  # fmt: skip
    pd.add_argument(
        "--out", required=True, metavar="PREFIX", help="writes PREFIX.png, .csv, _marginal.csv"
    )
    pd.set_defaults(run=_noted(_phase_diagram))


def add_fit(sub):
    """The subcommand fit."""
    from ..params import FIELDS
    from ..theory import KEYS

    fitp = sub.add_parser(
        "fit", help="fit Params fields to measured data (CSV) with error bars (optax L-BFGS)"
    )
    fitp.add_argument(
        "data",
        metavar="DATA.csv",
        help="columns named like Params fields, the target and <target>_err",
    )
    fitp.add_argument(
        "--target",
        action="append",
        required=True,
        choices=KEYS + ("a2", "b2"),
        metavar="KEY",
        help="measured column, fitted by the theory quantity of that name (repeatable)",
    )
    fitp.add_argument(
        "--sonine",
        type=int,
        choices=range(1, 7),
        default=0,
        metavar="K",
        help="fit with the converged theory at P = P0 = K (D0, gamma0, delta_star, a2, b2)",
    )
    fitp.add_argument(
        "--free",
        action="append",
        required=True,
        choices=FIELDS,
        metavar="FIELD",
        help=f"a fitted Params field (repeatable): {', '.join(FIELDS)}",
    )
    fitp.add_argument(
        "--fixed",
        action="append",
        type=_assignment,
        default=[],
        metavar="FIELD=VALUE",
        help="a Params field that is not a column (repeatable; alpha0 defaults to alpha)",
    )
    fitp.add_argument(
        "--where",
        action="append",
        type=_assignment,
        default=[],
        metavar="COLUMN=VALUE",
        help="keep only the rows with this value (repeatable), e.g. method=MD",
    )
    fitp.add_argument("--starts", type=int, default=8, help="starting points (default 8)")
    fitp.add_argument("--optimizer", choices=("lbfgs", "adam"), default="lbfgs")
    fitp.add_argument(
        "--seed", type=_seed, default=0, help="draws the extra starting points, in [0, 2^32)"
    )
    fitp.add_argument("--json", action="store_true", help="print one JSON object")
    fitp.set_defaults(run=_fit)
