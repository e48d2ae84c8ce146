"""Branch and bifurcation-diagram plots (Figs 3.3-3.7, 4.1-4.13 style).

Stable HBM solutions solid, unstable dashed, RMS on a log axis as in Fig 3.3; NI results as
open circles; bifurcation diagrams as Poincaré displacements against Ω. All functions draw on
a given matplotlib `Axes` and return it (no global state), except `save` which writes a figure.
"""

import numpy as np

from .frf import plot_branch


def _agg():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def branch_axes(ax, branches, quantity: str = "rms", labels=None, colors=None, log: bool = True):
    """Several branches (Branch, SubharmonicBranch or `to_numpy()` dicts) against Ω on one axes."""
    labels = labels or [None] * len(branches)
    colors = colors or [None] * len(branches)
    for b, lab, col in zip(branches, labels, colors):
        if b is None:
            continue
        d = b.to_numpy() if hasattr(b, "to_numpy") else b
        if len(d["omega"]):
            plot_branch(ax, d, quantity, label=lab, color=col, lw=1.2)
    if log and quantity == "rms":
        ax.set_yscale("log")
    ax.plot([], [], "k-", label="stable")
    ax.plot([], [], "k--", label="unstable")
    ax.set_xlabel("Ω")
    ax.set_ylabel({"rms": "RMS of x̃ − mean", "mean": "mean of x̃"}.get(quantity, quantity))
    ax.legend(fontsize=7)
    return ax


def ni_points(ax, omega, values, label: str = "NI", **kw):
    """Numerical-integration results as open circles."""
    ax.plot(np.asarray(omega), np.asarray(values), "o", mfc="none", ms=4, label=label, **kw)
    return ax


def bifurcation_axes(ax, omega, poincare_x, color="k", label=None):
    """Bifurcation diagram: Poincaré displacements (shape ``(n_omega, n_points)``) against Ω."""
    omega = np.asarray(omega)
    px = np.asarray(poincare_x).reshape(len(omega), -1)
    ax.plot(np.repeat(omega, px.shape[1]), px.ravel(), ",", color=color, label=label)
    ax.plot(np.repeat(omega, px.shape[1]), px.ravel(), ".", color=color, ms=1)
    ax.set_xlabel("Ω")
    ax.set_ylabel("x̃ at excitation phase 0")
    return ax


def ranges_axes(ax, values, ranges, color="C0", ylabel="parameter"):
    """Existence map: for each parameter value a horizontal bar over each Ω range (Figs 4.12-4.13),
    start points as circles and end points as crosses as in the text."""
    for v, rr in zip(values, ranges):
        for a, b in rr:
            ax.plot([a, b], [v, v], "-", color=color, lw=2)
            ax.plot([a], [v], "o", mfc="none", color=color)
            ax.plot([b], [v], "+", color=color)
    ax.set_xlabel("Ω")
    ax.set_ylabel(ylabel)
    return ax


def save(fig, path, dpi: int = 100):
    """Write `fig` to `path` (PNG) and close it."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    _agg().close(fig)


def figure(nrows: int = 1, ncols: int = 1, size=(7, 4.5)):
    """A new Agg figure and its axes."""
    plt = _agg()
    return plt.subplots(nrows, ncols, figsize=(size[0] * ncols, size[1] * nrows), squeeze=False)
