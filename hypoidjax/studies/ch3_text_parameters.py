"""Which parameters do section 3.4.1's Fig 3.3 numbers belong to?

The text states single-sided impact from Ω ≈ 0.8064 (the branch turns left), double-sided from
≈ 0.7116 (it turns right) and the peak at ≈ 0.8439 for the Table 3.1 baseline. With
T̃p = 0.1 and ẽ3 = -0.5, contact is lost where the linear amplitude |ẽ3| Ω²/|1 - Ω² + 2iζ(1+η)Ω|
reaches the static deflection T̃p(1+η), near Ω = 0.52, so those numbers cannot be the
baseline's. This study scans T̃p × |ẽ3| with everything else at Table 3.1 and reports the folds
of each period-1 branch and its distance from the text's numbers. Nothing is fitted: the grid
is coarse and fixed in advance.

    hypoidjax study ch3-text-parameters --out DIR [--quick]
"""

import pathlib

import numpy as np

import hypoidjax as hj
from hypoidjax.io import write_csv, write_json
from hypoidjax.presets import baseline_pair


NAME = "ch3-text-parameters"
DESCRIPTION = "Fig 3.3 numbers: which load and TE amplitude they belong to (fixed T̃p x |ẽ3| scan)"


TEXT = (0.8064, 0.7116, 0.8439)  # single-sided fold, double-sided fold, peak


def _linear_contact_loss(tp, e, zeta=0.03, eta=0.75):
    """Ω where the linear response amplitude first reaches the static deflection T̃p(1+η)."""
    w = np.linspace(0.05, 1.0, 20000)
    amp = e * w**2 / np.abs(1 - w**2 + 2j * zeta * (1 + eta) * w)
    return float(w[np.argmax(amp >= tp * (1 + eta))])


def run(out: pathlib.Path, quick: bool = False) -> dict:
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    loads = (0.1, 0.5) if quick else (0.1, 0.2, 0.3, 0.4, 0.5)
    tes = (0.5,) if quick else (0.1, 0.2, 0.3, 0.5, 0.8)
    r = 8 if quick else 16
    rows = []
    for tp in loads:
        for e in tes:
            b = hj.continuation(baseline_pair(Tp=tp, e_sin=-e), 0.2, 2.5, harmonics=r, stability=False)
            d = b.to_numpy()
            folds = b.turning_points()
            peak = float(d["omega"][int(np.argmax(d["rms"]))])
            ours = (folds + [np.nan, np.nan])[:2] + [peak]
            err = float(np.max(np.abs(np.array(ours) - TEXT) / TEXT)) if len(folds) >= 2 else None
            rows.append(
                dict(
                    Tp=tp,
                    e3=e,
                    folds=[round(w, 5) for w in folds],
                    peak_omega=peak,
                    linear_contact_loss=_linear_contact_loss(tp, e),
                    max_rel_error_vs_text=err,
                )
            )
    cols = ["Tp", "e3", "peak_omega", "linear_contact_loss", "max_rel_error_vs_text"]
    table = [
        {**{k: r[k] for k in cols}, "fold_1": (r["folds"] + [None])[0], "fold_2": (r["folds"] + [None, None])[1]}
        for r in rows
    ]
    write_csv(out / "scan.csv", table, columns=["Tp", "e3", "fold_1", "fold_2", *cols[2:]])
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for e in tes:
        sel = [row for row in rows if row["e3"] == e and len(row["folds"]) >= 2]
        ax.plot([row["Tp"] for row in sel], [row["folds"][0] for row in sel], "o-", label=f"|ẽ3| = {e}: 1st fold")
    ax.axhline(TEXT[0], color="k", ls=":", label="text: 0.8064")
    ax.set_xlabel("T̃p")
    ax.set_ylabel("Ω of the single-sided impact fold")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "scan.png", dpi=100)
    plt.close(fig)
    scored = [row for row in rows if row["max_rel_error_vs_text"] is not None]
    best = min(scored, key=lambda row: row["max_rel_error_vs_text"])
    baseline = next(row for row in rows if row["Tp"] == 0.1 and row["e3"] == 0.5)
    summary = dict(
        study="ch3-text-parameters",
        quick=quick,
        harmonics=r,
        text=dict(single_sided_fold=TEXT[0], double_sided_fold=TEXT[1], peak=TEXT[2]),
        baseline=baseline,
        best_match=best,
        scan=rows,
    )
    write_json(out / "summary.json", summary)
    return summary
