"""Figs 4.1-4.7: the baseline's period-1, period-2 and period-3 HBM branches with stability, the NI
bifurcation diagram (sweep up) and the motions at Ω = 0.45, 0.95, 1.18, 1.61, 1.75.

Text: 0.45 primary, no impact; 0.95 period 2, double-sided; 1.18 chaotic, double-sided;
1.61 period 6 (period-3 HBM unstable); 1.75 period 3, double-sided.
"""

import pathlib

import numpy as np

import hypoidjax as hj
from hypoidjax.io import write_csv
from hypoidjax.plotting import branches as bplot

from . import _common as bf


NAME = "ch4-baseline"
DESCRIPTION = "Figs 4.1-4.7: baseline period-1/2/3 branches, NI bifurcation diagram and five motions"


TEXT_CLASSES = {
    "0.45": dict(period=1, impact="none"),
    "0.95": dict(period=2, impact="double"),
    "1.18": dict(period="aperiodic", impact="double"),
    "1.61": dict(period=6, impact="double"),
    "1.75": dict(period=3, impact="double"),
}


def classify(system, omega, quick, y0=None):
    kw = bf.ni_settings(quick)
    ss = hj.steady_state(system, omega, y0, **kw)
    s = hj.summarise(ss.y, kw["samples_per_period"])
    ly = hj.lyapunov_exponent(system, omega, ss.y_final, n_periods=40 if quick else 300)
    freq, amp = hj.spectrum(ss.y[:, 0], kw["samples_per_period"], omega)
    return (
        ss,
        dict(
            period=hj.period_label(s.period),
            impact=hj.IMPACT_NAMES[int(s.impact)],
            lyapunov=float(ly.exponent),
            rms=float(s.rms),
            mean=float(s.mean),
        ),
        (freq, amp),
    )


def motion_figure(path, ss, spec, title):
    fig, ax = bplot.figure(1, 3, size=(4, 3.5))
    f, a = spec
    ax[0, 0].semilogy(np.asarray(f), np.asarray(a) + 1e-12)
    ax[0, 0].set_xlabel("frequency / Ω units")
    ax[0, 0].set_title("spectrum")
    st = np.asarray(ss.strobe)
    ax[0, 1].plot(st[:, 0], st[:, 1], "k.", ms=3)
    ax[0, 1].set_title("Poincaré")
    y = np.asarray(ss.y)
    ax[0, 2].plot(y[:, 0], y[:, 1], lw=0.5)
    for x in (-1, 1):
        ax[0, 2].axvline(x, color="grey", lw=0.5)
    ax[0, 2].set_title("phase plane")
    fig.suptitle(title)
    bplot.save(fig, path)


def run(out: pathlib.Path, quick: bool = False) -> dict:
    out = pathlib.Path(out)
    system = hj.preset("ch4-baseline")
    p1 = bf.period1(system, quick)
    p2 = bf.subharmonic_branches(system, p1, quick)
    kw = {k: v for k, v in bf.settings(quick).items() if k != "harmonics"}
    r = bf.settings(quick)["harmonics"]
    classes, motions = {}, {}
    for w in (0.45, 0.95, 1.18, 1.61, 1.75):
        ss, c, spec = classify(system, w, quick)
        classes[f"{w:g}"] = c
        motions[w] = ss
        motion_figure(out / f"motion_{w:g}.png", ss, spec, f"Ω = {w:g}: period {c['period']}, {c['impact']} impact")
    # Period-3 branch from the NI state at 1.75 (and a period-2 one from 0.95 if switching missed it).
    p3 = (
        hj.branch_from_state(system, 1.75, motions[1.75].y, 64, 3, 0.2, 2.5, harmonics=3 * r, **kw)
        if classes["1.75"]["period"] == 3
        else None
    )
    if not any(b.omega_range()[0] <= 0.95 <= b.omega_range()[1] for b in p2) and classes["0.95"]["period"] == 2:
        b = hj.branch_from_state(system, 0.95, motions[0.95].y, 64, 2, 0.2, 2.5, harmonics=2 * r, **kw)
        if b is not None:
            p2.append(b)
    sweep = bf.sweep_up(system, quick, step_full=0.01, step_quick=0.1)
    # Fig 4.1: all branches and NI; Fig 4.2: bifurcation diagram.
    fig, ax = bplot.figure(1, 1, size=(8, 5))
    bplot.branch_axes(
        ax[0, 0],
        [p1] + p2 + ([p3] if p3 else []),
        labels=["period 1"] + ["period 2"] * len(p2) + (["period 3"] if p3 else []),
        colors=["C0"] + ["C1"] * len(p2) + ["C2"],
    )
    bplot.ni_points(ax[0, 0], sweep.omega, sweep.rms, "NI sweep up", color="k")
    ax[0, 0].set_title("Fig 4.1: baseline HBM branches and NI")
    bplot.save(fig, out / "fig4_1.png")
    fig, ax = bplot.figure(1, 1, size=(8, 5))
    bplot.bifurcation_axes(ax[0, 0], sweep.omega, np.asarray(sweep.poincare)[..., 0])
    ax[0, 0].set_title("Fig 4.2: bifurcation diagram (sweep up)")
    bplot.save(fig, out / "fig4_2.png")
    rows = bf.branch_rows("period-1", p1)
    for k, b in enumerate(p2):
        rows += bf.branch_rows(f"period-2-{k}", b)
    if p3:
        rows += bf.branch_rows("period-3", p3)
    write_csv(out / "branches.csv", rows)
    write_csv(out / "sweep_up.csv", sweep.rows())
    hbm_stable = {}
    for w in (0.45, 0.95, 1.18, 1.61, 1.75):
        st = {}
        for name, bs in (("period1", [p1]), ("period2", p2), ("period3", [p3] if p3 else [])):
            flags = []
            for b in bs:
                d = b.to_numpy()
                i = np.nonzero(((d["omega"][:-1] - w) * (d["omega"][1:] - w)) <= 0)[0]
                flags += [bool(d["stable"][j] and d["stable"][j + 1]) for j in i]
            st[name] = flags
        hbm_stable[f"{w:g}"] = st
    summary = dict(
        study="ch4-baseline",
        quick=quick,
        harmonics=r,
        classes=classes,
        text_classes=TEXT_CLASSES,
        matches_text={
            k: classes[k]["period"] == TEXT_CLASSES[k]["period"] and classes[k]["impact"] == TEXT_CLASSES[k]["impact"]
            for k in classes
        },
        hbm_stable_at=hbm_stable,
        period1=bf.branch_facts(p1),
        period2=[bf.sub_facts(b) for b in p2],
        period3=bf.sub_facts(p3) if p3 else None,
        sweep_class_changes=[float(x) for x in hj.class_changes(sweep)],
    )
    return bf.dump(out, summary)
