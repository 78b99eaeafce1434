"""The simulation commands ``dsmc``, ``md`` and ``segregation``. Their options are the fields of
:class:`~jaxgran.sim.settings.RunSettings` and of the simulator's ``Options`` (name, default,
help text, deprecated name), so that an option, its default and the checkpoint header's name
for it are written once, in the dataclass; beside them the parameter point (``--alpha``, …,
``--density`` or ``--phi``), ``--engine`` (from the engine registry) and ``--json``."""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import Field, fields

from .._io import check_writable
from ..sim.settings import RunSettings, flag
from ._common import _add_params, _chi_warning, _jsonable, _noted, _params, _positive, _seed

_PARAMS = ("alpha", "alpha0", "size_ratio", "mass_ratio", "lam")  # a resume's, from its header


def _spec(simulator: str):
    from importlib import import_module

    return import_module(f"jaxgran.sim.{simulator}").SPEC


def _fields(spec) -> list[Field]:
    """The run settings' fields and the simulator's options' fields."""
    return [*fields(RunSettings), *fields(spec.options)]


class _Deprecated(argparse.Action):
    """An old option's name: its value to the new option's destination, and a note for stderr
    (``args.deprecated``) once the command has succeeded (:func:`._common._noted`)."""

    def __init__(self, *args, new: str, **kwargs):
        self.new = new
        super().__init__(*args, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        notes = getattr(namespace, "deprecated", None) or []
        notes.append(f"jaxgran: warning: {option_string} is deprecated: use {self.new}")
        namespace.deprecated = notes


_TYPES = {"int": int, "float": float, "str": str}


def add_field(parser, f: Field, default=None, **kwargs) -> None:
    """The option of dataclass field ``f`` (and its deprecated name, hidden): its flag, type,
    default (``default``: another one for this command) and help from the field; ``kwargs``
    override argparse's."""
    default = f.default if default is None else default
    meta, name = f.metadata, flag(f)
    if str(f.type) == "bool":
        parser.add_argument(name, dest=f.name, action="store_true", help=meta["help"], **kwargs)
        return
    shown = "" if default is None else f" (default {default:g})"
    options = dict(dest=f.name, type=_TYPES[str(f.type).split(" | ")[0]], default=default,
                   metavar=meta.get("metavar"), help=meta["help"] + shown)  # fmt: skip
    if f.name == "key":
        options["type"] = _seed
    options.update(kwargs)
    parser.add_argument(name, **options)
    if meta.get("old"):
        old = "--" + meta["old"].replace("_", "-")
        hidden = {**options, "help": argparse.SUPPRESS}
        parser.add_argument(old, action=_Deprecated, new=name, **hidden)


def _field(cls, name: str) -> Field:
    return next(f for f in fields(cls) if f.name == name)


def _flags() -> dict[str, str]:
    """Every simulation option's typed name (``--foo-bar`` as foo_bar, old names too) → its
    destination, for the dsmc and md specs."""
    out = {}
    for spec in (_spec("dsmc"), _spec("md")):
        for f in _fields(spec):
            out[flag(f)[2:].replace("-", "_")] = f.name
            if f.metadata.get("old"):
                out[f.metadata["old"]] = f.name
    return out


def explicit(argv) -> set[str]:
    """The destinations of the options written on the command line (``--foo-bar`` → foo_bar,
    ``--seed`` → key, an old name → its field)."""
    typed = {t[2:].split("=")[0].replace("-", "_") for t in argv if t.startswith("--")}
    names = _flags()
    return {names.get(t, t) for t in typed}


def _from_checkpoint(args: argparse.Namespace, simulator: str) -> float:
    """Fill ``args`` from the checkpoint ``args.resume``; refuse an option given on the command
    line that disagrees with it (all but --duration, which may be extended)."""
    from ..gas import solid_fraction
    from ..sim.checkpoint import load as load_checkpoint

    spec = _spec(simulator)
    saved = load_checkpoint(args.resume, simulator, spec.options)
    header = saved.header
    dests = {name: ("params", name, "--" + name.replace("_", "-")) for name in _PARAMS}
    dests.update({f.name: ("options", f.name, flag(f)) for f in _fields(spec)
                  if f.metadata.get("header", True)})  # fmt: skip
    dests["engine"] = ("options", "engine", "--engine")
    for dest, (group, name, option) in dests.items():
        if not hasattr(args, dest) or name not in header[group]:
            continue
        value = header[group][name]
        value = value[0] if group == "params" else value
        if dest not in args.explicit:
            setattr(args, dest, value)
        elif dest != "duration" and getattr(args, dest) != value:
            raise ValueError(
                f"{option} {getattr(args, dest)} disagrees with the checkpoint "
                f"{args.resume} ({value}); a resume takes its options from the checkpoint, "
                "and only --duration may change"
            )
    phi = header["params"]["phi"][0]
    for name, asked in (("density", args.density), ("phi", args.solid_fraction)):
        given = asked if name == "phi" or asked is None else solid_fraction(asked)
        if name in args.explicit and not math.isclose(given, phi, rel_tol=1e-12):
            raise ValueError(f"--{name} {asked} disagrees with the checkpoint {args.resume}")
    return phi


def _simulate(args, run, label, simulator, extra=()):
    """``run(p, **options)``: the command's parameter point and the fields of its spec found in
    ``args`` (and the ``extra`` options of ``run``), then the first point's results printed."""
    from ..checks import check
    from ..gas import reduced_density, solid_fraction

    if args.resume is not None:
        phi = _from_checkpoint(args, simulator)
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
    names = [f.name for f in _fields(_spec(simulator)) if hasattr(args, f.name)] + list(extra)
    results, _, _ = run(p, **{**{k: getattr(args, k) for k in names}, "progress": True})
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
    from ..sim import dsmc

    _simulate(args, dsmc.run, "DSMC", "dsmc")


def _md(args):
    from ..sim import md

    _simulate(args, md.run, "MD", "md")


def _segregation(args):
    from ..sim import column

    if args.resume is None and args.gravity is None:
        raise ValueError("the option --gravity is required (or --resume FILE)")
    _simulate(args, column.run, "Segregation (MD in gravity)", "md", extra=("wall", "sonine"))


def _add_simulation(parser, spec, density_required=False, **defaults):
    """The options of a simulation command: the parameter point, the density, every field of
    the run settings and of ``spec.options`` with ``cli`` (``defaults``: this command's own),
    ``--json``. --alpha and a required --density are checked in :func:`_simulate`: with
    --resume they come from the checkpoint."""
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
    for f in _fields(spec):
        if f.metadata.get("cli", True):
            add_field(parser, f, defaults.get(f.name))
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _add_engine(parser, what, same):
    from ..sim.engines import ENGINES

    kinds = [f"{e.name} ({e.summary}; the default on {e.default_on})" for e in ENGINES.values()]
    parser.add_argument(
        "--engine",
        choices=tuple(ENGINES),
        default=None,
        help=f"{what}: {' or '.join(kinds)}; {same}",
    )


def add_commands(sub):
    """The subcommands dsmc, md and segregation."""
    dsmc, md = _spec("dsmc"), _spec("md")
    ds = sub.add_parser("dsmc", help="DSMC of the Δ-model: tracer diffusion from the MSD")
    _add_simulation(ds, dsmc)
    _add_engine(ds, "step loop", "the same step, different random numbers")
    ds.set_defaults(run=_noted(_dsmc))

    mdp = sub.add_parser("md", help="event-driven MD of Δ-model hard disks: MSD, D0, pressure")
    _add_simulation(mdp, md, density_required=True)
    _add_engine(mdp, "event loop", "both process the same events")
    mdp.set_defaults(run=_noted(_md))

    segp = sub.add_parser(
        "segregation",
        help="MD in gravity between walls: the tracers' profile, s = d ln n0/d ln n, BNE/RBNE",
    )
    _add_simulation(segp, md, density_required=True, tracers=40)
    add_field(segp, _field(md.options, "gravity"), type=_positive("--gravity"), metavar="G",
              help=_field(md.options, "gravity").metadata["help"] + " (required)")  # fmt: skip
    add_field(segp, _field(md.options, "height"), type=_positive("--height"), metavar="H",
              help=_field(md.options, "height").metadata["help"] + "; --density is the mean "
              "over the box")  # fmt: skip
    segp.add_argument("--wall", type=float, default=3.0, metavar="SIGMAS",
                      help="the wall layers left out of the fit, in sigma (default 3)")  # fmt: skip
    segp.add_argument("--sonine", type=int, choices=range(1, 7), default=None, metavar="K",
                      help="also the converged theory's s at Sonine order K (1-6; "
                      "jaxgran.tracer_transport; ~30 s to compile)")  # fmt: skip
    segp.set_defaults(run=_noted(_segregation), engine=None)
