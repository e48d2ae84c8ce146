"""Runners shared by the studies of one figure family (parameter variation, asymmetry, jumps)."""

import pathlib

import numpy as np

from . import _common as bf


def superharmonic_peaks(branches):
    """RMS peaks of the lower (pre-fold) branch near Ω = 1/2 and 1/3."""
    out = []
    for b in branches:
        d = b.to_numpy()
        stop = int(np.argmax(np.diff(d["omega"]) < 0)) or len(d["omega"])
        low = {k: v[: stop + 1] for k, v in d.items()}
        out.append(dict(h2=bf.peak_near(low, 0.45, 0.56), h3=bf.peak_near(low, 0.30, 0.37)))
    return out


def increasing(x):
    x = np.asarray(x, float)
    return bool(np.all(np.diff(x) > 0))


def variation_run(out, quick, names, labels, title, study, text):
    branches, facts = bf.family(out, quick, names, labels, title)
    sh = superharmonic_peaks(branches)
    for n, s in zip(names, sh):
        facts[n]["superharmonic_rms"] = s
    peaks = [facts[n]["peak"] for n in names]
    checks = {
        "superharmonic_2_rises": increasing([s["h2"] for s in sh]),
        "superharmonic_3_rises": increasing([s["h3"] for s in sh]),
        "primary_peak_rises": increasing([p["rms"] for p in peaks]),
        "primary_peak_omega_rises": increasing([p["omega"] for p in peaks]),
    }
    return bf.dump(out, dict(study=study, quick=quick, cases=facts, checks=checks, text=text))


def residual_against_reference(branches, ref_system, hb):
    """Per branch point: is it also a solution of the symmetric reference model?

    Returns ``(no_coast, residual)``: whether the point stays off the coast flank (x̃min ≥ -1) and
    the max-norm HBM residual of the reference model at the point's coefficients. Where the
    asymmetry does not act, the point solves the reference equations (residual ≈ 0).
    """
    import jax
    import jax.numpy as jnp

    res = jax.jit(jax.vmap(lambda c, w: jnp.max(jnp.abs(hb.residual(ref_system, c, w)))))
    out = []
    for b in branches:
        d = b.to_numpy()
        out.append((d["xmin"] >= -1.0, np.asarray(res(jnp.asarray(d["coeffs"]), jnp.asarray(d["omega"])))))
    return out


def asymmetry_run(out, quick, names, labels, title, study):
    branches, facts = bf.family(out, quick, names, labels, title)
    import hypoidjax as hj

    ref = labels.index(next(lab for lab in labels if lab.endswith("= 1.0")))
    rr = residual_against_reference(branches, hj.preset(names[ref]), branches[ref].hb)
    off, on = [], []
    for n, (no_coast, r) in zip(names, rr):
        facts[n]["max_reference_residual_without_coast_contact"] = float(r[no_coast].max()) if no_coast.any() else None
        facts[n]["max_reference_residual_with_coast_contact"] = float(r[~no_coast].max()) if (~no_coast).any() else None
        off += list(r[no_coast])
        on += list(r[~no_coast])
    peaks = [facts[n]["peak"] for n in names]
    checks = {
        # Off the coast flank every solution of an asymmetric case solves the symmetric equations.
        "only_double_sided_range_affected": bool(max(off) < 1e-6 and (not on or max(on) > 1e-4)),
        "branches_complete": all(f["result"] == "successful" for f in facts.values()),
        "primary_peak_omega_rises": increasing([p["omega"] for p in peaks]),
    }
    return branches, facts, checks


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
