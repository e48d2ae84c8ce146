"""Figures of time-domain analysis: phase plane, Poincaré section, spectrum, sweeps and
bifurcation diagrams (matplotlib; imported only by the CLI, studies and users)."""

import numpy as np


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(5, 4))
    return ax


def _backlash_lines(ax, half_backlash, vertical: bool):
    if half_backlash is None:
        return
    line = ax.axvline if vertical else ax.axhline
    for v in (-half_backlash, half_backlash):
        line(v, color="0.6", lw=0.8, ls="--")


def plot_phase_plane(state, dof: int = 0, half_backlash=1.0, ax=None):
    """Trajectory ``(q, q')`` of a [`hypoidjax.SteadyState`][] with the contact lines ``±b``."""
    ax = _axes(ax)
    y = np.asarray(state.y)
    n = y.shape[1] // 2
    ax.plot(y[:, dof], y[:, n + dof], lw=0.6)
    _backlash_lines(ax, half_backlash, vertical=True)
    ax.set_xlabel("x̃")
    ax.set_ylabel("x̃'")
    ax.set_title(f"phase plane, Ω = {float(state.omega):.4g}")
    return ax


def plot_poincare(state, dof: int = 0, half_backlash=1.0, ax=None):
    """Stroboscopic points (excitation phase 0) of a [`hypoidjax.SteadyState`][]."""
    ax = _axes(ax)
    s = np.asarray(state.strobe)
    n = s.shape[1] // 2
    ax.plot(s[:, dof], s[:, n + dof], ".", ms=4)
    _backlash_lines(ax, half_backlash, vertical=True)
    ax.set_xlabel("x̃")
    ax.set_ylabel("x̃'")
    ax.set_title(f"Poincaré section, Ω = {float(state.omega):.4g}")
    return ax


def plot_spectrum(freq, amp, omega, nu: int = 1, ax=None):
    """Amplitude spectrum against frequency/Ω, with faint lines at the multiples of Ω/ν
    where a period-ν motion has its lines (`nu` = 1: the mesh harmonics only)."""
    ax = _axes(ax)
    r = np.asarray(freq) / float(omega)
    amp = np.asarray(amp)
    for k in np.arange(1, 4 * nu + 1) / nu:
        ax.axvline(k, color="0.85", lw=0.6, zorder=0)
    ax.semilogy(r, np.maximum(amp, 1e-12), lw=0.8)
    ax.set_xlim(0, 4)
    ax.set_ylim(bottom=max(1e-8, float(np.max(amp)) * 1e-8))
    ax.set_xlabel("frequency / Ω")
    ax.set_ylabel("amplitude of x̃")
    ax.set_title("spectrum" + (f" (lines at kΩ/{nu})" if nu > 1 else ""))
    return ax


def plot_sweep(result, label: str = "", ax=None, poincare: bool = True):
    """RMS against Ω of a [`hypoidjax.SweepResult`][] and, on a twin axis, the bifurcation
    diagram (Poincaré displacements at each Ω)."""
    ax = _axes(ax)
    om = np.asarray(result.omega)
    ok = np.asarray(result.ok)
    ax.plot(om[ok], np.asarray(result.rms)[ok], ".-", ms=3, lw=0.8, label=f"rms {label}".strip())
    ax.set_xlabel("Ω")
    ax.set_ylabel("rms of x̃")
    if poincare:
        ax2 = ax.twinx()
        p = np.asarray(result.poincare)[..., 0]
        k = p.shape[-1]
        ax2.plot(np.repeat(om[ok], k), p[ok].reshape(-1), ".", ms=1.5, color="k", alpha=0.6)
        ax2.set_ylabel("x̃ at phase 0 (Poincaré)")
    if label:
        ax.legend(loc="upper left")
    return ax


def plot_bifurcation(result, ax=None):
    """Poincaré displacement against Ω for a 1-D sweep or a (Ω, initial state) batch."""
    ax = _axes(ax)
    om = np.asarray(result.omega)
    p = np.asarray(result.poincare)[..., 0]
    ok = np.asarray(result.ok)
    om_b = np.broadcast_to(om.reshape(om.shape + (1,) * (p.ndim - om.ndim)), p.shape)
    ok_b = np.broadcast_to(ok.reshape(ok.shape + (1,) * (p.ndim - ok.ndim)), p.shape)
    ax.plot(om_b[ok_b], p[ok_b], ".", ms=1.0, color="k")
    ax.set_xlabel("Ω")
    ax.set_ylabel("x̃ at excitation phase 0")
    ax.set_title("bifurcation diagram")
    return ax
