"""The figures' CSVs, the one place they are written, read back and merged: each figure's
``<out>/<label>.png`` and ``<out>/<label>.csv`` (:func:`_save`), the rows of curves, Λ = 0
curves and simulation points, and the simulation figures' rows kept from an earlier CSV
(:func:`_kept_rows`) and completed with the converged theory (:func:`_complete`)."""

from __future__ import annotations

import csv
import math
import os

import numpy as np

from .._io import atomic
from ..params import FIELDS
from ..report import csv_rows, read_row
from .protocols import PARAM_COLUMNS
from .runs import _converged


def _save(fig, rows, label, out):
    if out is None:
        return fig
    os.makedirs(out, exist_ok=True)
    save_png(fig, os.path.join(out, f"{label}.png"))
    with atomic(os.path.join(out, f"{label}.csv"), newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return fig


def save_png(fig, path, dpi=120):
    """``fig`` as a PNG at ``path``, written atomically."""
    with atomic(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=dpi)


def _curve_rows(label, panel, series, p, quantity, raw, value, method="first_sonine"):
    which = dict(label=label, panel=panel, series=series, method=method)
    return [
        {
            **which,
            **{f: float(np.asarray(getattr(p, f))[i]) for f in PARAM_COLUMNS},
            "quantity": quantity,
            "raw": raw[i],
            "value": value[i],
        }
        for i in range(raw.size)
    ]


def _marginal_rows(label, panel, series, base, marginal, method):
    which = dict(label=label, panel=panel, series=series, method=method)
    fixed = {
        f: float(getattr(base, f)) for f in PARAM_COLUMNS if f not in ("size_ratio", "mass_ratio")
    }
    return [
        {
            **which,
            "branch": int(r.branch),
            **fixed,
            "size_ratio": r.size_ratio,
            "mass_ratio": r.mass_ratio,
            "Lambda": r.Lambda,
            "converged": bool(r.converged),
            "breakdown": bool(r.breakdown),
            "artefact": bool(r.artefact),
            "settled": bool(r.settled) if hasattr(r, "settled") else None,  # converged only
        }
        for r in marginal.itertuples()
    ]


SIM_COLUMNS = ["label", "method", "particles", "tracers", "n_sigma2", *PARAM_COLUMNS[:-2],
               "lam", "D0", "D0_err", "theory_D0", "deviation", "ratio", "ratio_err",
               "theory_ratio", "T", "delta_star", "gamma0", "collisions", "theory_D0_sonine",
               "theory_ratio_sonine",
               "theory_gamma0", "theory_gamma0_sonine", "a2", "theory_a2_sonine", "a2_tracer",
               "theory_b2_sonine", "sonine_settled"]  # fmt: skip


def _point_rows(label, method, n_sigma2, points, results, run, ref=None):
    """CSV rows of simulation points run with the settings ``run``; with ``ref`` (a function of
    a point giving the results of its reference point) also D0*/D0*(ref) and its theory."""
    rows = []
    for q, r in zip(points, results):
        row = dict(
            label=label,
            method=method,
            particles=run["particles"],
            tracers=run["tracers"],
            n_sigma2=n_sigma2,
            phi=math.pi * n_sigma2 / 4,  # Eq. (1.14)
            alpha=q["alpha"],
            alpha0=q["alpha0"],
            size_ratio=q.get("size_ratio", 1.0),
            mass_ratio=q.get("mass_ratio", 1.0),
            lam=q["lam"],
            D0=r["D0"],
            D0_err=r["D0_err"],
            theory_D0=r["theory_D0"],
            deviation=r["D0"] / r["theory_D0"] - 1,
            T=r["T"],
            delta_star=r["delta_star"],
            gamma0=r["gamma0"],
            collisions=r["collisions"],
            a2=r["a2"],
            a2_tracer=r.get("a2_tracer", ""),
        )
        if ref is not None:
            r1 = ref(q)
            row["ratio"] = r["D0"] / r1["D0"]
            row["ratio_err"] = (
                row["ratio"] * math.hypot(r["D0_err"] / r["D0"], r1["D0_err"] / r1["D0"])
                if r is not r1
                else 0.0
            )
            row["theory_ratio"] = r["theory_D0"] / r1["theory_D0"]
            row["deviation"] = row["ratio"] / row["theory_ratio"] - 1
        rows.append(row)
    return rows


def _kept_rows(out, label, methods):
    """Rows of the methods not rerun, from the figure's previous CSV (if any)."""
    path = None if out is None else os.path.join(out, f"{label}.csv")
    if path is None or not os.path.exists(path):
        return []
    kept = []
    for line, r in csv_rows(path):
        r["method"] = r.get("method") or "DSMC"  # CSVs from before the MD had DSMC only
        if r["method"] not in methods:
            try:
                kept.append(read_row(path, line, r))
            except ValueError as err:
                raise ValueError(f"{err} (a kept {r['method']} row): delete the file or "
                                 "rerun both methods") from None  # fmt: skip
    return kept


def _save_points(fig, rows, label, out):
    """Save a simulation figure with its rows (:func:`_complete`-d) in :data:`SIM_COLUMNS`."""
    return _save(fig, [{c: r.get(c, "") for c in SIM_COLUMNS} for r in _complete(rows)], label,
                 out)  # fmt: skip


def _complete(rows):
    """The rows completed with the converged theory: D0* and, for rows with a ratio,
    D0*(α)/D0*(1) (the elastic point has Δ = 0, so any λ); rows kept from an earlier CSV that
    already have them keep theirs."""
    new = [r for r in rows if r.get("theory_D0_sonine", "") == ""]
    params = [{f: r[f] for f in FIELDS if f in r} for r in new]
    s = _converged(params + [{**q, "alpha": 1.0, "alpha0": 1.0} for q in params]) if new else None
    n = len(new)
    for k, r in enumerate(new):
        r["theory_D0_sonine"] = float(s.D0[k])
        r["theory_gamma0"] = float(s.gamma0_1[k])
        r["theory_gamma0_sonine"] = float(s.gamma0[k])
        r["theory_a2_sonine"] = float(s.a[k, 0])
        r["theory_b2_sonine"] = float(s.b[k, 0])
        r["sonine_settled"] = bool(s.settled[k])
        if r.get("ratio", "") != "":
            r["theory_ratio_sonine"] = float(s.D0[k] / s.D0[n + k])
    return rows
