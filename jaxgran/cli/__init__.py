"""Command line: ``jaxgran coefficients ...`` (see ``jaxgran --help``). The commands live in
:mod:`.theory` (coefficients, figures, report, phase-diagram, fit) and :mod:`.simulate`
(dsmc, md, segregation, their options built from the run settings' dataclass fields)."""

from __future__ import annotations

import argparse
import os
import sys
import warnings

from . import simulate, theory
from ._common import _is_number, _Parser
from .simulate import _from_checkpoint  # noqa: F401  (tests and tools read a resume's options)
from .theory import _trusted  # noqa: F401


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command (each subcommand's ``run`` set as its default)."""
    parser = _Parser(prog="jaxgran", description="Tracer diffusion in the Δ-model granular gas.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    theory.add_commands(sub)
    simulate.add_commands(sub)
    theory.add_fit(sub)

    from ..campaign import command as campaign

    camp = sub.add_parser(
        "campaign",
        allow_abbrev=False,
        help="a sweep of DSMC or MD runs on Dask, resumable (docs/campaigns.md)",
    )
    campaign.add_arguments(camp)
    camp.set_defaults(run=campaign.main)
    return parser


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


def _one_line(err):
    """An expected failure as one line: the message, or what and where for an OSError."""
    if isinstance(err, OSError) and err.filename is not None:
        return f"{err.strerror or err}: {err.filename}"
    if isinstance(err, MemoryError):
        return "out of memory: fewer particles, replicas or grid points"
    text = " ".join(str(err).split()) or type(err).__name__
    return text if len(text) < 1000 else text[:1000] + " …"


def main(argv: list[str] | None = None) -> int:
    """Run the command line; every expected failure is one line on stderr and exit status 2,
    Ctrl-C exits 130 (after the run's checkpoint, if any, is saved)."""
    _use_all_cores()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = None
    try:  # from the first line: a Ctrl-C while the imports run is an interrupt too
        args = build_parser().parse_args(_join_negative_values(argv))
        args.explicit = simulate.explicit(argv)
        import jax

        from .._cache import enable_compilation_cache
        from ..checks import TrustedRangeWarning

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
                f"jaxgran {getattr(args, 'command', '')} --resume {saved}\n"
            )
        else:
            sys.stderr.write("\njaxgran: interrupted\n")
        return 130
    except (ValueError, OSError, OverflowError, MemoryError, RuntimeError) as err:
        # RuntimeError: a check failing inside compiled code, or XLA out of memory
        sys.stderr.write(f"jaxgran: error: {_one_line(err)}\n")
        return 2
    return 0
