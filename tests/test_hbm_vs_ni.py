"""Harmonic balance against numerical integration.

Period 1: at stable HBM points across Ω in [0.2, 2.5], away from folds and stability changes,
the NI steady state started on the HBM orbit keeps period 1 and its RMS agrees within 1 %.
Period 2 and 3: branches started from NI states (Ω = 0.95 and 1.75, chapter 4's examples)
are checked at other stable points of the branch against NI (the branch found by switching at
the period doubling is checked against NI in ``test_subharmonics.py``).
"""

import numpy as np
import pytest

import hypoidjax as hj
from hypoidjax._fourier import state_at
from hypoidjax._solvers.analysis import summarise
from hypoidjax._solvers.integrate import steady_state
from hypoidjax._workflows.subharmonics import branch_from_state


def _ni_check(system, hb, d, idx, nu, n_transient=60, n_record=12):
    """NI from the HBM state at phase 0 of each point `idx`: (HBM rms, NI rms, NI period)."""
    out = []
    for i in idx:
        w = float(d["omega"][i])
        y0 = state_at(hb, d["coeffs"][i], w)
        ss = steady_state(system, w, y0, n_transient=n_transient, n_record=n_record, samples_per_period=64)
        s = summarise(ss.y, 64)
        assert bool(ss.ok)
        out.append((float(d["rms"][i]), float(s.rms), int(s.period)))
    return np.array(out)


def _robust_stable(d, margin):
    """Indices of stable points at least `margin` in Ω from any stability change or fold."""
    w, st, ds = d["omega"], d["stable"], d["domega_ds"]
    events = [w[i] for i in range(1, len(w)) if st[i] != st[i - 1] or np.sign(ds[i]) != np.sign(ds[i - 1])]
    ok = [i for i in range(len(w)) if st[i] and all(abs(w[i] - e) > margin for e in events)]
    return np.asarray(ok, int)


def _spread(idx, w, k):
    """Up to k of the indices, spread evenly in Ω."""
    if len(idx) <= k:
        return idx
    targets = np.linspace(w[idx].min(), w[idx].max(), k)
    return np.unique([idx[np.argmin(np.abs(w[idx] - t))] for t in targets])


@pytest.fixture(scope="module")
def baseline():
    return hj.preset("ch3-baseline")


def test_period1_hbm_matches_ni_within_1_percent(baseline):
    br = hj.continuation(baseline, 0.2, 2.5, harmonics=16, step=0.02, max_step=0.03, max_points=1500)
    d = br.to_numpy()
    idx = _robust_stable(d, 0.04)
    idx = _spread(idx[d["omega"][idx] <= 2.5], d["omega"], 14)
    w = d["omega"][idx]
    assert w.min() < 0.4 and w.max() > 2.2 and len(idx) >= 10  # covers the range
    res = _ni_check(baseline, br.hb, d, idx, 1)
    rel = np.abs(res[:, 0] - res[:, 1]) / res[:, 1]
    assert np.all(res[:, 2] == 1), dict(zip(w, res[:, 2]))
    assert np.max(rel) < 0.01, dict(zip(w, rel))


@pytest.mark.parametrize("omega,nu", [(0.95, 2), (1.75, 3)])
def test_subharmonic_hbm_matches_ni(baseline, omega, nu):
    ss = steady_state(baseline, omega, n_transient=300, n_record=12, samples_per_period=128)
    assert int(summarise(ss.y, 128).period) == nu  # the text's period-2 / period-3 motions
    sb = branch_from_state(baseline, omega, ss.y, 128, nu, 0.2, 2.5, harmonics=8 * nu, max_points=1500)
    assert sb is not None
    d = sb.to_numpy()
    i0 = int(np.argmin(np.abs(d["omega"] - omega)))
    assert d["stable"][i0]
    # The HBM solution through the NI state reproduces it, and so does NI at other stable points.
    assert abs(d["rms"][i0] - float(summarise(ss.y, 128).rms)) < 0.01 * d["rms"][i0]
    idx = _spread(_robust_stable(d, 0.03), d["omega"], 4)
    assert len(idx) >= 2
    res = _ni_check(baseline, sb.up.hb, d, idx, nu)
    rel = np.abs(res[:, 0] - res[:, 1]) / res[:, 1]
    assert np.all(res[:, 2] == nu), dict(zip(d["omega"][idx], res[:, 2]))
    assert np.max(rel) < 0.01, dict(zip(d["omega"][idx], rel))
