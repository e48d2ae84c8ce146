"""Exact sensitivities of the baseline pair's resonance peak, folds and period-doubling points.

Every model parameter of the Table 3.1 baseline (damping ratio, load, inertia ratio, every
Fourier coefficient of the mesh stiffness, damping, radii and transmission error, the
drive/coast ratios) is differentiated by the implicit function theorem on each response's
defining system ([`hypoidjax.sensitivity_report`][]); the derivatives with respect to ζ are
checked against central differences of fully re-solved problems (new branch, new located
points).
"""

import pathlib
import time

import equinox as eqx

import hypoidjax as hj
from hypoidjax.io import write_csv, write_json


NAME = "sensitivity-ch3"
DESCRIPTION = "Exact sensitivities of the baseline pair's peak, folds and PD points to every model parameter"


def _settings(quick: bool) -> dict:
    if quick:
        return dict(at=(1.5,), omega_range=(0.65, 1.0), harmonics=8, kinds=("peak", "fold"))
    return dict(at=(1.5,), omega_range=(0.3, 2.5), harmonics=12, kinds=("peak", "fold", "period-doubling"))


def run(out: pathlib.Path, quick: bool = False) -> dict:
    from hypoidjax._workflows.sensitivity import sensitivity_report

    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    system = hj.preset("ch3-baseline")
    s = _settings(quick)
    t0 = time.perf_counter()
    rows, summary = sensitivity_report(system, **s)
    seconds = time.perf_counter() - t0
    # `exact` is 0 for a response without a derivative (a peak at a contact-loss corner).
    exact = lambda r: summary["responses"].get(r["response"], {}).get("smooth", True)
    write_csv(
        out / "sensitivities.csv",
        [{**r, "exact": exact(r)} for r in rows],
        ["response", "parameter", "value", "derivative", "normalised", "exact"],
    )

    # Independent check: every response re-solved from scratch at ζ ± h.
    h = 1e-6
    zeta = float(system.zeta)
    fd_vals = []
    for sign in (1, -1):
        pert = eqx.tree_at(lambda m: m.zeta, system, system.zeta + sign * h)
        _, summ = sensitivity_report(pert, **s, params=lambda m: m.zeta)
        fd_vals.append(summ["responses"])
    checks = {}
    for r in rows:
        if r["parameter"] != "zeta":
            continue
        name = r["response"]
        up, dn = fd_vals[0].get(name, {}), fd_vals[1].get(name, {})
        if "value" in up and "value" in dn and "value" in summary["responses"].get(name, {}):
            fd = (up["value"] - dn["value"]) / (2 * h)
            checks[name] = {
                "implicit": r["derivative"],
                "finite_difference": fd,
                "relative_error": abs(r["derivative"] - fd) / max(abs(fd), 1e-12),
            }
            if "note" in summary["responses"].get("peak_omega", {}) and name.startswith("peak_"):
                # The sharp-contact peak is not a smooth extremum: its value is differentiated by
                # Danskin at the best branch point, while the re-solved reference is the maximum
                # over new branch points at other frequencies; the two need not agree.
                checks[name]["note"] = summary["responses"]["peak_omega"]["note"]

    ranking = {}
    for name in summary["responses"]:
        sel = sorted((r for r in rows if r["response"] == name), key=lambda r: -abs(r["normalised"]))[:5]
        if sel:
            ranking[name] = [(r["parameter"], r["normalised"]) for r in sel]
    _chart(out, rows)
    result = dict(
        study=NAME,
        quick=quick,
        settings={k: list(v) if isinstance(v, tuple) else v for k, v in s.items()},
        responses=summary["responses"],
        branch=summary.get("branch"),
        top5_normalised=ranking,
        zeta_check=checks,
        max_relative_error_zeta=max((c["relative_error"] for c in checks.values() if "note" not in c), default=None),
        n_rows=len(rows),
        seconds=seconds,
        zeta=zeta,
    )
    write_json(out / "summary.json", result)
    return result


def _chart(out, rows):
    from hypoidjax.cli.sensitivity import ranked_bar_chart

    names = list(dict.fromkeys(r["response"] for r in rows))
    for name in names:
        if name.startswith("peak_") or name.endswith("_omega"):
            ranked_bar_chart(out / f"sensitivities_{name.replace('@', '_at_')}.png", rows, name, 12)
