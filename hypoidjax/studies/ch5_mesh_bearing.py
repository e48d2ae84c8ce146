"""Figs 5.8-5.9: dynamic mesh force and axial reactions of bearings 2 and 4 over mesh frequency,
time-invariant against time-varying bearings (heavy-load Table 5.1 rotor, no contact loss).

``hypoidjax study ch5-mesh-bearing --out DIR [--quick]`` writes ``hbm_branch.csv`` (the
harmonic-balance branch on the orbit-averaged bearings), ``ni_points.csv`` (numerical
integration at a set of mesh frequencies on both the averaged and the time-varying
bearings), ``mesh_bearing.png`` and ``summary.json``.

The time-varying bearings vary at roller-pass frequencies that are not commensurate with the
mesh frequency, so the harmonic balance runs on the orbit-averaged system
(`rotor.time_invariant()`), and numerical integration measures what the variation changes.
Each NI run starts from the harmonic-balance state at that frequency (so the transient is
only the part the bearing variation adds) and records `n_record` mesh periods; statistics
are those of [`hypoidjax._solvers.observables`][]: the dynamic mesh force is the RMS of
``F_m - mean``, the bearing reactions the RMS of the axial force minus its mean.
"""

import pathlib

import jax.numpy as jnp
import numpy as np

import hypoidjax as hj
from hypoidjax._solvers.observables import record_statistics
from hypoidjax._systems.rotor_presets import table_5_1_rotor
from hypoidjax.io import write_csv, write_json

from ._rotor import branch_state as branch_state, fold_frequencies as fold_frequencies, hbm_branch as hbm_branch


NAME = "ch5-mesh-bearing"
DESCRIPTION = "Figs 5.8-5.9: dynamic mesh force and bearing 2/4 axial reactions, TI vs TV bearings (HBM + NI)"

OBSERVABLES = ("mesh_force", "bearing2_axial", "bearing4_axial")


def settings(quick: bool) -> dict:
    """Harmonics, branch step control, NI frequencies [Hz] and record lengths of a run."""
    if quick:
        return dict(harmonics=4, max_step=0.4, ni_hz=[150.0, 450.0], n_transient=20, n_record=10)
    return dict(harmonics=10, max_step=0.1, ni_hz=list(np.arange(50.0, 801.0, 50.0)), n_transient=60, n_record=40)


def ni_statistics(rotor, hz: float, y0, s: dict) -> dict:
    """NI steady state at `hz` from `y0`: ``{observable: {mean, rms, peak}}`` (SI) and `ok`."""
    opts = hj.IntegrationOptions(n_transient=s["n_transient"], n_record=s["n_record"])
    rec = hj.steady_state(rotor, jnp.asarray(float(rotor.hz_to_omega(hz))), y0, options=opts)
    st = record_statistics(rotor, rec)
    out = {k: {m: float(st[k][m]) for m in ("mean", "rms", "peak")} for k in OBSERVABLES}
    out["ok"] = bool(rec.ok)
    return out


def interpolate_branch(hz_branch, values, hz):
    """Branch values at `hz` on the first monotone stretch from the start (no folds here)."""
    stop = np.nonzero(np.diff(hz_branch) <= 0)[0]
    n = stop[0] + 1 if stop.size else hz_branch.size
    return float(np.interp(hz, hz_branch[:n], values[:n]))


def run(out: pathlib.Path, quick: bool = False) -> dict:
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    s = settings(quick)
    ti = table_5_1_rotor(load="heavy", bearings="ti")
    tv = table_5_1_rotor(load="heavy", bearings="tv")
    br, hz, stats = hbm_branch(ti, s)
    d = br.to_numpy()
    rows = [
        dict(
            hz=float(f),
            dynamic_mesh_force_n=float(stats["mesh_force"]["rms"][i]),
            mean_mesh_force_n=float(stats["mesh_force"]["mean"][i]),
            bearing2_axial_rms_n=float(stats["bearing2_axial"]["rms"][i]),
            bearing4_axial_rms_n=float(stats["bearing4_axial"]["rms"][i]),
            stable=int(d["stable"][i]),
        )
        for i, f in enumerate(hz)
    ]
    write_csv(out / "hbm_branch.csv", rows)

    ni_rows, cmp_rows = [], []
    for f in s["ni_hz"]:
        y0 = branch_state(ti, br, f)
        a, b = ni_statistics(ti, f, y0, s), ni_statistics(tv, f, y0, s)
        for case, st in (("ti", a), ("tv", b)):
            ni_rows.append(
                dict(
                    hz=f,
                    bearings=case,
                    dynamic_mesh_force_n=st["mesh_force"]["rms"],
                    bearing2_axial_rms_n=st["bearing2_axial"]["rms"],
                    bearing4_axial_rms_n=st["bearing4_axial"]["rms"],
                    ok=int(st["ok"]),
                )
            )
        hbm = {k: interpolate_branch(hz, stats[k]["rms"], f) for k in OBSERVABLES}
        cmp_rows.append(
            dict(
                hz=f,
                hbm_vs_ni_ti={k: _rel(hbm[k], a[k]["rms"]) for k in OBSERVABLES},
                tv_vs_ti={k: _rel(b[k]["rms"], a[k]["rms"]) for k in OBSERVABLES},
                ok=a["ok"] and b["ok"],
            )
        )
    write_csv(out / "ni_points.csv", ni_rows)
    summary = _summary(ti, br, hz, stats, cmp_rows, s)
    _plot(out / "mesh_bearing.png", hz, stats, ni_rows)
    write_json(out / "summary.json", summary)
    return summary


def _rel(a, b):
    return float(abs(a - b) / max(abs(b), 1e-300))


def _summary(rotor, br, hz, stats, cmp_rows, s) -> dict:
    mf = stats["mesh_force"]["rms"]
    i = int(np.argmax(mf))
    tv = {k: float(np.max([c["tv_vs_ti"][k] for c in cmp_rows])) for k in OBSERVABLES}
    hbm_ni = {k: float(np.max([c["hbm_vs_ni_ti"][k] for c in cmp_rows])) for k in OBSERVABLES}
    conclusions = {
        "dynamic mesh force insensitive to time-varying bearings": dict(
            reproduced=tv["mesh_force"] < 0.05,
            numbers=f"largest relative change of the dynamic mesh force, TV vs TI: {tv['mesh_force']:.2e}",
        ),
        "bearing axial reactions sensitive to time-varying bearings": dict(
            reproduced=min(tv["bearing2_axial"], tv["bearing4_axial"]) > 2 * tv["mesh_force"],
            numbers=f"bearing 2: {tv['bearing2_axial']:.2e}, bearing 4: {tv['bearing4_axial']:.2e} "
            f"(mesh force {tv['mesh_force']:.2e})",
        ),
        "most sensitive: the bearing with the lower preload (bearing 2, 2500 N)": dict(
            reproduced=tv["bearing2_axial"] > tv["bearing4_axial"],
            numbers=f"bearing 2 {tv['bearing2_axial']:.2e} vs bearing 4 {tv['bearing4_axial']:.2e}",
        ),
    }
    return dict(
        study=NAME,
        harmonics=s["harmonics"],
        branch_points=len(br),
        branch_result=br.result_message(),
        natural_frequencies_hz=[round(float(f), 1) for f in rotor.natural_frequencies()[0]],
        peak_dynamic_mesh_force=dict(hz=float(hz[i]), n=float(mf[i])),
        peak_bearing2_axial_rms=dict(
            hz=float(hz[int(np.argmax(stats["bearing2_axial"]["rms"]))]),
            n=float(np.max(stats["bearing2_axial"]["rms"])),
        ),
        peak_bearing4_axial_rms=dict(
            hz=float(hz[int(np.argmax(stats["bearing4_axial"]["rms"]))]),
            n=float(np.max(stats["bearing4_axial"]["rms"])),
        ),
        ni_points_hz=[float(c["hz"]) for c in cmp_rows],
        ni_all_ok=bool(all(c["ok"] for c in cmp_rows)),
        max_relative_difference_hbm_ti_vs_ni_ti=hbm_ni,
        max_relative_difference_ni_tv_vs_ni_ti=tv,
        per_point=cmp_rows,
        conclusions=conclusions,
    )


def _plot(path, hz, stats, ni_rows):
    from hypoidjax.plotting._figure import new_figure

    fig, axes = new_figure(1, 3, size=(5, 4.2))
    axes = axes[0]
    for ax, key, title in zip(
        axes,
        OBSERVABLES,
        ("Dynamic mesh force", "Bearing 2 axial reaction (dynamic)", "Bearing 4 axial reaction (dynamic)"),
    ):
        col = {"mesh_force": "dynamic_mesh_force_n"}.get(key, f"{key}_rms_n")
        ax.semilogy(hz, stats[key]["rms"], "k-", lw=1, label="HBM, time-invariant bearings")
        for case, mk, lab in (("ti", "o", "NI, time-invariant bearings"), ("tv", "x", "NI, time-varying bearings")):
            pts = [(r["hz"], r[col]) for r in ni_rows if r["bearings"] == case]
            if pts:
                f, v = zip(*pts)
                ax.semilogy(f, v, mk, ms=6, mfc="none", label=lab)
        ax.set_xlabel("Mesh frequency (Hz)")
        ax.set_ylabel(f"{title} RMS (N)")
        ax.set_title(title)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
