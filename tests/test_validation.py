"""Bad input is refused with the field, the value and what was expected; failures are reported."""

import numpy as np
import pytest

import hypoidjax as hj
from hypoidjax.io.config import model_from_dict
from hypoidjax.presets import baseline_pair


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(zeta=-0.1), "zeta"),
        (dict(zeta=float("nan")), "zeta"),
        (dict(eta=0.0), "eta"),
        (dict(eta=-1.0), "eta"),
        (dict(Tp=float("inf")), "Tp"),
        (dict(rk=0.0), "rk"),
        (dict(rp=-1.0), "rp"),
    ],
)
def test_model_refuses_bad_values(kw, field):
    with pytest.raises(ValueError, match=rf"TorsionalGearPair\({field}=\.\.\.\)` got .*expected"):
        baseline_pair(**kw)


def test_fourier_series_refuses_non_finite_and_even_length():
    with pytest.raises(ValueError, match="FourierSeries"):
        hj.FourierSeries([1.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="odd length"):
        hj.FourierSeries([1.0, 0.1])


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(Ip=0.0), "Ip"),
        (dict(Ig=-0.08), "Ig"),
        (dict(backlash=0.0), "backlash"),
        (dict(backlash=-1e-6), "backlash"),
        (dict(c_d=-5.0), "c_d"),
    ],
)
def test_physical_constructor_refuses_bad_values(kw, field):
    base = dict(Ip=0.03, Ig=0.08, lam_pd=0.026, lam_gd=0.1119, k_d=1.2e8, c_d=300.0, Tp=0.5, backlash=20e-6)
    with pytest.raises(ValueError, match=rf"\({field}"):
        hj.TorsionalGearPair.from_physical(**{**base, **kw})


def test_harmonic_balance_refusals():
    with pytest.raises(ValueError, match=r"n_harmonics=\.\.\.\)` got 0; expected an integer >= 1"):
        hj.HarmonicBalance(0)
    with pytest.raises(ValueError, match=r"n_samples=\.\.\.\)` got 16; expected an integer > 2 R = 16"):
        hj.HarmonicBalance(8, 16)
    with pytest.raises(ValueError, match=r"subharmonic=\.\.\.\)` got 0"):
        hj.HarmonicBalance(4, 64, 0)
    with pytest.raises(ValueError, match="n_harmonics"):
        hj.HarmonicBalance(2.5)


@pytest.mark.parametrize("lo, hi", [(1.0, 1.0), (2.0, 1.0), (0.0, 1.0), (-1.0, 1.0), (0.2, float("nan"))])
def test_continuation_refuses_bad_ranges(lo, hi):
    with pytest.raises(ValueError, match="omega_min"):
        hj.continuation(hj.Duffing(), lo, hi, harmonics=1)


def test_unknown_preset_lists_known_names():
    with pytest.raises(ValueError, match="unknown preset 'ch9'.*ch3-baseline.*ch4-load-0.3"):
        hj.preset("ch9")


@pytest.mark.parametrize(
    "cfg, key",
    [
        ({"model": {"Tq": 1.0}}, "model.Tq"),
        ({"model": {"te": [0.0, 1.0]}}, "model.te"),
        ({"model": {"zeta": "big"}}, "model.zeta"),
        ({"preset": "nope"}, "preset"),
        ({"solverr": {}}, "solverr"),
        ({"physical": {"Ip": 1.0}, "preset": "ch3-baseline"}, "physical"),
    ],
)
def test_config_refusals_name_the_key_path(cfg, key):
    with pytest.raises(ValueError, match=rf"config key '{key}'"):
        model_from_dict(cfg)


def test_failed_corrector_ends_branch_with_code_and_keeps_points():
    # One Newton step and a minimum step equal to the start step: the corrector cannot
    # follow the Duffing fold, so the branch must end with a failure code, not fake points.
    b = hj.continuation(
        hj.Duffing(), 0.5, 2.0, harmonics=1, samples=16, newton_steps=1, step=0.05, min_step=0.05, max_step=0.05
    )
    assert b.result == hj.RESULTS.continuation_step_too_small
    n = len(b)
    assert n >= 1 and bool(b.converged[:n].all()) and not bool(b.valid[n:].any())
    hb = b.hb
    for i in range(n):
        assert float(np.max(np.abs(hb.residual(hj.Duffing(), b.coeffs[i], b.omega[i])))) < 1e-8


def test_start_failure_is_reported_with_no_points():
    # A start guess with NaNs cannot converge: no point may be reported.
    start = np.full((3, 1), np.nan)
    b = hj.continuation(hj.Duffing(), 0.5, 2.0, harmonics=1, samples=16, start=start)
    assert b.result == hj.RESULTS.start_failed
    assert len(b) == 0 and not bool(b.valid.any())


@pytest.mark.parametrize(
    "cfg, key",
    [({"model": {"zeta": -0.5}}, "model.zeta"), ({"model": {"k_d": [0.0, 0.1, 0.0]}}, "model.k_d")],
)
def test_config_value_refused_by_the_model_names_the_key_path(cfg, key):
    with pytest.raises(ValueError, match=rf"config key '{key}': .*got .*expected"):
        model_from_dict(cfg)


@pytest.mark.parametrize("omega", [-1.0, 0.0, float("nan"), float("inf")])
@pytest.mark.parametrize(
    "call, where",
    [
        (lambda s, w: hj.solve_hbm(s, w, hj.HarmonicBalance(2)), "solve_hbm"),
        (lambda s, w: hj.steady_state(s, w, n_transient=1, n_record=1), "steady_state"),
        (lambda s, w: hj.lyapunov_exponent(s, w, n_periods=1), "lyapunov_exponent"),
        (lambda s, w: hj.floquet(s, hj.HarmonicBalance(2), np.zeros((5, 1)), w), "floquet"),
    ],
)
def test_solvers_refuse_a_frequency_that_is_not_positive(baseline_pair, call, where, omega):
    # Before the check, solve_hbm at Ω = -1 reported a converged point (of the time-reversed,
    # anti-damped problem) and steady_state / floquet ran without a word.
    with pytest.raises(ValueError, match=rf"`{where}\(omega=\.\.\.\)` got .*expected a finite frequency > 0"):
        call(baseline_pair, omega)


def test_sweeps_name_the_first_bad_frequency(baseline_pair):
    grid = np.array([0.5, 0.6, -0.7, 0.8])
    entry = r"got -0.7 \(entry \[2\] of shape \(4,\)\)"
    with pytest.raises(ValueError, match=r"`sequential_sweep\(omegas=\.\.\.\)` " + entry):
        hj.sequential_sweep(baseline_pair, grid)
    with pytest.raises(ValueError, match=r"`bifurcation_diagram\(omegas=\.\.\.\)` got -0.7 \(entry \[2\]"):
        hj.bifurcation_diagram(baseline_pair, grid, np.zeros((1, 2)))
    with pytest.raises(ValueError, match=r"bifurcation_diagram\(omegas=\.\.\.\)` got shape \(\)"):
        hj.bifurcation_diagram(baseline_pair, 0.5, np.zeros((1, 2)))


def test_a_traced_frequency_is_not_checked_on_the_host(baseline_pair):
    # Under vmap the check steps aside (a runtime check would be a host callback, which keeps
    # the program out of the program store); positive frequencies solve as before.
    hb = hj.HarmonicBalance(2)
    import jax

    sols = jax.vmap(lambda w: hj.solve_hbm(baseline_pair, w, hb))(np.array([1.5, 2.0]))
    assert np.all(np.asarray(sols.converged))


def test_branch_accessors_refuse_bad_kinds_and_indices(baseline_branch_r8):
    b = baseline_branch_r8
    n = len(b)
    for call in (b.bifurcations, b.unstable_ranges):
        with pytest.raises(ValueError, match=r"\(kind=\.\.\.\)` got 'hopf'; expected None or one of \['fold'"):
            call("hopf")
    assert [p.kind for p in b.bifurcations("period-doubling")] == ["period-doubling"] * 4
    for i in (n, -n - 1, 1.5, True):
        with pytest.raises(IndexError, match=rf"`Branch.time_series\(i=\.\.\.\)` got .*-{n} <= i < {n}"):
            b.time_series(i)
    t, q = b.time_series(-1, n_time=8)
    t_last, q_last = b.time_series(n - 1, n_time=8)
    assert q.shape == (8, 1) and np.array_equal(q, q_last) and np.array_equal(t, t_last)
    assert np.array_equal(b.time_series(np.int64(3), n_time=8)[1], b.time_series(3, n_time=8)[1])
    with pytest.raises(ValueError, match=r"n_time=\.\.\.\)` got 0"):
        b.time_series(0, n_time=0)


def test_dof_past_the_system_is_refused_not_clamped(baseline_pair):
    # JAX clamps an index past the end: response(dof=3) of the 1-DOF pair returned DOF 0's RMS.
    hb = hj.HarmonicBalance(2)
    x = np.zeros((5, 1))
    with pytest.raises(ValueError, match=r"`response\(dof=3\)`: expected 0 <= dof < ndof = 1"):
        hj.response(baseline_pair, hb, x, 1.5, "rms", dof=3)
    with pytest.raises(ValueError, match=r"`signal_samples\(dof=1\)`"):
        hj.response(baseline_pair, hb, x, 1.5, "max", dof=1)
    with pytest.raises(ValueError, match=r"`signal_statistics\(dof=-1\)`"):
        hj.signal_statistics(hb, x, dof=-1)
    with pytest.raises(ValueError, match=r"`continuation\(dof=2\)`"):
        hj.continuation(baseline_pair, 0.2, 2.5, harmonics=2, dof=2)
