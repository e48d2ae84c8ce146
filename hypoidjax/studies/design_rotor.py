"""Gradient-based design of the chapter 5 rotor's mesh damping and gear support against the peak dynamic mesh force.

The Table 5.1 rotor under heavy load with roller-pass-averaged bearings (``ch5-heavy-ti``),
condensed harmonic balance. Objective: the largest RMS dynamic mesh force ``F_m`` [N] (about
its mean) on the period-1 branch over the mesh-frequency band 90-140 Hz around the main
(≈ 114 Hz) torsional resonance ([`hypoidjax.band_peak_objective`][] with the
``"mesh_force"`` observable), plus a linear cost on the mesh damping. Free parameters, two
multiplicative factors θ on the built rotor (θ = 1 is the preset, as in the
``sensitivity-rotor`` study):

- θ_c ∈ [0.5, 3] on the mesh damping c_m of both flanks (∝ the mesh damping ratio ζ_m);
- θ_s ∈ [0.5, 2] on the gear support stiffness matrix (the condensed bearing-and-shaft
  stiffness of the gear's bearings; a uniform scale stands in for their preload).

Cost: `COST` = 2000 N per unit θ_c, an exchange rate: one preset's worth of extra mesh
damping (more dissipation in the mesh, i.e. heat and efficiency loss) is worth 2 kN of peak
dynamic mesh force, a fifth of the preset's 10 kN peak. The peak falls by about 5 kN per
unit θ_c at θ_c = 1 and by about 1.3 kN at θ_c = 3, so the marginal saving crosses the cost
inside the bounds and the optimum is not the upper damping bound. The support factor carries
no cost.

The design is the projected line search of [`hypoidjax.optimise_design`][] from θ = (1, 1);
it is compared with the best point of a full-factorial grid over the same bounds (same
objective, penalty and solver settings), with the objective evaluations (one continued branch
each) and seconds of both. The optimum's peak is then located by bisection on the exact
``∂A/∂Ω`` and classified as a smooth extremum or a contact-loss corner (see the
``sensitivity-rotor`` study).
"""

import pathlib
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import hypoidjax as hj
from hypoidjax.io import write_csv, write_json

from . import _rotor as SR


NAME = "design-rotor"
DESCRIPTION = (
    "Gradient-based design of the ch5 rotor's mesh damping and gear support against the peak dynamic mesh force"
)

PRESET = SR.PRESET
BAND_HZ = (90.0, 140.0)
#: Range of the before/after branches in the figure [Hz] (wider than the band).
PLOT_HZ = (70.0, 160.0)
PARAMS = ("mesh_damping", "gear_support_stiffness")
LOWER, UPPER = (0.5, 0.5), (3.0, 2.0)
COST = 2000.0  # N per unit θ_c (mesh damping factor)


class RotorDesign(eqx.Module):
    """The built rotor (held fixed) and the two design factors θ (dimensionless; 1 is the preset)."""

    rotor: hj.GearedRotor
    mesh_damping: jax.Array
    gear_support_stiffness: jax.Array

    def theta(self):
        """The factors of every `sensitivity_rotor.FACTORS` entry (1 except the two design factors)."""
        th = jnp.ones(len(SR.FACTORS))
        th = th.at[SR.FACTORS.index("mesh_damping")].set(self.mesh_damping)
        return th.at[SR.FACTORS.index("gear_support_stiffness")].set(self.gear_support_stiffness)


def initial_design(rotor) -> RotorDesign:
    """θ_c = θ_s = 1 on `rotor`."""
    return RotorDesign(rotor, jnp.asarray(1.0, float), jnp.asarray(1.0, float))


def design_rotor(design: RotorDesign):
    """The rotor of `design` (differentiable in the two factors only; the base rotor's leaves are held)."""
    from hypoidjax._workflows.sensitivity import nondifferentiable

    return SR.scaled_rotor(nondifferentiable(design.rotor), design.theta())


def where(design: RotorDesign):
    """The free leaves: ``(θ_c, θ_s)``."""
    return (design.mesh_damping, design.gear_support_stiffness)


def penalty(p):
    """The damping cost [N]: `COST` times θ_c."""
    return COST * p[0]


def _settings(quick: bool) -> dict:
    if quick:
        return dict(harmonics=4, max_step=0.4, steps=6, grid=3)
    return dict(harmonics=8, max_step=0.1, steps=25, grid=5)


def _branch(rotor, hb, lo_hz, hi_hz, max_step):
    lo, hi = (float(rotor.hz_to_omega(f)) for f in (lo_hz, hi_hz))
    return hj.continuation(rotor, lo, hi, hb=hb, max_step=max_step, locate=False, stability=False, max_points=800)


def _force_curve(rotor, br):
    """``(Hz, RMS dynamic mesh force [N])`` along a branch (the objective's measure, to rounding)."""
    from hypoidjax._solvers.observables import branch_statistics

    n = int(br.n_points)
    f = np.asarray(branch_statistics(rotor, br)["mesh_force"]["rms"])[:n]
    return np.asarray(br.omega)[:n] * float(rotor.omega_to_hz(1.0)), f


def peak_character(design: RotorDesign, hb, max_step) -> dict:
    """The band peak of `design` located by bisection on ``∂A/∂Ω``: Hz, value [N], smooth or corner, least F_m [N]."""
    from hypoidjax._workflows.sensitivity import response

    rotor = design_rotor(design)
    br = _branch(rotor, hb, *BAND_HZ, max_step)
    if not br.ok:
        return {"located": False, "note": f"branch failed: {br.result_message()}"}
    hz, f = _force_curve(rotor, br)
    k = int(np.argmax(f))
    if k == 0 or k == len(f) - 1:
        return {"located": False, "hz": float(hz[k]), "value_n": float(f[k]), "note": "peak at the band edge"}
    x0 = hb.reduce_coeffs(rotor, br.coeffs[k - 1], br.omega[k - 1])
    theta = design.theta()
    w, x, slopes, ok = SR.peak_frequency(design.rotor, theta, hb, x0, br.omega[k - 1], br.omega[k + 1])
    value = float(response(rotor, hb, x, jnp.asarray(w), "rms", observable="mesh_force"))
    f_min = float(response(rotor, hb, x, jnp.asarray(w), "min", observable="mesh_force"))
    smooth = bool(ok) and SR.peak_is_smooth(value, w, slopes)
    return {
        "located": bool(ok),
        "hz": float(w) * float(rotor.omega_to_hz(1.0)),
        "value_n": value,
        "smooth": smooth,
        "slopes_n_per_omega": [float(s) for s in slopes],
        "mesh_force_min_n": f_min,
        "note": "smooth extremum" if smooth else SR.PEAK_CORNER_NOTE,
    }


def run(out: pathlib.Path, quick: bool = False) -> dict:
    from hypoidjax._solvers.condensed import CondensedHarmonicBalance
    from hypoidjax._workflows.design import band_peak_objective, design_system, grid_search, optimise_design

    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    s = _settings(quick)
    rotor = hj.preset(PRESET)
    hb = CondensedHarmonicBalance(s["harmonics"])
    design = initial_design(rotor)
    lo, hi = (float(rotor.hz_to_omega(f)) for f in BAND_HZ)
    obj = band_peak_objective(
        lo, hi, observable="mesh_force", hb=hb, max_step=s["max_step"], max_points=800, system_map=design_rotor
    )
    warm = obj(design)  # compile once, outside both timings
    if not warm.ok:
        raise RuntimeError(f"{NAME}: the objective of the preset failed: {warm.info.get('message')}")
    t0 = time.perf_counter()
    res = optimise_design(obj, design, where, LOWER, UPPER, steps=s["steps"], penalty=penalty, names=list(PARAMS))
    t_opt = time.perf_counter() - t0
    g = s["grid"]
    axes = [np.linspace(LOWER[k], UPPER[k], g) for k in range(2)]
    grid = np.array([[a, b] for a in axes[0] for b in axes[1]])
    t0 = time.perf_counter()
    gs = grid_search(obj, design, where, grid, penalty=penalty)
    t_grid = time.perf_counter() - t0
    if gs["best_params"] is None:
        raise RuntimeError(f"{NAME}: every grid evaluation failed")
    write_csv(out / "history.csv", res.history)
    write_csv(
        out / "grid.csv",
        [
            {
                PARAMS[0]: a,
                PARAMS[1]: b,
                "objective_n": v,
                "response_n": v - penalty(np.array([a, b])),
                "ok": bool(np.isfinite(v)),
            }
            for (a, b), v in zip(grid, gs["values"])
        ],
    )
    best = design_system(design, where, gs["best_params"])
    peak_opt = peak_character(res.system, hb, s["max_step"])
    peak_init = peak_character(design, hb, s["max_step"])
    curves = {}
    for label, d in (("initial θ = (1, 1)", design), ("optimum", res.system), ("best grid point", best)):
        r = design_rotor(d)
        br = _branch(r, hb, *PLOT_HZ, s["max_step"])
        curves[label] = (*_force_curve(r, br), br.result_message() if not br.ok else None)
    _figure(out, res, gs, grid, curves)
    n_fail_opt = sum(not h["ok"] for h in res.history)
    n_fail_grid = int(np.sum(np.isnan(gs["values"])))
    ok_at_least = bool(res.value <= gs["best_value"] + 1e-9 * abs(gs["best_value"]))
    fewer = bool(res.n_evaluations < gs["n_evaluations"])
    opt_p = {n: float(v) for n, v in zip(PARAMS, res.params)}
    grid_p = {n: float(v) for n, v in zip(PARAMS, gs["best_params"])}
    resp_opt = res.value - float(penalty(res.params))
    resp_grid = gs["best_value"] - float(penalty(gs["best_params"]))
    if not peak_opt["located"]:
        smooth_text = f"not located by bisection ({peak_opt['note']})"
    elif peak_opt["smooth"]:
        smooth_text = "a smooth extremum (the gradient there is the peak's, by Danskin's theorem)"
    else:
        smooth_text = "a contact-loss corner, not a smooth extremum (the line search needs no smoothness)"
    (c0, s0), (c1, s1) = (opt_p[n] for n in PARAMS), (grid_p[n] for n in PARAMS)
    verdict = "at least as good as" if ok_at_least else "worse than"
    gain = gs["best_value"] - res.value
    peak_text = ""
    if "mesh_force_min_n" in peak_opt:
        peak_text = (
            f" ({peak_opt['value_n']:.1f} N at {peak_opt['hz']:.2f} Hz, "
            f"least mesh force {peak_opt['mesh_force_min_n']:.0f} N)"
        )
    if not peak_init["located"]:
        init_text = f"not located ({peak_init['note']})"
    else:
        init_text = (
            f"{'a smooth extremum' if peak_init['smooth'] else 'a corner'} ({peak_init['value_n']:.1f} N at "
            f"{peak_init['hz']:.2f} Hz, least mesh force {peak_init['mesh_force_min_n']:.0f} N)"
        )
    conclusions = (
        f"Optimum θ_c = {c0:.3f}, θ_s = {s0:.3f}: objective {res.value:.1f} N "
        f"(peak RMS dynamic mesh force {resp_opt:.1f} N + damping cost {res.value - resp_opt:.1f} N) "
        f"from {res.initial_value:.1f} N at θ = (1, 1), in {res.n_evaluations} evaluations "
        f"({t_opt:.1f} s, {n_fail_opt} failed). Best of the {g}x{g} grid: θ_c = {c1:.3f}, θ_s = {s1:.3f}, "
        f"objective {gs['best_value']:.1f} N (peak {resp_grid:.1f} N) in {gs['n_evaluations']} evaluations "
        f"({t_grid:.1f} s, {n_fail_grid} failed). The optimum is {verdict} the grid's best "
        f"(difference {gain:.1f} N), with {res.n_evaluations / gs['n_evaluations']:.2f} of its evaluations "
        f"and {t_opt / t_grid:.2f} of its time. The optimum's peak{peak_text} is {smooth_text}; "
        f"the initial design's is {init_text}. "
        f"Stop: {res.message}."
    )
    summary = dict(
        study=NAME,
        quick=quick,
        preset=PRESET,
        harmonics=s["harmonics"],
        max_step=s["max_step"],
        band_hz=list(BAND_HZ),
        objective="peak RMS dynamic mesh force over the band [N] + cost",
        parameters={
            PARAMS[0]: "factor θ_c on the mesh damping of both flanks (1 = preset)",
            PARAMS[1]: "factor θ_s on the gear support stiffness matrix (1 = preset)",
        },
        bounds={n: [LOWER[k], UPPER[k]] for k, n in enumerate(PARAMS)},
        cost_n_per_unit_mesh_damping_factor=COST,
        initial={n: 1.0 for n in PARAMS},
        initial_objective_n=res.initial_value,
        optimum=opt_p,
        optimum_objective_n=res.value,
        optimum_peak_n=resp_opt,
        optimum_peak=peak_opt,
        initial_peak=peak_init,
        optimiser_evaluations=res.n_evaluations,
        optimiser_failed_evaluations=n_fail_opt,
        optimiser_seconds=t_opt,
        method="projected gradient, Armijo backtracking (scaled box)",
        message=res.message,
        grid_size=[g, g],
        grid_best=grid_p,
        grid_best_objective_n=gs["best_value"],
        grid_best_peak_n=resp_grid,
        grid_evaluations=gs["n_evaluations"],
        grid_failed_evaluations=n_fail_grid,
        grid_seconds=t_grid,
        evaluation_ratio=res.n_evaluations / gs["n_evaluations"],
        seconds_ratio=t_opt / t_grid if t_grid > 0 else None,
        figure_branch_failures={k: v[2] for k, v in curves.items() if v[2] is not None},
        checks={"optimum_at_least_as_good_as_grid": ok_at_least, "fewer_evaluations_than_grid": fewer},
        conclusions=conclusions,
    )
    write_json(out / "summary.json", summary)
    return summary


def _figure(out, res, gs, grid, curves):
    from hypoidjax.plotting.branches import figure, reference_band, save

    fig, axes = figure(1, 2, size=(6.5, 4.5))
    a = axes[0, 0]
    for (label, (hz, f, _)), st in zip(curves.items(), ("k-", "r-", "b--")):
        a.plot(hz, f, st, label=label)
    reference_band(a, *BAND_HZ, label=f"design band {BAND_HZ[0]:g}-{BAND_HZ[1]:g} Hz")
    a.set_xlabel("mesh frequency [Hz]")
    a.set_ylabel("RMS dynamic mesh force [N]")
    a.set_title("before / after")
    a.legend(fontsize=7)
    a = axes[0, 1]
    v = np.asarray(gs["values"])
    okg = np.isfinite(v)
    sc = a.scatter(grid[okg, 0], grid[okg, 1], c=v[okg], cmap="viridis", s=60, label="grid point")
    if np.any(~okg):
        a.scatter(grid[~okg, 0], grid[~okg, 1], marker="x", color="k", label="grid point (failed)")
    fig.colorbar(sc, ax=a, label="objective: peak + cost [N]")
    acc = [h for h in res.history if h["accepted"]]
    a.plot([h[PARAMS[0]] for h in acc], [h[PARAMS[1]] for h in acc], "r.-", label="optimiser path (accepted)")
    a.plot(acc[0][PARAMS[0]], acc[0][PARAMS[1]], "ks", label="initial")
    a.plot(res.params[0], res.params[1], "r*", ms=14, label=f"optimum {res.value:.0f} N")
    a.plot(*gs["best_params"], "bo", mfc="none", ms=14, label=f"best grid point {gs['best_value']:.0f} N")
    a.set_xlabel("mesh damping factor θ_c [-]")
    a.set_ylabel("gear support stiffness factor θ_s [-]")
    a.set_title("design space")
    a.legend(fontsize=7)
    save(fig, out / "design.png", dpi=110)
