"""Post-processing: synthetic signals with known answers, and the chapter-4 motion classes of
the baseline gear pair (Figs 4.3-4.7) classified by our integrator."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hypoidjax as hj


CH4_OMEGAS = (0.45, 0.95, 1.18, 1.61, 1.75)
# The text (section 4.3, sweep up): (period, impact) at each Ω.
TEXT_CLASSES = {
    0.45: (1, "none"),
    0.95: (2, "double"),
    1.18: ("aperiodic", "double"),
    1.61: (6, None),
    1.75: (3, "double"),
}
SPP = 64


@pytest.fixture(scope="module")
def ch4_states():
    """Steady states at the five chapter-4 frequencies, one vmapped compile, started from
    the static deflection (not a sweep: the text's sweep-up states happen to be reached)."""
    pair = hj.preset("ch3-baseline")
    y0 = jnp.concatenate([pair.reference_state(), jnp.zeros(1)])
    f = lambda om: hj.steady_state(pair, om, y0, n_transient=400, n_record=48, samples_per_period=SPP)
    states = jax.vmap(f)(jnp.asarray(CH4_OMEGAS))
    return pair, states


def test_ch4_motion_classes(ch4_states):
    _, states = ch4_states
    found = {}
    for i, om in enumerate(CH4_OMEGAS):
        y = states.y[i]
        s = hj.summarise(y, SPP)
        found[om] = (hj.period_label(s.period), hj.IMPACT_NAMES[int(s.impact)])
    print("ours:", found, "\ntext:", TEXT_CLASSES)
    # Ours agree with the text at all five frequencies (the text gives no impact class at
    # 1.61; ours is double-sided).
    assert found == {
        0.45: (1, "none"),
        0.95: (2, "double"),
        1.18: ("aperiodic", "double"),
        1.61: (6, "double"),
        1.75: (3, "double"),
    }
    assert bool(jnp.all(states.ok))


def test_lyapunov_stable_negative_chaotic_positive(ch4_states):
    pair, states = ch4_states
    # Ω = 0.45: linear, no impact, so λ₁ is the drive-flank decay rate ζ(1+η) exactly.
    stable = hj.lyapunov_exponent(pair, 0.45, states.y_final[0], n_periods=40)
    assert stable.exponent == pytest.approx(-0.03 * 1.75, abs=1e-3)
    chaotic = hj.lyapunov_exponent(pair, 1.18, states.y_final[2], n_periods=200)
    print("λ₁(1.18) =", float(chaotic.exponent))
    assert float(chaotic.exponent) > 0.02


def test_chaotic_spectrum_concentrated_at_omega_and_half(ch4_states):
    # Text: Ω = 1.18 is chaotic with its spectrum concentrated at Ω and Ω/2.
    _, states = ch4_states
    # The energy of the spectrum (mean excluded) in bands of ±0.05 Ω around Ω/2 and Ω, not its
    # two largest bins: in a chaotic band the largest bins move between Ω/2 and its neighbours
    # (0.479, 0.521 Ω) with the last bits of the trajectory (a reordered sum in the force
    # moved them). Measured: 73 % at Ω/2, 16 % at Ω, 89 % in both; a period-1 response has
    # none at Ω/2, broadband chaos far less in the two bands.
    freq, amp = hj.spectrum(states.y[2, :, 0], SPP, 1.18)
    f, e = np.asarray(freq) / 1.18, np.asarray(amp) ** 2
    e, f = e[f > 0], f[f > 0]
    share = lambda centre: e[np.abs(f - centre) <= 0.05].sum() / e.sum()
    print("energy at Ω/2, Ω:", share(0.5), share(1.0))
    assert share(0.5) > 0.5
    assert share(1.0) > 0.08
    assert share(0.5) + share(1.0) > 0.75


def test_period2_spectrum_has_lines_at_half_multiples(ch4_states):
    _, states = ch4_states
    freq, amp = hj.spectrum(states.y[1, :, 0], SPP, 0.95)
    amp = np.asarray(amp)
    ratio = np.asarray(freq) / 0.95
    on_grid = np.isclose(ratio * 2, np.round(ratio * 2), atol=1e-9)
    assert amp[~on_grid].max() < 1e-6 * amp.max()  # nothing between the lines kΩ/2
    assert amp[np.isclose(ratio, 0.5)][0] > 0.1  # the sub-harmonic line is strong


def test_spectrum_of_known_signal():
    spp, n_rec, om = 32, 4, 2.0
    t = np.arange(spp * n_rec) * (2 * np.pi / om) / spp
    x = 1.0 + 0.3 * np.cos(om * t) + 0.1 * np.sin(1.5 * om * t)
    freq, amp = hj.spectrum(jnp.asarray(x), spp, om)
    amp = np.asarray(amp)
    assert amp[np.isclose(freq, om)][0] == pytest.approx(0.3)
    assert amp[np.isclose(freq, 1.5 * om)][0] == pytest.approx(0.1)
    assert amp[0] == pytest.approx(0.0, abs=1e-12)


def test_detect_period_synthetic():
    base = np.array([[1.0, 0.1], [2.0, -0.3], [0.5, 0.2]])
    for p in (1, 2, 3, 7, 12):
        seq = np.vstack([base[:1] + 0.1 * np.array([k % p, (k % p) ** 2]) for k in range(40)])
        assert int(hj.detect_period(jnp.asarray(seq))) == p
    rng = np.random.default_rng(0)
    assert int(hj.detect_period(jnp.asarray(rng.normal(size=(40, 2))))) == hj.APERIODIC
    seq = np.vstack([[float(k % 13), 0.0] for k in range(40)])  # period 13 > 12
    assert hj.period_label(hj.detect_period(jnp.asarray(seq))) == "aperiodic"
    with pytest.raises(ValueError, match="strobe"):
        hj.detect_period(jnp.zeros((1, 2)))


def test_impact_class_synthetic():
    t = np.linspace(0, 2 * np.pi, 200)
    assert int(hj.impact_class(1.5 + 0.3 * np.sin(t))) == 0  # drive contact throughout
    assert int(hj.impact_class(1.2 + 0.5 * np.sin(t))) == 1  # separates, never coast
    assert int(hj.impact_class(0.2 + 1.5 * np.sin(t))) == 2  # both flanks
    assert int(hj.impact_class(-1.5 + 0.3 * np.sin(t))) == 0  # coast contact throughout
    # The threshold is an argument, not the system's: with b = 1.7 the same signal separates.
    assert int(hj.impact_class(1.5 + 0.3 * np.sin(t), half_backlash=1.7)) == 1
    assert int(hj.impact_class(1.5 + 0.3 * np.sin(t), half_backlash=2.0)) == 0  # never in contact


def test_zero_one_test_logistic_map():
    def logistic(r, n=600, x=0.3):
        out = []
        for _ in range(n + 100):
            x = r * x * (1 - x)
            out.append(x)
        return jnp.asarray(out[100:])

    assert float(hj.zero_one_test(logistic(3.97))) > 0.8  # chaotic
    assert float(hj.zero_one_test(logistic(3.5))) < 0.2  # period 4
    assert float(hj.zero_one_test(jnp.full(200, 0.7))) == 0.0  # fixed point


def test_poincare_and_phase_plane_pick_the_dof():
    y = jnp.arange(24.0).reshape(6, 4)  # 2 DOF: [q0, q1, v0, v1]
    p = hj.poincare_points(y, dof=1)
    np.testing.assert_array_equal(np.asarray(p), np.asarray(y)[:, [1, 3]])
    q, v = hj.phase_plane(y, dof=0)
    np.testing.assert_array_equal(np.asarray(q), np.asarray(y)[:, 0])
    np.testing.assert_array_equal(np.asarray(v), np.asarray(y)[:, 2])
