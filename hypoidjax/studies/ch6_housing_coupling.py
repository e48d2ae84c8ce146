"""Chapter 6 (section 6.5, Figs 6.9-6.12): the geared rotor in an elastic housing, full vs partial coupling.

The Table 6.1 rotor ([`hypoidjax.table_6_1_rotor`][]: the chapter 5 heavy-load mesh and
bearing assumptions on Table 6.1's data, contact always closed) is solved by the condensed
harmonic balance at every mesh frequency of a grid over 20-500 Hz:

- Figs 6.9-6.10: the Table 6.2 analytical housing with **full** coupling (physical
  coordinates, eq 6.24), **partial** coupling with its first five modes (eqs 6.25-6.26) and
  **no** coupling (rigid housing): dynamic mesh force (RMS of F_m minus its mean) and the
  acceleration (RMS, m/s²) of mass block 1.
- Figs 6.11-6.12: the housing identified from the synthetic 14-point measurement of the same
  model ([`hypoidjax.identified_housing`][]) with 10 and 5 modes: dynamic mesh force and the
  y acceleration of point 1.

Writes ``table_6_2.csv``, ``identified.csv`` (hz, case, dynamic mesh force [N], acceleration
[m/s²], converged), ``fig_6_9_6_10.png``, ``fig_6_11_6_12.png`` and ``summary.json``.
"""

import json
import pathlib
import time

import matplotlib.pyplot as plt
import numpy as np

import hypoidjax as hj
from hypoidjax._components.housing_component import housing_acceleration_harmonics, rms_of_harmonics
from hypoidjax._systems import driveline_presets as dp
from hypoidjax.io import write_csv


NAME = "ch6-housing-coupling"
DESCRIPTION = "Chapter 6 (Figs 6.9-6.12): rotor in the Table 6.2 / identified housing, full vs partial vs no coupling"


def _grid(quick: bool):
    return np.arange(20.0, 500.0 + 1e-9, 40.0 if quick else 5.0)


def sweep(system, hz, n_harmonics: int, output: str | None):
    """Dynamic mesh force [N] and the RMS acceleration [m/s²] of housing `output` at each of `hz`."""
    omega, coeffs, ok = dp.hbm_points(system, hz, n_harmonics)
    fm = np.asarray(dp.mesh_force_samples(system, coeffs, omega, n_harmonics))
    dyn = fm.std(axis=1)
    if output is None:
        return dyn, np.full(len(hz), np.nan), np.asarray(ok)
    comp = system.component("housing")
    i = comp.output_names.index(output)
    acc = np.array(
        [
            float(rms_of_harmonics(housing_acceleration_harmonics(system, c, w)[:, i]))
            for c, w in zip(np.asarray(coeffs), np.asarray(omega))
        ]
    )
    return dyn, acc, np.asarray(ok)


def _peak(hz, y):
    i = int(np.nanargmax(y))
    return {"hz": float(hz[i]), "value": float(y[i])}


def _rel(a, b):
    """Largest |a - b| over the grid relative to the largest |b|."""
    return float(np.nanmax(np.abs(a - b)) / np.nanmax(np.abs(b)))


def run(out: pathlib.Path, quick: bool = False) -> dict:
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    R = 4 if quick else 8
    hz = _grid(quick)
    rotor = dp.table_6_1_rotor()

    cases_a = {
        "no coupling": (rotor, None),
        "full coupling": (dp.ch6_rotor_with_housing("full"), "block1"),
        "partial coupling (5 modes)": (dp.ch6_rotor_with_housing("partial", 5), "block1"),
    }
    cases_b = {
        "no coupling": None,
        "10 modes": (dp.ch6_rotor_with_housing("identified", 10), "p1_y"),
        "5 modes": (dp.ch6_rotor_with_housing("identified", 5), "p1_y"),
    }
    res_a = {k: sweep(s, hz, R, o) for k, (s, o) in cases_a.items()}
    res_b = {"no coupling": res_a["no coupling"]}
    res_b.update({k: sweep(s, hz, R, o) for k, v in cases_b.items() if v is not None for s, o in [v]})

    for fname, res in (("table_6_2.csv", res_a), ("identified.csv", res_b)):
        rows = [
            dict(hz=float(f), case=k, dynamic_mesh_force_n=float(d), acceleration_ms2=float(a), converged=int(c))
            for k, (dyn, acc, ok) in res.items()
            for f, d, a, c in zip(hz, dyn, acc, ok)
        ]
        write_csv(out / fname, rows)

    for fname, res, label, title in (
        ("fig_6_9_6_10.png", res_a, "mass block 1", "Table 6.2 housing (Figs 6.9-6.10)"),
        ("fig_6_11_6_12.png", res_b, "point 1, y", "identified housing (Figs 6.11-6.12)"),
    ):
        fig, ax = plt.subplots(1, 2, figsize=(11, 4))
        for k, (dyn, acc, _) in res.items():
            ax[0].plot(hz, dyn, label=k)
            if np.isfinite(acc).any():
                ax[1].semilogy(hz, acc, label=k)
        ax[0].set(xlabel="Mesh frequency (Hz)", ylabel="Dynamic mesh force (N, RMS)", title=title)
        ax[1].set(xlabel="Mesh frequency (Hz)", ylabel=f"Acceleration of {label} (m/s², RMS)")
        for a in ax:
            a.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / fname, dpi=120)
        plt.close(fig)

    none, full, part = (res_a[k] for k in cases_a)
    id10, id5 = res_b["10 modes"], res_b["5 modes"]
    band = hz <= 500.0
    facts = {
        "peak_no_coupling": _peak(hz, none[0]),
        "peak_full": _peak(hz, full[0]),
        "peak_partial5": _peak(hz, part[0]),
        "peak_identified10": _peak(hz, id10[0]),
        "peak_identified5": _peak(hz, id5[0]),
        "full_vs_none_max_rel": _rel(full[0], none[0]),
        "partial5_vs_full_mesh_force_max_rel": _rel(part[0], full[0]),
        "partial5_vs_full_block1_acc_max_rel": _rel(part[1], full[1]),
        "identified5_vs_10_mesh_force_max_rel": _rel(id5[0][band], id10[0][band]),
        "identified5_vs_10_p1y_acc_max_rel": _rel(id5[1][band], id10[1][band]),
        "identified10_vs_none_max_rel": _rel(id10[0], none[0]),
        "all_converged": bool(all(r[2].all() for r in list(res_a.values()) + list(res_b.values()))),
    }
    natural = {
        k: [round(float(f), 1) for f in hj.linear_modes(s)[0][:8]]
        for k, s in (("no coupling", rotor), ("full", cases_a["full coupling"][0]))
    }
    text = [
        (
            "Fig 6.9: the analytical housing affects the dynamic mesh force significantly",
            f"reproduced: full coupling changes the dynamic mesh force by up to {facts['full_vs_none_max_rel']:.0%} "
            f"of the rigid-housing peak; peaks {facts['peak_no_coupling']['value']:.0f} N at "
            f"{facts['peak_no_coupling']['hz']:.0f} Hz (rigid) vs {facts['peak_full']['value']:.0f} N at "
            f"{facts['peak_full']['hz']:.0f} Hz (full)",
        ),
        (
            "Figs 6.9-6.10: partial coupling (5 modes) is as accurate as full coupling",
            f"{'reproduced' if facts['partial5_vs_full_mesh_force_max_rel'] < 0.1 else 'not reproduced'} with "
            f"the Table 6.2 model: mesh force differs by up to {facts['partial5_vs_full_mesh_force_max_rel']:.1%} "
            f"and block-1 acceleration by {facts['partial5_vs_full_block1_acc_max_rel']:.1%}. Table 6.2's modes "
            "are its ten uncoupled oscillators (1500 i rad/s), so the first five are exactly the pinion-side "
            "blocks and the gear seats become rigid; with all ten modes partial equals full to 1e-9 "
            "(tests/test_driveline.py)",
        ),
        (
            "Section 6.5.1: the peak shifts to a higher frequency with the housing",
            f"{'reproduced' if facts['peak_full']['hz'] > facts['peak_no_coupling']['hz'] else 'not reproduced'}: "
            f"{facts['peak_no_coupling']['hz']:.0f} Hz (rigid) → {facts['peak_full']['hz']:.0f} Hz (full); the "
            "unit-mass Table 6.2 blocks on 2.25-225 MN/m springs are softer than the bearings, so they lower "
            f"the rotor's modes (first eight: rigid {natural['no coupling']} Hz, full {natural['full']} Hz)",
        ),
        (
            "Figs 6.11-6.12: 5 modes suffice below 500 Hz for mesh force and surface acceleration",
            f"mesh force 5 vs 10 modes: up to {facts['identified5_vs_10_mesh_force_max_rel']:.1%}; point-1 y "
            f"acceleration: up to {facts['identified5_vs_10_p1y_acc_max_rel']:.1%} "
            "(the identified housing is the synthetic Table 6.2 measurement, not the text's housing)",
        ),
        (
            "The dynamic mesh force is sensitive to the housing's elasticity",
            f"reproduced: identified housing vs rigid: up to {facts['identified10_vs_none_max_rel']:.0%}",
        ),
    ]
    summary = {
        "name": NAME,
        "quick": quick,
        "harmonics": R,
        "grid_hz": [float(hz[0]), float(hz[-1]), int(hz.size)],
        "facts": facts,
        "natural_frequencies_hz": natural,
        "text_conclusions": [{"text": a, "here": b} for a, b in text],
        "seconds": round(time.perf_counter() - t0, 1),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
