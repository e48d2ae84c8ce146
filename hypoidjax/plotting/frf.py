"""Frequency-response plots of continued branches (Fig 3.3 style)."""

import numpy as np


def _segments(omega, y, stable):
    """Split a branch into runs of equal stability (sharing end points, so the line is unbroken)."""
    runs, start = [], 0
    for i in range(1, len(omega) + 1):
        if i == len(omega) or stable[i] != stable[start]:
            end = min(i + 1, len(omega))
            runs.append((omega[start:end], y[start:end], bool(stable[start])))
            start = i
    return runs


def plot_branch(ax, branch_or_dict, quantity: str = "rms", label: str | None = None, color=None, **kw):
    """Plot `quantity` of a branch against Ω: stable solid, unstable dashed."""
    d = branch_or_dict.to_numpy() if hasattr(branch_or_dict, "to_numpy") else branch_or_dict
    omega, y, stable = np.asarray(d["omega"]), np.asarray(d[quantity]), np.asarray(d["stable"], bool)
    first = True
    for w, v, s in _segments(omega, y, stable):
        (line,) = ax.plot(w, v, "-" if s else "--", color=color, label=label if first else None, **kw)
        color = line.get_color()
        first = False
    return color


def frf_figure(branch, path, title: str = "", log: bool = True):
    """Write the RMS (log axis) and mean of a branch against Ω to `path` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 7), sharex=True)
    plot_branch(a1, branch, "rms", label="HBM")
    if log:
        a1.set_yscale("log")
    a1.set_ylabel("RMS of x̃ − mean")
    a1.plot([], [], "k-", label="stable")
    a1.plot([], [], "k--", label="unstable")
    a1.legend()
    plot_branch(a2, branch, "mean")
    a2.set_ylabel("mean of x̃")
    a2.set_xlabel("Ω (dimensionless mesh frequency)")
    if title:
        a1.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
