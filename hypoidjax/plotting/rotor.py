"""Figures of time-integration results of systems with physical observables (the geared rotor):
mesh frequency in Hz, forces in N, the mesh deflection in µm.

Every function draws on a given `Axes` (or a new Agg figure when `ax` is None) and returns it;
none touches pyplot or the global backend.
"""

import re

import numpy as np

from ._figure import new_axes, new_figure, save_figure
from .analysis import SWEEP_MARKERS


HZ_LABEL = "Mesh frequency (Hz)"
DMF_LABEL = "Dynamic mesh force RMS (N)"
DEFLECTION_LABEL = "mesh deflection δ − e0 (µm)"
RATE_LABEL = "dδ/dt (mm/s)"


def _floats(rows, key) -> np.ndarray:
    return np.array([float(r[key]) for r in rows])


def _ok(rows) -> np.ndarray:
    return np.array([str(r["ok"]) in ("1", "True") for r in rows], bool)


def _bearing_columns(rows) -> list[str]:
    """The ``bearing<i>_radial_rms_N`` columns of `rows`, in bearing order."""
    cols = [c for c in rows[0] if re.fullmatch(r"bearing\d+_radial_rms_N", c)] if rows else []
    return sorted(cols, key=lambda c: int(re.search(r"\d+", c).group()))


def plot_observable_sweep(rows, ax=None, direction: str | None = None, label: str = ""):
    """Dynamic mesh force (RMS of F_m − mean, log axis) against the mesh frequency [Hz] of
    ``sweep.csv`` rows; the text's markers: circles for a sweep up, squares down."""
    ax = new_axes((7, 4)) if ax is None else ax
    hz, dmf, ok = _floats(rows, "mesh_frequency_hz"), _floats(rows, "dynamic_mesh_force_N"), _ok(rows)
    marker, color, name = SWEEP_MARKERS.get(direction, (".", "C0", "NI sweep"))
    ax.semilogy(hz[ok], dmf[ok], marker + "-", ms=3.5, mfc="none", lw=0.8, color=color, label=label or name)
    if (~ok).any():
        ax.plot(
            hz[~ok],
            np.full(int((~ok).sum()), np.nanmin(dmf[ok]) if ok.any() else 1.0),
            "x",
            color="r",
            label="integration failed",
        )
    ax.set_xlabel(HZ_LABEL)
    ax.set_ylabel(DMF_LABEL)
    ax.legend(fontsize=7, loc="best")
    return ax


def plot_bearing_sweep(rows, ax=None):
    """The bearings' dynamic radial reactions (RMS of reaction − mean, N) against the mesh frequency [Hz]."""
    ax = new_axes((7, 4)) if ax is None else ax
    hz, ok = _floats(rows, "mesh_frequency_hz"), _ok(rows)
    for col in _bearing_columns(rows):
        ax.semilogy(hz[ok], _floats(rows, col)[ok], ".-", ms=3, lw=0.8, label=f"bearing {col.split('_')[0][7:]}")
    ax.set_xlabel(HZ_LABEL)
    ax.set_ylabel("Dynamic radial bearing reaction RMS (N)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="best")
    return ax


def observable_sweep_figure(rows, path, direction: str | None = None, title: str = ""):
    """Write the sweep figure (dynamic mesh force; the bearing reactions where the system has
    bearings) of ``sweep.csv`` rows to `path`."""
    bearings = bool(_bearing_columns(rows))
    fig, axes = new_figure(1, 2 if bearings else 1, (6.5, 4))
    plot_observable_sweep(rows, ax=axes[0, 0], direction=direction)
    if bearings:
        plot_bearing_sweep(rows, ax=axes[0, 1])
    if title:
        fig.suptitle(title)
    return save_figure(fig, path, dpi=120)


def _mesh_axes(ax, half_backlash, title: str):
    """Contact lines ±b [m] (drawn in µm), labels, title and legend of a mesh-coordinate plot."""
    if half_backlash is not None:
        b = 1e6 * float(half_backlash)
        for i, v in enumerate((-b, b)):
            ax.axvline(v, color="0.6", lw=0.8, ls="--", label="contact |δ − e0| = b (backlash)" if i == 0 else None)
    ax.set_xlabel(DEFLECTION_LABEL)
    ax.set_ylabel(RATE_LABEL)
    ax.set_title(title)
    ax.legend(fontsize=7, loc="best")
    return ax


def plot_mesh_phase_plane(deflection, rate, half_backlash=None, ax=None, title: str = ""):
    """Trajectory of the mesh deflection δ − e0 [m] against its rate [m/s], drawn in µm and mm/s,
    with the contact lines ±b [m]."""
    ax = new_axes() if ax is None else ax
    ax.plot(1e6 * np.asarray(deflection), 1e3 * np.asarray(rate), lw=0.6, label="steady-state trajectory")
    return _mesh_axes(ax, half_backlash, title or "phase plane of the mesh coordinate")


def plot_mesh_poincare(points, half_backlash=None, ax=None, title: str = ""):
    """Mesh deflection and rate at mesh phase 0, ``(n, 2)`` in m and m/s, drawn in µm and mm/s."""
    ax = new_axes() if ax is None else ax
    p = np.asarray(points)
    ax.plot(1e6 * p[:, 0], 1e3 * p[:, 1], ".", ms=4, label=f"state at mesh phase 0 ({p.shape[0]} periods)")
    return _mesh_axes(ax, half_backlash, title or "Poincaré section of the mesh coordinate")


def plot_force_spectrum(freq_hz, amp_n, mesh_hz, ax=None):
    """Amplitude spectrum of the dynamic mesh force [N] against frequency [Hz], with faint lines
    at the mesh harmonics."""
    ax = new_axes() if ax is None else ax
    freq_hz, amp_n = np.asarray(freq_hz), np.asarray(amp_n)
    for i, k in enumerate(range(1, 5)):
        ax.axvline(k * mesh_hz, color="0.85", lw=0.6, zorder=0, label="mesh harmonics k f_m" if i == 0 else None)
    ax.semilogy(freq_hz, np.maximum(amp_n, 1e-12), lw=0.8, label="|FFT of F_m − mean|")
    ax.set_xlim(0, 4.5 * mesh_hz)
    ax.set_ylim(bottom=max(1e-6, float(np.max(amp_n)) * 1e-8))
    ax.set_xlabel("Frequency (Hz)")
    ax.set_ylabel("Dynamic mesh force amplitude (N)")
    ax.set_title(f"spectrum, mesh frequency {mesh_hz:.4g} Hz")
    ax.legend(fontsize=7, loc="upper right")
    return ax


def plot_mesh_force(t_s, force_n, ax=None):
    """Mesh force F_m [N] against time [ms]."""
    ax = new_axes((7, 3.5)) if ax is None else ax
    ax.plot(1e3 * np.asarray(t_s), np.asarray(force_n), lw=0.7, label="mesh force F_m")
    ax.set_xlabel("Time (ms)")
    ax.set_ylabel("Mesh force (N)")
    ax.legend(fontsize=7, loc="best")
    return ax


def observable_simulate_figures(record, out, title: str = ""):
    """Write ``time_series.png``, ``phase_plane.png``, ``poincare.png`` and ``spectrum.png``.

    `record`: a mapping with ``t_s``, ``mesh_force``, ``deflection``, ``rate`` (samples),
    ``poincare`` ``(n, 2)``, ``freq_hz``, ``amp_n``, ``mesh_hz`` and ``half_backlash`` [m] or
    ``None``.
    """
    b = record["half_backlash"]
    draws = (
        ("time_series", (7, 3.5), lambda ax: plot_mesh_force(record["t_s"], record["mesh_force"], ax=ax)),
        ("phase_plane", (5, 4), lambda ax: plot_mesh_phase_plane(record["deflection"], record["rate"], b, ax=ax)),
        ("poincare", (5, 4), lambda ax: plot_mesh_poincare(record["poincare"], b, ax=ax)),
        (
            "spectrum",
            (5, 4),
            lambda ax: plot_force_spectrum(record["freq_hz"], record["amp_n"], record["mesh_hz"], ax=ax),
        ),
    )
    for name, size, draw in draws:
        fig, axes = new_figure(1, 1, size)
        draw(axes[0, 0])
        if title:
            fig.suptitle(title, fontsize=9)
        save_figure(fig, out / f"{name}.png", dpi=120)
