"""Chapter 6 (section 6.5.2, Figs 6.13-6.16): external excitation on the housing with the mesh's own.

The Table 6.1 rotor in the identified housing (10 modes, [`hypoidjax.identified_housing`][])
with a force of 2000 N at 360 Hz on housing point 1 or point 2 (measured points 1 and 2, y
direction: the text does not give the direction) besides the transmission-error excitation.

At mesh frequency ``f_m = 1800/p`` Hz (p integer) the 360 Hz tone is harmonic p of
``f_m/5``: the response is periodic over five mesh periods and the condensed harmonic
balance with sub-harmonic order ν = 5 solves it exactly (R = `harmonics`, which must exceed
p). The grid of Fig 6.13 is therefore ``f_m = 1800/p``, p = 4 .. 30 (450-60 Hz). At
``f_m = 300`` Hz (p = 6) the mesh-force spectrum (Figs 6.14-6.15) is read from the HBM
coefficients: lines at multiples of 60 Hz, the external one at 360 Hz. Fig 6.16: the y
acceleration of point 1.

Writes ``sweep.csv`` (hz, case, dynamic mesh force [N], point-1 y acceleration [m/s²],
360 Hz line [N], converged), ``spectrum_300hz.csv``, ``fig_6_13_6_16.png``,
``fig_6_14_6_15.png`` and ``summary.json``.
"""

import json
import pathlib
import time

import equinox as eqx
import matplotlib.pyplot as plt
import numpy as np

from hypoidjax._components.housing_component import housing_acceleration_harmonics, rms_of_harmonics
from hypoidjax._systems import driveline_presets as dp
from hypoidjax.io import write_csv


NAME = "ch6-external-excitation"
DESCRIPTION = "Chapter 6 (Figs 6.13-6.16): 2000 N at 360 Hz on housing point 1 or 2 with the mesh excitation"

EXTERNAL_HZ = 360.0
NU = 5
TEXT_LINES_N = {"point1": 673.8, "point2": 156.5}


def _cases(n_modes: int):
    base = dp.ch6_external("point1", n_modes=n_modes, frequency_hz=EXTERNAL_HZ)
    p2 = dp.ch6_external("point2", n_modes=n_modes, frequency_hz=EXTERNAL_HZ)
    none = eqx.tree_at(lambda s: s.components[-1].amplitude, base, 0.0 * base.components[-1].amplitude)
    return {"no external excitation": none, "point1": base, "point2": p2}


def _evaluate(system, hz, R):
    omega, coeffs, ok = dp.hbm_points(system, hz, R, NU)
    fm = np.asarray(dp.mesh_force_samples(system, coeffs, omega, R, NU, n_samples=8 * R))
    dev = fm - fm.mean(axis=1, keepdims=True)
    spec = 2 * np.abs(np.fft.rfft(dev, axis=1)) / fm.shape[1]  # line k at k f_m / 5
    comp = system.component("housing")
    i = comp.output_names.index("p1_y")
    acc = np.array(
        [
            float(rms_of_harmonics(housing_acceleration_harmonics(system, c, w / NU)[:, i]))
            for c, w in zip(np.asarray(coeffs), np.asarray(omega))
        ]
    )
    return dict(dyn=dev.std(axis=1), acc=acc, spec=spec, ok=np.asarray(ok))


def run(out: pathlib.Path, quick: bool = False) -> dict:
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    ps = np.array([6, 9]) if quick else np.arange(4, 31)
    R = int(ps.max()) + 6
    hz = 1800.0 / ps
    cases = _cases(5 if quick else 10)
    res = {k: _evaluate(s, hz, R) for k, s in cases.items()}
    line_at = lambda r, j: float(r["spec"][j, int(round(EXTERNAL_HZ * NU / hz[j]))])

    rows = [
        dict(
            hz=float(hz[j]),
            case=k,
            dynamic_mesh_force_n=float(r["dyn"][j]),
            p1_y_acceleration_ms2=float(r["acc"][j]),
            line_360hz_n=line_at(r, j),
            converged=int(r["ok"][j]),
        )
        for k, r in res.items()
        for j in range(hz.size)
    ]
    write_csv(out / "sweep.csv", rows)
    j300 = int(np.argmin(np.abs(hz - 300.0)))
    f_lines = np.arange(res["point1"]["spec"].shape[1]) * hz[j300] / NU
    write_csv(
        out / "spectrum_300hz.csv",
        [
            dict(freq_hz=float(f), **{k: float(r["spec"][j300, n]) for k, r in res.items()})
            for n, f in enumerate(f_lines)
            if f <= 1000.0
        ],
    )

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    order = np.argsort(hz)
    for k, r in res.items():
        ax[0].plot(hz[order], r["dyn"][order], "o-", label=k)
        ax[1].semilogy(hz[order], r["acc"][order], "o-", label=k)
    ax[0].set(xlabel="Mesh frequency (Hz)", ylabel="Dynamic mesh force (N, RMS)", title="Fig 6.13")
    ax[1].set(xlabel="Mesh frequency (Hz)", ylabel="Point 1 y acceleration (m/s², RMS)", title="Fig 6.16")
    for a in ax:
        a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "fig_6_13_6_16.png", dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for a, k in zip(ax, ("point1", "point2")):
        m = f_lines <= 1000.0
        a.stem(f_lines[m], res[k]["spec"][j300, m])
        a.set(xlabel="Frequency (Hz)", title=f"Mesh force spectrum at 300 Hz, excitation at {k}")
    ax[0].set_ylabel("Dynamic mesh force amplitude (N)")
    fig.tight_layout()
    fig.savefig(out / "fig_6_14_6_15.png", dpi=120)
    plt.close(fig)

    k300 = int(round(EXTERNAL_HZ * NU / hz[j300]))
    lines = {k: float(res[k]["spec"][j300, k300]) for k in res}
    mesh_lines = {k: float(res[k]["spec"][j300, NU]) for k in res}
    sens = {
        k: float(np.max(np.abs(res[k]["dyn"] - res["no external excitation"]["dyn"]))) for k in ("point1", "point2")
    }
    acc_change = {k: float(np.max(res[k]["acc"] / res["no external excitation"]["acc"])) for k in ("point1", "point2")}
    more = max(sens, key=sens.get)
    text = [
        (
            "Fig 6.13: the dynamic mesh force is more sensitive to the excitation on point 2",
            f"{'reproduced' if more == 'point2' else 'not reproduced'}: largest change of the dynamic mesh force "
            f"over the grid {sens['point1']:.1f} N (point 1) vs {sens['point2']:.1f} N (point 2)",
        ),
        (
            "Figs 6.14-6.15: the 360 Hz line is 673.8 N (point 1) and 156.5 N (point 2)",
            f"here {lines['point1']:.1f} N (point 1) and {lines['point2']:.1f} N (point 2); a comparison, not a "
            "target: the housing is the synthetic Table 6.2 measurement (unit masses on 2.25-225 MN/m), not the "
            "text's cast housing, and the excitation direction is assumed (y)",
        ),
        (
            "Figs 6.14-6.15: the lines at the mesh frequency and its harmonics hardly differ between the cases",
            f"300 Hz line: {mesh_lines['no external excitation']:.2f} N without, {mesh_lines['point1']:.2f} N "
            f"(point 1), {mesh_lines['point2']:.2f} N (point 2)",
        ),
        (
            "Fig 6.16: the housing acceleration is sensitive to the external excitation, location dependent",
            f"largest ratio of point-1 y acceleration with/without: {acc_change['point1']:.1f} (point 1), "
            f"{acc_change['point2']:.1f} (point 2)",
        ),
    ]
    summary = {
        "name": NAME,
        "quick": quick,
        "harmonics": R,
        "subharmonic": NU,
        "grid_hz": [float(h) for h in hz],
        "line_360hz_at_300hz_n": lines,
        "text_line_360hz_n": TEXT_LINES_N,
        "mesh_line_300hz_n": mesh_lines,
        "max_change_dynamic_mesh_force_n": sens,
        "max_acceleration_ratio": acc_change,
        "all_converged": bool(all(r["ok"].all() for r in res.values())),
        "text_conclusions": [{"text": a, "here": b} for a, b in text],
        "seconds": round(time.perf_counter() - t0, 1),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
