"""Exact sensitivities of the chapter 5 rotor's dynamic mesh force to the leaves a designer tunes.

The Table 5.1 rotor under heavy load with roller-pass-averaged bearings (``ch5-heavy-ti``: no
contact loss, so the harmonic balance is smooth in every parameter). Two responses of the
dynamic mesh force (the RMS of ``F_m`` about its mean, [N]):

- at a fixed mesh frequency just below the main (≈ 114 Hz) resonance, by the implicit
  function theorem on the condensed harmonic-balance residual ([`hypoidjax.solve_periodic`][]);
- the resonance peak: the branch's largest point refined by bisection on the sign of the
  exact ``∂A/∂Ω`` of fixed-Ω solutions. If the peak is a smooth extremum its derivative is
  the fixed-Ω derivative there (Danskin's theorem); if ``∂A/∂Ω`` jumps across it (a corner:
  the mesh loses contact at the peak, so its defining system [`hypoidjax.resonance_peak`][]
  has no root) the summary says so (``smooth: false``, both slopes, the least mesh force)
  and no peak derivative is reported.

Parameters, each a multiplicative factor θ on leaves of the built rotor (θ = 1 is the
preset): the input and output shaft stiffnesses k_E, k_L; the mesh damping c_m of both flanks
(∝ the mesh damping ratio ζ_m); the structural modal damping matrix C_s (∝ ζ_s: C_s is linear
in it); the pinion and gear support stiffness matrices (the condensed bearing-and-shaft
stiffness at the bearings' preloaded operating point; a uniform scale stands in for the
preload, which only enters through these matrices). ``∂y/∂θ`` is the normalised sensitivity
times y, and ``∂y/∂p = (∂y/∂θ)/p`` for the scalar parameters. Every derivative is checked
against central differences of re-solved problems.
"""

import pathlib
import time

import jax.numpy as jnp
import numpy as np

import hypoidjax as hj
from hypoidjax.io import write_csv, write_json

from ._rotor import (
    _GROUP as _GROUP,
    FACTORS as FACTORS,
    PEAK_CORNER_NOTE as PEAK_CORNER_NOTE,
    PRESET as PRESET,
    _component as _component,
    _leaves as _leaves,
    central_differences as central_differences,
    fixed_mesh_force as fixed_mesh_force,
    fixed_mesh_force_grad as fixed_mesh_force_grad,
    mesh_force_slope as mesh_force_slope,
    peak_frequency as peak_frequency,
    peak_is_smooth as peak_is_smooth,
    peak_mesh_force as peak_mesh_force,
    physical_values as physical_values,
    scaled_rotor as scaled_rotor,
)


NAME = "sensitivity-rotor"
DESCRIPTION = "Exact sensitivities of the ch5 rotor's dynamic mesh force (fixed Ω, peak) to shafts, supports, damping"

FIXED_HZ = 110.0
BRANCH_HZ = (60.0, 200.0)


def _settings(quick: bool) -> dict:
    if quick:
        return dict(harmonics=4, max_step=0.2)
    return dict(harmonics=8, max_step=0.1)


def _rows(name, value, dtheta, phys):
    rows = []
    for k, f in enumerate(FACTORS):
        p = phys[f]
        d = float(dtheta[k])
        rows.append({"response": name, "parameter": f, "value": p, "derivative": d / p, "normalised": d / float(value)})
    return rows


def run(out: pathlib.Path, quick: bool = False) -> dict:
    from hypoidjax._solvers.condensed import CondensedHarmonicBalance
    from hypoidjax._solvers.observables import branch_statistics

    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    s = _settings(quick)
    rotor = hj.preset(PRESET)
    hb = CondensedHarmonicBalance(s["harmonics"])
    theta = jnp.ones(len(FACTORS))
    phys = physical_values(rotor)
    hz_per_omega = float(rotor.omega_to_hz(1.0))
    lo, hi = (float(rotor.hz_to_omega(f)) for f in BRANCH_HZ)
    t0 = time.perf_counter()
    br = hj.continuation(rotor, lo, hi, hb=hb, max_step=s["max_step"], locate=False, stability=False)
    t_branch = time.perf_counter() - t0
    if not br.ok:
        raise RuntimeError(f"{NAME}: the branch over {BRANCH_HZ} Hz failed: {br.result_message()}")

    # Fixed mesh frequency, started from the nearest branch point.
    n = int(br.n_points)
    w = float(rotor.hz_to_omega(FIXED_HZ))
    i = int(np.argmin(np.abs(np.asarray(br.omega)[:n] - w)))
    x0 = hb.reduce_coeffs(rotor, br.coeffs[i], br.omega[i])
    t0 = time.perf_counter()
    v_fix, g_fix, ok_fix = fixed_mesh_force_grad(rotor, theta, jnp.asarray(w), hb, x0)
    t_fix = time.perf_counter() - t0
    fd_fix = central_differences(lambda t: fixed_mesh_force(rotor, t, jnp.asarray(w), hb, x0)[0], theta)

    # Resonance peak: the branch's largest point, refined to dA/dΩ = 0, then Danskin.
    vals = np.asarray(branch_statistics(rotor, br)["mesh_force"]["rms"])
    k = int(np.argmax(vals))
    px = hb.reduce_coeffs(rotor, br.coeffs[k - 1], br.omega[k - 1])
    bracket = (br.omega[k - 1], br.omega[k + 1])
    t0 = time.perf_counter()
    v_pk, g_pk, w_pk, slopes, ok_pk = peak_mesh_force(rotor, theta, hb, px, *bracket)
    t_peak = time.perf_counter() - t0
    smooth = bool(ok_pk) and peak_is_smooth(v_pk, w_pk, slopes)
    from hypoidjax._workflows.sensitivity import response

    xp = peak_frequency(rotor, theta, hb, px, *bracket)[1]
    f_min = float(response(rotor, hb, xp, jnp.asarray(w_pk), "min", observable="mesh_force"))
    if smooth:
        fd_pk = central_differences(lambda t: peak_mesh_force(rotor, t, hb, px, *bracket)[0], theta)

    fixed_name = f"mesh_force_rms@{FIXED_HZ:g}Hz"
    peak_hz = float(w_pk) * hz_per_omega
    rows = _rows(fixed_name, v_fix, g_fix, phys) + (_rows("peak_mesh_force_rms", v_pk, g_pk, phys) if smooth else [])
    write_csv(out / "sensitivities.csv", rows, ["response", "parameter", "value", "derivative", "normalised"])

    def rel(a, b):
        a, b = np.asarray(a, float), np.asarray(b, float)
        return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-12 * np.max(np.abs(b)))))

    checks = [(fixed_name, g_fix, fd_fix)] + ([("peak_mesh_force_rms", g_pk, fd_pk)] if smooth else [])
    fd = {
        name: {"implicit": np.asarray(a).tolist(), "fd": np.asarray(b).tolist(), "max_rel_error": rel(a, b)}
        for name, a, b in checks
    }
    top5 = {}
    names = [c[0] for c in checks]
    for name in names:
        sel = sorted((r for r in rows if r["response"] == name), key=lambda r: -abs(r["normalised"]))[:5]
        top5[name] = [(r["parameter"], r["normalised"]) for r in sel]
    _chart(out, rows, names)
    summary = dict(
        study=NAME,
        quick=quick,
        preset=PRESET,
        harmonics=s["harmonics"],
        factors=list(FACTORS),
        physical_values=phys,
        responses={
            fixed_name: {"value_n": float(v_fix), "converged": bool(ok_fix)},
            "peak_mesh_force_rms": {
                "value_n": float(v_pk),
                "hz": peak_hz,
                "branch_point_hz": float(br.omega[k]) * hz_per_omega,
                "converged": bool(ok_pk),
                "smooth": smooth,
                "mesh_force_min_n": f_min,
                "slopes_n_per_omega": list(slopes),
                "frequency_differentiated": False,
                "note": "smooth extremum: value differentiated at the refined frequency (Danskin)"
                if smooth
                else PEAK_CORNER_NOTE,
            },
        },
        branch={"points": n, "hz": list(BRANCH_HZ), "seconds": t_branch},
        seconds={"fixed_value_and_gradient": t_fix, "peak_located_value_and_gradient": t_peak},
        top5_normalised=top5,
        finite_difference_check=fd,
        max_relative_error=max(c["max_rel_error"] for c in fd.values()),
    )
    write_json(out / "summary.json", summary)
    return summary


def _chart(out, rows, names):
    from hypoidjax.cli.sensitivity import ranked_bar_chart

    for name in names:
        ranked_bar_chart(out / f"sensitivities_{name.replace('@', '_at_')}.png", rows, name, len(FACTORS))
