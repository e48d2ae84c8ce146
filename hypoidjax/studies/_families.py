"""Runners shared by the studies of one figure family (parameter variation, asymmetry, jumps)."""

import pathlib

import numpy as np

from hypoidjax.io import write_csv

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


#: Ranges of x̃min (the lowest deflection of a motion) that the asymmetry checks compare. The
#: text switches the radii, damping and stiffness at x̃ = -1 and g at x̃ = 0 (equations.md §1);
#: points within `SWITCH_MARGIN` of a switch are left out because the presets blend the switch.
SWITCH_MARGIN = 0.02
XMIN_CLASSES = {
    "outside_backlash": (SWITCH_MARGIN, np.inf),  # never below x̃ = 0: neither switch acts
    "inside_backlash": (-1.0 + SWITCH_MARGIN, -SWITCH_MARGIN),  # crosses x̃ = 0, no coast contact
    "coast_contact": (-np.inf, -1.0 - SWITCH_MARGIN),  # double-sided impact
}


def reference_residuals(branches, ref_system, hb):
    """Per branch: ``(xmin, residual)``, the max-norm HBM residual of the symmetric reference
    model at each point's coefficients. Where the asymmetry does not act, a point of an
    asymmetric branch also solves the reference equations (residual at round-off)."""
    import jax
    import jax.numpy as jnp

    res = jax.jit(jax.vmap(lambda c, w: jnp.max(jnp.abs(hb.residual(ref_system, c, w)))))
    out = []
    for b in branches:
        d = b.to_numpy()
        out.append((d["xmin"], np.asarray(res(jnp.asarray(d["coeffs"]), jnp.asarray(d["omega"])))))
    return out


def residual_by_class(xmin, residual) -> dict:
    """Largest reference residual (None: no point) in each `XMIN_CLASSES` range of x̃min."""
    out = {}
    for k, (lo, hi) in XMIN_CLASSES.items():
        m = (xmin >= lo) & (xmin <= hi)
        out[k] = float(residual[m].max()) if m.any() else None
    return out


def asymmetry_run(out, quick, names, labels, title, study):
    """Branches of an asymmetry family and where the asymmetry changes the solutions.

    A class counts as affected when some asymmetric solution in it misses the symmetric
    equations by more than 1e-4, and unaffected when every one solves them to 1e-6 (the blended
    switch leaves up to 4e-7 just outside `SWITCH_MARGIN`; affected classes miss by > 2e-3).
    """
    branches, facts = bf.family(out, quick, names, labels, title)
    import hypoidjax as hj

    ref = labels.index(next(lab for lab in labels if lab.endswith("= 1.0")))
    rr = reference_residuals(branches, hj.preset(names[ref]), branches[ref].hb)
    worst = dict.fromkeys(XMIN_CLASSES, 0.0)
    for i, (n, (xmin, r)) in enumerate(zip(names, rr)):
        facts[n]["max_reference_residual"] = residual_by_class(xmin, r)
        if i != ref:
            for k, v in facts[n]["max_reference_residual"].items():
                worst[k] = max(worst[k], v or 0.0)
    affected = {k: bool(v > 1e-4) for k, v in worst.items()}
    unaffected = {k: bool(v < 1e-6) for k, v in worst.items()}
    peaks = [facts[n]["peak"] for n in names]
    checks = {
        # The text: "only the double-sided impact range is affected".
        "only_double_sided_range_affected": bool(
            unaffected["outside_backlash"] and unaffected["inside_backlash"] and affected["coast_contact"]
        ),
        "unaffected_outside_backlash": unaffected["outside_backlash"],
        "affected_inside_backlash": affected["inside_backlash"],
        "affected_with_coast_contact": affected["coast_contact"],
        "branches_complete": all(f["result"] == "successful" for f in facts.values()),
        "primary_peak_omega_rises": increasing([p["omega"] for p in peaks]),
    }
    return branches, facts, checks, worst


#: NI sweep-up steps in Ω (quick, full) of the jump studies.
JUMP_STEPS = (0.05, 0.01)
#: Allowed distance between a jump of the text and our nearest class change, beyond half a sweep
#: step (the class change is placed at the midpoint between neighbours).
JUMP_SLACK = 0.025


def text_jump_match(jumps, text) -> dict:
    """For each jump of the text, our nearest class change and its distance in Ω."""
    jumps = np.asarray(jumps, float)
    near = [float(jumps[np.argmin(np.abs(jumps - t))]) if len(jumps) else float("nan") for t in text]
    return dict(nearest=near, distance=[abs(a - t) for a, t in zip(near, text)])


def jumps_study(out, quick, names, text_jumps, study, title):
    """Period-1/2 branches and an NI sweep up per case; class changes against the text's jumps.

    A case with text numbers must show each of them within ``step/2 + JUMP_SLACK`` and chaotic
    (aperiodic) motion; a case the text describes with period-1 and period-2 motion only
    (no numbers given) must show no aperiodic motion.
    """
    import hypoidjax as hj
    from hypoidjax.plotting import branches as bplot

    out = pathlib.Path(out)
    step = JUMP_STEPS[0] if quick else JUMP_STEPS[1]
    tol = 0.5 * step + JUMP_SLACK
    cases, rows, srows, checks = {}, [], [], {}
    fig, ax = bplot.figure(2, len(names), size=(6, 4))
    for k, n in enumerate(names):
        system = hj.preset(n)
        p1 = bf.period1(system, quick)
        p2 = bf.subharmonic_branches(system, p1, quick)
        sweep = bf.sweep_up(system, quick, lo=0.5, step_full=JUMP_STEPS[1], step_quick=JUMP_STEPS[0])
        jumps = sorted(float(x) for x in hj.class_changes(sweep))
        seq = [(float(w), str(r["period"]), r["impact"]) for w, r in zip(np.asarray(sweep.omega), sweep.rows())]
        aperiodic = bool(np.any((np.asarray(sweep.period) == 0) & np.asarray(sweep.ok)))
        cases[n] = dict(
            period1=bf.branch_facts(p1),
            period2=[bf.sub_facts(b) for b in p2],
            jumps=jumps,
            aperiodic_motion=aperiodic,
            classes_up=[c for i, c in enumerate(seq) if i == 0 or c[1:] != seq[i - 1][1:]],
        )
        if text_jumps[n] is None:
            checks[f"{n}: no chaos"] = not aperiodic
        else:
            match = text_jump_match(jumps, text_jumps[n])
            cases[n]["text_match"] = match
            checks[f"{n}: text jumps within {tol:.3g}"] = bool(max(match["distance"]) <= tol)
            checks[f"{n}: chaos"] = aperiodic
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
    write_csv(out / "branches.csv", rows)
    write_csv(out / "sweep_up.csv", srows)
    summary = dict(
        study=study,
        quick=quick,
        jumps={n: cases[n]["jumps"] for n in names},
        text_jumps=text_jumps,
        jump_tolerance=tol,
        checks=checks,
        cases=cases,
    )
    return bf.dump(out, summary)
