"""Figures of time-domain analysis: phase plane, Poincaré section, spectrum, sweeps and
bifurcation diagrams.

Quantities are those of the dimensionless model (eqs 3.19-3.31): x̃ = x/b (mesh deflection over
half the backlash b), t̃ = ωn t, Ω = ω/ωn. Every function draws on a given `Axes` (or a new
Agg figure when `ax` is None) and returns it; none touches pyplot or the global backend.
"""

import numpy as np

from ._figure import new_axes, new_figure, save_figure


X_LABEL = "x̃ = x/b (dimensionless mesh deflection)"
V_LABEL = "x̃' = dx̃/dt̃"
OMEGA_LABEL = "Ω = ω/ωn (dimensionless mesh frequency)"
SWEEP_MARKERS = {"up": ("o", "C0", "NI sweep up"), "down": ("s", "C3", "NI sweep down")}


def _backlash_lines(ax, half_backlash, vertical: bool):
    if half_backlash is None:
        return
    line = ax.axvline if vertical else ax.axhline
    for i, v in enumerate((-half_backlash, half_backlash)):
        line(v, color="0.6", lw=0.8, ls="--", label="contact x̃ = ±1 (backlash)" if i == 0 else None)


def plot_phase_plane(state, dof: int = 0, half_backlash=1.0, ax=None):
    """Trajectory ``(q, q')`` of a [`hypoidjax.SteadyState`][] with the contact lines ``±b``."""
    ax = new_axes() if ax is None else ax
    y = np.asarray(state.y)
    n = y.shape[1] // 2
    ax.plot(y[:, dof], y[:, n + dof], lw=0.6, label="steady-state trajectory")
    _backlash_lines(ax, half_backlash, vertical=True)
    ax.set_xlabel(X_LABEL)
    ax.set_ylabel(V_LABEL)
    ax.set_title(f"phase plane, Ω = {float(state.omega):.4g}")
    ax.legend(fontsize=7, loc="best")
    return ax


def plot_poincare(state, dof: int = 0, half_backlash=1.0, ax=None):
    """Stroboscopic points (excitation phase 0) of a [`hypoidjax.SteadyState`][]."""
    ax = new_axes() if ax is None else ax
    s = np.asarray(state.strobe)
    n = s.shape[1] // 2
    ax.plot(s[:, dof], s[:, n + dof], ".", ms=4, label=f"state at excitation phase 0 ({s.shape[0]} periods)")
    _backlash_lines(ax, half_backlash, vertical=True)
    ax.set_xlabel(X_LABEL)
    ax.set_ylabel(V_LABEL)
    ax.set_title(f"Poincaré section, Ω = {float(state.omega):.4g}")
    ax.legend(fontsize=7, loc="best")
    return ax


def plot_spectrum(freq, amp, omega, nu: int = 1, ax=None):
    """Amplitude spectrum against frequency/Ω, with faint lines at the multiples of Ω/ν
    where a period-ν motion has its lines (`nu` = 1: the mesh harmonics only)."""
    ax = new_axes() if ax is None else ax
    r = np.asarray(freq) / float(omega)
    amp = np.asarray(amp)
    line_label = f"multiples of Ω/{nu}" if nu > 1 else "mesh harmonics kΩ"
    for i, k in enumerate(np.arange(1, 4 * nu + 1) / nu):
        ax.axvline(k, color="0.85", lw=0.6, zorder=0, label=line_label if i == 0 else None)
    ax.semilogy(r, np.maximum(amp, 1e-12), lw=0.8, label="|FFT of x̃|")
    ax.set_xlim(0, 4)
    ax.set_ylim(bottom=max(1e-8, float(np.max(amp)) * 1e-8))
    ax.set_xlabel("frequency / Ω (multiples of the mesh frequency)")
    ax.set_ylabel("amplitude of x̃ (dimensionless)")
    ax.set_title("spectrum")
    ax.legend(fontsize=7, loc="upper right")
    return ax


def plot_sweep(result, label: str = "", ax=None, poincare: bool = True, direction: str | None = None):
    """RMS against Ω of a [`hypoidjax.SweepResult`][] and, on a twin axis, the bifurcation
    diagram (Poincaré displacements at each Ω).

    `direction` (``"up"``/``"down"``) picks the text's markers for the NI sweep: circles up,
    squares down; the legend names the direction.
    """
    ax = new_axes((7, 4)) if ax is None else ax
    om = np.asarray(result.omega)
    ok = np.asarray(result.ok)
    marker, color, name = SWEEP_MARKERS.get(direction, (".", "C0", "NI sweep"))
    label = label or name
    handles = ax.plot(
        om[ok], np.asarray(result.rms)[ok], marker + "-", ms=3.5, mfc="none", lw=0.8, color=color, label=f"RMS, {label}"
    )
    if (~ok).any():
        handles += ax.plot(om[~ok], np.zeros(int((~ok).sum())), "x", color="r", label="integration failed")
    ax.set_xlabel(OMEGA_LABEL)
    ax.set_ylabel("RMS of x̃ − mean (dimensionless)")
    if poincare:
        ax2 = ax.twinx()
        p = np.asarray(result.poincare)[..., 0]
        k = p.shape[-1]
        handles += ax2.plot(
            np.repeat(om[ok], k), p[ok].reshape(-1), ".", ms=1.5, color="k", alpha=0.6, label="x̃ at phase 0 (Poincaré)"
        )
        ax2.set_ylabel("x̃ at excitation phase 0")
    ax.legend(handles=handles, loc="upper left", fontsize=7, markerscale=2)
    return ax


def sweep_figure(result, path, direction: str | None = None, title: str = ""):
    """Write the `plot_sweep` figure of a sweep to `path`."""
    fig, axes = new_figure(1, 1, (7, 4))
    plot_sweep(result, ax=axes[0, 0], direction=direction)
    if title:
        axes[0, 0].set_title(title)
    return save_figure(fig, path, dpi=120)


def simulate_figures(state, freq, amp, omega, period, out):
    """Write ``phase_plane.png``, ``poincare.png`` and ``spectrum.png`` of one steady state to folder `out`."""
    nu = period if isinstance(period, int) and period > 0 else 2
    draws = (
        ("phase_plane", lambda ax: plot_phase_plane(state, ax=ax)),
        ("poincare", lambda ax: plot_poincare(state, ax=ax)),
        ("spectrum", lambda ax: plot_spectrum(freq, amp, omega, nu=nu, ax=ax)),
    )
    for name, draw in draws:
        fig, axes = new_figure(1, 1, (5, 4))
        draw(axes[0, 0])
        save_figure(fig, out / f"{name}.png", dpi=120)
