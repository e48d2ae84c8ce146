"""Chapter 7 (section 7.3, Figs 7.6-7.12): the propeller shaft's bending coupled to the geared rotor.

The Table 7.2 rotor ([`hypoidjax.table_6_1_rotor`][], identical data) with a **rigid**
propeller shaft (the bare 14-DOF rotor: the shaft only as the torsional spring kE) against
the Table 7.1 tube as a Craig-Bampton component (far end pinned, 8 fixed-interface modes,
modal damping ratio 0.02) joined to the pinion by the universal joint (k = 1e7 N/m,
c = 200 N s/m in both transverse directions, lever L), all assumed values of
[`hypoidjax._systems.driveline_presets`][]. Condensed HBM at every mesh frequency of a grid
over 20-1000 Hz:

- Fig 7.6: dynamic mesh force (RMS of F_m minus its mean), rigid vs L = 0.1 m and 0.15 m;
- Fig 7.7: the rotor's mode nearest 625 Hz and its shape (SI, normalised);
- Figs 7.8-7.9: pinion (bearing 1) and gear (bearing 3) reaction fluctuations (RMS of radial,
  axial force and moment);
- Figs 7.10-7.12: joint stiffness and damping ×0.1 and ×10, propeller-shaft modal damping
  ratio 0.005 and 0.08.

Writes ``branches.csv``, ``mode_625.csv``, ``fig_7_6.png``, ``fig_7_7.png``, ``fig_7_8_7_9.png``,
``fig_7_10_7_12.png`` and ``summary.json``.
"""

import json
import pathlib
import time

import matplotlib.pyplot as plt
import numpy as np

import hypoidjax as hj
from hypoidjax._systems import driveline_presets as dp
from hypoidjax.io import write_csv


NAME = "ch7-propshaft-coupling"
DESCRIPTION = "Chapter 7 (Figs 7.6-7.12): rigid vs Craig-Bampton propeller shaft through the universal joint"

TEXT_MODE_HZ = 625.0
REACTIONS = (
    "bearing1_radial",
    "bearing1_axial",
    "bearing1_moment",
    "bearing3_radial",
    "bearing3_axial",
    "bearing3_moment",
)


def _cases(quick: bool):
    rotor = dp.table_6_1_rotor()
    flex = lambda **kw: dp.attach_propshaft(rotor, *dp.table_7_1_shaft_parts(**kw))
    k, c, z = dp.JOINT_STIFFNESS, dp.JOINT_DAMPING, dp.PROPSHAFT_ZETA
    cases = {"rigid": rotor, "L=0.1": flex(lever=0.1), "L=0.15": flex(lever=0.15)}
    cases.update(
        {
            "k x0.1": flex(stiffness=0.1 * k),
            "k x10": flex(stiffness=10 * k),
            "c x0.1": flex(damping=0.1 * c),
            "c x10": flex(damping=10 * c),
            "zeta 0.005": flex(zeta=0.25 * z),
            "zeta 0.08": flex(zeta=4 * z),
        }
    )
    return rotor, cases


def _evaluate(system, hz, R):
    omega, coeffs, ok = dp.hbm_points(system, hz, R)
    obs = dp.observable_samples(system, coeffs, omega, R)
    std = lambda a: np.asarray(a).std(axis=1)
    out = {"dyn": std(obs["mesh_force"]), "ok": np.asarray(ok)}
    out.update({k: std(obs[k]) for k in REACTIONS})
    return out


def _near(hz, y, f0, half=75.0):
    m = np.abs(hz - f0) <= half
    return float(np.max(y[m])) if m.any() else float("nan")


def run(out: pathlib.Path, quick: bool = False) -> dict:
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    R = 4 if quick else 8
    hz = np.arange(20.0, 1000.0 + 1e-9, 140.0 if quick else 5.0)
    rotor, cases = _cases(quick)
    res = {k: _evaluate(s, hz, R) for k, s in cases.items()}
    rows = [
        dict(hz=float(f), case=k, dynamic_mesh_force_n=float(r["dyn"][j]), **{q: float(r[q][j]) for q in REACTIONS})
        for k, r in res.items()
        for j, f in enumerate(hz)
    ]
    write_csv(out / "branches.csv", rows)

    freqs, shapes = hj.linear_modes(rotor)
    i625 = int(np.argmin(np.abs(freqs - TEXT_MODE_HZ)))
    shape = shapes[:, i625] / np.max(np.abs(shapes[:, i625]))
    write_csv(out / "mode_625.csv", [dict(dof=n, value=float(v)) for n, v in zip(rotor.dof_names, shape)])
    flex_f, _ = hj.linear_modes(cases["L=0.1"])
    dominant = [rotor.dof_names[j] for j in np.argsort(-np.abs(shape))[:3]]

    fig, ax = plt.subplots(figsize=(7, 4))
    for k in ("rigid", "L=0.1", "L=0.15"):
        ax.plot(hz, res[k]["dyn"], label=k)
    ax.set(xlabel="Mesh frequency (Hz)", ylabel="Dynamic mesh force (N, RMS)", title="Fig 7.6")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fig_7_6.png", dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.bar(range(14), shape)
    ax.set_xticks(range(14), rotor.dof_names, rotation=60, fontsize=7)
    ax.set(title=f"Fig 7.7: rotor mode at {freqs[i625]:.0f} Hz (SI shape, normalised)")
    fig.tight_layout()
    fig.savefig(out / "fig_7_7.png", dpi=120)
    plt.close(fig)
    fig, axs = plt.subplots(2, 3, figsize=(12, 6))
    for a, q in zip(axs.ravel(), REACTIONS):
        for k in ("rigid", "L=0.1"):
            a.plot(hz, res[k][q], label=k)
        a.set(xlabel="Mesh frequency (Hz)", title=q + (" (N m)" if "moment" in q else " (N)"))
        a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "fig_7_8_7_9.png", dpi=120)
    plt.close(fig)
    fig, axs = plt.subplots(1, 3, figsize=(13, 4))
    for a, keys, title in zip(
        axs,
        (("L=0.1", "k x0.1", "k x10"), ("L=0.1", "c x0.1", "c x10"), ("L=0.1", "zeta 0.005", "zeta 0.08")),
        ("Fig 7.10: joint stiffness", "Fig 7.11: joint damping", "Fig 7.12: shaft modal damping"),
    ):
        for k in keys:
            a.plot(hz, res[k]["dyn"], label="baseline" if k == "L=0.1" else k)
        a.set(xlabel="Mesh frequency (Hz)", ylabel="Dynamic mesh force (N, RMS)", title=title)
        a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "fig_7_10_7_12.png", dpi=120)
    plt.close(fig)

    rig = res["rigid"]["dyn"]
    change = lambda k: np.abs(res[k]["dyn"] - rig) / np.maximum(rig, 1e-12)
    where = float(hz[int(np.argmax(change("L=0.1")))])
    rel = {k: float(np.max(change(k))) for k in res if k != "rigid"}
    react = {
        q: float(np.max(np.abs(res["L=0.1"][q] - res["rigid"][q]) / np.maximum(np.max(res["rigid"][q]), 1e-12)))
        for q in REACTIONS
    }
    near = {k: _near(hz, res[k]["dyn"], freqs[i625]) for k in ("rigid", "L=0.1", "zeta 0.005", "zeta 0.08")}
    pinion_vs_gear = max(react[q] for q in REACTIONS[:3]) > max(react[q] for q in REACTIONS[3:])
    text = [
        (
            "Fig 7.6: the shaft's bending changes the dynamic mesh force only near 625 Hz",
            f"largest relative change (L = 0.1 m) {rel['L=0.1']:.1%} at {where:.0f} Hz; the rotor mode nearest "
            f"625 Hz is at {freqs[i625]:.0f} Hz",
        ),
        (
            "Fig 7.7: pinion rotations dominate that mode",
            f"largest entries of its SI shape: {dominant}",
        ),
        (
            "Fig 7.6: the effect grows from L = 0.1 m to 0.15 m",
            f"{'reproduced' if rel['L=0.15'] > rel['L=0.1'] else 'not reproduced'}: {rel['L=0.1']:.1%} → "
            f"{rel['L=0.15']:.1%}",
        ),
        (
            "Figs 7.8-7.9: pinion bearing radial force and moment are sensitive, axial and gear bearings less",
            f"{'reproduced' if pinion_vs_gear else 'not reproduced'} for pinion vs gear: largest change relative "
            f"to the rigid case's peak: {', '.join(f'{q} {v:.1%}' for q, v in react.items())}",
        ),
        (
            "Figs 7.10-7.11: the joint stiffness and damping affect the mesh force only slightly",
            f"k ×0.1/×10: {rel['k x0.1']:.1%}/{rel['k x10']:.1%}, c ×0.1/×10: {rel['c x0.1']:.1%}/"
            f"{rel['c x10']:.1%} (largest change against the rigid shaft)",
        ),
        (
            "Fig 7.12: more propeller-shaft modal damping lowers the dynamic mesh force near 625 Hz",
            f"peak within 75 Hz of {freqs[i625]:.0f} Hz: ζ = 0.005 {near['zeta 0.005']:.1f} N, 0.02 "
            f"{near['L=0.1']:.1f} N, 0.08 {near['zeta 0.08']:.1f} N (rigid {near['rigid']:.1f} N)",
        ),
    ]
    summary = {
        "name": NAME,
        "quick": quick,
        "harmonics": R,
        "grid_hz": [float(hz[0]), float(hz[-1]), int(hz.size)],
        "rotor_modes_hz": [round(float(f), 1) for f in freqs],
        "flexible_modes_hz": [round(float(f), 1) for f in flex_f[:20]],
        "mode_near_625_hz": float(freqs[i625]),
        "mode_near_625_dominant_dofs": dominant,
        "max_relative_change": rel,
        "reaction_changes": react,
        "peak_near_mode_n": near,
        "all_converged": bool(all(r["ok"].all() for r in res.values())),
        "text_conclusions": [{"text": a, "here": b} for a, b in text],
        "seconds": round(time.perf_counter() - t0, 1),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
