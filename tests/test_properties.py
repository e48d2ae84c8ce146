"""Property-based checks (hypothesis) over random but valid parameter sets.

- Linear limit: harmonic balance of a linear system equals its closed-form receptance, and the
  gear pair with constant mesh parameters that never loses contact equals the closed-form
  response of eq 3.31a with f̃(x̃) = x̃ - 1.
- Time-shift invariance: shifting every periodic parameter and the TE by a phase θ shifts the
  HBM solution by θ (harmonic r rotates by rθ). Exact when contact is kept (all forces are
  finite Fourier series, so the AFT has no aliasing); with impacts the AFT aliasing bounds it.
- The solution's residual re-evaluated on a 16x finer AFT grid stays small.
- Invalid configs and constructor values are refused with a message naming the key or field.

Every solve goes through one compiled function per shape (Ω passed as an array, so no
example recompiles); few examples, no deadline.
"""

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st

import hypoidjax as hj
from hypoidjax.io.config import model_from_dict
from hypoidjax.presets import baseline_pair


PROPERTY_SETTINGS = settings(
    max_examples=6, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.filter_too_much]
)
GEAR_HB = hj.HarmonicBalance(8)
FINE_HB = hj.HarmonicBalance(8, n_samples=16 * GEAR_HB.n_samples)
LINEAR_HB = hj.HarmonicBalance(3)


def rotate(coeffs, theta):
    """Coefficients ``[mean, cos 1, sin 1, ...]`` (along axis 0) of the signal delayed by phase θ.

    ``s(t - τ)`` with ``θ = w τ``: harmonic a rotates by ``aθ``.
    """
    c = jnp.asarray(coeffs, float)
    a = (jnp.arange(1, (c.shape[0] - 1) // 2 + 1) * theta).reshape((-1,) + (1,) * (c.ndim - 1))
    cs, sn = c[1::2], c[2::2]
    return c.at[1::2].set(cs * jnp.cos(a) - sn * jnp.sin(a)).at[2::2].set(cs * jnp.sin(a) + sn * jnp.cos(a))


def shift_pair(pair: hj.TorsionalGearPair, theta) -> hj.TorsionalGearPair:
    """The gear pair with every mesh-periodic series (k, c, λ, TE) delayed by phase θ."""
    import equinox as eqx

    names = ("k_d", "k_c", "c_d", "c_c", "lam_pd", "lam_pc", "lam_gd", "lam_gc", "te")
    return eqx.tree_at(
        lambda p: [getattr(p, n) for n in names],
        pair,
        [hj.FourierSeries(rotate(getattr(pair, n).coeffs, theta)) for n in names],
    )


def solve(system, omega, hb):
    return hj.solve_hbm(system, jnp.asarray(omega, float), hb)


def min_deflection(coeffs):
    return float(hj.signal_statistics(GEAR_HB, coeffs)[3])


@st.composite
def linear_systems(draw):
    """A damped two-DOF linear system (M > 0, K > 0, Rayleigh damping) with harmonic forcing."""
    pos = st.floats(0.5, 3.0)
    m = np.diag([draw(pos), draw(pos)])
    k1, k2, kc = draw(pos), draw(pos), draw(st.floats(0.0, 1.0))
    k = np.array([[k1 + kc, -kc], [-kc, k2 + kc]])
    c = draw(st.floats(0.01, 0.1)) * m + draw(st.floats(0.0, 0.05)) * k
    f = st.lists(st.floats(-1.0, 1.0), min_size=2, max_size=2)
    return hj.LinearSystem(m, c, k, draw(f), draw(f), draw(f))


gear_pairs = st.builds(
    lambda tp, e, phase, kc, ks: baseline_pair(
        Tp=tp, e_cos=e * np.cos(phase), e_sin=e * np.sin(phase), k_cos=kc, k_sin=ks
    ),
    tp=st.floats(0.1, 0.5),
    e=st.floats(0.02, 0.6),
    phase=st.floats(0.0, 2 * np.pi),
    kc=st.floats(-0.06, 0.06),
    ks=st.floats(-0.06, 0.06),
)


@PROPERTY_SETTINGS
@given(system=linear_systems(), omega=st.floats(0.2, 2.5))
def test_linear_limit_equals_receptance(system, omega):
    sol = solve(system, omega, LINEAR_HB)
    assert sol.converged
    x = np.asarray(system.receptance(omega))
    mean = np.linalg.solve(np.asarray(system.K), np.asarray(system.f_mean))
    c = np.asarray(sol.coeffs)
    scale = max(1.0, np.abs(x).max())
    np.testing.assert_allclose(c[0], mean, atol=1e-10 * scale)
    np.testing.assert_allclose(c[1], x.real, atol=1e-10 * scale)  # q = Re(X e^{iΩt})
    np.testing.assert_allclose(c[2], -x.imag, atol=1e-10 * scale)
    np.testing.assert_allclose(c[3:], 0.0, atol=1e-10 * scale)


@PROPERTY_SETTINGS
@given(
    tp=st.floats(0.1, 0.5),
    zeta=st.floats(0.01, 0.1),
    eta=st.floats(0.3, 1.5),
    e=st.floats(0.01, 0.5),
    phase=st.floats(0.0, 2 * np.pi),
    omega=st.floats(0.2, 2.5),
)
def test_gear_pair_in_contact_is_linear(tp, zeta, eta, e, phase, omega):
    """Constant mesh, contact kept: x̃ = 1 + T̃p(1+η) + Re(Ω² E e^{iΩt} / (1 - Ω² + 2iζ(1+η)Ω))."""
    ec, es = e * np.cos(phase), e * np.sin(phase)
    amp = omega**2 * (ec - 1j * es) / (1 - omega**2 + 2j * zeta * (1 + eta) * omega)
    assume(abs(amp) < 0.8 * tp * (1 + eta))  # the closed form holds only while x̃ > 1
    pair = baseline_pair(Tp=tp, zeta=zeta, eta=eta, e_cos=ec, e_sin=es, k_cos=0.0, k_sin=0.0, lam_cos=0.0)
    sol = solve(pair, omega, GEAR_HB)
    assert sol.converged
    c = np.asarray(sol.coeffs[:, 0])
    np.testing.assert_allclose(c[0], 1 + tp * (1 + eta), atol=1e-10)
    np.testing.assert_allclose([c[1], c[2]], [amp.real, -amp.imag], atol=1e-10)
    np.testing.assert_allclose(c[3:], 0.0, atol=1e-10)


@PROPERTY_SETTINGS
@given(pair=gear_pairs, omega=st.floats(0.3, 2.4), theta=st.floats(0.0, 2 * np.pi))
def test_time_shift_gives_the_shifted_solution(pair, omega, theta):
    sol = solve(pair, omega, GEAR_HB)
    assume(bool(sol.converged))
    shifted = solve(shift_pair(pair, theta), omega, GEAR_HB)
    assert shifted.converged
    err = float(jnp.max(jnp.abs(shifted.coeffs - rotate(sol.coeffs, theta))))
    contact_kept = min_deflection(sol.coeffs) > 1.0 + 1e-3
    # Contact kept: no aliasing, the shift is exact. Impacts: the AFT samples the kink at other
    # instants after the shift; measured differences are ~1e-5 (R = 8, 128 samples).
    assert err < (1e-9 if contact_kept else 1e-3), (err, contact_kept)


@PROPERTY_SETTINGS
@given(pair=gear_pairs, omega=st.floats(0.3, 2.4))
def test_residual_on_a_finer_grid_stays_small(pair, omega):
    sol = solve(pair, omega, GEAR_HB)
    assume(bool(sol.converged))
    fine = float(jnp.max(jnp.abs(FINE_HB.residual(pair, sol.coeffs, jnp.asarray(omega)))))
    scale = float(jnp.max(jnp.abs(sol.coeffs)))
    if min_deflection(sol.coeffs) > 1.0 + 1e-3:
        assert fine < 1e-10 * scale  # smooth forces: the coarse grid is already exact
    else:
        # The backlash kink: aliasing of the harmonics above R; measured ~2e-5 relative.
        assert fine < 1e-3 * scale


# Refusals: a random field, a value outside its range.
POSITIVE_FIELDS = ("eta", "rk", "rda", "rp", "rg")
NONNEGATIVE_FIELDS = ("zeta", "switch_width")
bad_values = st.one_of(st.floats(-10.0, -1e-3), st.just(float("nan")), st.just(float("inf")))


@settings(max_examples=20, deadline=None, derandomize=True)
@given(field=st.sampled_from(POSITIVE_FIELDS + NONNEGATIVE_FIELDS), value=bad_values, zero=st.booleans())
def test_invalid_model_value_is_refused_naming_the_field(field, value, zero):
    if zero and field in POSITIVE_FIELDS:
        value = 0.0
    with pytest.raises(ValueError, match=rf"TorsionalGearPair\({field}=\.\.\.\)"):
        hj.TorsionalGearPair(**{**_pair_fields(), field: value})
    if np.isfinite(value):  # non-finite numbers are refused earlier by the config reader
        with pytest.raises(ValueError, match=rf"config key 'model\.{field}'"):
            model_from_dict({"model": {field: value}})


@settings(max_examples=10, deadline=None, derandomize=True)
@given(key=st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=12))
def test_unknown_config_key_is_refused_naming_it(key):
    assume(key not in _pair_fields())
    with pytest.raises(ValueError, match=rf"config key 'model\.{key}'"):
        model_from_dict({"model": {key: 1.0}})


@settings(max_examples=10, deadline=None, derandomize=True)
@given(r=st.integers(-3, 0), n=st.integers(1, 64))
def test_invalid_discretisation_is_refused_naming_the_field(r, n):
    with pytest.raises(ValueError, match=r"HarmonicBalance\(n_harmonics=\.\.\.\)"):
        hj.HarmonicBalance(r)
    with pytest.raises(ValueError, match=r"HarmonicBalance\(n_samples=\.\.\.\)"):
        hj.HarmonicBalance(n, n_samples=2 * n)


def _pair_fields() -> dict:
    p = baseline_pair()
    names = "Tp zeta eta k_d k_c c_d c_c lam_pd lam_pc lam_gd lam_gc te rk rda rp rg side_switch g_switch switch_width"
    return {n: getattr(p, n) for n in names.split()}
