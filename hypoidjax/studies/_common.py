"""Shared pieces of the chapter 3-4 studies (not a study itself: the name starts with '_')."""

import pathlib

import numpy as np

import hypoidjax as hj
from hypoidjax.io import write_csv, write_json
from hypoidjax.plotting import branches as bplot


def settings(quick: bool) -> dict:
    """Discretisation of the studies: R = 8 quick, 16 full (converged at R = 16, README)."""
    return dict(
        harmonics=8 if quick else 16,
        step=0.02,
        max_step=0.05 if quick else 0.03,
        max_points=1500,
        max_turn_deg=60.0,
        min_step=1e-8,
    )


def period1(system, quick: bool, omega_min=0.2, omega_max=2.5):
    return hj.continuation(system, omega_min, omega_max, **settings(quick))


def branch_facts(branch) -> dict:
    """Numbers of a period-1 branch: folds, located peak, impact ranges, instability ranges.

    `unstable_doubling`: the Ω ranges unstable by period doubling or a Neimark-Sacker pair (the
    sub-harmonic and quasi-periodic instabilities; saddles between folds excluded).
    """
    d = branch.to_numpy()
    peak = branch.peak()
    unstable = sorted(branch.unstable_ranges("period-doubling") + branch.unstable_ranges("neimark-sacker"))
    double = d["xmin"] < -1.0
    single = (d["xmin"] <= 1.0) & ~double
    rng = lambda m: [float(d["omega"][m].min()), float(d["omega"][m].max())] if m.any() else None
    return dict(
        # Back-and-forth fold pairs closer than 0.005 in Ω are corrector jitter at the sharp tip of
        # the double-sided impact peak, not physical folds.
        turning_points=[round(w, 5) for w in branch.turning_points(merge_tol=0.005)],
        turning_points_raw=[round(w, 5) for w in branch.turning_points(merge_tol=0.0)],
        peak=dict(omega=float(peak.omega), rms=float(peak.rms)),
        n_points=int(len(d["omega"])),
        result=branch.result_message(),
        single_sided_omega=rng(single),
        double_sided_omega=rng(double),
        double_sided_all_stable=bool(d["stable"][double].all()) if double.any() else None,
        unstable_doubling=[list(r) for r in unstable],
        bifurcations=[(p.kind, round(float(p.omega), 5)) for p in branch.bifurcations()],
    )


def peak_near(d, lo, hi) -> float:
    """Largest RMS of a branch with Ω in [lo, hi] (super-harmonic peaks)."""
    m = (d["omega"] >= lo) & (d["omega"] <= hi)
    return float(d["rms"][m].max()) if m.any() else float("nan")


def write_table(path, columns: list[str], rows):
    """CSV of `rows` given as sequences in the order of `columns` (atomic, `hypoidjax.io.write_csv`)."""
    return write_csv(path, (dict(zip(columns, r)) for r in rows), columns=columns)


def branch_rows(name, branch):
    d = branch.to_numpy() if hasattr(branch, "to_numpy") else branch
    return [
        dict(case=name, omega=float(w), rms=float(r), mean=float(m), xmax=float(a), xmin=float(b), stable=int(s))
        for w, r, m, a, b, s in zip(d["omega"], d["rms"], d["mean"], d["xmax"], d["xmin"], d["stable"])
    ]


def family(out: pathlib.Path, quick: bool, names: list[str], labels: list[str], title: str, zoom=(0.6, 1.1)):
    """Period-1 branches of several presets: figure (a) full range, (b) primary resonance; CSV; facts."""
    out = pathlib.Path(out)
    branches = [period1(hj.preset(n), quick) for n in names]
    fig, ax = bplot.figure(1, 2)
    bplot.branch_axes(ax[0, 0], branches, labels=labels)
    bplot.branch_axes(ax[0, 1], branches, labels=labels)
    ax[0, 1].set_xlim(*zoom)
    ax[0, 0].set_title(title)
    ax[0, 1].set_title("primary resonance")
    bplot.save(fig, out / "frf.png")
    rows = [r for n, b in zip(names, branches) for r in branch_rows(n, b)]
    write_csv(out / "branches.csv", rows)
    facts = {n: branch_facts(b) for n, b in zip(names, branches)}
    return branches, facts


def dump(out, summary: dict) -> dict:
    """Write `summary` to ``out/summary.json`` and return it."""
    write_json(pathlib.Path(out) / "summary.json", summary)
    return summary


def ni_settings(quick: bool) -> dict:
    """NI per point: transient and recorded excitation periods."""
    return dict(
        n_transient=60 if quick else 300,
        n_record=12 if quick else 48,
        samples_per_period=64,
        rtol=1e-8 if quick else 1e-9,
        atol=1e-8 if quick else 1e-9,
    )


def sweep_up(system, quick: bool, lo=0.2, hi=2.5, step_full=0.01, step_quick=0.1):
    grid = hj.frequency_grid(lo, hi, step_quick if quick else step_full, "up")
    return hj.sequential_sweep(system, grid, **ni_settings(quick))


def subharmonic_branches(system, p1, quick, lo=0.2, hi=2.5):
    """Period-2 branches by switching at every doubling of `p1` not already covered."""
    kw = {k: v for k, v in settings(quick).items() if k != "harmonics"}
    return hj.period2_branches(system, p1, lo, hi, **kw)


def sub_facts(b) -> dict:
    d = b.to_numpy()
    i = int(np.argmax(d["rms"]))
    return dict(
        omega_range=list(b.omega_range()),
        peak=dict(omega=float(d["omega"][i]), rms=float(d["rms"][i])),
        unstable_ranges=[list(r) for r in b.unstable_ranges()],
        stable_ranges=stable_ranges(d),
        bifurcations=b.bifurcations()[:40],
    )


def stable_ranges(d):
    """Ω intervals of runs of stable points."""
    out, st, w = [], d["stable"], d["omega"]
    i = 0
    while i < len(w):
        if st[i]:
            j = i
            while j + 1 < len(w) and st[j + 1]:
                j += 1
            out.append([float(min(w[i : j + 1])), float(max(w[i : j + 1]))])
            i = j + 1
        else:
            i += 1
    return out
