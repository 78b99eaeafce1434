"""Regimes of the tracer's mean-square displacement (Sec. "Regimes in the MSD"): the local
slope D(t) = (1/2d) d⟨Δr²⟩/dt and a statistical test for two diffusive regimes.

All functions take the MSD per independent group of tracers (a replica, or a group of tracers
within one), ``curves`` of shape (groups, lags), as :func:`jaxgran.dsmc.measure` and
:func:`jaxgran.md.measure` return it (``msd_groups``, on the lag times ``lags``); errors are
standard errors over the groups, so they include the run-to-run spread. d = 2.

Formerly ``jaxgran.msd``, a name that the variable ``msd`` shadowed; it still imports, with a
``DeprecationWarning``.
"""

from __future__ import annotations

import math

import numpy as np

from .statistics import standard_error

__all__ = [
    "local_slope",
    "regime_windows",
    "tracer_D",
    "two_regimes",
    "two_regimes_in_tau",
    "window_slope",
]


def _slopes(t, curves):
    """Least-squares slope of each curve (rows) against t, over all of t."""
    tc = t - t.mean()
    return (curves - curves.mean(axis=1, keepdims=True)) @ tc / (tc @ tc)


def _mean_and_error(x):
    return float(np.mean(x)), float(standard_error(x))


def window_slope(t, curves, lo, hi):
    """D = slope/4 of the MSD on lo ≤ t ≤ hi (Eq. 5.2b), from a straight-line fit per group:
    (mean, standard error over groups). ``ValueError`` if fewer than 3 lags fall inside."""
    t, curves = np.asarray(t, float), np.atleast_2d(np.asarray(curves, float))
    inside = (t >= lo) & (t <= hi)
    if inside.sum() < 3:
        raise ValueError(f"fewer than 3 lags in the window [{lo:g}, {hi:g}]")
    return _mean_and_error(_slopes(t[inside], curves[:, inside]) / 4.0)


def local_slope(t, curves, width=5):
    """The local slope D(t) = (1/4) d⟨Δr²⟩/dt on the lag grid: a straight-line fit of each
    group's MSD over ``width`` consecutive lags (a constant factor in t on the log-spaced
    grid), placed at their geometric mean. Returns (t_mid, D, error), each of length
    lags − width + 1, with the mean and standard error over groups."""
    t, curves = np.asarray(t, float), np.atleast_2d(np.asarray(curves, float))
    if not 2 <= width <= t.size:
        raise ValueError(f"width must be in [2, {t.size}] (the number of lags), got {width}")
    n = t.size - width + 1
    fits = np.array([_slopes(t[k : k + width], curves[:, k : k + width]) / 4.0 for k in range(n)])
    mid = np.exp(np.array([np.log(t[k : k + width]).mean() for k in range(n)]))
    return mid, fits.mean(axis=1), standard_error(fits, axis=1)


def two_regimes(t, curves, transient, final, sigmas=3.0):
    """The test for a transient diffusive regime before the final one: D fitted on the
    ``transient`` window (lo, hi) against D on the ``final`` window, each from a straight-line
    fit per group (:func:`window_slope`). They are two regimes when they differ by more than
    ``sigmas`` combined standard errors. Returns a dict with ``D_transient``,
    ``D_transient_err``, ``D_final``, ``D_final_err``, ``z`` (the difference in standard
    errors, positive when the transient D is larger, as the paper describes) and ``distinct``.
    """
    d_tr, e_tr = window_slope(t, curves, *transient)
    d_f, e_f = window_slope(t, curves, *final)
    z = (d_tr - d_f) / math.hypot(e_tr, e_f)
    return dict(D_transient=d_tr, D_transient_err=e_tr, D_final=d_f, D_final_err=e_f, z=z,
                distinct=bool(abs(z) > sigmas))  # fmt: skip


def regime_windows(t, tau):
    """The windows of the paper's two-regime test on the lag times ``t`` (τ the mean free
    time): the transient 2τ–10τ, and the final one of the D0* fit, the last 80% of the lags."""
    return (2 * tau, 10 * tau), (0.2 * t.max(), t.max())


def two_regimes_in_tau(t, curves, tau, sigmas=3.0):
    """:func:`two_regimes` on the windows of :func:`regime_windows` (as fig.MSD draws it)."""
    return two_regimes(t, curves, *regime_windows(t, tau), sigmas=sigmas)


def tracer_D(result, n_sigma2):
    """The tracer's D = MSD slope/4 of a simulation result (a dict with ``D0``, ``T``), back
    from its reduced D0* (:func:`jaxgran.sim.observables.fit_D0`) at density ``n_sigma2``."""
    return result["D0"] * result["T"] / (n_sigma2 * math.sqrt(2 * result["T"]))
