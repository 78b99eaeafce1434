"""The figures' labels (their files' names), by the option of ``jaxgran figures`` that makes
them, each with the function that draws it (``module.function`` in :mod:`jaxgran.figures`).
Plain data, so that the CLI lists the labels without importing matplotlib."""

THEORY = {
    "fig1": "theory.fig1",
    "fig2": "theory.fig2",
    "fig3": "theory.fig3",
    "fig_seg1": "theory.fig_seg1",
    "fig_seg1b": "theory.fig_seg1b",
    "fig_seg2": "theory.fig_seg2",
    "fig_seg3": "theory.fig_seg3",
    "fig.sonine_convergence": "theory.fig_sonine_convergence",
}
"""The theory figures: made by default."""

DSMC = {
    "fig.simcaseI": "simulations.fig_simcaseI",
    "fig.simcaseII": "simulations.fig_simcaseII",
    "fig.MSD_dsmc": "simulations.fig_msd_dsmc",
    "fig.distributions": "simulations.fig_distributions",
}
"""``--dsmc``."""

MD = {
    "fig.simcaseI": "simulations.fig_simcaseI",
    "fig.simcaseII": "simulations.fig_simcaseII",
    "fig.simcaseIII": "simulations.fig_simcaseIII",
}
"""``--md``."""

MD_LONG = {  # the paper's set-up: more than ~5 minutes each
    "fig.MSD": "simulations.fig_msd",
    "fig.cloud": "simulations.fig_cloud",  # fig.MSD's runs
    "fig.MSD_size": "simulations.fig_msd_size",
}
"""``--md-long``."""

SEGREGATION = {"fig.segregation": "segregation.fig_segregation"}
"""``--segregation``."""

SIM_CASES = ("fig.simcaseI", "fig.simcaseII")
"""The figures that hold the points of every method asked for (``methods=``)."""

LABELS = list({**THEORY, **DSMC, **MD, **MD_LONG, **SEGREGATION})
"""Every label, in the order ``jaxgran figures`` makes them."""
