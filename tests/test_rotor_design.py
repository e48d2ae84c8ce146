"""Sensitivities of the chapter 5 rotor's dynamic mesh force against central differences of re-solved problems."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hypoidjax as hj
from hypoidjax._solvers.condensed import CondensedHarmonicBalance
from hypoidjax.studies import sensitivity_rotor as SR


@pytest.fixture(scope="module")
def rotor():
    return hj.preset(SR.PRESET)


@pytest.fixture(scope="module")
def fixed_point(rotor):
    """The ch5-heavy-ti rotor at 110 Hz, R = 3, one converged solve; value and gradient in θ."""
    hb = CondensedHarmonicBalance(3)
    w = jnp.asarray(float(rotor.hz_to_omega(SR.FIXED_HZ)))
    x0 = hj.solve_hbm(rotor, w, hb).unknowns
    theta = jnp.ones(len(SR.FACTORS))
    value, grad, ok = SR.fixed_mesh_force_grad(rotor, theta, w, hb, x0)
    assert bool(ok)
    return rotor, hb, w, x0, theta, value, grad


@pytest.mark.slow
def test_fixed_frequency_gradient_matches_central_differences(fixed_point):
    """About 45 s: the rotor build, one solve, the gradient's compile and 12 re-solves."""
    rotor, hb, w, x0, theta, value, grad = fixed_point
    # Heavy load near the 114 Hz resonance: several kN of dynamic mesh force.
    assert 1e3 < float(value) < 2e4
    fd = SR.central_differences(lambda t: SR.fixed_mesh_force(rotor, t, w, hb, x0)[0], theta)
    np.testing.assert_allclose(np.asarray(grad), fd, rtol=1e-5, atol=1e-6 * float(value))
    # Below the resonance more damping lowers the response: the mesh damping's sign is physical.
    assert float(grad[SR.FACTORS.index("mesh_damping")]) < 0


def test_scaled_rotor_scales_the_leaves(rotor):
    """θ multiplies the physical leaves it names and leaves every other leaf alone."""
    theta = jnp.ones(len(SR.FACTORS)).at[SR.FACTORS.index("input_shaft_stiffness")].set(1.1)
    theta = theta.at[SR.FACTORS.index("structural_damping")].set(2.0)
    scaled = SR.scaled_rotor(rotor, theta)
    kE = SR.physical_values(rotor)["input_shaft_stiffness"]
    assert float(SR._component(scaled, "input_shaft").stiffness_value) == pytest.approx(1.1 * kE, rel=1e-14)
    c0, c1 = (np.asarray(SR._component(r, "structural_damping").C) for r in (rotor, scaled))
    np.testing.assert_allclose(c1, 2.0 * c0, rtol=1e-14)
    for name in ("output_shaft", "pinion_support", "gear_support"):
        a, b = SR._component(rotor, name), SR._component(scaled, name)
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    with pytest.raises(ValueError, match="expected shape"):
        SR.scaled_rotor(rotor, jnp.ones(2))


@pytest.mark.slow
def test_quick_study(tmp_path):
    """About 150 s: the branch, the fixed-Ω gradient and its 12 re-solves, the located peak."""
    from hypoidjax.studies import run_study

    s = run_study(SR.NAME, tmp_path / "sr", quick=True)
    assert s["max_relative_error"] <= 1e-5
    fixed = s["responses"][f"mesh_force_rms@{SR.FIXED_HZ:g}Hz"]
    peak = s["responses"]["peak_mesh_force_rms"]
    assert fixed["converged"] and peak["converged"]
    # The resonance peak of the mesh force sits at the 114.5 Hz torsional mode and above 110 Hz's.
    assert 105 < peak["hz"] < 125 and peak["value_n"] > fixed["value_n"]
    left, right = peak["slopes_n_per_omega"]
    assert left > 0 > right
    if not peak["smooth"]:
        # A corner: the slope jumps by a finite amount, and the mesh force touches zero there.
        assert min(left, -right) > 1e-6 * peak["value_n"]
        assert peak["mesh_force_min_n"] < 0.05 * peak["value_n"]
        assert "peak_mesh_force_rms" not in s["finite_difference_check"]


def test_peak_smoothness_criterion():
    assert SR.peak_is_smooth(1e4, 0.5, (1e-4, -2e-4))
    assert not SR.peak_is_smooth(1e4, 0.5, (1.6e3, -2.3e4))


@pytest.mark.slow
def test_quick_rotor_design_study(tmp_path):
    """About 80 s: the quick design-rotor study (R = 4, 6 line-search steps against a 3x3 grid)."""
    import csv

    from hypoidjax.studies import design_rotor as DR, run_study

    out = tmp_path / "dr"
    s = run_study(DR.NAME, out, quick=True)
    for name in ("history.csv", "grid.csv", "design.png", "summary.json"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0
    assert s["checks"] == {"optimum_at_least_as_good_as_grid": True, "fewer_evaluations_than_grid": True}
    assert s["optimum_objective_n"] < s["initial_objective_n"]
    for k, name in enumerate(DR.PARAMS):
        assert DR.LOWER[k] <= s["optimum"][name] <= DR.UPPER[k]
    # The objective is the peak plus the damping cost, both in newtons.
    cost = DR.COST * s["optimum"]["mesh_damping"]
    assert s["optimum_objective_n"] == pytest.approx(s["optimum_peak_n"] + cost, rel=1e-12)
    with open(out / "grid.csv") as f:
        rows = list(csv.DictReader(f))
    values = np.array([float(r["objective_n"]) for r in rows])
    assert len(rows) == 9 and np.sum(np.isfinite(values)) >= 7
    assert s["grid_best_objective_n"] == pytest.approx(np.nanmin(values), rel=1e-9)
    # The line search descends monotonically through its accepted steps.
    with open(out / "history.csv") as f:
        accepted = [float(r["objective"]) for r in csv.DictReader(f) if r["accepted"] == "1"]
    assert len(accepted) >= 2 and all(b <= a for a, b in zip(accepted, accepted[1:]))
    # Damping and the band peak trade off inside the damping bounds; the located peak matches the objective's.
    assert DR.LOWER[0] < s["optimum"]["mesh_damping"] < DR.UPPER[0]
    peak = s["optimum_peak"]
    if peak["located"]:
        assert DR.BAND_HZ[0] < peak["hz"] < DR.BAND_HZ[1]
        assert peak["value_n"] == pytest.approx(s["optimum_peak_n"], rel=1e-3)
