"""Gradient-based design of the baseline pair's damping and coast stiffness against the peak DTE over a band.

Objective: the largest RMS of x̃ (the hard maximum) on the period-1 branch over the band plus
a linear cost on the damping ratio ([`hypoidjax.band_peak_objective`][]); free parameters ζ
and the coast/drive stiffness ratio rk in bounds. The design is the projected line search of
[`hypoidjax.optimise_design`][] (monotone descent, steps onto the bounds, stop on a step below
`xtol`); it is compared with the best point of a grid search over the same bounds (same
objective, same solver settings), with the objective evaluations (each one continued branch)
and seconds of both.

The objective is not smooth: above a damping threshold (which falls with rk) the
contact-loss solution at the band's lower end no longer exists and the peak drops from about
1.9 to 0.82 between neighbouring ζ. The optimum sits just above that threshold, where the
saving in response first outweighs the cost of damping; the line search walks up to it by
halving rejected steps.
"""

import pathlib
import time

import numpy as np

import hypoidjax as hj
from hypoidjax.io import write_csv, write_json


NAME = "design-damping"
DESCRIPTION = "Gradient-based design of damping ζ and coast stiffness rk against the peak DTE over the resonance band"

BAND = (0.65, 1.0)
LOWER, UPPER = (0.01, 0.5), (0.08, 2.0)
COST = 10.0  # objective units per unit of ζ


def _settings(quick: bool) -> dict:
    if quick:
        return dict(harmonics=6, steps=12, grid=5)
    return dict(harmonics=8, steps=25, grid=9)


def run(out: pathlib.Path, quick: bool = False) -> dict:
    from hypoidjax._workflows.design import band_peak_objective, design_system, grid_search, optimise_design

    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    s = _settings(quick)
    system = hj.preset("ch3-baseline")
    where = lambda m: (m.zeta, m.rk)
    penalty = lambda p: COST * p[0]
    obj = band_peak_objective(*BAND, harmonics=s["harmonics"], max_points=400)
    obj(system)  # compile once, outside both timings
    t0 = time.perf_counter()
    res = optimise_design(
        obj,
        system,
        where,
        LOWER,
        UPPER,
        steps=s["steps"],
        penalty=penalty,
        names=["zeta", "rk"],
    )
    t_opt = time.perf_counter() - t0
    g = s["grid"]
    grid = np.array([[z, r] for z in np.linspace(LOWER[0], UPPER[0], g) for r in np.linspace(LOWER[1], UPPER[1], g)])
    t0 = time.perf_counter()
    gs = grid_search(obj, system, where, grid, penalty=penalty)
    t_grid = time.perf_counter() - t0
    write_csv(out / "history.csv", res.history)
    write_csv(
        out / "grid.csv",
        [{"zeta": a, "rk": b, "objective": v} for (a, b), v in zip(grid, gs["values"])],
    )
    best_sys = design_system(system, where, gs["best_params"]) if gs["best_params"] is not None else None
    _figure(out, res, gs, grid, system, best_sys, s["harmonics"])
    summary = dict(
        study=NAME,
        quick=quick,
        band=list(BAND),
        bounds={"zeta": [LOWER[0], UPPER[0]], "rk": [LOWER[1], UPPER[1]]},
        cost_per_unit_zeta=COST,
        optimum={"zeta": float(res.params[0]), "rk": float(res.params[1])},
        optimum_objective=res.value,
        initial_objective=res.initial_value,
        optimiser_evaluations=res.n_evaluations,
        optimiser_failed_evaluations=sum(not h["ok"] for h in res.history),
        optimiser_seconds=t_opt,
        message=res.message,
        grid_best={"zeta": float(gs["best_params"][0]), "rk": float(gs["best_params"][1])}
        if gs["best_params"] is not None
        else None,
        grid_best_objective=gs["best_value"],
        grid_evaluations=gs["n_evaluations"],
        grid_failed=int(np.sum(np.isnan(gs["values"]))),
        grid_seconds=t_grid,
        method="projected gradient, Armijo backtracking (scaled box)",
        evaluation_ratio=res.n_evaluations / gs["n_evaluations"],
        seconds_ratio=t_opt / t_grid if t_grid > 0 else None,
        checks={
            "optimum_at_least_as_good_as_grid": bool(res.value <= gs["best_value"] + 1e-9),
            "fewer_evaluations_than_grid": bool(res.n_evaluations < gs["n_evaluations"]),
        },
    )
    write_json(out / "summary.json", summary)
    return summary


def _figure(out, res, gs, grid, system, best_sys, harmonics):
    from hypoidjax.io import atomic_write
    from hypoidjax.plotting._figure import new_figure

    fig, axes = new_figure(1, 3, size=(5, 4.2))
    axes = axes[0]
    a = axes[0]
    ok = [h for h in res.history if h["accepted"]]
    a.plot([h["iteration"] for h in ok], [h["objective"] for h in ok], "o-", label="line search (accepted)")
    a.axhline(gs["best_value"], color="k", ls="--", label="best grid point")
    a.set_xlabel("iteration")
    a.set_ylabel("peak RMS + cost")
    a.legend()
    a.set_title("convergence")
    a = axes[1]
    v = np.asarray(gs["values"])
    sc = a.scatter(grid[:, 0], grid[:, 1], c=v, cmap="viridis")
    fig.colorbar(sc, ax=a, label="objective")
    a.plot([h["zeta"] for h in ok], [h["rk"] for h in ok], "r.-", label="design path")
    a.set_xlabel("ζ")
    a.set_ylabel("rk")
    a.legend()
    a.set_title("design space")
    a = axes[2]
    for m, lab, st in ((system, "initial", "k-"), (res.system, "optimum", "r-"), (best_sys, "best grid point", "b--")):
        if m is None:
            continue
        br = hj.continuation(m, *BAND, harmonics=harmonics, stability=False, max_points=400)
        n = int(br.n_points)
        a.plot(np.asarray(br.omega)[:n], np.asarray(br.rms)[:n], st, label=lab)
    a.set_xlabel("Ω")
    a.set_ylabel("RMS of x̃")
    a.legend()
    a.set_title("before / after")
    fig.tight_layout()
    atomic_write(out / "design.png", lambda f: fig.savefig(f, format="png", dpi=110), binary=True)
