"""Figs 4.12-4.13: existence ranges of sub-harmonic (unstable period 1) and chaotic (unstable period 2
and 3) motion over T̃p ∈ [0.1, 0.5] and |ẽ3| ∈ [0.1, 0.5], checked against a coarse NI sweep.

Text: both ranges shrink as the load grows or the TE falls; the chaos range splits into more than
one interval at high TE / light load.
"""

import pathlib

import numpy as np

from hypoidjax.io import write_csv

from . import _common as bf


NAME = "ch4-existence"
DESCRIPTION = "Figs 4.12-4.13: existence ranges of sub-harmonic and chaotic motion over load and TE"


def total(ranges):
    return float(sum(b - a for a, b in ranges))


def run(out: pathlib.Path, quick: bool = False) -> dict:
    import hypoidjax as hj
    from hypoidjax.plotting import branches as bplot
    from hypoidjax.presets import baseline_pair

    out = pathlib.Path(out)
    values = [0.1, 0.5] if quick else [0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5]
    fam = {"load": [baseline_pair(Tp=v) for v in values], "te": [baseline_pair(e_sin=-v) for v in values]}
    s = bf.settings(quick)
    kw = dict(
        harmonics=s["harmonics"],
        continuation_kw={k: v for k, v in s.items() if k != "harmonics"},
        ni_omegas=hj.frequency_grid(0.3, 2.4, 0.3 if quick else 0.05, "up"),
        ni_kw=bf.ni_settings(quick),
        period3=not quick,
    )
    summary = dict(study="ch4-existence", quick=quick, values=values)
    fig, ax = bplot.figure(2, 2)
    rows = []
    for k, (name, systems) in enumerate(fam.items()):
        maps = hj.existence_map(systems, **kw)
        sub = [m["subharmonic_ranges"] for m in maps]
        chaos = [m["chaos_ranges"] for m in maps]
        label = "T̃p" if name == "load" else "|ẽ3|"
        bplot.ranges_axes(ax[k, 0], values, sub, "C0", label)
        bplot.ranges_axes(ax[k, 1], values, chaos, "C3", label)
        ax[k, 0].set_title(f"sub-harmonic (unstable period 1) vs {label}")
        ax[k, 1].set_title(f"chaos (unstable period 2, 3) vs {label}")
        for m, v in zip(maps, values):
            ni = m["ni"]
            for w, p, ok in zip(np.asarray(ni.omega), np.asarray(ni.period), np.asarray(ni.ok)):
                ax[k, 0 if p != 0 else 1].plot([w], [v], "k.", ms=2) if (ok and p != 1) else None
                rows.append(dict(family=name, value=v, omega=float(w), period=int(p), ok=bool(ok)))
        widths_sub, widths_chaos = [total(r) for r in sub], [total(r) for r in chaos]
        summary[name] = dict(
            subharmonic_ranges=[[list(x) for x in r] for r in sub],
            chaos_ranges=[[list(x) for x in r] for r in chaos],
            subharmonic_width=widths_sub,
            chaos_width=widths_chaos,
            n_period2_branches=[len(m["period2"]) for m in maps],
            n_period3_branches=[len(m["period3"]) for m in maps],
            ni_check=[m["ni_check"] for m in maps],
        )
    bplot.save(fig, out / "fig4_12_13.png")
    write_csv(out / "ni_classes.csv", rows)
    w = lambda n, key: summary[n][key]
    summary["checks"] = {
        # Text: ranges shrink as the load rises (4.12) and grow with the TE (4.13).
        "subharmonic_shrinks_with_load": w("load", "subharmonic_width")[0] > w("load", "subharmonic_width")[-1],
        "subharmonic_grows_with_te": w("te", "subharmonic_width")[-1] > w("te", "subharmonic_width")[0],
        "chaos_shrinks_with_load": w("load", "chaos_width")[0] >= w("load", "chaos_width")[-1],
        "chaos_grows_with_te": w("te", "chaos_width")[-1] >= w("te", "chaos_width")[0],
    }
    return bf.dump(out, summary)
