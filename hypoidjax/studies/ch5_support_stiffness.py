"""Support stiffness matrices (eq 5.6) of the Fig 5.5 pinion and gear shaft-bearing assemblies.

``hypoidjax study ch5-support-stiffness --out DIR [--quick]`` writes ``support_matrices.json``
(6x6 matrices in N/m, N and N·m/rad; ``[x, y, z, θx, θy, θz]`` at the reference point, spin
row/column zero), ``support_over_pass.csv`` (diagonal terms over one roller pass of the near
bearing), ``support_over_pass.png`` and ``summary.json``. Models as in ch5-bearing-stiffness:
``iso_axial`` (constant in time) and ``calibrated`` (time-varying).
"""

import pathlib

import matplotlib.pyplot as plt
import numpy as np

import hypoidjax  # noqa: F401
from hypoidjax._components.bearing import calibrate_to_band
from hypoidjax._components.shaft import DEFAULT_SHAFT_DIAMETER, shaft_assembly_example
from hypoidjax.io import write_json

from ._common import write_table


NAME = "ch5-support-stiffness"
DESCRIPTION = "Support stiffness matrices (eq 5.6) of the Fig 5.5 pinion and gear shaft-bearing assemblies"


LABELS = ["x", "y", "z", "thx", "thy", "thz"]


def run(out: pathlib.Path, quick: bool = False) -> dict:
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    n = 5 if quick else 41
    cal = calibrate_to_band(1, n_bisect=22 if quick else 45)
    models = {
        "iso_axial": dict(),
        "calibrated": dict(length_factor=cal["length_factor"], radial_to_axial=cal["radial_to_axial"]),
    }
    matrices, summary, rows = {}, {}, []
    fig, axes = plt.subplots(2, 2, figsize=(10, 6))
    for bi, body in enumerate(("pinion", "gear")):
        for mi, (model, kw) in enumerate(models.items()):
            asm = shaft_assembly_example(body, "5.1", **kw)
            K0 = np.asarray(asm.support_stiffness())
            Kg = np.asarray(asm.support_stiffness(method="guyan"))
            phi, Ks = asm.support_over_pass(n)
            Ks = np.asarray(Ks)
            matrices.setdefault(body, {})[model] = {
                "at_shaft_angle_0": K0.tolist(),
                "mean_over_pass": Ks.mean(0).tolist(),
                "min_over_pass": Ks.min(0).tolist(),
                "max_over_pass": Ks.max(0).tolist(),
            }
            diag = {
                LABELS[j]: {
                    "mean": float(Ks[:, j, j].mean()),
                    "min": float(Ks[:, j, j].min()),
                    "max": float(Ks[:, j, j].max()),
                }
                for j in range(5)
            }
            summary.setdefault(body, {})[model] = {
                "diagonal": diag,
                "x_thy_coupling": float(K0[0, 4]),
                "unit_loads_vs_guyan_max_rel_diff": float(np.abs(K0 - Kg).max() / np.abs(K0).max()),
            }
            for p, K in zip(np.rad2deg(np.asarray(phi)), Ks):
                rows.append([body, model, float(p)] + [float(K[j, j]) for j in range(5)])
            ax = axes[bi, mi]
            ax.plot(np.rad2deg(np.asarray(phi)), Ks[:, 0, 0] / 1e6, label="k_xx")
            ax.plot(np.rad2deg(np.asarray(phi)), Ks[:, 2, 2] / 1e6, label="k_zz")
            ax.set_title(f"{body}, {model}")
            ax.set_xlabel("shaft angle (deg), one roller pass of the near bearing")
            ax.set_ylabel("kN/mm")
            ax.legend()
    fig.tight_layout()
    fig.savefig(out / "support_over_pass.png", dpi=120)
    plt.close(fig)
    write_json(
        out / "support_matrices.json",
        {
            "units": "N/m (translations), N (translation-rotation), N m/rad (rotations); order x, y, z, "
            "thx, thy, thz; spin (thz) row and column zero (free spin)",
            **matrices,
        },
    )
    write_table(
        out / "support_over_pass.csv",
        ["body", "model", "shaft_angle_deg"] + [f"k_{lab}{lab}" for lab in LABELS[:5]],
        rows,
    )
    summary["assumptions"] = {
        "shaft": f"solid steel shaft, diameters {DEFAULT_SHAFT_DIAMETER} m (not given by the text), "
        "Timoshenko elements, 4 per span; spans reference->near bearing->far bearing "
        "(14, 130 mm pinion; 19, 180 mm gear, Fig 5.5)",
        "bearings": "near bearing takes +z thrust, far bearing mounted opposed; each at its table axial "
        "load, rigid housing; calibrated model as in ch5-bearing-stiffness",
        "spin": "all spin DOFs removed before condensation (decoupled exactly); zero spin row/column",
        **cal,
    }
    write_json(out / "summary.json", summary)
    return summary
