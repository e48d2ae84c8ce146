"""How much the drive/coast switch points matter, and whether the missing saltation matrix does.

equations.md §1: the text switches k, c, λp, λg at x̃ = -1 but g at x̃ = 0. With symmetric
parameters (Table 3.1) nothing depends on the switch points; with asymmetric radii
(Fig 3.5, rp = rg ≠ 1) λ and g jump inside the backlash, so the choice matters there. This
study continues the Fig 3.5 extremes (rp = rg = 0.85 and 1.15) under three conventions and
compares folds and peaks (with the switch blended over `WIDTH`, whose effect is measured
too). Then it checks the Floquet multipliers of the text-convention branch against
multipliers from finite differences of the exact flow map over one period (diffrax Dopri8,
rtol 1e-11), for the blended model (the Floquet method's own error) and for the sharp
switch, whose flow map contains every jump (the saltation terms the text drops).

    hypoidjax study ch3-switch-points --out DIR [--quick]
"""

import pathlib

import equinox as eqx
import jax.numpy as jnp
import numpy as np

import hypoidjax as hj
from hypoidjax.io import write_csv, write_json
from hypoidjax.presets import baseline_pair


NAME = "ch3-switch-points"
DESCRIPTION = "Drive/coast switch-point conventions and the saltation terms of the Floquet multipliers"


CONVENTIONS = {"text (side -1, g 0)": (-1.0, 0.0), "all at 0": (0.0, 0.0), "all at -1": (-1.0, -1.0)}
#: Blend width of the switch (`TorsionalGearPair.switch_width`): with asymmetric radii the
#: sharp switch makes the sampled residual discontinuous and Newton stalls (measured: the
#: sharp-switch branch ends at Ω ≈ 0.446, where double-sided impact begins).
WIDTH = 0.01
WIDTHS = (0.05, 0.02, 0.01, 0.005)


def run(out: pathlib.Path, quick: bool = False) -> dict:
    import matplotlib.pyplot as plt

    from hypoidjax.plotting.frf import plot_branch

    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    r = 8 if quick else 16
    ratios = (1.15,) if quick else (0.85, 1.15)
    rows, branches = [], {}
    for ratio in ratios:
        for name, (side, g) in CONVENTIONS.items():
            pair = eqx.tree_at(
                lambda p: (p.side_switch, p.g_switch, p.switch_width),
                baseline_pair(rp=ratio, rg=ratio),
                (jnp.asarray(side), jnp.asarray(g), jnp.asarray(WIDTH)),
            )
            b = hj.continuation(pair, 0.2, 2.5, harmonics=r)
            d = b.to_numpy()
            i = int(np.argmax(d["rms"]))
            branches[(ratio, name)] = (pair, b)
            rows.append(
                dict(
                    ratio=ratio,
                    convention=name,
                    side_switch=side,
                    g_switch=g,
                    peak_omega=float(d["omega"][i]),
                    peak_rms=float(d["rms"][i]),
                    folds=[round(w, 5) for w in b.turning_points()],
                    unstable_fraction=float(np.mean(~d["stable"])),
                )
            )
    cols = ["ratio", "convention", "side_switch", "g_switch", "peak_omega", "peak_rms"]
    write_csv(
        out / "switch_points.csv", [{**{k: r[k] for k in cols}, "folds": " ".join(map(str, r["folds"]))} for r in rows]
    )

    fig, axes = plt.subplots(1, len(ratios), figsize=(6 * len(ratios), 4), squeeze=False)
    for ax, ratio in zip(axes[0], ratios):
        for name in CONVENTIONS:
            plot_branch(ax, branches[(ratio, name)][1], "rms", label=name)
        ax.set_yscale("log")
        ax.set_xlim(0.3, 1.2)
        ax.set_title(f"rp = rg = {ratio}")
        ax.set_xlabel("Ω")
        ax.set_ylabel("RMS")
        ax.legend()
    fig.tight_layout()
    fig.savefig(out / "switch_points.png", dpi=100)
    plt.close(fig)

    # Convergence in the blend width, text convention, largest asymmetry.
    width_rows = []
    for wd in WIDTHS[:2] if quick else WIDTHS:
        pw = eqx.tree_at(lambda p: p.switch_width, baseline_pair(rp=ratios[-1], rg=ratios[-1]), jnp.asarray(wd))
        bw = hj.continuation(pw, 0.2, 2.5, harmonics=r)
        dw = bw.to_numpy()
        k = int(np.argmax(dw["rms"]))
        width_rows.append(
            dict(
                width=wd,
                ok=bool(bw.result == hj.RESULTS.successful),
                folds=[round(v, 5) for v in bw.turning_points()],
                peak_omega=float(dw["omega"][k]),
                peak_rms=float(dw["rms"][k]),
            )
        )
    sharp = baseline_pair(rp=ratios[-1], rg=ratios[-1])
    bs = hj.continuation(sharp, 0.2, 2.5, harmonics=r)
    sharp_end = {"result": str(bs.result), "last_omega": float(bs.omega[len(bs) - 1]), "points": len(bs)}

    # Saltation check on the text-convention branch of the largest asymmetry.
    pair, b = branches[(ratios[-1], "text (side -1, g 0)")]
    d = b.to_numpy()
    picks = (
        [int(np.argmax(d["rms"]))]
        if quick
        else list(np.linspace(5, len(d["omega"]) - 5, 6).astype(int)) + [int(np.argmax(d["rms"]))]
    )
    checks = []
    for i in picks:
        c, w = d["coeffs"][i], float(d["omega"][i])
        # State at t = 0 from the harmonic solution: x(0) = Σ cos terms, x'(0) = Ω Σ r sin terms.
        x0 = c[0, 0] + c[1::2, 0].sum()
        v0 = w * (np.arange(1, r + 1) * c[2::2, 0]).sum()
        y0 = jnp.asarray([x0, v0])
        mu_flow = np.max(np.abs(np.linalg.eigvals(hj.flow_monodromy(pair, y0, w))))
        mu_sharp = np.max(np.abs(np.linalg.eigvals(hj.flow_monodromy(sharp, y0, w))))
        mu_hbm = np.max(np.abs(d["multipliers"][i]))
        impact = bool(d["xmin"][i] < 1.0)
        checks.append(
            dict(
                omega=w,
                impact=impact,
                max_mu_hbm=float(mu_hbm),
                max_mu_flow=float(mu_flow),
                max_mu_flow_sharp=float(mu_sharp),
                stable_hbm=bool(mu_hbm <= 1 + 1e-6),
                stable_flow=bool(mu_flow <= 1 + 1e-6),
            )
        )
    cols = ["omega", "impact", "max_mu_hbm", "max_mu_flow", "max_mu_flow_sharp", "stable_hbm", "stable_flow"]
    write_csv(out / "floquet_check.csv", [{k: ck[k] for k in cols} for ck in checks])

    def spread(ratio, key):
        vals = [row[key] for row in rows if row["ratio"] == ratio]
        return float(max(vals) - min(vals))

    summary = {
        "harmonics": r,
        "switch_width": WIDTH,
        "cases": rows,
        "width_convergence": width_rows,
        "sharp_switch_branch": sharp_end,
        "peak_omega_spread": {str(ra): spread(ra, "peak_omega") for ra in ratios},
        "peak_rms_spread": {str(ra): spread(ra, "peak_rms") for ra in ratios},
        "saltation_check": checks,
        "max_multiplier_difference": float(max(abs(ck["max_mu_hbm"] - ck["max_mu_flow"]) for ck in checks)),
        "max_multiplier_difference_sharp": float(max(abs(ck["max_mu_hbm"] - ck["max_mu_flow_sharp"]) for ck in checks)),
        "stability_agreement": all(ck["stable_hbm"] == ck["stable_flow"] for ck in checks),
        "text": "The text switches k, c, λ at x̃ = -1 and g at x̃ = 0 and drops the saltation terms.",
    }
    write_json(out / "summary.json", summary)
    return summary
