"""Sub-harmonic branches: coefficient maps, branch switching at period doubling, starts from NI states."""

import jax.numpy as jnp
import numpy as np
import pytest

import hypoidjax as hj
from hypoidjax._fourier import basis
from hypoidjax._workflows.subharmonics import (
    _shifted_copies,
    doubling_eigenfunction,
    embed_coeffs,
    period_doubling_points,
    subharmonic_content,
    switch_at_period_doubling,
    unstable_ranges,
)


R = 8  # quick discretisation: harmonics of Ω for period 1, 2R of Ω/2 for period 2


@pytest.fixture(scope="module")
def baseline():
    return hj.preset("ch3-baseline")


@pytest.fixture(scope="module")
def period1(baseline):
    return hj.continuation(baseline, 0.2, 2.5, harmonics=R, step=0.02, max_points=1500)


@pytest.fixture(scope="module")
def period2(baseline, period1):
    idx = [i for i, w in period_doubling_points(period1) if 0.6 < w < 0.7]
    assert idx, period_doubling_points(period1)
    return switch_at_period_doubling(baseline, period1, idx[0], 0.2, 2.5, max_points=1500)


def test_embed_is_a_period2_root_without_subharmonic_content(baseline, period1):
    i = 60
    c1, w = np.asarray(period1.coeffs[i]), float(period1.omega[i])
    c2 = embed_coeffs(c1, 1, 2, 2 * R)
    hb1, hb2 = hj.HarmonicBalance(R), hj.HarmonicBalance(2 * R, None, 2)
    # The same signal: q(t) from both layouts at the same instants.
    t = np.linspace(0, 4 * np.pi / w, 37)
    q1 = basis(w * t, R) @ c1
    q2 = basis(w * t / 2, 2 * R) @ c2
    np.testing.assert_allclose(q1, q2, atol=1e-12)
    assert subharmonic_content(c2, 2) < 1e-12
    r1 = np.max(np.abs(hb1.residual(baseline, jnp.asarray(c1), w)))
    r2 = np.max(np.abs(hb2.residual(baseline, jnp.asarray(c2), w)))
    assert r2 < 1e-6 and r1 < 1e-6
    with pytest.raises(ValueError, match="multiple"):
        embed_coeffs(c1, 2, 3, R)


def test_shifted_copies_are_time_shifts():
    rng = np.random.default_rng(0)
    nu, r = 3, 5
    c = rng.normal(size=(2 * r + 1, 1))
    theta = np.linspace(0, 2 * np.pi, 50)  # phase of Ω/ν; one excitation period is 2π/ν
    for k, ck in enumerate(_shifted_copies(c, nu)):
        np.testing.assert_allclose(basis(theta, r) @ ck, basis(theta + 2 * np.pi * k / nu, r) @ c, atol=1e-12)


def test_unstable_ranges_merge_and_skip_saddles():
    w = np.array([1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6])
    stable = np.array([1, 0, 0, 1, 0, 1, 1], bool)
    mu = np.array([[0.5], [-1.2], [-1.3], [0.5], [1.5], [0.5], [0.5]], complex)
    assert unstable_ranges(w, stable, mu) == [pytest.approx((1.05, 1.25))]
    both = unstable_ranges(w, stable, mu, saddles=True)
    assert both == [pytest.approx((1.05, 1.25)), pytest.approx((1.35, 1.45))]


def test_doubling_eigenfunction_is_antiperiodic_critical_mode(baseline, period1):
    """Just past the doubling the critical multiplier is real and below -1; its mode has only
    odd harmonics of Ω/2 (p(t+T) = -p(t))."""
    idx = [i for i, w in period_doubling_points(period1) if 0.6 < w < 0.7][0]
    j = idx if not bool(period1.stable[idx]) else idx - 1
    p, mu = doubling_eigenfunction(baseline, period1.hb, period1.coeffs[j], float(period1.omega[j]), 2 * R)
    assert mu.real < -1.0 and abs(mu.imag) < 1e-8
    assert subharmonic_content(p, 2) > 0.999


def test_switching_gives_period2_branch_born_at_the_doubling(baseline, period1, period2):
    assert period2 is not None
    d = period2.to_numpy()
    assert len(d["omega"]) > 20
    assert np.all(d["content"] >= period2.min_content)
    pd = [w for _, w in period_doubling_points(period1)]
    lo, hi = period2.omega_range()
    # The branch ends where the period-1 branch doubles: at its two doubling points (at the
    # upper one only to 0.1: with R = 8 the period-1 doubling point is not converged in R).
    assert min(abs(lo - w) for w in pd) < 0.03, (lo, pd)
    assert min(abs(hi - w) for w in pd) < 0.1, (hi, pd)
    # Every point solves the period-2 HBM equations.
    hb = period2.up.hb
    k = len(d["omega"]) // 2
    res = hb.residual(baseline, jnp.asarray(d["coeffs"][k]), d["omega"][k])
    assert float(jnp.max(jnp.abs(res))) < 1e-6
    # Near the doubling the period-2 solution approaches the period-1 one (content → 0).
    assert d["content"][0] < 0.5 * np.max(d["content"])
    # Stable somewhere (the chapter 4 period-2 motion at Ω = 0.95) and unstable somewhere.
    assert d["stable"].any() and (~d["stable"]).any()
    assert period2.unstable_ranges()


def test_switching_refuses_non_doubling_index(baseline, period1):
    with pytest.raises(ValueError, match="period-doubling"):
        switch_at_period_doubling(baseline, period1, 3, 0.2, 2.5)


def test_switched_branch_stable_points_match_ni(baseline, period1, period2):
    from test_hbm_vs_ni import _ni_check, _robust_stable, _spread

    d = period2.to_numpy()
    # The stable windows of the period-2 branch are narrow (0.949-0.990, 1.250-1.350 and
    # 1.747-1.805 at R = 8 with the switch-splitting Floquet), so keep 0.015 from their ends.
    # Near the period doublings of the period-1 branch, where the period-2 branch is born, a
    # multiplier is close to -1: the period-2 content vanishes and NI settles too slowly for
    # its period to be detected, so keep 0.03 from them too.
    stable = _robust_stable(d, 0.015)
    pd = np.array([p.omega for p in period1.bifurcations("period-doubling")])
    far = np.min(np.abs(d["omega"][stable][:, None] - pd[None, :]), axis=1) > 0.03
    stable = stable[far & (subharmonic_content(d["coeffs"][stable], 2) > 0.05)]
    pts = _spread(stable, d["omega"], 3)
    assert len(pts) >= 2
    res = _ni_check(baseline, period2.up.hb, d, pts, 2)
    assert np.all(res[:, 2] == 2), res
    assert np.max(np.abs(res[:, 0] - res[:, 1]) / res[:, 1]) < 0.01, res
