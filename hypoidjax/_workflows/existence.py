"""Existence maps of sub-harmonic and chaotic motion (section 4.3.4, Figs 4.12-4.13).

The text's criterion: where the period-1 HBM solution is unstable, sub-harmonic motion may
exist; where the period-2 and period-3 solutions are unstable, chaos may exist. For each
parameter value:

1. the period-1 branch is continued over the range (one compiled continuation serves every
   value when the models share their structure, as the presets do);
2. its period-doubling / Neimark-Sacker unstable Ω ranges ([`hypoidjax.unstable_ranges`][],
   saddle-type middle branches of folds excluded) are the **sub-harmonic ranges**;
3. period-2 branches are started by switching at its period doublings
   ([`hypoidjax.switch_at_period_doubling`][]); period-3 branches from NI states of a coarse
   frequency sweep up that are period 3 ([`hypoidjax.branch_from_state`][]);
4. the union of their unstable ranges is the **chaos range**;
5. the coarse NI sweep's classes check the map: the fraction of sub-harmonic or aperiodic NI
   points inside the predicted ranges.
"""

import numpy as np

from .._solvers.analysis import APERIODIC
from .._solvers.continuation import continuation
from .._solvers.integrate import IntegrationOptions, resolve_options, steady_state
from .._system import AbstractSystem
from .subharmonics import branch_from_state, period_doubling_points, switch_at_period_doubling, unstable_ranges
from .sweeps import sequential_sweep


__all__ = ["existence_map", "existence_point", "in_ranges", "merge_ranges", "period2_branches"]


def merge_ranges(ranges) -> list[tuple[float, float]]:
    """Union of Ω intervals, sorted."""
    out: list[list[float]] = []
    for a, b in sorted(ranges):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(float(a), float(b)) for a, b in out]


def in_ranges(omega, ranges, pad: float = 0.0):
    """Boolean mask: Ω inside any of the intervals (widened by `pad`)."""
    omega = np.asarray(omega, float)
    m = np.zeros(omega.shape, bool)
    for a, b in ranges:
        m |= (omega >= a - pad) & (omega <= b + pad)
    return m


def _covered(w, branches):
    return any(b is not None and b.omega_range()[0] - 1e-3 <= w <= b.omega_range()[1] + 1e-3 for b in branches)


def period2_branches(system: AbstractSystem, p1, omega_min: float, omega_max: float, **continuation_kw) -> list:
    """Period-2 branches switched at every period doubling of `p1` not already on a found branch."""
    out = []
    for idx, w in period_doubling_points(p1):
        if _covered(w, out):
            continue
        b = switch_at_period_doubling(system, p1, idx, omega_min, omega_max, **continuation_kw)
        if b is not None and len(b):
            out.append(b)
    return out


def existence_point(
    system: AbstractSystem,
    omega_min: float = 0.2,
    omega_max: float = 2.5,
    *,
    harmonics: int = 16,
    ni_omegas=None,
    ni_options: IntegrationOptions | None = None,
    ni_kw: dict | None = None,
    continuation_kw: dict | None = None,
    period3: bool = True,
) -> dict:
    """Sub-harmonic and chaos ranges of one system, with the branches and the NI check.

    `ni_omegas`: the coarse sweep-up grid of the NI check (none: no check, no period-3
    branches); `ni_options`: its [`hypoidjax.IntegrationOptions`][] (default 150 transient
    and 24 recorded periods, 64 samples each, Dopri8 at ``rtol = atol = 1e-9``), with
    `ni_kw` overriding single fields; `period3`: start period-3 branches from its period-3
    states (re-integrated over 6 periods at 128 samples from the sweep's end state).
    """
    ckw = dict(step=0.02, max_points=1500) | (continuation_kw or {})
    p1 = continuation(system, omega_min, omega_max, harmonics=harmonics, **ckw)
    d1 = p1.to_numpy()
    sub = unstable_ranges(d1["omega"], d1["stable"], d1["multipliers"])
    p2 = period2_branches(system, p1, omega_min, omega_max, **ckw)
    out = dict(period1=p1, period2=p2, period3=[], subharmonic_ranges=sub)
    ni = None
    if ni_omegas is not None:
        defaults = dict(n_transient=150, n_record=24, samples_per_period=64, rtol=1e-9, atol=1e-9)
        opts = resolve_options("existence_point", ni_options, dict(ni_kw or {}), **defaults)
        ni = sequential_sweep(system, np.asarray(ni_omegas, float), options=opts)
        record = opts.replace(n_transient=10, n_record=6, samples_per_period=128)
        per = np.asarray(ni.period)
        for i in np.nonzero(per == 3)[0] if period3 else []:
            w = float(ni.omega[i])
            if _covered(w, out["period3"]):
                continue
            ss = steady_state(system, w, ni.y_final[i], record)
            b = branch_from_state(system, w, ss, None, 3, omega_min, omega_max, harmonics=3 * harmonics, **ckw)
            if b is not None and len(b):
                out["period3"].append(b)
    chaos = merge_ranges([r for b in out["period2"] + out["period3"] for r in b.unstable_ranges()])
    out["chaos_ranges"] = chaos
    out["ni"] = ni
    if ni is not None:
        om, per = np.asarray(ni.omega), np.asarray(ni.period)
        ok = np.asarray(ni.ok)
        subh = ok & (per != 1)
        chaotic = ok & (per == APERIODIC)
        pad = float(np.max(np.abs(np.diff(om)))) if len(om) > 1 else 0.0
        out["ni_check"] = dict(
            n_points=int(ok.sum()),
            n_not_period1=int(subh.sum()),
            not_period1_inside_subharmonic_ranges=int((subh & in_ranges(om, sub, pad)).sum()),
            n_aperiodic=int(chaotic.sum()),
            aperiodic_inside_chaos_ranges=int((chaotic & in_ranges(om, chaos, pad)).sum()),
        )
    return out


def existence_map(systems, omega_min: float = 0.2, omega_max: float = 2.5, **kw) -> list[dict]:
    """[`existence_point`][] for each system of a parameter family (e.g. T̃p or |ẽ3| values)."""
    return [existence_point(s, omega_min, omega_max, **kw) for s in systems]
