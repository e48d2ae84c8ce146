"""Chapter 6 (section 6.5.1, Figs 6.3-6.5): identify the Table 6.2 housing back from its FRFs.

The analytical 10-DOF housing (ten unit masses, K = 2.25e6 i² N/m, C = 150 i N s/m, each
spring-damper grounding its own mass) is "measured" at 14 points × 3 directions with 3
excitation points (`hypoidjax.table_6_2_example`): 42 × 3 receptances. The first-order UMPA
identifies the poles (model orders swept for a stabilisation diagram), the enhanced FRFs with
single-DOF fits (eqs 6.16-6.17) give the modal scaling, and the rigid-body interpolation of the
bearing-boss points (eqs 6.18-6.21) turns the shapes back into the ten housing coordinates, from
which the physical K and C are rebuilt and compared with Table 6.2.

Two bands: 0-2600 Hz holds all ten modes (238.7 i Hz); the text's 0-1000 Hz holds four.
Noise: 1 % complex Gaussian, proportional to each FRF value (seed 0).

Writes ``poles.csv`` (mode, identified noise-free, truth, identified noisy), ``frf_fit.png``
(Fig 6.3), ``poles.png`` (Fig 6.4 and the stabilisation diagram), ``efrf_mode6.png`` (Fig 6.5),
``summary.json``.
"""

import pathlib

import matplotlib.pyplot as plt
import numpy as np

import hypoidjax as hj
from hypoidjax._components import housing as hs
from hypoidjax._components.modal_id import _pole_props
from hypoidjax.io import write_json

from ._common import write_table


NAME = "ch6-housing-identification"
DESCRIPTION = "Chapter 6 (section 6.5.1, Figs 6.3-6.5): identify the Table 6.2 housing back from its FRFs"


NOISE = 0.01


def _noisy(H, level, seed=0):
    rng = np.random.default_rng(seed)
    return H * (1 + level * (rng.standard_normal(H.shape) + 1j * rng.standard_normal(H.shape)) / np.sqrt(2))


def _recovered_matrices(model):
    """Physical (M, C, K) of the ten housing coordinates from identified shapes (eqs 6.18-6.22)."""
    phim = np.asarray(hj.modified_mode_shapes(model.shapes, hs.bearing_groups(), keep_dofs=[]))
    rows = list(hs.PINION_DOFS) + [6 + d for d in hs.GEAR_DOFS]
    scale = np.where(np.r_[hs.PINION_DOFS, hs.GEAR_DOFS] >= 3, hs.ROTATION_LENGTH, 1.0)
    housing = hj.HousingSubstructure.from_modal(model, shapes=phim[rows] * scale[:, None])
    return [np.asarray(a) for a in housing.physical_matrices()]


def _shape_errors(phi, T):
    phi = phi * np.sign(np.sum(phi * T, axis=0))
    return np.linalg.norm(phi - T, axis=0) / np.linalg.norm(T, axis=0)


def run(out: pathlib.Path, quick: bool = False) -> dict:
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    M, C, K, T, inputs = hj.table_6_2_example()
    step = 10.0 if quick else 1.0
    f = np.arange(step, 2600.0 + step / 2, step)
    H = hj.receptance(M, C, K, f, T, inputs)
    Hn = _noisy(H, NOISE)
    true_f = 1500.0 * np.arange(1, 11) / (2 * np.pi)
    true_z = np.full(10, 0.05)

    max_noisy = 24 if quick else 34
    clean = hj.identify_modes(f, H, 10, inputs, max_order=20, residues="efrf")
    noisy = hj.identify_modes(f, Hn, 10, inputs, min_order=20, max_order=max_noisy, residues="efrf")
    noisy_lsfd = hj.identify_modes(f, Hn, 10, inputs, min_order=20, max_order=max_noisy, residues="lsfd")

    # The text's band, 0-1000 Hz: four modes in band, the rest as residuals.
    band = f <= 1000.0
    text_band = hj.identify_modes(f[band], Hn[band], 4, inputs, min_order=8, max_order=20, residues="lsfd")

    rows = []
    for r in range(10):
        fc, zc = float(clean.model.frequencies_hz[r]), float(clean.model.zeta[r])
        fn, zn = float(noisy.model.frequencies_hz[r]), float(noisy.model.zeta[r])
        rows.append([r + 1, fc, zc, true_f[r], true_z[r], fn, zn])
    cols = [
        "mode",
        "freq_hz",
        "damping_ratio",
        "true_freq_hz",
        "true_damping_ratio",
        "noisy_freq_hz",
        "noisy_damping_ratio",
    ]
    write_table(out / "poles.csv", cols, rows)

    rec = {}
    for name, idn in (("noise_free", clean), ("noisy", noisy)):
        Mr, Cr, Kr = _recovered_matrices(idn.model)
        rec[name] = dict(
            max_rel_err_K_diag=float(np.max(np.abs(np.diag(Kr) / np.diag(np.asarray(K)) - 1))),
            max_rel_err_C_diag=float(np.max(np.abs(np.diag(Cr) / np.diag(np.asarray(C)) - 1))),
            max_offdiag_K_over_max_diag=float(np.max(np.abs(Kr - np.diag(np.diag(Kr)))) / float(K[-1, -1])),
            max_abs_err_M=float(np.max(np.abs(Mr - np.eye(10)))),
        )

    # Fig 6.3: FRFs with the synthesised fit over the data.
    fig, ax = plt.subplots(figsize=(7, 4.2))
    synth = np.asarray(noisy.model.frf(f))
    for o, i, c in ((3 * 8 + 1, 0, "C0"), (3 * 10, 1, "C1"), (3 * 12 + 2, 2, "C2"), (0, 1, "C3")):
        ax.semilogy(
            f, np.abs(Hn[:, o, i]), c, lw=0.8, alpha=0.6, label=f"data: resp. {o // 3 + 1}{'xyz'[o % 3]}, input {i + 1}"
        )
        ax.semilogy(f, np.abs(synth[:, o, i]), "k--", lw=0.8)
    ax.plot([], [], "k--", label="synthesised (identified, 1 % noise)")
    ax.set(xlabel="Frequency (Hz)", ylabel="Receptance (m/N)", title="Table 6.2 housing FRFs (cf. Fig 6.3)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "frf_fit.png", dpi=120)
    plt.close(fig)

    # Fig 6.4: poles (damping vs ± frequency) and the stabilisation diagram.
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    for idn, mk, lab in ((clean, "o", "noise-free"), (noisy, "x", "1 % noise")):
        fr, z = _pole_props(idn.poles)
        a1.plot(np.r_[fr, -fr], 100 * np.r_[z, z], mk, label=lab, mfc="none")
    a1.set(xlabel="Frequency (Hz)", ylabel="Damping (%)", title="Identified poles (cf. Fig 6.4)", ylim=(4.5, 5.5))
    a1.legend()
    d = noisy.stabilisation
    for order, lam, st in zip(d.orders, d.poles, d.stable):
        fr, _ = _pole_props(lam)
        a2.plot(fr[~st], np.full((~st).sum(), order), "r.", ms=3)
        a2.plot(fr[st], np.full(st.sum(), order), "bo", ms=3, mfc="none")
    for x in true_f:
        a2.axvline(x, color="0.8", lw=0.6, zorder=0)
    a2.plot([], [], "bo", mfc="none", label="stable (f 1 %, ζ 5 %)")
    a2.plot([], [], "r.", label="new / unstable")
    a2.set(xlabel="Frequency (Hz)", ylabel="model order", title="Stabilisation diagram, 1 % noise")
    a2.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(out / "poles.png", dpi=120)
    plt.close(fig)

    # Fig 6.5: eFRF of mode 6 and its SDOF fit.
    r = 5
    lam, S = noisy.poles[r], noisy.scaling[r]
    s = 1j * 2 * np.pi * f
    sdof = S / (s - lam) + np.conj(S) / (s - np.conj(lam))
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.semilogy(f, np.abs(noisy.efrf[r]), lw=0.8, label="enhanced FRF (1 % noise)")
    ax.semilogy(f, np.abs(sdof), "k--", label="single-DOF fit (eqs 6.16-6.17)")
    ax.set(xlabel="Frequency (Hz)", ylabel="|eH| (m/N, modal)", title="Mode 6: eFRF and SDOF fit (cf. Fig 6.5)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "efrf_mode6.png", dpi=120)
    plt.close(fig)

    def errs(idn):
        return dict(
            max_freq_rel_err=float(np.max(np.abs(np.asarray(idn.model.frequencies_hz) / true_f - 1))),
            max_damping_rel_err=float(np.max(np.abs(np.asarray(idn.model.zeta) / true_z - 1))),
            max_shape_rel_err=float(_shape_errors(np.asarray(idn.model.shapes), T).max()),
            frf_rel_err_vs_truth=hj.frf_error(H, idn.model.frf(f)),
        )

    tb_true = true_f[:4]
    summary = dict(
        study="ch6-housing-identification",
        topology="ten grounded oscillators (each K_i, C_i grounds its own unit mass)",
        measurement="14 points x 3 directions, inputs at points 9y, 11x, 13z; 1 % proportional complex noise",
        band_hz=[float(f[0]), float(f[-1])],
        n_lines=int(f.size),
        method="first-order UMPA (A1 = I, jwH pseudo-responses) + eFRF/SDOF scaling",
        true_freq_hz=true_f.tolist(),
        noise_free=errs(clean),
        noisy_efrf=errs(noisy),
        noisy_lsfd=errs(noisy_lsfd),
        noisy_orders=[int(o) for o in d.orders],
        recovered_table_6_2=rec,
        text_band_0_1000_hz=dict(
            freq_hz=np.asarray(text_band.model.frequencies_hz).tolist(),
            damping=np.asarray(text_band.model.zeta).tolist(),
            max_freq_rel_err=float(np.max(np.abs(np.asarray(text_band.model.frequencies_hz) / tb_true - 1))),
        ),
        text_damping_range_percent=[4.4, 5.2],
        identified_damping_range_percent_noisy=[
            float(100 * noisy.model.zeta.min()),
            float(100 * noisy.model.zeta.max()),
        ],
    )
    write_json(out / "summary.json", summary)
    return summary
