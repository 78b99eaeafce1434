"""The paper's figures, each a function that returns a matplotlib Figure and writes
``<out>/<label>.png`` and the plotted numbers as ``<out>/<label>.csv``.

- :mod:`~jaxgran.figures.labels`: the labels and the function that draws each (data);
- :mod:`~jaxgran.figures.protocols`: the figures' grids, points and run settings (data);
- :mod:`~jaxgran.figures.runs`: the theory curves, the converged theory and the cached runs;
- :mod:`~jaxgran.figures.tables`: the CSVs, written, read back and merged;
- :mod:`~jaxgran.figures.theory`, :mod:`~jaxgran.figures.simulations` and
  :mod:`~jaxgran.figures.segregation`: the drawing (the only modules that import matplotlib,
  with :mod:`~jaxgran.figures.plotting`).

Every name of these modules is also an attribute of this package, loaded on first use (so that
``jaxgran.figures.labels`` and ``.protocols`` stay light)."""

from __future__ import annotations

import importlib
import os
import sys
import time

from .._io import check_writable
from . import labels as _labels

__all__ = ["DSMC_FIGURES", "FIGURES", "MD_FIGURES", "MD_LONG_FIGURES", "make_figures"]

_MODULES = ("labels", "protocols", "runs", "tables", "plotting", "theory", "simulations",
            "segregation")  # fmt: skip
"""The submodules, in the order a name of the package is looked up in them."""

_REGISTRIES = {
    "FIGURES": _labels.THEORY,
    "DSMC_FIGURES": _labels.DSMC,
    "MD_FIGURES": _labels.MD,
    "MD_LONG_FIGURES": _labels.MD_LONG,
    "SEGREGATION_FIGURES": _labels.SEGREGATION,
}
"""label -> figure function, from :mod:`~jaxgran.figures.labels` (``FIGURES``: the theory's)."""


def _resolve(drawn_by):
    """{label: function} of a table of :mod:`~jaxgran.figures.labels` ({label: "module.name"})."""
    out = {}
    for label, where in drawn_by.items():
        module, name = where.split(".")
        out[label] = getattr(importlib.import_module(f".{module}", __name__), name)
    return out


def __getattr__(name):
    if name in _REGISTRIES:
        registry = globals()[name] = _resolve(_REGISTRIES[name])  # one dict, as before
        return registry
    if name in _MODULES:
        return importlib.import_module(f".{name}", __name__)
    if not name.startswith("__"):
        for module in _MODULES:
            module = importlib.import_module(f".{module}", __name__)
            if name in vars(module):
                return vars(module)[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *_REGISTRIES, *_MODULES})


def make_figures(
    labels=None,
    out="figures",
    progress=True,
    dsmc=False,
    md=False,
    md_long=False,
    segregation=False,
):
    """Regenerate the figures ``labels`` into ``out`` and return the labels. Default: every
    theory figure, plus the simulation figures of :data:`DSMC_FIGURES` if ``dsmc``, of
    :data:`MD_FIGURES` if ``md``, of :data:`MD_LONG_FIGURES` if ``md_long`` and
    fig.segregation (:mod:`jaxgran.figures.segregation`) if ``segregation``.
    fig.simcaseI/II hold the points of every method asked for, and keep those of the other
    method from an earlier run (read back from their CSV), so ``--md`` adds MD points to the
    DSMC figure; a label named alone runs DSMC unless ``md``."""
    methods = tuple(m for m, on in (("DSMC", dsmc), ("MD", md)) if on) or ("DSMC",)
    if labels is None:
        labels = list(_labels.THEORY) + (list(_labels.DSMC) if dsmc else [])
        labels += [lab for lab in _labels.MD if md and lab not in labels]
        labels += list(_labels.MD_LONG) if md_long else []
        labels += list(_labels.SEGREGATION) if segregation else []
    labels = list(labels)
    unknown = [lab for lab in labels if lab not in _labels.LABELS]
    if unknown:
        raise ValueError(f"unknown figure label(s) {unknown}; choose from {_labels.LABELS}")
    if out is not None and os.path.isdir(out):  # before any figure is computed
        for label in labels:
            for suffix in (".png", ".csv"):
                check_writable(os.path.join(out, label + suffix), "--out")
    drawn_by = {**_labels.THEORY, **_labels.DSMC, **_labels.MD, **_labels.MD_LONG,
                **_labels.SEGREGATION}  # fmt: skip
    registry = _resolve({label: drawn_by[label] for label in labels})
    t0 = time.perf_counter()
    for k, label in enumerate(labels):
        t = time.perf_counter()
        if label in _labels.SIM_CASES:
            registry[label](out, methods=methods)
        else:
            registry[label](out)
        if progress:
            sys.stderr.write(
                f"[{k + 1}/{len(labels)}] {label}: {time.perf_counter() - t:.1f} s "
                f"-> {os.path.join(out, label)}.png/.csv\n"
            )
    if progress:
        sys.stderr.write(f"done in {time.perf_counter() - t0:.1f} s\n")
    return labels
