"""What every figure draws with: its panels and colours (matplotlib is imported by the
drawing modules only)."""

from __future__ import annotations

from matplotlib.figure import Figure

CONVERGED_COLOR = "tab:red"


def _panels(n, width=4.2, height=3.4):
    fig = Figure(figsize=(width * n, height), layout="constrained")
    return fig, [fig.add_subplot(1, n, k + 1) for k in range(n)]


def plt_color(x):
    """A colour of the viridis map at x ∈ [0, 1]."""
    from matplotlib import colormaps

    return colormaps["viridis"](0.9 * x)
