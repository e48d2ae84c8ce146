"""Chapter 7 (section 7.3, Table 7.1): bending modes of the propeller shaft and their CMS reduction.

The stepped thin-walled steel tube of Table 7.1 (0.4 m at r = 0.025 m, then 0.8 m at
r = 0.03095 m, wall 1.6 mm; E = 210 GPa, ν = 0.3, ρ = 7850 kg/m³) on the shared beam element,
as Euler-Bernoulli and Timoshenko beams, with the text's "radius" read as the outer or the mean
(mid-wall) radius, for five end conditions "A-B" (A: far end of section 1, B: the end joined to
the pinion). The text states 3455 Hz for the 5th bending natural frequency without its
boundary condition or theory. The Craig-Bampton reduction (eqs 7.1-7.4) with the fixed
interface at the pinion end is checked for convergence against the full free-free model.

Writes ``modes.csv`` (theory, radius, boundary, mode, freq_hz), ``cb_convergence.csv``,
``fifth_bending.png``, ``cb_convergence.png``, ``mode_shapes.png`` and ``summary.json``.
"""

import pathlib

import matplotlib.pyplot as plt
import numpy as np
import scipy.linalg

import hypoidjax as hj
from hypoidjax._components.propshaft import BOUNDARY_CONDITIONS, TEXT_FIFTH_BENDING_HZ
from hypoidjax.io import write_json

from ._common import write_table


NAME = "ch7-propshaft-modes"
DESCRIPTION = "Chapter 7 (section 7.3, Table 7.1): bending modes of the propeller shaft and their CMS reduction"


THEORIES = {"euler-bernoulli": True, "timoshenko": False}
READINGS = ("outer", "mean")


def _shapes_xz(shaft, n):
    """First `n` elastic free-free bending shapes in the x-z plane: (positions, ux)."""
    K, M = (np.asarray(a) for a in shaft.bending_matrices())
    idx = np.ravel(4 * np.arange(shaft.n_nodes)[:, None] + np.array([0, 3]))
    w2, V = scipy.linalg.eigh(K[np.ix_(idx, idx)], M[np.ix_(idx, idx)])
    z = np.asarray(shaft.beam().nodes)
    return z, V[0::2, 2 : 2 + n], np.sqrt(np.clip(w2[2 : 2 + n], 0, None)) / (2 * np.pi)


def run(out: pathlib.Path, quick: bool = False) -> dict:
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ne = 6 if quick else 24
    rows, fifth = [], {}
    for theory, eb in THEORIES.items():
        for reading in READINGS:
            shaft = hj.table_7_1_propshaft(radius_reading=reading, euler_bernoulli=eb, elements_per_section=ne)
            for bc in BOUNDARY_CONDITIONS:
                f = np.asarray(shaft.bending_frequencies(bc, n_modes=5))
                rows += [[theory, reading, bc, m + 1, float(f[m])] for m in range(5)]
                fifth[f"{theory}/{reading}/{bc}"] = float(f[4])
    write_table(out / "modes.csv", ["theory", "radius", "boundary", "mode", "freq_hz"], rows)
    best = min(fifth, key=lambda k: abs(fifth[k] - TEXT_FIFTH_BENDING_HZ))

    # Craig-Bampton convergence (Timoshenko, outer radius; far end free as in the text).
    shaft = hj.table_7_1_propshaft(elements_per_section=ne)
    full = np.asarray(shaft.bending_frequencies("free-free", n_modes=5))
    ks = (2, 4, 8) if quick else (2, 4, 6, 8, 12, 16, 24)
    conv = []
    for k in ks:
        cb = shaft.craig_bampton(k, zeta=0.02)
        w = np.sort(np.asarray(cb.natural_frequencies()))[4::2] / (2 * np.pi)  # drop 4 rigid modes; planes pair
        fr = np.full(5, np.nan)
        fr[: min(5, w.size)] = w[:5]
        conv.append([k] + fr.tolist())
    write_table(out / "cb_convergence.csv", ["n_modes"] + [f"f{m}_hz" for m in range(1, 6)], conv)
    conv = np.array(conv)
    rel = np.abs(conv[:, 1:] / full - 1)

    # figures
    fig, ax = plt.subplots(figsize=(8, 4))
    labels = list(fifth)
    ax.barh(range(len(labels)), [fifth[k] for k in labels], color=["C0" if "euler" in k else "C1" for k in labels])
    ax.axvline(TEXT_FIFTH_BENDING_HZ, color="k", ls="--", label="text: 3455 Hz")
    ax.set_yticks(range(len(labels)), labels, fontsize=6)
    ax.set(xlabel="5th bending natural frequency (Hz)", title="Table 7.1 shaft: 5th bending mode by reading")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fifth_bending.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    for m in range(5):
        ax.semilogy(conv[:, 0], rel[:, m], "o-", label=f"bending mode {m + 1}")
    ax.set(
        xlabel="fixed-interface modes kept (both planes)",
        ylabel="relative frequency error",
        title="Craig-Bampton convergence (free-free shaft)",
    )
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "cb_convergence.png", dpi=120)
    plt.close(fig)

    z, V, fz = _shapes_xz(shaft, 4)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for m in range(4):
        v = V[:, m] / np.abs(V[:, m]).max()
        ax.plot(z, v, label=f"{fz[m]:.0f} Hz")
    ax.axvline(0.4, color="0.7", ls=":")
    ax.set(
        xlabel="position from far end (m)",
        ylabel="ux (normalised)",
        title="Free-free bending shapes (Timoshenko, outer radius)",
    )
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "mode_shapes.png", dpi=120)
    plt.close(fig)

    summary = dict(
        study="ch7-propshaft-modes",
        material=dict(E=210e9, nu=0.3, rho=7850.0),
        elements_per_section=ne,
        text_fifth_bending_hz=TEXT_FIFTH_BENDING_HZ,
        fifth_bending_hz=fifth,
        closest_to_text=best,
        closest_rel_err=fifth[best] / TEXT_FIFTH_BENDING_HZ - 1,
        craig_bampton=dict(
            n_modes=[int(k) for k in conv[:, 0]],
            full_free_free_hz=full.tolist(),
            max_rel_err_first3=[float(np.nanmax(r[:3])) for r in rel],
        ),
        boundary_convention="A-B: A = far end of section 1 (node 0), B = end joined to the pinion",
    )
    write_json(out / "summary.json", summary)
    return summary
