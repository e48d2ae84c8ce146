"""Frequency-response plots of continued branches (Fig 3.3 style).

Stable pieces solid, unstable dashed; with a [`hypoidjax.Branch`][] that carries located
bifurcations the pieces end exactly at them and each located point is marked (fold ◆,
period-doubling ▲, Neimark-Sacker ■), every marker kind named once in the legend.
"""

import numpy as np

from ._figure import new_figure, save_figure


OMEGA_LABEL = "Ω = ω/ωn (dimensionless mesh frequency)"
QUANTITY_LABELS = {
    "rms": "RMS of x̃ − mean (x̃ = x/b)",
    "mean": "mean of x̃ = x/b",
    "xmax": "max of x̃ = x/b",
    "xmin": "min of x̃ = x/b",
}
BIFURCATION_MARKERS = {
    "fold": ("D", "fold (turning point)"),
    "period-doubling": ("^", "period-doubling"),
    "neimark-sacker": ("s", "Neimark-Sacker"),
}


def _segments_of_arrays(omega, y, stable):
    """Runs of equal stability sharing their end points (for branches without located points)."""
    runs, start = [], 0
    for i in range(1, len(omega) + 1):
        if i == len(omega) or stable[i] != stable[start]:
            end = min(i + 1, len(omega))
            runs.append((omega[start:end], y[start:end], bool(stable[start])))
            start = i
    return runs


def branch_pieces(branch_or_dict, quantity: str = "rms"):
    """``[(omega, values, stable)]`` pieces of one stability, ending at located bifurcations
    when `branch_or_dict` is a [`hypoidjax.Branch`][] that has them."""
    if hasattr(branch_or_dict, "segments") and quantity in ("omega", "mean", "rms", "xmax", "xmin"):
        return [(s.omega, getattr(s, quantity), s.stable) for s in branch_or_dict.segments()]
    d = branch_or_dict.to_numpy() if hasattr(branch_or_dict, "to_numpy") else branch_or_dict
    return _segments_of_arrays(np.asarray(d["omega"]), np.asarray(d[quantity]), np.asarray(d["stable"], bool))


def located_points(branch) -> list:
    """The located bifurcations of `branch` (empty for a dict or a branch without them)."""
    if not hasattr(branch, "bifurcations"):
        return []
    return [p for p in branch.bifurcations() if hasattr(p, "kind") and p.kind in BIFURCATION_MARKERS]


def plot_branch(ax, branch_or_dict, quantity: str = "rms", label: str | None = None, color=None, **kw):
    """Plot `quantity` of a branch against Ω: stable solid, unstable dashed, labelled once."""
    first = True
    for w, v, s in branch_pieces(branch_or_dict, quantity):
        (line,) = ax.plot(w, v, "-" if s else "--", color=color, label=label if first else None, **kw)
        color = line.get_color()
        first = False
    return color


def _mark(ax, p, x: float, y: float, color, seen: set) -> None:
    """One located point `p` at ``(x, y)``; its kind's legend entry the first time only."""
    marker, name = BIFURCATION_MARKERS[p.kind]
    ax.plot([x], [y], marker, color=color, mfc="none", ms=6, label=name if p.kind not in seen else None, zorder=5)
    seen.add(p.kind)


def mark_bifurcations(ax, branch, quantity: str = "rms", color="k", seen: set | None = None) -> set:
    """Mark the located bifurcations of `branch`; each kind gets a legend entry once per `seen`."""
    seen = set() if seen is None else seen
    for p in located_points(branch):
        _mark(ax, p, float(p.omega), float(getattr(p, quantity)), color, seen)
    return seen


def stability_legend(ax) -> None:
    """Legend keys for the line styles: stable solid, unstable dashed."""
    ax.plot([], [], "k-", label="stable (Floquet |μ| < 1)")
    ax.plot([], [], "k--", label="unstable")


def hz_axis(ax, scales) -> None:
    """A top axis in mesh frequency [Hz] for a model with [`hypoidjax.DimensionalScales`][]."""
    wn = float(scales.omega_n)
    top = ax.secondary_xaxis("top", functions=(lambda w: w * wn / (2 * np.pi), lambda f: 2 * np.pi * f / wn))
    top.set_xlabel("mesh frequency [Hz]")


def um_axis(ax, scales) -> None:
    """A right axis in µm (x = b x̃) for a model with [`hypoidjax.DimensionalScales`][]."""
    b = float(scales.backlash) * 1e6
    right = ax.secondary_yaxis("right", functions=(lambda x: x * b, lambda u: u / b))
    right.set_ylabel("[µm]")


def frf_figure(branch, path, title: str = "", log: bool = True, scales=None):
    """Write the RMS (log axis) and mean of a branch against Ω to `path` (PNG).

    With `scales`, a top axis gives the mesh frequency in Hz and a right axis the
    displacements in µm.
    """
    fig, axes = new_figure(2, 1, (7, 3.6), sharex=True)
    a1, a2 = axes[0, 0], axes[1, 0]
    for ax, quantity in ((a1, "rms"), (a2, "mean")):
        plot_branch(ax, branch, quantity, label="HBM branch", color="C0")
        mark_bifurcations(ax, branch, quantity)
        stability_legend(ax)
        ax.set_ylabel(QUANTITY_LABELS[quantity])
        if scales is not None:
            um_axis(ax, scales)
        ax.legend(fontsize=7, loc="best")
    if log:
        a1.set_yscale("log")
    a2.set_xlabel(OMEGA_LABEL)
    if scales is not None:
        hz_axis(a1, scales)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def _interpolated(omega_grid, values, p) -> float:
    """`values` at located point `p` by linear interpolation in Ω between its bracketing points."""
    i = int(p.index)
    if i <= 0 or i >= len(values):
        return float(values[min(max(i, 0), len(values) - 1)])
    w0, w1 = float(omega_grid[i - 1]), float(omega_grid[i])
    f = 0.0 if w1 == w0 else (float(p.omega) - w0) / (w1 - w0)
    return float(values[i - 1] + f * (values[i] - values[i - 1]))


def plot_series(ax, branch, x, y, label: str | None = None, color=None, seen: set | None = None, **kw):
    """`y` against `x` (arrays over the branch's points): stable solid, unstable dashed, with the
    located bifurcations marked at their Ω (values interpolated between the bracketing points)."""
    d = branch.to_numpy()
    stable = np.asarray(d["stable"], bool)
    x, y = np.asarray(x, float), np.asarray(y, float)
    first = True
    for _, seg_y, s in _segments_of_arrays(np.arange(len(y)), np.column_stack([x, y]), stable):
        (line,) = ax.plot(
            seg_y[:, 0], seg_y[:, 1], "-" if s else "--", color=color, label=label if first else None, **kw
        )
        color, first = line.get_color(), False
    seen = set() if seen is None else seen
    omega = np.asarray(d["omega"], float)
    for p in located_points(branch):
        _mark(ax, p, _interpolated(omega, x, p), _interpolated(omega, y, p), color, seen)
    return color


def observable_frf_figure(branch, rows, path, title: str = ""):
    """Write the dynamic mesh force [N] and the bearings' dynamic radial reactions [N] against the
    mesh frequency [Hz] of a branch table (rows of `hypoidjax.io.tables.branch_table`)."""
    fig, axes = new_figure(2, 1, (7, 3.6), sharex=True)
    a1, a2 = axes[0, 0], axes[1, 0]
    hz = np.array([r["mesh_frequency_hz"] for r in rows])
    seen: set = set()
    if rows and "dynamic_mesh_force_N" in rows[0]:
        plot_series(
            a1, branch, hz, [r["dynamic_mesh_force_N"] for r in rows], label="HBM: RMS of F_m − mean", seen=seen
        )
    a1.set_ylabel("dynamic mesh force [N]")
    radial = sorted(k for k in (rows[0] if rows else {}) if k.endswith("_radial_rms_N"))
    seen2: set = set()
    for k in radial:
        plot_series(a2, branch, hz, [r[k] for r in rows], label=k.split("_")[0] + " radial", seen=seen2)
    a2.set_ylabel("dynamic radial bearing reaction [N]")
    a2.set_xlabel("mesh frequency [Hz]")
    for ax in (a1, a2):
        stability_legend(ax)
        ax.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)
