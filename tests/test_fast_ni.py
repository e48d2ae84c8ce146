"""The fixed-step switch-splitting integrator (``solver="rk8-switch"``) against independent
methods: the event-restarted scipy DOP853 reference (gear pairs, a 3-DOF clearance chain),
closed forms (linear systems), the adaptive diffrax path (Duffing, batched sweeps); and the
validation of `IntegrationOptions`."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import two_dof_linear
from reference import scipy_reference

import hypoidjax as hj
from hypoidjax.presets import baseline_pair


FAST = hj.IntegrationOptions(solver="rk8-switch", n_transient=0, n_record=20, samples_per_period=1)
SWITCHES = [(0, 1.0), (0, -1.0), (0, 0.0)]  # contact at x̃ = ±1, g switch at 0


class ClearanceChain(hj.AbstractSystem):
    """Three masses in a chain; the middle link has a clearance ±b (dead-zone spring), the
    others are linear, the first mass is forced: kinks of the force at ``q1 - q0 = ±b``."""

    k: jax.Array = eqx.field(converter=lambda a: jnp.asarray(a, float), default=(1.0, 2.0, 1.5))
    c: jax.Array = eqx.field(converter=lambda a: jnp.asarray(a, float), default=0.03)
    b: jax.Array = eqx.field(converter=lambda a: jnp.asarray(a, float), default=0.2)
    f: jax.Array = eqx.field(converter=lambda a: jnp.asarray(a, float), default=0.8)

    @property
    def ndof(self):
        return 3

    def mass_matrix(self):
        return jnp.diag(jnp.array([1.0, 0.7, 1.3]))

    def force(self, t, q, v, omega):
        d = q[1] - q[0]
        gap = self.k[1] * (d - jnp.clip(d, -self.b, self.b))
        ground = self.k[0] * q[0] + self.c * v[0]
        link2 = self.k[2] * (q[2] - q[1]) + self.c * (v[2] - v[1])
        damp1 = self.c * (v[1] - v[0])
        return jnp.stack(
            [
                self.f * jnp.cos(omega * t) - ground + gap + damp1,
                -gap - damp1 + link2,
                -link2 - 0.5 * q[2],
            ]
        )

    def switch_functions(self, t, q, omega):
        del t, omega
        d = q[1] - q[0]
        return jnp.stack([d - self.b, d + self.b])


def _reference_error(system, omega, y0, switches, n_periods=20):
    vf = jax.jit(lambda t, y: system.vector_field(t, y, omega))
    ts = np.arange(n_periods + 1) * 2 * np.pi / omega
    # rtol 1e-13: at scipy 1.17's DOP853 with rtol = atol = 1e-12 the reference itself was 2.6e-8 off
    # (against 1e-13) at the baseline's Ω = 0.95, while rk8-switch was within 1.6e-10 of it.
    ref, n_events = scipy_reference(
        lambda t, y: np.asarray(vf(t, y)), y0, ts, switches=switches, rtol=1e-13, atol=1e-14
    )
    ss = hj.steady_state(system, omega, y0, FAST.replace(n_record=n_periods))
    ours = np.vstack([ss.y, ss.y_final[None]])
    assert bool(ss.ok)
    return np.abs(ours - ref).max(), n_events


def _attractor(system, omega, n=300):
    return np.asarray(hj.steady_state(system, omega, n_transient=n, n_record=1, samples_per_period=1).y_final)


@pytest.mark.parametrize(
    "pair, omega",
    [
        (baseline_pair(), 0.95),  # period 2, double-sided impacts
        (baseline_pair(), 1.75),  # period 3
        (baseline_pair(rk=0.5, rda=2.0, rp=0.9, rg=1.1), 0.95),  # the field jumps at x̃ = -1
    ],
    ids=["baseline-0.95", "baseline-1.75", "asymmetric-0.95"],
)
def test_gear_pair_against_event_restarted_reference(pair, omega):
    err, n_events = _reference_error(pair, omega, _attractor(pair, omega), SWITCHES)
    print(f"rk8-switch, 20 periods at Ω={omega}: max state error {err:.2e} ({n_events} crossings)")
    assert n_events > 40
    assert err < 1e-8  # measured 1.6e-10, 7e-12, 1.6e-9 (Dopri8 at rtol 1e-10: 1.1e-8, 6e-9, 1.4e-8)


def test_three_dof_clearance_chain_against_reference():
    chain = ClearanceChain()
    omega = 1.1
    y0 = _attractor(chain, omega, 150)
    sw = [lambda y: y[1] - y[0] - 0.2, lambda y: y[1] - y[0] + 0.2]
    err, n_events = _reference_error(chain, omega, y0, sw)
    print(f"3-DOF clearance chain: max state error {err:.2e} ({n_events} crossings)")
    assert n_events > 20
    assert err < 1e-8


def test_linear_two_dof_matches_receptance():
    s = two_dof_linear()  # no switch functions: plain fixed steps
    omega = 0.8
    ss = hj.steady_state(s, omega, jnp.zeros(4), FAST.replace(n_transient=300, n_record=2, samples_per_period=16))
    X = np.asarray(s.receptance(omega))
    static = np.linalg.solve(np.asarray(s.K), np.asarray(s.f_mean))
    exact = static + np.real(X[None, :] * np.exp(1j * omega * np.asarray(ss.t))[:, None])
    np.testing.assert_allclose(np.asarray(ss.y[:, :2]), exact, atol=1e-10)


def test_duffing_sweep_matches_adaptive_and_batched_matches_single():
    d = hj.Duffing()
    omegas = jnp.array([0.9, 1.2, 1.5])
    y0s = jnp.array([[0.0, 0.0], [3.0, 0.0]])
    kw = dict(n_transient=150, n_record=6, samples_per_period=16, half_backlash=10.0)
    fast = hj.bifurcation_diagram(d, omegas, y0s, solver="rk8-switch", **kw)
    slow = hj.bifurcation_diagram(d, omegas, y0s, rtol=1e-11, atol=1e-11, **kw)
    assert bool(np.all(fast.ok)) and bool(np.all(slow.ok))
    np.testing.assert_allclose(np.asarray(fast.poincare), np.asarray(slow.poincare), atol=1e-8)
    single = hj.steady_state(d, 1.2, y0s[1], solver="rk8-switch", n_transient=150, n_record=6, samples_per_period=16)
    np.testing.assert_allclose(np.asarray(fast.y_final[1, 1]), np.asarray(single.y_final), rtol=1e-12, atol=1e-12)


def test_max_step_refines_the_grid_at_low_omega():
    pair = baseline_pair()
    base = FAST.replace(n_record=2)
    coarse = hj.steady_state(pair, 0.25, None, base)
    fine = hj.steady_state(pair, 0.25, None, base.replace(max_step=0.1))
    assert int(fine.num_steps) >= 2 * int(coarse.num_steps)
    np.testing.assert_allclose(np.asarray(fine.y_final), np.asarray(coarse.y_final), atol=1e-7)


def test_budget_exhausted_is_reported():
    ss = hj.steady_state(hj.Duffing(), 1.0, None, FAST.replace(n_record=5, max_steps=50))
    assert not bool(ss.ok)
    assert ss.result == hj.steady_state.__globals__["dfx"].RESULTS.max_steps_reached


@pytest.mark.parametrize(
    "field, value",
    [
        ("solver", "euler"),
        ("rtol", 0.0),
        ("atol", -1.0),
        ("max_steps", 0),
        ("samples_per_period", 0),
        ("n_transient", -1),
        ("n_record", 2.5),
        ("steps_per_period", 0),
        ("max_step", 0.0),
        ("n_locate", 0),
    ],
)
def test_options_refuse_bad_fields_by_name(field, value):
    with pytest.raises(ValueError, match=rf"IntegrationOptions\({field}=\.\.\.\)"):
        hj.IntegrationOptions(**{field: value})


def test_options_keywords_and_replace():
    o = hj.IntegrationOptions(n_record=3)
    assert o.replace(solver="rk8-switch").fixed_step and not o.fixed_step
    assert o.replace(n_transient=7).n_record == 3
    with pytest.raises(ValueError, match="n_recrod"):
        hj.steady_state(hj.Duffing(), 1.0, None, o, n_recrod=2)
    with pytest.raises(ValueError, match="options"):
        hj.steady_state(hj.Duffing(), 1.0, None, {"n_record": 2})
    with pytest.raises(ValueError, match="adaptive"):
        hj.lyapunov_exponent(hj.Duffing(), 1.0, None, o.replace(solver="rk8-switch"))
