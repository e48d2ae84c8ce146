"""Fig 3.3: multi-term HBM (stable solid, unstable dashed) against NI sweeps, RMS and mean, baseline.

Text: single-sided impact from Ω ≈ 0.8064 where the curve veers left, double-sided from
≈ 0.7116 where it turns right, peak at ≈ 0.8439; HBM and NI "match very well".
"""

import pathlib

import numpy as np

import hypoidjax as hj
from hypoidjax.io import write_csv
from hypoidjax.plotting import branches as bplot

from . import _common as bf


NAME = "ch3-validation"
DESCRIPTION = "Fig 3.3: multi-term HBM against NI sweeps (RMS and mean) for the baseline"


TEXT = dict(turning_points=[0.8064, 0.7116], peak_omega=0.8439)


def hbm_at(d, w):
    """RMS of every stable HBM solution at Ω = w (linear interpolation between bracketing points)."""
    om, r, st = d["omega"], d["rms"], d["stable"]
    i = np.nonzero(((om[:-1] - w) * (om[1:] - w) <= 0) & st[:-1] & st[1:])[0]
    f = (w - om[i]) / np.where(om[i + 1] != om[i], om[i + 1] - om[i], 1.0)
    return r[i] + f * (r[i + 1] - r[i])


def hbm_vs_ni(d, res):
    """Relative RMS error of each period-1 NI point against the stable HBM solution at the same Ω
    closest to it (coexisting solutions: the sheet NI is on)."""
    errs = []
    for w, r, p, ok in zip(res.omega, res.rms, res.period, res.ok):
        h = hbm_at(d, float(w))
        if ok and int(p) == 1 and len(h):
            errs.append(float(np.min(np.abs(h - float(r))) / float(r)))
    return errs


def run(out: pathlib.Path, quick: bool = False) -> dict:
    out = pathlib.Path(out)
    system = hj.preset("ch3-baseline")
    br = bf.period1(system, quick)
    d = br.to_numpy()
    step = 0.1 if quick else 0.02
    up = hj.sequential_sweep(system, hj.frequency_grid(0.2, 2.5, step, "up"), **bf.ni_settings(quick))
    down = hj.sequential_sweep(system, hj.frequency_grid(0.2, 2.5, step, "down"), **bf.ni_settings(quick))
    fig, ax = bplot.figure(2, 1)
    for k, q in enumerate(("rms", "mean")):
        bplot.branch_axes(ax[k, 0], [br], q, labels=["HBM"], log=(q == "rms"))
        bplot.ni_points(ax[k, 0], up.omega, up.rms if q == "rms" else up.mean, "NI sweep up")
        bplot.ni_points(ax[k, 0], down.omega, down.rms if q == "rms" else down.mean, "NI sweep down", color="C3")
    ax[0, 0].set_title("Fig 3.3: baseline, HBM vs NI")
    bplot.save(fig, out / "fig3_3.png")
    write_csv(out / "hbm.csv", bf.branch_rows("ch3-baseline", br))
    write_csv(out / "ni_up.csv", up.rows())
    write_csv(out / "ni_down.csv", down.rows())
    facts = bf.branch_facts(br)
    # The text's three numbers do not fit Table 3.1 (contact loss must begin near Ω = 0.52 there);
    # they fit the same model at T̃p = 0.5 (README, "What we measured").
    half = bf.branch_facts(bf.period1(hj.preset("ch4-load-0.5"), quick))
    errs = hbm_vs_ni(d, up) + hbm_vs_ni(d, down)
    summary = dict(
        study="ch3-validation",
        quick=quick,
        harmonics=br.hb.n_harmonics,
        turning_points=facts["turning_points"],
        peak=facts["peak"],
        text=TEXT,
        text_numbers_fit=dict(
            preset="ch4-load-0.5",
            turning_points=half["turning_points"],
            peak=half["peak"],
            note="Table 3.1 has T̃p = 0.1; the text's Fig 3.3 numbers match T̃p = 0.5 within 1 %",
        ),
        single_sided_omega=facts["single_sided_omega"],
        double_sided_omega=facts["double_sided_omega"],
        unstable_doubling=facts["unstable_doubling"],
        hbm_vs_ni=dict(
            n=len(errs),
            max_rel_rms_error=float(max(errs)) if errs else None,
            median_rel_rms_error=float(np.median(errs)) if errs else None,
        ),
        ni_period1_points=int(np.sum(np.asarray(up.period) == 1) + np.sum(np.asarray(down.period) == 1)),
    )
    return bf.dump(out, summary)
