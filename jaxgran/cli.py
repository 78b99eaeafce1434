"""Command line: ``jaxgran coefficients ...`` (see ``jaxgran --help``)."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import warnings

import numpy as np

from ._io import check_writable
from .figures.labels import LABELS as FIGURE_LABELS


class _Parser(argparse.ArgumentParser):
    """Errors as one line on stderr, exit status 2; no abbreviated options (``--part 300``
    would be taken for --particles, but a resume knows only what was typed: see
    :func:`_explicit`)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **{"allow_abbrev": False, **kwargs})

    def error(self, message):
        sys.stderr.write(f"jaxgran: error: {message}\n")
        raise SystemExit(2)


def _add_params(parser, ratios=True, gas_state=True, alpha_required=True):
    parser.add_argument(
        "--alpha", type=float, required=alpha_required, help="gas restitution α in (0, 1]"
    )
    parser.add_argument("--alpha0", type=float, help="tracer restitution α0 (default: --alpha)")
    if ratios:
        parser.add_argument("--size-ratio", type=float, default=1.0, help="ω = σ0/σ (default 1)")
        parser.add_argument("--mass-ratio", type=float, default=1.0, help="μ = m0/m (default 1)")
    parser.add_argument("--lam", type=float, default=1.0, help="λ = Δ0/Δ (default 1)")
    if gas_state:
        parser.add_argument("--phi", type=float, default=0.0, help="solid fraction φ (default 0)")
        parser.add_argument(
            "--gstar", type=float, default=0.0, help="reduced gravity g* (default 0; ±inf allowed)"
        )


def _params(args, **fixed):
    """The Params of the command-line options; ``fixed`` overrides (e.g. swept ratios)."""
    from .params import FIELDS, Params

    p = Params(**{**{f: getattr(args, f) for f in FIELDS}, **fixed}).resolved()
    _chi_warning(p.phi)
    return p


_NOTES = []  # warnings for stderr once the command has succeeded


def _chi_warning(phi):
    """Note one line for stderr if φ lies beyond χ's trusted range (the library's warning,
    which would print its source line too, silenced in the CLI)."""
    from .checks import PHI_CHI, PHI_MAX, chi_range_message

    if isinstance(phi, (int, float)) and PHI_CHI < phi < PHI_MAX:  # beyond: the domain error
        _NOTES.append(f"jaxgran: warning: {chi_range_message(phi)}")


def _noted(command):
    """``command(args)``, then its notes on stderr, one line each, once, and only if it
    succeeded (an expected failure stays one line)."""

    def run(args):
        _NOTES.clear()
        command(args)
        for note in dict.fromkeys(_NOTES):
            sys.stderr.write(note + "\n")

    return run


def _coefficients(args):
    from .theory import DESCRIPTIONS, coefficients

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
    from .sonine import solve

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
    from .figures import make_figures

    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise ValueError(f"--out {args.out!r} is a file, not a folder")
    os.makedirs(args.out, exist_ok=True)
    check_writable(os.path.join(args.out, "fig1.png"), "--out")
    make_figures(args.only, out=args.out, dsmc=args.dsmc, md=args.md, md_long=args.md_long,
                 segregation=args.segregation)  # fmt: skip


def _report(args):
    from .report import write_validation

    if not os.path.isdir(args.figures):
        raise ValueError(f"--figures {args.figures!r} is not a folder")
    check_writable(args.out, "--out")
    check_writable(args.results, "--results")
    print(write_validation(args.figures, args.out))
    _write_results(args)


def _write_results(args):
    from .results import write_results

    print(write_results(args.figures, args.results))


def _phase_diagram(args):
    import csv

    import pandas
    from matplotlib.figure import Figure

    from ._io import atomic
    from .checks import check
    from .figures import save_png
    from .phase import phase_diagram, plot_phase_diagram
    from .sim.driver import check_memory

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


# the options of dsmc/md and where a checkpoint's header keeps each: (group, name)
_RUN_OPTIONS = {
    "alpha": ("params", "alpha"),
    "alpha0": ("params", "alpha0"),
    "size_ratio": ("params", "size_ratio"),
    "mass_ratio": ("params", "mass_ratio"),
    "lam": ("params", "lam"),
    "particles": ("options", "particles"),
    "tracers": ("options", "tracers"),
    "replicas": ("options", "replicas"),
    "seed": ("options", "key"),
    "equilibration": ("options", "equilibration"),
    "collision_times": ("options", "collision_times"),
    "steps_per_collision": ("options", "steps_per_collision"),
    "kick": ("options", "kick"),
    "samples_per_collision": ("options", "samples_per_collision"),
    "engine": ("options", "engine"),
    "gravity": ("options", "gravity"),
    "height": ("options", "height"),
}


def _option(dest):
    return "--" + dest.replace("_", "-")


def _from_checkpoint(args, simulator):
    """Fill ``args`` from the checkpoint ``args.resume``; refuse an option given on the command
    line that disagrees with it (all but --collision-times, which may be extended)."""
    from .gas import solid_fraction
    from .sim.checkpoint import load as load_checkpoint

    saved = load_checkpoint(args.resume, simulator)
    header = saved.header
    for dest, (group, name) in _RUN_OPTIONS.items():
        if not hasattr(args, dest):
            continue
        value = header[group][name]
        value = value[0] if group == "params" else value
        if dest not in args.explicit:
            setattr(args, dest, value)
        elif dest != "collision_times" and getattr(args, dest) != value:
            raise ValueError(
                f"{_option(dest)} {getattr(args, dest)} disagrees with the checkpoint "
                f"{args.resume} ({value}); a resume takes its options from the checkpoint, "
                "and only --collision-times may change"
            )
    phi = header["params"]["phi"][0]
    for name, asked in (("density", args.density), ("phi", args.solid_fraction)):
        given = asked if name == "phi" or asked is None else solid_fraction(asked)
        if name in args.explicit and not math.isclose(given, phi, rel_tol=1e-12):
            raise ValueError(f"--{name} {asked} disagrees with the checkpoint {args.resume}")
    return phi


def _simulate(args, module, label, simulator=None, **options):
    from .checks import check
    from .gas import reduced_density, solid_fraction

    if args.resume is not None:
        phi = _from_checkpoint(args, simulator or module.__name__.rsplit(".", 1)[-1])
        args.density = float(reduced_density(phi))
        args.checkpoint = args.checkpoint or args.resume  # a resumed run keeps saving there
    else:
        if args.solid_fraction is None:
            args.density = args.default_density if args.density is None else args.density
        if args.alpha is None or (args.density is None and args.solid_fraction is None):
            missing = "--alpha" if args.alpha is None else "--density"
            other = "" if args.alpha is None else "--phi, or "
            raise ValueError(f"the option {missing} is required (or {other}--resume FILE)")
        if args.solid_fraction is not None:  # φ as given, nσ² from it
            phi = check("phi", args.solid_fraction)
            args.density = float(reduced_density(phi))
        else:
            phi = solid_fraction(check("n_sigma2", args.density))
    if args.checkpoint is not None:
        check_writable(args.checkpoint, "--checkpoint")
    p = _params(args).replace(phi=phi)
    _chi_warning(float(phi))
    results, _, _ = module.run(
        p,
        key=args.seed,
        replicas=args.replicas,
        collision_times=args.collision_times,
        equilibration=args.equilibration,
        particles=args.particles,
        tracers=args.tracers,
        progress=True,
        checkpoint=args.checkpoint,
        resume=args.resume,
        **{k: getattr(args, k) for k in options},
    )
    r = {k: v for k, v in results[0].items() if k not in ("lags", "msd", "msd_groups")}
    if args.json:  # the c² histograms as lists; a NaN error bar (one group) is null
        print(json.dumps(_jsonable(r), allow_nan=False))
        return
    print(
        f"{label}  α={p.alpha:g} α0={p.alpha0:g} ω={p.size_ratio:g} μ={p.mass_ratio:g} "
        f"λ={p.lam:g} nσ²={args.density:g}  N={args.particles} N0={args.tracers} "
        f"replicas={args.replicas} engine={r['engine']}"
    )
    flat = {
        f"{k}.{q}" if isinstance(v, dict) else k: x
        for k, v in r.items()
        for q, x in (v.items() if isinstance(v, dict) else [(k, v)])
    }
    for key, value in flat.items():  # the histograms etc. only in --json
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            print(f"  {key:<20}{value:>+22.12g}")


def _dsmc(args):
    from .sim import dsmc

    _simulate(args, dsmc, "DSMC", kick=None, steps_per_collision=None, engine=None)


def _md(args):
    from .sim import md

    _simulate(args, md, "MD", samples_per_collision=None, engine=None)


def _segregation(args):
    from .sim import column

    if args.resume is None and args.gravity is None:
        raise ValueError("the option --gravity is required (or --resume FILE)")
    _simulate(args, column, "Segregation (MD in gravity)", simulator="md",
              samples_per_collision=None, gravity=None, height=None, wall=None,
              sonine=None)  # fmt: skip


def _positive(name):
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number > 0, got {text!r}")
        return value

    return parse


def _assignment(text):
    """``NAME=VALUE`` → (NAME, VALUE)."""
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name, value


def _json_number(x):
    """A float for JSON, or None where it is not finite (JSON has no NaN or inf)."""
    x = float(x)
    return x if np.isfinite(x) else None


def _jsonable(value):
    """``value`` with arrays as lists and every float through :func:`_json_number`."""
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return [_json_number(float(x)) for x in value.ravel()]
    return _json_number(value) if isinstance(value, float) else value


def _fit(args):
    from .inverse import fit, read_table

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
        from .inverse import SONINE_KEYS, sonine_model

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


def _add_simulation(parser, tracers, density_required=False):
    """Options shared by ``dsmc`` and ``md`` (--alpha and a required --density are checked
    in :func:`_simulate`: with --resume they come from the checkpoint)."""
    _add_params(parser, gas_state=False, alpha_required=False)
    parser.set_defaults(phi=0.0, gstar=0.0)
    density = parser.add_mutually_exclusive_group()
    density.add_argument(
        "--density",
        type=float,
        default=None,
        metavar="NSIGMA2",
        help="reduced density n σ²"
        + (" (or --phi; one is required)" if density_required else " (default 0.1)"),  # fmt: skip
    )
    density.add_argument(
        "--phi",
        dest="solid_fraction",
        type=float,
        default=None,
        metavar="PHI",
        help="the solid fraction φ = π n σ²/4 instead of --density",
    )
    parser.set_defaults(default_density=None if density_required else 0.1)
    parser.add_argument(
        "--particles", type=int, default=4000, help="gas particles N (default 4000)"
    )
    parser.add_argument(
        "--tracers", type=int, default=tracers, help=f"tracers N0 (default {tracers})"
    )
    parser.add_argument("--replicas", type=int, default=1, help="independent replicas (default 1)")
    parser.add_argument(
        "--collision-times",
        type=float,
        default=200.0,
        help="measured run length in mean free times (default 200)",
    )
    parser.add_argument(
        "--equilibration", type=float, default=20.0, help="discarded mean free times (default 20)"
    )
    parser.add_argument("--seed", type=_seed, default=0, help="random seed in [0, 2^32)")
    parser.add_argument("--checkpoint", metavar="FILE", help="save the state after every chunk")
    parser.add_argument(
        "--resume",
        metavar="FILE",
        help="continue from a checkpoint, with its options (only --collision-times may change; "
        "it keeps saving to FILE unless --checkpoint says otherwise)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _add_engine(parser, what, same):
    from .sim.engines import ENGINES

    kinds = [f"{e.name} ({e.summary}; the default on {e.default_on})" for e in ENGINES.values()]
    parser.add_argument(
        "--engine",
        choices=tuple(ENGINES),
        default=None,
        help=f"{what}: {' or '.join(kinds)}; {same}",
    )


def build_parser():
    parser = _Parser(prog="jaxgran", description="Tracer diffusion in the Δ-model granular gas.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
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

    ds = sub.add_parser("dsmc", help="DSMC of the Δ-model: tracer diffusion from the MSD")
    _add_simulation(ds, tracers=400)
    ds.add_argument(
        "--steps-per-collision",
        type=int,
        default=50,
        help="time steps per mean free time (default 50)",
    )
    ds.add_argument(
        "--kick", action="store_true", help="the tracer also kicks its partners (needs --tracers 1)"
    )
    _add_engine(ds, "step loop", "the same step, different random numbers")
    ds.set_defaults(run=_noted(_dsmc))

    mdp = sub.add_parser("md", help="event-driven MD of Δ-model hard disks: MSD, D0, pressure")
    _add_simulation(mdp, tracers=4, density_required=True)
    mdp.add_argument(
        "--samples-per-collision",
        type=int,
        default=10,
        help="MSD and temperature samples per mean free time (default 10)",
    )
    _add_engine(mdp, "event loop", "both process the same events")
    mdp.set_defaults(run=_noted(_md))

    segp = sub.add_parser(
        "segregation",
        help="MD in gravity between walls: the tracers' profile, s = d ln n0/d ln n, BNE/RBNE",
    )
    _add_simulation(segp, tracers=40, density_required=True)
    segp.add_argument("--gravity", type=_positive("--gravity"), default=None, metavar="G",
                      help="G = m g sigma / T_HSS (required): sigma/G is the gas's scale height "
                      "at the predicted temperature")  # fmt: skip
    segp.add_argument("--height", type=_positive("--height"), default=None, metavar="H",
                      help="the walls' distance in sigma (default: a square box, "
                      "H = sqrt(N / density)); --density is the mean over the box")  # fmt: skip
    segp.add_argument("--wall", type=float, default=3.0, metavar="SIGMAS",
                      help="the wall layers left out of the fit, in sigma (default 3)")  # fmt: skip
    segp.add_argument("--sonine", type=int, choices=range(1, 7), default=None, metavar="K",
                      help="also the converged theory's s at Sonine order K (1-6; "
                      "jaxgran.tracer_transport; ~30 s to compile)")  # fmt: skip
    segp.add_argument("--samples-per-collision", type=int, default=10,
                      help="profile samples per mean free time (default 10)")  # fmt: skip
    segp.set_defaults(run=_noted(_segregation), engine=None)

    from .params import FIELDS
    from .theory import KEYS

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

    from .campaign import command as campaign

    camp = sub.add_parser(
        "campaign",
        allow_abbrev=False,
        help="a sweep of DSMC or MD runs on Dask, resumable (docs/campaigns.md)",
    )
    campaign.add_arguments(camp)
    camp.set_defaults(run=campaign.main)
    return parser


def _seed(text):
    value = int(text)
    if not 0 <= value < 2**32:
        raise argparse.ArgumentTypeError(f"the seed must be in [0, 2^32), got {text}")
    return value


def _is_number(token):
    try:
        float(token)
    except ValueError:
        return False
    return True


def _join_negative_values(argv):
    """``--gstar -inf`` → ``--gstar=-inf``: argparse takes "-inf" or "-1e3" for an option."""
    out = []
    for token in argv:
        if (
            out
            and out[-1].startswith("--")
            and "=" not in out[-1]
            and token.startswith("-")
            and (_is_number(token) or _is_number(token.split(":")[0]))  # also "-1:10:5"
        ):
            out[-1] = f"{out[-1]}={token}"
        else:
            out.append(token)
    return out


def _use_all_cores():
    """One XLA host device per CPU core (the MD runs its replicas and the sweeps their chunks
    across them), unless XLA_FLAGS already says how many; no effect once JAX has started."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        count = f"--xla_force_host_platform_device_count={os.cpu_count() or 1}"
        os.environ["XLA_FLAGS"] = f"{flags} {count}".strip()


def _explicit(argv):
    """The destinations of the options written on the command line (``--foo-bar`` → foo_bar)."""
    return {t[2:].split("=")[0].replace("-", "_") for t in argv if t.startswith("--")}


def _one_line(err):
    """An expected failure as one line: the message, or what and where for an OSError."""
    if isinstance(err, OSError) and err.filename is not None:
        return f"{err.strerror or err}: {err.filename}"
    if isinstance(err, MemoryError):
        return "out of memory: fewer particles, replicas or grid points"
    text = " ".join(str(err).split()) or type(err).__name__
    return text if len(text) < 1000 else text[:1000] + " …"


def main(argv=None):
    """Run the command line; every expected failure is one line on stderr and exit status 2,
    Ctrl-C exits 130 (after the run's checkpoint, if any, is saved)."""
    _use_all_cores()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = None
    try:  # from the first line: a Ctrl-C while the imports run is an interrupt too
        args = build_parser().parse_args(_join_negative_values(argv))
        args.explicit = _explicit(argv)
        import jax

        from ._cache import enable_compilation_cache
        from .checks import TrustedRangeWarning

        jax.config.update("jax_enable_x64", True)
        enable_compilation_cache()
        with warnings.catch_warnings():  # the notes say it in one line (_chi_warning)
            warnings.simplefilter("ignore", TrustedRangeWarning)
            args.run(args)
    except KeyboardInterrupt:
        saved = getattr(args, "checkpoint", None)
        if saved and os.path.isfile(saved):
            sys.stderr.write(
                f"\njaxgran: interrupted; state saved to {saved}: continue with "
                f"jaxgran {args.command} --resume {saved}\n"
            )
        else:
            sys.stderr.write("\njaxgran: interrupted\n")
        return 130
    except (ValueError, OSError, OverflowError, MemoryError, RuntimeError) as err:
        # RuntimeError: a check failing inside compiled code, or XLA out of memory
        sys.stderr.write(f"jaxgran: error: {_one_line(err)}\n")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
