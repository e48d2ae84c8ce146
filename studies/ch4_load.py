"""Figs 4.8-4.9: period-2 HBM branches and NI sweep-up bifurcation diagrams for T̃p = 0.3 and 0.5.

Text (T̃p = 0.3): period 1 → single-sided period 2 at 1.22 → double-sided at 1.42 → period
doubling to chaos from 1.48 → single-sided period 2 at 1.88 → period 1 at about 2.0.
T̃p = 0.5: period 1 → double-sided period 2 → single-sided → period 1 (no numbers given).
"""

import pathlib
import sys


sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import _branch_family as bf  # noqa: E402


TEXT_JUMPS = {"ch4-load-0.3": [1.22, 1.42, 1.48, 1.88, 2.0], "ch4-load-0.5": None}


def jumps_study(out, quick, names, text_jumps, study, title):
    import numpy as np

    import hypoidjax as hj
    from hypoidjax._workflows.sweeps import class_changes
    from hypoidjax.plotting import branches as bplot

    out = pathlib.Path(out)
    cases, rows, srows = {}, [], []
    fig, ax = bplot.figure(2, len(names), size=(6, 4))
    for k, n in enumerate(names):
        system = hj.preset(n)
        p1 = bf.period1(system, quick)
        p2 = bf.subharmonic_branches(system, p1, quick)
        sweep = bf.sweep_up(system, quick, lo=0.5, step_full=0.01, step_quick=0.1)
        jumps = sorted(float(x) for x in class_changes(sweep))
        seq = [(float(w), str(r["period"]), r["impact"]) for w, r in zip(np.asarray(sweep.omega), sweep.rows())]
        cases[n] = dict(
            period1=bf.branch_facts(p1),
            period2=[bf.sub_facts(b) for b in p2],
            jumps=jumps,
            classes_up=[c for i, c in enumerate(seq) if i == 0 or c[1:] != seq[i - 1][1:]],
        )
        bplot.branch_axes(
            ax[0, k], [p1] + p2, labels=["period 1"] + ["period 2"] * len(p2), colors=["C0"] + ["C1"] * len(p2)
        )
        ax[0, k].set_title(n)
        bplot.bifurcation_axes(ax[1, k], sweep.omega, np.asarray(sweep.poincare)[..., 0])
        rows += bf.branch_rows(f"{n}/period-1", p1)
        for j, b in enumerate(p2):
            rows += bf.branch_rows(f"{n}/period-2-{j}", b)
        srows += [dict(case=n, **r) for r in sweep.rows()]
    ax[0, 0].figure.suptitle(title)
    bplot.save(ax[0, 0].figure, out / "branches_and_bifurcation.png")
    bf.write_csv(out / "branches.csv", rows)
    bf.write_csv(out / "sweep_up.csv", srows)
    summary = dict(
        study=study, quick=quick, jumps={n: cases[n]["jumps"] for n in names}, text_jumps=text_jumps, cases=cases
    )
    return bf.dump(out, summary)


def run(out: pathlib.Path, quick: bool = False) -> dict:
    names = list(TEXT_JUMPS)
    return jumps_study(out, quick, names, TEXT_JUMPS, "ch4-load", "Figs 4.8: static load T̃p = 0.3, 0.5")


if __name__ == "__main__":
    bf.main(run)
