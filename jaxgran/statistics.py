"""Statistics of independent samples (replicas, groups of tracers, time blocks), shared by the
simulators (:mod:`jaxgran.sim`) and the analysis of their results
(:mod:`jaxgran.diffusion_regimes`, the figures), which need not import the simulators."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["standard_error", "window_mean"]


def standard_error(x, axis=0):
    """The standard error of the mean of ``x`` over ``axis`` (samples: replicas, groups), NaN
    with fewer than two samples."""
    x = np.asarray(x, float)
    n = x.shape[axis]
    if n < 2:
        return np.full(np.delete(x.shape, axis), np.nan)
    return np.std(x, axis=axis, ddof=1) / math.sqrt(n)


def window_mean(x, err, r, lo, hi):
    """The mean of a profile ``x`` (errors ``err``) over the bins lo ≤ r < hi, and its error
    (the bins' errors taken as independent)."""
    inside = (r >= lo) & (r < hi)
    return float(np.mean(x[inside])), float(np.sqrt(np.sum(err[inside] ** 2)) / inside.sum())
