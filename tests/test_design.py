"""optax design: bounded parameters, penalties, failed solves, and the grid-search reference."""

import jax.numpy as jnp
import numpy as np
import optax
import pytest

import hypoidjax as hj
from hypoidjax._workflows import design as D
from hypoidjax._workflows.sensitivity import response, solve_periodic


HB = hj.HarmonicBalance(3)


def _rms_at(omega):
    def fn(s, start):
        sol = solve_periodic(s, omega, HB, start)
        return response(s, HB, sol.coeffs, sol.omega, "rms"), (sol.converged, sol.coeffs)

    return D.differentiable_objective(fn)


def test_bounds_round_trip():
    lo, hi = jnp.asarray([0.1, -2.0]), jnp.asarray([0.5, 3.0])
    p = jnp.asarray([0.2, 2.5])
    np.testing.assert_allclose(D.from_unconstrained(D.to_unconstrained(p, lo, hi), lo, hi), p, rtol=1e-13)
    z = jnp.asarray([-50.0, 50.0])  # far outside: still inside the box
    q = D.from_unconstrained(z, lo, hi)
    assert bool(jnp.all((q >= lo) & (q <= hi)))


def _duffing_design(**kwargs):
    """Minimise the Duffing RMS at Ω = 1.1 plus a damping cost (an interior optimum in c), and
    the same objective on a 50-point grid over the bounds."""
    system = hj.Duffing(c=0.3)
    start = hj.solve_hbm(system, 1.1, HB).coeffs
    obj = _rms_at(1.1)
    pen = lambda p: 2.0 * p[0]
    res = D.optimise_design(
        obj, system, lambda s: s.c, [0.02], [1.0], start=start, penalty=pen, steps=40, names=["c"], **kwargs
    )
    grid = D.grid_search(obj, system, lambda s: s.c, np.linspace(0.02, 1.0, 50)[:, None], start=start, penalty=pen)
    return res, grid


@pytest.fixture(scope="module")
def damping_design():
    """The damping design by optax (Adam with a decaying step) in the logistic coordinates."""
    return _duffing_design(gtol=1e-4, optimiser=optax.adam(optax.exponential_decay(0.3, 8, 0.5)))


def test_design_beats_grid_with_fewer_solves(damping_design):
    res, grid = damping_design
    assert res.value <= grid["best_value"] + 1e-9
    assert res.value < res.initial_value
    assert res.n_evaluations < grid["n_evaluations"]
    # The optimum is interior (the cost and the response balance), not at a bound.
    assert 0.03 < float(res.params[0]) < 0.95


def test_failed_evaluations_recorded_never_used():
    system = hj.Duffing(c=0.3)
    good = _rms_at(1.1)
    start = hj.solve_hbm(system, 1.1, HB).coeffs

    def flaky(s, st):
        ev = good(s, st)
        if float(s.c) > 0.35:  # pretend the solver fails above c = 0.35
            return D.Evaluation(float("nan"), None, False, st, {})
        return ev

    res = D.optimise_design(
        flaky,
        system,
        lambda s: s.c,
        [0.02],
        [1.0],
        start=start,
        steps=12,
        penalty=lambda p: 0.0 * p[0],
        optimiser=optax.sgd(5.0),
    )
    fails = [h for h in res.history if not h["ok"]]
    assert fails, "more damping lowers the RMS: the optimiser must walk into the failing region"
    assert all(np.isnan(h["objective"]) for h in fails)
    assert float(res.params[0]) <= 0.35
    assert all(h["step_scale"] < 1.0 for h in res.history[res.history.index(fails[0]) + 1 :])


def test_bad_bounds_refused():
    with pytest.raises(ValueError, match="strictly inside"):
        D.optimise_design(_rms_at(1.1), hj.Duffing(c=0.3), lambda s: s.c, [0.5], [1.0])


@pytest.fixture(scope="module")
def line_search_design():
    """The damping design by the default projected line search (no step size to tune)."""
    return _duffing_design()


def test_line_search_descends_and_beats_grid(line_search_design):
    res, grid = line_search_design
    accepted = [h["objective"] for h in res.history if h["accepted"]]
    # Only steps that lower the objective are taken.
    assert all(b < a for a, b in zip(accepted, accepted[1:]))
    assert res.value == accepted[-1]
    assert res.value <= grid["best_value"] + 1e-9
    assert res.n_evaluations < grid["n_evaluations"]
    assert res.message.startswith("converged")


def test_line_search_reaches_bound_exactly():
    """A response decreasing in c all the way to the upper bound: the projected step lands on it."""
    system = hj.Duffing(c=0.3)
    start = hj.solve_hbm(system, 1.1, HB).coeffs
    res = D.optimise_design(_rms_at(1.1), system, lambda s: s.c, [0.02], [0.6], start=start, steps=20)
    assert float(res.params[0]) == pytest.approx(0.6, abs=1e-12)
    assert res.message.startswith("converged")


@pytest.mark.slow
def test_design_damping_quick_beats_grid(tmp_path):
    """The study's design against its own grid search over the same bounds (about 40 s)."""
    from hypoidjax.studies import run_study

    s = run_study("design-damping", tmp_path / "dd", quick=True)
    assert s["optimiser_failed_evaluations"] == 0
    assert s["optimum_objective"] <= s["grid_best_objective"]
    assert s["optimum_objective"] < s["initial_objective"]
    assert s["optimiser_evaluations"] < s["grid_evaluations"]
    assert s["checks"]["optimum_at_least_as_good_as_grid"]
