"""Fig 5.6: k_xx of the Table 5.1 bearings over 0-30° of roller orbit, ISO/TS 16281 vs calibrated.

``hypoidjax study ch5-bearing-stiffness --out DIR [--quick]`` writes ``bearing_stiffness.csv``
(``bearing,model,angle_deg,kxx`` in N/m), ``bearing_stiffness.png`` and ``summary.json``.

- ``iso_axial``: ISO/TS 16281 load-deflection constant from the table's roller length, the
  table's axial preload only (no radial load, no tilt).
- ``calibrated``: the assumptions that reproduce Fig 5.6's 2510-2550 kN/mm for bearing 1
  (see `hypoidjax._components.bearing.calibrate_to_band`), applied unchanged to bearings 2-4.
"""

import pathlib

import matplotlib.pyplot as plt
import numpy as np

import hypoidjax  # noqa: F401
from hypoidjax._components.bearing import TABLE_5_1_BEARINGS, calibrate_to_band, kxx_over_angle, table_bearing
from hypoidjax.io import write_json

from ._common import write_table


NAME = "ch5-bearing-stiffness"
DESCRIPTION = "Fig 5.6: k_xx of the Table 5.1 bearings over 0-30° of roller orbit, ISO/TS 16281 vs calibrated"


def _stats(k):
    return {"mean": float(np.mean(k)), "min": float(np.min(k)), "max": float(np.max(k))}


def run(out: pathlib.Path, quick: bool = False) -> dict:
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    n = 16 if quick else 121
    cal = calibrate_to_band(1, 2510e6, 2550e6, n_bisect=22 if quick else 45)
    rows, summary = [], {"iso_axial": {}, "calibrated": {}}
    curves = {}
    for i, p in TABLE_5_1_BEARINGS.items():
        fa = p["axial_load"]
        for model, b, fr in (
            ("iso_axial", table_bearing(i), 0.0),
            ("calibrated", table_bearing(i, length_factor=cal["length_factor"]), cal["radial_to_axial"] * fa),
        ):
            ang, k, _ = kxx_over_angle(b, fa, fr, 30.0, n)
            rows += [(i, model, float(a), float(v)) for a, v in zip(ang, k)]
            summary[model][str(i)] = _stats(k)
            curves[i, model] = (ang, k)
    write_table(out / "bearing_stiffness.csv", ["bearing", "model", "angle_deg", "kxx"], rows)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharex=True)
    for ax, model in zip(axes, ("iso_axial", "calibrated")):
        for i in TABLE_5_1_BEARINGS:
            ang, k = curves[i, model]
            ax.plot(ang, k / 1e6, label=f"bearing {i}")
        ax.set_title(model)
        ax.set_xlabel("roller orbital position (deg)")
        ax.set_ylabel("k_xx (kN/mm)")
        ax.legend()
    axes[1].axhspan(2510, 2550, color="0.85", zorder=0, label="Fig 5.6 band")
    fig.tight_layout()
    fig.savefig(out / "bearing_stiffness.png", dpi=120)
    plt.close(fig)
    summary["assumptions"] = {
        "iso_axial": "ISO/TS 16281 K_n = 35948 L^(8/9) N/mm^(10/9) with the table's roller length, the "
        "table's axial preload only; displacement solved by Newton at cage angle 0 and held "
        "(the text: only the orbital position varies). Pure axial load loads every roller "
        "equally, so k_xx is constant over the orbit.",
        "calibrated": (
            f"a radial load Fr = {cal['radial_to_axial']:.4f} x axial preload along +x (for bearing 1: "
            f"{cal['radial_to_axial'] * 2500:.0f} N; the text states none) and an effective roller length "
            f"{cal['length_factor']:.4f} x the table's (crowning/edge relief), both fitted so that bearing 1's "
            "k_xx over 0-30 deg spans exactly 2510-2550 kN/mm; the same two factors are applied to "
            "bearings 2-4. Zero clearance, no tilt, zero radial load elsewhere."
        ),
        **cal,
    }
    summary["text"] = {"1": {"min": 2510e6, "max": 2550e6}}
    write_json(out / "summary.json", summary)
    return summary
