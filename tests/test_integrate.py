"""Time integration: accuracy against an event-restarted DOP853 reference, closed forms,
result codes, the variational equation against finite differences, vmap over Ω."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import scipy_reference

import hypoidjax as hj
from hypoidjax.presets import baseline_pair


SWITCHES = [(0, 1.0), (0, -1.0), (0, 0.0)]  # contact at x̃ = ±1, g switch at 0


def _reference_error(pair, omega, n_periods=10):
    """Max state error of steady_state vs scipy DOP853 (rtol 1e-12, restart at switches),
    starting on the attractor."""
    y0 = np.asarray(hj.steady_state(pair, omega, n_transient=300, n_record=1, samples_per_period=1).y_final)
    vf = jax.jit(lambda t, y: pair.vector_field(t, y, omega))
    T = 2 * np.pi / omega
    ref, n_events = scipy_reference(
        lambda t, y: np.asarray(vf(t, y)), y0, np.arange(n_periods + 1) * T, switches=SWITCHES
    )
    ss = hj.steady_state(pair, omega, y0, n_transient=0, n_record=n_periods, samples_per_period=1)
    ours = np.vstack([ss.y, ss.y_final[None]])
    return np.abs(ours - ref).max(), n_events


@pytest.mark.parametrize(
    "pair, omega",
    [
        (baseline_pair(), 0.95),  # period-2, double-sided impact: kinks at x̃ = ±1
        (baseline_pair(rk=0.5, rda=2.0, rp=0.9, rg=1.1), 0.95),  # vector field jumps at x̃ = -1
    ],
    ids=["baseline", "asymmetric"],
)
def test_accuracy_against_event_restarted_reference(pair, omega):
    err, n_events = _reference_error(pair, omega)
    print(f"max state error over 10 periods: {err:.2e} ({n_events} switch crossings)")
    assert n_events > 20  # the test really crosses the switches
    assert err < 1e-7  # documented: ~1e-8 at rtol = atol = 1e-10


def test_linear_steady_state_matches_receptance():
    # 2-DOF: any ndof goes through the same interface.
    sys_ = hj.LinearSystem(
        M=[[1.0, 0.0], [0.0, 2.0]],
        C=[[0.1, -0.05], [-0.05, 0.1]],
        K=[[2.0, -1.0], [-1.0, 1.5]],
        f_cos=[1.0, 0.0],
        f_sin=[0.0, 0.5],
        f_mean=[0.2, 0.0],
    )
    omega = 0.8
    ss = hj.steady_state(sys_, omega, jnp.zeros(4), n_transient=150, n_record=2, samples_per_period=16)
    assert bool(ss.ok)
    X = np.asarray(sys_.receptance(omega))
    static = np.linalg.solve(np.asarray(sys_.K), np.asarray(sys_.f_mean))
    t = np.asarray(ss.t)
    exact = static + np.real(X[None, :] * np.exp(1j * omega * t)[:, None])
    np.testing.assert_allclose(np.asarray(ss.y[:, :2]), exact, atol=1e-8)
    assert ss.strobe.shape == (2, 4) and ss.n_record == 2


def test_lyapunov_linear_is_modal_decay_rate():
    # x'' + 0.1 x' + x = cos Ωt: both exponents are -ζωn = -0.05.
    sys_ = hj.LinearSystem(M=[[1.0]], C=[[0.1]], K=[[1.0]], f_cos=[1.0], f_sin=[0.0], f_mean=[0.0])
    ly = hj.lyapunov_exponent(sys_, 1.3, n_periods=60)
    assert bool(ly.ok)
    assert ly.exponent == pytest.approx(-0.05, abs=2e-3)


def test_lyapunov_ueda_chaos_positive():
    # Ueda's oscillator x'' + 0.05 x' + x³ = 7.5 cos t is chaotic (λ₁ ≈ 0.1).
    ueda = hj.Duffing(mu=1.0, c=0.05, kappa=0.0, gamma=1.0, P=7.5)
    ss = hj.steady_state(ueda, 1.0, jnp.array([2.5, 0.0]), n_transient=100, n_record=1, samples_per_period=1)
    ly = hj.lyapunov_exponent(ueda, 1.0, ss.y_final, n_periods=200)
    print("Ueda λ₁ =", float(ly.exponent))
    assert bool(ly.ok) and 0.05 < float(ly.exponent) < 0.2


def test_variational_equation_matches_finite_differences():
    pair = baseline_pair()
    omega = 0.95
    y0 = hj.steady_state(pair, omega, n_transient=50, n_record=1, samples_per_period=1).y_final
    v0 = jnp.array([0.6, -0.8])
    ly = hj.lyapunov_exponent(pair, omega, y0, v0=v0, n_periods=1, rtol=1e-11, atol=1e-11)
    eps = 1e-6
    flow = lambda y: (
        hj.steady_state(pair, omega, y, n_transient=0, n_record=1, samples_per_period=1, rtol=1e-12, atol=1e-12).y_final
    )
    fd = (flow(y0 + eps * v0) - flow(y0 - eps * v0)) / (2 * eps)
    assert float(ly.log_growth[0]) == pytest.approx(float(jnp.log(jnp.linalg.norm(fd))), abs=1e-5)


def test_vmap_over_omega_and_y0_matches_single_calls():
    d = hj.Duffing()
    omegas = jnp.array([0.9, 1.1])
    y0s = jnp.array([[0.0, 0.0], [0.5, 0.1]])
    f = lambda om, y0: hj.steady_state(d, om, y0, n_transient=5, n_record=2, samples_per_period=8)
    batched = jax.vmap(f)(omegas, y0s)
    for i in range(2):
        single = f(omegas[i], y0s[i])
        np.testing.assert_allclose(np.asarray(batched.y[i]), np.asarray(single.y), rtol=1e-12, atol=1e-12)


def test_step_budget_exhausted_is_reported():
    ss = hj.steady_state(hj.Duffing(), 1.0, n_transient=50, n_record=2, max_steps=100)
    assert not bool(ss.ok)
    assert ss.result == hj.steady_state.__globals__["dfx"].RESULTS.max_steps_reached


def test_bad_inputs_are_refused():
    d = hj.Duffing()
    with pytest.raises(ValueError, match="y0"):
        hj.steady_state(d, 1.0, jnp.zeros(3))
    with pytest.raises(ValueError, match="n_record"):
        hj.steady_state(d, 1.0, n_record=0)
    with pytest.raises(ValueError, match="rtol"):
        hj.steady_state(d, 1.0, rtol=-1.0)
    with pytest.raises(ValueError, match="solver"):
        hj.steady_state(d, 1.0, solver="euler")
    with pytest.raises(ValueError, match="n_samples"):
        hj.steady_state(d, 1.0, n_samples=3)
    with pytest.raises(ValueError, match="v0"):
        hj.lyapunov_exponent(d, 1.0, v0=jnp.ones(3))
