"""Branch and bifurcation-diagram plots (Figs 3.3-3.7, 4.1-4.13 style).

Stable HBM solutions solid, unstable dashed, RMS on a log axis as in Fig 3.3, located
bifurcations marked; NI sweeps as open markers (circles up, squares down); bifurcation
diagrams as Poincaré displacements against Ω; the text's reference values as labelled bands.
Every series gets a legend entry. All functions draw on a given matplotlib `Axes` and return
it; `figure` and `save` make and write figures on an explicit Agg canvas (no pyplot, the global
backend untouched).
"""

import numpy as np

from ._figure import new_figure, save_figure
from .frf import OMEGA_LABEL, QUANTITY_LABELS, mark_bifurcations, plot_branch, stability_legend


def branch_axes(ax, branches, quantity: str = "rms", labels=None, colors=None, log: bool = True):
    """Several branches (Branch, SubharmonicBranch or `to_numpy()` dicts) against Ω on one axes."""
    labels = labels or [None] * len(branches)
    colors = colors or [None] * len(branches)
    seen: set = set()
    for b, lab, col in zip(branches, labels, colors):
        if b is None:
            continue
        d = b.to_numpy() if hasattr(b, "to_numpy") else b
        if len(d["omega"]):
            col = plot_branch(ax, b, quantity, label=lab, color=col, lw=1.2)
            mark_bifurcations(ax, b, quantity, color=col, seen=seen)
    if log and quantity == "rms":
        ax.set_yscale("log")
    stability_legend(ax)
    ax.set_xlabel(OMEGA_LABEL)
    ax.set_ylabel(QUANTITY_LABELS.get(quantity, quantity))
    ax.legend(fontsize=7)
    return ax


def ni_points(ax, omega, values, label: str = "NI", marker: str | None = None, **kw):
    """Numerical-integration results as open markers: circles, or squares when `label` names a
    sweep down (the text's convention); `label` goes in the legend (refresh it with
    ``ax.legend()`` after adding series)."""
    if marker is None:
        marker = "s" if "down" in label else "o"
    ax.plot(np.asarray(omega), np.asarray(values), marker, mfc="none", ms=4, label=label, **kw)
    ax.legend(fontsize=7)
    return ax


def bifurcation_axes(ax, omega, poincare_x, color="k", label="NI: x̃ at excitation phase 0 (Poincaré)"):
    """Bifurcation diagram: Poincaré displacements (shape ``(n_omega, n_points)``) against Ω."""
    omega = np.asarray(omega)
    px = np.asarray(poincare_x).reshape(len(omega), -1)
    ax.plot(np.repeat(omega, px.shape[1]), px.ravel(), ".", color=color, ms=1, label=label)
    ax.set_xlabel(OMEGA_LABEL)
    ax.set_ylabel("x̃ at excitation phase 0")
    if label:
        ax.legend(fontsize=7, markerscale=5)
    return ax


def ranges_axes(ax, values, ranges, color="C0", ylabel="parameter", label: str | None = None):
    """Existence map: for each parameter value a horizontal bar over each Ω range (Figs 4.12-4.13),
    start points as circles and end points as crosses as in the text."""
    first = True
    for v, rr in zip(values, ranges):
        for a, b in rr:
            ax.plot([a, b], [v, v], "-", color=color, lw=2, label=(label or "existence range") if first else None)
            ax.plot([a], [v], "o", mfc="none", color=color, label="range start" if first else None)
            ax.plot([b], [v], "+", color=color, label="range end" if first else None)
            first = False
    ax.set_xlabel(OMEGA_LABEL)
    ax.set_ylabel(ylabel)
    if not first:
        ax.legend(fontsize=7)
    return ax


def reference_band(ax, lo: float, hi: float, label: str, axis: str = "x", color="0.85"):
    """The text's reference interval ``[lo, hi]`` as a shaded band named in the legend
    (``axis="x"``: an Ω range, ``"y"``: a value range)."""
    span = ax.axvspan if axis == "x" else ax.axhspan
    span(lo, hi, color=color, zorder=0, label=label)
    ax.legend(fontsize=7)
    return ax


def save(fig, path, dpi: int = 100):
    """Write `fig` to `path` (PNG) atomically."""
    return save_figure(fig, path, dpi=dpi)


def figure(nrows: int = 1, ncols: int = 1, size=(7, 4.5)):
    """A new Agg figure and its axes array ``(nrows, ncols)`` (`size`: one panel, inches)."""
    return new_figure(nrows, ncols, size)
