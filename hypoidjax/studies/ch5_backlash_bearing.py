"""Figs 5.10-5.14: backlash and time-varying bearings (light-load Table 5.1 rotor).

``hypoidjax study ch5-backlash-bearing --out DIR [--quick]`` writes ``hbm_branch.csv`` (the
condensed harmonic-balance branch on orbit-averaged bearings, with stability),
``ni_sweeps.csv`` (numerical-integration sweeps), ``backlash_bearing.png`` and
``summary.json``. Three comparisons:

1. **Jump (Fig 5.10)**: NI sweeps up and down through the softening resonance of the
   averaged-bearing rotor against the HBM folds.
2. **TI vs TV bearings with backlash (Figs 5.11-5.12)**: NI sweeps up on both.
3. **TV bearings with and without backlash (Figs 5.13-5.14)**: "without backlash" is the same
   rotor with a half backlash of 1 nm (the flanks never separate: a linear mesh); the
   parametric effect of the bearings is measured as the ratio of the dynamic mesh force with
   time-varying to that with averaged bearings, with and without backlash.

NI sweeps carry the end state from one frequency to the next; dynamic mesh force = RMS of
``F_m - mean`` over the record.
"""

import pathlib

import jax.numpy as jnp
import numpy as np

import hypoidjax as hj
from hypoidjax._solvers.observables import record_statistics
from hypoidjax._systems.rotor_presets import table_5_1_rotor
from hypoidjax.io import write_csv, write_json

from ._rotor import branch_state, fold_frequencies, hbm_branch


NAME = "ch5-backlash-bearing"
DESCRIPTION = "Figs 5.10-5.14: jump with backlash, TI vs TV bearings, TV bearings with/without backlash (HBM + NI)"

NO_BACKLASH = 1e-9
"""Half backlash [m] of the 'without backlash' rotor: the flanks never separate."""


def settings(quick: bool) -> dict:
    if quick:
        return dict(harmonics=8, max_step=0.1, n_sweep=9, n_wide=2, n_transient=30, n_record=8)
    return dict(harmonics=10, max_step=0.1, n_sweep=41, n_wide=16, n_transient=120, n_record=30)


def sweep(rotor, hz, y0, s) -> list[dict]:
    """Sequential NI sweep over `hz` (in the order given) from `y0`; per point the dynamic mesh force."""
    opts = hj.IntegrationOptions(n_transient=s["n_transient"], n_record=s["n_record"])
    out, y = [], y0
    for f in hz:
        rec = hj.steady_state(rotor, jnp.asarray(float(rotor.hz_to_omega(f))), y, options=opts)
        st = record_statistics(rotor, rec)["mesh_force"]
        out.append(dict(hz=float(f), dmf=float(st["rms"]), mean=float(st["mean"]), ok=bool(rec.ok)))
        y = rec.y_final
    return out


def jump(points):
    """``(Hz, ratio)`` of the largest change (either way) of the dynamic mesh force between neighbours."""
    v = np.array([p["dmf"] for p in points])
    f = np.array([p["hz"] for p in points])
    r = v[1:] / v[:-1]
    i = int(np.argmax(np.abs(np.log(r))))
    return float(0.5 * (f[i] + f[i + 1])), float(r[i])


def run(out: pathlib.Path, quick: bool = False) -> dict:
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    s = settings(quick)
    ti = table_5_1_rotor(load="light", bearings="ti")
    tv = table_5_1_rotor(load="light", bearings="tv")
    br, hz_b, stats = hbm_branch(ti, s)
    d = br.to_numpy()
    write_csv(
        out / "hbm_branch.csv",
        [
            dict(hz=float(f), dynamic_mesh_force_n=float(stats["mesh_force"]["rms"][i]), stable=int(d["stable"][i]))
            for i, f in enumerate(hz_b)
        ],
    )
    folds = fold_frequencies(ti, br)
    # the softening jump: the pair of folds with the largest dynamic mesh force between them
    pairs = [(folds[k], folds[k + 1]) for k in range(0, len(folds) - 1, 2)]
    if pairs:
        lo_f, hi_f = sorted(max(pairs, key=lambda p: np.interp(np.mean(p), hz_b, stats["mesh_force"]["rms"])))
    else:
        lo_f, hi_f = 90.0, 110.0
    grid = np.linspace(0.9 * lo_f, 1.1 * hi_f, s["n_sweep"])
    up_ti = sweep(ti, grid, branch_state(ti, br, grid[0]), s)
    down_ti = sweep(ti, grid[::-1], branch_state(ti, br, grid[-1]), s)
    up_tv = sweep(tv, grid, branch_state(ti, br, grid[0]), s)
    wide = np.linspace(50.0, 750.0, s["n_wide"])
    ti0 = table_5_1_rotor(load="light", bearings="ti", backlash=NO_BACKLASH)
    tv0 = table_5_1_rotor(load="light", bearings="tv", backlash=NO_BACKLASH)
    wide_rows = {}
    for key, rotor in (("ti_backlash", ti), ("tv_backlash", tv), ("ti_no_backlash", ti0), ("tv_no_backlash", tv0)):
        y0 = jnp.concatenate([rotor.reference_state(), jnp.zeros(rotor.ndof)])
        wide_rows[key] = sweep(rotor, wide, y0, s)
    rows = []
    for name, pts in (("up_ti", up_ti), ("down_ti", down_ti), ("up_tv", up_tv), *wide_rows.items()):
        rows += [dict(sweep=name, hz=p["hz"], dynamic_mesh_force_n=p["dmf"], ok=int(p["ok"])) for p in pts]
    write_csv(out / "ni_sweeps.csv", rows)
    summary = _summary(br, folds, (lo_f, hi_f), up_ti, down_ti, up_tv, wide_rows, s)
    _plot(out / "backlash_bearing.png", hz_b, stats, d, up_ti, down_ti, up_tv, wide_rows)
    write_json(out / "summary.json", summary)
    return summary


def _ratio(a, b):
    return np.array([p["dmf"] for p in a]) / np.array([p["dmf"] for p in b])


def _summary(br, folds, jump_folds, up_ti, down_ti, up_tv, wide, s) -> dict:
    ju, ru = jump(up_ti)
    jd, rd = jump(down_ti)
    lo_f, hi_f = jump_folds
    up = {p["hz"]: p["dmf"] for p in up_ti}
    hysteresis = max(abs(np.log(p["dmf"] / up[p["hz"]])) for p in down_ti)
    dmf_up, dmf_tv = np.array([p["dmf"] for p in up_ti]), np.array([p["dmf"] for p in up_tv])
    tv_vs_ti = float(np.max(np.abs(dmf_tv / dmf_up - 1)))
    par_bl = _ratio(wide["tv_backlash"], wide["ti_backlash"])
    par_0 = _ratio(wide["tv_no_backlash"], wide["ti_no_backlash"])
    hz_wide = [p["hz"] for p in wide["ti_backlash"]]
    step = float(np.diff([p["hz"] for p in up_ti])[0])
    conclusions = {
        "with backlash a jump appears (sweep up vs down)": dict(
            reproduced=bool(max(abs(np.log(ru)), abs(np.log(rd))) > np.log(1.4) and np.exp(hysteresis) > 1.3),
            numbers=f"sweep up changes x{ru:.2f} at {ju:.1f} Hz, sweep down x{rd:.2f} at {jd:.1f} Hz; "
            f"largest up/down ratio at one frequency x{np.exp(hysteresis):.2f}; HBM folds {lo_f:.1f} and "
            f"{hi_f:.1f} Hz (NI grid step {step:.1f} Hz)",
        ),
        "NI jumps at the HBM folds": dict(
            reproduced=bool(
                min(abs(ju - hi_f), abs(ju - lo_f)) <= step / 2 and min(abs(jd - hi_f), abs(jd - lo_f)) <= step / 2
            ),
            numbers=f"sweep-up jump at {ju:.1f} Hz, sweep-down jump at {jd:.1f} Hz (midpoints of the NI grid "
            f"interval), HBM folds {lo_f:.1f} and {hi_f:.1f} Hz",
        ),
        "time-varying bearings change the backlash response little": dict(
            reproduced=bool(tv_vs_ti < 0.1),
            numbers=f"max relative change of the dynamic mesh force TV vs TI on the sweep up: {tv_vs_ti:.2e}",
        ),
        "backlash stabilises the parametric resonance of the time-varying bearings": dict(
            reproduced=bool(np.max(np.abs(par_0 - 1)) > 2 * np.max(np.abs(par_bl - 1))),
            numbers=f"max |TV/TI - 1| of the dynamic mesh force without backlash {np.max(np.abs(par_0 - 1)):.2e}, "
            f"with backlash {np.max(np.abs(par_bl - 1)):.2e} at {hz_wide} Hz",
        ),
    }
    return dict(
        study=NAME,
        harmonics=s["harmonics"],
        branch_points=len(br),
        branch_result=br.result_message(),
        folds_hz=folds,
        jump_folds_hz=[lo_f, hi_f],
        sweep_up_jump=dict(hz=ju, ratio=ru),
        sweep_down_jump=dict(hz=jd, ratio=rd),
        sweep_hysteresis_ratio=float(np.exp(hysteresis)),
        softening=bool(ru > 1 and rd < 1),
        max_relative_tv_vs_ti_sweep_up=tv_vs_ti,
        tv_over_ti_with_backlash=[float(x) for x in par_bl],
        tv_over_ti_without_backlash=[float(x) for x in par_0],
        wide_hz=hz_wide,
        ni_all_ok=bool(all(p["ok"] for pts in (up_ti, down_ti, up_tv, *wide.values()) for p in pts)),
        conclusions=conclusions,
    )


def _plot(path, hz_b, stats, d, up_ti, down_ti, up_tv, wide):
    from hypoidjax.plotting._figure import new_figure

    fig, axes = new_figure(1, 3, size=(5, 4.2))
    axes = axes[0]
    mf = np.asarray(stats["mesh_force"]["rms"])
    st = np.asarray(d["stable"], bool)
    ax = axes[0]
    ax.semilogy(np.where(st, hz_b, np.nan), mf, "k-", lw=1, label="HBM stable (TI bearings)")
    ax.semilogy(np.where(~st, hz_b, np.nan), mf, "r--", lw=1, label="HBM unstable")
    for pts, mk, lab in ((up_ti, "^", "NI sweep up"), (down_ti, "v", "NI sweep down")):
        ax.semilogy([p["hz"] for p in pts], [p["dmf"] for p in pts], mk, mfc="none", label=lab)
    lo = min(p["hz"] for p in up_ti)
    hi = max(p["hz"] for p in up_ti)
    ax.set_xlim(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo))
    ax.set_title("Jump with backlash (TI bearings)")
    ax = axes[1]
    for pts, mk, lab in ((up_ti, "o", "TI bearings"), (up_tv, "x", "TV bearings")):
        ax.semilogy([p["hz"] for p in pts], [p["dmf"] for p in pts], mk + "-", mfc="none", label=f"NI sweep up, {lab}")
    ax.set_title("TI vs TV bearings, with backlash")
    ax = axes[2]
    for key, mk, lab in (
        ("tv_backlash", "o-", "TV bearings, backlash"),
        ("tv_no_backlash", "x--", "TV bearings, no backlash"),
        ("ti_backlash", "s:", "TI bearings, backlash"),
        ("ti_no_backlash", "d:", "TI bearings, no backlash"),
    ):
        ax.semilogy([p["hz"] for p in wide[key]], [p["dmf"] for p in wide[key]], mk, mfc="none", label=lab)
    ax.set_title("TV bearings with and without backlash (NI)")
    for ax in axes:
        ax.set_xlabel("Mesh frequency (Hz)")
        ax.set_ylabel("Dynamic mesh force RMS (N)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
