"""What the commands share: the parser that fails in one line, the Params options, the notes
printed after a command succeeds, and the JSON and argument helpers."""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np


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
    from ..params import FIELDS, Params

    p = Params(**{**{f: getattr(args, f) for f in FIELDS}, **fixed}).resolved()
    _chi_warning(p.phi)
    return p


_NOTES: list[str] = []  # warnings for stderr once the command has succeeded


def _chi_warning(phi):
    """Note one line for stderr if φ lies beyond χ's trusted range (the library's warning,
    which would print its source line too, silenced in the CLI)."""
    from ..checks import PHI_CHI, PHI_MAX, chi_range_message

    if isinstance(phi, (int, float)) and PHI_CHI < phi < PHI_MAX:  # beyond: the domain error
        _NOTES.append(f"jaxgran: warning: {chi_range_message(phi)}")


def _noted(command):
    """``command(args)``, then its notes on stderr (``args.deprecated``, the old option names
    typed, then :data:`_NOTES`), one line each, once, and only if it succeeded (an expected
    failure stays one line)."""

    def run(args):
        _NOTES.clear()
        command(args)
        for note in dict.fromkeys([*getattr(args, "deprecated", ()), *_NOTES]):
            sys.stderr.write(note + "\n")

    return run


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
